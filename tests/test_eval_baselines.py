"""The evaluator's baselines: calibrated odometry and odometry + compass, anchored at the true start."""

from __future__ import annotations

import dataclasses
import math

import eval_fixtures as fx
import numpy as np
import pytest

from histloc_cli.evaluate.baselines import anchored_baselines, odometry_heading_drift
from histloc_cli.evaluate.sync import GroundTruth, wrap_angle_rad


def _perfect_run(offset: tuple[float, float, float]) -> tuple[object, GroundTruth]:
    """A run whose odometry is the truth seen from another frame, and whose compass reads the true yaw."""
    run = fx.make_run(kidnap_s=None, duration_s=40.0)
    gt = GroundTruth.from_arrays(run.gt_t_ns, run.gt_pose, np.zeros(0, np.int64))
    ox, oy, oth = offset
    c, s = math.cos(oth), math.sin(oth)
    rel = run.gt_pose[:, :2] - run.gt_pose[0, :2]
    odom = np.empty_like(run.gt_pose)
    odom[:, 0] = ox + c * rel[:, 0] - s * rel[:, 1]
    odom[:, 1] = oy + s * rel[:, 0] + c * rel[:, 1]
    odom[:, 2] = wrap_angle_rad(run.gt_pose[:, 2] + oth)
    run = dataclasses.replace(
        run, odom_t_ns=run.gt_t_ns.copy(), odom_pose=odom,
        compass_t_ns=run.gt_t_ns.copy(), compass_heading_rad=run.gt_pose[:, 2].copy(),
    )
    return run, gt


@pytest.mark.parametrize("offset", [(0.0, 0.0, 0.0), (3.0, -2.0, 1.2), (-7.5, 4.0, -2.9)])
def test_error_free_odometry_and_compass_reproduce_the_truth(offset: tuple[float, float, float]) -> None:
    run, gt = _perfect_run(offset)
    t, odom, compass = anchored_baselines(run, gt)  # type: ignore[arg-type]
    truth = gt.at(t)[0]
    assert np.max(np.hypot(*(odom[:, :2] - truth[:, :2]).T)) < 1e-9
    assert np.max(np.abs(wrap_angle_rad(odom[:, 2] - truth[:, 2]))) < 1e-9
    # dead reckoning with the true heading: the error is the chord-vs-arc error of 50 Hz steps only
    assert np.max(np.hypot(*(compass[:, :2] - truth[:, :2]).T)) < 0.02
    assert np.max(np.abs(wrap_angle_rad(compass[:, 2] - truth[:, 2]))) < 1e-9


def test_baselines_start_at_the_true_start_pose() -> None:
    run = fx.make_run(kidnap_s=None)
    gt = GroundTruth.from_arrays(run.gt_t_ns, run.gt_pose, np.zeros(0, np.int64))
    t, odom, compass = anchored_baselines(run, gt)
    start = gt.at(t[:1])[0][0]
    np.testing.assert_allclose(odom[0], start, atol=1e-12)
    np.testing.assert_allclose(compass[0, :2], start[:2], atol=1e-12)
    # the fixture's odometry has a 2 % yaw-rate error, so it drifts away from the truth as it goes
    end = gt.at(t[-1:])[0][0]
    assert math.hypot(odom[-1, 0] - end[0], odom[-1, 1] - end[1]) > 0.05


def test_odometry_heading_drift_recovers_known_terms() -> None:
    """Odometry built from a truth path with a known heading error per metre, per radian and per second:
    the fit gives those terms back, over the whole path and per part."""
    rng = np.random.default_rng(4)
    dt = 0.1
    n = 6000
    v = 0.4 + 0.1 * np.sin(np.arange(n) * 0.01)
    w = 0.5 * np.sin(np.arange(n) * 0.003) + 0.05 * rng.standard_normal(n)
    true_yaw = np.concatenate([[0.0], np.cumsum(w * dt)])
    ds = np.concatenate([[0.0], v * dt])
    per_m, per_rad, per_s = math.radians(1.5), math.radians(-2.0), math.radians(0.3)
    # true turn = odometry turn + per_m ds + per_rad dth_odo + per_s dt  ->  dth_odo from the true turn
    dth_odo = (np.diff(true_yaw) - per_m * ds[1:] - per_s * dt) / (1.0 + per_rad)
    odo_yaw = np.concatenate([[0.3], 0.3 + np.cumsum(dth_odo)])
    ox = np.cumsum(ds * np.cos(odo_yaw))
    oy = np.cumsum(ds * np.sin(odo_yaw))
    t = (np.arange(n + 1) * dt * 1e9).astype(np.int64)
    gt = np.column_stack([np.zeros(n + 1), np.zeros(n + 1), true_yaw])  # only the truth's yaw is used
    odom = np.column_stack([ox, oy, odo_yaw])
    for fit in odometry_heading_drift(t, odom, t, gt) + odometry_heading_drift(t, odom, t, gt, parts=3):
        assert fit["per_m"] == pytest.approx(1.5, abs=0.05)
        assert fit["per_rad"] == pytest.approx(-2.0, abs=0.05)
        assert fit["per_s"] == pytest.approx(0.3, abs=0.02)
        assert fit["per_abs_rad"] == pytest.approx(0.0, abs=0.05)
