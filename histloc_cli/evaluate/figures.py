"""The report's figures: the paper's (Fig. 1, 3, 5, 6) and the error, trajectory and hypothesis plots.

matplotlib is imported inside the functions (``histloc --help`` must not pay for it) and used through
``matplotlib.figure.Figure`` with the Agg canvas, never ``pyplot``, so no global backend is switched and
figures are freed when they go out of scope. PNGs are written with ``metadata={"Software": None}`` and
``svg.hashsalt`` fixed, so the same inputs give the same bytes on the same matplotlib version.

Each ``figure_*`` function returns a ``Figure``; :func:`render_figures` makes all of them for one report
and saves them as ``figures/*.png``. The numpy helpers at the top (:func:`xy_histograms`,
:func:`chi2_over_shifts`, :func:`belief_entropy_bits`) are plain maths and are tested on their own.
"""

from __future__ import annotations

import io
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, cast

import numpy as np

from histloc_cli.evaluate.metrics import MethodKind, RunEvaluation, hypotheses_per_update
from histloc_cli.log.records import LocalizationRecord, SimulationRecord
from histloc_cli.maps import OCCUPIED, GridMap, atomic_write_bytes

if TYPE_CHECKING:
    from matplotlib.axes import Axes
    from matplotlib.figure import Figure
    from matplotlib.projections.polar import PolarAxes

#: Figure resolution [dots per inch]: 110 keeps a 9-inch figure about 1000 px wide, readable on screen
#: and small enough to embed (the synthetic report's PNGs measure 50-170 kB each).
DPI = 110
#: Number of belief snapshots in Fig. 5 (the paper shows the distribution at a few instants).
BELIEF_PANELS = 6

TRUTH_COLOR = "black"
BASELINE_COLORS = {"odometry": "#ff7f0e", "compass": "#2ca02c"}
LOCALIZER_COLORS = ("#1f77b4", "#9467bd", "#d62728", "#17becf", "#8c564b", "#e377c2")
OEU_COLORS = ("#222222", "#4daf4a", "#a6a6a6")  # occupied, empty, unknown
OEU_LABELS = ("occupied O", "empty E", "unknown U")

_RC: dict[Any, Any] = {
    "svg.hashsalt": "histloc",
    "font.size": 9.0,
    "axes.titlesize": 10.0,
    "axes.grid": True,
    "grid.alpha": 0.3,
    "legend.fontsize": 8.0,
    "legend.framealpha": 0.85,
    "image.interpolation": "nearest",
}


@dataclass(frozen=True)
class FigureFile:
    """One saved figure: file name (in ``figures/``), title and caption for the report, PNG bytes."""

    name: str
    title: str
    caption: str
    png: bytes


# ------------------------------------------------------------------------------------ numpy helpers


def xy_histograms(local_grid: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """x- and y-histograms of a local occupancy grid (§2, Fig. 1).

    ``local_grid`` ``int8 (n_rows, n_cols)``: 100 occupied, 0 empty, -1 unknown (row 0 at the bottom).
    Returns ``h_x`` ``int64 (3, n_cols)`` (per column: counts of O, E, U cells) and ``h_y``
    ``int64 (3, n_rows)`` (per row).
    """
    g = np.asarray(local_grid)
    if g.ndim != 2:
        raise ValueError(f"expected a 2-D grid, got shape {g.shape}")
    masks = (g == OCCUPIED, (g >= 0) & (g < OCCUPIED), g < 0)
    h_x = np.stack([m.sum(axis=0) for m in masks]).astype(np.int64)
    h_y = np.stack([m.sum(axis=1) for m in masks]).astype(np.int64)
    return h_x, h_y


def chi2_over_shifts(h_now: np.ndarray, h_prev: np.ndarray) -> np.ndarray:
    """χ² (eq. 6) between ``h_now`` and ``h_prev`` circularly shifted by ``s`` sectors, for every ``s``.

    ``h_now``, ``h_prev`` ``float (n,)``;
    ``out[s] = sum_i (H_i(k) - H_{i-s}(k-1))^2 / (H_i(k) + H_{i-s}(k-1))``, skipping bins where both are 0.
    Returns ``float64 (n,)``.
    """
    a = np.asarray(h_now, dtype=np.float64)
    b = np.asarray(h_prev, dtype=np.float64)
    if a.shape != b.shape or a.ndim != 1:
        raise ValueError(f"expected two histograms of the same length, got {a.shape} and {b.shape}")
    n = a.size
    idx = (np.arange(n)[None, :] - np.arange(n)[:, None]) % n  # row s: i - s
    bs = b[idx]
    num = (a[None, :] - bs) ** 2
    den = a[None, :] + bs
    terms = np.divide(num, den, out=np.zeros_like(num), where=den != 0)
    return np.asarray(terms.sum(axis=1))


def belief_entropy_bits(belief: np.ndarray) -> float | None:
    """Shannon entropy [bit] of a belief grid (values >= 0, any scale); None if it is all zero."""
    p = np.clip(np.asarray(belief, dtype=np.float64), 0.0, None).ravel()
    total = p.sum()
    if total <= 0:
        return None
    p = p[p > 0] / total
    return float(-(p * np.log2(p)).sum())


def safe_name(name: str) -> str:
    """``name`` reduced to ``[A-Za-z0-9_.-]`` for file names."""
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", name).strip("_") or "estimate"


# ------------------------------------------------------------------------------------------ drawing


def _figure(
    width_in: float,
    height_in: float,
    *,
    left_in: float = 0.75,
    right_in: float = 0.2,
    top_in: float = 0.35,
    bottom_in: float = 0.5,
    hspace: float = 0.3,
    wspace: float = 0.2,
) -> Figure:
    """A figure with fixed margins [in] (no constrained layout: it took about a third of the report's
    figure time, 2026-12-16, bench/bench_report.py); legends outside the axes go into ``right_in``."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI)
    fig.subplots_adjust(
        left=left_in / width_in,
        right=1.0 - right_in / width_in,
        top=1.0 - top_in / height_in,
        bottom=bottom_in / height_in,
        hspace=hspace,
        wspace=wspace,
    )
    return fig


def png_bytes(fig: Figure) -> bytes:
    """The figure as PNG bytes (no software/version metadata, so the bytes depend on the content only)."""
    import matplotlib

    buf = io.BytesIO()
    with matplotlib.rc_context({"svg.hashsalt": "histloc"}):
        fig.savefig(buf, format="png", dpi=DPI, metadata={"Software": None})
    return buf.getvalue()


#: Samples per line beyond which a time series is drawn through :func:`envelope` (about two per pixel
#: column of a 9-inch figure at :data:`DPI`).
MAX_LINE_SAMPLES = 2000


def envelope(
    t: np.ndarray, y: np.ndarray, *, bins: int = MAX_LINE_SAMPLES // 2
) -> tuple[np.ndarray, np.ndarray]:
    """The samples of ``y(t)`` a line plot of ``bins`` pixel columns shows: per bin of ``ceil(n / bins)``
    consecutive samples the first smallest and the first largest value, plus the first and last sample and
    every NaN (a line break), in time order.

    ``t``, ``y`` ``float (n,)``; returns at most ``2 * bins + 2`` finite samples (all of them when
    ``n <= 2 * bins``). A test figure of six 14 001-sample lines took 0.6 s to draw, of 2000 samples
    0.25 s (2026-12-16), and at this resolution the picture is the same: every bin's extremes are kept."""
    t = np.asarray(t, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = t.size
    if n <= 2 * bins or bins < 1:
        return t, y
    width = -(-n // bins)  # samples per bin; the last bin is padded
    finite = np.isfinite(y)
    lo = np.full(bins * width, np.inf)
    hi = np.full(bins * width, -np.inf)
    lo[:n] = np.where(finite, y, np.inf)
    hi[:n] = np.where(finite, y, -np.inf)
    base = np.arange(bins) * width
    keep = ~finite
    keep[np.minimum(base + np.argmin(lo.reshape(bins, width), axis=1), n - 1)] = True
    keep[np.minimum(base + np.argmax(hi.reshape(bins, width), axis=1), n - 1)] = True
    keep[0] = keep[-1] = True
    return t[keep], y[keep]


def _plain_log_axis(ax: Axes) -> None:
    """A log-scale y axis labelled ``0.01``, ``0.1``, ``1``, ... in plain text, without minor ticks.

    matplotlib labels log axes as mathtext (``$10^{-1}$``) by default; parsing it was 0.6 s of the errors
    figure's 0.8 s (cProfile, 2026-12-16), and each minor tick adds two marker artists."""
    from matplotlib.ticker import FuncFormatter, NullLocator

    ax.yaxis.set_minor_locator(NullLocator())
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _pos: f"{v:g}"))


def _legend_right(ax: Axes, **kwargs: Any) -> None:
    """A legend to the right of ``ax``, outside it (the figure reserves ``right_in`` for it)."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, **kwargs)


def method_color(name: str, series_names: Sequence[str]) -> str:
    if name in BASELINE_COLORS:
        return BASELINE_COLORS[name]
    localizers = [n for n in series_names if n not in BASELINE_COLORS]
    return LOCALIZER_COLORS[localizers.index(name) % len(LOCALIZER_COLORS)] if name in localizers else "grey"


_MAP_RGB: dict[int, tuple[GridMap, np.ndarray]] = {}


def _map_rgb(grid: GridMap) -> np.ndarray:
    """The map as an RGB image ``float (H, W, 3)``, computed once per grid (Fig. 5 draws it per panel)."""
    hit = _MAP_RGB.get(id(grid))
    if hit is not None and hit[0] is grid:
        return hit[1]
    rgb = _map_rgb_uncached(grid)
    _MAP_RGB.clear()
    _MAP_RGB[id(grid)] = (grid, rgb)
    return rgb


def _map_rgb_uncached(grid: GridMap) -> np.ndarray:
    occ = grid.occupancy
    rgb = np.full(occ.shape + (3,), 0.85)
    rgb[occ == 0] = 1.0
    rgb[occ == OCCUPIED] = 0.25
    return rgb


def _map_extent(grid: GridMap) -> tuple[float, float, float, float]:
    w_m, h_m = grid.size_m
    return (grid.origin_x_m, grid.origin_x_m + w_m, grid.origin_y_m, grid.origin_y_m + h_m)


def draw_map(ax: Axes, grid: GridMap, *, alpha: float = 1.0) -> None:
    """The occupancy map in frame ``map`` (occupied dark, free white, unknown light grey)."""
    ax.imshow(
        _map_rgb(grid),
        origin="lower",
        extent=_map_extent(grid),
        interpolation="nearest",
        alpha=alpha,
        zorder=0,
    )
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(False)


def _kidnap_lines(ax: Axes, ev: RunEvaluation, *, label: bool = True) -> None:
    for i, t in enumerate(ev.ground_truth.seconds(ev.ground_truth.kidnap_t_ns)):
        ax.axvline(float(t), color="crimson", ls=":", lw=1.2, label="kidnap" if (label and i == 0) else None)


def _map_panel_size(grid: GridMap, *, long_side_in: float) -> tuple[float, float]:
    w_m, h_m = grid.size_m
    if h_m >= w_m:
        return long_side_in * w_m / h_m, long_side_in
    return long_side_in, long_side_in * h_m / w_m


# --------------------------------------------------------------------------------------- the figures


#: How each kind of method is drawn in the time plots: the localizers on top and thick, calibrated
#: odometry (the paper's comparison) dashed below them, the noisy compass baseline thin and faint at
#: the back, so it cannot hide the curves it is compared with.
_STYLE_LOCALIZER: dict[str, Any] = {"lw": 1.4, "ls": "-", "zorder": 5}
_STYLE_BASELINE: dict[str, dict[str, Any]] = {
    "odometry": {"lw": 1.2, "ls": "--", "zorder": 4},
    "compass": {"lw": 0.7, "ls": "-", "alpha": 0.55, "zorder": 2},
}
_LONG_NAMES = {"odometry": "calibrated odometry", "compass": "odometry + compass"}


def _style(name: str, kind: MethodKind) -> dict[str, Any]:
    if kind is MethodKind.baseline:
        return dict(_STYLE_BASELINE.get(name, {"lw": 1.0, "ls": "--", "zorder": 3}))
    return dict(_STYLE_LOCALIZER)


def _draw_order(ev: RunEvaluation) -> list[str]:
    """Method names in drawing order: baselines first (behind), localizers last (on top)."""
    names = list(ev.series)
    return [n for n in names if ev.series[n].kind is MethodKind.baseline] + [
        n for n in names if ev.series[n].kind is not MethodKind.baseline
    ]


def figure_trajectories(ev: RunEvaluation, run: SimulationRecord) -> Figure:
    """Trajectories over the map: truth, each estimate (faint before convergence), the baselines."""
    grid = run.grid
    pw, ph = _map_panel_size(grid, long_side_in=8.0)
    fig = _figure(pw + 3.4, ph + 0.9, left_in=0.6, right_in=2.8, top_in=0.4, bottom_in=0.5)
    ax = fig.add_subplot(1, 1, 1)
    draw_map(ax, grid)
    gt = ev.ground_truth
    names = list(ev.series)
    for s in np.unique(gt.segment):
        m = gt.segment == s
        ax.plot(gt.pose[m, 0], gt.pose[m, 1], color=TRUTH_COLOR, lw=1.6,
                label="ground truth" if s == 0 else None, zorder=3)  # fmt: skip
    for k, (x, y, _yaw) in zip(
        gt.kidnap_t_ns, [gt.at(np.array([t]))[0][0] for t in gt.kidnap_t_ns], strict=True
    ):
        before = gt.pose[np.searchsorted(gt.t_ns, k) - 1]
        ax.annotate("", xy=(x, y), xytext=(before[0], before[1]),
                    arrowprops={"arrowstyle": "->", "color": "crimson", "lw": 1.2, "ls": "--"}, zorder=4)
        ax.plot([x], [y], marker="X", color="crimson", ms=8, ls="none", zorder=5)
    if gt.kidnap_t_ns.size:  # the legend names a kidnap only where the run has one
        ax.plot([], [], marker="X", color="crimson", ls="--", label="kidnap (jump)")
    ax.plot(gt.pose[0, 0], gt.pose[0, 1], marker="o", color=TRUTH_COLOR, mfc="white", ms=8, ls="none",
            label="start", zorder=5)  # fmt: skip
    for name in _draw_order(ev):
        series = ev.series[name]
        color = method_color(name, names)
        if series.kind is MethodKind.baseline:
            ax.plot(series.pose[:, 0], series.pose[:, 1], color=color, lw=1.0, ls="--",
                    label=_LONG_NAMES.get(name, name), zorder=2)  # fmt: skip
            continue
        conv = series.converged_mask if series.converged_mask is not None else np.zeros(series.t_s.size, bool)
        if (~conv).any():
            ax.plot(series.pose[~conv, 0], series.pose[~conv, 1], ls="none", marker=".", ms=3, color=color,
                    alpha=0.35, zorder=2, label=f"{name} (not converged)")  # fmt: skip
        track = np.where(conv[:, None], series.pose[:, :2], np.nan)
        # break the line where convergence is lost or at a kidnap, so no jump is drawn as travel
        breaks = np.flatnonzero(np.diff(series.segment) != 0) + 1
        track = np.insert(track, breaks, np.nan, axis=0)
        ax.plot(track[:, 0], track[:, 1], color=color, lw=1.2, zorder=4, label=f"{name} (converged)")
    ax.set_title(f"Trajectories over the map: {run.scenario_name}, seed {run.seed}")
    _legend_right(ax)
    x0, x1, y0, y1 = _map_extent(grid)
    ax.set_xlim(x0, x1)
    ax.set_ylim(y0, y1)
    return fig


def _converged_part(s: Any) -> np.ndarray:
    """Samples of a method to size the axes by: a localizer's after convergence (its global phase can be
    off by anything), a baseline's up to the first kidnap (started at the true pose, it does not feel the
    jump: after it, its error says nothing)."""
    if s.kind is MethodKind.baseline:
        seg = np.asarray(s.segment)
        return seg == seg[0] if seg.size else np.ones(0, dtype=bool)
    if s.converged_mask is not None and s.converged_mask.any():
        return np.asarray(s.converged_mask, dtype=bool)
    return np.ones(s.t_s.size, dtype=bool)


def _orientation_limit_deg(ev: RunEvaluation) -> float:
    """The orientation-error axis half-range [deg] from the data: the 99.5th percentile of |error| of every
    method over its :func:`_converged_part` (so calibrated odometry's drift stays in view until a
    kidnap), at least 5."""
    top = 5.0
    for s in ev.series.values():
        err = np.abs(np.degrees(s.yaw_error_rad[_converged_part(s)]))
        if err.size:
            top = max(top, float(np.percentile(err, 99.5)))
    return min(180.0, 1.08 * top)


def figure_errors(ev: RunEvaluation) -> Figure:
    """Position and orientation error over time for every method."""
    fig = _figure(9.0, 6.0, right_in=2.4, top_in=0.35, hspace=0.28)
    ax_p, ax_o = fig.subplots(2, 1, sharex=True)
    names = list(ev.series)
    thr = ev.settings.converge_threshold_m
    floor_m = 1e-3
    for name in _draw_order(ev):
        s = ev.series[name]
        color = method_color(name, names)
        style = _style(name, s.kind)
        label = _LONG_NAMES.get(name, name)
        ax_p.plot(*envelope(s.t_s, np.maximum(s.position_error_m, floor_m)), color=color, label=label,
                  **style)  # fmt: skip
        ax_o.plot(*envelope(s.t_s, np.degrees(np.abs(s.yaw_error_rad))), color=color, label=label, **style)
        for t in s.settle_t_s:
            if t is not None and s.kind is MethodKind.localizer:
                ax_p.plot([t], [thr], marker="v", color=color, ms=7, ls="none", zorder=6)
    ax_p.axhline(thr, color="grey", lw=1.0, ls="-.", label=f"convergence threshold {thr:g} m")
    ax_p.axhline(ev.settings.wrong_threshold_m, color="grey", lw=0.8, ls=":",
                 label=f"wrong threshold {ev.settings.wrong_threshold_m:g} m")  # fmt: skip
    _kidnap_lines(ax_p, ev)
    _kidnap_lines(ax_o, ev, label=False)
    ax_p.set_yscale("log")
    _plain_log_axis(ax_p)
    ax_p.set_ylabel("position error [m]")
    ax_p.set_title("Position error over time (▼ convergence / recovery)")
    _legend_right(ax_p)
    ax_o.set_ylabel("orientation error [deg]")
    ax_o.set_xlabel("time since run start [s]")
    ax_o.set_ylim(0.0, _orientation_limit_deg(ev))
    ax_o.set_title("Orientation error |wrap(yaw_est − yaw_gt)| (axis: localizers after convergence, "
                   "baselines up to a kidnap)")
    return fig


def figure_orientation(ev: RunEvaluation) -> Figure:
    """Fig. 6: orientation over time, estimate(s) against calibrated odometry, compass and truth."""
    fig = _figure(9.0, 6.0, right_in=2.0, top_in=0.35, hspace=0.32)
    ax, ax_e = fig.subplots(2, 1, sharex=True, height_ratios=(2.0, 1.0))
    gt = ev.ground_truth
    yaw_truth_deg = np.degrees(np.unwrap(gt.pose[:, 2]))
    ax.plot(*envelope(gt.t_s, yaw_truth_deg), color=TRUTH_COLOR, lw=2.0, label="ground truth", zorder=3)
    names = list(ev.series)
    for name in _draw_order(ev):
        s = ev.series[name]
        color = method_color(name, names)
        style = _style(name, s.kind)
        label = _LONG_NAMES.get(name, name)
        # drawn on the truth's unwrapped branch: truth + wrapped error, so no 360 deg jumps appear
        on_branch = np.interp(s.t_s, gt.t_s, yaw_truth_deg) + np.degrees(s.yaw_error_rad)
        ax.plot(*envelope(s.t_s, on_branch), color=color, label=label, **style)
        ax_e.plot(*envelope(s.t_s, np.degrees(s.yaw_error_rad)), color=color, label=label, **style)
    _kidnap_lines(ax, ev)
    _kidnap_lines(ax_e, ev, label=False)
    ax.set_ylabel("orientation θ [deg] (unwrapped)")
    ax.set_title("Orientation over time (cf. the paper's Fig. 6)")
    _legend_right(ax)
    ax_e.axhline(0.0, color="grey", lw=0.8)
    ax_e.set_ylabel("θ error [deg]")
    ax_e.set_xlabel("time since run start [s]")
    lim = _orientation_limit_deg(ev)
    ax_e.set_ylim(-lim, lim)
    ax_e.set_title("orientation error (axis: localizers after convergence, baselines up to a kidnap)")
    return fig


def not_ok_spans_s(t_s: np.ndarray, level: np.ndarray, end_s: float) -> list[tuple[float, float]]:
    """The time spans [s] in which ``/diagnostics`` reports a level other than OK (0), each update's level
    holding until the next update (the last until ``end_s``). ``t_s`` ``float (n,)``, ``level`` ``(n,)``."""
    t = np.asarray(t_s, dtype=np.float64)
    lv = np.asarray(level)
    if lv.size != t.size or not lv.size:
        return []
    unsure = (lv != 0).astype(np.int8)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], unsure, [0]))))
    t_end = np.append(t[1:], max(end_s, float(t[-1])))
    return [(float(t[i]), float(t_end[j - 1])) for i, j in zip(edges[::2], edges[1::2], strict=True)]


def figure_hypotheses(ev: RunEvaluation, locs: Mapping[str, LocalizationRecord]) -> Figure:
    """Live hypotheses, largest probability and CPU time per update, over time, with the spans in which
    each localizer's ``/diagnostics`` level is not OK (read per update from its file: level WARN while it
    searches globally, ``mode`` not ``tracking``, or its published position σ is large)."""
    fig = _figure(9.0, 6.5, right_in=2.4, top_in=0.35, hspace=0.22)
    ax_h, ax_p, ax_c = fig.subplots(3, 1, sharex=True)
    names = list(ev.series)
    gt = ev.ground_truth
    several = len(locs) > 1
    for k, (name, loc) in enumerate(locs.items()):
        color = method_color(name, names)
        t_s = gt.seconds(loc.pose_t_ns)
        hyp = hypotheses_per_update(loc)
        if hyp.size == t_s.size:
            ax_h.step(t_s, np.maximum(hyp, 1), where="post", color=color, lw=1.0, label=name)
        if np.asarray(loc.diag_max_probability).size == t_s.size:
            ax_p.step(t_s, loc.diag_max_probability, where="post", color=color, lw=1.0, label=name)
        if np.asarray(loc.diag_cpu_ms).size == t_s.size:
            ax_c.plot(*envelope(t_s, np.asarray(loc.diag_cpu_ms, dtype=np.float64)), color=color, lw=0.8,
                      marker=".", ms=2, label=name)  # fmt: skip
        spans = not_ok_spans_s(t_s, np.asarray(loc.diag_level), gt.duration_s)
        label = f"{name}: /diagnostics not OK" if several else "/diagnostics level not OK"
        for j, (t0, t1) in enumerate(spans):
            if several:
                # one strip per localizer along the top of each panel, in its colour
                for axis in (ax_h, ax_p, ax_c):
                    axis.axvspan(t0, t1, ymin=1.0 - 0.05 * (k + 1), ymax=1.0 - 0.05 * k, color=color,
                                 alpha=0.5, lw=0,
                                 label=label if (j == 0 and axis is ax_h) else None)  # fmt: skip
            else:
                for axis in (ax_h, ax_p, ax_c):
                    axis.axvspan(t0, t1, color="orange", alpha=0.15, lw=0,
                                 label=label if (j == 0 and axis is ax_h) else None)  # fmt: skip
    for axis in (ax_h, ax_p, ax_c):
        _kidnap_lines(axis, ev, label=axis is ax_h)
    ax_h.set_yscale("log")
    _plain_log_axis(ax_h)
    ax_h.set_ylabel("live hypotheses")
    ax_h.set_title("Hypotheses over time (from /diagnostics, per update)")
    _legend_right(ax_h)
    ax_p.set_ylabel("max P(h)")
    ax_p.set_ylim(0.0, 1.05)
    ax_c.set_ylabel("CPU per update [ms]")
    ax_c.set_xlabel("time since run start [s]")
    return fig


def _nearest_index(stamps: np.ndarray, t_ns: int) -> int:
    s = np.asarray(stamps, dtype=np.int64)
    i = int(np.searchsorted(s, t_ns))
    if i >= s.size:
        return s.size - 1
    if i > 0 and abs(int(s[i - 1]) - t_ns) <= abs(int(s[i]) - t_ns):
        return i - 1
    return i


def snapshot_time_ns(ev: RunEvaluation, name: str, loc: LocalizationRecord | None = None) -> int:
    """The instant shown by Fig. 1 and 3.

    The local grid snapshot with the most occupied cells (the richest view, as in the paper's figures) among
    those from 2 s after convergence on; the earliest such snapshot on ties. Without snapshots or
    convergence: 2 s after convergence, else the middle of the run.
    """
    s = ev.series[name]
    gt = ev.ground_truth
    t_conv = s.settle_t_s[0] if s.settle_t_s else None
    t = min(t_conv + 2.0, gt.duration_s) if t_conv is not None else 0.5 * gt.duration_s
    t_ns = gt.t0_ns + int(round(t * 1e9))
    if loc is not None and loc.local_grids:
        stamps = np.asarray(loc.local_grid_t_ns, dtype=np.int64)
        after = np.flatnonzero(stamps >= t_ns) if t_conv is not None else np.arange(stamps.size)
        if after.size:
            grids = loc.local_grids
            counts = np.array([int(np.count_nonzero(np.asarray(grids[k]) == OCCUPIED)) for k in after])
            return int(stamps[after[int(np.argmax(counts))]])
    return t_ns


def figure_local_grid(
    ev: RunEvaluation, run: SimulationRecord, name: str, loc: LocalizationRecord
) -> Figure | None:
    """Fig. 1: a local occupancy grid with its x- and y-histograms (counts of O, E, U cells)."""
    from matplotlib.figure import Figure
    from mpl_toolkits.axes_grid1 import make_axes_locatable

    if not loc.local_grids:
        return None
    gt = ev.ground_truth
    i = _nearest_index(loc.local_grid_t_ns, snapshot_time_ns(ev, name, loc))
    grid = np.asarray(loc.local_grids[i])
    res = float(loc.local_grid_resolution_m)
    n_rows, n_cols = grid.shape
    half_w, half_h = 0.5 * n_cols * res, 0.5 * n_rows * res
    h_x, h_y = xy_histograms(grid)
    t_ns = int(loc.local_grid_t_ns[i])
    # axes_grid1 keeps the marginal histograms aligned with an equal-aspect image (constrained layout cannot)
    fig = Figure(figsize=(8.0, 8.0), dpi=DPI)
    fig.subplots_adjust(left=0.1, right=0.97, bottom=0.08, top=0.94)
    ax = fig.add_subplot(1, 1, 1)
    divider = make_axes_locatable(ax)
    ax_x = divider.append_axes("bottom", size="32%", pad=0.45, sharex=ax)
    ax_y = divider.append_axes("right", size="32%", pad=0.3, sharey=ax)
    rgb = np.full(grid.shape + (3,), 0.65)
    rgb[(grid >= 0) & (grid < OCCUPIED)] = 1.0
    rgb[grid == OCCUPIED] = 0.1
    ax.imshow(rgb, origin="lower", extent=(-half_w, half_w, -half_h, half_h), interpolation="nearest")
    true_xy = gt.at(np.array([t_ns]))[0][0, :2] if gt.inside(np.array([t_ns]))[0] else None
    origins = np.asarray(getattr(loc, "local_grid_origin_m", np.zeros((0, 2))), dtype=np.float64)
    if origins.shape == (len(loc.local_grids), 2):
        centre = origins[i] + (half_w, half_h)  # where the localizer placed the grid (frame map)
    else:
        centre = true_xy
    if centre is not None:
        _draw_map_outline(ax, run.grid, centre, half_w, half_h)
    ax.plot([0.0], [0.0], marker="+", color="#377eb8", ms=12, mew=2, ls="none", label="grid centre (MRCP)")
    if true_xy is not None and centre is not None:
        ax.plot(
            [true_xy[0] - centre[0]],
            [true_xy[1] - centre[1]],
            marker="x",
            color="#e41a1c",
            ms=8,
            mew=1.5,
            ls="none",
            label="true position",
        )
    ax.legend(loc="upper right", fontsize=7)
    ax.set_aspect("equal")
    ax.grid(False)
    ax.set_ylabel("y − y_centre [m] (map axes)")
    ax.tick_params(labelbottom=False)
    ax.set_title(
        f"{name}: local occupancy grid, {n_cols} x {n_rows} cells of {res * 100:g} cm, "
        f"t = {float(gt.seconds(np.array([t_ns]))[0]):.1f} s (snapshot {i + 1} of "
        f"{len(loc.local_grids)})",
        fontsize=9,
    )
    edges_x = np.linspace(-half_w, half_w, n_cols + 1)
    edges_y = np.linspace(-half_h, half_h, n_rows + 1)
    for k in range(3):
        ax_x.stairs(
            h_x[k], edges_x, color=OEU_COLORS[k], lw=1.3, label=f"{OEU_LABELS[k]}: {int(h_x[k].sum())}"
        )
        ax_y.stairs(h_y[k], edges_y, orientation="horizontal", color=OEU_COLORS[k], lw=1.3)
    ax_x.set_xlabel(
        "x − x_centre [m] (map axes): x-histograms, one bin per grid column (cf. the paper's Fig. 1)"
    )
    ax_x.set_ylabel("cells per column")
    ax_x.legend(loc="upper left", fontsize=7, ncols=3, bbox_to_anchor=(0.0, 1.22), borderaxespad=0.0)
    ax_x.set_ylim(0, n_rows * 1.05)
    ax_y.set_xlabel("cells per row")
    ax_y.set_title("y-histograms", fontsize=9)
    ax_y.set_xlim(0, n_cols * 1.05)
    ax_y.tick_params(labelleft=False)
    return fig


def _draw_map_outline(ax: Axes, grid: GridMap, pose: np.ndarray, half_w: float, half_h: float) -> None:
    """The map's occupied outline around ``pose`` (x, y in frame map), in coordinates relative to it."""
    res = grid.resolution_m
    c0 = max(0, int(np.floor((pose[0] - half_w - grid.origin_x_m) / res)) - 1)
    c1 = min(grid.width, int(np.ceil((pose[0] + half_w - grid.origin_x_m) / res)) + 1)
    r0 = max(0, int(np.floor((pose[1] - half_h - grid.origin_y_m) / res)) - 1)
    r1 = min(grid.height, int(np.ceil((pose[1] + half_h - grid.origin_y_m) / res)) + 1)
    if c1 - c0 < 2 or r1 - r0 < 2:
        return
    occ = (grid.occupancy[r0:r1, c0:c1] == OCCUPIED).astype(np.float64)
    xs = grid.origin_x_m + (np.arange(c0, c1) + 0.5) * res - pose[0]
    ys = grid.origin_y_m + (np.arange(r0, r1) + 0.5) * res - pose[1]
    if occ.min() == occ.max():
        return
    ax.contour(xs, ys, occ, levels=[0.5], colors="#e41a1c", linewidths=1.0)
    ax.plot([], [], color="#e41a1c", lw=1.0, label="map walls (grid placed in the map)")
    ax.set_xlim(-half_w, half_w)
    ax.set_ylim(-half_h, half_h)


def figure_polar(ev: RunEvaluation, name: str, loc: LocalizationRecord) -> Figure | None:
    """Fig. 3: an OVT polar histogram around the robot, and χ² (eq. 6) against the previous one."""
    hist = np.asarray(loc.polar_histograms, dtype=np.float64)
    if hist.ndim != 2 or hist.shape[0] == 0:
        return None
    gt = ev.ground_truth
    i = _nearest_index(loc.polar_t_ns, snapshot_time_ns(ev, name, loc))
    h = hist[i]
    n = h.size
    sector_deg = 360.0 / n
    theta = np.radians((np.arange(n) + 0.5) * sector_deg)  # sector centres
    fig = _figure(10.0, 5.0, left_in=0.5, right_in=0.25, top_in=0.7, bottom_in=0.9, wspace=0.25)
    gs = fig.add_gridspec(1, 2, width_ratios=(1.0, 1.2))
    ax = cast("PolarAxes", fig.add_subplot(gs[0, 0], projection="polar"))
    if loc.local_grids:
        # the occupied cells of the local grid the OVT was taken from (eq. 3-4: direction and distance)
        g = np.asarray(loc.local_grids[_nearest_index(loc.local_grid_t_ns, int(loc.polar_t_ns[i]))])
        rows, cols = np.nonzero(g == OCCUPIED)
        res = float(loc.local_grid_resolution_m)
        cx = (cols + 0.5 - 0.5 * g.shape[1]) * res
        cy = (rows + 0.5 - 0.5 * g.shape[0]) * res
        ax.plot(
            np.arctan2(cy, cx),
            np.hypot(cx, cy),
            ls="none",
            marker=".",
            ms=2,
            color="#999999",
            label="occupied cells",
        )
    # one polygon of n wedges (sector k spans [k, k+1) * sector_deg, radius d_k); measured: 360 bar
    # patches take 0.55 s to draw, the polygon 0.26 s
    edges = np.radians(np.arange(n + 1) * sector_deg)
    wedge_t = np.column_stack([edges[:-1], edges[:-1], edges[1:], edges[1:]]).ravel()
    wedge_r = np.column_stack([np.zeros(n), h, h, np.zeros(n)]).ravel()
    ax.fill(wedge_t, wedge_r, color="#1f77b4", lw=0, label="H(k)")
    if i > 0:
        prev = hist[i - 1]
        closed = np.append(prev, prev[0])
        ax.plot(np.append(theta, theta[0]), closed, color="#ff7f0e", lw=0.8, alpha=0.8, label="H(k−1)")
    ax.plot([0.0], [0.0], marker="o", color="crimson", ms=5, ls="none", label="MRCP")
    ax.set_theta_zero_location("E")
    ax.set_rlabel_position(112.5)
    ax.set_theta_direction(1)
    t_s = float(gt.seconds(np.array([int(loc.polar_t_ns[i])]))[0])
    ax.set_title(
        f"OVT polar histogram, t = {t_s:.1f} s\n(sector k = {sector_deg:g}°, value d_k^MOD [m], eq. 5)",
        fontsize=9,
    )
    ax.legend(loc="lower left", bbox_to_anchor=(-0.15, -0.15), fontsize=7)
    ax_c = fig.add_subplot(gs[0, 1])
    if i > 0:
        chi2 = chi2_over_shifts(h, hist[i - 1])
        shifts = np.arange(n) * sector_deg
        shifts = np.where(shifts > 180.0, shifts - 360.0, shifts)
        order = np.argsort(shifts)
        ax_c.plot(shifts[order], chi2[order], color="#1f77b4", lw=1.0)
        best = np.flatnonzero(chi2 == chi2.min())
        ax_c.plot(
            shifts[best],
            chi2[best],
            ls="none",
            marker="v",
            color="crimson",
            ms=7,
            label=f"minimum at {', '.join(f'{s:+g}°' for s in shifts[best][:4])}",
        )
        ax_c.legend(loc="upper right")
        dt_s = (int(loc.polar_t_ns[i]) - int(loc.polar_t_ns[i - 1])) * 1e-9
        ax_c.set_title(
            f"χ² (eq. 6) of H(k) against the previous snapshot H(k−1)\n({dt_s:.1f} s earlier), shifted",
            fontsize=10,
        )
    else:
        ax_c.text(0.5, 0.5, "no previous histogram", ha="center", va="center", transform=ax_c.transAxes)
    ax_c.set_xlabel("circular shift of H(k−1) [deg]")
    ax_c.set_ylabel("χ²")
    ax_c.set_xlim(-180.0, 180.0)
    return fig


#: Fig. 5: max P(h) that marks the hypotheses' collapse half-way, and as complete.
HALF_COLLAPSE_P = 0.5
COLLAPSED_P = 0.99
#: Fig. 5: seconds after the collapse of the last panel (the sharpened distribution).
AFTER_COLLAPSE_S = 5.0


def belief_snapshot_times_s(
    belief_t_s: np.ndarray,
    *,
    diag_t_s: np.ndarray | None = None,
    max_probability: np.ndarray | None = None,
    panels: int = BELIEF_PANELS,
) -> list[tuple[float, str]]:
    """The instants Fig. 5 shows, chosen from the data so that they span the collapse of the hypotheses:
    the first belief frame, half-way to the moment the largest hypothesis probability (``/diagnostics``)
    first exceeds :data:`HALF_COLLAPSE_P`, that moment, the first reaching :data:`COLLAPSED_P`, and
    :data:`AFTER_COLLAPSE_S` later. Each with a short label. Without those diagnostics (or if P never
    exceeds 0.5): ``panels`` instants evenly over the run. Returns ``(t_s, label)`` in time order."""
    t = np.asarray(belief_t_s, dtype=np.float64)
    if t.size == 0:
        return []
    picks: list[tuple[float, str]] = [(float(t[0]), "first update")]
    t_half = t_sure = None
    if diag_t_s is not None and max_probability is not None:
        dt = np.asarray(diag_t_s, dtype=np.float64)
        p = np.asarray(max_probability, dtype=np.float64)
        if dt.size == p.size and dt.size:
            above = np.flatnonzero(p > HALF_COLLAPSE_P)
            t_half = float(dt[above[0]]) if above.size else None
            sure = np.flatnonzero(p >= COLLAPSED_P)
            t_sure = float(dt[sure[0]]) if sure.size else None
    if t_half is None:
        rest = np.linspace(float(t[0]), float(t[-1]), max(panels, 2))[1:]
        return picks + [(float(x), "") for x in rest]
    if t_half > float(t[0]):
        picks.append((0.5 * (float(t[0]) + t_half), "searching"))
    picks.append((t_half, f"max P > {HALF_COLLAPSE_P:g}"))
    if t_sure is not None:
        picks.append((t_sure, f"max P ≥ {COLLAPSED_P:g}"))
        picks.append((t_sure + AFTER_COLLAPSE_S, f"{AFTER_COLLAPSE_S:g} s later"))
    return picks


def belief_snapshot_indices(belief_t_s: np.ndarray, times_s: Sequence[float]) -> list[int]:
    """For each instant of ``times_s``, the first belief frame at or after it (the last frame for an
    instant after the run); repeated frames dropped, in time order."""
    t = np.asarray(belief_t_s, dtype=np.float64)
    if t.size == 0:
        return []
    idx = np.minimum(np.searchsorted(t, np.asarray(times_s, dtype=np.float64) - 1e-9), t.size - 1)
    return [int(i) for i in np.unique(idx)]


def figure_belief(
    ev: RunEvaluation, run: SimulationRecord, name: str, loc: LocalizationRecord
) -> Figure | None:
    """Fig. 5: the probability distribution over the map sharpening over time, and its entropy.

    Each panel draws the frame's non-zero cells (P in percent, log colour scale 1..100 %, so a spread
    belief of a few percent per cell is as readable as the collapsed one) as squares, most probable on
    top, and the true position as an open red ring around them (it never covers the best cell)."""
    from matplotlib.colors import LogNorm

    if not loc.belief:
        return None
    gt = ev.ground_truth
    b_t_s = gt.seconds(loc.belief_t_ns)
    diag_t_s = gt.seconds(loc.pose_t_ns)
    maxp = np.asarray(loc.diag_max_probability, dtype=np.float64)
    chosen = belief_snapshot_times_s(b_t_s, diag_t_s=diag_t_s, max_probability=maxp)
    labels: dict[int, str] = {}
    for t_pick, label in chosen:
        for i in belief_snapshot_indices(b_t_s, [t_pick]):
            labels.setdefault(i, label)
    picks = sorted(labels)
    w_m, h_m = run.grid.size_m
    tall = h_m >= w_m
    n_cols = len(picks) if tall else min(3, len(picks))
    n_rows = 1 if tall else int(np.ceil(len(picks) / n_cols))
    panel_w = 1.9 if tall else 3.2
    panel_h = min(panel_w * h_m / w_m, 6.0)
    width = max(panel_w * n_cols + 0.5 * (n_cols - 1) + 2.0, 8.0)
    height = panel_h * n_rows + 3.2
    fig = _figure(width, height, left_in=0.7, right_in=0.3, top_in=0.75, bottom_in=0.5, wspace=0.12,
                  hspace=0.35)  # fmt: skip
    gs = fig.add_gridspec(n_rows + 1, n_cols, height_ratios=[panel_h] * n_rows + [1.5])
    norm = LogNorm(vmin=1.0, vmax=100.0)
    res = float(loc.belief_resolution_m)
    ox, oy = loc.belief_origin
    # marker side in points: one belief cell, at least 3 pt so single cells stay visible
    cell_pt = max(3.0, res / max(w_m, 1e-9) * panel_w * 72.0)
    scatter = None
    first_ax = None
    for k, idx in enumerate(picks):
        ax = fig.add_subplot(gs[k // n_cols, k % n_cols], sharex=first_ax, sharey=first_ax)
        first_ax = first_ax or ax
        draw_map(ax, run.grid, alpha=0.45)
        frame = np.asarray(loc.belief[idx], dtype=np.float64)
        rows, cols = np.nonzero(frame > 0)
        vals = frame[rows, cols]
        order = np.argsort(vals, kind="stable")  # most probable drawn last, on top
        rows, cols, vals = rows[order], cols[order], vals[order]
        scatter = ax.scatter(ox + (cols + 0.5) * res, oy + (rows + 0.5) * res, c=vals, s=cell_pt**2,
                             marker="s", cmap="viridis", norm=norm, linewidths=0, zorder=2)  # fmt: skip
        t_ns = int(loc.belief_t_ns[idx])
        if gt.inside(np.array([t_ns]))[0]:
            p = gt.at(np.array([t_ns]))[0][0]
            ax.plot([p[0]], [p[1]], marker="o", mfc="none", mec="red", ms=11, mew=1.6, ls="none", zorder=4,
                    label="true position")  # fmt: skip
        best = f", best cell {vals[-1]:.0f} %" if vals.size else ""
        tag = labels[idx]
        ax.set_title(f"t = {b_t_s[idx]:.1f} s" + (f"\n{tag}{best}" if tag else best), fontsize=8)
        if k % n_cols:
            ax.set_ylabel("")
            ax.tick_params(labelleft=False)
        if k == 0 and ax.get_legend_handles_labels()[0]:  # no true position at this time: no legend
            ax.legend(loc="lower left", fontsize=7)
    if scatter is not None:
        panel_axes = list(fig.axes)
        bar = fig.colorbar(scatter, ax=panel_axes, location="right", shrink=0.7, pad=0.02, fraction=0.04,
                           label="P per cell [%] (log scale)")  # fmt: skip
        _plain_log_axis(bar.ax)
    ax_e = fig.add_subplot(gs[n_rows, :])
    ent = [belief_entropy_bits(b) for b in loc.belief]
    ent_arr = np.array([np.nan if e is None else e for e in ent])
    ax_e.plot(b_t_s, ent_arr, color="#1f77b4", lw=1.2, label="entropy of the belief")
    for idx in picks:
        ax_e.axvline(float(b_t_s[idx]), color="grey", lw=0.8, ls=":")
    _kidnap_lines(ax_e, ev)
    last_s = float(b_t_s[picks[-1]]) if picks else 0.0
    if not gt.kidnap_t_ns.size and last_s > 0.0:  # the collapse, not minutes of a flat line after it
        ax_e.set_xlim(0.0, min(float(b_t_s[-1]), max(2.0 * last_s, last_s + 20.0)))
    ax_e.set_xlabel("time since run start [s] (dotted: the panels' instants)")
    ax_e.set_ylabel("entropy [bit]")
    ax_e.legend(loc="upper right")
    fig.suptitle(f"{name}: probability distribution over the map as the hypotheses collapse "
                 "(cf. the paper's Fig. 5)", fontsize=10)  # fmt: skip
    return fig


# ---------------------------------------------------------------------------------------- rendering


#: Worker processes that draw figures in parallel (forked, so they share the loaded records): the figures
#: are independent, and on 2 cores two workers cut the report's figure time (bench/bench_report.py).
#: ``HISTLOC_FIGURE_WORKERS=1`` draws them in this process.
FIGURE_WORKERS_ENV = "HISTLOC_FIGURE_WORKERS"


@dataclass(frozen=True)
class _Job:
    name: str
    title: str
    caption: str
    make: Callable[[], Figure | None]


_JOBS: list[_Job] = []  # what forked workers draw (set just before the fork, cleared after)


def _draw_job(index: int) -> bytes | None:
    """Draw and encode job ``index`` of :data:`_JOBS` (in a worker or in this process)."""
    import matplotlib

    with matplotlib.rc_context(_RC):
        fig = _JOBS[index].make()
        return None if fig is None else png_bytes(fig)


def figure_workers(n_jobs: int) -> int:
    """How many processes draw the figures: ``HISTLOC_FIGURE_WORKERS``, else the usable cores (at most 2:
    more buys nothing for seven figures) unless the 1-minute load average already fills them (measured
    at a load of 3.5 on 2 cores: 2 workers 4.15 s, 1 process 3.81 s for the paper run's report), and 1
    where forking is not available or not allowed (a daemonic worker of ``histloc regress``, or a
    platform without ``fork``)."""
    import multiprocessing
    import os

    env = os.environ.get(FIGURE_WORKERS_ENV, "").strip()
    if env:
        try:
            wanted = max(1, int(env))
        except ValueError:
            wanted = 1
    else:
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
        wanted = min(2, cores)
        try:
            busy = os.getloadavg()[0] >= cores  # every core taken already: a second worker only adds work
        except OSError:
            busy = False
        if busy:
            wanted = 1
    if "fork" not in multiprocessing.get_all_start_methods() or multiprocessing.current_process().daemon:
        return 1
    return max(1, min(wanted, n_jobs))


def _worker_init() -> None:
    """In a figure worker: the default SIGTERM action and no SIGINT (the parent handles Ctrl-C), not the
    handlers the CLI installed in the parent (they would print tracebacks when the pool is stopped)."""
    import signal

    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.signal(signal.SIGINT, signal.SIG_IGN)


def _draw_all(jobs: list[_Job]) -> list[bytes | None]:
    """PNG bytes of every job, in order: in forked workers when :func:`figure_workers` says so."""
    import multiprocessing

    global _JOBS
    _JOBS = jobs
    try:
        workers = figure_workers(len(jobs))
        if workers <= 1:
            return [_draw_job(i) for i in range(len(jobs))]
        pool = multiprocessing.get_context("fork").Pool(workers, initializer=_worker_init)
        try:
            pngs = list(pool.imap(_draw_job, range(len(jobs)), chunksize=1))
            pool.close()  # the workers end on their own: no SIGTERM from terminate()
            return pngs
        except BaseException:
            pool.terminate()
            raise
        finally:
            pool.join()
    finally:
        _JOBS = []


def render_figures(
    ev: RunEvaluation, run: SimulationRecord, locs: Mapping[str, LocalizationRecord], figures_dir: Path
) -> list[FigureFile]:
    """Make every figure, save it to ``figures_dir/NAME.png`` and return them in report order.

    The figures are drawn in up to two forked processes (:func:`figure_workers`); the bytes are the same
    as when drawn one after the other in this process."""
    import matplotlib  # imported before any fork, so the workers inherit it

    del matplotlib
    thr = ev.settings.converge_threshold_m
    kidnaps = ", kidnaps as red arrows." if ev.ground_truth.kidnap_t_ns.size else "."
    jobs = [
        _Job("trajectories.png", "Trajectories over the map",
             "Ground truth (black), each estimate (dots before convergence, line after), calibrated odometry "
             "and odometry + compass (dashed)" + kidnaps,
             partial(figure_trajectories, ev, run)),
        _Job("errors.png", "Errors over time",
             f"Position error (log scale) and orientation error of every method against ground truth "
             f"interpolated at its stamps; ▼ marks convergence / recovery (error below {thr:g} m to the end "
             f"of the segment). The localizers are drawn on top, the noisy compass baseline faint behind; "
             f"the orientation axis is sized by every method after its convergence.",
             partial(figure_errors, ev)),
        _Job("fig6_orientation.png", "Fig. 6: orientation over time",
             "Orientation of the estimate(s), calibrated odometry, odometry + compass and ground truth "
             "(the paper's Fig. 6), and the orientation error (axis sized by every method after its "
             "convergence, so calibrated odometry's drift stays in view).",
             partial(figure_orientation, ev)),
    ]
    if locs:
        jobs.append(_Job(
            "hypotheses.png", "Hypotheses over time",
            "Live hypotheses per update (log scale), the largest hypothesis probability and the CPU time "
            "per update, from /diagnostics; shaded: the spans in which the localizer's /diagnostics level is "
            "not OK (it searches globally, or its published position σ is large).",
            partial(figure_hypotheses, ev, locs)))  # fmt: skip
    for name, loc in locs.items():
        tag = safe_name(name)
        jobs += [
            _Job(f"fig1_local_grid_{tag}.png", f"Fig. 1: local grid and x/y-histograms ({name})",
                 "A local occupancy grid (black occupied, white empty, grey unknown) in map axes around the "
                 "robot, with the map's walls where the grid was placed in red, and its x- and y-histograms: "
                 "counts of occupied, empty and unknown cells per column and row (the paper's Fig. 1).",
                 partial(figure_local_grid, ev, run, name, loc)),
            _Job(f"fig3_polar_{tag}.png", f"Fig. 3: OVT polar histogram ({name})",
                 "The obstacle vector transform of the local grid: per 1° sector the nearest occupied cell's "
                 "distance after the mean threshold (eq. 3-5, §3.2; the paper's Fig. 3), and χ² (eq. 6) "
                 "between it and the previous polar histogram over all circular shifts.",
                 partial(figure_polar, ev, name, loc)),
            _Job(f"fig5_belief_{tag}.png", f"Fig. 5: probability distribution sharpening ({name})",
                 "The localizer's probability over the map at instants chosen from its /diagnostics: the "
                 "first update, while searching, when the largest hypothesis probability first exceeds 0.5, "
                 "when it first reaches 0.99, and 5 s later (colour: P per cell, log scale; red ring: true "
                 "position), and the entropy of the distribution over time (the paper's Fig. 5).",
                 partial(figure_belief, ev, run, name, loc)),
        ]
    out: list[FigureFile] = []
    for job, png in zip(jobs, _draw_all(jobs), strict=True):
        if png is None:
            continue
        atomic_write_bytes(figures_dir / job.name, png)
        out.append(FigureFile(name=job.name, title=job.title, caption=job.caption, png=png))
    return out
