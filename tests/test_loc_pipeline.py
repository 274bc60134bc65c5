"""The localizer end to end on synthetic sonar runs in data/smoke.world, plus its configuration."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import naive_loc
import numpy as np
import pytest

from histloc_cli.errors import ConfigError
from histloc_cli.localize import (
    LocalizerConfig,
    load_localizer_config,
    localize_inputs,
    parse_localizer_config,
)
from histloc_cli.localize.hybrid_map import build_hybrid_map
from histloc_cli.localize.inputs import inputs_from_simulation
from histloc_cli.log.records import LocalizationRecord, SimulationRecord
from histloc_cli.maps import load_world

DATA = Path(__file__).resolve().parent.parent / "data"
ROUTE = [(1.5, 3.8), (8.5, 3.8), (8.0, 1.5), (8.5, 3.8), (2.5, 4.0), (2.2, 1.4)]
# kidnap tests drive on: re-localizing needs the evidence of travel after the kidnap (uniqueness is only
# granted once the best hypothesis beat the fresh alternatives, not because it is the last one left)
LONG_ROUTE = [*ROUTE, (2.5, 4.0), (8.5, 3.8), (8.0, 1.5)]


@pytest.fixture(scope="module")
def smoke_grid():  # type: ignore[no-untyped-def]
    return load_world(DATA / "smoke.world")


@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    mp = pytest.MonkeyPatch()
    mp.setenv("HISTLOC_CACHE", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


def _errors(rec: SimulationRecord, out: LocalizationRecord) -> tuple[np.ndarray, np.ndarray]:
    gi = np.clip(np.searchsorted(rec.gt_t_ns, out.pose_t_ns), 0, rec.gt_t_ns.size - 1)
    err = np.hypot(*(out.pose[:, :2] - rec.gt_pose[gi, :2]).T)
    yaw = np.degrees(np.abs((out.pose[:, 2] - rec.gt_pose[gi, 2] + np.pi) % (2 * np.pi) - np.pi))
    return err, yaw


def _variants(
    rec: SimulationRecord, configs: dict[str, str]
) -> dict[str, tuple[LocalizationRecord, dict[str, Any], int]]:
    """Each named localizer configuration (YAML text) on the same simulated run: its record, its metrics
    (evaluate_run) and how many correct tracks (< 0.5 m) it sent back to the global search."""
    from histloc_cli.evaluate.metrics import evaluate_run

    out = {}
    for name, text in configs.items():
        loc = localize_inputs(inputs_from_simulation(rec), config=parse_localizer_config(text),
                              record_timing=False)  # fmt: skip
        err, _ = _errors(rec, loc)
        mode = np.array(loc.diag_mode)
        left = np.flatnonzero((mode[:-1] == "tracking") & (mode[1:] != "tracking"))
        metrics = evaluate_run(rec, {"histloc": loc})["methods"]["histloc"]
        out[name] = (loc, metrics, int(np.sum(err[left] < 0.5)))
    return out


def _kept_and_dropped(
    scenario: str, seed: int, counterfactual: str, *, dropped_beyond_m: float
) -> dict[str, Any]:
    """A simulated run of ``scenarios/<scenario>.yaml`` where the defaults keep every correct track and
    converge within 15 m, never at level OK while wrong, and the ``counterfactual`` configuration (YAML)
    sends a correct track back to the global search and converges after ``dropped_beyond_m`` or never.
    Returns the defaults' metrics."""
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    run = simulate(load_scenario(DATA.parent / "scenarios" / f"{scenario}.yaml"), seed=seed)
    out = _variants(run, {"defaults": "{}", "counterfactual": counterfactual})
    (_, d, d_dropped), (_, c, c_dropped) = out["defaults"], out["counterfactual"]
    assert d_dropped == 0 and c_dropped >= 1
    assert d["converged"] and d["convergence_distance_m"] < 15.0 and d["confidently_wrong_s"] == 0.0
    assert not c["converged"] or c["convergence_distance_m"] > dropped_beyond_m
    return d


@pytest.fixture(scope="module")
def smoke_run(smoke_grid):  # type: ignore[no-untyped-def]
    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=1)
    out = localize_inputs(inputs_from_simulation(rec), config=LocalizerConfig(), record_timing=False)
    return rec, out


def test_converges_on_smoke_world(smoke_run) -> None:  # type: ignore[no-untyped-def]
    rec, out = smoke_run
    err, yaw = _errors(rec, out)
    bad = np.nonzero(err >= 0.5)[0]
    converged_at = int(bad[-1]) + 1 if bad.size else 0
    assert converged_at < 0.5 * err.size  # converged within the first half of the run, and stayed
    assert float(np.sqrt(np.mean(err[converged_at:] ** 2))) < 0.25
    assert float(yaw[converged_at:].max()) < 10.0
    assert out.diag_mode[-1] == "tracking" and out.diag_level[-1] == 0
    assert out.diag_mode[0] == "global" and out.diag_level[0] == 1


def test_record_is_complete(smoke_run) -> None:  # type: ignore[no-untyped-def]
    rec, out = smoke_run
    u = out.pose_t_ns.size
    assert out.pose.shape == (u, 3) and out.pose_cov.shape == (u, 3, 3)
    assert out.hyp_offsets.shape == (u + 1,) and out.hyp_offsets[-1] == out.hyp_pose.shape[0]
    assert len(out.diag_mode) == u and out.diag_cpu_ms.shape == (u,)
    assert np.all(np.diff(out.pose_t_ns) > 0)
    assert len(out.belief) == out.belief_t_ns.size >= 0.8 * rec.duration_s
    assert all(b.dtype == np.int8 and b.min() >= 0 and b.max() <= 100 for b in out.belief)
    assert out.polar_histograms.shape == (out.polar_t_ns.size, 360)
    assert len(out.local_grids) == out.local_grid_t_ns.size >= 5
    # baselines in frame map, anchored at the first converged pose
    assert out.baseline_odom_pose.shape == out.baseline_compass_pose.shape == (out.baseline_odom_t_ns.size, 3)
    anchor = int(out.metadata["baseline_anchor_t_ns"])
    k = int(np.searchsorted(out.pose_t_ns, anchor))
    j = int(np.searchsorted(out.baseline_odom_t_ns, anchor, side="right")) - 1
    assert np.hypot(*(out.baseline_odom_pose[j, :2] - out.pose[k, :2])) < 0.05
    # the covariance shrinks once tracking
    assert np.trace(out.pose_cov[-1, :2, :2]) < np.trace(out.pose_cov[0, :2, :2])
    assert parse_localizer_config(out.config_yaml) == LocalizerConfig()


def test_deterministic(smoke_grid, smoke_run) -> None:  # type: ignore[no-untyped-def]
    rec, out = smoke_run
    again = localize_inputs(inputs_from_simulation(rec), config=LocalizerConfig(), record_timing=False)
    np.testing.assert_array_equal(again.pose, out.pose)
    np.testing.assert_array_equal(again.pose_cov, out.pose_cov)
    np.testing.assert_array_equal(again.hyp_prob, out.hyp_prob)
    assert again.diag_mode == out.diag_mode


def test_dropout_makes_it_unsure(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=2, dropout=(25.0, 33.0))
    out = localize_inputs(inputs_from_simulation(rec), config=LocalizerConfig(), record_timing=False)
    t_s = (out.pose_t_ns - rec.gt_t_ns[0]) / 1e9
    # readings stay in the window for window_max_age_s after they were taken
    blind_from = 25.0 + LocalizerConfig().local_grid.window_max_age_s + 0.1
    during = (t_s > blind_from) & (t_s < 33.0)
    assert during.sum() >= 4
    assert all(out.diag_mode[i] == "no_data" for i in np.nonzero(during)[0])
    assert np.all(out.diag_level[during] == 1)
    var = out.pose_cov[:, 0, 0] + out.pose_cov[:, 1, 1]
    idx = np.nonzero(during)[0]
    assert np.all(np.diff(var[idx]) > 0)  # covariance grows while blind


def test_kidnapping_is_recovered(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    rec = naive_loc.synthetic_run(smoke_grid, LONG_ROUTE, seed=3, kidnap=(30.0, (2.0, 1.2, math.pi / 2)))
    out = localize_inputs(inputs_from_simulation(rec), config=LocalizerConfig(), record_timing=False)
    err, _ = _errors(rec, out)
    t_s = (out.pose_t_ns - rec.gt_t_ns[0]) / 1e9
    after = t_s > 30.0
    assert "global" in [
        out.diag_mode[i] for i in np.nonzero(after)[0]
    ]  # the gate failed: global search again
    assert err[-5:].max() < 0.5  # and found the robot again


def test_hybrid_map_cache_round_trip(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    cfg = LocalizerConfig()
    first = build_hybrid_map(smoke_grid, cfg)
    second = build_hybrid_map(smoke_grid, cfg)
    assert first.key == second.key
    np.testing.assert_array_equal(first.hx, second.hx)
    np.testing.assert_array_equal(first.node_xy_m, second.node_xy_m)
    other = build_hybrid_map(
        smoke_grid,
        cfg.model_copy(update={"hybrid_map": cfg.hybrid_map.model_copy(update={"node_spacing_m": 1.0})}),
    )
    assert other.key != first.key and other.n_nodes < first.n_nodes
    # every node is in free space with clearance, and its expected histograms count the whole window
    n, pad = cfg.local_grid.size_cells, cfg.hybrid_map.pad_cells
    assert np.all(first.hx.sum(axis=(0, 1)) == n * (n + 2 * pad))
    for x, y in first.node_xy_m[::7]:
        assert smoke_grid.is_free(x, y)


def test_config_file_errors(tmp_path: Path) -> None:
    p = tmp_path / "loc.yaml"
    p.write_text("match:\n  likelihod_exponent: 3\n")
    with pytest.raises(ConfigError, match=r"loc.yaml:2:3: match.likelihod_exponent: unknown key"):
        load_localizer_config(p)
    p.write_text("orientation:\n  k: 1.5\n")
    with pytest.raises(ConfigError, match=r"orientation.k"):
        load_localizer_config(p)
    p.write_text("local_grid:\n  size_cells: 61\n")
    with pytest.raises(ConfigError, match="even"):
        load_localizer_config(p)
    # a fit reference that needs more scores than it holds would never count
    p.write_text("fit:\n  monitor_reference_min: 50\n  monitor_reference_updates: 10\n")
    with pytest.raises(ConfigError, match=r"loc.yaml:2:3: fit: monitor_reference_min \(50\) must be at most"):
        load_localizer_config(p)
    # a credit for map-unknown cells that no ray reaches would silently do nothing
    p.write_text("hybrid_map:\n  unknown_credit_free: 1\n")
    with pytest.raises(ConfigError, match=r"loc.yaml:2:3: hybrid_map: .*need hybrid_map.through_unknown"):
        load_localizer_config(p)
    p.write_text(LocalizerConfig().to_yaml())
    assert load_localizer_config(p) == LocalizerConfig()


def test_auto_heading_does_not_follow_a_disturbed_compass(smoke_run) -> None:  # type: ignore[no-untyped-def]
    """A ferromagnetic structure on the route deflects the compass by up to 40 deg (Gaussian fall-off, 1 m):
    heading_source auto must gate it out there (§1, §6), the compass heading source follows it."""
    rec, _ = smoke_run
    centre = rec.gt_pose[int(0.6 * rec.gt_t_ns.size), :2]  # on the route, after convergence

    def deflection_deg(t_ns: np.ndarray) -> np.ndarray:
        gi = np.clip(np.searchsorted(rec.gt_t_ns, t_ns), 0, rec.gt_t_ns.size - 1)
        d2 = ((rec.gt_pose[gi, :2] - centre) ** 2).sum(axis=1)
        return 40.0 * np.exp(-d2 / 2.0)

    h = rec.compass_heading_rad + np.radians(deflection_deg(rec.compass_t_ns))
    disturbed = dataclasses.replace(rec, compass_heading_rad=np.arctan2(np.sin(h), np.cos(h)))
    yaw_in_region = {}
    for source in ("auto", "compass"):
        cfg = LocalizerConfig.model_validate({"local_grid": {"heading_source": source}})
        out = localize_inputs(inputs_from_simulation(disturbed), config=cfg, record_timing=False)
        err, yaw = _errors(disturbed, out)
        region = deflection_deg(out.pose_t_ns) > 15.0
        assert region.sum() >= 10
        yaw_in_region[source] = float(np.median(yaw[region]))
        if source == "auto":
            assert int(out.metadata["compass_gated_updates"]) >= region.sum()  # the detector fired there
            assert err[region].max() < 0.3 and err[-5:].max() < 0.5
    assert yaw_in_region["auto"] < 4.0  # measured 1.4 deg
    assert yaw_in_region["compass"] > 8.0  # measured 13.3 deg: the disturbance is real


def test_kidnap_is_unsure_until_relocalized(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    """After a kidnap the level says WARN (and the covariance is wide) wherever the estimate is wrong, once
    the tracked hypothesis had fail_updates updates to fail its gate."""
    cfg = LocalizerConfig()
    rec = naive_loc.synthetic_run(smoke_grid, LONG_ROUTE, seed=3, kidnap=(30.0, (2.0, 1.2, math.pi / 2)))
    out = localize_inputs(inputs_from_simulation(rec), config=cfg, record_timing=False)
    err, _ = _errors(rec, out)
    t_s = (out.pose_t_ns - rec.gt_t_ns[0]) / 1e9
    detect_s = 30.0 + cfg.local_grid.window_max_age_s + (cfg.gating.fail_updates + 2) * cfg.update_period_s
    after = np.nonzero(t_s > 30.0)[0]
    # the scenario does test something: the kidnap was noticed (a global search after it)
    assert sum(out.diag_mode[i] == "global" for i in after) >= 3
    wrong = (t_s > detect_s) & (err > 1.0)
    assert np.all(out.diag_level[wrong] == 1)
    sigma = np.sqrt(np.linalg.eigvalsh(out.pose_cov[wrong, :2, :2])[:, -1])
    assert np.all((sigma > cfg.output.unsure_sigma_m) | (out.diag_level[wrong] == 1))
    assert out.diag_mode[-1] == "tracking" and err[-5:].max() < 0.5


def _bare_localizer(smoke_grid, **hyp):  # type: ignore[no-untyped-def]
    from histloc_cli.localize.pipeline import _Localizer

    cfg = LocalizerConfig.model_validate({"hypotheses": hyp, "hybrid_map": {"cache": False}})
    loc = _Localizer(cfg, build_hybrid_map(smoke_grid, cfg))
    loc.travel_since_global_m = 100.0
    return loc


def test_a_lone_hypothesis_is_not_certain(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    loc = _bare_localizer(smoke_grid)
    n_unique = loc.cfg.hypotheses.unique_updates
    loc.hyps.add(np.array([[2.0, 2.0]]), np.zeros(1), sigma_m=0.3)
    loc.hyps.normalize()
    assert float(loc.hyps.p[0]) == 1.0
    # P = 1 because the rest was pruned, while the fresh search's best alternative matched better
    loc.challenger_xy, loc.challenger_margin = np.array([7.0, 3.0]), -1.0
    for _ in range(3 * n_unique):
        loc.check_unique()
    assert loc.mode == "global" and loc.unique_count == 0
    # once it beats the alternatives of the fresh search, the same hypothesis becomes unique
    loc.challenger_margin = 0.4
    for _ in range(n_unique):
        loc.check_unique()
    assert loc.mode == "tracking"
    # the old rule (lone hypotheses count) is still available
    old = _bare_localizer(smoke_grid, lone_challenger_margin_nats=None)
    old.hyps.add(np.array([[2.0, 2.0]]), np.zeros(1), sigma_m=0.3)
    old.hyps.normalize()
    old.challenger_margin = -1.0
    for _ in range(n_unique):
        old.check_unique()
    assert old.mode == "tracking"


def test_two_hypotheses_count_without_challenger_test(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    loc = _bare_localizer(smoke_grid)
    loc.hyps.add(np.array([[2.0, 2.0], [7.0, 3.0]]), np.log(np.array([0.95, 0.05])), sigma_m=0.3)
    loc.hyps.normalize()
    loc.challenger_margin = -5.0  # only the lone case consults the challenger
    for _ in range(loc.cfg.hypotheses.unique_updates):
        loc.check_unique()
    assert loc.mode == "tracking" and len(loc.hyps) == 1


def test_kidnap_during_global_search_reinitializes_heading(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    """A kidnap (with a turn) while still searching globally fails no gate; the steady compass offset
    re-initializes theta_hat, and the robot is found again."""
    rec = naive_loc.synthetic_run(smoke_grid, LONG_ROUTE, seed=4, kidnap=(2.0, (8.0, 3.5, math.pi)))
    outs = {}
    for name, travel in (("on", LocalizerConfig().orientation.reinit_travel_m), ("off", None)):
        cfg = LocalizerConfig.model_validate({"orientation": {"reinit_travel_m": travel}})
        outs[name] = localize_inputs(inputs_from_simulation(rec), config=cfg, record_timing=False)
    _, yaw_on = _errors(rec, outs["on"])
    _, yaw_off = _errors(rec, outs["off"])
    t_s = (outs["on"].pose_t_ns - rec.gt_t_ns[0]) / 1e9
    # the kidnap at 2 s turned the robot by 180 deg; by 25-35 s it has driven well over reinit_travel_m
    window = (t_s > 25.0) & (t_s < 35.0)
    assert int(outs["on"].metadata["heading_reinitializations"]) >= 1
    assert outs["off"].metadata["heading_reinitializations"] == "0"
    assert float(np.median(yaw_on[window])) < 10.0
    assert float(np.median(yaw_off[window])) > 90.0


@pytest.mark.parametrize("case", ["plain", "kidnap", "dropout", "kidnap, travel", "dropout, travel"])
def test_fused_steps_step_gives_the_general_paths_numbers(
    smoke_grid, case: str, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    """step_kernels.tracking_step and search_step (the default) against position_update's general path:
    every output array equal, through the global search, tracking, soft-gating redraws, a failed gate after
    a kidnap and a blind stretch; ", travel": with gating.fail_travel_m 1.5 m (misses within that travel of
    the last feasible update not counted; the compiled step runs those with its miss limit lifted)."""
    from histloc_cli.localize import pipeline

    kw = {
        "plain": {},
        "kidnap": {"kidnap": (30.0, (2.0, 1.2, math.pi / 2))},
        "dropout": {"dropout": (25.0, 33.0)},
    }
    base, _, travel = case.partition(", ")
    rec = naive_loc.synthetic_run(smoke_grid, LONG_ROUTE, seed=4, **kw[base])  # type: ignore[arg-type]
    cfg = LocalizerConfig.model_validate({"gating": {"fail_travel_m": 1.5 if travel else 0.0}})
    runs = []
    for fused in (True, False):
        monkeypatch.setattr(pipeline, "FUSED_STEPS", fused)
        runs.append(localize_inputs(inputs_from_simulation(rec), config=cfg, record_timing=False))
    fused_out, general = runs
    assert "tracking" in fused_out.diag_mode
    for f in dataclasses.fields(LocalizationRecord):
        a, b = getattr(fused_out, f.name), getattr(general, f.name)
        if isinstance(a, np.ndarray):
            np.testing.assert_array_equal(a, b, err_msg=f.name)
        elif isinstance(a, list) and a and isinstance(a[0], np.ndarray):
            assert len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b, strict=True)), f.name
        else:
            assert a == b, f.name


def test_loading_the_kernels_before_the_loop_changes_no_estimate(
    smoke_grid, monkeypatch: pytest.MonkeyPatch
) -> None:  # type: ignore[no-untyped-def]
    """pipeline._load_kernels (run in a fresh process so /diagnostics CPU times leave out the one-time
    kernel loading) works on a throwaway localizer: forced to run here, the replay stays the same."""
    from histloc_cli.localize import pipeline

    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=5)
    plain = localize_inputs(inputs_from_simulation(rec), config=LocalizerConfig(), record_timing=False)
    calls = []
    real = pipeline._load_kernels
    monkeypatch.setattr(pipeline, "_kernels_loaded", lambda: False)
    monkeypatch.setattr(pipeline, "_load_kernels", lambda *a: calls.append(1) or real(*a))
    warmed = localize_inputs(inputs_from_simulation(rec), config=LocalizerConfig(), record_timing=False)
    assert calls == [1]
    np.testing.assert_array_equal(warmed.pose, plain.pose)
    np.testing.assert_array_equal(warmed.pose_cov, plain.pose_cov)
    np.testing.assert_array_equal(warmed.hyp_prob, plain.hyp_prob)
    assert warmed.diag_mode == plain.diag_mode


def test_a_compass_biased_for_a_stretch_is_distrusted(tmp_path_factory: pytest.TempPathFactory) -> None:
    """scenarios/compass_bias.yaml, seed 3: the compass reads 30 deg off from 60 s to 180 s while the track
    holds on the OVT heading. When the track is later lost inside that stretch, the heading must not be
    re-initialized from the compass (orientation.distrust_travel_m): with the rule the run converges early
    and is never confidently wrong; without it (measured) it re-localizes at a far place along the biased
    heading (4 s of it at level OK, 15 s before a new track had to prove itself against the far places) and
    converges only after the bias ends (117 m of travel)."""
    from histloc_cli.evaluate.metrics import evaluate_run
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    run = simulate(load_scenario(DATA.parent / "scenarios" / "compass_bias.yaml"), seed=3)
    out = {}
    # the learnt odometry drift (orientation.drift_*) and the fit reference (fit.monitor_hold_ratio, which
    # keeps this seed's track through the stretch) hide the failure on this seed, and the old-track margin
    # rule (fit.monitor_margin_unsure_after) reports the far place as WARN, and so does the probation after
    # a long WARN (output.ok_hold_s): the rule is tested without them, and the defaults as a whole must hold
    hidden = ("fit: {monitor_hold_ratio: null, monitor_margin_unsure_after: null}\n"
              "output: {ok_hold_s: 0}\norientation: {drift_travel_m: null")
    for name, text in (("defaults", "{}"), ("default", hidden + "}"),
                       ("off", hidden + ", distrust_travel_m: null}")):  # fmt: skip
        loc = localize_inputs(inputs_from_simulation(run), config=parse_localizer_config(text),
                              record_timing=False)  # fmt: skip
        out[name] = evaluate_run(run, {"histloc": loc})["methods"]["histloc"]
    for name in ("defaults", "default"):
        assert out[name]["converged"] and out[name]["convergence_distance_m"] < 15.0
        assert out[name]["confidently_wrong_s"] == 0.0
        assert out[name]["position_rmse_converged_m"] < 0.15
    assert not out["off"]["converged"] or out["off"]["convergence_distance_m"] > 50.0
    assert out["off"]["confidently_wrong_s"] > 2.0


def test_raw_odometry_drift_is_learnt() -> None:
    """scenarios/paper_office_raw_odometry.yaml, seed 1: uncalibrated wheels make the odometry heading drift
    about 1.7 deg per metre. The drift learnt (orientation.drift_*) comes out near the true one (measured
    1.49 against 1.68 deg/m), the lock is held from the start and the track is never more than 1 m off; with
    eq. 7 alone (drift off) the heading runs away from the OVT's gentle correction (K = 0.95) and the run
    fails (measured: never converges, 75 % of the time more than 1 m off, 101 deg heading RMSE)."""
    from histloc_cli.evaluate.baselines import odometry_heading_drift
    from histloc_cli.evaluate.metrics import evaluate_run
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    run = simulate(load_scenario(DATA.parent / "scenarios" / "paper_office_raw_odometry.yaml"), seed=1)
    true_drift = odometry_heading_drift(run.odom_t_ns, run.odom_pose, run.gt_t_ns, run.gt_pose)[0]["per_m"]
    assert 1.2 < abs(true_drift) < 2.5  # the scenario is what it says
    out, learnt = {}, {}
    for name, text in (("default", "{}"), ("off", "orientation: {drift_travel_m: null}")):
        loc = localize_inputs(inputs_from_simulation(run), config=parse_localizer_config(text),
                              record_timing=False)  # fmt: skip
        out[name] = evaluate_run(run, {"histloc": loc})["methods"]["histloc"]
        learnt[name] = loc.metadata.get("odometry_drift_deg_per_m")
    assert learnt["off"] is None
    assert learnt["default"] is not None
    assert abs(float(learnt["default"]) - true_drift) < 0.4 * abs(true_drift)
    assert out["default"]["converged"]
    assert out["default"]["held_lock_distance_m"] < 15.0
    assert out["default"]["fraction_over_1m_after_lock"] < 0.02
    assert out["default"]["position_rmse_converged_m"] < 0.15
    assert out["default"]["confidently_wrong_s"] == 0.0
    assert not out["off"]["converged"] and out["off"]["fraction_over_1m_after_lock"] > 0.5
    assert out["off"]["orientation_rmse_deg"] > 3.0 * out["default"]["orientation_rmse_deg"]


def test_heading_filter_without_a_compass() -> None:
    """scenarios/paper_office_nocompass.yaml, seed 33: with the heading filter (structure.filter) the
    tracked heading follows the end points' fit to the map instead of the structural reading nearest eq. 7's
    prediction, and the run converges early (measured 4.7 m, RMSE after convergence 0.11 m, heading RMSE
    after it 4.2 deg); with the paper's eq. 8 instead it is thrown off again and converges only after 77 m
    (0.20 m, 6.4 deg)."""
    from histloc_cli.evaluate.metrics import evaluate_run
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    run = simulate(load_scenario(DATA.parent / "scenarios" / "paper_office_nocompass.yaml"), seed=33)
    out = {}
    for name, text in (("filter", "{}"), ("eq8", "structure: {filter: false}")):
        loc = localize_inputs(inputs_from_simulation(run), config=parse_localizer_config(text),
                              record_timing=False)  # fmt: skip
        out[name] = evaluate_run(run, {"histloc": loc})["methods"]["histloc"]
    f, e = out["filter"], out["eq8"]
    assert f["converged"] and f["convergence_distance_m"] < 15.0
    assert f["position_rmse_converged_m"] < 0.15
    assert f["confidently_wrong_s"] == 0.0
    assert not e["converged"] or e["convergence_distance_m"] > 30.0
    assert f["orientation_rmse_deg"] < e["orientation_rmse_deg"]


def test_fit_reference_keeps_correct_tracks_of_a_worse_fitting_sensor() -> None:
    """scenarios/paper_office_nocompass.yaml, seed 10: the simulated sonar ring's end points fit the map
    worse than the recorded logs' pseudo-sonars, so at missed histogram gates a correct track's fit score
    sat just under fit.monitor_hold_score (0.18-0.20) and the track was sent back to the global search
    at 0.08-0.15 m error (measured: once; twice before structure.lost_search_gate_deg, after which the
    search that follows the first drop keeps the heading; four times before structure.branch_separation_deg
    10). Held
    to 0.6 x the log's own reference (the median fit of its sure tracks, about 0.26 here) instead, the
    track is kept (measured: no such drop)."""
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    run = simulate(load_scenario(DATA.parent / "scenarios" / "paper_office_nocompass.yaml"), seed=10)
    out = _variants(run, {
        "reference": "fit: {monitor_hold_margin: null}",
        "absolute": "fit: {monitor_hold_ratio: null, monitor_hold_margin: null}",
    })
    assert out["reference"][2] == 0 and out["absolute"][2] >= 1
    m = out["reference"][1]
    assert m["converged"] and m["position_rmse_converged_m"] < 0.15
    assert m["confidently_wrong_s"] == 0.0


def test_heading_hypotheses_for_close_structural_peaks() -> None:
    """scenarios/intel_lab_nocompass.yaml, seed 9: at the start the strongest structural peak is about 14 deg
    off (the map has a wing turned against the rest) and the true heading's peak, 17 deg from it, is the
    second. With a candidate kept only 20 deg away from every other (the old rule), every heading hypothesis
    was 11-15 deg off and the first lock a quarter turn off (measured 104 deg, converged after 25 m); with
    structure.branch_separation_deg 10 the true heading has a hypothesis of its own, and the first lock is
    right (measured -4.6 deg, converged after 2.1 m)."""
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    run = simulate(load_scenario(DATA.parent / "scenarios" / "intel_lab_nocompass.yaml"), seed=9)
    out = _variants(run, {"close": "{}", "apart": "structure: {branch_separation_deg: 20}"})
    first_yaw = {}
    for name, (loc, _, _) in out.items():
        _, yaw_err = _errors(run, loc)
        first_yaw[name] = float(yaw_err[int(np.flatnonzero(np.array(loc.diag_mode) == "tracking")[0])])  # deg
    assert first_yaw["close"] < 10.0 and first_yaw["apart"] > 60.0
    c = out["close"][1]
    assert c["converged"] and c["convergence_distance_m"] < 15.0 < out["apart"][1]["convergence_distance_m"]
    assert c["confidently_wrong_s"] == 0.0


def test_missed_gates_where_no_far_place_fits_better_are_a_false_alarm() -> None:
    """scenarios/paper_office_nocompass.yaml, seed 14: about 248 s in, the histogram gates miss while the
    tracked pose (0.17 m off) fits the end points at 0.14, under the false-alarm bound (0.16), and the
    track was sent back to the global search, which did not lock again before the end (converged only
    after 122 m). The tracked pose fits them far better than any far place of a fresh global step (0.73
    nats per end point) at 0.52 x the log's reference fit, so with fit.monitor_hold_margin 0 (and
    monitor_hold_margin_ratio 0.5) it is a false alarm and the track is kept (measured: converged after
    8 m, no correct track left). The counterfactual publishes the best hypothesis while searching
    (output.switch_ratio null): with the default output rule its estimate stays on the dropped track and
    converges after 8 m as well, though the track is still left (the search is the same)."""
    m = _kept_and_dropped("paper_office_nocompass", 14,
                          "fit: {monitor_hold_margin: null}\noutput: {switch_ratio: null}",
                          dropped_beyond_m=60.0)  # fmt: skip
    assert m["position_rmse_converged_m"] < 0.15


def _level_only_rule(
    scenario: str, seed: int, rule_off: str, rule_on: str = "{}", *, hold: bool = False
) -> tuple[float, float]:
    """A level rule on a simulated run of ``scenarios/<scenario>.yaml``: with ``rule_on`` (YAML; default:
    the defaults) and with ``rule_off`` the same modes, tracked estimates and correct tracks left, and the
    rule's level WARN wherever the other's is, or more often. Returns the level OK while more than 1 m off
    [s] with the rule and without it. Without ``hold`` both run without the probation after a long WARN
    (output.ok_hold_s 0), which would hide what the rule itself catches."""
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    def no_hold(text: str) -> str:
        return text if hold else ("output: {ok_hold_s: 0}" + ("" if text == "{}" else "\n" + text))

    run = simulate(load_scenario(DATA.parent / "scenarios" / f"{scenario}.yaml"), seed=seed)
    out = _variants(run, {"without": no_hold(rule_off), "default": no_hold(rule_on)})
    a, b = out["default"], out["without"]
    assert a[0].diag_mode == b[0].diag_mode
    tracking = np.array(a[0].diag_mode) == "tracking"
    np.testing.assert_array_equal(a[0].pose[tracking], b[0].pose[tracking])
    assert a[2] == b[2]  # the same correct tracks left (the learning is not touched)
    assert np.all(a[0].diag_level >= b[0].diag_level)  # OK turns into WARN, never the other way
    return float(a[1]["confidently_wrong_s"]), float(b[1]["confidently_wrong_s"])


def test_a_new_track_that_a_far_place_nearly_ties_is_not_reported_sure() -> None:
    """scenarios/fr079_sim.yaml, seed 40 (compass): the global search locks 18 m along the corridor from
    the truth, on offices like the true ones, and the track held its margin over the best far place just
    above 0 (the learning rule's bound), at level OK for 20 s in all while 16-18 m off. With
    fit.monitor_margin_unsure_level (0.15 nats per end point) such a new track stays WARN. The rule changes
    the level, not the hypotheses, modes or tracked estimates; only where a track that is now never reported
    sure is lost, the estimate while searching no longer continues it (output.follow_sure_only). Measured:
    20.2 s -> 3.2 s at level OK while more than 1 m off."""
    with_rule, without = _level_only_rule("fr079_sim", 40, "fit: {monitor_margin_unsure_level: null}")
    assert without > 15.0 and with_rule < 5.0


def test_without_a_compass_a_new_track_one_office_over_is_not_reported_sure() -> None:
    """scenarios/paper_office_nocompass.yaml, seed 30: the track locks one office door (3 m) along the
    west corridor from the truth, follows the robot into the neighbouring office and out again, and was
    at level OK for 4.8 s while 3.2 m off: that office fits the end points as well as the true one. With
    fit.monitor_margin_unsure_level_no_compass (0.15 nats per end point over a track's first 10 m) it is
    WARN; the same modes and tracked estimates (measured: 4.8 s -> 1.0 s)."""
    with_rule, without = _level_only_rule("paper_office_nocompass", 30,
                                          "fit: {monitor_margin_unsure_level_no_compass: null}")  # fmt: skip
    assert without > 4.0 and with_rule < 1.5


def test_until_sure_an_old_track_never_reported_sure_needs_the_margin() -> None:
    """scenarios/kidnapping.yaml, seed 26: after the kidnap the search locks 16 m off in a lab like the
    true room (123 s); the track first reaches level OK at 161 s, 18.7 m later, past the new-track rules'
    10 m, and was 6.7 s at level OK while wrong. The opt-in fit.monitor_margin_level_until_sure (0.05) holds
    a track never reported sure to the margin beyond its first 10 m: measured 6.7 s -> 0 s."""
    with_rule, without = _level_only_rule("kidnapping", 26, "{}",
                                          "fit: {monitor_margin_level_until_sure: 0.05}")  # fmt: skip
    assert without > 5.0 and with_rule < 1.0


def test_after_a_long_warn_the_level_waits_before_it_is_ok_again() -> None:
    """scenarios/fr079_sim.yaml, seed 40 (compass): the search locks on the twin offices 18 m along the
    corridor and the track is WARN for most of 70 s, but OK for 0.96 s after 60 s of WARN, 1.28 s after 45 s
    and then twice for one or two updates between one-update dips: 3.2 s at level OK while 18 m off. With
    the probation (output.ok_hold_after_warn_s 3, output.ok_hold_s 2: after 3 s of WARN, OK only after 2 s
    that every rule lets through) none of it is OK; the modes and tracked estimates are the same."""
    with_rule, without = _level_only_rule("fr079_sim", 40, "output: {ok_hold_s: 0}", hold=True)
    assert without > 2.5 and with_rule == 0.0


def test_the_fit_reference_counts_from_ten_sure_scores() -> None:
    """scenarios/paper_office_raw_odometry.yaml, seed 9 (compass, uncalibrated odometry): the first track
    misses its histogram gates 31 s in while 0.19 m off, and its fit to the end points is under the
    absolute bound (0.2). With 20 scores needed the log had no fit reference yet: the track went back to
    the global search, the next lock came at 56 s, 20 deg off, and the run converged only after 42 m.
    Counting from 10 sure scores (fit.monitor_reference_min), the bound is 0.6 x the reference and the
    track is kept (measured: converged after 0.1 m, no correct track left)."""
    _kept_and_dropped("paper_office_raw_odometry", 9, "fit: {monitor_reference_min: 20}",
                      dropped_beyond_m=30.0)  # fmt: skip


def test_an_old_track_a_far_place_fits_clearly_better_is_not_reported_sure() -> None:
    """scenarios/kidnapping.yaml, seed 12: after the kidnap the search locks 15 m off in a room like the
    true one (131 s). Past its first 10 m the new-track margin rule no longer holds, and the track was at
    level OK for 20 s while a far place fitted the end points better by 0.36 nats per end point. With
    fit.monitor_margin_unsure_after (-0.3) such an old track is WARN; the rule changes the level only, no
    estimate (measured: 20.5 s -> 5.4 s at level OK while more than 1 m off)."""
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    run = simulate(load_scenario(DATA.parent / "scenarios" / "kidnapping.yaml"), seed=12)
    # without the jump rule (fit.jump_m), which alone takes this track for a new one (0.3 s left)
    out = _variants(run, {"after": "fit: {jump_m: null}",
                          "new tracks only": "fit: {monitor_margin_unsure_after: null, jump_m: null}",
                          "default": "{}"})  # fmt: skip
    a, b = out["after"], out["new tracks only"]
    np.testing.assert_array_equal(a[0].pose, b[0].pose)
    assert np.any(a[0].diag_level != b[0].diag_level)
    assert np.all(a[0].diag_level >= b[0].diag_level)  # OK turns into WARN, never the other way
    assert b[1]["confidently_wrong_s"] > 15.0 and a[1]["confidently_wrong_s"] < 6.0
    # the jump rule: the track's position jumped against the odometry, and as a new track it is WARN (the
    # estimates differ a little: the odometry drift is learnt from sure tracks only)
    d = out["default"]
    assert int(d[0].metadata["track_jumps"]) > 0 and d[1]["confidently_wrong_s"] < 1.0
    assert d[1]["recovered"] and d[1]["position_rmse_converged_m"] < 0.2


def test_misses_while_the_robot_creeps_past_people_need_not_leave_a_right_track() -> None:
    """scenarios/paper_office_changes.yaml, seed 9: people in the corridors and unmapped furniture; the robot
    slows and waits behind a person, the sonar sees the person, the histogram gate misses 8 times in a row
    while the robot has crept less than a metre, and a track within 0.5 m of the truth is sent back to the
    global search (4 times by the defaults). With the opt-in gating.fail_travel_m 0.3 m, misses within 0.3 m
    of odometry travel of the last feasible update do not count: no correct track is left, and nothing is at
    level OK while more than 1 m off (measured over seeds 1-40: 89 -> 12 such false alarms)."""
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    run = simulate(load_scenario(DATA.parent / "scenarios" / "paper_office_changes.yaml"), seed=9)
    out = _variants(run, {"default": "{}", "travel": "gating: {fail_travel_m: 0.3}"})
    assert out["default"][2] >= 3
    assert out["travel"][2] == 0
    assert float(out["travel"][1]["confidently_wrong_s"]) == 0.0
