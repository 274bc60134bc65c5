"""``histloc map from-log``: a counting occupancy map from laser scans at corrected poses.

For every beam with a return (reading below the laser's maximum range and, if given, below
``max_range_m``), the cells the beam crosses from the laser to the cell of its endpoint each count one
*free* observation, and the endpoint's cell one *occupied* observation ("counting" or "hit/miss"
mapping: Thrun, Burgard & Fox, *Probabilistic Robotics*, 2005, §9.2's frequency estimate of the inverse
sensor model). Beams without a return count nothing (the data sets' no-return readings are
81.83 m / 81.91 m: too long to trust as free space). Each cell with ``n_occ`` hits and ``n_free``
misses has the occupancy frequency ``p = n_occ / (n_occ + n_free)``; trinary rule: ``p >
occupied_thresh`` occupied, ``p < free_thresh`` free (never hit: ``p = 0``), otherwise, or never
observed, unknown.

The cells a beam crosses are found by exact grid traversal (Amanatides & Woo, "A fast voxel traversal
algorithm for ray tracing", Eurographics 1987): the segment from the laser to the endpoint visits every
cell it passes through, in order, stepping to whichever cell boundary (x or y) it reaches first.
The map is in the frame of the corrected poses (``map``); its extent is the bounding box of the laser
positions and endpoints plus ``margin_m``, on cell-aligned coordinates.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from histloc_cli.errors import InputError
from histloc_cli.jit import njit
from histloc_cli.maps import FREE, OCCUPIED, UNKNOWN, GridMap, check_map_size, check_resolution
from histloc_cli.recorded.carmen import LASER_LINE_TYPES, read_carmen

#: Default trinary thresholds on the hit frequency p: GMapping's ``occ_thresh`` 0.25 for occupied; free
#: below 0.1 (a cell a beam end rarely falls into).
DEFAULT_OCCUPIED_THRESH = 0.25
DEFAULT_FREE_THRESH = 0.1
DEFAULT_MARGIN_M = 1.0


@njit
def _traverse_beams(
    x0: np.ndarray,
    y0: np.ndarray,
    x1: np.ndarray,
    y1: np.ndarray,
    origin_x: float,
    origin_y: float,
    resolution: float,
    free: np.ndarray,
    occ: np.ndarray,
) -> None:
    """Count the beams (x0, y0) -> (x1, y1) [m] (float64 (B,) each) into ``free`` / ``occ`` (int32 (h, w)):
    +1 free for each cell crossed before the endpoint's cell, +1 occupied for the endpoint's cell.
    Cells outside the grid are skipped (the traversal continues through them)."""
    h, w = free.shape
    for b in range(x0.size):
        # positions in cell units
        px = (x0[b] - origin_x) / resolution
        py = (y0[b] - origin_y) / resolution
        qx = (x1[b] - origin_x) / resolution
        qy = (y1[b] - origin_y) / resolution
        cx = int(math.floor(px))
        cy = int(math.floor(py))
        ex = int(math.floor(qx))
        ey = int(math.floor(qy))
        dx = qx - px
        dy = qy - py
        step_x = 1 if dx > 0 else -1
        step_y = 1 if dy > 0 else -1
        # parameter t in [0, 1] along the segment at which the next x / y boundary is crossed
        if dx != 0.0:
            next_bx = cx + 1 if dx > 0 else cx
            t_max_x = (next_bx - px) / dx
            t_delta_x = abs(1.0 / dx)
        else:
            t_max_x = math.inf
            t_delta_x = math.inf
        if dy != 0.0:
            next_by = cy + 1 if dy > 0 else cy
            t_max_y = (next_by - py) / dy
            t_delta_y = abs(1.0 / dy)
        else:
            t_max_y = math.inf
            t_delta_y = math.inf
        n_steps = abs(ex - cx) + abs(ey - cy)
        for _ in range(n_steps):
            if 0 <= cx < w and 0 <= cy < h:
                free[cy, cx] += 1
            if t_max_x < t_max_y:
                cx += step_x
                t_max_x += t_delta_x
            else:
                cy += step_y
                t_max_y += t_delta_y
        if 0 <= ex < w and 0 <= ey < h:
            occ[ey, ex] += 1


def count_beams(
    x0: np.ndarray,
    y0: np.ndarray,
    x1: np.ndarray,
    y1: np.ndarray,
    *,
    origin_x_m: float,
    origin_y_m: float,
    resolution_m: float,
    shape: tuple[int, int],
) -> tuple[np.ndarray, np.ndarray]:
    """``(free, occ)`` int32 (h, w) counts of beams from (x0, y0) to (x1, y1) [m] (module docstring)."""
    arrays = [np.ascontiguousarray(a, dtype=np.float64).reshape(-1) for a in (x0, y0, x1, y1)]
    if len({a.size for a in arrays}) != 1:
        raise ValueError("x0, y0, x1, y1 must have the same length")
    if not all(np.isfinite(a).all() for a in arrays):
        raise ValueError("beam coordinates must be finite")
    if not resolution_m > 0:
        raise ValueError(f"resolution must be > 0, got {resolution_m}")
    free = np.zeros(shape, dtype=np.int32)
    occ = np.zeros(shape, dtype=np.int32)
    x0a, y0a, x1a, y1a = arrays
    _traverse_beams(x0a, y0a, x1a, y1a, float(origin_x_m), float(origin_y_m), float(resolution_m), free, occ)
    return free, occ


def classify(free: np.ndarray, occ: np.ndarray, *, occupied_thresh: float, free_thresh: float) -> np.ndarray:
    """int8 occupancy (100 / 0 / -1) from the counts (module docstring's trinary rule)."""
    n = free.astype(np.int64) + occ.astype(np.int64)
    p = np.divide(occ, n, out=np.zeros(n.shape, dtype=np.float64), where=n > 0)
    grid = np.full(free.shape, UNKNOWN, dtype=np.int8)
    grid[(n > 0) & (p < free_thresh)] = FREE
    grid[(n > 0) & (p > occupied_thresh)] = OCCUPIED
    return grid


def beams_from_scans(
    ranges_m: np.ndarray,
    laser_pose: np.ndarray,
    *,
    angle_min_rad: float,
    angle_increment_rad: float,
    max_range_m: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Start and end points [m] of every beam with a return (reading in (0, max_range_m)) of scans
    ``ranges_m`` (N, n) taken at laser poses ``laser_pose`` (N, 3)."""
    r = np.asarray(ranges_m, dtype=np.float64)
    pose = np.asarray(laser_pose, dtype=np.float64).reshape(-1, 3)
    ang = pose[:, 2:3] + angle_min_rad + angle_increment_rad * np.arange(r.shape[1])[None, :]
    ok = np.isfinite(r) & (r > 0.0) & (r < max_range_m)
    x0 = np.broadcast_to(pose[:, 0:1], r.shape)[ok]
    y0 = np.broadcast_to(pose[:, 1:2], r.shape)[ok]
    x1 = (pose[:, 0:1] + r * np.cos(ang))[ok]
    y1 = (pose[:, 1:2] + r * np.sin(ang))[ok]
    return x0, y0, x1, y1


def map_from_carmen(
    corrected_path: str | Path,
    *,
    resolution_m: float,
    laser: str = "front",
    max_range_m: float | None = None,
    occupied_thresh: float = DEFAULT_OCCUPIED_THRESH,
    free_thresh: float = DEFAULT_FREE_THRESH,
    margin_m: float = DEFAULT_MARGIN_M,
    name: str | None = None,
) -> GridMap:
    """The counting occupancy map of the scans in the (corrected) CARMEN log ``corrected_path``, each at
    its logged laser pose (module docstring)."""
    path = Path(corrected_path)
    res = check_resolution(resolution_m, file=path, field="--resolution")
    if not (0.0 <= free_thresh <= occupied_thresh < 1.0):
        raise InputError(
            f"expected 0 <= free threshold <= occupied threshold < 1, got {free_thresh} and "
            f"{occupied_thresh}",
            field="--occupied-thresh",
        )
    if laser not in LASER_LINE_TYPES:
        raise InputError(f"expected one of {', '.join(LASER_LINE_TYPES)}, got {laser!r}", field="--laser")
    log = read_carmen(path)
    scans = log.laser(laser)
    if scans is None:
        raise InputError(
            f"the log has no {laser} laser lines ({'/'.join(LASER_LINE_TYPES[laser])})", file=path
        )
    if not np.isfinite(scans.laser_pose).all():
        raise InputError(
            f"{scans.line_type} lines carry no pose; map from-log needs scans with (corrected) poses",
            file=path,
        )
    limit = scans.max_range_m if max_range_m is None else min(scans.max_range_m, max_range_m)
    x0, y0, x1, y1 = beams_from_scans(
        scans.ranges_m,
        scans.laser_pose,
        angle_min_rad=scans.angle_min_rad,
        angle_increment_rad=scans.angle_increment_rad,
        max_range_m=limit,
    )
    if x0.size == 0:
        raise InputError("no beam with a return in the log", file=path)
    xs = np.concatenate([x0, x1])
    ys = np.concatenate([y0, y1])
    ox = math.floor((float(xs.min()) - margin_m) / res) * res
    oy = math.floor((float(ys.min()) - margin_m) / res) * res
    width = int(math.ceil((float(xs.max()) + margin_m - ox) / res))
    height = int(math.ceil((float(ys.max()) + margin_m - oy) / res))
    check_map_size(width, height, file=path, field="--resolution")
    free, occ = count_beams(
        x0, y0, x1, y1, origin_x_m=ox, origin_y_m=oy, resolution_m=res, shape=(height, width)
    )
    grid = classify(free, occ, occupied_thresh=occupied_thresh, free_thresh=free_thresh)
    return GridMap(grid, res, round(ox, 9), round(oy, 9), name=name or path.name.split(".")[0])


def occupied_agreement(a: GridMap, b: GridMap, *, tolerance_cells: int = 1) -> tuple[float, float]:
    """``(fraction of a's occupied cells within tolerance of an occupied cell of b, and b's of a)``:
    the maps are compared in world coordinates (cell centres), ``tolerance_cells`` of ``b`` (Chebyshev)."""

    def one(src: GridMap, dst: GridMap) -> float:
        rows, cols = np.nonzero(src.occupancy == OCCUPIED)
        if rows.size == 0:
            return math.nan
        x = src.origin_x_m + (cols + 0.5) * src.resolution_m
        y = src.origin_y_m + (rows + 0.5) * src.resolution_m
        c = np.floor((x - dst.origin_x_m) / dst.resolution_m).astype(np.int64)
        r = np.floor((y - dst.origin_y_m) / dst.resolution_m).astype(np.int64)
        occ = dst.occupancy == OCCUPIED
        pad = tolerance_cells
        padded = np.zeros((dst.height + 2 * pad, dst.width + 2 * pad), dtype=bool)
        padded[pad : pad + dst.height, pad : pad + dst.width] = occ
        near = np.zeros_like(padded)
        for dr in range(-pad, pad + 1):
            for dc in range(-pad, pad + 1):
                near |= np.roll(np.roll(padded, dr, axis=0), dc, axis=1)
        rr, cc = r + pad, c + pad
        inside = (rr >= 0) & (rr < near.shape[0]) & (cc >= 0) & (cc < near.shape[1])
        hit = np.zeros(rows.size, dtype=bool)
        hit[inside] = near[rr[inside], cc[inside]]
        return float(hit.mean())

    return one(a, b), one(b, a)
