"""The 2-D fit of the end points to the map (:mod:`histloc_cli.localize.scan_fit`): the kernel against its
twin, the search boxes, a known pose recovered from end points cast in a real map, and the localizer on a
real laser log with and without it."""

from __future__ import annotations

import math
from pathlib import Path

import naive_loc
import numpy as np
import pytest

from histloc_cli.localize import scan_fit as F
from histloc_cli.maps import load_map

REPO = Path(__file__).resolve().parent.parent
INTEL_MAP = REPO / "data" / "maps" / "intel_lab_gfs.yaml"


@pytest.mark.parametrize("seed", range(40))
def test_fit_search_matches_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(1, 30)), int(rng.integers(1, 30))
    # quantized values: ties happen, and the first of equals must win in both
    log_field = (rng.integers(-8, 1, (rows, cols)) * 0.25).astype(np.float32)
    res = float(rng.choice([0.05, 0.1, 0.3]))
    ox, oy = rng.uniform(-1, 1, 2)
    k = int(rng.integers(0, 25))
    ex, ey = rng.uniform(-2, 2, k), rng.uniform(-2, 2, k)
    centres = np.column_stack([rng.uniform(ox - 0.5, ox + cols * res + 0.5, 4),
                               rng.uniform(oy - 0.5, oy + rows * res + 0.5, 4)])  # fmt: skip
    offsets = F.box_offsets(float(rng.uniform(0, 0.3)), float(rng.uniform(0.04, 0.2)))
    rotations = F.box_rotations(float(rng.uniform(0, 5)), float(rng.uniform(0.5, 3)))
    xy, rot, val = np.empty((4, 2)), np.empty(4), np.empty(4)
    far = -3.5
    F.fit_search(ex, ey, centres, offsets, rotations, log_field, far, ox, oy, res, xy, rot, val)
    want = naive_loc.fit_search(ex, ey, centres, offsets, rotations, log_field, far, ox, oy, res)
    for h, (v, x, y, r) in enumerate(want):
        if k == 0:
            assert val[h] == -math.inf and tuple(xy[h]) == tuple(centres[h]) and rot[h] == 0.0
            continue
        assert val[h] == pytest.approx(v, abs=1e-9)
        assert (xy[h, 0], xy[h, 1], rot[h]) == pytest.approx((x, y, r), abs=1e-12)


@pytest.mark.parametrize("seed", range(30))
def test_fit_alternating_matches_twin(seed: int) -> None:
    rng = np.random.default_rng(1000 + seed)
    rows, cols = int(rng.integers(1, 30)), int(rng.integers(1, 30))
    log_field = (rng.integers(-8, 1, (rows, cols)) * 0.25).astype(np.float32)
    res = float(rng.choice([0.05, 0.1]))
    ox, oy = rng.uniform(-1, 1, 2)
    k = int(rng.integers(1, 20))
    ex, ey = rng.uniform(-2, 2, k), rng.uniform(-2, 2, k)
    centres = np.column_stack([rng.uniform(ox, ox + cols * res, 3), rng.uniform(oy, oy + rows * res, 3)])
    offsets = F.box_offsets(float(rng.uniform(0, 0.3)), float(rng.uniform(0.04, 0.2)))
    rotations = F.box_rotations(float(rng.uniform(0, 6)), float(rng.uniform(0.5, 3)))
    xy, rot, val = np.empty((3, 2)), np.empty(3), np.empty(3)
    F.fit_alternating(ex, ey, centres, offsets, rotations, log_field, -3.5, ox, oy, res, xy, rot, val)
    want = naive_loc.fit_alternating(ex, ey, centres, offsets, rotations, log_field, -3.5, ox, oy, res)
    for h, (v, x, y, r) in enumerate(want):
        assert val[h] == pytest.approx(v, abs=1e-9)
        assert (xy[h, 0], xy[h, 1], rot[h]) == pytest.approx((x, y, r), abs=1e-12)


def test_search_boxes() -> None:
    off = F.box_offsets(0.2, 0.1)
    assert off.shape == (25, 2) and tuple(off[0]) == (0.0, 0.0)
    assert np.all(np.diff(np.hypot(off[:, 0], off[:, 1])) >= -1e-12)  # nearest first: ties keep the centre
    assert F.box_offsets(0.0, 0.1).shape == (1, 2)
    rot = np.degrees(F.box_rotations(3.0, 1.5))
    np.testing.assert_allclose(rot, [0, 1.5, -1.5, 3, -3])
    assert F.box_rotations(0.0, 1.0).tolist() == [0.0]


def _cast(grid, x: float, y: float, yaw: float, n: int = 180) -> tuple[np.ndarray, np.ndarray]:  # type: ignore[no-untyped-def]
    """End points (relative to the robot, map axes) of n beams cast from (x, y, yaw) in the map, 8 m max."""
    occ = grid.occupancy == 100
    ex, ey = [], []
    for a in np.linspace(-math.pi / 2, math.pi / 2, n):
        for r in np.arange(0.05, 8.0, grid.resolution_m / 2):
            px, py = x + r * math.cos(yaw + a), y + r * math.sin(yaw + a)
            col = int((px - grid.origin_x_m) / grid.resolution_m)
            row = int((py - grid.origin_y_m) / grid.resolution_m)
            if not (0 <= row < grid.height and 0 <= col < grid.width) or occ[row, col]:
                ex.append(r * math.cos(yaw + a))
                ey.append(r * math.sin(yaw + a))
                break
    return np.array(ex), np.array(ey)


def test_fit_recovers_a_pose_in_a_real_map() -> None:
    grid = load_map(INTEL_MAP)
    fit = F.ScanFit(grid, sigma_m=0.1, max_dist_m=1.0, z_hit=0.9, z_rand=0.1, range_max_m=50.0, beams=120,
                    search_half_m=0.2, search_step_m=0.1, search_half_deg=3.0, search_step_deg=1.5,
                    track_half_m=0.15, track_step_m=0.05, track_half_deg=6.0, track_step_deg=1.0)  # fmt: skip
    x, y, yaw = 1.0, -12.0, 0.3  # a corridor of the Intel lab
    ex, ey = _cast(grid, x, y, yaw)
    assert ex.size > 50
    placed = np.zeros((3, ex.size))
    placed[2] = np.arctan2(ey, ex)
    beams = fit.beams(placed, np.hypot(ex, ey), np.full(ex.size, 50.0), np.ones(ex.size, dtype=bool),
                      rotate_rad=math.radians(-4.0))  # the end points placed along a heading 4 deg off
    # started 0.1 m off in both axes: the tracking box finds the pose, the heading to the degree
    r = fit.fit(beams, np.array([[x + 0.1, y - 0.1], [x + 8.0, y + 5.0]]), tracking=True)
    assert np.hypot(r.xy[0, 0] - x, r.xy[0, 1] - y) <= 0.051
    assert math.degrees(r.rotation[0]) == pytest.approx(4.0, abs=1.0)
    # the true place fits far better than one 9 m away
    assert r.mean_loglik[0] > r.mean_loglik[1] + 0.5


@pytest.fixture(scope="module")
def fr079_sim():  # type: ignore[no-untyped-def]
    """The simulated tour of the Freiburg 079 building (sonar and compass), seed 1."""
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    return simulate(load_scenario(REPO / "scenarios" / "fr079_sim.yaml"))


def test_monitor_turns_sonar_false_alarms_away(fr079_sim, tmp_path_factory, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    """On a building the defaults were not tuned on, the sonar's histogram gates fail on entering offices;
    without the fit's judgement (fit.mode off) the localizer leaves a correct track and a far office wins,
    at level OK; in the default monitor mode the track is kept (the end points still fit the map there)."""
    from histloc_cli.evaluate.metrics import evaluate_run
    from histloc_cli.localize import LocalizerConfig, localize_inputs, parse_localizer_config
    from histloc_cli.localize.inputs import inputs_from_simulation

    monkeypatch.setenv("HISTLOC_CACHE", str(tmp_path_factory.mktemp("cache")))
    inp = inputs_from_simulation(fr079_sim)
    out = {}
    for name, cfg in (("monitor", LocalizerConfig()), ("off", parse_localizer_config("fit: {mode: 'off'}"))):
        loc = localize_inputs(inp, config=cfg, record_timing=False)
        out[name] = evaluate_run(fr079_sim, {"histloc": loc})
    mon, off = out["monitor"]["methods"]["histloc"], out["off"]["methods"]["histloc"]
    assert mon["converged"] and mon["convergence_distance_m"] < 15.0
    assert mon["confidently_wrong_s"] == 0.0
    assert mon["position_rmse_converged_m"] < 0.15
    assert off["convergence_distance_m"] is None or off["convergence_distance_m"] > 30.0
    assert off["confidently_wrong_s"] > 5.0


def test_a_box_too_fine_is_a_config_error(tmp_path: Path) -> None:
    from click.testing import CliRunner

    from histloc_cli.cli.main import cli

    cfg = tmp_path / "loc.yaml"
    cfg.write_text("fit:\n  search_step_m: 0.00001\n")
    run = tmp_path / "run.mcap"
    from histloc_cli.log.writer import write_simulation
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    write_simulation(simulate(load_scenario(REPO / "scenarios" / "smoke.yaml")), run)
    out = tmp_path / "o.mcap"
    res = CliRunner().invoke(cli, ["localize", str(run), "-o", str(out), "--config", str(cfg)])
    assert res.exit_code == 2
    line = res.output.strip().splitlines()[-1]
    assert "loc.yaml" in line and "fit" in line and "at most 100000" in line
    assert not out.exists()
