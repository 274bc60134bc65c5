"""Metrics on synthetic runs whose answers are known from the script in ``eval_fixtures.py``."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import eval_fixtures as fx
import numpy as np
import pytest

from histloc_cli.evaluate.metrics import (
    EvaluationSettings,
    evaluate,
    evaluate_run,
    summary_statistics,
)
from histloc_cli.evaluate.sync import GroundTruth, wrap_angle_rad
from histloc_cli.log.records import EPOCH_NS

DESIGN_KEYS = (
    "position_rmse_m",
    "position_rmse_converged_m",
    "orientation_rmse_deg",
    "converged",
    "convergence_time_s",
    "convergence_distance_m",
)


@pytest.fixture(scope="module")
def case() -> tuple[Any, Any, dict[str, Any]]:
    run = fx.make_run()
    loc = fx.make_localization(run)
    return run, loc, evaluate_run(run, {"histloc": loc})


def ellipse_arc_m(phase0: float, phase1: float) -> float:
    """Arc length of the fixture's ellipse between two phases (fine numeric integration)."""
    a, b = fx.AXES_M
    ph = np.linspace(phase0, phase1, 200_001)
    return float(np.trapezoid(np.hypot(a * np.sin(ph), b * np.cos(ph)), ph))


def walk(value: Any) -> list[Any]:
    if isinstance(value, dict):
        return [x for v in value.values() for x in walk(v)]
    if isinstance(value, list):
        return [x for v in value for x in walk(v)]
    return [value]


def test_layout_has_design_keys_for_every_method(case: tuple[Any, Any, dict[str, Any]]) -> None:
    _run, _loc, m = case
    assert set(m["methods"]) == {"histloc", "odometry", "compass"}
    for name, method in m["methods"].items():
        for key in DESIGN_KEYS + ("recovered", "recovery_distance_m"):
            assert key in method, (name, key)
        assert isinstance(method["converged"], bool)
    assert m["methods"]["histloc"]["cpu_ms_per_update"] is not None
    assert m["methods"]["odometry"]["cpu_ms_per_update"] is None
    assert {"scenario", "seed", "duration_s", "distance_m"} <= set(m["run"])
    assert not any(isinstance(v, float) and not math.isfinite(v) for v in walk(m))


def test_convergence_recovery_and_confident_error_follow_the_script(
    case: tuple[Any, Any, dict[str, Any]],
) -> None:
    _run, _loc, m = case
    h = m["methods"]["histloc"]
    script = fx.Script()
    assert h["converged"] is True
    assert h["convergence_time_s"] == pytest.approx(script.converge_s, abs=1e-9)
    assert h["recovered"] is True
    assert h["recovery_time_s"] == pytest.approx(script.recover_s, abs=1e-9)
    # OK (tracking) but half a lap away, from the kidnap for wrong_ok_s: 15 updates of 0.2 s
    assert h["confidently_wrong_s"] == pytest.approx(script.wrong_ok_s, abs=1e-9)
    assert h["confidently_wrong_fraction"] == pytest.approx(script.wrong_ok_s / 60.0, abs=1e-9)
    # after convergence the error is the script's Gaussian noise: RMSE ~ sigma * sqrt(2) in 2-D
    assert h["position_rmse_converged_m"] == pytest.approx(script.sigma_m * math.sqrt(2), rel=0.15)
    assert h["orientation_rmse_converged_deg"] == pytest.approx(script.sigma_deg, rel=0.15)
    # the covariance logged matches the noise, so NEES is near its expectation 2
    assert h["position_nees_mean"] == pytest.approx(2.0, rel=0.2)
    assert h["hypotheses_max"] == 400
    assert h["updates"] == h["samples"] == 301


def test_distances_are_ground_truth_arc_lengths(case: tuple[Any, Any, dict[str, Any]]) -> None:
    _run, _loc, m = case
    h = m["methods"]["histloc"]
    w = 2 * math.pi / fx.LAP_S
    assert h["convergence_distance_m"] == pytest.approx(ellipse_arc_m(0, 8.0 * w), rel=1e-4)
    assert h["recovery_distance_m"] == pytest.approx(
        ellipse_arc_m(math.pi + 30 * w, math.pi + 39 * w), rel=1e-4
    )
    # the last sample before the kidnap is at 29.98 s; the jump itself is not travelled
    total = ellipse_arc_m(0, 29.98 * w) + ellipse_arc_m(math.pi + 30 * w, math.pi + 60 * w)
    assert m["run"]["distance_m"] == pytest.approx(total, rel=1e-4)


def test_baselines_do_not_recover_from_a_kidnap(case: tuple[Any, Any, dict[str, Any]]) -> None:
    _run, _loc, m = case
    for name in ("odometry", "compass"):
        assert m["methods"][name]["recovered"] is False
        assert m["methods"][name]["recovery_time_s"] is None
    # odometry keeps its drift small before the kidnap: below 0.5 m from the start, so 'converged' at t = 0
    assert m["methods"]["odometry"]["convergence_time_s"] == 0.0
    assert 0.0 < m["methods"]["odometry"]["relative_error_per_m"] < 0.05


def test_no_kidnap_keys_without_kidnaps() -> None:
    run = fx.make_run(kidnap_s=None, duration_s=30.0)
    m = evaluate_run(run, {"histloc": fx.make_localization(run)})
    for method in m["methods"].values():
        assert "recovered" not in method and "recovery_distance_m" not in method
    assert m["methods"]["histloc"]["confidently_wrong_s"] == 0.0


def test_never_converged_gives_false_and_nulls() -> None:
    run = fx.make_run(kidnap_s=None, duration_s=20.0)
    loc = fx.make_localization(run, script=fx.Script(converge_s=100.0))
    h = evaluate_run(run, {"histloc": loc})["methods"]["histloc"]
    assert h["converged"] is False
    assert h["convergence_time_s"] is None and h["convergence_distance_m"] is None
    assert h["position_rmse_converged_m"] is None
    assert h["position_rmse_m"] > 2.0


def test_threshold_setting_changes_convergence(case: tuple[Any, Any, dict[str, Any]]) -> None:
    run, loc, _m = case
    strict = evaluate_run(run, {"histloc": loc}, converge_threshold_m=0.001)["methods"]["histloc"]
    assert strict["converged"] is False
    loose = evaluate_run(run, {"histloc": loc}, converge_threshold_m=20.0)["methods"]["histloc"]
    assert loose["convergence_time_s"] == 0.0
    with pytest.raises(ValueError, match="converge_threshold_m"):
        EvaluationSettings(converge_threshold_m=-1.0)


def test_timing_off_gives_null_cpu() -> None:
    run = fx.make_run(kidnap_s=None, duration_s=20.0)
    loc = fx.make_localization(run, script=fx.Script(record_timing=False))
    assert evaluate_run(run, {"histloc": loc})["methods"]["histloc"]["cpu_ms_per_update"] is None


def test_no_alignment_a_constant_offset_is_error(case: tuple[Any, Any, dict[str, Any]]) -> None:
    run, loc, m = case
    shifted = replace(loc, pose=loc.pose + np.array([0.18, -0.24, 0.0]))  # 0.3 m off, below the threshold
    h = evaluate_run(run, {"histloc": shifted})["methods"]["histloc"]
    assert h["convergence_time_s"] == pytest.approx(8.0)
    # not aligned away: sqrt(0.3^2 + 2 sigma^2) = 0.308 m
    assert h["position_rmse_converged_m"] == pytest.approx(math.hypot(0.3, 0.05 * math.sqrt(2)), rel=0.05)
    assert m["methods"]["histloc"]["position_rmse_converged_m"] < 0.1


def test_several_estimates_are_evaluated_side_by_side(case: tuple[Any, Any, dict[str, Any]]) -> None:
    run, loc, _m = case
    slow = fx.make_localization(run, script=fx.Script(converge_s=12.0, sigma_m=0.1, seed=3))
    m = evaluate_run(run, {"fast": loc, "slow": slow})
    assert list(m["methods"]) == ["fast", "slow", "odometry", "compass"]
    assert m["methods"]["slow"]["convergence_time_s"] == pytest.approx(12.0)
    assert m["methods"]["fast"]["convergence_time_s"] == pytest.approx(8.0)
    # the baselines come from the run, not from whichever estimate file is named first
    moved = replace(slow, baseline_odom_pose=slow.baseline_odom_pose + 0.1)
    m2 = evaluate_run(run, {"moved": moved, "fast": loc})
    assert m2["methods"]["odometry"] == m["methods"]["odometry"]
    assert m2["methods"]["compass"] == m["methods"]["compass"]
    with pytest.raises(ValueError, match="clashes"):
        evaluate_run(run, {"odometry": loc})


def test_estimates_outside_the_run_are_not_evaluated(case: tuple[Any, Any, dict[str, Any]]) -> None:
    run, loc, m = case
    late = replace(loc, pose_t_ns=loc.pose_t_ns + 30 * 10**9)  # the last 30 s fall after the ground truth
    h = evaluate_run(run, {"histloc": late})["methods"]["histloc"]
    assert h["samples"] == 151
    assert m["methods"]["histloc"]["samples"] == 301


def test_summary_statistics_known_values() -> None:
    s = summary_statistics(np.array([3.0, 4.0, 0.0, 5.0]))
    assert s["rmse"] == pytest.approx(math.sqrt(50 / 4))
    assert s["mean"] == 3.0 and s["median"] == 3.5 and s["max"] == 5.0
    assert s["std"] == pytest.approx(math.sqrt((0 + 1 + 9 + 4) / 4))
    assert summary_statistics(np.zeros(0))["rmse"] is None


def test_interpolation_does_not_cross_a_kidnap() -> None:
    t = EPOCH_NS + np.array([0, 100, 200, 300], dtype=np.int64)
    pose = np.array([[0.0, 0, 0], [1.0, 0, 0], [10.0, 10, 0], [11.0, 10, 0]])
    gt = GroundTruth.from_arrays(t, pose, np.array([EPOCH_NS + 150]))
    p, path, seg = gt.at(EPOCH_NS + np.array([50, 120, 150, 170, 250], dtype=np.int64))
    np.testing.assert_allclose(p[:, 0], [0.5, 1.0, 10.0, 10.0, 10.5])  # hold on each side, never 5.5
    np.testing.assert_array_equal(seg, [0, 0, 1, 1, 1])
    np.testing.assert_allclose(path, [0.5, 1.0, 1.0, 1.0, 1.5])
    assert gt.distance_m == 2.0


def test_yaw_interpolates_the_short_way_round() -> None:
    t = EPOCH_NS + np.array([0, 100], dtype=np.int64)
    pose = np.array([[0.0, 0, math.radians(179)], [0.0, 0, math.radians(-179)]])
    gt = GroundTruth.from_arrays(t, pose, np.zeros(0, dtype=np.int64))
    p, _path, _seg = gt.at(np.array([EPOCH_NS + 50]))
    assert abs(abs(p[0, 2]) - math.pi) < 1e-9
    assert float(wrap_angle_rad(np.array(3 * math.pi))) == pytest.approx(-math.pi)


def test_ground_truth_rejects_bad_input() -> None:
    with pytest.raises(ValueError, match="no samples"):
        GroundTruth.from_arrays(np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros(0, np.int64))
    with pytest.raises(ValueError, match="increasing"):
        GroundTruth.from_arrays(np.array([2, 1]), np.zeros((2, 3)), np.zeros(0, np.int64))


def test_series_for_figures_mark_converged_samples(case: tuple[Any, Any, dict[str, Any]]) -> None:
    run, loc, _m = case
    ev = evaluate(run, {"histloc": loc})
    s = ev.series["histloc"]
    assert s.converged_mask is not None
    assert s.settle_t_s == [pytest.approx(8.0), pytest.approx(39.0)]
    assert not s.converged_mask[s.t_s < 8.0].any()
    assert s.converged_mask[(s.t_s >= 8.0) & (s.t_s < 30.0)].all()
    assert not s.converged_mask[(s.t_s >= 30.0) & (s.t_s < 39.0)].any()


def test_held_lock_follows_the_script(case: tuple[Any, Any, dict[str, Any]]) -> None:
    _run, _loc, m = case
    h = m["methods"]["histloc"]
    w = 2 * math.pi / fx.LAP_S
    # converged at 8 s, and the next 10 m (about 20 s at 0.5 m/s) are before the kidnap at 30 s
    assert h["held_lock_time_s"] == pytest.approx(8.0, abs=1e-9)
    assert h["held_lock_distance_m"] == pytest.approx(ellipse_arc_m(0, 8.0 * w), rel=1e-4)
    # from the lock on, the kidnap's 3 s confidently wrong plus 6 s of search are over 1 m: 45 updates of
    # 0.2 s out of the 52 s from 8 s to the end
    assert h["fraction_over_1m_after_lock"] == pytest.approx(9.0 / 52.0, abs=1e-9)
    # ... and they dominate the RMSE after the lock, unlike the RMSE after convergence (which restarts
    # at the recovery)
    assert h["position_rmse_after_lock_m"] > 5 * h["position_rmse_converged_m"]
    assert h["orientation_rmse_after_lock_deg"] > h["orientation_rmse_converged_deg"]
    # odometry starts at the truth and its drift stays small for 10 m: locked at the first sample
    o = m["methods"]["odometry"]
    assert o["held_lock_time_s"] == 0.0 and o["held_lock_distance_m"] == 0.0
    assert 0.0 < o["fraction_over_1m_after_lock"] < 1.0  # the kidnap puts it off for good


def test_a_lock_the_run_cannot_confirm_is_no_lock() -> None:
    run = fx.make_run(kidnap_s=None, duration_s=20.0)  # 12 s (about 6 m) after converging at 8 s
    h = evaluate_run(run, {"histloc": fx.make_localization(run)})["methods"]["histloc"]
    assert h["converged"] is True
    for key in (
        "held_lock_time_s",
        "held_lock_distance_m",
        "position_rmse_after_lock_m",
        "orientation_rmse_after_lock_deg",
        "fraction_over_1m_after_lock",
    ):
        assert h[key] is None, key


def test_an_excursion_over_1m_moves_the_lock_past_it() -> None:
    run = fx.make_run(kidnap_s=None, duration_s=60.0)
    loc = fx.make_localization(run)
    t_s = (loc.pose_t_ns - run.gt_t_ns[0]) / 1e9
    pose = loc.pose.copy()
    out = np.flatnonzero(np.abs(t_s - 12.0) < 1e-6)
    pose[out, 0] += 1.5  # one estimate 1.5 m off, 4 s (2 m) after converging
    h = evaluate_run(run, {"histloc": replace(loc, pose=pose)})["methods"]["histloc"]
    assert h["convergence_time_s"] == pytest.approx(12.2, abs=1e-9)
    assert h["held_lock_time_s"] == pytest.approx(12.2, abs=1e-9)
    # an excursion between 0.5 and 1 m does not break a lock (it does break convergence)
    pose2 = loc.pose.copy()
    pose2[out, 0] += 0.8
    h2 = evaluate_run(run, {"histloc": replace(loc, pose=pose2)})["methods"]["histloc"]
    assert h2["held_lock_time_s"] == pytest.approx(8.0, abs=1e-9)
    assert h2["convergence_time_s"] == pytest.approx(12.2, abs=1e-9)
    assert h2["fraction_over_1m_after_lock"] == 0.0


def test_no_compass_no_compass_method() -> None:
    run = fx.make_run(kidnap_s=None, duration_s=30.0)
    loc = fx.make_localization(run)
    run = replace(run, compass_t_ns=np.zeros(0, np.int64), compass_heading_rad=np.zeros(0))
    m = evaluate_run(run, {"histloc": loc})
    assert set(m["methods"]) == {"histloc", "odometry"}
