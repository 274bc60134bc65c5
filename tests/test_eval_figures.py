"""Figures: content checks on the returned matplotlib figures, helpers, and missing optional data."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path
from typing import Any

import eval_fixtures as fx
import numpy as np
import pytest

from histloc_cli.evaluate import figures as F
from histloc_cli.evaluate.metrics import evaluate


@pytest.fixture(scope="module")
def case() -> tuple[Any, Any, Any]:
    run = fx.make_run()
    loc = fx.make_localization(run)
    return run, loc, evaluate(run, {"histloc": loc})


def test_importing_the_package_loads_neither_matplotlib_nor_numba() -> None:
    code = (
        "import sys, histloc_cli.evaluate, histloc_cli.evaluate.report, histloc_cli.evaluate.figures; "
        "print(sorted(m for m in ('matplotlib', 'numba', 'mcap') if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_fig1_shows_the_grid_and_its_histograms(case: tuple[Any, Any, Any]) -> None:
    run, loc, ev = case
    fig = F.figure_local_grid(ev, run, "histloc", loc)
    assert fig is not None
    ax, ax_x, ax_y = fig.axes[:3]
    assert len(ax.images) == 1 and ax.images[0].get_array().shape[:2] == (60, 60)
    # the marginal histograms sum to the grid's cell counts (3 stairs each: O, E, U)
    hx, hy = F.xy_histograms(
        loc.local_grids[F._nearest_index(loc.local_grid_t_ns, F.snapshot_time_ns(ev, "histloc", loc))]
    )
    steps_x = [p.get_data().values for p in ax_x.patches]
    assert len(steps_x) == 3
    np.testing.assert_array_equal(np.stack(steps_x), hx)
    assert len(ax_y.patches) == 3
    assert int(hx.sum()) == int(hy.sum()) == 3600


def test_fig3_marks_the_chi2_minimum(case: tuple[Any, Any, Any]) -> None:
    _run, loc, ev = case
    fig = F.figure_polar(ev, "histloc", loc)
    assert fig is not None
    assert fig.axes[0].name == "polar"
    assert "minimum at" in fig.axes[1].get_legend().get_texts()[0].get_text()


def test_fig5_spans_the_collapse_of_the_hypotheses(case: tuple[Any, Any, Any]) -> None:
    run, loc, ev = case
    fig = F.figure_belief(ev, run, "histloc", loc)
    assert fig is not None
    titles = [a.get_title() for a in fig.axes if a.get_title().startswith("t = ")]
    assert titles[0].startswith("t = 0.0 s\nfirst update")
    # the fixture's max P is 1/n while searching and 0.9 once tracking: the collapse panels follow it
    t_s = ev.ground_truth.seconds(loc.pose_t_ns)
    t_half = float(t_s[np.flatnonzero(np.asarray(loc.diag_max_probability) > 0.5)[0]])
    shown = [float(t.split(" ")[2]) for t in titles]
    assert any(abs(x - t_half) <= 1.0 for x in shown)  # 1 Hz belief frames
    # the truth is an open ring, so the best cell under it stays visible
    ring = [ln for ln in fig.axes[0].lines if ln.get_label() == "true position"][0]
    assert ring.get_markerfacecolor() == "none"


def test_belief_snapshot_times_follow_the_diagnostics() -> None:
    t = np.arange(0.0, 40.0, 1.0)
    diag_t = np.arange(0.0, 40.0, 0.3)
    p = np.clip(diag_t / 20.0, 0.02, 1.0)  # max P rises linearly, 0.5 at 10 s, 0.99 at 19.8 s
    picks = F.belief_snapshot_times_s(t, diag_t_s=diag_t, max_probability=p)
    times = [x for x, _ in picks]
    assert times[0] == 0.0 and picks[0][1] == "first update"
    assert times[2] == pytest.approx(10.2) and "0.5" in picks[2][1]
    assert times[3] == pytest.approx(19.8) and times[4] == pytest.approx(24.8)
    assert times == sorted(times)
    assert F.belief_snapshot_indices(t, times) == [0, 6, 11, 20, 25]
    # never above 0.5 (or no diagnostics): evenly over the run
    flat = F.belief_snapshot_times_s(t, diag_t_s=diag_t, max_probability=np.full(diag_t.size, 0.1), panels=4)
    assert [x for x, _ in flat] == pytest.approx([0.0, 13.0, 26.0, 39.0])
    assert F.belief_snapshot_indices(np.zeros(0), [1.0]) == []
    assert F.belief_snapshot_indices(t, [100.0]) == [39]


def test_envelope_keeps_every_bins_extremes() -> None:
    rng = np.random.default_rng(3)
    for n in (10, 2001, 14001, 99_999):
        t = np.arange(n, dtype=np.float64)
        y = rng.standard_normal(n)
        y[rng.integers(0, n, size=3)] = np.nan
        te, ye = F.envelope(t, y, bins=500)
        if n <= 1000:
            assert np.array_equal(te, t) and np.array_equal(ye, y, equal_nan=True)
            continue
        assert np.all(np.diff(te) > 0) and te.size <= 2 * 500 + 2 + 3
        assert np.isnan(ye).sum() == np.isnan(y).sum()  # line breaks kept
        width = -(-n // 500)
        for k in range(0, 500, 37):  # each bin's smallest and largest finite value survive
            seg = y[k * width:(k + 1) * width]
            seg_t = t[k * width:(k + 1) * width]
            if seg.size == 0 or not np.isfinite(seg).any():
                continue
            kept = np.isin(seg_t, te)
            assert np.nanmin(seg) in seg[kept] and np.nanmax(seg) in seg[kept]


def test_not_ok_spans_follow_the_diagnostics_level() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    level = np.array([1, 1, 0, 0, 1, 0], dtype=np.uint8)
    assert F.not_ok_spans_s(t, level, 6.0) == [(0.0, 2.0), (4.0, 5.0)]
    assert F.not_ok_spans_s(t, np.array([0, 0, 0, 0, 0, 1]), 6.0) == [(5.0, 6.0)]
    assert F.not_ok_spans_s(t, np.zeros(3), 6.0) == []  # not one level per update: no spans


def test_hypotheses_shading_is_the_files_level(case: tuple[Any, Any, Any]) -> None:
    _run, loc, ev = case
    fig = F.figure_hypotheses(ev, {"histloc": loc})
    gt = ev.ground_truth
    spans = F.not_ok_spans_s(gt.seconds(loc.pose_t_ns), loc.diag_level, gt.duration_s)
    assert spans
    shaded = list(fig.axes[0].patches)  # axvspan: one Rectangle per span (matplotlib >= 3.9)
    assert len(shaded) == len(spans)
    for patch, (t0, t1) in zip(shaded, spans, strict=True):
        x0 = patch.get_x()  # type: ignore[attr-defined]
        assert x0 == pytest.approx(t0) and x0 + patch.get_width() == pytest.approx(t1)  # type: ignore[attr-defined]


def test_kidnap_legend_only_with_kidnaps() -> None:
    for kidnap_s in (None, 30.0):
        run = fx.make_run(kidnap_s=kidnap_s)
        ev = evaluate(run, {"histloc": fx.make_localization(run)})
        fig = F.figure_trajectories(ev, run)
        labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
        assert ("kidnap (jump)" in labels) == (kidnap_s is not None)


def test_time_plots_draw_localizers_on_top_and_keep_odometry_in_view(case: tuple[Any, Any, Any]) -> None:
    _run, _loc, ev = case
    for fig in (F.figure_errors(ev), F.figure_orientation(ev)):
        ax = fig.axes[1]
        z = {ln.get_label(): ln.get_zorder() for ln in ax.lines}
        assert z["histloc"] > z["calibrated odometry"] > z["odometry + compass"]
        odo = next(ln for ln in ax.lines if ln.get_label() == "calibrated odometry")
        t = np.asarray(odo.get_xdata(), dtype=np.float64)
        y = np.abs(np.asarray(odo.get_ydata(), dtype=np.float64))
        kidnap_s = float(ev.ground_truth.seconds(ev.ground_truth.kidnap_t_ns)[0])
        before = t < kidnap_s  # after a kidnap the baselines (which do not feel it) say nothing
        lo, hi = ax.get_ylim()
        assert before.sum() > 100
        assert np.mean((y[before] >= lo) & (y[before] <= hi)) >= 0.99  # odometry's drift stays on the axis


def test_belief_entropy() -> None:
    assert F.belief_entropy_bits(np.ones((4, 4))) == pytest.approx(4.0)
    one = np.zeros((3, 3))
    one[1, 1] = 100
    assert F.belief_entropy_bits(one) == 0.0
    assert F.belief_entropy_bits(np.zeros((2, 2))) is None


def test_fig6_has_truth_estimate_and_baselines(case: tuple[Any, Any, Any]) -> None:
    _run, _loc, ev = case
    fig = F.figure_orientation(ev)
    labels = [line.get_label() for line in fig.axes[0].lines]
    assert {"ground truth", "histloc", "calibrated odometry", "odometry + compass"} <= set(labels)
    # on the truth's branch: the converged estimate stays within a few degrees of the truth line
    truth = next(line for line in fig.axes[0].lines if line.get_label() == "ground truth")
    est = next(line for line in fig.axes[0].lines if line.get_label() == "histloc")
    t_e, y_e = est.get_data()
    y_t = np.interp(t_e, *truth.get_data())
    late = np.asarray(t_e) > 40.0
    assert np.max(np.abs(np.asarray(y_e)[late] - y_t[late])) < 10.0


def _bare(loc: Any) -> Any:
    """An estimate file as MCL writes it: no belief, local grids or polar histograms."""
    return replace(
        loc,
        belief=[],
        belief_t_ns=np.zeros(0, np.int64),
        local_grids=[],
        local_grid_t_ns=np.zeros(0, np.int64),
        polar_histograms=np.zeros((0, 360), np.float32),
        polar_t_ns=np.zeros(0, np.int64),
    )


def test_optional_data_missing_skips_those_figures(case: tuple[Any, Any, Any], tmp_path: Path) -> None:
    run, loc, _ev = case
    bare = _bare(loc)
    ev = evaluate(run, {"histloc": bare})
    (tmp_path / "figures").mkdir()
    made = F.render_figures(ev, run, {"histloc": bare}, tmp_path / "figures")
    assert [f.name for f in made] == [
        "trajectories.png",
        "errors.png",
        "fig6_orientation.png",
        "hypotheses.png",
    ]
    assert sorted(p.name for p in (tmp_path / "figures").iterdir()) == sorted(f.name for f in made)


def test_two_methods_side_by_side(case: tuple[Any, Any, Any], tmp_path: Path,
                                  monkeypatch: pytest.MonkeyPatch) -> None:
    """A histloc file and an MCL-like file (no belief, grids, polar): both trajectories and errors are
    drawn, the paper's Fig. 1/3/5 only for histloc; two forked workers give the same bytes as one."""
    run, loc, _ev = case
    locs = {"histloc": loc, "mcl": _bare(replace(loc, pose=loc.pose + np.array([0.05, 0.0, 0.0])))}
    ev = evaluate(run, locs)
    names = {}
    for workers in ("1", "2"):
        monkeypatch.setenv(F.FIGURE_WORKERS_ENV, workers)
        (tmp_path / workers).mkdir()
        names[workers] = {f.name: f.png for f in F.render_figures(ev, run, locs, tmp_path / workers)}
    assert names["1"] == names["2"]
    assert {"fig5_belief_histloc.png", "fig1_local_grid_histloc.png"} <= set(names["1"])
    assert not any(n.endswith("_mcl.png") for n in names["1"])
    traj = F.figure_trajectories(ev, run)
    labels = {t.get_text() for t in traj.axes[0].get_legend().get_texts()}
    assert {"histloc (converged)", "mcl (converged)"} <= labels
    err = {ln.get_label() for ln in F.figure_errors(ev).axes[0].lines}
    assert {"histloc", "mcl"} <= err


def test_safe_name() -> None:
    assert F.safe_name("loc v2/run#1") == "loc_v2_run_1"
    assert F.safe_name("///") == "estimate"


def test_snapshot_is_the_richest_grid_after_convergence(case: tuple[Any, Any, Any]) -> None:
    _run, loc, ev = case
    t = F.snapshot_time_ns(ev, "histloc", loc)
    t_conv = ev.series["histloc"].settle_t_s[0]
    assert t_conv is not None
    start_ns = ev.ground_truth.t0_ns + int(round((t_conv + 2.0) * 1e9))
    assert t >= start_ns and t in set(int(v) for v in loc.local_grid_t_ns)
    occupied = {
        int(ts): int(np.count_nonzero(np.asarray(g) == 100))
        for ts, g in zip(loc.local_grid_t_ns, loc.local_grids, strict=True)
        if int(ts) >= start_ns
    }
    assert occupied[t] == max(occupied.values())
