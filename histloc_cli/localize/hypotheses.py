"""§4: the set of pose hypotheses, their probabilities, pruning and merging.

Each hypothesis h_j is a position with its own IMM state (:mod:`histloc_cli.localize.imm`) and a
probability P(h_j). Probabilities are kept as logarithms so that sharp likelihoods do not underflow.
"""

from __future__ import annotations

import math

import numpy as np

from histloc_cli.jit import njit
from histloc_cli.localize.imm import ImmState
from histloc_cli.localize.order_stat import kth_smallest

# the localizer's mode in an update: the global search (§4), tracking one hypothesis, or an update without
# enough readings (it only predicts)
MODE_GLOBAL = "global"
MODE_TRACKING = "tracking"
MODE_NO_DATA = "no_data"


class HypothesisSet:
    """Hypotheses: IMM states (H, ...) and log-probabilities (H,) (normalized so that sum P = 1)."""

    def __init__(self, n_models: int) -> None:
        self.n_models = n_models
        self.state = ImmState(
            np.zeros((0, n_models, 2)), np.zeros((0, n_models, 2, 2)), np.zeros((0, n_models))
        )
        self.log_p = np.zeros(0)

    def __len__(self) -> int:
        return int(self.log_p.shape[0])

    @property
    def p(self) -> np.ndarray:
        return np.exp(self.log_p)

    def clear(self) -> None:
        self.state = self.state.select(np.zeros(0, dtype=np.int64))
        self.log_p = np.zeros(0)

    def add(self, xy: np.ndarray, log_w: np.ndarray, *, sigma_m: float) -> None:
        """Append new hypotheses at xy (K, 2) with unnormalized log weights (K,) (call normalize after)."""
        new = ImmState.new(xy, sigma_m=sigma_m, n_models=self.n_models)
        self.state = ImmState.concat(self.state, new)
        self.log_p = np.concatenate([self.log_p, log_w])

    def normalize(self) -> None:
        if len(self):
            m = self.log_p.max()
            self.log_p = self.log_p - (m + np.log(np.exp(self.log_p - m).sum()))

    def keep(self, idx: np.ndarray) -> None:
        self.state = self.state.select(idx)
        self.log_p = self.log_p[idx]

    def merge(self, distance_m: float) -> None:
        """Merge hypotheses closer than distance_m: the more probable keeps its state, adds the other's P."""
        if len(self) < 2:
            return
        order = np.argsort(-self.log_p, kind="stable")
        xy, _ = self.state.combined()
        log_p = self.log_p.copy()
        kept = np.empty(len(self), dtype=np.int64)
        n_kept = _merge(np.ascontiguousarray(xy), order.astype(np.int64), float(distance_m), log_p, kept)
        idx = kept[:n_kept].copy()
        self.state = self.state.select(idx)
        self.log_p = log_p[idx]

    def prune(self, *, gamma_factor: float, max_count: int) -> None:
        """Drop P(h_j) < gamma, gamma = gamma_factor * mean P (§4); keep at most max_count (most probable)."""
        if not len(self):
            return
        self.normalize()
        gamma = gamma_factor / len(self)  # mean P is 1 / H after normalization
        order = np.argsort(-self.log_p, kind="stable")
        order = order[self.log_p[order] >= np.log(gamma)][:max_count]
        if order.size == 0:
            order = np.argsort(-self.log_p, kind="stable")[:1]
        self.keep(np.sort(order))
        self.normalize()

    def best(self) -> int:
        return int(np.argmax(self.log_p))


@njit
def _merge(xy: np.ndarray, order: np.ndarray, distance_m: float, log_p: np.ndarray, kept: np.ndarray) -> int:
    """Greedy merge in ``order`` (most probable first): a hypothesis within distance_m of an earlier kept
    one (the first such, in keeping order) adds its probability to it (log-sum-exp, in place in log_p).

    xy float64 (H, 2), order int64 (H,); fills kept int64 (H,) and returns how many were kept.
    """
    n_kept = 0
    d2max = distance_m * distance_m
    for oi in range(order.shape[0]):
        i = order[oi]
        target = -1
        for q in range(n_kept):
            j = kept[q]
            dx = xy[i, 0] - xy[j, 0]
            dy = xy[i, 1] - xy[j, 1]
            if dx * dx + dy * dy < d2max:
                target = j
                break
        if target < 0:
            kept[n_kept] = i
            n_kept += 1
        else:
            a = log_p[target]
            b = log_p[i]
            hi = max(a, b)
            log_p[target] = hi + math.log(math.exp(a - hi) + math.exp(b - hi))
    return n_kept


@njit
def _nms_scan(
    xy: np.ndarray,
    score: np.ndarray,
    idx: np.ndarray,
    alive: np.ndarray,
    sep2: float,
    count: int,
    k: int,
    out: np.ndarray,
) -> int:
    """Rounds of non-maximum suppression over the positions idx (ascending): take the best alive score
    (first of equals), suppress every alive position closer than sqrt(sep2), until count are chosen or none
    is alive. Continues out from k; returns the new k."""
    best = -1
    for i in idx:
        if alive[i] and (best < 0 or score[i] > score[best]):
            best = i
    while k < count and best >= 0:
        out[k] = best
        k += 1
        bx = xy[best, 0]
        by = xy[best, 1]
        # one pass: suppress around the chosen position and find the best survivor (first of equals) for
        # the next round; the same choices as a separate suppression and search pass, half the passes
        best = -1
        for i in idx:
            if alive[i]:
                dx = xy[i, 0] - bx
                dy = xy[i, 1] - by
                if dx * dx + dy * dy < sep2:
                    alive[i] = False
                elif best < 0 or score[i] > score[best]:
                    best = i
    return k


@njit
def _select_candidates(
    xy: np.ndarray, score: np.ndarray, count: int, separation_m: float, out: np.ndarray, top: int = 512
) -> int:
    """Non-maximum suppression: repeatedly take the best finite score (first of equals), then suppress
    every position closer than separation_m to it. xy float64 (N, 2), score float64 (N,) (not modified);
    fills out int64 (count,) and returns how many were chosen.

    With many positions, the rounds first run over the ``top`` best scores only (every other score is
    strictly lower, so while one of them is alive the choice is the same as over all positions); only if
    they are all suppressed before ``count`` are chosen do the rest of the rounds scan every position,
    alive unless near an earlier choice. Same choices, a fraction of the work (2709 nodes, 20 choices).
    """
    n = score.shape[0]
    alive = np.empty(n, dtype=np.bool_)
    n_finite = 0
    for m in range(n):
        alive[m] = math.isfinite(score[m])
        n_finite += alive[m]
    sep2 = separation_m * separation_m
    everything = np.arange(n)
    if not (sep2 > 0.0 and n_finite > 2 * top):
        return _nms_scan(xy, score, everything, alive, sep2, count, int(0), out)  # noqa: UP018 - int(), not a literal: one signature
    finite = np.empty(n_finite, dtype=np.float64)
    j = 0
    for m in range(n):
        if alive[m]:
            finite[j] = score[m]
            j += 1
    thr = kth_smallest(finite, n_finite - top)  # the top-th largest finite score (= np.partition's)
    best_idx = np.flatnonzero(alive & (score >= thr))
    k = _nms_scan(xy, score, best_idx, alive, sep2, count, int(0), out)  # noqa: UP018
    if k == count:
        return k
    # the best ones are used up: every other finite position is alive unless near an earlier choice
    for m in range(n):
        if alive[m] and score[m] < thr:
            for c in range(k):
                dx = xy[m, 0] - xy[out[c], 0]
                dy = xy[m, 1] - xy[out[c], 1]
                if dx * dx + dy * dy < sep2:
                    alive[m] = False
                    break
    return _nms_scan(xy, score, everything, alive, sep2, count, k, out)


def select_candidates(xy: np.ndarray, score: np.ndarray, *, count: int, separation_m: float) -> np.ndarray:
    """Indices of up to ``count`` best-scoring positions xy (N, 2), none closer than separation_m (NMS)."""
    if xy.ndim != 2 or xy.shape[1] != 2 or score.shape != (xy.shape[0],):
        raise ValueError(f"xy must be (N, 2) and score (N,), got {xy.shape} and {score.shape}")
    if count < 0 or separation_m < 0:
        raise ValueError("count and separation_m must be >= 0")
    out = np.empty(count, dtype=np.int64)
    k = _select_candidates(
        np.ascontiguousarray(xy, dtype=np.float64),
        np.ascontiguousarray(score, dtype=np.float64),
        int(count),
        float(separation_m),
        out,
    )
    return out[:k].copy()


def merge_same_headings(
    headings_rad: np.ndarray, log_w: np.ndarray, tol_rad: float
) -> tuple[np.ndarray, np.ndarray]:
    """Heading hypotheses that came to the same heading are one: from the most probable down, a heading
    within ``tol_rad`` of one already kept adds its weight (log-sum-exp) to the nearest such. Returns the
    indices kept, in their original order, and their log weights."""
    w = np.asarray(log_w, dtype=np.float64).copy()
    kept: list[int] = []
    for i in np.argsort(-w, kind="stable"):
        d = np.array([abs(math.remainder(float(headings_rad[i] - headings_rad[j]), math.tau)) for j in kept])
        if d.size and float(d.min()) <= tol_rad:
            j = kept[int(np.argmin(d))]
            w[j] = float(np.logaddexp(w[j], w[i]))
        else:
            kept.append(int(i))
    idx = np.array(sorted(kept), dtype=np.int64)
    return idx, w[idx]
