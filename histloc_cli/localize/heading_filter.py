"""A histogram filter over the tracked heading, for tracking without a compass (``structure.filter*``).

The paper's eq. 8 is a fixed-gain average of one reading per update: theta_hat = Theta_M + K (theta_bar -
Theta_M). Without a compass the readings it gets are weak: the structural heading of a sonar window is
multi-modal (the sonar cone bends the lines the end points make, so a second peak a few degrees off the
true one is common), and the OVT's Theta_M follows the grid it is given. Taking the reading nearest
theta_bar and averaging it in locks onto a wrong peak for minutes (measured on the Intel pseudo-sonar log:
the tracked heading 6-7 degrees off in the median while the position was right).

This module keeps instead a discrete belief over the heading error o = theta - theta_bar on a grid of
offsets (``half_deg``, ``step_deg``), the same histogram idea the paper uses for position:

* prediction: the belief of the last update, blurred by the odometry's heading noise (eq. 7's variance);
* measurements, multiplied in: every structural candidate heading at once (a mixture weighted by its peak
  strength, with an outlier floor), the OVT's Theta_M (a Gaussian with an outlier floor), and the end points
  of the window scored in the map's likelihood field at the tracked position for every offset (the evidence
  the heading hypotheses are weighed with, turned into a likelihood over heading);
* estimate: the belief's mean and variance; the grid is then re-centred on it.

Because the belief is carried from update to update, a reading that is sometimes right and sometimes off by
a few degrees is averaged by the evidence it has, not by its order; and the end points decide between the
structure's peaks.
"""

from __future__ import annotations

import math

import numpy as np


class HeadingFilter:
    """Belief over heading offsets relative to the prediction, log-probabilities on a fixed grid."""

    def __init__(self, half_deg: float, step_deg: float) -> None:
        n = int(round(half_deg / step_deg))
        self.step = math.radians(step_deg)
        self.offsets = np.arange(-n, n + 1, dtype=np.float64) * self.step  # rad, relative to theta_bar
        self.log_p = np.zeros(self.offsets.size)

    def start(self, sigma_rad: float) -> None:
        """A Gaussian belief of std ``sigma_rad`` around the current estimate."""
        s = max(sigma_rad, self.step)
        self.log_p = -0.5 * (self.offsets / s) ** 2
        self._normalize()

    def predict(self, sigma_rad: float) -> None:
        """Eq. 7's uncertainty: the belief convolved with a Gaussian of std ``sigma_rad`` (the offsets are
        relative to theta_bar, so the odometry turn itself moves nothing)."""
        s_bins = sigma_rad / self.step
        if s_bins < 0.25:
            return
        half = min(int(math.ceil(4 * s_bins)), self.offsets.size - 1)
        k = np.arange(-half, half + 1, dtype=np.float64)
        kern = np.exp(-0.5 * (k / s_bins) ** 2)
        kern /= kern.sum()
        p = np.exp(self.log_p - self.log_p.max())
        q = np.convolve(p, kern, mode="same")
        self.log_p = np.log(np.maximum(q, 1e-300))
        self._normalize()

    def add_headings(
        self, centres_rad: np.ndarray, strengths: np.ndarray, sigma_rad: float, floor: float
    ) -> None:
        """A reading that says "one of these offsets" (rad, relative to theta_bar), each with its strength:
        log(floor + sum_c s_c exp(-(o - c)^2 / 2 sigma^2)) with the strengths scaled to a maximum of 1."""
        if centres_rad.size == 0:
            return
        s = strengths / float(strengths.max())
        d = self.offsets[:, None] - centres_rad[None, :]
        like = (s[None, :] * np.exp(-0.5 * (d / sigma_rad) ** 2)).sum(axis=1)
        self.log_p += np.log(floor + like)
        self._normalize()

    def add_log_likelihood(self, log_l: np.ndarray) -> None:
        """A measurement given as a log-likelihood per offset (the end points in the likelihood field)."""
        self.log_p += log_l - float(log_l.max())
        self._normalize()

    def estimate(self) -> tuple[float, float]:
        """The belief's mean offset [rad] and variance [rad^2]."""
        p = np.exp(self.log_p - self.log_p.max())
        p /= p.sum()
        mean = float((p * self.offsets).sum())
        var = float((p * (self.offsets - mean) ** 2).sum())
        return mean, var

    def recentre(self, shift_rad: float) -> None:
        """Make the offsets relative to theta_bar + shift_rad (the new estimate): p'(o) = p(o + shift)."""
        if shift_rad == 0.0:
            return
        lo = float(self.log_p.min())
        self.log_p = np.interp(self.offsets + shift_rad, self.offsets, self.log_p, left=lo, right=lo)
        self._normalize()

    def _normalize(self) -> None:
        m = float(self.log_p.max())
        self.log_p -= m + math.log(float(np.exp(self.log_p - m).sum()))
