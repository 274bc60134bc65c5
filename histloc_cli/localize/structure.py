"""Heading from the building's structure: wall directions seen now against the map's (no compass needed).

The paper aligns the local grid with the map by a compass (§1). Recorded logs mostly have none, and an
odometry frame is rotated arbitrarily against the map frame, so the heading must come from the range data
itself. Indoors, walls run along a few directions (most buildings: two, at right angles). The directions of
the walls seen in the recent readings, compared with the directions of the map's walls, give the rotation
between the odometry frame and the map frame up to the map's own symmetry: the *angle histogram* idea of
Hinkel & Knieriemen (1988) and Weiss, Wetzler & von Puttkamer (1994), used here as a compass that works
modulo that symmetry. The remaining ambiguity (e.g. four headings 90 degrees apart) is resolved by the
position match: each candidate heading is a heading hypothesis of the global search (``pipeline``).

Both histograms use the same operator, so its biases cancel: directions (modulo 180 degrees) of the line
through two points between ``pair_min_m`` and ``pair_max_m`` apart, for every such pair of

* the readings' echo end points in frame ``odom`` (placed along odometry), and
* the centres of the map's boundary cells (occupied cells with a free 4-neighbour), frame ``map``.

Each histogram has ``bins`` bins over [0, 180) degrees and is smoothed circularly with a Gaussian of
``smooth_deg``. Their circular cross-correlation ``c(delta) = sum_k h_obs[k] h_map[k + delta]`` peaks at the
rotations ``delta`` that carry the seen walls onto the map's; heading_map = yaw_odom + delta (+ 180 deg).
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.jit import njit

#: Bins of the angle histograms over [0, 180) degrees (1 degree each).
BINS = 180


@njit
def pair_direction_histogram(
    x: np.ndarray, y: np.ndarray, w: np.ndarray, pair_min_m: float, pair_max_m: float, hist: np.ndarray
) -> int:
    """Angle histogram of point pairs: adds, for every pair (i < j) whose distance d lies in
    [pair_min_m, pair_max_m], ``w[i] * w[j] * d`` to the bin of the pair's direction modulo pi.

    x, y, w float64 (K,); hist float64 (B,) over [0, pi), not cleared. Longer pairs weigh more: their
    direction is less disturbed by the range noise of the two ends. Returns the number of pairs counted.
    """
    n = x.shape[0]
    nb = hist.shape[0]
    lo2 = pair_min_m * pair_min_m
    hi2 = pair_max_m * pair_max_m
    scale = nb / math.pi
    count = 0
    for i in range(n):
        xi = x[i]
        yi = y[i]
        wi = w[i]
        for j in range(i + 1, n):
            dx = x[j] - xi
            dy = y[j] - yi
            d2 = dx * dx + dy * dy
            if d2 < lo2 or d2 > hi2:
                continue
            a = math.atan2(dy, dx)
            if a < 0.0:
                a += math.pi
            b = int(a * scale)
            if b >= nb:
                b -= nb
            hist[b] += wi * w[j] * math.sqrt(d2)
            count += 1
    return count


@njit
def boundary_direction_histogram(
    boundary: np.ndarray, resolution_m: float, pair_min_m: float, pair_max_m: float, hist: np.ndarray
) -> int:
    """:func:`pair_direction_histogram` over the centres of the cells where ``boundary`` (bool (H, W),
    row 0 = smallest y) is True, each pair once, by scanning the offsets of the upper half disc. Fills
    (adds to) hist float64 (B,); returns the number of pairs."""
    h, wd = boundary.shape
    nb = hist.shape[0]
    r_hi = int(math.floor(pair_max_m / resolution_m))
    lo2 = (pair_min_m / resolution_m) ** 2
    hi2 = (pair_max_m / resolution_m) ** 2
    scale = nb / math.pi
    # the offsets (di, dj) with di > 0, or di == 0 and dj > 0: every unordered pair once
    n_off = 0
    off_i = np.empty((2 * r_hi + 1) * (r_hi + 1), dtype=np.int64)
    off_j = np.empty_like(off_i)
    off_b = np.empty_like(off_i)
    off_w = np.empty(off_i.shape[0], dtype=np.float64)
    for di in range(0, r_hi + 1):
        for dj in range(-r_hi, r_hi + 1):
            if di == 0 and dj <= 0:
                continue
            d2 = float(di * di + dj * dj)
            if d2 < lo2 or d2 > hi2:
                continue
            a = math.atan2(float(di), float(dj))  # rows are y, columns x
            if a < 0.0:
                a += math.pi
            b = int(a * scale)
            if b >= nb:
                b -= nb
            off_i[n_off] = di
            off_j[n_off] = dj
            off_b[n_off] = b
            off_w[n_off] = math.sqrt(d2) * resolution_m
            n_off += 1
    count = 0
    for i in range(h):
        for j in range(wd):
            if not boundary[i, j]:
                continue
            for q in range(n_off):
                ii = i + off_i[q]
                jj = j + off_j[q]
                if ii < h and 0 <= jj < wd and boundary[ii, jj]:
                    hist[off_b[q]] += off_w[q]
                    count += 1
    return count


@njit
def _smooth_circular(h: np.ndarray, kern: np.ndarray, half: int, out: np.ndarray) -> None:
    """out[i] = sum over off = -half..half (in that order) of kern[off + half] * h[(i - off) mod B]."""
    nb = h.shape[0]
    for i in range(nb):
        acc = 0.0
        for q in range(2 * half + 1):
            j = (i - (q - half)) % nb
            acc += kern[q] * h[j]
        out[i] = acc


def smooth_circular(hist: np.ndarray, sigma_bins: float) -> np.ndarray:
    """Circular Gaussian smoothing of a histogram (B,) with std ``sigma_bins`` (0: unchanged copy): the
    kernel truncated at 4 sigma (and at B / 2), normalized (``tests/naive_loc.smooth_circular`` is the same
    sum by ``np.roll``; the kernel was that, and this is 10 % of a whole sonar replay less, measured)."""
    h = np.ascontiguousarray(hist, dtype=np.float64)
    if sigma_bins <= 0:
        return h.copy()
    kern, half = gaussian_kernel(h.shape[0], sigma_bins)
    out = np.empty(h.shape[0])
    _smooth_circular(h, kern, half, out)
    return out


def gaussian_kernel(nb: int, sigma_bins: float) -> tuple[np.ndarray, int]:
    """The weights (2 half + 1,) of :func:`smooth_circular` for B = ``nb`` bins, and ``half``."""
    half = min(int(math.ceil(4 * sigma_bins)), nb // 2)
    k = np.arange(-half, half + 1, dtype=np.float64)
    kern = np.exp(-0.5 * (k / sigma_bins) ** 2)
    kern /= kern.sum()
    return kern, half


def circular_correlation(h_obs: np.ndarray, h_map: np.ndarray) -> np.ndarray:
    """c[delta] = sum_k h_obs[k] h_map[(k + delta) mod B] for every delta (B,), by FFT (exact up to
    rounding; :func:`tests.naive_loc.circular_correlation` is the loop)."""
    fo = np.fft.rfft(h_obs)
    fm = np.fft.rfft(h_map)
    return np.fft.irfft(np.conj(fo) * fm, n=h_obs.shape[0])


def correlation_peaks(
    corr: np.ndarray, *, min_ratio: float, separation_bins: int, max_peaks: int
) -> list[tuple[float, float]]:
    """Local maxima of a circular correlation (B,) over [0, pi): (delta [rad], strength in (0, 1]) with
    strength = c / max c >= min_ratio, strongest first, at least separation_bins apart, sub-bin position by
    a parabola through the peak and its neighbours."""
    nb = corr.shape[0]
    cmax = float(corr.max())
    if not cmax > 0:
        return []
    order = np.argsort(-corr, kind="stable")
    peaks: list[tuple[float, float]] = []
    taken: list[int] = []
    for b in order:
        b = int(b)
        c = float(corr[b])
        if c < min_ratio * cmax or len(peaks) >= max_peaks:
            break
        left, right = float(corr[(b - 1) % nb]), float(corr[(b + 1) % nb])
        if left > c or right > c:
            continue  # on a slope, not a maximum
        if any(min(abs(b - t), nb - abs(b - t)) < separation_bins for t in taken):
            continue
        den = left - 2.0 * c + right
        frac = 0.5 * (left - right) / den if den < 0 else 0.0
        taken.append(b)
        peaks.append((((b + frac) % nb) * math.pi / nb, c / cmax))
    return peaks


class MapDirections:
    """The map's wall-direction histogram (frame map), made once per map."""

    def __init__(
        self,
        occupancy: np.ndarray,
        resolution_m: float,
        *,
        pair_min_m: float,
        pair_max_m: float,
        smooth_deg: float,
    ) -> None:
        occ = occupancy == 100
        free = occupancy == 0
        near_free = np.zeros_like(free)
        near_free[1:, :] |= free[:-1, :]
        near_free[:-1, :] |= free[1:, :]
        near_free[:, 1:] |= free[:, :-1]
        near_free[:, :-1] |= free[:, 1:]
        boundary = np.ascontiguousarray(occ & near_free)
        hist = np.zeros(BINS)
        self.pairs = boundary_direction_histogram(boundary, float(resolution_m), pair_min_m, pair_max_m, hist)
        self.smooth_bins = smooth_deg * BINS / 180.0
        total = hist.sum()
        self.hist = smooth_circular(hist / total if total > 0 else hist, self.smooth_bins)
        self.pair_min_m = pair_min_m
        self.pair_max_m = pair_max_m

    def symmetry_peaks(self, *, min_ratio: float) -> list[tuple[float, float]]:
        """The map's own dominant directions (rad in [0, pi), strength): what makes the headings ambiguous."""
        auto = circular_correlation(self.hist, self.hist)
        return correlation_peaks(auto, min_ratio=min_ratio, separation_bins=10, max_peaks=8)


def observed_histogram(
    end_x: np.ndarray, end_y: np.ndarray, *, pair_min_m: float, pair_max_m: float, smooth_bins: float
) -> tuple[np.ndarray, int]:
    """The angle histogram (B,) of echo end points (frame odom), normalized to sum 1, and its pair count."""
    hist = np.zeros(BINS)
    n = pair_direction_histogram(
        np.ascontiguousarray(end_x, dtype=np.float64),
        np.ascontiguousarray(end_y, dtype=np.float64),
        np.ones(end_x.shape[0]),
        pair_min_m,
        pair_max_m,
        hist,
    )
    total = hist.sum()
    return smooth_circular(hist / total if total > 0 else hist, smooth_bins), n


def structural_offsets(
    h_obs: np.ndarray, mapdirs: MapDirections, *, min_ratio: float, max_peaks: int
) -> list[tuple[float, float]]:
    """Rotations odom -> map (rad in [0, pi); add pi for the other half) that align the seen walls with the
    map's, with their relative strength, strongest first."""
    corr = circular_correlation(h_obs, mapdirs.hist)
    return correlation_peaks(corr, min_ratio=min_ratio, separation_bins=10, max_peaks=max_peaks)
