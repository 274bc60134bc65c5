"""§3: orientation from the obstacle vector transform (OVT) and polar histograms.

* OVT (eq. 3-5): every occupied cell (i, j) of the local grid is an obstacle vector with direction
  beta_ij = atan2(y_ij - y_R, x_ij - x_R) from the mobile robot centre point (MRCP) and length
  d_ij = ((x_ij - x_R)^2 + (y_ij - y_R)^2)^(1/2) (eq. 3, 4; atan2 instead of atan for the full circle).
  Sector k (width alpha = 360 deg / sectors) keeps the minimum d (eq. 5); empty sectors hold 0.
* Polar threshold (§3.2): per scan, vectors shorter than the mean vector length are removed.
* Comparison (eq. 6): chi^2 = sum_i (H_i(k) - H_i(k-1))^2 / (H_i(k) + H_i(k-1)) over circular shifts of the
  current histogram, bins where both are 0 skipped. All shifts with the minimum chi^2 are orientation
  hypotheses; the one nearest the predicted heading gives Theta_M.
* Update (eq. 7, 8): theta_bar(k) = theta_hat(k-1) + delta_theta;
  theta_hat(k) = Theta_M(k) + K (theta_bar(k) - Theta_M(k)), 0 < K < 1.

Shift convention: with the current histogram ``H`` and reference ``R``, shift ``s`` compares
``H[(i + s) mod S]`` with ``R[i]``. A grid built with a heading too large by ``e`` is rotated by ``+e``, so
the best shift is ``s = e / alpha`` and the corrected heading is ``theta_used - s alpha``.
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.jit import njit


@njit
def _ovt_polar(states: np.ndarray, res_m: float, sectors: int, footprint: bool, polar: np.ndarray) -> int:
    """Eq. 3-5 on a robot-centred grid (states int8 (n, n)); fills polar float64 (sectors,) [m].

    With ``footprint``, a cell counts in every sector its square (seen from the MRCP) overlaps, half-width
    asin(res / (2 d)), not only in the sector of its centre. Returns the number of occupied cells used.
    """
    n = states.shape[0]
    half = n // 2
    polar[:] = 0.0
    two_pi = 2.0 * math.pi
    count = 0
    for r in range(n):
        y = (r - half + 0.5) * res_m
        for c in range(n):
            if states[r, c] != 100:
                continue
            x = (c - half + 0.5) * res_m
            beta = math.atan2(y, x)  # eq. 3, direction MRCP -> cell
            if beta < 0.0:
                beta += two_pi
            d = math.sqrt(x * x + y * y)  # eq. 4
            count += 1
            if footprint:
                hw = math.asin(min(1.0, 0.5 * res_m / d))
                k0 = int(math.floor((beta - hw) / two_pi * sectors))
                k1 = int(math.floor((beta + hw) / two_pi * sectors))
            else:
                k0 = int(beta / two_pi * sectors)
                k1 = k0
            for kk in range(k0, k1 + 1):
                k = kk % sectors
                if polar[k] == 0.0 or d < polar[k]:  # eq. 5
                    polar[k] = d
    return count


@njit
def _ovt_tables(
    n: int, res_m: float, sectors: int, footprint: bool, d: np.ndarray, k0: np.ndarray, k1: np.ndarray
) -> None:
    """Per cell of an n x n robot-centred grid, what :func:`_ovt_polar` computes from its position alone:
    the length d (float64 (n, n), eq. 4) and the first and last sector k0, k1 (int64 (n, n), unwrapped) its
    vector falls in. The cell geometry is the same on every update, so the polar histogram of a grid is
    then a table lookup per occupied cell (:func:`_ovt_polar_from_tables`), with the same numbers."""
    half = n // 2
    two_pi = 2.0 * math.pi
    for r in range(n):
        y = (r - half + 0.5) * res_m
        for c in range(n):
            x = (c - half + 0.5) * res_m
            beta = math.atan2(y, x)
            if beta < 0.0:
                beta += two_pi
            dd = math.sqrt(x * x + y * y)
            d[r, c] = dd
            if footprint:
                hw = math.asin(min(1.0, 0.5 * res_m / dd))
                k0[r, c] = int(math.floor((beta - hw) / two_pi * sectors))
                k1[r, c] = int(math.floor((beta + hw) / two_pi * sectors))
            else:
                k0[r, c] = int(beta / two_pi * sectors)
                k1[r, c] = k0[r, c]


@njit
def _ovt_polar_from_tables(
    states: np.ndarray, d: np.ndarray, k0: np.ndarray, k1: np.ndarray, sectors: int, polar: np.ndarray
) -> int:
    """:func:`_ovt_polar` with the per-cell geometry from :func:`_ovt_tables`: same polar, same count."""
    n = states.shape[0]
    polar[:] = 0.0
    count = 0
    for r in range(n):
        for c in range(n):
            if states[r, c] != 100:
                continue
            dd = d[r, c]
            count += 1
            for kk in range(k0[r, c], k1[r, c] + 1):
                # kk mod sectors without a division: a cell's sectors lie within a quarter turn of [0, S)
                k = kk + sectors if kk < 0 else (kk - sectors if kk >= sectors else kk)
                if polar[k] == 0.0 or dd < polar[k]:  # eq. 5
                    polar[k] = dd
    return count


class OvtTables:
    """:func:`_ovt_tables` of one grid geometry (n cells of res_m, ``sectors``), computed once."""

    def __init__(self, n: int, res_m: float, sectors: int, footprint: bool = True) -> None:
        self.d = np.empty((n, n), dtype=np.float64)
        self.k0 = np.empty((n, n), dtype=np.int64)
        self.k1 = np.empty((n, n), dtype=np.int64)
        _ovt_tables(int(n), float(res_m), int(sectors), bool(footprint), self.d, self.k0, self.k1)


def ovt_polar_histogram(
    states: np.ndarray, *, resolution_m: float, sectors: int, footprint: bool = True
) -> tuple[np.ndarray, int]:
    """Polar histogram float64 (sectors,) [m] of a robot-centred local grid, and the occupied cell count."""
    if states.ndim != 2 or states.shape[0] != states.shape[1] or states.dtype != np.int8:
        raise ValueError(f"states must be a square int8 grid, got {states.dtype} {states.shape}")
    polar = np.empty(int(sectors), dtype=np.float64)
    count = _ovt_polar(
        np.ascontiguousarray(states), float(resolution_m), int(sectors), bool(footprint), polar
    )
    return polar, int(count)


@njit
def _mean_threshold(polar: np.ndarray, out: np.ndarray) -> None:
    """§3.2 on polar float64 (S,) into out (S,): sectors below the mean of the non-empty ones become 0."""
    total = 0.0
    count = 0
    for i in range(polar.shape[0]):
        if polar[i] > 0.0:
            total += polar[i]
            count += 1
    mean = total / count if count else 0.0
    for i in range(polar.shape[0]):
        out[i] = 0.0 if (count and polar[i] < mean) else polar[i]


def mean_threshold(polar: np.ndarray) -> np.ndarray:
    """§3.2: remove (set to 0) obstacle vectors shorter than this scan's mean vector length (S,) [m]."""
    if polar.ndim != 1:
        raise ValueError(f"polar must be a 1-D histogram, got shape {polar.shape}")
    out = np.empty(polar.shape[0], dtype=np.float64)
    _mean_threshold(np.ascontiguousarray(polar, dtype=np.float64), out)
    return out


@njit
def _chi2_shifts(current: np.ndarray, reference: np.ndarray, shifts: np.ndarray, out: np.ndarray) -> None:
    """Eq. 6 for each circular shift s in shifts (int64): out[i] = chi^2(H shifted by s, R)."""
    n = current.shape[0]
    for i in range(shifts.shape[0]):
        s = shifts[i]
        acc = 0.0
        for b in range(n):
            j = b + s  # s in [0, n): (b + s) mod n without a division
            h = current[j - n if j >= n else j]
            g = reference[b]
            tot = h + g
            if tot == 0.0:
                continue
            diff = h - g
            acc += diff * diff / tot
        out[i] = acc


def chi2_shifts(current: np.ndarray, reference: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    """Eq. 6 over circular shifts: float64 (len(shifts),); both histograms float64 (S,), values >= 0."""
    if current.shape != reference.shape or current.ndim != 1:
        raise ValueError("current and reference must be 1-D histograms of the same length")
    out = np.empty(shifts.shape[0], dtype=np.float64)
    _chi2_shifts(
        np.ascontiguousarray(current, dtype=np.float64),
        np.ascontiguousarray(reference, dtype=np.float64),
        np.ascontiguousarray(shifts, dtype=np.int64) % current.shape[0],
        out,
    )
    return out


def matching_orientation(
    current: np.ndarray,
    reference: np.ndarray,
    *,
    theta_used_rad: float,
    theta_pred_rad: float,
    max_shift_deg: float,
    tie_tolerance: float,
) -> tuple[float, float]:
    """Theta_M (§3.2): the orientation hypothesis with minimum chi^2 nearest the predicted heading.

    ``theta_used_rad`` is the heading the current grid was built with, ``theta_pred_rad`` the prediction
    theta_bar (eq. 7). Returns (Theta_M [rad], minimum chi^2).
    """
    sectors = current.shape[0]
    alpha = 2.0 * math.pi / sectors
    m = int(math.floor(math.radians(max_shift_deg) / alpha))
    shifts = np.arange(-m, m + 1, dtype=np.int64)
    chi = chi2_shifts(current, reference, shifts)
    lo = float(chi.min())
    ties = shifts[chi <= lo + tie_tolerance * max(abs(lo), 1e-12)]
    candidates = theta_used_rad - ties * alpha
    nearest = int(np.argmin(np.abs(wrap_angle(candidates - theta_pred_rad))))
    return float(wrap_angle(candidates[nearest])), lo


def orientation_update(theta_m_rad: float, theta_bar_rad: float, k: float) -> float:
    """Eq. 8: theta_hat = Theta_M + K (theta_bar - Theta_M), with the difference taken on the circle."""
    two_pi = 2.0 * math.pi
    d = (theta_bar_rad - theta_m_rad + math.pi) % two_pi - math.pi  # wrap_angle, on floats
    return (theta_m_rad + k * d + math.pi) % two_pi - math.pi


def wrap_angle(a: np.ndarray | float) -> np.ndarray:
    """Angle(s) wrapped to [-pi, pi)."""
    return np.mod(np.asarray(a, dtype=np.float64) + math.pi, 2.0 * math.pi) - math.pi
