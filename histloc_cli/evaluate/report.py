"""``histloc report``: read a run and its estimate files, check they belong together, write the report.

The run may be any ROS 2 MCAP with a ground-truth topic (:mod:`histloc_cli.evaluate.truth`); a histloc
simulation log is read as before. Each estimate file is named after the method that made it (its histloc
metadata ``method``: ``histloc`` when absent, ``mcl`` for the Monte Carlo baseline); only estimate files
sharing a method are named after their file stems. With ``--relations FILE`` every method also gets the
relations metric of Kümmerle et al. (:mod:`histloc_cli.evaluate.relations`).

The report directory ``DIR`` holds ``metrics.json`` (DESIGN.md "Report" keys, see
:mod:`histloc_cli.evaluate.metrics` for every definition), a self-contained ``report.html`` (figures
embedded as data URIs), ``report.md`` (figures linked), ``figures/*.png`` and ``tum/*.tum`` (the
trajectories as TUM files, so ``evo`` can be run on the same pairs: ``evo_ape tum tum/NAME.gt.tum
tum/NAME.tum`` reproduces ``position_rmse_m``).

Nothing is half-written: every input is read and checked, and every metric computed, before anything is
written; the directory is then built in a temporary sibling folder and renamed into place (an existing
report at ``DIR`` is replaced only once the new one is complete; a directory that is not a histloc report
is never touched).

Determinism: ``metrics.json`` has sorted keys, floats rounded to 12 significant digits and ``null`` for
undefined values; ``report.md`` and ``report.html`` contain no wall-clock time and no absolute paths
(inputs are named by file name), so the same inputs give the same bytes.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

import numpy as np

from histloc_cli import __version__
from histloc_cli.errors import InputError, LogFormatError
from histloc_cli.evaluate.metrics import (
    CONVERGE_THRESHOLD_M,
    LOCK_ENTER_M,
    LOCK_HOLD_DISTANCE_M,
    LOCK_HOLD_M,
    METRIC_DEFINITIONS,
    RELATION_DEFINITIONS,
    RPE_DELTA_M,
    WRONG_THRESHOLD_M,
    EvaluationSettings,
    MethodKind,
    RunEvaluation,
    evaluate,
    scenario_sha256,
)
from histloc_cli.evaluate.relations import Relations, parse_relations
from histloc_cli.evaluate.truth import RunLog, RunTopics, load_run, sorted_unique
from histloc_cli.evaluate.tum import format_tum
from histloc_cli.log.records import LocalizationRecord, SimulationRecord
from histloc_cli.maps import atomic_write_bytes

#: Name of an estimate whose file does not say which method made it (histloc metadata ``method``).
SINGLE_ESTIMATE_NAME = "histloc"
#: Topics an estimate file without histloc metadata may carry its estimates on, in order of preference.
FOREIGN_ESTIMATE_TOPICS = ("/localization/pose", "/amcl_pose", "/pose")
BASELINE_NAMES = ("odometry", "compass")
#: Entries a histloc report directory may contain; only such a directory is ever replaced.
REPORT_ENTRIES = frozenset({"metrics.json", "report.html", "report.md", "figures", "tum"})
#: Significant digits of floats in metrics.json: 12 keeps the rounding below 5e-10 for any value under
#: 1000 (so evo's APE on the exported pair agrees to 1e-9; 10 digits measured 2.7e-10 at 4.6 m but would
#: reach 5e-9 above 10 m), while the last-bit noise of float64 (~1e-16 relative) stays 4 digits below.
JSON_SIGNIFICANT_DIGITS = 12


class RunMismatchError(InputError):
    """An estimate file was made from another run (scenario or seed) than the one given."""


@dataclass(frozen=True)
class ReportResult:
    """What :func:`write_report` made."""

    out_dir: Path
    metrics: dict[str, Any]  # the metrics.json content
    summary: str  # the summary table, ready to print on a terminal
    files: tuple[str, ...]  # paths written, relative to out_dir, sorted


# --------------------------------------------------------------------------------------------- inputs


#: what the report's "Why ... was WARN" table shows (metrics.json ``warn_by_reason``)
WARN_REASONS_TEXT = (
    "Each update at level WARN is counted under the first level rule that held (docs/localizer.md, "
    "\"Why the level is WARN\"; the diagnostic key warn_reason): the time in all, the time while the "
    "estimate was within the convergence threshold (a right estimate held back) and the time while it was "
    "more than the wrong threshold off (a wrong one caught)."
)


def warn_rows(method: Mapping[str, Any]) -> list[tuple[str, Mapping[str, float]]]:
    """A method's ``warn_by_reason`` as (rule, times) rows, longest WARN first (none if not recorded)."""
    rows = method.get("warn_by_reason") or {}
    return sorted(rows.items(), key=lambda kv: (-kv[1]["warn_s"], kv[0]))


def _read_simulation(path: Path) -> RunLog | SimulationRecord:
    """The run log with the default topics (tests swap this for a lookup of records)."""
    return load_run(path)


def _read_run(path: Path, topics: RunTopics) -> RunLog | SimulationRecord:
    return _read_simulation(path) if topics.is_default else load_run(path, topics=topics)


def _read_localization(path: Path) -> LocalizationRecord:
    from histloc_cli.log.errors import WrongLogKindError
    from histloc_cli.log.reader import load_localization

    try:
        return load_localization(path)
    except WrongLogKindError as exc:
        if "no histloc metadata" not in str(exc):
            raise
        foreign = read_foreign_estimates(path)
        if foreign is None:
            raise
        return foreign


def read_foreign_estimates(path: Path) -> LocalizationRecord | None:
    """Estimates of a log without histloc metadata: the first of :data:`FOREIGN_ESTIMATE_TOPICS` it has, as
    ``PoseWithCovarianceStamped``, ``PoseStamped`` or ``Odometry`` (header stamps; frame ``map`` assumed).

    The method is named after the file stem (the file does not say what made it). No diagnostics,
    hypotheses or grids: those metrics and figures are left out. None if there is no such topic.
    """
    from histloc_cli.log import topics as T
    from histloc_cli.log.reader import LogReader

    usable = (T.POSE_WITH_COVARIANCE_STAMPED, T.POSE_STAMPED, T.ODOMETRY)
    with LogReader(path) as r:
        have = r.topics()
        topic = next((t for t in FOREIGN_ESTIMATE_TOPICS if have.get(t) in usable), None)
        if topic is None:
            return None
        cols = r.read_columns(topic)
    stamp = np.asarray(cols["stamp_ns"], dtype=np.int64)
    t = stamp if stamp.size and bool(np.any(stamp != 0)) else np.asarray(cols["t_ns"], dtype=np.int64)
    n = t.size
    cov6 = cols.get("covariance")
    cov = np.zeros((n, 3, 3))
    if cov6 is not None and np.asarray(cov6).shape == (n, 6, 6):
        c6 = np.asarray(cov6, dtype=np.float64)
        keep = [0, 1, 5]
        cov = c6[:, keep][:, :, keep]
    packed = np.column_stack([cols["x"], cols["y"], cols["yaw"], cov.reshape(n, 9)]).astype(np.float64)
    t, packed = sorted_unique(t, packed.reshape(n, 12))
    from histloc_cli.maps import GridMap

    return LocalizationRecord(
        source_log="",
        source_metadata={},
        config_yaml="",
        grid=GridMap(np.full((1, 1), -1, dtype=np.int8), 1.0, 0.0, 0.0, name="none"),
        pose_t_ns=t,
        pose=np.ascontiguousarray(packed[:, :3]),
        pose_cov=np.ascontiguousarray(packed[:, 3:]).reshape(-1, 3, 3),
        hyp_offsets=np.zeros(t.size + 1, dtype=np.int64),
        hyp_pose=np.zeros((0, 3)),
        hyp_prob=np.zeros(0),
        diag_n_hypotheses=np.zeros(0, dtype=np.int32),
        diag_max_probability=np.zeros(0),
        diag_cpu_ms=np.zeros(0),
        diag_level=np.zeros(0, dtype=np.uint8),
        diag_mode=[],
        belief_t_ns=np.zeros(0, dtype=np.int64),
        belief=[],
        belief_resolution_m=0.0,
        belief_origin=(0.0, 0.0),
        baseline_odom_t_ns=np.zeros(0, dtype=np.int64),
        baseline_odom_pose=np.zeros((0, 3)),
        baseline_compass_pose=np.zeros((0, 3)),
        local_grid_t_ns=np.zeros(0, dtype=np.int64),
        local_grids=[],
        local_grid_resolution_m=0.0,
        polar_t_ns=np.zeros(0, dtype=np.int64),
        polar_histograms=np.zeros((0, 360), dtype=np.float32),
        metadata={"method": path.stem, "estimate_topic": topic},
    )


def _load(path: Path, what: str, reader: Any) -> Any:
    from histloc_cli.errors import HistlocError

    if not path.is_file():
        raise InputError(f"{what} not found", file=path)
    try:
        return reader(path)
    except HistlocError:
        raise
    except Exception as exc:  # a reader bug or a foreign file: one line for the user, chained for --debug
        detail = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise LogFormatError(f"cannot read this file as a {what} ({detail})", file=path) from exc


def method_of(loc: LocalizationRecord) -> str:
    """The method that made an estimate file: its histloc metadata ``method``, else ``histloc``."""
    name = str(loc.metadata.get("method", "")).strip()
    return name or SINGLE_ESTIMATE_NAME


def estimate_names(loc_paths: Sequence[str | Path], methods: Sequence[str] | None = None) -> list[str]:
    """Names of the estimate files in the report: each file's method (``methods``, one per file; all
    ``histloc`` when not given), except that files sharing a method are named after their file stems."""
    paths = [Path(p) for p in loc_paths]
    meths = list(methods) if methods is not None else [SINGLE_ESTIMATE_NAME] * len(paths)
    if len(meths) != len(paths):
        raise ValueError("one method name per estimate file expected")
    names = [m if meths.count(m) == 1 else p.stem for m, p in zip(meths, paths, strict=True)]
    for i, (name, p) in enumerate(zip(names, paths, strict=True)):
        if name in BASELINE_NAMES:
            raise InputError(
                f"an estimate may not be named {name!r} (a built-in baseline has that "
                "name); rename the file",
                file=p,
            )
        if name in names[:i]:
            raise InputError(
                f"two estimate files are named {name!r} (the report names estimates of the same "
                "method after their file stems); rename one of them",
                file=p,
            )
    return names


def _source_identity(loc: LocalizationRecord) -> tuple[str | None, str | None]:
    """(scenario_sha256, seed) of the run a localization record says it was made from."""
    sha = loc.source_metadata.get("scenario_sha256") or loc.metadata.get("source_scenario_sha256")
    seed = loc.source_metadata.get("seed") or loc.metadata.get("source_seed")
    return (sha or None), (None if seed is None else str(seed).strip())


#: Keys of a run's histloc metadata that are not compared with an estimate file's copy of it.
_UNCOMPARED_SOURCE_KEYS = frozenset({"histloc_version"})
#: Keys an estimate file may carry the SHA-256 of its source log's bytes under.
SOURCE_SHA256_KEYS = ("source_sha256", "source_log_sha256")


def check_inputs(run: RunLog, run_path: Path, loc: LocalizationRecord, loc_path: Path) -> None:
    """Raise an input error unless ``loc`` can be evaluated against ``run``.

    Which run an estimate file was made from is checked with what both files say: for a histloc
    simulation, the scenario SHA-256 and seed; for another histloc log (an imported one), its histloc
    metadata as copied into the estimate file; else the SHA-256 of the run file's bytes if the estimate
    file records it, else the source file name. A file that says nothing (a foreign estimate log) is
    evaluated unchecked.
    """
    if np.asarray(loc.pose_t_ns).size == 0:
        raise LogFormatError(
            "has no localization estimates; expected messages on /localization/pose "
            "(a log written by histloc localize)",
            file=loc_path,
            field="/localization/pose",
        )
    _check_same_run(run, run_path, loc, loc_path)
    t = np.asarray(loc.pose_t_ns, dtype=np.int64)
    gt_t = np.asarray(run.record.gt_t_ns, dtype=np.int64)
    if not bool(np.any((t >= gt_t[0]) & (t <= gt_t[-1]))):
        raise InputError(
            f"no estimate lies within the ground truth of {run_path.name} in time; expected "
            "estimates stamped during the run",
            file=loc_path,
            field="/localization/pose",
        )


def _check_same_run(run: RunLog, run_path: Path, loc: LocalizationRecord, loc_path: Path) -> None:
    sha, seed = _source_identity(loc)
    if run.is_simulation and sha is not None and seed is not None:
        _check_simulation_identity(run.record, run_path, sha, seed, loc_path)
        return
    if run.histloc_metadata and loc.source_metadata:
        for key in sorted(set(run.histloc_metadata) & set(loc.source_metadata) - _UNCOMPARED_SOURCE_KEYS):
            if run.histloc_metadata[key] != loc.source_metadata[key]:
                raise RunMismatchError(
                    f"this estimate file was made from another log ({key} = "
                    f"{_short(loc.source_metadata[key])!r}) than {run_path.name} ({key} = "
                    f"{_short(run.histloc_metadata[key])!r}); give the log it was localized from",
                    file=loc_path,
                    field=f"metadata.source_metadata.{key}",
                )
        return
    claimed = next((loc.metadata[k] for k in SOURCE_SHA256_KEYS if loc.metadata.get(k)), None)
    if claimed is None:
        claimed = next(
            (loc.source_metadata[k] for k in SOURCE_SHA256_KEYS if loc.source_metadata.get(k)), None
        )
    if claimed is not None:
        actual = run.file_sha256()
        if actual is not None and actual != claimed.strip().lower():
            raise RunMismatchError(
                f"this estimate file was made from a log with sha256 {claimed[:12]}, but {run_path.name} "
                f"has sha256 {actual[:12]}; give the log it was localized from",
                file=loc_path,
                field="metadata.source_sha256",
            )
        return
    source = Path(loc.source_log).name if loc.source_log else ""
    if source and source != run_path.name:
        raise RunMismatchError(
            f"this estimate file was localized from {source!r}, not {run_path.name!r}; give the log it "
            "was localized from",
            file=loc_path,
            field="metadata.source_log",
        )


def _short(value: str, n: int = 40) -> str:
    return value if len(value) <= n else value[: n - 3] + "..."


def _check_simulation_identity(
    run: SimulationRecord, run_path: Path, sha: str, seed: str, loc_path: Path
) -> None:
    run_sha = scenario_sha256(run)
    if sha != run_sha or seed != str(run.seed):
        what = "seed" if sha == run_sha else "scenario"
        raise RunMismatchError(
            f"this estimate file was made from another run (scenario sha256 {sha[:12]}, seed {seed}) than "
            f"{run_path.name} (scenario {run.scenario_name!r}, sha256 {run_sha[:12]}, seed {run.seed}); "
            "give the run it was localized from",
            file=loc_path,
            field=f"metadata.source_{'seed' if what == 'seed' else 'scenario_sha256'}",
        )


def check_run(run: RunLog, run_path: Path) -> None:
    """Raise unless the run has usable ground truth (odometry is optional: without it, no baselines)."""
    topic = run.topics.truth
    rec = run.record
    t = np.asarray(rec.gt_t_ns)
    if t.size == 0:
        raise LogFormatError(
            f"the run is empty: no ground-truth poses; expected messages on {topic}",
            file=run_path,
            field=topic,
        )
    if t.size > 1 and not bool(np.all(np.diff(t) > 0)):
        raise LogFormatError("ground-truth stamps are not strictly increasing", file=run_path, field=topic)
    if not bool(np.all(np.isfinite(np.asarray(rec.gt_pose, dtype=np.float64)))):
        raise LogFormatError("ground-truth poses must be finite", file=run_path, field=topic)


def check_out_dir(out_dir: Path) -> None:
    """Raise unless ``out_dir`` is free, an empty directory, or a histloc report that may be replaced."""
    if not out_dir.exists():
        return
    if not out_dir.is_dir():
        raise InputError(
            "exists and is not a directory; expected a new or report directory for -o", file=out_dir
        )
    entries = {e.name for e in out_dir.iterdir()}
    if entries and not (entries <= REPORT_ENTRIES and "metrics.json" in entries):
        raise InputError(
            "exists and is not a histloc report directory, so it is not replaced; choose a new "
            "or empty directory for -o",
            file=out_dir,
        )


# --------------------------------------------------------------------------------------- serializing


def _clean(value: Any) -> Any:
    """JSON-ready copy: numpy scalars to Python, NaN/inf to None, floats to 12 significant digits."""
    if isinstance(value, Mapping):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, int | np.integer):
        return int(value)
    if isinstance(value, float | np.floating):
        x = float(value)
        if not math.isfinite(x):
            return None
        x = float(f"{x:.{JSON_SIGNIFICANT_DIGITS}g}")
        return 0.0 if x == 0.0 else x
    return value


def metrics_json_bytes(metrics: Mapping[str, Any]) -> bytes:
    """``metrics.json`` bytes: sorted keys, two-space indent, rounded floats, ``null`` for undefined."""
    text = json.dumps(_clean(metrics), sort_keys=True, indent=2, allow_nan=False, ensure_ascii=True)
    return (text + "\n").encode("ascii")


def fmt(value: Any) -> str:
    """A metric value for tables: ``-`` for undefined, yes/no for booleans, 4 significant digits."""
    if value is None:
        return "-"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if not math.isfinite(value):
            return "-"
        if abs(value) >= 1000.0:
            return f"{value:.0f}"
        return f"{value:.4g}"
    return str(value)


def summary_columns(metrics: Mapping[str, Any]) -> list[tuple[str, str, str]]:
    """(metric key, short header, unit) of the summary table; recovery columns only with kidnaps."""
    cols = [
        ("samples", "samples", ""),
        ("position_rmse_m", "pos RMSE", "m"),
        ("position_rmse_converged_m", "conv RMSE", "m"),
        ("orientation_rmse_deg", "ori RMSE", "deg"),
        ("orientation_rmse_converged_deg", "conv ori", "deg"),
        ("converged", "conv", ""),
        ("convergence_time_s", "t_conv", "s"),
        ("convergence_distance_m", "d_conv", "m"),
    ]
    if metrics["run"]["kidnaps"]:
        cols += [
            ("recovered", "recov", ""),
            ("recovery_time_s", "t_recov", "s"),
            ("recovery_distance_m", "d_recov", "m"),
        ]
    cols += [
        ("held_lock_distance_m", "d_lock", "m"),
        ("position_rmse_after_lock_m", "lock RMSE", "m"),
        ("fraction_over_1m_after_lock", ">1m lock", ""),
    ]
    if "relations" in metrics:
        cols += [
            ("relations_trans_error_m.mean", "rel trans", "m"),
            ("relations_rot_error_deg.mean", "rel rot", "deg"),
        ]
    cols += [("confidently_wrong_s", "conf wrong", "s"), ("cpu_ms_per_update", "CPU/update", "ms")]
    return cols


def metric_value(method: Mapping[str, Any], key: str) -> Any:
    """``method[key]``, where ``a.b`` reads ``method[a][b]`` (the relations statistics); None if absent."""
    head, _, tail = key.partition(".")
    value = method.get(head)
    if tail:
        return value.get(tail) if isinstance(value, Mapping) else None
    return value


def fmt_relation(stats: Any) -> str:
    """A relations statistic as ``mean ± std (n)``; ``-`` when undefined."""
    if not isinstance(stats, Mapping) or stats.get("mean") is None:
        return "-"
    return f"{fmt(stats['mean'])} ± {fmt(stats['std'])} (n = {stats['n']})"


def run_title(run: Mapping[str, Any]) -> str:
    """``scenario, seed N`` (or just the name when the log has no seed)."""
    return f"{run['scenario']}, seed {run['seed']}" if run.get("seed") is not None else str(run["scenario"])


def method_order(metrics: Mapping[str, Any]) -> list[str]:
    """Estimates first (in their order in ``metrics``), then ``odometry`` and ``compass``."""
    methods = metrics["methods"]
    estimates = [n for n, m in methods.items() if m.get("kind") != MethodKind.baseline.value]
    return estimates + [n for n in BASELINE_NAMES if n in methods]


def summary_table(metrics: Mapping[str, Any], *, order: Sequence[str] | None = None) -> str:
    """The summary as an aligned text table (one row per method, in ``order``), for the terminal.

    Two header lines (name, unit); ``conv RMSE`` / ``conv ori`` are the RMSEs after convergence.
    """
    cols = summary_columns(metrics)
    header = ["method", *[h for _k, h, _u in cols]]
    units = ["", *[f"[{u}]" if u else "" for _k, _h, u in cols]]
    names = list(order) if order is not None else method_order(metrics)
    rows = [[name, *[fmt(metric_value(metrics["methods"][name], k)) for k, _h, _u in cols]] for name in names]
    widths = [max(len(r[i]) for r in [header, units, *rows]) for i in range(len(header))]

    def line(cells: list[str]) -> str:
        text = "  ".join(
            c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths, strict=True))
        )
        return text.rstrip()

    run = metrics["run"]
    seed = f" (seed {run['seed']})" if run.get("seed") is not None else ""
    title = (
        f"{run['scenario']}{seed}: {fmt(run['duration_s'])} s, {fmt(run['distance_m'])} m "
        f"travelled, {len(run['kidnaps'])} kidnap(s)"
    )
    rule = "-" * len(line(header))
    return "\n".join([title, line(header), line(units), rule, *[line(r) for r in rows]]) + "\n"


# --------------------------------------------------------------------------------------------- report


def _definitions_text(settings: EvaluationSettings) -> list[str]:
    thr = settings.converge_threshold_m
    return [
        "Each estimate is compared with the ground truth interpolated at the estimate's own stamp (linear in "
        "x, y and yaw, never across a kidnap). There is no SE(2) alignment: the global localizer must find "
        "the absolute pose, and the baselines are logged in frame map by the localizer, so any offset counts "
        "as error. Statistics are over estimates (one sample each), like evo's APE.",
        f"Convergence: the first estimate after which the position error stays below {thr:g} m "
        "(--converge-threshold-m) for every later estimate until the end of the run or the next kidnap; "
        "recovery is the same after each kidnap, timed from the kidnap. Distances are ground-truth distance "
        "travelled, kidnap jumps not counted.",
        f"Confidently wrong: time with position error above {settings.wrong_threshold_m:g} m while the "
        "localizer's diagnostics report OK (tracking); each estimate holds until the next one.",
        f"Relative errors compare the motion between estimates about {settings.rpe_delta_m:g} m of travel "
        "apart with the true motion, divided by the distance travelled.",
        f"Held lock: the first estimate whose position error is below {LOCK_ENTER_M:g} m and after which "
        f"every estimate over the next {LOCK_HOLD_DISTANCE_M:g} m of ground-truth travel stays below "
        f"{LOCK_HOLD_M:g} m (the run must go on that far); the after-lock metrics use every estimate from "
        "the lock on, the fraction over 1 m weighted by time.",
        "Relations (with --relations): Kümmerle et al. (2009): for each relation pair (t1, t2) inside the "
        "method's time span, the motion inv(P(t1)) P(t2) of the interpolated trajectory against the "
        "file's (dx, dy, yaw); mean ± std of the translational and rotational errors and of their squares.",
    ]


def _inputs_block(
    run_file: str, loc_files: Mapping[str, str], locs: Mapping[str, LocalizationRecord]
) -> dict[str, Any]:
    return {
        "run": run_file,
        "estimates": {name: {"file": loc_files[name], "source_log": locs[name].source_log} for name in locs},
    }


def _source_text(runm: Mapping[str, Any], *, code: str) -> str:
    """``, a ROS 2 log; truth from /topic`` for runs histloc did not simulate; empty for simulations."""
    src = runm.get("source")
    if not src:
        return ""
    return f", a {src['kind']}; ground truth from {code}{src['truth_topic']}{code}"


def _fmt_squared(stats: Any) -> str:
    if not isinstance(stats, Mapping) or stats.get("squared_mean") is None:
        return "-"
    return f"{fmt(stats['squared_mean'])} ± {fmt(stats['squared_std'])}"


def render_markdown(
    ev: RunEvaluation,
    *,
    inputs: Mapping[str, Any],
    figures: Sequence[Any],
    run: SimulationRecord,
    locs: Mapping[str, LocalizationRecord],
) -> str:
    m = ev.metrics
    runm = m["run"]
    methods = m["methods"]
    names = list(ev.series)
    out: list[str] = [f"# histloc report: {run_title(runm)}", ""]
    sha = runm.get("scenario_sha256")
    out += [
        f"- run: `{inputs['run']}`, scenario `{runm['scenario']}`"
        + (f" (sha256 `{sha[:16]}`)" if sha else "")
        + (f", seed {runm['seed']}" if runm.get("seed") is not None else "")
        + _source_text(runm, code="`"),
        f"- duration {fmt(runm['duration_s'])} s, {fmt(runm['distance_m'])} m travelled, "
        f"{runm['ground_truth_samples']} ground-truth poses, {len(runm['kidnaps'])} kidnap(s)",
    ]
    for name, info in inputs["estimates"].items():
        out.append(f"- estimate `{name}`: `{info['file']}` (localized from `{info['source_log']}`)")
    if "compass" in methods and "source" not in runm:
        out.append(
            "- baselines `odometry` (calibrated odometry) and `compass` (odometry + compass heading), "
            "rebuilt from the run's `/odom` and `/compass/heading` and started at the true start pose"
        )
    else:
        out.append(f"- baselines: {m['baselines']}")
    if "relations" in m:
        r = m["relations"]
        out.append(
            f"- relations: `{r['file']}`, {r['relations']} pairs ({r['stamps_repaired']} stamps repaired, "
            f"{r['stamps_unmatched']} matched no scan stamp)"
        )
    s = m["settings"]
    out.append(
        f"- settings: converge_threshold_m = {s['converge_threshold_m']:g}, wrong_threshold_m = "
        f"{s['wrong_threshold_m']:g}, rpe_delta_m = {s['rpe_delta_m']:g}; histloc {__version__}"
    )
    out += ["", "## Summary", ""]
    cols = summary_columns(m)
    out.append("| method | " + " | ".join(f"{h} [{u}]" if u else h for _k, h, u in cols) + " |")
    out.append("|---|" + "---:|" * len(cols))
    for name in names:
        out.append(
            f"| {name} | " + " | ".join(fmt(metric_value(methods[name], k)) for k, _h, _u in cols) + " |"
        )
    out += ["", "## All metrics", ""]
    out.append("| metric | unit | " + " | ".join(names) + " |")
    out.append("|---|---|" + "---:|" * len(names))
    for key, unit, _text in METRIC_DEFINITIONS:
        if key not in methods[names[0]]:
            continue
        out.append(f"| `{key}` | {unit} | " + " | ".join(fmt(methods[n].get(key)) for n in names) + " |")
    for name in names:
        rows = warn_rows(methods[name])
        if not rows:
            continue
        out += ["", f"## Why {name}'s level was WARN", "", WARN_REASONS_TEXT, ""]
        out.append("| rule | WARN [s] | while right [s] | while wrong [s] |")
        out.append("|---|---:|---:|---:|")
        for rule, v in rows:
            out.append(f"| `{rule}` | {fmt(v['warn_s'])} | {fmt(v['right_s'])} | {fmt(v['wrong_s'])} |")
    if "relations" in m:
        out += ["", "## Relations (Kümmerle et al. 2009)", ""]
        out.append("| metric | unit | " + " | ".join(names) + " |")
        out.append("|---|---|" + "---:|" * len(names))
        for key, unit, _text in RELATION_DEFINITIONS:
            out.append(
                f"| `{key}` | {unit} | " + " | ".join(fmt_relation(methods[n].get(key)) for n in names) + " |"
            )
            out.append(
                f"| `{key}` squared | {unit}^2 | "
                + " | ".join(_fmt_squared(methods[n].get(key)) for n in names)
                + " |"
            )
    if runm["kidnaps"]:
        out += ["", "## Kidnaps", ""]
        out.append(
            "| # | time [s] | to (x [m], y [m], yaw [deg]) | "
            + " | ".join(f"{n} recovery [s] / [m]" for n in names)
            + " |"
        )
        out.append("|---:|---:|---|" + "---:|" * len(names))
        for i, k in enumerate(runm["kidnaps"]):
            to = k["to"]
            cells = []
            for n in names:
                kk = methods[n]["kidnaps"][i]
                cells.append(
                    f"{fmt(kk['recovery_time_s'])} / {fmt(kk['recovery_distance_m'])}"
                    if kk["recovered"]
                    else "not recovered"
                )
            out.append(
                f"| {i + 1} | {fmt(k['t_s'])} | ({to[0]:.2f}, {to[1]:.2f}, {math.degrees(to[2]):.1f}) | "
                + " | ".join(cells)
                + " |"
            )
    out += ["", "## Figures", ""]
    for f in figures:
        out += [f"### {f.title}", "", f"![{f.title}](figures/{f.name})", "", f.caption, ""]
    out += ["## How the metrics are defined", ""]
    out += [p + "\n" for p in _definitions_text(ev.settings)]
    for key, unit, text in METRIC_DEFINITIONS + (RELATION_DEFINITIONS if "relations" in m else ()):
        out.append(f"- `{key}` [{unit}]: {text}")
    out += [
        "",
        "## Same runs in evo",
        "",
        "The trajectories are in `tum/` (TUM format, frame map). For each method `NAME.tum` holds the "
        "evaluated estimates and `NAME.gt.tum` the ground truth interpolated at the same stamps, so",
        "",
        "```",
        "evo_ape tum tum/NAME.gt.tum tum/NAME.tum",
        "```",
        "",
        "reports `position_rmse_m` as its RMSE. `ground_truth.tum` is the full ground truth.",
        "",
    ]
    out += ["## Configurations", ""]
    for name, loc in locs.items():
        out += [f"Localizer configuration of `{name}`:", "", "```yaml", loc.config_yaml.rstrip(), "```", ""]
    if run.scenario_yaml:
        out += ["Scenario:", "", "```yaml", run.scenario_yaml.rstrip(), "```", ""]
    return "\n".join(out)


_CSS = """
body{font-family:system-ui,-apple-system,"Segoe UI",Roboto,sans-serif;margin:2em auto;max-width:1150px;
padding:0 1em;color:#222;line-height:1.4}
h1{font-size:1.6em;margin-bottom:.2em}h2{margin-top:1.6em;border-bottom:1px solid #ddd;padding-bottom:.2em}
table{border-collapse:collapse;margin:.6em 0;font-size:.9em}
th,td{border:1px solid #ccc;padding:.25em .6em}th{background:#f3f3f3}td.n{text-align:right;
font-variant-numeric:tabular-nums}tr:nth-child(even) td{background:#fafafa}
figure{margin:1.2em 0}figure img{max-width:100%;border:1px solid #eee}figcaption{font-size:.9em;color:#444}
code,pre{background:#f5f5f5;border-radius:3px}pre{padding:.6em;overflow-x:auto;font-size:.85em}
ul.meta{padding-left:1.2em}.muted{color:#666}
""".strip()


def _td(value: Any) -> str:
    numeric = value is None or (isinstance(value, int | float) and not isinstance(value, bool))
    return (
        f'<td class="n">{html.escape(fmt(value))}</td>' if numeric else f"<td>{html.escape(fmt(value))}</td>"
    )


def render_html(
    ev: RunEvaluation,
    *,
    inputs: Mapping[str, Any],
    figures: Sequence[Any],
    run: SimulationRecord,
    locs: Mapping[str, LocalizationRecord],
) -> str:
    m = ev.metrics
    runm = m["run"]
    methods = m["methods"]
    names = list(ev.series)
    e = html.escape
    title = f"histloc report: {run_title(runm)}"
    h: list[str] = [
        "<!DOCTYPE html>",
        '<html lang="en"><head><meta charset="utf-8">',
        f"<title>{e(title)}</title>",
        f"<style>{_CSS}</style></head><body>",
        f"<h1>{e(title)}</h1>",
    ]
    s = m["settings"]
    items = [
        f"run <code>{e(inputs['run'])}</code>, scenario <code>{e(runm['scenario'])}</code>"
        + (f" (sha256 <code>{e(runm['scenario_sha256'][:16])}</code>)" if runm.get("scenario_sha256") else "")
        + (f", seed {runm['seed']}" if runm.get("seed") is not None else "")
        + e(_source_text(runm, code="")),
        f"duration {fmt(runm['duration_s'])} s, {fmt(runm['distance_m'])} m travelled, "
        f"{runm['ground_truth_samples']} ground-truth poses, {len(runm['kidnaps'])} kidnap(s)",
    ]
    for name, info in inputs["estimates"].items():
        items.append(
            f"estimate <b>{e(name)}</b>: <code>{e(info['file'])}</code> (localized from "
            f"<code>{e(info['source_log'])}</code>)"
        )
    if "compass" in methods and "source" not in runm:
        items.append(
            "baselines <b>odometry</b> (calibrated odometry) and <b>compass</b> (odometry + compass "
            "heading), rebuilt from the run's <code>/odom</code> and <code>/compass/heading</code> and "
            "started at the true start pose"
        )
    else:
        items.append(f"baselines: {e(m['baselines'])}")
    if "relations" in m:
        r = m["relations"]
        items.append(
            f"relations <code>{e(r['file'])}</code>: {r['relations']} pairs ({r['stamps_repaired']} stamps "
            f"repaired, {r['stamps_unmatched']} matched no scan stamp)"
        )
    items.append(
        f"settings: converge_threshold_m = {s['converge_threshold_m']:g}, wrong_threshold_m = "
        f"{s['wrong_threshold_m']:g}, rpe_delta_m = {s['rpe_delta_m']:g}; histloc {e(__version__)}"
    )
    h.append('<ul class="meta">' + "".join(f"<li>{i}</li>" for i in items) + "</ul>")
    cols = summary_columns(m)
    h.append(
        "<h2>Summary</h2><table><tr><th>method</th>"
        + "".join(f"<th>{e(c)}" + (f"<br>[{e(u)}]" if u else "") + "</th>" for _k, c, u in cols)
        + "</tr>"
    )
    for name in names:
        h.append(
            f"<tr><td><b>{e(name)}</b></td>"
            + "".join(_td(metric_value(methods[name], k)) for k, _c, _u in cols)
            + "</tr>"
        )
    h.append(
        '<p class="muted">conv RMSE, conv ori: RMSE after convergence; conv: converged; t_/d_: time and '
        "distance travelled to convergence or recovery; conf wrong: time confidently wrong.</p>"
    )
    h.append("</table>")
    h.append(
        "<h2>All metrics</h2><table><tr><th>metric</th><th>unit</th>"
        + "".join(f"<th>{e(n)}</th>" for n in names)
        + "<th>definition</th></tr>"
    )
    for key, unit, text in METRIC_DEFINITIONS:
        if key not in methods[names[0]]:
            continue
        h.append(
            f"<tr><td><code>{e(key)}</code></td><td>{e(unit)}</td>"
            + "".join(_td(methods[n].get(key)) for n in names)
            + f'<td class="muted">{e(text)}</td></tr>'
        )
    h.append("</table>")
    for name in names:
        rows = warn_rows(methods[name])
        if not rows:
            continue
        h.append(
            f"<h2>Why {e(name)}'s level was WARN</h2><p class=\"muted\">{e(WARN_REASONS_TEXT)}</p>"
            "<table><tr><th>rule</th><th>WARN [s]</th><th>while right [s]</th><th>while wrong [s]</th></tr>"
        )
        for rule, v in rows:
            h.append(
                f"<tr><td><code>{e(rule)}</code></td>{_td(v['warn_s'])}{_td(v['right_s'])}"
                f"{_td(v['wrong_s'])}</tr>"
            )
        h.append("</table>")
    if "relations" in m:
        h.append(
            "<h2>Relations (Kümmerle et al. 2009)</h2><table><tr><th>metric</th><th>unit</th>"
            + "".join(f"<th>{e(n)}</th>" for n in names)
            + "<th>definition</th></tr>"
        )
        for key, unit, text in RELATION_DEFINITIONS:
            h.append(
                f"<tr><td><code>{e(key)}</code></td><td>{e(unit)}</td>"
                + "".join(f'<td class="n">{e(fmt_relation(methods[n].get(key)))}</td>' for n in names)
                + f'<td class="muted">{e(text)}</td></tr>'
            )
            h.append(
                f"<tr><td><code>{e(key)}</code> squared</td><td>{e(unit)}^2</td>"
                + "".join(f'<td class="n">{e(_fmt_squared(methods[n].get(key)))}</td>' for n in names)
                + '<td class="muted">mean ± std of the squared errors</td></tr>'
            )
        h.append("</table>")
    if runm["kidnaps"]:
        h.append(
            "<h2>Kidnaps</h2><table><tr><th>#</th><th>time [s]</th><th>to (x, y, yaw)</th>"
            + "".join(f"<th>{e(n)} recovery</th>" for n in names)
            + "</tr>"
        )
        for i, k in enumerate(runm["kidnaps"]):
            to = k["to"]
            cells = []
            for n in names:
                kk = methods[n]["kidnaps"][i]
                cells.append(
                    f"<td>{fmt(kk['recovery_time_s'])} s / {fmt(kk['recovery_distance_m'])} m</td>"
                    if kk["recovered"]
                    else "<td>not recovered</td>"
                )
            h.append(
                f'<tr><td class="n">{i + 1}</td>{_td(k["t_s"])}<td>({to[0]:.2f} m, {to[1]:.2f} m, '
                f"{math.degrees(to[2]):.1f}°)</td>" + "".join(cells) + "</tr>"
            )
        h.append("</table>")
    h.append("<h2>Figures</h2>")
    for f in figures:
        data = base64.b64encode(f.png).decode("ascii")
        h.append(
            f'<figure id="{e(f.name)}"><h3>{e(f.title)}</h3><img alt="{e(f.title)}" '
            f'src="data:image/png;base64,{data}"><figcaption>{e(f.caption)}</figcaption></figure>'
        )
    h.append("<h2>How the metrics are defined</h2>")
    h += [f"<p>{e(p)}</p>" for p in _definitions_text(ev.settings)]
    h.append(
        "<ul>"
        + "".join(
            f"<li><code>{e(k)}</code> [{e(u)}]: {e(t)}</li>"
            for k, u, t in METRIC_DEFINITIONS + (RELATION_DEFINITIONS if "relations" in m else ())
        )
        + "</ul>"
    )
    h.append(
        "<h2>Same runs in evo</h2><p>The trajectories are in <code>tum/</code> (TUM format, frame map). "
        "For each method <code>NAME.tum</code> holds the evaluated estimates and <code>NAME.gt.tum</code> "
        "the ground truth interpolated at the same stamps, so <code>evo_ape tum tum/NAME.gt.tum "
        "tum/NAME.tum</code> reports <code>position_rmse_m</code> as its RMSE.</p>"
    )
    h.append("<h2>Configurations</h2>")
    for name, loc in locs.items():
        h.append(
            f"<details><summary>localizer configuration of {e(name)}</summary><pre>"
            f"{e(loc.config_yaml)}</pre></details>"
        )
    if run.scenario_yaml:
        h.append(f"<details><summary>scenario</summary><pre>{e(run.scenario_yaml)}</pre></details>")
    h.append("</body></html>")
    return "\n".join(h) + "\n"


def _tum_files(ev: RunEvaluation) -> dict[str, bytes]:
    from histloc_cli.evaluate.figures import safe_name

    gt = ev.ground_truth
    files = {"ground_truth.tum": format_tum(gt.t_ns, gt.pose, comment="histloc ground truth, frame map")}
    for name, s in ev.series.items():
        tag = safe_name(name)
        files[f"{tag}.tum"] = format_tum(s.t_ns, s.pose, comment=f"histloc method {name}, frame map")
        files[f"{tag}.gt.tum"] = format_tum(
            s.t_ns, s.gt_pose, comment=f"ground truth interpolated at the stamps of {name}"
        )
    return {k: v.encode("utf-8") for k, v in files.items()}


def _figure_run(run: RunLog, locs: Mapping[str, LocalizationRecord]) -> SimulationRecord:
    """The record the figures draw: the run's own map, else the first estimate file's map (the map it was
    localized against), else the blank grid the loader made."""
    if run.has_map:
        return run.record
    for loc in locs.values():
        if loc.grid.occupancy.size > 1:
            return replace(run.record, grid=loc.grid)
    return run.record


def build_report(
    run: SimulationRecord | RunLog,
    locs: Mapping[str, LocalizationRecord],
    out_dir: str | Path,
    *,
    run_file: str = "run.mcap",
    loc_files: Mapping[str, str] | None = None,
    settings: EvaluationSettings | None = None,
    relations: Relations | None = None,
) -> ReportResult:
    """Evaluate already-loaded records and write the report directory (atomically, see module docstring).

    ``locs`` maps method names to records; ``run_file`` and ``loc_files`` are the names the report shows;
    ``relations`` adds the relations metric.
    """
    from histloc_cli.evaluate.figures import render_figures, safe_name

    out = Path(out_dir)
    check_out_dir(out)
    run_log = run if isinstance(run, RunLog) else RunLog.from_simulation(run, file_name=run_file)
    try:
        ev = evaluate(run_log, locs, settings=settings, relations=relations)
    except ValueError as exc:
        raise InputError(f"cannot evaluate: {exc}") from exc
    figure_run = _figure_run(run_log, locs)
    files_shown = dict(loc_files) if loc_files is not None else {n: n for n in locs}
    inputs = _inputs_block(run_file, files_shown, locs)
    ev.metrics["inputs"] = inputs
    ev.metrics["histloc_version"] = __version__
    tags = [safe_name(name) for name in ev.series]
    if len(set(tags)) < len(tags):
        raise InputError(
            f"the estimate names {', '.join(map(repr, ev.series))} give clashing figure file names "
            "once reduced to letters, digits, '.', '_' and '-'; rename the files"
        )
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".tmp", dir=out.parent))
    try:
        (tmp / "figures").mkdir()
        (tmp / "tum").mkdir()
        figures = render_figures(ev, figure_run, locs, tmp / "figures")
        for name, data in _tum_files(ev).items():
            atomic_write_bytes(tmp / "tum" / name, data)
        atomic_write_bytes(tmp / "metrics.json", metrics_json_bytes(ev.metrics))
        # the documents show the metrics as metrics.json has them (rounded), so all three agree
        shown = RunEvaluation(
            metrics=json.loads(metrics_json_bytes(ev.metrics)),
            ground_truth=ev.ground_truth,
            series=ev.series,
            settings=ev.settings,
            run=ev.run,
        )
        atomic_write_bytes(
            tmp / "report.md",
            render_markdown(shown, inputs=inputs, figures=figures, run=figure_run, locs=locs).encode("utf-8"),
        )
        atomic_write_bytes(
            tmp / "report.html",
            render_html(shown, inputs=inputs, figures=figures, run=figure_run, locs=locs).encode("utf-8"),
        )
        written = tuple(sorted(str(p.relative_to(tmp)) for p in tmp.rglob("*") if p.is_file()))
        os.chmod(tmp, _dir_mode())  # mkdtemp makes 0700; a report folder is as mkdir would make it
        _move_into_place(tmp, out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    return ReportResult(
        out_dir=out,
        metrics=shown.metrics,
        summary=summary_table(shown.metrics, order=list(ev.series)),
        files=written,
    )


def _dir_mode() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return 0o777 & ~mask


def _move_into_place(tmp: Path, out: Path) -> None:
    """Rename the finished ``tmp`` to ``out``, replacing an old report there only after the new one exists."""
    if not out.exists():
        os.replace(tmp, out)
        return
    check_out_dir(out)
    old = Path(tempfile.mkdtemp(prefix=f".{out.name}.", suffix=".old", dir=out.parent))
    old.rmdir()
    os.replace(out, old)
    try:
        os.replace(tmp, out)
    except BaseException:
        os.replace(old, out)
        raise
    shutil.rmtree(old, ignore_errors=True)


def write_report(
    run_path: str | Path,
    loc_paths: Sequence[str | Path],
    out_dir: str | Path,
    *,
    converge_threshold_m: float = CONVERGE_THRESHOLD_M,
    wrong_threshold_m: float = WRONG_THRESHOLD_M,
    rpe_delta_m: float = RPE_DELTA_M,
    truth_topic: str | None = None,
    odom_topic: str | None = None,
    compass_topic: str | None = None,
    relations_path: str | Path | None = None,
) -> ReportResult:
    """Read ``run_path`` (any ROS 2 MCAP with ground truth) and ``loc_paths`` (estimate logs), check, write
    ``out_dir``.

    ``truth_topic`` / ``odom_topic`` / ``compass_topic`` override ``/ground_truth/pose``, ``/odom`` and
    ``/compass/heading``; ``relations_path`` adds the relations metric. Raises a
    :class:`~histloc_cli.errors.HistlocError` (exit code 2) for a missing or unreadable file, a run without
    ground truth, missing topics, a bad relations file, or an estimate file made from another run;
    ``out_dir`` is then left as it was.
    """
    if not loc_paths:
        raise InputError("no estimate file given; expected at least one LOC.mcap written by histloc localize")
    for option, value in (
        ("--converge-threshold-m", converge_threshold_m),
        ("--wrong-threshold-m", wrong_threshold_m),
        ("--rpe-delta-m", rpe_delta_m),
    ):
        if not (math.isfinite(value) and value > 0):
            raise InputError(f"must be a finite number of metres > 0, got {value!r}", field=option)
    for option, topic in (("--truth-topic", truth_topic), ("--odom-topic", odom_topic),
                          ("--compass-topic", compass_topic)):
        if topic is not None and not topic.strip():
            raise InputError("must be a topic name, got an empty string", field=option)
    settings = EvaluationSettings(
        converge_threshold_m=converge_threshold_m,
        wrong_threshold_m=wrong_threshold_m,
        rpe_delta_m=rpe_delta_m,
    )
    defaults = RunTopics()
    topics = RunTopics(
        truth=truth_topic or defaults.truth,
        odom=odom_topic or defaults.odom,
        compass=compass_topic or defaults.compass,
    )
    rp = Path(run_path)
    lps = [Path(p) for p in loc_paths]
    check_out_dir(Path(out_dir))
    relations = parse_relations(relations_path) if relations_path is not None else None
    loaded = _load(rp, "run log", lambda p: _read_run(p, topics))
    run = loaded if isinstance(loaded, RunLog) else RunLog.from_simulation(loaded, file_name=rp.name, path=rp)
    check_run(run, rp)
    records = [_load(lp, "localization log", _read_localization) for lp in lps]
    names = estimate_names(lps, [method_of(loc) for loc in records])
    locs: dict[str, LocalizationRecord] = {}
    for name, lp, loc in zip(names, lps, records, strict=True):
        check_inputs(run, rp, loc, lp)
        locs[name] = loc
    return build_report(
        run,
        locs,
        out_dir,
        run_file=rp.name,
        loc_files={n: p.name for n, p in zip(names, lps, strict=True)},
        settings=settings,
        relations=relations,
    )
