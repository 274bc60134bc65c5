"""§2: x/y histograms of a local grid and their match score (eq. 1) over translations.

An x-histogram holds, for each column j of a grid, the number of occupied, empty and unknown cells
(O_j, E_j, U_j); a y-histogram the same per row. Layout: ``int32 (length, 3)`` with channel 0 = O,
1 = E, 2 = U.

The hybrid map stores each node's histograms *padded*: the node's window is ``n + 2 pad`` cells wide
along the histogram axis, so the current histogram (length n) can be translated by any shift
``s in [-pad, pad]`` and still overlap fully. Stored node histograms are ``int16 (n + 2 pad, 3, N)``,
nodes innermost, so the matching kernel's inner loop runs over nodes contiguously and vectorizes
(measured in ``bench/bench_localize.py``).

Eq. 1 with current histogram H and node histogram G, robot at ``node + s`` cells along the axis::

    M(s) = SCALE * sum_j [min(O^G_{j+pad+s}, O^H_j) + min(E^G_{j+pad+s}, E^H_j) + min(U^G_{j+pad+s}, U^H_j)]
"""

from __future__ import annotations

import math

import numpy as np
from numba import prange

from histloc_cli.jit import njit, njit_parallel


@njit
def _xy_histograms(states: np.ndarray, hx: np.ndarray, hy: np.ndarray) -> None:
    """Fill hx (int32 (w, 3), per column) and hy (int32 (h, 3), per row) from states int8 (h, w)."""
    h, w = states.shape
    hx[:, :] = 0
    hy[:, :] = 0
    for r in range(h):
        for c in range(w):
            v = states[r, c]
            ch = 0 if v == 100 else (1 if v == 0 else 2)
            hx[c, ch] += 1
            hy[r, ch] += 1


def xy_histograms(states: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x- and y-histograms (§2, Fig. 1) of a grid of states int8 (h, w) with values 100/0/-1.

    Returns ``hx`` int32 (w, 3) (counts per column) and ``hy`` int32 (h, 3) (counts per row).
    """
    if states.ndim != 2 or states.dtype != np.int8:
        raise ValueError(f"states must be int8 (h, w), got {states.dtype} {states.shape}")
    hx = np.empty((states.shape[1], 3), dtype=np.int32)
    hy = np.empty((states.shape[0], 3), dtype=np.int32)
    _xy_histograms(np.ascontiguousarray(states), hx, hy)
    return hx, hy


@njit
def _match_all_serial(
    node_h: np.ndarray, cur_h: np.ndarray, pad: int, max_shift: int, out: np.ndarray
) -> None:
    """Eq. 1 (without SCALE) for every node and shift: out int32 (2 max_shift + 1, N).

    ``node_h`` int16 (n + 2 pad, 3, N), ``cur_h`` int32 (n, 3); all counts >= 0.
    """
    n = cur_h.shape[0]
    n_nodes = node_h.shape[2]
    for si in range(2 * max_shift + 1):
        base = pad - max_shift + si
        acc = out[si]
        acc[:] = 0
        for j in range(n):
            for ch in range(3):
                a = np.int16(cur_h[j, ch])
                if a == 0:
                    continue  # counts are >= 0: min(b, 0) = 0 (skips zero-weight channels, empty columns)
                row = node_h[base + j, ch]
                for m in range(n_nodes):
                    b = row[m]
                    acc[m] += b if b < a else a


@njit
def _match_all_serial16(
    node_h: np.ndarray, cur_h: np.ndarray, pad: int, max_shift: int, out: np.ndarray
) -> None:
    """As :func:`_match_all_serial`, summing in int16 (twice the SIMD lanes of int32).

    Exact only when ``cur_h.sum() <= INT16_MAX``: every partial sum of eq. 1 is at most the sum of the
    current histogram (min(b, a) <= a), so no partial sum overflows. The caller checks that.
    """
    n = cur_h.shape[0]
    n_nodes = node_h.shape[2]
    acc = np.empty(n_nodes, dtype=np.int16)
    for si in range(2 * max_shift + 1):
        base = pad - max_shift + si
        acc[:] = 0
        for j in range(n):
            for ch in range(3):
                a = np.int16(cur_h[j, ch])
                if a == 0:
                    continue
                row = node_h[base + j, ch]
                for m in range(n_nodes):
                    b = row[m]
                    acc[m] += b if b < a else a
        for m in range(n_nodes):
            out[si, m] = acc[m]


INT16_MAX = 32767


@njit_parallel
def _match_all_parallel(
    node_h: np.ndarray, cur_h: np.ndarray, pad: int, max_shift: int, out: np.ndarray
) -> None:
    """As :func:`_match_all_serial`, shifts spread over threads."""
    n = cur_h.shape[0]
    n_nodes = node_h.shape[2]
    for si in prange(2 * max_shift + 1):
        base = pad - max_shift + si
        for m in range(n_nodes):
            out[si, m] = 0
        for j in range(n):
            for ch in range(3):
                a = np.int16(cur_h[j, ch])
                if a == 0:
                    continue
                for m in range(n_nodes):
                    b = node_h[base + j, ch, m]
                    out[si, m] += b if b < a else a


def match_all_nodes(
    node_h: np.ndarray, cur_h: np.ndarray, *, pad: int, max_shift: int, parallel: bool = False
) -> np.ndarray:
    """Eq. 1 match counts (before SCALE) of one current histogram against every node.

    ``node_h`` int16 (n + 2 pad, 3, N), ``cur_h`` int32 (n, 3); returns int32 (2 max_shift + 1, N),
    row ``s + max_shift`` for the robot at ``node + s`` cells along the axis.
    """
    if node_h.ndim != 3 or node_h.shape[1] != 3 or node_h.dtype != np.int16:
        raise ValueError(f"node_h must be int16 (L, 3, N), got {node_h.dtype} {node_h.shape}")
    n = cur_h.shape[0]
    if cur_h.shape != (n, 3):
        raise ValueError(f"cur_h must be (n, 3), got {cur_h.shape}")
    if node_h.shape[0] != n + 2 * pad:
        raise ValueError(f"node_h length {node_h.shape[0]} != n + 2 pad = {n + 2 * pad}")
    if not 0 <= max_shift <= pad:
        raise ValueError(f"max_shift must be in [0, pad={pad}], got {max_shift}")
    out = np.empty((2 * max_shift + 1, node_h.shape[2]), dtype=np.int32)
    cur = np.ascontiguousarray(cur_h, dtype=np.int32)
    if cur.size and int(cur.min()) < 0:
        raise ValueError("cur_h counts must be >= 0")
    if parallel:
        kernel = _match_all_parallel
    elif int(cur.sum()) <= INT16_MAX:
        # exact in int16 (see the kernel); the default 60-cell grid sums to <= 7200 with weights (1, 1, 0).
        # random histograms, 2709 nodes x +-5 shifts, U weight 0: 0.28 -> 0.15 ms per axis (median of 200)
        kernel = _match_all_serial16
    else:
        kernel = _match_all_serial
    kernel(node_h, cur, int(pad), int(max_shift), out)
    return out


@njit
def _match_window(
    node_h: np.ndarray, node: int, cur_h: np.ndarray, pad: int, s_lo: int, s_hi: int, out: np.ndarray
) -> None:
    """Eq. 1 counts of node ``node`` for shifts s_lo..s_hi (inclusive): out int32 (s_hi - s_lo + 1,)."""
    n = cur_h.shape[0]
    for si in range(s_hi - s_lo + 1):
        base = pad + s_lo + si
        acc = np.int32(0)
        for j in range(n):
            for ch in range(3):
                a = np.int32(cur_h[j, ch])
                if a == 0:
                    continue
                b = np.int32(node_h[base + j, ch, node])
                acc += b if b < a else a
        out[si] = acc


def match_window(
    node_h: np.ndarray, node: int, cur_h: np.ndarray, *, pad: int, s_lo: int, s_hi: int
) -> np.ndarray:
    """Eq. 1 counts (before SCALE) of one node for shifts ``s_lo..s_hi`` [cells]: int32 (s_hi - s_lo + 1,)."""
    if not -pad <= s_lo <= s_hi <= pad:
        raise ValueError(f"shifts must satisfy -pad <= s_lo <= s_hi <= pad, got {s_lo}, {s_hi}, pad {pad}")
    if not 0 <= node < node_h.shape[2]:
        raise ValueError(f"node index {node} out of range")
    out = np.empty(s_hi - s_lo + 1, dtype=np.int32)
    _match_window(
        node_h, int(node), np.ascontiguousarray(cur_h, dtype=np.int32), int(pad), int(s_lo), int(s_hi), out
    )
    return out


@njit
def _best_shift(scores: np.ndarray, subcell: bool, best: np.ndarray, pos: np.ndarray) -> None:
    """Per column of scores (S, N) (any int/float): best value and its index, refined by a parabola.

    The parabola through the best score and its two neighbours gives the sub-cell offset
    delta = (l - r) / (2 (l - 2 m + r)), clipped to +-0.5, only where it opens downwards; the first of
    equal maxima wins (like ``np.argmax``).
    """
    n_s, n = scores.shape
    # rows outer, columns inner (scores are row-major): the same comparisons as a per-column scan, in the
    # same order per column, on contiguous memory (random int32 (11, 2709): 35 -> 11 us, median of 300)
    idx = np.zeros(n, dtype=np.int64)
    top = scores[0].copy()
    for s in range(1, n_s):
        row = scores[s]
        for m in range(n):
            if row[m] > top[m]:
                top[m] = row[m]
                idx[m] = s
    for m in range(n):
        i = idx[m]
        b = top[m]
        best[m] = b
        p = float(i)
        if subcell and n_s >= 3 and 0 < i < n_s - 1:
            left = float(scores[i - 1, m])
            right = float(scores[i + 1, m])
            denom = left - 2.0 * float(b) + right
            if denom < 0.0:
                p += min(max(0.5 * (left - right) / denom, -0.5), 0.5)
        pos[m] = p


def best_shift(scores: np.ndarray, *, subcell: bool) -> tuple[np.ndarray, np.ndarray]:
    """Best score and its shift index along axis 0 of ``scores`` (S, N) (or (S,)).

    With ``subcell``, the index is refined by a parabola through the best score and its two neighbours
    (clipped to +-0.5). Returns (best float64 (N,), index float64 (N,)).
    """
    sc = scores if scores.ndim == 2 else scores[:, None]
    if sc.ndim != 2 or sc.shape[0] < 1:
        raise ValueError(f"scores must be (S, N) or (S,) with S >= 1, got {scores.shape}")
    best = np.empty(sc.shape[1], dtype=np.float64)
    pos = np.empty(sc.shape[1], dtype=np.float64)
    _best_shift(np.ascontiguousarray(sc), bool(subcell), best, pos)
    return best, pos


@njit
def _axis_match(
    node_h: np.ndarray,
    node: int,
    cur_h: np.ndarray,
    pad: int,
    c: int,
    half: int,
    subcell: bool,
    kappa: float,
    res_m: float,
    sigma_min_m: float,
    sigma_max_m: float,
    spread_max_m: float,
    out: np.ndarray,
) -> None:
    """Eq. 1 of one node along one axis over the validation window ``[c - half, c + half]`` (clipped to
    ``[-pad, pad]``, c clipped first) and what the tracking update needs from it, into out float64 (4,):

    0. the best shift [cells from the node] (first maximum, parabola-refined with ``subcell``);
    1. the best count M*; 2. the count at the predicted shift c;
    3. the Laplace std [m] of (M / M*)^kappa at the peak: res / sqrt(kappa (2 M* - M_l - M_r) / M*),
       clamped to [sigma_min_m, sigma_max_m]; sigma_max_m if the peak is on the window border or flat.
       With ``spread_max_m`` > 0 at least the spread of w_s = (M_s / M*)^kappa over the window about the
       best shift, res sqrt(sum w_s (s - s*)^2 / sum w_s), capped at spread_max_m: a curve with a sharp
       local peak but other shifts nearly as good (a corridor seen along its length) is as unsure as it
       is wide.
    """
    c = min(max(c, -pad), pad)
    lo = max(c - half, -pad)
    hi = min(c + half, pad)
    n_s = hi - lo + 1
    scores = np.empty(n_s, dtype=np.int32)
    n = cur_h.shape[0]
    for si in range(n_s):
        base = pad + lo + si
        acc = np.int32(0)
        for j in range(n):
            for ch in range(3):
                a = np.int32(cur_h[j, ch])
                if a == 0:
                    continue
                b = np.int32(node_h[base + j, ch, node])
                acc += b if b < a else a
        scores[si] = acc
    i = 0
    b = scores[0]
    for s in range(1, n_s):
        if scores[s] > b:
            b = scores[s]
            i = s
    p = float(i)
    if subcell and n_s >= 3 and 0 < i < n_s - 1:
        denom = float(scores[i - 1]) - 2.0 * float(b) + float(scores[i + 1])
        if denom < 0.0:
            p += min(max(0.5 * (float(scores[i - 1]) - float(scores[i + 1])) / denom, -0.5), 0.5)
    out[0] = lo + p
    out[1] = float(b)
    out[2] = float(scores[c - lo])
    sigma = sigma_max_m
    if 0 < i < n_s - 1:
        mid = float(b)
        curv = kappa * (2.0 * mid - float(scores[i - 1]) - float(scores[i + 1])) / max(mid, 1.0)
        if curv > 0.0:
            sigma = min(max(res_m / math.sqrt(curv), sigma_min_m), sigma_max_m)
            if spread_max_m > 0.0:
                sw = 0.0
                s2 = 0.0
                for s in range(n_s):
                    w = (float(scores[s]) / mid) ** kappa
                    sw += w
                    s2 += w * float((s - i) * (s - i))
                width = res_m * math.sqrt(s2 / sw)
                width = min(width, spread_max_m)
                if width > sigma:
                    sigma = width
    out[3] = sigma


@njit
def _node_match(
    node_hx: np.ndarray,
    node_hy: np.ndarray,
    node: int,
    hx: np.ndarray,
    hy: np.ndarray,
    pad: int,
    cx: int,
    cy: int,
    gx: int,
    gy: int,
    subcell: bool,
    kappa: float,
    res_m: float,
    sigma_min_m: float,
    sigma_max_m: float,
    spread_max_m: float,
    out: np.ndarray,
) -> None:
    """:func:`_axis_match` for x (out[0, :]) and y (out[1, :]); out float64 (2, 4)."""
    lo, hi = sigma_min_m, sigma_max_m
    _axis_match(node_hx, node, hx, pad, cx, gx, subcell, kappa, res_m, lo, hi, spread_max_m, out[0])
    _axis_match(node_hy, node, hy, pad, cy, gy, subcell, kappa, res_m, lo, hi, spread_max_m, out[1])


def node_match(
    node_hx: np.ndarray,
    node_hy: np.ndarray,
    node: int,
    hx: np.ndarray,
    hy: np.ndarray,
    *,
    pad: int,
    center_cells: tuple[int, int],
    half_cells: tuple[int, int],
    subcell: bool,
    kappa: float,
    resolution_m: float,
    sigma_min_m: float,
    sigma_max_m: float,
    spread_max_m: float = 0.0,
) -> np.ndarray:
    """Eq. 1 of one node inside a validation box, both axes: float64 (2, 4), per axis (x, y) the best shift
    [cells from the node], best count M*, count at the predicted shift, Laplace std [m] (at least the
    curve's spread, up to ``spread_max_m`` > 0; see :func:`_axis_match`). ``node_h*`` int16 (n + 2 pad, 3, N),
    ``hx``/``hy`` int32 (n, 3)."""
    n = hx.shape[0]
    if hx.shape != (n, 3) or hy.shape != (n, 3):
        raise ValueError(f"hx and hy must be (n, 3), got {hx.shape} and {hy.shape}")
    if node_hx.shape[0] != n + 2 * pad or node_hy.shape != node_hx.shape or node_hx.dtype != np.int16:
        raise ValueError(f"node histograms must be int16 (n + 2 pad, 3, N), got {node_hx.shape}")
    if not 0 <= node < node_hx.shape[2]:
        raise ValueError(f"node index {node} out of range")
    if min(half_cells) < 0 or kappa <= 0 or resolution_m <= 0:
        raise ValueError("half_cells must be >= 0, kappa and resolution_m > 0")
    out = np.empty((2, 4), dtype=np.float64)
    _node_match(
        node_hx,
        node_hy,
        int(node),
        np.ascontiguousarray(hx, dtype=np.int32),
        np.ascontiguousarray(hy, dtype=np.int32),
        int(pad),
        int(center_cells[0]),
        int(center_cells[1]),
        int(half_cells[0]),
        int(half_cells[1]),
        bool(subcell),
        float(kappa),
        float(resolution_m),
        float(sigma_min_m),
        float(sigma_max_m),
        float(spread_max_m),
        out,
    )
    return out
