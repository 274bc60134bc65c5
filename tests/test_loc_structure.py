"""Heading without a compass: the angle-histogram kernels against their twins, the structural offset on
rotated data, and whole replays on the smoke world with no compass and an odometry frame turned against
the map frame (heading hypotheses)."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import naive_loc
import numpy as np
import pytest

from histloc_cli.localize import LocalizerConfig, localize_inputs, parse_localizer_config
from histloc_cli.localize import structure as S
from histloc_cli.localize.inputs import LocalizerInputs, inputs_from_simulation
from histloc_cli.log.records import SimulationRecord
from histloc_cli.maps import load_world

DATA = Path(__file__).resolve().parent.parent / "data"
ROUTE = [(1.5, 3.8), (8.5, 3.8), (8.0, 1.5), (8.5, 3.8), (2.5, 4.0), (2.2, 1.4)]


@pytest.fixture(scope="module", autouse=True)
def _cache(tmp_path_factory: pytest.TempPathFactory) -> None:
    mp = pytest.MonkeyPatch()
    mp.setenv("HISTLOC_CACHE", str(tmp_path_factory.mktemp("cache")))
    yield
    mp.undo()


@pytest.fixture(scope="module")
def smoke_grid():  # type: ignore[no-untyped-def]
    return load_world(DATA / "smoke.world")


# ------------------------------------------------------------------------------------ kernels vs twins


@pytest.mark.parametrize("seed", range(40))
def test_pair_histogram_matches_twin(seed: int) -> None:
    rng = np.random.default_rng(seed)
    n = int(rng.integers(0, 60))
    x, y = rng.uniform(-2, 2, n), rng.uniform(-2, 2, n)
    w = rng.uniform(0.1, 2.0, n)
    lo, hi = float(rng.uniform(0.0, 0.5)), float(rng.uniform(0.6, 3.0))
    bins = int(rng.choice([36, 180, 360]))
    hist = np.zeros(bins)
    count = S.pair_direction_histogram(x, y, w, lo, hi, hist)
    want, want_count = naive_loc.pair_direction_histogram(list(x), list(y), list(w), lo, hi, bins)
    assert count == want_count
    np.testing.assert_allclose(hist, want, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("seed", range(15))
def test_boundary_histogram_matches_twin(seed: int) -> None:
    rng = np.random.default_rng(100 + seed)
    h, w = int(rng.integers(1, 25)), int(rng.integers(1, 25))
    boundary = rng.random((h, w)) < rng.uniform(0.05, 0.5)
    res = float(rng.choice([0.05, 0.1]))
    lo, hi = float(rng.uniform(0.0, 0.2)), float(rng.uniform(0.3, 0.8))
    hist = np.zeros(S.BINS)
    count = S.boundary_direction_histogram(boundary, res, lo, hi, hist)
    want, want_count = naive_loc.boundary_direction_histogram(boundary, res, lo, hi, S.BINS)
    assert count == want_count
    np.testing.assert_allclose(hist, want, rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("seed", range(10))
def test_circular_correlation_matches_loop(seed: int) -> None:
    rng = np.random.default_rng(200 + seed)
    a, b = rng.random(S.BINS), rng.random(S.BINS)
    np.testing.assert_allclose(S.circular_correlation(a, b), naive_loc.circular_correlation(a, b), rtol=1e-9)


def test_smooth_circular_matches_the_roll_sum() -> None:
    """The compiled smoothing against the np.roll sum it replaced, to the bit, on many histograms and
    widths (including a kernel cut at B / 2 and sigma 0)."""
    rng = np.random.default_rng(210)
    for case in range(300):
        nb = int(rng.choice([4, 7, S.BINS, 360]))
        h = rng.random(nb) * (rng.random(nb) < 0.5)
        sigma = float([0.0, rng.uniform(0.05, 3.0), rng.uniform(3.0, 100.0)][case % 3])
        got = S.smooth_circular(h, sigma)
        want = naive_loc.smooth_circular(h, sigma)
        assert got.tobytes() == want.tobytes(), (case, nb, sigma)


def test_correlation_peaks_sub_bin() -> None:
    k = np.arange(S.BINS, dtype=float)
    corr = np.exp(-0.5 * ((k - 40.3) / 3.0) ** 2) + 0.8 * np.exp(-0.5 * ((k - 130.0) / 3.0) ** 2)
    peaks = S.correlation_peaks(corr, min_ratio=0.5, separation_bins=10, max_peaks=4)
    assert len(peaks) == 2
    assert math.degrees(peaks[0][0]) == pytest.approx(40.3, abs=0.1) and peaks[0][1] == 1.0
    assert math.degrees(peaks[1][0]) == pytest.approx(130.0, abs=0.1)
    assert peaks[1][1] == pytest.approx(0.8, abs=0.01)
    assert S.correlation_peaks(np.zeros(S.BINS), min_ratio=0.5, separation_bins=10, max_peaks=4) == []


def test_structural_offset_recovers_a_rotation(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    """Wall points of the map turned by a known angle: the offset (mod 90 deg in this rectangular world)
    comes back to within a degree."""
    md = S.MapDirections(smoke_grid.occupancy, smoke_grid.resolution_m, pair_min_m=0.3, pair_max_m=1.5,
                         smooth_deg=1.0)  # fmt: skip
    rows, cols = np.nonzero(smoke_grid.occupancy == 100)
    rng = np.random.default_rng(5)
    pick = rng.choice(rows.size, 400, replace=False)
    x = smoke_grid.origin_x_m + (cols[pick] + 0.5) * smoke_grid.resolution_m
    y = smoke_grid.origin_y_m + (rows[pick] + 0.5) * smoke_grid.resolution_m
    for turn_deg in (0.0, 17.0, -63.5, 117.0):
        c, s = math.cos(math.radians(-turn_deg)), math.sin(math.radians(-turn_deg))
        ox, oy = c * x - s * y, s * x + c * y  # the points in a frame turned by -turn: map = odom + turn
        h, n = S.observed_histogram(ox, oy, pair_min_m=0.3, pair_max_m=1.5, smooth_bins=md.smooth_bins)
        assert n > 100
        peaks = S.structural_offsets(h, md, min_ratio=0.5, max_peaks=4)
        err = min(abs((math.degrees(p) - turn_deg + 45.0) % 90.0 - 45.0) for p, _ in peaks)
        assert err < 1.0, (turn_deg, peaks)


# --------------------------------------------------------------------------- replays without a compass


def _without_compass(
    rec: SimulationRecord, *, turn_rad: float, shift: tuple[float, float]
) -> LocalizerInputs:
    """The run's inputs with no compass and the odometry frame turned by turn_rad and shifted (a real log's
    odometry frame: any rigid offset from the map frame)."""
    inp = inputs_from_simulation(rec)
    c, s = math.cos(turn_rad), math.sin(turn_rad)
    o = inp.odom_pose
    odom = np.column_stack([c * o[:, 0] - s * o[:, 1] + shift[0], s * o[:, 0] + c * o[:, 1] + shift[1],
                            (o[:, 2] + turn_rad + math.pi) % (2 * math.pi) - math.pi])  # fmt: skip
    return dataclasses.replace(inp, odom_pose=odom, compass_t_ns=np.zeros(0, dtype=np.int64),
                               compass_heading_rad=np.zeros(0))  # fmt: skip


def _errors(rec: SimulationRecord, pose_t: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    gi = np.clip(np.searchsorted(rec.gt_t_ns, pose_t), 0, rec.gt_t_ns.size - 1)
    err = np.hypot(*(pose[:, :2] - rec.gt_pose[gi, :2]).T)
    yaw = np.degrees(np.abs((pose[:, 2] - rec.gt_pose[gi, 2] + np.pi) % (2 * np.pi) - np.pi))
    return err, yaw


@pytest.mark.parametrize(("seed", "turn_deg"), [(1, 117.0), (4, -40.0)])
def test_no_compass_any_odometry_frame(smoke_grid, seed: int, turn_deg: float) -> None:  # type: ignore[no-untyped-def]
    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=seed)
    inp = _without_compass(rec, turn_rad=math.radians(turn_deg), shift=(31.0, -12.0))
    with pytest.warns(UserWarning, match="no compass"):
        out = localize_inputs(inp, config=LocalizerConfig(), record_timing=False)
    err, yaw = _errors(rec, out.pose_t_ns, out.pose)
    last = slice(int(0.6 * err.size), None)
    assert float(np.median(err[last])) < 0.3
    # 8.8 / 9.2 deg on seeds 1 / 4 since the sonar's fit holds the track through a missed-gate stretch
    # (fit.monitor_hold_score); with fit.mode off that stretch sends it back to the search, which found a
    # better heading here (1.6 / 0.7 deg) but on the real simulator's office without a compass converged
    # within 15 m in 0/10 seeds instead of 4/10 (docs/localizer.md, "Sonar: the fit as a judge")
    assert float(np.median(yaw[last])) < 10.0
    assert out.metadata["heading_source"] == "structure"
    assert int(out.metadata["heading_hypotheses_max"]) >= 2  # several headings were searched
    assert "tracking" in out.diag_mode
    # honest confidence: never level OK while more than 1 m off
    assert not np.any((out.diag_level == 0) & (err > 1.0))


def test_structure_off_keeps_the_odometry_yaw(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    """structure.mode off is the paper's setting: no compass means the odometry yaw, so a turned odometry
    frame builds every grid turned and the localizer cannot find the robot."""
    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=1)
    inp = _without_compass(rec, turn_rad=math.radians(117.0), shift=(0.0, 0.0))
    out = localize_inputs(inp, config=parse_localizer_config("structure: {mode: 'off'}"), record_timing=False)
    _, yaw = _errors(rec, out.pose_t_ns, out.pose)
    assert "heading_source" not in out.metadata
    assert float(np.median(yaw)) > 45.0


def test_compass_log_takes_no_heading_hypotheses(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    """With a compass the structure is not used (auto): one heading, as before."""
    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=1)
    out = localize_inputs(inputs_from_simulation(rec), config=LocalizerConfig(), record_timing=False)
    assert "heading_source" not in out.metadata
    assert int(out.diag_n_hypotheses.max()) <= LocalizerConfig().hypotheses.max_hypotheses


def test_lost_track_searches_with_the_tracking_gate(smoke_grid) -> None:  # type: ignore[no-untyped-def]
    """structure.lost_search_gate_deg: a structural heading 20 deg off theta_bar is followed by a fresh
    search (search_gate_deg 30), not by one that began with a lost sure track (8), nor while tracking; with
    the setting null the lost track's search takes the wide gate again."""
    from histloc_cli.localize.hybrid_map import build_hybrid_map
    from histloc_cli.localize.pipeline import MODE_GLOBAL, MODE_TRACKING, _Replay

    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=1)
    inp = _without_compass(rec, turn_rad=0.0, shift=(0.0, 0.0))
    for cfg_text, lost_ok in (("{}", False), ("structure: {lost_search_gate_deg: null}", True)):
        cfg = parse_localizer_config(cfg_text)
        with pytest.warns(UserWarning, match="no compass"):
            rep = _Replay(inp, cfg, build_hybrid_map(inp.grid, cfg))
        odo = np.array([0.0, 0.0, 0.0])
        theta_bar = math.radians(10.0)
        offsets = [(math.radians(30.0), 1.0)]  # candidates at 30 + k 90 deg: the nearest is 20 deg away
        reading, ok = rep.heading_reading(None, offsets, theta_bar, odo, MODE_GLOBAL)
        assert ok and math.degrees(reading) == pytest.approx(30.0)
        assert rep.heading_reading(None, offsets, theta_bar, odo, MODE_GLOBAL, True)[1] is lost_ok
        assert rep.heading_reading(None, offsets, theta_bar, odo, MODE_TRACKING)[1] is False
        # within 8 deg the lost track's search follows the structure as a tracked heading does
        near = [(math.radians(15.0), 1.0)]
        assert rep.heading_reading(None, near, theta_bar, odo, MODE_GLOBAL, True)[1] is True


@pytest.mark.parametrize(("lost", "eps"), [(True, 0.05), (True, None), (False, 0.05)])
def test_lost_sure_track_keeps_its_heading_weight(smoke_grid, lost: bool, eps: float | None) -> None:  # type: ignore[no-untyped-def]
    """structure.lost_new_weight: when a sure track is lost the new heading hypotheses share eps and the lost
    one keeps 1 - eps; a track never reported sure (or the setting null) gives every heading equal weight."""
    from histloc_cli.localize.hybrid_map import build_hybrid_map
    from histloc_cli.localize.pipeline import MODE_GLOBAL, _Replay

    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=1)
    inp = _without_compass(rec, turn_rad=0.0, shift=(0.0, 0.0))
    cfg = parse_localizer_config("{}" if eps is not None else "structure: {lost_new_weight: null}")
    with pytest.warns(UserWarning, match="no compass"):
        rep = _Replay(inp, cfg, build_hybrid_map(inp.grid, cfg))
    b = rep.branches[0]
    b.mode, b.track_reported_ok, b.log_w = MODE_GLOBAL, lost, 0.0  # searching since a (sure) track's loss
    b.hyps.add(np.array([[2.0, 3.0]]), np.zeros(1), sigma_m=0.3)
    rep.n_spawns = 1  # not the first spawn: the lost hypothesis stays
    b.theta_hat = float(rep.odo_upd[0][2]) + math.radians(90.0)  # 50 deg from both candidates
    rep.spawn_heading_hypotheses(0, [(math.radians(40.0), 1.0)])  # headings yaw_odom + 40 and + 220 deg
    w = np.exp([br.log_w for br in rep.branches])
    assert rep.branches[0] is b and len(rep.branches) == 3 and w.sum() == pytest.approx(1.0)
    if lost and eps is not None:
        assert w[0] == pytest.approx(1.0 - eps) and w[1:] == pytest.approx(eps / 2)
    else:
        assert w == pytest.approx(1.0 / 3.0)


@pytest.mark.parametrize("ratio", [10.0, 3.0, None])
def test_estimate_while_searching_continues_the_lost_track(smoke_grid, ratio: float | None) -> None:  # type: ignore[no-untyped-def]
    """output.switch_ratio: while searching after a track, the published estimate is the hypothesis that
    continues the last published one until another is switch_ratio times as probable; then, and after a
    move off it, the best one until the next track. None: always the best."""
    from histloc_cli.localize.hybrid_map import build_hybrid_map
    from histloc_cli.localize.pipeline import MODE_GLOBAL, MODE_TRACKING, _Replay

    rec = naive_loc.synthetic_run(smoke_grid, ROUTE, seed=1)
    inp = inputs_from_simulation(rec)
    radius_m = 1.0 if ratio == 10.0 else 0.5
    body = ("output: {switch_ratio: null}" if ratio is None else
            f"output: {{switch_ratio: {ratio}, follow_radius_m: {radius_m}}}")  # fmt: skip
    cfg = parse_localizer_config(body)
    rep = _Replay(inp, cfg, build_hybrid_map(inp.grid, cfg))
    radius = cfg.output.follow_radius_m
    # the best far off; the continuing one; one farther off but within the radius; one at the place of the
    # continuing one, more probable, but turned 90 deg (another heading hypothesis)
    hp = np.array([[8.0, 2.0, 0.1], [2.0, 3.0, 0.2], [2.0 + 0.9 * radius, 3.0, 0.3], [2.0, 3.1, 1.8]])
    assert rep.published_hypothesis(0, MODE_TRACKING, hp[:1], np.ones(1), 0, False) == 0
    assert not rep.following  # a track never reported sure is not continued
    assert rep.published_hypothesis(0, MODE_TRACKING, hp[:1], np.ones(1), 0, True) == 0
    assert rep.following == (ratio is not None)
    rep.pose[0] = (2.0, 3.0, 0.2)  # the last tracked estimate
    # the best (index 0) is 4x as probable as the continuing one (index 1)
    pr = np.array([0.8, 0.2, 0.1, 0.3])
    got = rep.published_hypothesis(1, MODE_GLOBAL, hp, pr, 0, True)
    assert got == (1 if ratio == 10.0 else 0)
    assert rep.following == (ratio == 10.0)
    if ratio == 10.0:
        rep.pose[1] = hp[1]
        # the continuing hypothesis moved a little; the best is now 19x as probable: the estimate moves off
        hp[1, 0] += 0.1
        assert rep.published_hypothesis(2, MODE_GLOBAL, hp, np.array([0.95, 0.05, 0.0, 0.0]), 0, True) == 0
        assert not rep.following
        rep.pose[2] = hp[0]
        assert rep.published_hypothesis(3, MODE_GLOBAL, hp, pr, 2, True) == 2  # and stays with the best
        # no hypothesis near the last estimate: the best
        assert rep.published_hypothesis(4, MODE_TRACKING, hp, pr, 0, True) == 0 and rep.following
        rep.pose[4] = (5.0, 5.0, 0.0)
        assert rep.published_hypothesis(5, MODE_GLOBAL, hp, pr, 0, True) == 0 and not rep.following
