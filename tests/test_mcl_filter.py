"""The MCL filter on simulated runs: tracking, a wrong start, global localization, determinism, the CLI."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from click.testing import CliRunner

from histloc_cli.cli.main import cli
from histloc_cli.evaluate.metrics import evaluate_run
from histloc_cli.localize.mcl import MclConfig, localize_mcl, parse_mcl_config
from histloc_cli.log.reader import load_localization, load_simulation
from histloc_cli.log.writer import write_localization, write_simulation
from histloc_cli.scenario import LoadedScenario, parse_scenario
from histloc_cli.simulate import simulate

ROOT = Path(__file__).resolve().parent.parent
SMOKE = ROOT / "scenarios" / "smoke.yaml"
QUIET_NOISE = {
    "odometry": {"enabled": False},
    "sonar": {k: {"enabled": False} for k in ("range", "specular", "dropout", "crosstalk")},
}


def _simulate(tmp: Path, name: str, *, noise: dict | None = None, seed: int = 1) -> Path:
    doc = yaml.safe_load(SMOKE.read_text())
    if noise is not None:
        doc["noise"] = noise
    doc.pop("expect", None)
    doc["map"]["file"] = str((SMOKE.parent / doc["map"]["file"]).resolve())
    text = yaml.safe_dump(doc)
    loaded = LoadedScenario(scenario=parse_scenario(text), path=SMOKE, text=text)
    path = tmp / f"{name}.mcap"
    write_simulation(simulate(loaded, seed=seed), path)
    return path


@pytest.fixture(scope="module")
def quiet_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """smoke with exact odometry and noise-free sonar (first echo in the cone, no dropouts)."""
    return _simulate(tmp_path_factory.mktemp("mcl_quiet"), "quiet", noise=QUIET_NOISE)


@pytest.fixture(scope="module")
def smoke_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return _simulate(tmp_path_factory.mktemp("mcl_smoke"), "smoke")


def _metrics(run_path: Path, loc) -> dict:
    return evaluate_run(load_simulation(run_path), {"mcl": loc})["methods"]["mcl"]


def _known_start(
    x_m: float, y_m: float, yaw_deg: float, *, sigma_m: float, alpha: float, **extra
) -> MclConfig:
    return MclConfig.model_validate(
        {
            "motion": {f"alpha{i}": alpha for i in range(1, 5)},
            "initial_pose": {
                "x_m": x_m,
                "y_m": y_m,
                "yaw_deg": yaw_deg,
                "sigma_xy_m": sigma_m,
                "sigma_yaw_deg": math.degrees(sigma_m),
            },
            "filter": {"recovery_alpha_slow": 0.0, "recovery_alpha_fast": 0.0},
            **extra,
        }
    )


def test_exact_odometry_and_no_motion_noise_follow_the_truth_exactly(quiet_run: Path) -> None:
    # every particle at the true start, alphas 0: the cloud is the odometry, which is exact here
    cfg = _known_start(1.5, 3.8, 0.0, sigma_m=0.0, alpha=0.0)
    m = _metrics(quiet_run, localize_mcl(quiet_run, config=cfg, record_timing=False))
    assert m["position_max_m"] < 1e-6 and m["orientation_max_deg"] < 1e-6


def test_tracks_a_noise_free_run_within_the_map_resolution(quiet_run: Path) -> None:
    # motion noise off in the simulator, small alphas and spread in the filter; the sonar beam model
    # with the cone keeps the cloud on the truth
    cfg = _known_start(
        1.5, 3.8, 0.0, sigma_m=0.05, alpha=0.02, sonar={"model": "beam", "cone_rays": 7, "sigma_hit_m": 0.05}
    )
    loc = localize_mcl(quiet_run, config=cfg, record_timing=False)
    resolution_m = load_simulation(quiet_run).grid.resolution_m
    m = _metrics(quiet_run, loc)
    assert m["position_max_m"] < resolution_m, m
    assert m["position_rmse_m"] < 0.5 * resolution_m


def test_wrong_start_without_random_particles_fails(quiet_run: Path) -> None:
    cfg = _known_start(5.0, 1.5, 90.0, sigma_m=0.2, alpha=0.2)
    m = _metrics(quiet_run, localize_mcl(quiet_run, config=cfg, record_timing=False))
    assert m["converged"] is False
    assert m["position_rmse_m"] > 1.0


def test_global_localization_on_smoke(smoke_run: Path) -> None:
    loc = localize_mcl(smoke_run)  # defaults: uniform over the free space, every noise model on
    m = _metrics(smoke_run, loc)
    assert m["converged"] is True
    assert m["position_rmse_converged_m"] < 0.3
    assert m["confidently_wrong_s"] == 0.0
    # the record: same topics as the histogram method, no belief / local grids
    assert loc.metadata["method"] == "mcl"
    assert loc.belief == [] and loc.local_grids == [] and loc.polar_histograms.shape == (0, 360)
    assert loc.hyp_offsets[-1] == loc.hyp_pose.shape[0] == loc.hyp_prob.shape[0]
    assert np.all(np.diff(loc.hyp_offsets) == loc.diag_n_hypotheses)
    assert np.all(loc.diag_cpu_ms >= 0) and loc.diag_cpu_ms.max() > 0
    # level OK only while the cloud is concentrated: the published std is below the threshold then
    ok = loc.diag_level == 0
    assert ok.any() and (~ok).any()
    sigma = np.sqrt(np.linalg.eigvalsh(loc.pose_cov[:, :2, :2])[:, -1])
    assert np.all(sigma[ok] < MclConfig().output.confident_sigma_m)
    assert np.all(loc.diag_max_probability[ok] >= MclConfig().output.confident_cluster_weight)
    assert loc.diag_mode[0] == "global" and "tracking" in loc.diag_mode


def test_same_input_and_seed_give_the_same_bytes(smoke_run: Path, tmp_path: Path) -> None:
    cfg = MclConfig.model_validate({"filter": {"max_particles": 1500}})
    paths = []
    for i in range(2):
        paths.append(tmp_path / f"loc{i}.mcap")
        write_localization(localize_mcl(smoke_run, config=cfg, record_timing=False), paths[-1])
    assert paths[0].read_bytes() == paths[1].read_bytes()
    other = localize_mcl(smoke_run, config=cfg.model_copy(update={"seed": 5}), record_timing=False)
    assert not np.array_equal(other.pose, load_localization(paths[0]).pose)


def test_config_rejects_unknown_keys_and_round_trips() -> None:
    from histloc_cli.errors import ConfigError

    with pytest.raises(ConfigError, match="filter.max_partcles"):
        parse_mcl_config("filter:\n  max_partcles: 10\n", file="m.yaml")
    with pytest.raises(ConfigError, match="min_particles"):
        parse_mcl_config("filter: {min_particles: 600, max_particles: 500}\n", file="m.yaml")
    cfg = parse_mcl_config("sonar: {model: beam}\nseed: 3\n")
    assert parse_mcl_config(cfg.to_yaml()) == cfg


def test_cli_localize_method_mcl(smoke_run: Path, tmp_path: Path) -> None:
    runner = CliRunner()
    out = tmp_path / "loc_mcl.mcap"
    conf = tmp_path / "mcl.yaml"
    conf.write_text("filter: {max_particles: 2000}\n")
    res = runner.invoke(
        cli, ["localize", str(smoke_run), "-o", str(out), "--method", "mcl", "--config", str(conf)]
    )
    assert res.exit_code == 0, res.output
    loc = load_localization(out)
    assert loc.metadata["method"] == "mcl" and loc.pose_t_ns.size > 100
    assert "max_particles: 2000" in loc.config_yaml
    # an MCL config with a histogram-method key is bad input: one line, exit 2
    conf.write_text("local_grid: {size_cells: 40}\n")
    res = runner.invoke(
        cli, ["localize", str(smoke_run), "-o", str(out), "--method", "mcl", "--config", str(conf)]
    )
    assert res.exit_code == 2
    assert "local_grid" in res.output and "Traceback" not in res.output


@pytest.mark.slow
def test_cli_run_with_both_methods(tmp_path: Path) -> None:
    import json

    runner = CliRunner()
    res = runner.invoke(cli, ["run", str(SMOKE), "-o", str(tmp_path / "out"), "--method", "histloc,mcl"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "out" / "loc.mcap").is_file() and (tmp_path / "out" / "loc_mcl.mcap").is_file()
    metrics = json.loads((tmp_path / "out" / "report" / "metrics.json").read_text())
    names = set(metrics["methods"])
    assert {"odometry", "compass"} <= names and len(names - {"odometry", "compass"}) == 2
    res = runner.invoke(cli, ["run", str(SMOKE), "-o", str(tmp_path / "bad"), "--method", "histloc,amcl"])
    assert res.exit_code == 2 and "--method" in res.output


def test_global_localization_with_a_laser_log(tmp_path: Path) -> None:
    """A LaserScan log written by another tool (rosbags), foreign topic names, laser mount on /tf_static:
    the AMCL laser defaults (likelihood field, 30 beams of 181) localize it from a uniform start."""
    import foreign_logs as F

    from histloc_cli.localize.config import TopicsConfig

    record = F.simulate_smoke(seed=3)
    scans = F.synthesize_laser(record, seed=3)
    log = F.write_rosbag2(tmp_path / "laser_bag", F.laser_log_messages(record, scans))
    topics = F.ForeignTopics()
    cfg = MclConfig(topics=TopicsConfig(laser=topics.laser, odom=topics.odom, compass=topics.compass))
    loc = localize_mcl(log, config=cfg, map_path=F.SMOKE_WORLD, record_timing=False)
    m = evaluate_run(record, {"mcl": loc})["methods"]["mcl"]
    assert m["converged"] is True, m
    assert m["position_rmse_converged_m"] < 0.15, m
    assert m["confidently_wrong_s"] == 0.0
