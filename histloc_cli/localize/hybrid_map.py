"""§2, §4: the hybrid map: topological nodes over free space, each with the x/y histograms expected there.

The map is first brought to the local grid's resolution (a coarse cell is occupied if any fine cell is,
else unknown if any is unknown, else free). Nodes sit on a square lattice of ``node_spacing_m`` over
cells where the robot body fits (``node_clearance_m``), each node at a cell corner, so the node's window
lines up with the local grid (whose robot centre is also a cell corner).

Expected histograms come from a visibility model consistent with the sonar: from the node, rays are cast
(exact grid traversal, Amanatides & Woo) up to the sensor's maximum range; cells a ray crosses while
free are E, the first occupied cell it meets is O, everything else (never reached, behind obstacles,
unknown in the map) stays U. From the node's window of ``n + 2 pad`` cells the x-histogram counts the
central ``n`` rows per column, the y-histogram the central ``n`` columns per row (see
:mod:`histloc_cli.localize.histograms` for the padded layout).

Cells the map does not know are not nothing to the sensor: through a door into a room the map never saw
(a stairwell, an office never entered, a space behind glass), the sonar sees free cells and walls. A ray
passes through map-unknown cells as if they were free, and the unknown cells it crosses are *unknown
within reach* (W); the known cells beyond them are E and O as usual. (A ray that instead turned
everything after its first unknown cell into W made the maps built from real logs, whose free space is
speckled with single unknown cells, match anything: docs/localizer.md, "Map-unknown cells the sensor
sees".) W cells count as U, and in addition
``unknown_credit_occupied`` x W is added to the O count and ``unknown_credit_free`` x W to the E count
(rounded per column / row): with 0 and 0 the node is the paper's (eq. 1 finds nothing to match there),
with p and 1 - p each W cell counts as the expected value of a cell occupied with probability p, with 1
and 1 as whatever the sensor saw.

:func:`build_hybrid_map` caches its result on disk keyed by a hash of the map digest and the parameters,
under ``$HISTLOC_CACHE`` (default ``~/.cache/histloc``).
"""

from __future__ import annotations

import hashlib
import io
import json
import math
import os
import sys
import time
import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import zstandard
from numba import prange

from histloc_cli.errors import OutputError
from histloc_cli.jit import njit, njit_parallel
from histloc_cli.maps import FREE, OCCUPIED, UNKNOWN, GridMap, atomic_write_bytes

#: Bump when the node histograms would come out differently for the same inputs.
BUILD_VERSION = 1

#: Visibility state of a cell the map does not know but a ray reaches (or passes through such a cell to
#: reach): see the module docstring. Every consumer other than :func:`_window_histograms` reads it as U.
SEEN_UNKNOWN = -2


@dataclass(frozen=True)
class HybridMapParams:
    """Everything the hybrid map depends on besides the map itself."""

    resolution_m: float  # local grid cell [m]
    size_cells: int  # local grid n
    pad_cells: int  # largest translation stored [cells]
    node_spacing_m: float
    node_clearance_m: float
    visibility_rays: int
    range_max_m: float
    through_unknown: bool = False  # visibility rays pass through map-unknown cells (module docstring)
    unknown_credit_occupied: float = 0.0  # O counted per map-unknown cell within reach (module docstring)
    unknown_credit_free: float = 0.0  # E counted per map-unknown cell within reach

    def key(self, map_digest: str) -> str:
        blob = json.dumps({"v": BUILD_VERSION, "map": map_digest, **self.__dict__}, sort_keys=True)
        return hashlib.sha256(blob.encode()).hexdigest()[:32]


@dataclass(frozen=True)
class HybridMap:
    """Nodes and their expected histograms, plus the map at the local grid's resolution."""

    params: HybridMapParams
    occupancy: np.ndarray  # int8 (H, W) at params.resolution_m, 100/0/-1, row 0 at the smallest y
    origin_x_m: float  # lower-left corner of occupancy cell (0, 0), frame map
    origin_y_m: float
    node_xy_m: np.ndarray  # float64 (N, 2) node positions, frame map (cell corners)
    node_cell: np.ndarray  # int64 (N, 2) (row, col) of the corner: the cell whose lower-left corner it is
    lattice_index: np.ndarray  # int32 (LH, LW) node id at each lattice point, -1 where none
    lattice_origin_m: tuple[float, float]  # position of lattice point (0, 0), frame map
    hx: np.ndarray  # int16 (n + 2 pad, 3, N) expected x-histograms (columns of the node window)
    hy: np.ndarray  # int16 (n + 2 pad, 3, N) expected y-histograms (rows of the node window)
    key: str

    @property
    def n_nodes(self) -> int:
        return int(self.node_xy_m.shape[0])

    @property
    def spacing_m(self) -> float:
        return self.params.node_spacing_m

    def nearest_node(self, x_m: float, y_m: float) -> int:
        """Id of the node nearest to (x, y) [m] (searching the lattice outwards); -1 if there is none near."""
        ox, oy = self.lattice_origin_m
        return int(
            nearest_node(self.lattice_index, self.node_xy_m, ox, oy, self.params.node_spacing_m, x_m, y_m)
        )


# ------------------------------------------------------------------------------------------- kernels


@njit
def nearest_node(
    lattice_index: np.ndarray,
    node_xy_m: np.ndarray,
    ox: float,
    oy: float,
    spacing_m: float,
    x_m: float,
    y_m: float,
) -> int:
    """Id of the node nearest to (x, y) [m]: the lattice point there if it holds a node (the usual case
    while tracking), else the nearest node of the first ring (up to 3 out) that holds any; -1 if none."""
    ci = int(np.rint((x_m - ox) / spacing_m))
    ri = int(np.rint((y_m - oy) / spacing_m))
    lh, lw = lattice_index.shape
    if 0 <= ri < lh and 0 <= ci < lw:
        node0 = lattice_index[ri, ci]
        if node0 >= 0:
            return int(node0)
    best = -1
    best_d2 = math.inf
    for radius in range(0, 4):
        for r in range(ri - radius, ri + radius + 1):
            for c in range(ci - radius, ci + radius + 1):
                if max(abs(r - ri), abs(c - ci)) != radius or not (0 <= r < lh and 0 <= c < lw):
                    continue
                node = lattice_index[r, c]
                if node < 0:
                    continue
                d2 = (node_xy_m[node, 0] - x_m) ** 2 + (node_xy_m[node, 1] - y_m) ** 2
                if d2 < best_d2:
                    best, best_d2 = int(node), d2
        if best >= 0:
            return best
    return best


@njit
def _visible_window(
    occ: np.ndarray,
    px: float,
    py: float,
    window: int,
    n_rays: int,
    range_cells: float,
    through_unknown: bool,
    states: np.ndarray,
) -> None:
    """Visibility from point (px, py) [map cells, float] into states int8 (window, window), in place.

    The window is centred on the point: window cell (r, c) covers map-cell coordinates
    ``[px - window/2 + c, ... + 1) x [py - window/2 + r, ... + 1)``. Cells a ray crosses while free become
    0 (E), the first occupied cell 100 (O); the map border stops a ray. With ``through_unknown`` a ray
    passes through unknown map cells as through free ones, marking them :data:`SEEN_UNKNOWN` (-2) (E or
    O from any ray take precedence); without, an unknown map cell stops it. Untouched cells stay -1 (U).
    """
    h, w = occ.shape
    states[:, :] = -1
    wx0 = px - 0.5 * window
    wy0 = py - 0.5 * window
    for k in range(n_rays):
        a = 2.0 * math.pi * (k + 0.5) / n_rays
        dx = math.cos(a)
        dy = math.sin(a)
        ix = int(math.floor(px))
        iy = int(math.floor(py))
        step_x = 1 if dx > 0 else -1
        step_y = 1 if dy > 0 else -1
        t_dx = abs(1.0 / dx) if dx != 0.0 else math.inf
        t_dy = abs(1.0 / dy) if dy != 0.0 else math.inf
        t_mx = ((ix + 1 - px) if dx > 0 else (px - ix)) * t_dx if dx != 0.0 else math.inf
        t_my = ((iy + 1 - py) if dy > 0 else (py - iy)) * t_dy if dy != 0.0 else math.inf
        t = 0.0
        while t <= range_cells:
            if ix < 0 or iy < 0 or ix >= w or iy >= h:
                break
            v = occ[iy, ix]
            # window cell of this map cell's centre
            wc = int(math.floor(ix + 0.5 - wx0))
            wr = int(math.floor(iy + 0.5 - wy0))
            inside = 0 <= wc < window and 0 <= wr < window
            if v == 100:
                if inside:
                    states[wr, wc] = 100
                break
            if v != 0:
                if not through_unknown:
                    break
                if inside and states[wr, wc] == -1:
                    states[wr, wc] = SEEN_UNKNOWN
            elif inside and states[wr, wc] != 100:
                states[wr, wc] = 0
            if t_mx < t_my:
                t = t_mx
                t_mx += t_dx
                ix += step_x
            else:
                t = t_my
                t_my += t_dy
                iy += step_y


@njit
def _ray_distance(occ: np.ndarray, px: float, py: float, dx: float, dy: float, range_cells: float) -> float:
    """Distance [cells] from (px, py) along unit (dx, dy) to the first occupied cell (grid traversal);
    inf if none within range_cells. Unknown cells and the map border count as obstacles."""
    h, w = occ.shape
    ix = int(math.floor(px))
    iy = int(math.floor(py))
    step_x = 1 if dx > 0 else -1
    step_y = 1 if dy > 0 else -1
    t_dx = abs(1.0 / dx) if dx != 0.0 else math.inf
    t_dy = abs(1.0 / dy) if dy != 0.0 else math.inf
    t_mx = ((ix + 1 - px) if dx > 0 else (px - ix)) * t_dx if dx != 0.0 else math.inf
    t_my = ((iy + 1 - py) if dy > 0 else (py - iy)) * t_dy if dy != 0.0 else math.inf
    t = 0.0
    while t <= range_cells:
        if ix < 0 or iy < 0 or ix >= w or iy >= h or occ[iy, ix] != 0:
            return t
        if t_mx < t_my:
            t = t_mx
            t_mx += t_dx
            ix += step_x
        else:
            t = t_my
            t_my += t_dy
            iy += step_y
    return math.inf


@njit
def _cast_cones(
    occ: np.ndarray,
    px: np.ndarray,
    py: np.ndarray,
    yaw_rad: np.ndarray,
    half_angle_rad: np.ndarray,
    n_sub: int,
    range_cells: float,
    out: np.ndarray,
) -> None:
    """Expected first-echo range [cells] of each cone: the minimum over n_sub rays spread evenly across it.

    Sensor positions px, py are in map-cell coordinates (float64 (K,)); out float64 (K,), inf = no echo.
    """
    for k in range(px.shape[0]):
        best = math.inf
        for j in range(n_sub):
            a = yaw_rad[k] + (0.0 if n_sub == 1 else half_angle_rad[k] * (2.0 * j / (n_sub - 1) - 1.0))
            d = _ray_distance(occ, px[k], py[k], math.cos(a), math.sin(a), range_cells)
            if d < best:
                best = d
        out[k] = best


def expected_ranges(
    hmap: HybridMap,
    *,
    x_m: np.ndarray,
    y_m: np.ndarray,
    yaw_rad: np.ndarray,
    half_angle_rad: np.ndarray,
    n_sub: int,
    range_max_m: float,
) -> np.ndarray:
    """First-echo ranges [m] (K,) the map predicts for cones at (x, y, yaw) in frame map; inf = none."""
    res = hmap.params.resolution_m
    out = np.empty(x_m.shape[0], dtype=np.float64)
    _cast_cones(
        hmap.occupancy,
        (np.asarray(x_m, dtype=np.float64) - hmap.origin_x_m) / res,
        (np.asarray(y_m, dtype=np.float64) - hmap.origin_y_m) / res,
        np.asarray(yaw_rad, dtype=np.float64),
        np.asarray(half_angle_rad, dtype=np.float64),
        int(n_sub),
        float(range_max_m) / res,
        out,
    )
    return out * res


@njit
def _window_histograms(
    states: np.ndarray,
    n: int,
    pad: int,
    node: int,
    credit_o: float,
    credit_e: float,
    hx: np.ndarray,
    hy: np.ndarray,
) -> None:
    """Padded x/y histograms of one node window (see module docstring) into hx, hy[:, :, node]: O, E, U
    counts, plus ``round(credit_o * W)`` on O and ``round(credit_e * W)`` on E for the W
    (:data:`SEEN_UNKNOWN`) cells of each column / row (W cells are also counted as U)."""
    window = n + 2 * pad
    wx = np.zeros(window, dtype=np.int64)
    wy = np.zeros(window, dtype=np.int64)
    for j in range(window):
        for ch in range(3):
            hx[j, ch, node] = 0
            hy[j, ch, node] = 0
    for r in range(window):
        for c in range(window):
            v = states[r, c]
            ch = 0 if v == 100 else (1 if v == 0 else 2)
            if pad <= r < pad + n:
                hx[c, ch, node] += 1
                if v == SEEN_UNKNOWN:
                    wx[c] += 1
            if pad <= c < pad + n:
                hy[r, ch, node] += 1
                if v == SEEN_UNKNOWN:
                    wy[r] += 1
    if credit_o > 0.0 or credit_e > 0.0:
        for j in range(window):
            hx[j, 0, node] += int(math.floor(credit_o * wx[j] + 0.5))
            hx[j, 1, node] += int(math.floor(credit_e * wx[j] + 0.5))
            hy[j, 0, node] += int(math.floor(credit_o * wy[j] + 0.5))
            hy[j, 1, node] += int(math.floor(credit_e * wy[j] + 0.5))


@njit_parallel
def _node_histograms(
    occ: np.ndarray,
    node_cell: np.ndarray,
    n: int,
    pad: int,
    n_rays: int,
    range_cells: float,
    through_unknown: bool,
    credit_o: float,
    credit_e: float,
    hx: np.ndarray,
    hy: np.ndarray,
) -> None:
    """Expected padded histograms of every node (node_cell int64 (N, 2): row, col of its corner)."""
    window = n + 2 * pad
    for node in prange(node_cell.shape[0]):
        states = np.empty((window, window), dtype=np.int8)
        _visible_window(
            occ, float(node_cell[node, 1]), float(node_cell[node, 0]), window, n_rays, range_cells,
            through_unknown, states,
        )
        _window_histograms(states, n, pad, node, credit_o, credit_e, hx, hy)


@njit
def _clear_lattice(
    occ: np.ndarray, rows: np.ndarray, cols: np.ndarray, clearance_cells: float, ok: np.ndarray
) -> None:
    """ok[i, j] = every cell with centre within clearance of corner (rows[i], cols[j]) is free."""
    h, w = occ.shape
    reach = int(math.ceil(clearance_cells)) + 1
    for i in range(rows.shape[0]):
        for j in range(cols.shape[0]):
            r0 = rows[i]
            c0 = cols[j]
            good = True
            for r in range(r0 - reach, r0 + reach):
                if not good:
                    break
                for c in range(c0 - reach, c0 + reach):
                    dy = r + 0.5 - r0
                    dx = c + 0.5 - c0
                    if dx * dx + dy * dy > clearance_cells * clearance_cells and not (
                        abs(dx) <= 0.5 and abs(dy) <= 0.5
                    ):
                        continue
                    if r < 0 or c < 0 or r >= h or c >= w or occ[r, c] != 0:
                        good = False
                        break
            ok[i, j] = good


# ------------------------------------------------------------------------------------------ building


def resample_occupancy(grid: GridMap, resolution_m: float) -> tuple[np.ndarray, float, float]:
    """The map at ``resolution_m`` (int8 (H, W) 100/0/-1) and its origin; occupied wins, then unknown.

    If the map's cells are an integer fraction of ``resolution_m`` they are pooled exactly; otherwise each
    coarse cell takes the most severe state among the fine cells whose centres fall inside it.
    """
    occ = grid.occupancy
    factor = resolution_m / grid.resolution_m
    f = int(round(factor))
    h_out = int(math.ceil(grid.height * grid.resolution_m / resolution_m - 1e-9))
    w_out = int(math.ceil(grid.width * grid.resolution_m / resolution_m - 1e-9))
    if f >= 1 and abs(factor - f) < 1e-6:
        padded = np.full((h_out * f, w_out * f), UNKNOWN, dtype=np.int8)
        padded[: grid.height, : grid.width] = occ
        blocks = padded.reshape(h_out, f, w_out, f)
        any_occ = (blocks == OCCUPIED).any(axis=(1, 3))
        any_unknown = (blocks == UNKNOWN).any(axis=(1, 3))
    else:
        rr = (np.arange(grid.height) + 0.5) * grid.resolution_m / resolution_m
        cc = (np.arange(grid.width) + 0.5) * grid.resolution_m / resolution_m
        ri = np.minimum(rr.astype(np.int64), h_out - 1)
        ci = np.minimum(cc.astype(np.int64), w_out - 1)
        any_occ = np.zeros((h_out, w_out), dtype=bool)
        any_unknown = np.zeros((h_out, w_out), dtype=bool)
        seen = np.zeros((h_out, w_out), dtype=bool)
        rg, cg = np.meshgrid(ri, ci, indexing="ij")
        np.logical_or.at(any_occ, (rg, cg), occ == OCCUPIED)
        np.logical_or.at(any_unknown, (rg, cg), occ == UNKNOWN)
        np.logical_or.at(seen, (rg, cg), True)
        any_unknown |= ~seen
    out = np.full((h_out, w_out), FREE, dtype=np.int8)
    out[any_unknown] = UNKNOWN
    out[any_occ] = OCCUPIED
    return out, grid.origin_x_m, grid.origin_y_m


def cache_dir() -> Path:
    """``$HISTLOC_CACHE`` or ``~/.cache/histloc``."""
    env = os.environ.get("HISTLOC_CACHE")
    return Path(env) if env else Path.home() / ".cache" / "histloc"


def cache_path(key: str) -> Path:
    """The cache file of the hybrid map with key ``key``: a zip of zstd-compressed ``.npy`` arrays and a
    ``meta.json`` (zstd instead of the zip's own deflate: about as small, loads ~4x faster)."""
    return cache_dir() / f"hybrid_map_{key}.zip"


def build_hybrid_map(
    grid: GridMap,
    config: object,
    *,
    range_max_m: float | None = None,
    use_cache: bool | None = None,
) -> HybridMap:
    """Build (or load from the cache) the hybrid map of ``grid`` for a :class:`LocalizerConfig`.

    ``range_max_m`` overrides the visibility range when the config leaves it open (the sonar's maximum
    range from the log); default 5 m, the Pioneer sonar's.
    """
    from histloc_cli.localize.config import LocalizerConfig

    if not isinstance(config, LocalizerConfig):
        raise TypeError("config must be a LocalizerConfig")
    hm = config.hybrid_map
    rng = hm.range_max_m if hm.range_max_m is not None else (range_max_m if range_max_m is not None else 5.0)
    params = HybridMapParams(
        resolution_m=float(config.local_grid.resolution_m),
        size_cells=int(config.local_grid.size_cells),
        pad_cells=int(hm.pad_cells),
        node_spacing_m=float(hm.node_spacing_m),
        node_clearance_m=float(hm.node_clearance_m),
        visibility_rays=int(hm.visibility_rays),
        range_max_m=float(rng),
        through_unknown=bool(hm.through_unknown),
        unknown_credit_occupied=float(hm.unknown_credit_occupied),
        unknown_credit_free=float(hm.unknown_credit_free),
    )
    cached = hm.cache if use_cache is None else use_cache
    return build_hybrid_map_from_params(grid, params, use_cache=cached)


def build_hybrid_map_from_params(
    grid: GridMap, params: HybridMapParams, *, use_cache: bool = True
) -> HybridMap:
    """As :func:`build_hybrid_map`, from explicit parameters."""
    key = params.key(grid.digest())
    path = cache_path(key)
    if use_cache and path.is_file():
        loaded = _load(path, params, key)
        if loaded is not None:
            return loaded
    hmap = _build(grid, params, key)
    if use_cache:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            _save(hmap, path)
        except (OSError, OutputError):
            pass  # an unwritable (read-only, full) cache only costs time
    return hmap


#: Nodes per call of the (parallel) node-histogram kernel while building: small enough for a progress
#: line that moves about every second on the paper's map, large enough that both cores stay busy.
BUILD_CHUNK_NODES = 512


def _all_node_histograms(
    occ: np.ndarray, node_cell: np.ndarray, params: HybridMapParams, hx: np.ndarray, hy: np.ndarray
) -> None:
    """Fill ``hx``, ``hy`` ``int16 (L, 3, N)`` for every node, :data:`BUILD_CHUNK_NODES` nodes per kernel
    call. Each node's histograms depend on that node only, so the chunks give the same numbers as one
    call; every chunk is a fresh C-contiguous array (one kernel signature). On a terminal under the
    ``histloc`` command a status line says what is being built and how far it is."""
    n_nodes = int(node_cell.shape[0])
    if n_nodes == 0:
        return
    length = hx.shape[0]
    report = _BuildProgress(n_nodes)
    for a in range(0, n_nodes, BUILD_CHUNK_NODES):
        b = min(n_nodes, a + BUILD_CHUNK_NODES)
        cx = np.zeros((length, 3, b - a), dtype=np.int16)
        cy = np.zeros((length, 3, b - a), dtype=np.int16)
        _node_histograms(
            occ,
            np.ascontiguousarray(node_cell[a:b]),
            params.size_cells,
            params.pad_cells,
            params.visibility_rays,
            params.range_max_m / params.resolution_m,
            params.through_unknown,
            params.unknown_credit_occupied,
            params.unknown_credit_free,
            cx,
            cy,
        )
        hx[:, :, a:b] = cx
        hy[:, :, a:b] = cy
        report(b)
    report.done()


class _BuildProgress:
    """``histloc: building the hybrid map (cached afterwards): k/N nodes, T s`` on stderr, only on a
    terminal under the ``histloc`` command (``HISTLOC_COMPILE_NOTICE=1``, set by its entry point), not
    in CI."""

    def __init__(self, n_nodes: int) -> None:
        ci = os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no")
        self._on = os.environ.get("HISTLOC_COMPILE_NOTICE") == "1" and not ci and sys.stderr.isatty()
        self._n = n_nodes
        self._t0 = time.monotonic()
        # short enough for an 80-column terminal, so the carriage return rewrites one line
        self._what = "histloc: building the hybrid map (cached afterwards)"

    def __call__(self, done: int) -> None:
        if self._on:
            elapsed_s = time.monotonic() - self._t0
            sys.stderr.write(f"\r\x1b[K{self._what}: {done}/{self._n} nodes, {elapsed_s:.0f} s")
            sys.stderr.flush()

    def done(self) -> None:
        if self._on:
            sys.stderr.write("\n")
            sys.stderr.flush()


def _build(grid: GridMap, params: HybridMapParams, key: str) -> HybridMap:
    occ, ox, oy = resample_occupancy(grid, params.resolution_m)
    res = params.resolution_m
    k = max(1, int(round(params.node_spacing_m / res)))
    spacing = k * res
    rows = np.arange(k // 2 + 1, occ.shape[0], k, dtype=np.int64)
    cols = np.arange(k // 2 + 1, occ.shape[1], k, dtype=np.int64)
    ok = np.zeros((rows.size, cols.size), dtype=np.bool_)
    if rows.size and cols.size:
        _clear_lattice(occ, rows, cols, max(params.node_clearance_m / res, 0.5), ok)
    lattice_index = np.full(ok.shape, -1, dtype=np.int32)
    ri, ci = np.nonzero(ok)
    lattice_index[ri, ci] = np.arange(ri.size, dtype=np.int32)
    node_cell = np.stack([rows[ri], cols[ci]], axis=1).astype(np.int64).reshape(-1, 2)
    node_xy = np.stack([ox + node_cell[:, 1] * res, oy + node_cell[:, 0] * res], axis=1).reshape(-1, 2)
    length = params.size_cells + 2 * params.pad_cells
    hx = np.zeros((length, 3, node_cell.shape[0]), dtype=np.int16)
    hy = np.zeros((length, 3, node_cell.shape[0]), dtype=np.int16)
    _all_node_histograms(np.ascontiguousarray(occ), node_cell, params, hx, hy)
    lattice_origin = (
        ox + float(cols[0]) * res if cols.size else ox,
        oy + float(rows[0]) * res if rows.size else oy,
    )
    return HybridMap(
        params=HybridMapParams(**{**params.__dict__, "node_spacing_m": spacing})
        if spacing != params.node_spacing_m
        else params,
        occupancy=occ,
        origin_x_m=ox,
        origin_y_m=oy,
        node_xy_m=node_xy,
        node_cell=node_cell,
        lattice_index=lattice_index,
        lattice_origin_m=lattice_origin,
        hx=hx,
        hy=hy,
        key=key,
    )


_ARRAYS = ("occupancy", "node_xy_m", "node_cell", "lattice_index", "hx", "hy")


def _content_checksum(arrays: dict[str, np.ndarray], meta: dict[str, object]) -> str:
    """sha256 (hex) over every array's dtype, shape and bytes and the metadata (without the checksum):
    an edited or damaged cache entry no longer matches it and is rebuilt (issue 11: zeroed histograms in
    a cache file were trusted and gave an 8 m error)."""
    h = hashlib.sha256()
    for name in _ARRAYS:
        arr = np.ascontiguousarray(arrays[name])
        h.update(f"{name}:{arr.dtype.str}:{arr.shape};".encode())
        h.update(arr.tobytes())
    h.update(json.dumps({k: v for k, v in meta.items() if k != "checksum"}, sort_keys=True).encode())
    return h.hexdigest()


def _consistent(arrays: dict[str, np.ndarray], params: HybridMapParams) -> bool:
    """Shapes, dtypes and index ranges the compiled kernels rely on (they do not bounds-check): a cache
    file that passes its checksum but was written wrong must still not crash ``localize``."""
    occ, xy, cell = arrays["occupancy"], arrays["node_xy_m"], arrays["node_cell"]
    lat, hx, hy = arrays["lattice_index"], arrays["hx"], arrays["hy"]
    n = xy.shape[0] if xy.ndim == 2 else -1
    length = params.size_cells + 2 * params.pad_cells
    if not (
        occ.dtype == np.int8 and occ.ndim == 2 and xy.dtype == np.float64 and xy.shape == (n, 2)
        and cell.dtype == np.int64 and cell.shape == (n, 2) and lat.dtype == np.int32 and lat.ndim == 2
        and hx.dtype == np.int16 and hx.shape == (length, 3, n)
        and hy.dtype == np.int16 and hy.shape == hx.shape
    ):
        return False
    if lat.size and (int(lat.min()) < -1 or int(lat.max()) >= n):
        return False
    if n and (int(cell.min()) < 0 or int(cell[:, 0].max()) >= occ.shape[0]
              or int(cell[:, 1].max()) >= occ.shape[1]):
        return False
    return bool(np.isfinite(xy).all()) and bool((hx >= 0).all() and (hy >= 0).all())


def _save(hmap: HybridMap, path: Path) -> None:
    buf = io.BytesIO()
    meta_dict: dict[str, object] = {
        "params": hmap.params.__dict__,
        "origin": [hmap.origin_x_m, hmap.origin_y_m],
        "lattice_origin": list(hmap.lattice_origin_m),
        "key": hmap.key,
    }
    meta_dict["checksum"] = _content_checksum({name: getattr(hmap, name) for name in _ARRAYS}, meta_dict)
    meta = json.dumps(meta_dict)
    # fixed member order and timestamps: same map + parameters = same bytes
    zc = zstandard.ZstdCompressor(level=3)
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_STORED) as zf:
        for name in _ARRAYS:
            arr_buf = io.BytesIO()
            np.save(arr_buf, np.ascontiguousarray(getattr(hmap, name)), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy.zst", date_time=(1980, 1, 1, 0, 0, 0))
            zf.writestr(info, zc.compress(arr_buf.getvalue()))
        zf.writestr(zipfile.ZipInfo("meta.json", date_time=(1980, 1, 1, 0, 0, 0)), meta)
    atomic_write_bytes(path, buf.getvalue())


def _load(path: Path, params: HybridMapParams, key: str) -> HybridMap | None:
    try:
        zd = zstandard.ZstdDecompressor()
        with zipfile.ZipFile(path) as zf:
            meta = json.loads(zf.read("meta.json"))
            arrays = {
                name: np.load(io.BytesIO(zd.decompress(zf.read(f"{name}.npy.zst"))), allow_pickle=False)
                for name in _ARRAYS
            }
        if meta.get("key") != key or meta.get("checksum") != _content_checksum(arrays, meta):
            return None  # another build, or an edited / damaged entry: rebuilt (and rewritten)
        stored = HybridMapParams(**meta["params"])
        if not _consistent(arrays, stored):
            return None
        return HybridMap(
            params=stored,
            occupancy=arrays["occupancy"],
            origin_x_m=float(meta["origin"][0]),
            origin_y_m=float(meta["origin"][1]),
            node_xy_m=arrays["node_xy_m"],
            node_cell=arrays["node_cell"],
            lattice_index=arrays["lattice_index"],
            lattice_origin_m=(float(meta["lattice_origin"][0]), float(meta["lattice_origin"][1])),
            hx=arrays["hx"],
            hy=arrays["hy"],
            key=key,
        )
    except (
        OSError,
        KeyError,
        ValueError,
        zipfile.BadZipFile,
        json.JSONDecodeError,
        TypeError,
        zstandard.ZstdError,
    ):
        return None  # a damaged cache entry is rebuilt


def expected_window(
    hmap: HybridMap, x_m: float, y_m: float, *, window: int, n_rays: int | None = None
) -> np.ndarray:
    """Visibility states int8 (window, window) the map predicts around (x, y) [m] (centred there)."""
    res = hmap.params.resolution_m
    states = np.empty((window, window), dtype=np.int8)
    _visible_window(
        hmap.occupancy,
        (x_m - hmap.origin_x_m) / res,
        (y_m - hmap.origin_y_m) / res,
        int(window),
        int(n_rays or hmap.params.visibility_rays),
        hmap.params.range_max_m / res,
        hmap.params.through_unknown,
        states,
    )
    return states


def expected_histograms(
    hmap: HybridMap, x_m: float, y_m: float, *, n: int, pad: int
) -> tuple[np.ndarray, np.ndarray]:
    """Padded x/y histograms int16 (n + 2 pad, 3, 1) ray cast from (x, y) [m] itself (not from a node)."""
    window = n + 2 * pad
    states = expected_window(hmap, x_m, y_m, window=window)
    hx = np.empty((window, 3, 1), dtype=np.int16)
    hy = np.empty((window, 3, 1), dtype=np.int16)
    p = hmap.params
    _window_histograms(states, n, pad, 0, p.unknown_credit_occupied, p.unknown_credit_free, hx, hy)
    return hx, hy
