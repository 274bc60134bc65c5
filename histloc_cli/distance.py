"""Exact Euclidean distance transforms on occupancy grids, shared by every stage that needs distances to
obstacles (the simulator's clearance and navigation cost, the MCL baseline's likelihood field).

Felzenszwalb & Huttenlocher, "Distance Transforms of Sampled Functions" (Theory of Computing 8, 2012): the
1-D squared transform is the lower envelope of parabolas; the 2-D one is two passes, columns then rows.
Squared distances between cell centres are integers, so the result is exact (tested against brute force).
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.jit import njit

_EDT_FAR = 1e18  # "no obstacle" in the squared distance transform (finite, so parabola maths stays exact)


@njit
def _edt_1d(f: np.ndarray, d: np.ndarray, v: np.ndarray, z: np.ndarray) -> None:
    """1-D squared distance transform of sampled function ``f`` (float64 (n,)) into ``d`` (float64 (n,)):
    ``d[q] = min_p (q - p)^2 + f[p]`` (Felzenszwalb & Huttenlocher 2012, lower envelope of parabolas).
    ``v`` int64 (n,) and ``z`` float64 (n + 1,) are work space."""
    n = f.shape[0]
    k = 0
    v[0] = 0
    z[0] = -math.inf
    z[1] = math.inf
    for q in range(1, n):
        p = v[k]
        s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        while s <= z[k]:  # z[0] = -inf ends the loop
            k -= 1
            p = v[k]
            s = ((f[q] + q * q) - (f[p] + p * p)) / (2.0 * q - 2.0 * p)
        k += 1
        v[k] = q
        z[k] = s
        z[k + 1] = math.inf
    k = 0
    for q in range(n):
        while z[k + 1] < q:
            k += 1
        p = v[k]
        d[q] = (q - p) * (q - p) + f[p]


@njit
def squared_distance_transform(occupied: np.ndarray) -> np.ndarray:
    """Squared Euclidean distance [cells^2] from each cell centre to the nearest occupied cell centre.

    ``occupied``: uint8 (H, W), nonzero = obstacle. Returns float64 (H, W); cells with no obstacle
    anywhere get ``inf``. Exact (two passes of :func:`_edt_1d`, columns then rows).
    """
    h, w = occupied.shape
    n = max(h, w)
    f = np.empty(n)
    d = np.empty(n)
    v = np.empty(n, dtype=np.int64)
    z = np.empty(n + 1)
    cols = np.empty((h, w))
    for c in range(w):
        for r in range(h):
            f[r] = 0.0 if occupied[r, c] else _EDT_FAR
        _edt_1d(f[:h], d[:h], v, z)
        for r in range(h):
            cols[r, c] = d[r]
    out = np.empty((h, w))
    for r in range(h):
        for c in range(w):
            f[c] = cols[r, c]
        _edt_1d(f[:w], d[:w], v, z)
        for c in range(w):
            out[r, c] = d[c] if d[c] < 0.5 * _EDT_FAR else math.inf
    return out


def distance_to_obstacle_m(occupied: np.ndarray, resolution_m: float) -> np.ndarray:
    """float64 (H, W): distance [m] from each cell centre to the nearest occupied cell centre
    (``occupied`` bool or uint8 (H, W)); ``inf`` if there is no obstacle."""
    occ = np.ascontiguousarray(occupied, dtype=np.uint8)
    if occ.ndim != 2 or occ.size == 0:
        raise ValueError(f"occupied must be a non-empty 2-D array, got shape {occ.shape}")
    return np.sqrt(squared_distance_transform(occ)) * resolution_m
