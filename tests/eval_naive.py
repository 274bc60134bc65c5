"""Plain-Python loop twins of the evaluation's vectorized maths (compared in ``test_eval_naive.py``).

Each twin follows the definition in the module docstrings literally, one sample at a time, with SE(2)
matrices where poses are composed; none shares code with the implementation.
"""

from __future__ import annotations

import math

import numpy as np


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def settle_index(below: list[bool]) -> int | None:
    if not below or not below[-1]:
        return None
    i = len(below)
    while i > 0 and below[i - 1]:
        i -= 1
    return i


def gt_at(
    gt_t: list[int], gt_pose: list[tuple[float, float, float]], kidnaps: list[int], t: int
) -> tuple[float, float, float, float]:
    """(x, y, yaw, path) of the ground truth at ``t``: interpolate inside t's kidnap segment only."""

    def seg(time: int) -> int:
        return sum(1 for k in kidnaps if k <= time)

    path = [0.0]
    for i in range(1, len(gt_t)):
        step = (
            0.0
            if seg(gt_t[i]) != seg(gt_t[i - 1])
            else math.hypot(gt_pose[i][0] - gt_pose[i - 1][0], gt_pose[i][1] - gt_pose[i - 1][1])
        )
        path.append(path[-1] + step)
    s = seg(t)
    idx = [i for i in range(len(gt_t)) if seg(gt_t[i]) == s]
    if not idx:
        idx = [max(i for i in range(len(gt_t)) if gt_t[i] <= t)]
    if t <= gt_t[idx[0]]:
        i = idx[0]
        return (*gt_pose[i][:2], wrap(gt_pose[i][2]), path[i])
    if t >= gt_t[idx[-1]]:
        i = idx[-1]
        return (*gt_pose[i][:2], wrap(gt_pose[i][2]), path[i])
    for a, b in zip(idx[:-1], idx[1:], strict=True):
        if gt_t[a] <= t <= gt_t[b]:
            f = (t - gt_t[a]) / (gt_t[b] - gt_t[a])
            pa, pb = gt_pose[a], gt_pose[b]
            yaw = wrap(pa[2] + f * wrap(pb[2] - pa[2]))
            return (
                pa[0] + f * (pb[0] - pa[0]),
                pa[1] + f * (pb[1] - pa[1]),
                yaw,
                path[a] + f * (path[b] - path[a]),
            )
    raise AssertionError("unreachable")


def se2(p: tuple[float, float, float] | np.ndarray) -> np.ndarray:
    c, s = math.cos(p[2]), math.sin(p[2])
    return np.array([[c, -s, p[0]], [s, c, p[1]], [0.0, 0.0, 1.0]])


def relative_errors(
    est: np.ndarray, gt: np.ndarray, path: np.ndarray, seg: np.ndarray, delta: float
) -> tuple[list[float], list[float], list[float]]:
    trans, yaw, dist = [], [], []
    n = len(path)
    for i in range(n):
        j = next((k for k in range(n) if path[k] >= path[i] + delta), None)
        if j is None or seg[j] != seg[i]:
            continue
        d_est = np.linalg.inv(se2(est[i])) @ se2(est[j])
        d_gt = np.linalg.inv(se2(gt[i])) @ se2(gt[j])
        e = np.linalg.inv(d_gt) @ d_est
        trans.append(math.hypot(e[0, 2], e[1, 2]))
        yaw.append(abs(math.atan2(e[1, 0], e[0, 0])))
        dist.append(path[j] - path[i])
    return trans, yaw, dist


def nees(err: np.ndarray, cov: np.ndarray) -> list[float]:
    out = []
    for e, c in zip(err, cov, strict=True):
        block = c[:2, :2]
        sym = 0.5 * (block + block.T)
        if not (np.all(np.isfinite(sym)) and sym[0, 0] > 0 and np.linalg.det(sym) > 0):
            continue
        out.append(float(e @ np.linalg.solve(sym, e)))
    return out


def chi2_over_shifts(a: list[float], b: list[float]) -> list[float]:
    n = len(a)
    out = []
    for s in range(n):
        total = 0.0
        for i in range(n):
            x, y = a[i], b[(i - s) % n]
            if x + y != 0:
                total += (x - y) ** 2 / (x + y)
        out.append(total)
    return out


def xy_histograms(grid: np.ndarray) -> tuple[list[list[int]], list[list[int]]]:
    rows, cols = grid.shape
    hx = [[0] * cols for _ in range(3)]
    hy = [[0] * rows for _ in range(3)]
    for r in range(rows):
        for c in range(cols):
            v = int(grid[r, c])
            k = 0 if v == 100 else (2 if v < 0 else 1)
            hx[k][c] += 1
            hy[k][r] += 1
    return hx, hy


def hold_durations(t: list[float], end: float) -> list[float]:
    out = []
    for i in range(len(t)):
        nxt = t[i + 1] if i + 1 < len(t) else max(end, t[i])
        out.append(max(nxt - t[i], 0.0))
    return out


def held_lock_index(
    err: list[float], path: list[float], enter: float = 0.5, hold: float = 1.0, dist: float = 10.0
) -> int | None:
    """The held-lock rule read literally: the first k with err < enter, the run reaching dist further,
    and every later sample within dist of travel below hold."""
    n = len(err)
    for k in range(n):
        if not err[k] < enter:
            continue
        if not path[-1] >= path[k] + dist:
            continue
        if all(err[j] < hold for j in range(k, n) if path[j] <= path[k] + dist):
            return k
    return None


def interpolate(t: list[int], pose: list[tuple[float, float, float]], q: int) -> tuple[float, float, float]:
    """Pose at ``q`` between the bracketing samples (linear, yaw the short way round between them)."""
    for i in range(len(t)):
        if t[i] == q:
            return pose[i]
    for a in range(len(t) - 1):
        if t[a] < q < t[a + 1]:
            f = (q - t[a]) / (t[a + 1] - t[a])
            pa, pb = pose[a], pose[a + 1]
            return (
                pa[0] + f * (pb[0] - pa[0]),
                pa[1] + f * (pb[1] - pa[1]),
                pa[2] + f * wrap(pb[2] - pa[2]),
            )
    raise AssertionError("outside the trajectory")


def relation_errors(
    t: list[int],
    pose: list[tuple[float, float, float]],
    relations: list[tuple[int, int, float, float, float]],
) -> tuple[list[float], list[float], list[int]]:
    """Kümmerle et al.'s errors with SE(2) matrices: E = inv(D_rel) D_est, translation norm and |angle|,
    for the relations (t1, t2, dx, dy, yaw) whose stamps lie inside [t[0], t[-1]]; ``t`` sorted."""
    trans, rot, used = [], [], []
    for i, (t1, t2, dx, dy, dyaw) in enumerate(relations):
        if not (t[0] <= t1 <= t[-1] and t[0] <= t2 <= t[-1]):
            continue
        d_est = np.linalg.inv(se2(interpolate(t, pose, t1))) @ se2(interpolate(t, pose, t2))
        e = np.linalg.inv(se2((dx, dy, dyaw))) @ d_est
        trans.append(math.hypot(e[0, 2], e[1, 2]))
        rot.append(abs(math.atan2(e[1, 0], e[0, 0])))
        used.append(i)
    return trans, rot, used


def mean_std(values: list[float]) -> tuple[float, float]:
    """Mean and population standard deviation, two passes."""
    m = sum(values) / len(values)
    return m, math.sqrt(sum((v - m) ** 2 for v in values) / len(values))
