"""Plain-Python twins of the recorded-log kernels (``histloc_cli.recorded``), and CARMEN log snippets.

:func:`naive_count_beams` is the twin of :func:`histloc_cli.recorded.mapping.count_beams`: instead of
walking the grid, it tests every cell of a beam's bounding box for an intersection of the segment with
the cell's square (Liang-Barsky clipping), so it shares no logic with the traversal.
"""

from __future__ import annotations

import math

import numpy as np


def _segment_hits_box(
    px: float, py: float, qx: float, qy: float, x0: float, y0: float, x1: float, y1: float
) -> bool:
    """Whether segment p-q meets the open box (x0, x1) x (y0, y1) with positive length (Liang-Barsky)."""
    t0, t1 = 0.0, 1.0
    dx, dy = qx - px, qy - py
    for p, q in ((-dx, px - x0), (dx, x1 - px), (-dy, py - y0), (dy, y1 - py)):
        if p == 0.0:
            if q <= 0.0:
                return False
            continue
        r = q / p
        if p < 0.0:
            t0 = max(t0, r)
        else:
            t1 = min(t1, r)
        if t0 >= t1:
            return False
    return t1 - t0 > 1e-12


def naive_count_beams(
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
    """``(free, occ)`` counts: every cell the segment passes through except the endpoint's cell +1 free,
    the endpoint's cell +1 occupied (cells outside ``shape`` ignored)."""
    h, w = shape
    free = np.zeros(shape, dtype=np.int32)
    occ = np.zeros(shape, dtype=np.int32)
    for a, b, c, d in zip(x0.tolist(), y0.tolist(), x1.tolist(), y1.tolist(), strict=True):
        px, py = (a - origin_x_m) / resolution_m, (b - origin_y_m) / resolution_m
        qx, qy = (c - origin_x_m) / resolution_m, (d - origin_y_m) / resolution_m
        ex, ey = math.floor(qx), math.floor(qy)
        for cy in range(math.floor(min(py, qy)), math.floor(max(py, qy)) + 1):
            for cx in range(math.floor(min(px, qx)), math.floor(max(px, qx)) + 1):
                if (cx, cy) == (ex, ey):
                    continue
                start_cell = (cx, cy) == (math.floor(px), math.floor(py))
                if (start_cell or _segment_hits_box(px, py, qx, qy, cx, cy, cx + 1, cy + 1)) and (
                    0 <= cx < w and 0 <= cy < h
                ):
                    free[cy, cx] += 1
        if 0 <= ex < w and 0 <= ey < h:
            occ[ey, ex] += 1
    return free, occ


# ------------------------------------------------------------------------------------ CARMEN snippets


def odom_line(x: float, y: float, theta: float, stamp: str, tv: float = 0.0, rv: float = 0.0) -> str:
    return f"ODOM {x:.6f} {y:.6f} {theta:.6f} {tv:.6f} {rv:.6f} 0.000000 {stamp} testhost 0.0"


def flaser_line(
    ranges: np.ndarray,
    laser: tuple[float, float, float],
    robot: tuple[float, float, float],
    stamp: str,
    kind: str = "FLASER",
) -> str:
    r = " ".join(f"{v:.2f}" for v in ranges)
    lp = " ".join(f"{v:.6f}" for v in laser)
    rp = " ".join(f"{v:.6f}" for v in robot)
    return f"{kind} {len(ranges)} {r} {lp} {rp} {stamp} testhost 0.0"


def robotlaser_line(
    ranges: np.ndarray,
    laser: tuple[float, float, float],
    robot: tuple[float, float, float],
    stamp: str,
    *,
    start_angle: float = -math.pi / 2,
    fov: float = math.pi,
    res: float = math.pi / 180,
    max_range: float = 50.0,
    kind: str = "ROBOTLASER1",
) -> str:
    r = " ".join(f"{v:.3f}" for v in ranges)
    lp = " ".join(f"{v:.6f}" for v in laser)
    rp = " ".join(f"{v:.6f}" for v in robot)
    return (
        f"{kind} 0 {start_angle:.6f} {fov:.6f} {res:.6f} {max_range:.2f} 0.01 0 {len(ranges)} {r} 0 "
        f"{lp} {rp} 0.0 0.0 0.3 0.2 0.0 {stamp} testhost 0.0"
    )


def rawlaser_line(ranges: np.ndarray, stamp: str, *, kind: str = "RAWLASER1", max_range: float = 50.0) -> str:
    r = " ".join(f"{v:.3f}" for v in ranges)
    return (
        f"{kind} 0 {-math.pi / 2:.6f} {math.pi:.6f} {math.pi / 180:.6f} {max_range:.2f} 0.01 0 "
        f"{len(ranges)} {r} 2 7 8 {stamp} testhost 0.0"
    )
