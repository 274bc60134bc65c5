"""The evaluation's vectorized maths against the loop twins of ``eval_naive.py`` on many random inputs.

Tolerance: 1e-9 absolute on metre / radian quantities (both sides are float64 with different operation
orders; the differences seen are below 1e-12). Counts and indices must match exactly.
"""

from __future__ import annotations

import math

import eval_naive as naive
import numpy as np
import pytest

from histloc_cli.evaluate.figures import chi2_over_shifts, xy_histograms
from histloc_cli.evaluate.metrics import (
    held_lock_index,
    hold_durations_s,
    position_nees,
    relative_errors,
    settle_index,
)
from histloc_cli.evaluate.relations import error_statistics, relation_errors
from histloc_cli.evaluate.sync import GroundTruth

TOL = 1e-9
CASES = 300


def random_ground_truth(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = int(rng.integers(1, 40))
    t = np.cumsum(rng.integers(1, 50_000_000, size=n)).astype(np.int64) + 1_704_067_200_000_000_000
    pose = np.column_stack([rng.uniform(-20, 20, n), rng.uniform(-20, 20, n), rng.uniform(-4, 4, n)])
    # smooth-ish yaw: consecutive steps below pi, as a real trajectory sampled fast enough
    pose[:, 2] = np.cumsum(rng.uniform(-2.5, 2.5, n))
    n_k = int(rng.integers(0, 4))
    kid = np.sort(rng.integers(int(t[0]) - 10, int(t[-1]) + 10, size=n_k)).astype(np.int64)
    return t, pose, kid


def test_settle_index_matches_naive() -> None:
    rng = np.random.default_rng(11)
    for _ in range(CASES):
        n = int(rng.integers(0, 30))
        below = rng.random(n) < rng.uniform(0.2, 1.0)
        if n and rng.random() < 0.3:
            below[int(rng.integers(0, n)) :] = True
        assert settle_index(below) == naive.settle_index(below.tolist())


def test_ground_truth_interpolation_matches_naive() -> None:
    rng = np.random.default_rng(12)
    for _ in range(CASES):
        t, pose, kid = random_ground_truth(rng)
        gt = GroundTruth.from_arrays(t, pose, kid)
        q = rng.integers(int(t[0]), int(t[-1]) + 1, size=8).astype(np.int64)
        q = np.concatenate([q, t[:3], kid[(kid >= t[0]) & (kid <= t[-1])]])
        got, path, _seg = gt.at(q)
        for k, tq in enumerate(q.tolist()):
            x, y, yaw, p = naive.gt_at(t.tolist(), [tuple(r) for r in pose.tolist()], kid.tolist(), tq)
            assert got[k, 0] == pytest.approx(x, abs=TOL)
            assert got[k, 1] == pytest.approx(y, abs=TOL)
            assert abs(math.remainder(got[k, 2] - yaw, 2 * math.pi)) < TOL
            assert path[k] == pytest.approx(p, abs=TOL)


def test_relative_errors_match_naive() -> None:
    rng = np.random.default_rng(13)
    for _ in range(CASES):
        n = int(rng.integers(0, 25))
        gt = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(-3, 3, n)])
        est = gt + rng.normal(0, 0.3, (n, 3))
        path = np.cumsum(rng.uniform(0, 0.8, n))
        seg = np.cumsum(rng.random(n) < 0.1)
        delta = float(rng.uniform(0.1, 3.0))
        trans, yaw, dist = relative_errors(pose_est=est, pose_gt=gt, path_m=path, segment=seg, delta_m=delta)
        n_trans, n_yaw, n_dist = naive.relative_errors(est, gt, path, seg, delta)
        assert trans.size == len(n_trans)
        np.testing.assert_allclose(trans, n_trans, rtol=0, atol=TOL)
        np.testing.assert_allclose(yaw, n_yaw, rtol=0, atol=TOL)
        np.testing.assert_allclose(dist, n_dist, rtol=0, atol=TOL)


def test_position_nees_matches_naive() -> None:
    rng = np.random.default_rng(14)
    for _ in range(CASES):
        n = int(rng.integers(0, 12))
        err = rng.normal(0, 1, (n, 2))
        a = rng.normal(0, 1, (n, 3, 3))
        cov = a @ np.transpose(a, (0, 2, 1))
        bad = rng.random(n) < 0.2
        cov[bad, 0, 0] = -1.0  # not positive definite: dropped by both
        got = position_nees(err, cov)
        np.testing.assert_allclose(got, naive.nees(err, cov), rtol=1e-9, atol=TOL)


def test_chi2_over_shifts_matches_naive() -> None:
    rng = np.random.default_rng(15)
    for _ in range(CASES):
        n = int(rng.integers(1, 40))
        a = np.where(rng.random(n) < 0.4, 0.0, rng.uniform(0, 5, n))
        b = np.where(rng.random(n) < 0.4, 0.0, rng.uniform(0, 5, n))
        np.testing.assert_allclose(
            chi2_over_shifts(a, b), naive.chi2_over_shifts(a.tolist(), b.tolist()), rtol=1e-12, atol=TOL
        )


def test_chi2_minimum_finds_a_known_rotation() -> None:
    rng = np.random.default_rng(16)
    h = np.where(rng.random(360) < 0.5, 0.0, rng.uniform(0.5, 4.0, 360))
    rotated = np.roll(h, 37)  # H(k) is H(k-1) turned by +37 sectors
    chi2 = chi2_over_shifts(rotated, h)
    assert int(np.argmin(chi2)) == 37
    assert chi2[37] == 0.0


def test_xy_histograms_match_naive() -> None:
    rng = np.random.default_rng(17)
    for _ in range(CASES):
        r, c = int(rng.integers(1, 15)), int(rng.integers(1, 15))
        grid = rng.choice(np.array([100, 0, -1], dtype=np.int8), size=(r, c))
        hx, hy = xy_histograms(grid)
        nx, ny = naive.xy_histograms(grid)
        assert hx.tolist() == nx
        assert hy.tolist() == ny
        assert int(hx.sum()) == r * c


def test_hold_durations_match_naive() -> None:
    rng = np.random.default_rng(18)
    for _ in range(CASES):
        t = np.sort(rng.uniform(0, 10, int(rng.integers(0, 20))))
        end = float(rng.uniform(0, 12))
        np.testing.assert_allclose(hold_durations_s(t, end), naive.hold_durations(t.tolist(), end), atol=TOL)


def random_lock_case(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    n = int(rng.integers(0, 60))
    path = np.cumsum(rng.uniform(0.0, 1.5, n) * (rng.random(n) < 0.8))  # stops too (equal path values)
    level = rng.uniform(0.2, 1.6)
    err = np.abs(rng.normal(0.0, level, n))
    if n and rng.random() < 0.5:  # a settled tail, so locks are common
        k = int(rng.integers(0, n))
        err[k:] = rng.uniform(0.0, 0.95, n - k)
    # errors exactly at the thresholds: strict comparisons must agree
    if n > 3:
        err[int(rng.integers(0, n))] = 0.5
        err[int(rng.integers(0, n))] = 1.0
    return err, path


def test_held_lock_matches_naive() -> None:
    rng = np.random.default_rng(21)
    found = 0
    for _ in range(CASES * 2):
        err, path = random_lock_case(rng)
        dist = float(rng.choice([10.0, 3.0, 0.0]))
        got = held_lock_index(err, path, hold_distance_m=dist)
        assert got == naive.held_lock_index(err.tolist(), path.tolist(), dist=dist)
        found += got is not None
    assert 50 < found < CASES * 2 - 50  # both outcomes are exercised


def test_relation_errors_match_naive() -> None:
    rng = np.random.default_rng(22)
    used_total = 0
    for _ in range(CASES):
        n = int(rng.integers(1, 30))
        t = np.sort(rng.choice(np.arange(10**9, 10**9 + 10**7), size=n, replace=False)).astype(np.int64)
        pose = np.column_stack(
            [rng.uniform(-30, 30, n), rng.uniform(-30, 30, n), np.cumsum(rng.uniform(-2.5, 2.5, n))]
        )
        m = int(rng.integers(1, 15))
        lo, hi = int(t[0]) - 10**5, int(t[-1]) + 10**5
        t1 = rng.integers(lo, hi, m).astype(np.int64)
        t2 = rng.integers(lo, hi, m).astype(np.int64)
        t1[: m // 2] = rng.choice(t, m // 2)  # some relations exactly at estimate stamps
        rel = np.column_stack([rng.uniform(-3, 3, m), rng.uniform(-3, 3, m), rng.uniform(-3.2, 3.2, m)])
        trans, rot, idx = relation_errors(t, pose, t1, t2, rel[:, 0], rel[:, 1], rel[:, 2])
        n_trans, n_rot, n_used = naive.relation_errors(
            t.tolist(),
            [tuple(p) for p in pose.tolist()],
            [(int(a), int(b), *r) for a, b, r in zip(t1, t2, rel.tolist(), strict=True)],
        )
        assert idx.tolist() == n_used
        np.testing.assert_allclose(trans, n_trans, rtol=0, atol=TOL)
        np.testing.assert_allclose(rot, n_rot, rtol=0, atol=TOL)
        used_total += len(n_used)
        if n_trans:
            stats = error_statistics(np.asarray(trans))
            mean, std = naive.mean_std(n_trans)
            sq_mean, sq_std = naive.mean_std([v * v for v in n_trans])
            assert stats["n"] == len(n_trans)
            assert stats["mean"] == pytest.approx(mean, abs=TOL)
            assert stats["std"] == pytest.approx(std, abs=TOL)
            assert stats["squared_mean"] == pytest.approx(sq_mean, abs=TOL)
            assert stats["squared_std"] == pytest.approx(sq_std, abs=TOL)
    assert used_total > CASES  # the span filter does not drop everything
