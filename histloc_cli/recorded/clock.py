"""The odometry's clock against the laser's, measured from the data alone.

A log's odometry and laser are stamped by different processes (often on different machines), and a
constant offset between their clocks places every reading with the odometry of another moment: in a
40 deg/s turn 0.1 s is 4 deg. Freiburg 079's odometry runs about 0.11 s ahead of its scans (measured
here; against the corrected log, 0.15 s); Intel's has no offset.

The measurement: the robot's rotation between two scans ``baseline_s`` apart, from the scans themselves,
against the odometry's turn between the same two stamps shifted by a candidate lag.

* **Rotation from two scans** (:func:`direction_histograms`, :func:`scan_rotations`): the directions of
  the short segments between neighbouring end points (the walls' directions in the sensor frame, modulo
  180 deg, weighted by length) form a histogram per scan; the robot turning by ``d`` shifts it by
  ``-d``, found by circular cross-correlation within ``window_deg`` of the odometry's own turn (a
  rectangular building's histogram repeats every 90 deg) and refined by a parabola through the peak.
* **The lag** (:func:`estimate_odometry_lag`): for every candidate lag ``L`` in ``+-max_lag_s`` (step
  ``step_s``) the Huber mean of (odometry turn between ``t_i + L`` and ``t_j + L``) minus (scan
  rotation); the lag is the minimum, or 0 where the minimum is not ``MIN_GAIN`` below the cost at 0. A
  constant turn rate hides a lag, so the signal comes from turns starting and stopping; the estimate is
  reported with the cost at lag 0 and at the minimum.

A lag ``L`` means the odometry stamped ``t + L`` describes the robot at scan time ``t``; the importer then
stamps the odometry ``-L`` later (:mod:`~histloc_cli.recorded.importer`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from histloc_cli.recorded.truth import wrap

BINS = 720  # direction histogram bins over 180 deg (0.25 deg)
SMOOTH_DEG = 1.0  # Gaussian smoothing of the histograms
SEGMENT_MIN_M, SEGMENT_MAX_M = 0.02, 0.5  # a segment between neighbouring end points on one surface
RANGE_CAP_M = 30.0  # end points farther than this are too sparse to give directions
HUBER_DEG = 3.0
# a lag is reported only where it lowers the cost by more than this share of the cost at lag 0 (Freiburg
# 079: 8 %); otherwise 0
MIN_GAIN = 0.02


@dataclass(frozen=True)
class LagEstimate:
    """The odometry's lag against the scans [s], how many scan pairs measured it, and the mean Huber cost
    [deg^2] at lag 0 and at the estimate."""

    lag_s: float
    pairs: int
    cost_at_zero: float
    cost_at_lag: float


def direction_histograms(
    ranges_m: np.ndarray, angle_min_rad: float, angle_increment_rad: float, max_range_m: float
) -> np.ndarray:
    """Per scan (rows of ``ranges_m``, float (N, M)), the length-weighted histogram of the directions of
    the segments between neighbouring end points, modulo pi, smoothed: float64 (N, BINS)."""
    r = np.asarray(ranges_m, dtype=np.float64)
    n, m = r.shape
    a = angle_min_rad + angle_increment_rad * np.arange(m)
    valid = np.isfinite(r) & (r > 0.05) & (r < min(max_range_m, RANGE_CAP_M) - 1e-3)
    x, y = r * np.cos(a), r * np.sin(a)
    dx, dy = np.diff(x, axis=1), np.diff(y, axis=1)
    length = np.hypot(dx, dy)
    good = valid[:, 1:] & valid[:, :-1] & (length > SEGMENT_MIN_M) & (length < SEGMENT_MAX_M)
    phi = np.mod(np.arctan2(dy, dx), math.pi)
    b = np.minimum((phi * (BINS / math.pi)).astype(np.int64), BINS - 1)
    rows = np.broadcast_to(np.arange(n)[:, None], b.shape)
    h = np.zeros(n * BINS)
    np.add.at(h, rows[good] * BINS + b[good], length[good])
    h = h.reshape(n, BINS)
    half = int(math.ceil(3 * SMOOTH_DEG * BINS / 180.0))
    k = np.arange(-half, half + 1)
    g = np.exp(-0.5 * (k * (180.0 / BINS) / SMOOTH_DEG) ** 2)
    kernel = np.zeros(BINS)
    kernel[k % BINS] = g / g.sum()
    return np.fft.irfft(np.fft.rfft(h, axis=1) * np.fft.rfft(kernel), n=BINS, axis=1)


def scan_rotations(
    hist: np.ndarray, i: np.ndarray, j: np.ndarray, predicted_rad: np.ndarray, window_deg: float
) -> np.ndarray:
    """The robot's rotation from scan ``i`` to scan ``j`` [rad] (float64 (P,)), searched within
    ``window_deg`` of ``predicted_rad``; NaN where the histograms do not overlap there."""
    a = np.fft.rfft(hist[i], axis=1)
    b = np.fft.rfft(hist[j], axis=1)
    corr = np.fft.irfft(np.conj(a) * b, n=BINS, axis=1)  # corr[:, s]: scan j's directions turned by s bins
    step = math.pi / BINS
    bins = np.arange(BINS)
    shift = np.where(bins > BINS // 2, bins - BINS, bins) * step
    rot = -shift  # the robot turns opposite to what it sees
    d = wrap(rot[None, :] - np.asarray(predicted_rad)[:, None])
    masked = np.where(np.abs(d) <= math.radians(window_deg), corr, -np.inf)
    k = np.argmax(masked, axis=1)
    rows = np.arange(len(k))
    peak = masked[rows, k]
    left, right = corr[rows, (k - 1) % BINS], corr[rows, (k + 1) % BINS]
    den = left - 2.0 * corr[rows, k] + right
    with np.errstate(divide="ignore", invalid="ignore"):
        off = np.where(den < 0, 0.5 * (left - right) / den, 0.0)
    out = -(shift[k] + np.clip(off, -0.5, 0.5) * step)
    return np.where(np.isfinite(peak) & (peak > 0), out, np.nan)


def estimate_odometry_lag(
    scan_t_ns: np.ndarray,
    ranges_m: np.ndarray,
    angle_min_rad: float,
    angle_increment_rad: float,
    max_range_m: float,
    odom_t_ns: np.ndarray,
    odom_yaw_rad: np.ndarray,
    *,
    baseline_s: float = 0.5,
    max_lag_s: float = 0.5,
    step_s: float = 0.01,
    window_deg: float = 15.0,
) -> LagEstimate | None:
    """The lag of the odometry's clock against the scans' (module docstring); None with fewer than 100 scan
    pairs. Both time series sorted by stamp; ``odom_yaw_rad`` is unwrapped here."""
    st = np.asarray(scan_t_ns, dtype=np.int64)
    ot = np.asarray(odom_t_ns, dtype=np.int64)
    if st.size < 2 or ot.size < 2:
        return None
    oy = np.unwrap(np.asarray(odom_yaw_rad, dtype=np.float64))
    dt = float(np.median(np.diff(st))) / 1e9
    k = max(1, int(round(baseline_s / dt))) if dt > 0 else 1
    i = np.arange(0, st.size - k)
    j = i + k
    inside = (st[i] - int(max_lag_s * 1e9) >= ot[0]) & (st[j] + int(max_lag_s * 1e9) <= ot[-1])
    i, j = i[inside], j[inside]
    if i.size < 100:
        return None
    t0 = int(ot[0])  # interpolate in seconds from the first stamp (float64 keeps the microseconds)
    o_s = (ot - t0) / 1e9
    si, sj = (st[i] - t0) / 1e9, (st[j] - t0) / 1e9
    predicted = np.interp(sj, o_s, oy) - np.interp(si, o_s, oy)
    hist = direction_histograms(ranges_m, angle_min_rad, angle_increment_rad, max_range_m)
    rot = scan_rotations(hist, i, j, predicted, window_deg)
    ok = np.isfinite(rot)
    if ok.sum() < 100:
        return None
    si, sj, rot = si[ok], sj[ok], rot[ok]
    lags = np.round(np.arange(-max_lag_s, max_lag_s + 0.5 * step_s, step_s), 6)
    costs = np.empty(lags.size)
    for q, lag in enumerate(lags):
        turn = np.interp(sj + lag, o_s, oy) - np.interp(si + lag, o_s, oy)
        e = np.abs(np.degrees(wrap(turn - rot)))
        costs[q] = float(np.mean(np.where(e < HUBER_DEG, 0.5 * e**2, HUBER_DEG * (e - 0.5 * HUBER_DEG))))
    zero = int(np.argmin(np.abs(lags)))
    best = int(np.argmin(costs))
    if costs[zero] - costs[best] <= MIN_GAIN * costs[zero]:
        best = zero  # no lag explains the turns clearly better than none (a robot that hardly turns)
    return LagEstimate(float(lags[best]), int(rot.size), float(costs[zero]), float(costs[best]))
