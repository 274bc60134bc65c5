"""Resampling, KLD-sampling of the particle count, and the clusters the estimate is taken from.

*Low-variance resampling* (Probabilistic Robotics Table 4.4): one random offset r in [0, 1/M) and M
equally spaced pointers r + m / M into the cumulative weights; every particle with weight w is drawn
floor(M w) or ceil(M w) times.

*KLD-sampling* (Fox 2003, Table 1): samples are drawn until their count n reaches the bound of eq. 13,

    n = (k - 1) / (2 epsilon) * (1 - 2 / (9 (k - 1)) + sqrt(2 / (9 (k - 1))) z_{1-delta})^3,

the Wilson-Hilferty approximation of chi^2_{k-1, 1-delta} / (2 epsilon), with k the number of histogram
bins (x, y, yaw) the samples drawn so far occupy; clamped to [min_particles, max_particles]. Fox draws the
samples one at a time from the weights; here they are the pointers of one low-variance pass over
``max_particles`` pointers, visited in bit-reversed (van der Corput) order, so every prefix of the visit
is itself spread evenly over the cumulative weights: stopping after n samples keeps the low variance of
the systematic scheme. With k = 1 the bound is 0 (Fox's formula; AMCL returns max_particles there), so a
single-bin cloud shrinks to min_particles.

*Augmented MCL* (Table 8.3): each new sample is, with probability max(0, 1 - w_fast / w_slow), a random
pose uniform over the free cells instead of a draw from the weights (AMCL ``pf_update_resample``).

*Clusters* (AMCL ``pf_kdtree_cluster``): occupied bins that touch (26-neighbourhood, yaw wrapping) form
one cluster; the estimate is the heaviest cluster's weighted mean.

The bins live in a dense int32 array over the map (``BinGrid``), reset after each use, so marking and
neighbour lookups are one load each.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from histloc_cli.jit import njit


@njit
def kld_limit(k: int, kld_err: float, kld_z: float) -> float:
    """Fox 2003 eq. 13: samples needed for k occupied bins (0 for k <= 1)."""
    if k <= 1:
        return 0.0
    km1 = float(k - 1)
    b = 2.0 / (9.0 * km1)
    x = 1.0 - b + math.sqrt(b) * kld_z
    return math.ceil(km1 / (2.0 * kld_err) * x * x * x)


@njit
def low_variance_indices(weights: np.ndarray, r: float, m: int) -> np.ndarray:
    """Table 4.4: indices (m,) int64 of the particles drawn with offset ``r`` in [0, 1/m).

    ``weights`` float64 (N,) normalized (sum 1).
    """
    out = np.empty(m, dtype=np.int64)
    c = weights[0]
    i = 0
    n = weights.shape[0]
    for j in range(m):
        u = r + j / m
        while u > c and i < n - 1:
            i += 1
            c += weights[i]
        out[j] = i
    return out


def van_der_corput_order(m: int) -> np.ndarray:
    """0..m-1 in bit-reversed order (int64 (m,)): every prefix is spread evenly over [0, m)."""
    if m <= 1:
        return np.zeros(max(m, 0), dtype=np.int64)
    bits = int(math.ceil(math.log2(m)))
    t = np.arange(1 << bits, dtype=np.int64)
    rev = np.zeros_like(t)
    for b in range(bits):
        rev |= ((t >> b) & 1) << (bits - 1 - b)
    return rev[rev < m]


@dataclass(frozen=True)
class BinGrid:
    """The KLD / cluster histogram over the map: bins of ``size_m`` x ``size_m`` x ``size_rad``."""

    x0_m: float
    y0_m: float
    size_m: float
    size_rad: float
    nx: int
    ny: int
    na: int
    marks: np.ndarray  # int32 (nx * ny * na,), -1 everywhere between uses

    @staticmethod
    def over(
        x0_m: float, y0_m: float, width_m: float, height_m: float, *, size_m: float, size_deg: float
    ) -> BinGrid:
        nx = max(1, int(math.ceil(width_m / size_m)))
        ny = max(1, int(math.ceil(height_m / size_m)))
        na = max(1, int(round(360.0 / size_deg)))
        return BinGrid(
            x0_m, y0_m, size_m, 2.0 * math.pi / na, nx, ny, na, np.full(nx * ny * na, -1, dtype=np.int32)
        )

    def args(self) -> tuple[float, float, float, float, int, int, int, np.ndarray]:
        return (self.x0_m, self.y0_m, self.size_m, self.size_rad, self.nx, self.ny, self.na, self.marks)


@njit
def bin_of(
    x: float,
    y: float,
    yaw: float,
    x0: float,
    y0: float,
    size_m: float,
    size_rad: float,
    nx: int,
    ny: int,
    na: int,
) -> int:
    """Flat bin index of a pose; x, y clamped to the grid, yaw wrapped."""
    ix = int(math.floor((x - x0) / size_m))
    iy = int(math.floor((y - y0) / size_m))
    ix = min(max(ix, 0), nx - 1)
    iy = min(max(iy, 0), ny - 1)
    ia = int(math.floor(yaw / size_rad)) % na
    return (ix * ny + iy) * na + ia


@njit
def kld_resample(
    poses: np.ndarray,
    cum_weights: np.ndarray,
    r: float,
    order: np.ndarray,
    rand_u: np.ndarray,
    p_random: float,
    random_poses: np.ndarray,
    min_n: int,
    kld_err: float,
    kld_z: float,
    x0: float,
    y0: float,
    size_m: float,
    size_rad: float,
    nx: int,
    ny: int,
    na: int,
    marks: np.ndarray,
    out: np.ndarray,
) -> tuple[int, int]:
    """Draw the new particle set into ``out`` (M, 3); returns (n drawn, how many were random).

    ``order`` (M,) the pointer visit order (:func:`van_der_corput_order`), pointer j at u = (r + j) / M,
    r in [0, 1); ``cum_weights`` (N,) the running sum of the normalized weights; ``rand_u`` (M,) uniform
    draws deciding, against ``p_random``, whether visit t takes ``random_poses[t]`` instead. Stops once
    n >= min_n and n > kld_limit(k) (Fox 2003 Table 1), or after M samples. ``marks`` is the bin grid
    (all -1 on entry and on return).
    """
    m = order.shape[0]
    n_old = cum_weights.shape[0]
    # the particle under each pointer, in one walk over the cumulative weights (Table 4.4's loop)
    under = np.empty(m, dtype=np.int64)
    i = 0
    for j in range(m):
        u = (r + j) / m
        while i < n_old - 1 and cum_weights[i] < u:
            i += 1
        under[j] = i
    touched = np.empty(m, dtype=np.int64)
    k = 0
    n = 0
    n_random = 0
    for t in range(m):
        if rand_u[t] < p_random:
            out[n, 0] = random_poses[t, 0]
            out[n, 1] = random_poses[t, 1]
            out[n, 2] = random_poses[t, 2]
            n_random += 1
        else:
            i = under[order[t]]  # first i with cum[i] >= (r + order[t]) / m
            out[n, 0] = poses[i, 0]
            out[n, 1] = poses[i, 1]
            out[n, 2] = poses[i, 2]
        b = bin_of(out[n, 0], out[n, 1], out[n, 2], x0, y0, size_m, size_rad, nx, ny, na)
        n += 1
        if marks[b] < 0:
            marks[b] = 0
            touched[k] = b
            k += 1
        if n >= min_n and n > kld_limit(k, kld_err, kld_z):
            break
    for j in range(k):
        marks[touched[j]] = -1
    return n, n_random


@njit
def _find(parent: np.ndarray, a: int) -> int:
    while parent[a] != a:
        parent[a] = parent[parent[a]]
        a = parent[a]
    return a


@njit
def cluster_particles(
    poses: np.ndarray,
    x0: float,
    y0: float,
    size_m: float,
    size_rad: float,
    nx: int,
    ny: int,
    na: int,
    marks: np.ndarray,
    labels: np.ndarray,
) -> int:
    """Label each particle (``labels`` int64 (N,)) with its cluster 0..C-1; returns C.

    Occupied bins that share a face, edge or corner (yaw wrapping) are one cluster. Clusters are numbered
    in the order of their first particle. ``marks`` is the bin grid (all -1 on entry and on return).
    """
    n = poses.shape[0]
    bins = np.empty(n, dtype=np.int64)
    uniq = np.empty(n, dtype=np.int64)
    nb = 0
    for i in range(n):
        b = bin_of(poses[i, 0], poses[i, 1], poses[i, 2], x0, y0, size_m, size_rad, nx, ny, na)
        bins[i] = b
        if marks[b] < 0:
            marks[b] = nb
            uniq[nb] = b
            nb += 1
    parent = np.arange(nb)
    for u in range(nb):
        b = uniq[u]
        ia = b % na
        iy = (b // na) % ny
        ix = b // (na * ny)
        for dx in range(-1, 2):
            jx = ix + dx
            if jx < 0 or jx >= nx:
                continue
            for dy in range(-1, 2):
                jy = iy + dy
                if jy < 0 or jy >= ny:
                    continue
                for da in range(-1, 2):
                    ja = (ia + da) % na
                    v = marks[(jx * ny + jy) * na + ja]
                    if v >= 0:
                        ra = _find(parent, u)
                        rb = _find(parent, v)
                        if ra != rb:
                            if ra < rb:
                                parent[rb] = ra
                            else:
                                parent[ra] = rb
    cluster_of_root = np.full(nb, -1, dtype=np.int64)
    c = 0
    for i in range(n):
        root = _find(parent, marks[bins[i]])
        if cluster_of_root[root] < 0:
            cluster_of_root[root] = c
            c += 1
        labels[i] = cluster_of_root[root]
    for u in range(nb):
        marks[uniq[u]] = -1
    return c


@njit
def cluster_stats(
    poses: np.ndarray, weights: np.ndarray, labels: np.ndarray, n_clusters: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per cluster its weight and weighted mean (x, y, circular mean of yaw); and the covariance (3, 3) of
    the whole weighted cloud about its own mean (yaw differences wrapped). AMCL ``pf_cluster_stats``.

    Returns (weight (C,), mean (C, 3), cov (3, 3)); weights need not be normalized for the means, the
    covariance assumes they sum to 1.
    """
    n = poses.shape[0]
    acc = np.zeros((n_clusters, 5))  # w, w x, w y, w cos, w sin
    tx = 0.0
    ty = 0.0
    tc = 0.0
    ts = 0.0
    for i in range(n):
        c = labels[i]
        wi = weights[i]
        co = math.cos(poses[i, 2])
        si = math.sin(poses[i, 2])
        acc[c, 0] += wi
        acc[c, 1] += wi * poses[i, 0]
        acc[c, 2] += wi * poses[i, 1]
        acc[c, 3] += wi * co
        acc[c, 4] += wi * si
        tx += wi * poses[i, 0]
        ty += wi * poses[i, 1]
        tc += wi * co
        ts += wi * si
    weight = np.empty(n_clusters)
    mean = np.empty((n_clusters, 3))
    for c in range(n_clusters):
        wc = acc[c, 0]
        weight[c] = wc
        if wc > 0.0:
            mean[c, 0] = acc[c, 1] / wc
            mean[c, 1] = acc[c, 2] / wc
        else:
            mean[c, 0] = 0.0
            mean[c, 1] = 0.0
        mean[c, 2] = math.atan2(acc[c, 4], acc[c, 3])
    yaw = math.atan2(ts, tc)
    cov = np.zeros((3, 3))
    d = np.empty(3)
    for i in range(n):
        d[0] = poses[i, 0] - tx
        d[1] = poses[i, 1] - ty
        d[2] = (poses[i, 2] - yaw + math.pi) % (2.0 * math.pi) - math.pi
        wi = weights[i]
        for a in range(3):
            for b in range(3):
                cov[a, b] += wi * d[a] * d[b]
    return weight, mean, cov
