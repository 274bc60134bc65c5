"""The 2-D fit of a window's echo end points to the map, around a position hypothesis (a departure from the
paper, switchable: ``fit.mode``; docs/localizer.md "Real logs").

The x/y histograms of eq. 1 are projections of the local grid on the map axes: two places whose walls
project alike (a repeated room, a corridor stretch) score alike, and on the real Intel and Freiburg 079
logs such twins 20 m apart matched as well as the truth for tens of seconds. The end points themselves
tell them apart: placed at the hypothesis, each is scored in the map's likelihood field (Probabilistic
Robotics Table 6.3: ``z_hit exp(-d^2 / 2 sigma^2) + z_rand / z_max``, d the distance to the nearest
occupied map cell), and the best mean log-likelihood over a small search box of translations and
rotations around the hypothesis (a correlative scan match, Olson 2009) is

* evidence for the hypothesis: ``weight`` x the mean, added to its eq. 2 log-likelihood each update, so
  the hypothesis probabilities of §4 weigh 2-D agreement as well as the projections;
* a position measurement: the best translation is a second Kalman update of the IMM (std ``sigma_xy_m``),
  finer than the node lattice's viewpoint allows;
* while tracking, a heading measurement: the best rotation is Theta_M of eq. 8.

The search box is the histogram match's own uncertainty (a node match is within a few cells), so the fit
refines and verifies what eq. 1-2 proposes; it never searches the map.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from histloc_cli.jit import njit
from histloc_cli.localize.mcl.sensor import build_likelihood_field
from histloc_cli.maps import GridMap


@njit
def fit_search(
    ex: np.ndarray,
    ey: np.ndarray,
    centres: np.ndarray,
    offsets: np.ndarray,
    rotations: np.ndarray,
    log_field: np.ndarray,
    far_value: float,
    origin_x_m: float,
    origin_y_m: float,
    resolution_m: float,
    best_xy: np.ndarray,
    best_rot: np.ndarray,
    best_val: np.ndarray,
) -> None:
    """For each centre, the translation (of ``offsets``) and rotation (of ``rotations``) that maximize the
    mean log-likelihood of the end points.

    ``ex``, ``ey`` float64 (K,): end points relative to the robot, on the map axes [m]; ``centres`` (H, 2)
    [m]; ``offsets`` (D, 2) [m]; ``rotations`` (T,) [rad] about the robot; ``log_field`` float32 (rows,
    cols): the log-likelihood of an end point in each cell (:class:`ScanFit`), off the map ``far_value``.
    Fills ``best_xy`` (H, 2) (centre + best offset), ``best_rot`` (H,) and ``best_val`` (H,)
    (the mean log-likelihood, -inf without end points). Ties: the first (offsets, then rotations, in order).
    """
    k_n = ex.shape[0]
    rows, cols = log_field.shape
    inv = 1.0 / resolution_m
    n_rot = rotations.shape[0]
    rx = np.empty((n_rot, k_n))
    ry = np.empty((n_rot, k_n))
    for t in range(n_rot):
        c = math.cos(rotations[t])
        s = math.sin(rotations[t])
        for k in range(k_n):
            rx[t, k] = (c * ex[k] - s * ey[k]) * inv
            ry[t, k] = (s * ex[k] + c * ey[k]) * inv
    for h in range(centres.shape[0]):
        top = -np.inf
        bx = centres[h, 0]
        by = centres[h, 1]
        br = 0.0
        for d in range(offsets.shape[0]):
            px = (centres[h, 0] + offsets[d, 0] - origin_x_m) * inv
            py = (centres[h, 1] + offsets[d, 1] - origin_y_m) * inv
            for t in range(n_rot):
                acc = 0.0
                for k in range(k_n):
                    gx = px + rx[t, k]
                    gy = py + ry[t, k]
                    g = far_value
                    if gx >= 0.0 and gy >= 0.0 and gx < cols and gy < rows:
                        g = log_field[int(gy), int(gx)]
                    acc += g
                if k_n > 0 and acc / k_n > top:
                    top = acc / k_n
                    bx = centres[h, 0] + offsets[d, 0]
                    by = centres[h, 1] + offsets[d, 1]
                    br = rotations[t]
        best_xy[h, 0] = bx
        best_xy[h, 1] = by
        best_rot[h] = br
        best_val[h] = top


@njit
def fit_alternating(
    ex: np.ndarray,
    ey: np.ndarray,
    centres: np.ndarray,
    offsets: np.ndarray,
    rotations: np.ndarray,
    log_field: np.ndarray,
    far_value: float,
    origin_x_m: float,
    origin_y_m: float,
    resolution_m: float,
    best_xy: np.ndarray,
    best_rot: np.ndarray,
    best_val: np.ndarray,
) -> None:
    """:func:`fit_search` alternately, per centre: the rotations at the centre, the offsets at the best
    rotation (the end points turned by it first), the rotations at that position, the offsets again; the
    result is the last stage's position and value with the third stage's rotation (arguments as
    :func:`fit_search`)."""
    zero_off = np.zeros((1, 2))
    zero_rot = np.zeros(1)
    xy = np.empty((1, 2))
    rot = np.empty(1)
    val = np.empty(1)
    for h in range(centres.shape[0]):
        centre = centres[h : h + 1]
        fit_search(ex, ey, centre, zero_off, rotations, log_field, far_value, origin_x_m, origin_y_m,
                   resolution_m, xy, rot, val)  # fmt: skip
        c, s = math.cos(rot[0]), math.sin(rot[0])
        fit_search(c * ex - s * ey, s * ex + c * ey, centre, offsets, zero_rot, log_field, far_value,
                   origin_x_m, origin_y_m, resolution_m, xy, rot, val)  # fmt: skip
        at = xy.copy()
        fit_search(ex, ey, at, zero_off, rotations, log_field, far_value, origin_x_m, origin_y_m,
                   resolution_m, xy, rot, val)  # fmt: skip
        r3 = rot[0]
        at = xy.copy()
        c, s = math.cos(r3), math.sin(r3)
        fit_search(c * ex - s * ey, s * ex + c * ey, at, offsets, zero_rot, log_field, far_value,
                   origin_x_m, origin_y_m, resolution_m, xy, rot, val)  # fmt: skip
        best_xy[h, 0] = xy[0, 0]
        best_xy[h, 1] = xy[0, 1]
        best_rot[h] = r3
        best_val[h] = val[0]


def box_offsets(half_m: float, step_m: float) -> np.ndarray:
    """The translations of a square search box, (D, 2) [m], the centre first (it wins ties)."""
    n = int(math.floor(half_m / step_m + 1e-9))
    ax = np.arange(-n, n + 1) * step_m
    gx, gy = np.meshgrid(ax, ax, indexing="ij")
    off = np.column_stack([gx.ravel(), gy.ravel()])
    order = np.argsort(np.hypot(off[:, 0], off[:, 1]), kind="stable")
    return np.ascontiguousarray(off[order])


def box_rotations(half_deg: float, step_deg: float) -> np.ndarray:
    """The rotations searched, (T,) [rad], 0 first, then growing in magnitude (+ before -)."""
    n = int(math.floor(half_deg / step_deg + 1e-9)) if step_deg > 0 else 0
    r = [0.0]
    for i in range(1, n + 1):
        r += [i * step_deg, -i * step_deg]
    return np.radians(np.array(r, dtype=np.float64))


@dataclass(frozen=True)
class FitBeams:
    """One update's end points for the fit: relative to the robot on the map axes [m]."""

    ex: np.ndarray
    ey: np.ndarray


@dataclass(frozen=True)
class FitResult:
    xy: np.ndarray  # (H, 2) best position [m]
    rotation: np.ndarray  # (H,) best rotation [rad]
    mean_loglik: np.ndarray  # (H,) mean log-likelihood per end point there


class ScanFit:
    """The likelihood field of one map, tabulated as logs, and the two search boxes (``fit.*`` settings).

    ``range_max_m`` is the z_max of the z_rand term (one value per replay: the log's sensor range);
    ``dist_m`` the map's distance transform if the caller has it (``mcl.sensor.map_distance_m``)."""

    def __init__(
        self,
        grid: GridMap,
        *,
        sigma_m: float,
        max_dist_m: float,
        z_hit: float,
        z_rand: float,
        range_max_m: float,
        beams: int,
        search_half_m: float,
        search_step_m: float,
        search_half_deg: float,
        search_step_deg: float,
        track_half_m: float,
        track_step_m: float,
        track_half_deg: float,
        track_step_deg: float,
        wide_half_m: float = 0.5,
        wide_step_m: float = 0.1,
        wide_half_deg: float = 6.0,
        wide_step_deg: float = 2.0,
        dist_m: np.ndarray | None = None,
    ) -> None:
        field, far = build_likelihood_field(grid, sigma_hit_m=sigma_m, max_dist_m=max_dist_m, dist_m=dist_m)
        rnd = z_rand / range_max_m
        self.log_field = np.log(z_hit * field.astype(np.float64) + rnd).astype(np.float32)
        self.far = float(np.float32(math.log(z_hit * far + rnd)))
        self.origin = (float(grid.origin_x_m), float(grid.origin_y_m))
        self.resolution_m = float(grid.resolution_m)
        self.n_beams = int(beams)
        self.search = (box_offsets(search_half_m, search_step_m),
                       box_rotations(search_half_deg, search_step_deg))
        self.track = (box_offsets(track_half_m, track_step_m), box_rotations(track_half_deg, track_step_deg))
        self.wide = (box_offsets(wide_half_m, wide_step_m), box_rotations(wide_half_deg, wide_step_deg))

    def beams(
        self,
        placed: np.ndarray,
        ranges_m: np.ndarray,
        range_max_m: np.ndarray,
        echo: np.ndarray,
        *,
        rotate_rad: float = 0.0,
    ) -> FitBeams:
        """End points of the echoes among the window's readings (``placed`` (3, K): sensor pose relative to
        the robot on the map axes, along the heading they were placed with), evenly thinned to ``beams``,
        turned by ``rotate_rad`` about the robot (onto the heading estimate)."""
        idx = np.flatnonzero(echo & np.isfinite(ranges_m) & (ranges_m < range_max_m))
        if idx.size > self.n_beams:
            idx = idx[(np.arange(self.n_beams) * idx.size) // self.n_beams]
        r = ranges_m[idx]
        ex = placed[0, idx] + r * np.cos(placed[2, idx])
        ey = placed[1, idx] + r * np.sin(placed[2, idx])
        if rotate_rad:
            c, s = math.cos(rotate_rad), math.sin(rotate_rad)
            ex, ey = c * ex - s * ey, s * ex + c * ey
        return FitBeams(np.ascontiguousarray(ex), np.ascontiguousarray(ey))

    def _search(
        self, ex: np.ndarray, ey: np.ndarray, centres: np.ndarray, offsets: np.ndarray, rotations: np.ndarray
    ) -> FitResult:
        h = centres.shape[0]
        xy, rot, val = np.empty((h, 2)), np.empty(h), np.empty(h)
        fit_search(ex, ey, np.ascontiguousarray(centres, dtype=np.float64), offsets, rotations,
                   self.log_field, self.far, self.origin[0], self.origin[1], self.resolution_m, xy, rot,
                   val)  # fmt: skip
        return FitResult(xy, rot, val)

    def fit_wide(self, beams: FitBeams, centres: np.ndarray) -> FitResult:
        """Every pose of the wide box (the redraw of a tracked fit that failed: soft gating)."""
        offsets, rotations = self.wide
        return self._search(beams.ex, beams.ey, centres, offsets, rotations)

    def fit(self, beams: FitBeams, centres: np.ndarray, *, tracking: bool = False) -> FitResult:
        """The best pose in the search box around each centre: every pose of the box while searching
        globally; while tracking (the finer box) the rotation at the centre, then the translation at that
        rotation, then both once more (alternating: 2 x (13 + 49) poses instead of 637 with the defaults;
        the optimum near a tracked pose is a single smooth peak)."""
        if not tracking:
            offsets, rotations = self.search
            return self._search(beams.ex, beams.ey, centres, offsets, rotations)
        offsets, rotations = self.track
        h = centres.shape[0]
        xy, rot, val = np.empty((h, 2)), np.empty(h), np.empty(h)
        fit_alternating(beams.ex, beams.ey, np.ascontiguousarray(centres, dtype=np.float64), offsets,
                        rotations, self.log_field, self.far, self.origin[0], self.origin[1],
                        self.resolution_m, xy, rot, val)  # fmt: skip
        return FitResult(xy, rot, val)
