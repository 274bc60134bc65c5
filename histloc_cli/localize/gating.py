"""Soft gating (§1, §4): the validation region of a hypothesis and the feasibility of its match.

The validation region is the ellipse ``(z - x)^T S^-1 (z - x) <= gate_chi2`` around the predicted
position x, with S = P + R the innovation covariance. Matching searches the axis-aligned box around it
(the "small cube P" of §4), clamped to ``[min_gate_cells, max_gate_cells]`` per axis; a best match outside
the ellipse is rejected. A match is *feasible* when its score reaches ``feasible_ratio`` times the running
mean of the tracked hypothesis's accepted scores. On a sonar log the 2-D fit's score is judged against the
log's own reference, the median fit of its sure tracks (:class:`FitReference`; a departure from the paper).
"""

from __future__ import annotations

import bisect
import math
from collections import deque

import numpy as np


def gate_half_cells(
    S: np.ndarray, *, gate_chi2: float, resolution_m: float, min_cells: int, max_cells: int
) -> tuple[int, int]:
    """Half-size (x, y) [cells] of the box holding the validation ellipse of innovation cov. S (2, 2)."""
    hx = math.sqrt(max(gate_chi2 * float(S[0, 0]), 0.0)) / resolution_m
    hy = math.sqrt(max(gate_chi2 * float(S[1, 1]), 0.0)) / resolution_m
    return (
        int(min(max(math.ceil(hx), min_cells), max_cells)),
        int(min(max(math.ceil(hy), min_cells), max_cells)),
    )


def inside_gate(z: np.ndarray, x: np.ndarray, S: np.ndarray, *, gate_chi2: float) -> bool:
    """True if position z (2,) lies in the validation region of prediction x (2,) with covariance S (2, 2)."""
    nx = float(z[0] - x[0])
    ny = float(z[1] - x[1])
    s00, s01, s10, s11 = float(S[0, 0]), float(S[0, 1]), float(S[1, 0]), float(S[1, 1])
    det = s00 * s11 - s01 * s10
    if not det > 0.0:
        raise ValueError("the innovation covariance S must be positive definite")
    d2 = (nx * (s11 * nx - s01 * ny) + ny * (s00 * ny - s10 * nx)) / det  # nu^T S^-1 nu
    return d2 <= gate_chi2


class FeasibilityMonitor:
    """Running mean of accepted match scores; counts infeasible updates in a row.

    ``fail_travel_m`` (``gating.fail_travel_m``): a miss while the odometry has moved less than this since the
    last feasible update (:meth:`moved`) does not count toward ``fail_updates``. A robot that stands, turns
    on the spot or creeps past a person cannot have left its tracked position by much without its wheels
    saying so: such misses are the world changing, not the track. 0 = every miss counts (the paper's
    rule); docs/localizer.md, "Misses while the robot hardly moves"."""

    def __init__(self, *, ratio: float, length: int, fail_updates: int, fail_travel_m: float = 0.0) -> None:
        self.ratio = ratio
        self.length = length
        self.fail_updates = fail_updates
        self.fail_travel_m = fail_travel_m
        self.mean = 0.0
        self.count = 0
        self.fails = 0
        self.travel_m = 0.0  # odometry travel since the last feasible update (or the reset)

    def reset(self) -> None:
        self.mean = 0.0
        self.count = 0
        self.fails = 0
        self.travel_m = 0.0

    def moved(self, dist_m: float) -> None:
        """The odometry's travel of this update, before it is recorded."""
        self.travel_m += dist_m

    @property
    def still(self) -> bool:
        """Whether the robot has moved less than ``fail_travel_m`` since the last feasible update (a miss
        now does not count)."""
        return self.travel_m < self.fail_travel_m

    def settle(self, fails: int, *, fails_before: int, still: bool) -> None:
        """The misses in a row after an update :meth:`record` did not see (the compiled tracking step counts
        every miss, run with its limit lifted while ``still``): the same rule as :meth:`record`."""
        if fails == 0:
            self.fails, self.travel_m = 0, 0.0
        else:
            self.fails = fails_before if still else fails

    def feasible(self, score: float) -> bool:
        """Whether ``score`` is feasible against the running mean (always, until the mean exists)."""
        return self.count < 3 or score >= self.ratio * self.mean

    def record(self, score: float, ok: bool) -> bool:
        """Record an update; returns True when the tracked hypothesis has failed (go global)."""
        if ok:
            self.fails = 0
            self.travel_m = 0.0
            self.count = min(self.count + 1, self.length)
            self.mean += (score - self.mean) / self.count
        elif not self.still:
            self.fails += 1
        return self.fails >= self.fail_updates


class FitReference:
    """The fit score this log's sensor reaches on a sure track: the median of the last ``length`` fit
    scores (geometric-mean likelihood per end point) of tracked estimates at level OK (by every rule but
    the one this reference sets).

    How well end points fit the map depends on the sensor (a sonar ring's cones, crosstalk and specular
    misses against a laser's nearest ranges) more than on the place, so a bound on the score in absolute
    terms, tuned on one sensor, misjudges another. The reference belongs to the log, not to a track or a
    heading hypothesis: it survives lost tracks. ``count`` is the number of scores held."""

    def __init__(self, *, length: int) -> None:
        self.length = length
        self.scores: deque[float] = deque()  # in the order they came
        self._sorted: list[float] = []  # the same, sorted: the median without a sort per update

    @property
    def count(self) -> int:
        return len(self.scores)

    def add(self, score: float) -> None:
        if len(self.scores) == self.length:
            oldest = self.scores.popleft()
            del self._sorted[bisect.bisect_left(self._sorted, oldest)]
        self.scores.append(score)
        bisect.insort(self._sorted, score)

    def median(self) -> float:
        """The median of the scores held (``nan`` while there are none); the mean of the middle two for an
        even count, as ``numpy.median``."""
        n = len(self._sorted)
        if not n:
            return math.nan
        if n % 2:
            return self._sorted[n // 2]
        return (self._sorted[n // 2 - 1] + self._sorted[n // 2]) / 2.0
