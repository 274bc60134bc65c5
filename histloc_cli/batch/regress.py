"""``histloc regress``: every scenario x every seed, aggregated, checked against its expectations.

Entry points (the CLI command ``histloc_cli/cli/regress.py`` is a thin layer over these)::

    regress(scenarios=(), *, seeds=3, workers=None, scheduler=None, junit_path=None, out_dir="out/regress",
            suite_dir="scenarios", localizer_config=None, methods=None, mcl_config=None,
            cache_dir=".histloc-cache",
            baselines_dir="data/baselines", baseline_tolerance=None, fail_on_baseline=True,
            case_timeout_s=None, progress=None, case_fn=None) -> RegressResult

    update_baselines(scenarios=(), *, <the same options but baselines_dir is where they are written>)
        -> RegressResult                      # also sets .baselines_written

``RegressResult.exit_code`` is 0 when every expectation holds, every case ran and no metric got worse
than its baseline; 1 when an expectation failed, a case crashed or timed out, or a baseline comparison
flagged a regression (``fail_on_baseline``); 2 when a scenario could not be loaded (bad YAML, unknown
metric in ``expect:``, missing map), which is reported and does not stop the other scenarios.
``RegressResult.summary_table`` is the text table to print; ``.summary`` the ``summary.json`` document.
``progress(outcome, done, total)`` is called once per case as it finishes (cached ones first), for a
progress bar. ``case_fn`` replaces the real case (:func:`~histloc_cli.batch.case.run_case`), for tests.

What happens
------------
1. *Plan* (up front, before anything runs): the named scenarios, or with none named every
   ``suite_dir/*.yaml`` that has an ``expect:`` block, are loaded and their expectations validated
   (:mod:`~histloc_cli.batch.expectations`). A bad scenario becomes an ``invalid`` result with its error
   line; scenario names must be unique in a batch (they name the JUnit suites and baseline files).
2. *Seeds*: ``seeds=N`` runs seeds ``s0, s0 + 1, ..., s0 + N - 1`` with ``s0`` the scenario's own
   ``seed`` (so ``seeds=1`` runs exactly what ``histloc simulate`` runs); a sequence gives the seeds
   explicitly.
   *Methods*: each case runs every localization method of the scenario's ``methods:`` (``histloc``,
   ``mcl``), or of ``methods`` when given; each method's metrics are keyed by its name (``histloc.*``,
   ``mcl.*``), and ``expect:`` may compare them (``histloc.success_rate >= mcl.success_rate: true``).
   ``localizer_config`` is the histogram method's YAML, ``mcl_config`` the MCL one.
3. *Cache*: a case whose key (scenario text, map bytes, seed, localizer config, histloc version and
   source hash; :mod:`~histloc_cli.batch.cache`) is stored under ``cache_dir`` is not run again.
   ``cache_dir=None`` disables the cache.
4. *Execute* the rest: ``scheduler`` (``tcp://HOST:PORT``) on a Dask cluster, else ``workers`` local
   processes (default: the usable cores; ``0`` runs in this process), see
   :mod:`~histloc_cli.batch.executors`. A case that raises, crashes its worker or times out is a failed
   case with its error; the batch goes on.
5. *Aggregate* per scenario (mean, std, median, Student-t and Wilson 95 % intervals, success rate),
   *check* the expectations, *compare* with the baseline in ``baselines_dir`` when there is one, on the
   seeds both runs share (:mod:`~histloc_cli.batch.baselines`).
6. *Write* ``out_dir/summary.json``, ``out_dir/summary.md``, ``out_dir/execution.json`` (executor, times,
   cache hits) and the JUnit XML (``junit_path``, default ``out_dir/junit.xml``), each atomically, only
   once every case has finished. Ctrl-C stops the
   workers and re-raises ``KeyboardInterrupt`` without writing any of them; finished cases stay in the
   cache (each entry complete), so the next run resumes where this one stopped.

The metrics are the same whichever executor computed them: ``summary.json`` and the JUnit file differ only
in timing (the metrics ``histloc.cpu_ms_per_update*`` and case times); a re-run served from the cache
writes them byte for byte again.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import yaml

import histloc_cli
from histloc_cli.batch.baselines import (
    DEFAULT_BASELINES_DIR,
    Baseline,
    BaselineCheck,
    BaselineTolerance,
    baseline_document,
    compare_to_baseline,
    load_baseline,
    write_baseline,
)
from histloc_cli.batch.cache import (
    DEFAULT_CACHE_DIR,
    CaseKeyInputs,
    ResultCache,
    map_content_sha256,
    package_source_sha256,
    sha256_text,
)
from histloc_cli.batch.case import (
    CaseFunction,
    CaseOutcome,
    CaseSpec,
    CaseStatus,
    function_ref,
    json_clean,
    parse_localizer_config_text,
    parse_mcl_config_text,
    recorded_inputs_sha256,
    run_case,
)
from histloc_cli.batch.executors import DaskExecutor, Executor, LocalExecutor, SerialExecutor, default_workers
from histloc_cli.batch.expectations import (
    Expectation,
    ExpectationOutcome,
    aggregate_metrics,
    check_expectations,
    flatten_case_metrics,
    parse_expectations,
    scenario_has_kidnaps,
)
from histloc_cli.batch.junit import JUnitCase, JUnitSuite, write_junit
from histloc_cli.errors import HistlocError, InputError
from histloc_cli.maps import atomic_write_bytes
from histloc_cli.scenario import LoadedScenario, load_scenario

SUMMARY_FORMAT = 1
#: Seeds per scenario when ``--seeds`` is not given: the fewest that give a mean, a standard deviation
#: and a t interval with more than one degree of freedom. Measured: the shipped suite (6 scenarios) x 3
#: seeds took 24.5 s on 2 workers of a shared 2-core machine, cold cache; ``make regress`` passes 10.
DEFAULT_SEEDS = 3
DEFAULT_OUT_DIR = Path("out/regress")
DEFAULT_SUITE_DIR = Path("scenarios")

ProgressCallback = Callable[[CaseOutcome, int, int], None]


# ------------------------------------------------------------------------------------------ results


@dataclass(frozen=True)
class ScenarioResult:
    """Everything regress found out about one scenario."""

    name: str
    path: str
    seeds: tuple[int, ...]
    scenario_sha256: str = ""
    error: str | None = None  # the scenario could not be loaded (nothing ran)
    cases: tuple[CaseOutcome, ...] = ()  # one per seed, in seed order
    per_seed: tuple[dict[str, float | bool | None] | None, ...] = ()  # flat metrics; None = failed case
    aggregates: dict[str, float | None] = field(default_factory=dict)
    expectations: tuple[ExpectationOutcome, ...] = ()
    baseline_file: str | None = None
    baseline_note: str | None = None
    baseline_checks: tuple[BaselineCheck, ...] = ()
    baseline_error: str | None = None  # the stored baseline could not be read
    methods: tuple[str, ...] = ("histloc",)  # the localization methods each case ran

    @property
    def invalid(self) -> bool:
        return self.error is not None

    @property
    def failed_cases(self) -> tuple[CaseOutcome, ...]:
        return tuple(c for c in self.cases if not c.ok)

    @property
    def failed_expectations(self) -> tuple[ExpectationOutcome, ...]:
        return tuple(e for e in self.expectations if not e.passed)

    @property
    def baseline_regressions(self) -> tuple[BaselineCheck, ...]:
        """Metrics worse than the baseline on common seeds (fail the run with ``fail_on_baseline``)."""
        return tuple(b for b in self.baseline_checks if b.worse and b.enforced)

    @property
    def baseline_warnings(self) -> tuple[BaselineCheck, ...]:
        """Metrics worse than a baseline that shares no seed with this run (never fail the run)."""
        return tuple(b for b in self.baseline_checks if b.worse and not b.enforced)

    def passed(self, *, fail_on_baseline: bool = True) -> bool:
        return (
            not self.invalid
            and not self.failed_cases
            and not self.failed_expectations
            and not (fail_on_baseline and (self.baseline_regressions or self.baseline_error))
        )


@dataclass(frozen=True)
class RegressResult:
    """What :func:`regress` returns to the CLI."""

    exit_code: int
    summary_table: str
    scenarios: tuple[ScenarioResult, ...]
    summary: dict[str, Any]  # the summary.json document
    execution: dict[str, Any]  # the execution.json document (executor, times, cache hits)
    summary_json: Path | None
    summary_md: Path | None
    junit_xml: Path | None
    n_cases: int
    n_cached: int
    wall_s: float
    baselines_written: tuple[Path, ...] = ()

    @property
    def passed(self) -> bool:
        return self.exit_code == 0


# ---------------------------------------------------------------------------------------- planning


@dataclass(frozen=True)
class _Plan:
    name: str
    path: Path
    seeds: tuple[int, ...]
    loaded: LoadedScenario | None = None
    expectations: tuple[Expectation, ...] = ()
    error: str | None = None
    methods: tuple[str, ...] = ("histloc",)


def discover_suite(suite_dir: str | Path = DEFAULT_SUITE_DIR) -> list[Path]:
    """Every ``*.yaml``/``*.yml`` in ``suite_dir`` (sorted) that has an ``expect:`` block.

    A file that is not valid YAML is included (it then shows up as an invalid scenario): a broken file in
    the suite must not silently drop out of CI.
    """
    root = Path(suite_dir)
    if not root.is_dir():
        raise InputError(
            "scenario folder not found; name scenario files or run from the project folder", file=root
        )
    out: list[Path] = []
    for path in sorted([*root.glob("*.yaml"), *root.glob("*.yml")]):
        try:
            doc = yaml.safe_load(path.read_text())
        except (OSError, UnicodeDecodeError, yaml.YAMLError):
            out.append(path)
            continue
        if isinstance(doc, dict) and doc.get("expect"):
            out.append(path)
    return out


def _seeds_for(loaded: LoadedScenario | None, seeds: int | Sequence[int]) -> tuple[int, ...]:
    if not isinstance(seeds, int):
        return tuple(int(s) for s in seeds)
    first = loaded.scenario.seed if loaded is not None else 0
    return tuple(first + k for k in range(seeds))


def _plan(
    paths: Sequence[Path], seeds: int | Sequence[int], methods: Sequence[str] | None = None
) -> list[_Plan]:
    plans: list[_Plan] = []
    names: dict[str, Path] = {}
    for path in paths:
        try:
            loaded = load_scenario(path)
            run_methods = tuple(dict.fromkeys(methods if methods else loaded.scenario.methods))
            expectations = tuple(parse_expectations(loaded, methods=run_methods))
        except HistlocError as exc:
            plans.append(_Plan(name=path.stem, path=path, seeds=_seeds_for(None, seeds), error=str(exc)))
            continue
        name = loaded.scenario.name
        if name in names:
            err = InputError(
                f"scenario name {name!r} is already used by {names[name]}; names must be unique "
                "in one regress run",
                file=path,
                field="name",
            )
            plans.append(
                _Plan(name=f"{name}@{path}", path=path, seeds=_seeds_for(loaded, seeds), error=str(err))
            )
            continue
        names[name] = path
        plans.append(
            _Plan(
                name=name,
                path=path,
                seeds=_seeds_for(loaded, seeds),
                loaded=loaded,
                expectations=expectations,
                methods=run_methods,
            )
        )
    return plans


# --------------------------------------------------------------------------------------------- running


def _run_batch(
    scenarios: Sequence[str | Path],
    *,
    seeds: int | Sequence[int],
    workers: int | None,
    scheduler: str | None,
    suite_dir: str | Path,
    localizer_config: str | Path | None,
    cache_dir: str | Path | None,
    case_timeout_s: float | None,
    progress: ProgressCallback | None,
    case_fn: CaseFunction | None,
    methods: Sequence[str] | None = None,
    mcl_config: str | Path | None = None,
) -> tuple[list[_Plan], dict[tuple[str, int], CaseOutcome], str, int]:
    """Plan, look up the cache, run what is left. Returns plans, outcomes, executor description, cached."""
    if isinstance(seeds, int) and seeds < 1:
        raise InputError(f"--seeds must be >= 1, got {seeds}", field="--seeds")
    if not isinstance(seeds, int) and (len(seeds) == 0 or len(set(seeds)) != len(seeds)):
        raise InputError("the seed list must be non-empty and without repeats", field="--seeds")
    if workers is not None and workers < 0:
        raise InputError(f"--workers must be >= 0, got {workers}", field="--workers")
    fn: CaseFunction = case_fn if case_fn is not None else run_case
    paths = [Path(p) for p in scenarios] if scenarios else discover_suite(suite_dir)
    if not paths:
        raise InputError(
            "no scenario with an expect: block found; name scenario files to run", file=suite_dir
        )
    if methods is not None:
        unknown = [m for m in methods if m not in METHOD_NAMES]
        if not methods or unknown:
            raise InputError(f"expected methods among {', '.join(METHOD_NAMES)}, got {list(methods)}",
                             field="--method")
    plans = _plan(paths, seeds, methods)

    config_path: str | None = None
    config_text: str | None = None
    if localizer_config is not None:
        cp = Path(localizer_config)
        try:
            config_text = cp.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(
                f"cannot read the localizer configuration ({type(exc).__name__})", file=cp
            ) from None
        config_path = str(cp.resolve())
        parse_localizer_config_text(config_text, file=str(cp))
    mcl_path: str | None = None
    mcl_text: str | None = None
    if mcl_config is not None:
        mp = Path(mcl_config)
        try:
            mcl_text = mp.read_text()
        except (OSError, UnicodeDecodeError) as exc:
            raise InputError(f"cannot read the MCL configuration ({type(exc).__name__})", file=mp) from None
        mcl_path = str(mp.resolve())
        parse_mcl_config_text(mcl_text, file=str(mp))

    cache = ResultCache(cache_dir) if cache_dir is not None else None
    version = histloc_cli.__version__
    source = package_source_sha256()
    fn_name = _loose_ref(fn)
    outcomes: dict[tuple[str, int], CaseOutcome] = {}
    todo: list[tuple[CaseSpec, CaseKeyInputs]] = []
    for plan in plans:
        if plan.loaded is None:
            continue
        map_sha = map_content_sha256(plan.loaded.map_path())
        if plan.loaded.scenario.recorded is not None:  # a recorded case also depends on the log's bytes
            map_sha = recorded_inputs_sha256(plan.loaded, map_sha)
        for seed in plan.seeds:
            inputs = CaseKeyInputs(
                scenario_sha256=sha256_text(plan.loaded.text),
                map_sha256=map_sha,
                seed=seed,
                localizer_config_sha256=methods_config_sha256(plan.methods, config_text, mcl_text),
                histloc_version=version,
                source_sha256=source,
                case_function=fn_name,
            )
            key = inputs.key()
            spec = CaseSpec(
                scenario_name=plan.name,
                scenario_path=str(plan.path.resolve()),
                scenario_text=plan.loaded.text,
                seed=seed,
                localizer_config_path=config_path,
                localizer_config_text=config_text,
                key=key,
                methods=plan.methods,
                mcl_config_path=mcl_path,
                mcl_config_text=mcl_text,
                recorded_cache_dir=str(Path(cache_dir).resolve()) if cache_dir is not None else None,
            )
            entry = cache.get(key) if cache is not None and map_sha != "missing" else None
            if entry is not None:
                outcomes[(plan.name, seed)] = CaseOutcome(
                    plan.name,
                    seed,
                    CaseStatus.ok,
                    metrics=entry["metrics"],
                    elapsed_s=float(entry.get("elapsed_s", 0.0)),
                    cached=True,
                )
            else:
                todo.append((spec, inputs))
    n_cached = len(outcomes)
    total = n_cached + len(todo)
    done = 0
    if progress is not None:
        for outcome in outcomes.values():
            done += 1
            progress(outcome, done, total)
    description = "none (every case cached)"
    if todo:
        # Longest cases first (simulated duration as the proxy for cost): the batch then ends with short
        # cases filling the gaps instead of one long case running alone on one worker. Results are sorted
        # by scenario and seed afterwards, so the order changes nothing but the wall time.
        duration_s = {p.name: p.loaded.scenario.duration_s for p in plans if p.loaded is not None}
        todo.sort(key=lambda item: -duration_s[item[0].scenario_name])
        executor = _make_executor(
            fn, workers=workers, scheduler=scheduler, n_cases=len(todo), case_timeout_s=case_timeout_s
        )
        description = executor.description
        inputs_by_case = {(s.scenario_name, s.seed): i for s, i in todo}
        with executor:
            for outcome in executor.run([s for s, _i in todo]):
                case = (outcome.scenario_name, outcome.seed)
                outcomes[case] = outcome
                if cache is not None and outcome.ok and outcome.metrics is not None:
                    inputs = inputs_by_case[case]
                    if inputs.map_sha256 != "missing":
                        cache.put(
                            inputs.key(), inputs=inputs, metrics=outcome.metrics, elapsed_s=outcome.elapsed_s
                        )
                done += 1
                if progress is not None:
                    progress(outcome, done, total)
    return plans, outcomes, description, n_cached


#: The localization methods a case can run.
METHOD_NAMES: tuple[str, ...] = ("histloc", "mcl")


def methods_config_sha256(methods: Sequence[str], histloc_text: str | None, mcl_text: str | None) -> str:
    """The cache key's ``localizer_config_sha256``: the histogram config's text alone when only histloc
    runs (as before methods existed, so those entries stay valid); else a hash over the method list and
    the config text of each method that runs (empty: its defaults)."""
    if tuple(methods) == ("histloc",):
        return sha256_text(histloc_text or "")
    doc = {"methods": list(methods)}
    if "histloc" in methods:
        doc["histloc"] = [histloc_text or ""]
    if "mcl" in methods:
        doc["mcl"] = [mcl_text or ""]
    return sha256_text(json.dumps(doc, sort_keys=True))


def _loose_ref(fn: CaseFunction) -> str:
    try:
        return function_ref(fn)
    except ValueError:
        return f"{getattr(fn, '__module__', '?')}:{getattr(fn, '__qualname__', repr(fn))}"


def _make_executor(
    fn: CaseFunction,
    *,
    workers: int | None,
    scheduler: str | None,
    n_cases: int,
    case_timeout_s: float | None,
) -> Executor:
    if scheduler is not None:
        return DaskExecutor(scheduler, case_fn=fn)
    if workers == 0:
        return SerialExecutor(fn, case_timeout_s=case_timeout_s)
    n = workers if workers is not None else default_workers()
    return LocalExecutor(fn, workers=max(1, min(n, n_cases)), case_timeout_s=case_timeout_s)


def _evaluate(
    plans: Sequence[_Plan],
    outcomes: Mapping[tuple[str, int], CaseOutcome],
    *,
    baselines_dir: str | Path | None,
    tolerance: BaselineTolerance | None,
) -> list[ScenarioResult]:
    results: list[ScenarioResult] = []
    for plan in plans:
        if plan.loaded is None:
            results.append(
                ScenarioResult(name=plan.name, path=str(plan.path), seeds=plan.seeds, error=plan.error)
            )
            continue
        # the per-method metrics are keyed by method name (run_case names its estimates so)
        has_kidnaps = scenario_has_kidnaps(plan.loaded)
        cases = tuple(outcomes[(plan.name, s)] for s in plan.seeds)
        per_seed = tuple(
            flatten_case_metrics(c.metrics, has_kidnaps=has_kidnaps)
            if c.ok and c.metrics is not None
            else None
            for c in cases
        )
        aggregates = aggregate_metrics(per_seed)
        checked = tuple(
            check_expectations(plan.expectations, seeds=plan.seeds, per_seed=per_seed, aggregates=aggregates)
        )
        sha = sha256_text(plan.loaded.text)
        baseline: Baseline | None = None
        note: str | None = None
        checks: tuple[BaselineCheck, ...] = ()
        baseline_error: str | None = None
        if baselines_dir is not None:
            try:
                baseline = load_baseline(baselines_dir, plan.name)
            except HistlocError as exc:
                baseline_error = str(exc)
            if baseline is not None:
                comparison = compare_to_baseline(
                    baseline, seeds=plan.seeds, per_seed=per_seed, tolerance=tolerance
                )
                checks = comparison.checks
                notes = [comparison.note] if comparison.note else []
                if baseline.scenario_sha256 and baseline.scenario_sha256 != sha:
                    notes.append("the scenario file changed since the baseline was stored")
                note = "; ".join(notes) or None
        results.append(
            ScenarioResult(
                name=plan.name,
                path=str(plan.path),
                seeds=plan.seeds,
                scenario_sha256=sha,
                cases=cases,
                per_seed=per_seed,
                aggregates=aggregates,
                expectations=checked,
                baseline_file=str(baseline.path) if baseline is not None else None,
                baseline_note=note,
                baseline_checks=checks,
                baseline_error=baseline_error,
                methods=plan.methods,
            )
        )
    return results


def _seed_text(seeds: Sequence[int]) -> str:
    if len(seeds) > 2 and list(seeds) == list(range(seeds[0], seeds[0] + len(seeds))):
        return f"{seeds[0]}..{seeds[-1]}"
    return ",".join(str(s) for s in seeds)


def _exit_code(results: Sequence[ScenarioResult], *, fail_on_baseline: bool) -> int:
    if any(r.invalid for r in results):
        return 2
    return 0 if all(r.passed(fail_on_baseline=fail_on_baseline) for r in results) else 1


# ---------------------------------------------------------------------------------------------- public


def _check_outputs(out_dir: str | Path | None, junit_path: str | Path | None) -> None:
    """Fail before any case runs when an output folder cannot be created or written."""
    folders = [Path(out_dir)] if out_dir is not None else []
    if junit_path is not None:
        folders.append(Path(junit_path).parent)
    for folder in folders:
        try:
            folder.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise InputError(f"cannot create the output folder ({exc.strerror})", file=folder) from None
        if not os.access(folder, os.W_OK):
            raise InputError("the output folder is not writable", file=folder)


def regress(
    scenarios: Sequence[str | Path] = (),
    *,
    seeds: int | Sequence[int] = DEFAULT_SEEDS,
    workers: int | None = None,
    scheduler: str | None = None,
    junit_path: str | Path | None = None,
    out_dir: str | Path | None = DEFAULT_OUT_DIR,
    suite_dir: str | Path = DEFAULT_SUITE_DIR,
    localizer_config: str | Path | None = None,
    cache_dir: str | Path | None = DEFAULT_CACHE_DIR,
    baselines_dir: str | Path | None = DEFAULT_BASELINES_DIR,
    baseline_tolerance: BaselineTolerance | None = None,
    fail_on_baseline: bool = True,
    case_timeout_s: float | None = None,
    progress: ProgressCallback | None = None,
    case_fn: CaseFunction | None = None,
    methods: Sequence[str] | None = None,
    mcl_config: str | Path | None = None,
) -> RegressResult:
    """Run the regression batch (see the module docstring). Raises :class:`HistlocError` for bad options
    (seed count, unreadable localizer config, unreachable scheduler, no scenario found); everything that is
    wrong with one scenario or case is reported in the result instead."""
    start = time.monotonic()
    _check_outputs(out_dir, junit_path)
    plans, outcomes, description, n_cached = _run_batch(
        scenarios,
        seeds=seeds,
        workers=workers,
        scheduler=scheduler,
        suite_dir=suite_dir,
        localizer_config=localizer_config,
        cache_dir=cache_dir,
        case_timeout_s=case_timeout_s,
        progress=progress,
        case_fn=case_fn,
        methods=methods,
        mcl_config=mcl_config,
    )
    results = _evaluate(plans, outcomes, baselines_dir=baselines_dir, tolerance=baseline_tolerance)
    exit_code = _exit_code(results, fail_on_baseline=fail_on_baseline)
    return _finish(
        results,
        exit_code=exit_code,
        start=start,
        description=description,
        n_cached=n_cached,
        out_dir=out_dir,
        junit=junit_path,
        localizer_config=localizer_config,
        fail_on_baseline=fail_on_baseline,
        extra_lines=(),
    )


def update_baselines(
    scenarios: Sequence[str | Path] = (),
    *,
    seeds: int | Sequence[int] = DEFAULT_SEEDS,
    workers: int | None = None,
    scheduler: str | None = None,
    junit_path: str | Path | None = None,
    out_dir: str | Path | None = DEFAULT_OUT_DIR,
    suite_dir: str | Path = DEFAULT_SUITE_DIR,
    localizer_config: str | Path | None = None,
    cache_dir: str | Path | None = DEFAULT_CACHE_DIR,
    baselines_dir: str | Path = DEFAULT_BASELINES_DIR,
    case_timeout_s: float | None = None,
    progress: ProgressCallback | None = None,
    case_fn: CaseFunction | None = None,
    methods: Sequence[str] | None = None,
    mcl_config: str | Path | None = None,
) -> RegressResult:
    """Run the batch and store each scenario's aggregates as its new baseline in ``baselines_dir``.

    A scenario with a failed case keeps its old baseline (a crash is not a new normal). Expectations are
    checked and reported as usual but do not stop a baseline from being written. Exit code: 2 if a
    scenario was invalid, 1 if some scenario's baseline was not written, else 0.
    """
    start = time.monotonic()
    _check_outputs(out_dir, junit_path)
    plans, outcomes, description, n_cached = _run_batch(
        scenarios,
        seeds=seeds,
        workers=workers,
        scheduler=scheduler,
        suite_dir=suite_dir,
        localizer_config=localizer_config,
        cache_dir=cache_dir,
        case_timeout_s=case_timeout_s,
        progress=progress,
        case_fn=case_fn,
        methods=methods,
        mcl_config=mcl_config,
    )
    results = _evaluate(plans, outcomes, baselines_dir=None, tolerance=None)
    written: list[Path] = []
    lines: list[str] = []
    for r in results:
        if r.invalid:
            continue
        if r.failed_cases:
            lines.append(f"baseline of {r.name} not updated: {len(r.failed_cases)} case(s) failed")
            continue
        doc = baseline_document(
            scenario_name=r.name,
            scenario_sha256=r.scenario_sha256,
            seeds=r.seeds,
            histloc_version=histloc_cli.__version__,
            per_seed=r.per_seed,
        )
        path = write_baseline(baselines_dir, doc)
        written.append(path)
        lines.append(f"baseline of {r.name} written to {path}")
    exit_code = 2 if any(r.invalid for r in results) else (1 if any(r.failed_cases for r in results) else 0)
    result = _finish(
        results,
        exit_code=exit_code,
        start=start,
        description=description,
        n_cached=n_cached,
        out_dir=out_dir,
        junit=junit_path,
        localizer_config=localizer_config,
        fail_on_baseline=False,
        extra_lines=tuple(lines),
        verdict_text={0: "BASELINES UPDATED", 1: "BASELINES PARTLY UPDATED"}.get(exit_code),
    )
    return replace(result, baselines_written=tuple(written))


def _finish(
    results: Sequence[ScenarioResult],
    *,
    exit_code: int,
    start: float,
    description: str,
    n_cached: int,
    out_dir: str | Path | None,
    junit: str | Path | None,
    localizer_config: str | Path | None,
    fail_on_baseline: bool,
    extra_lines: Sequence[str],
    verdict_text: str | None = None,
) -> RegressResult:
    wall_s = time.monotonic() - start
    n_cases = sum(len(r.cases) for r in results)
    summary = summary_document(
        results, exit_code=exit_code, localizer_config=localizer_config, fail_on_baseline=fail_on_baseline
    )
    execution = execution_document(results, description=description, wall_s=wall_s)
    table = summary_table(
        results,
        exit_code=exit_code,
        n_cached=n_cached,
        wall_s=wall_s,
        fail_on_baseline=fail_on_baseline,
        verdict_text=verdict_text,
    )
    if extra_lines:
        table += "\n" + "\n".join(extra_lines)
    json_path = md_path = junit_path = None
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        json_path = out / "summary.json"
        md_path = out / "summary.md"
        atomic_write_bytes(json_path, (json.dumps(summary, indent=1, sort_keys=False) + "\n").encode())
        atomic_write_bytes(
            md_path,
            summary_markdown(results, exit_code=exit_code, fail_on_baseline=fail_on_baseline).encode(),
        )
        atomic_write_bytes(out / "execution.json", (json.dumps(execution, indent=1) + "\n").encode())
        if junit is None:
            junit = out / "junit.xml"
    if junit is not None:
        junit_path = write_junit(junit, junit_suites(results, fail_on_baseline=fail_on_baseline))
    return RegressResult(
        exit_code=exit_code,
        summary_table=table,
        scenarios=tuple(results),
        summary=summary,
        execution=execution,
        summary_json=json_path,
        summary_md=md_path,
        junit_xml=junit_path,
        n_cases=n_cases,
        n_cached=n_cached,
        wall_s=wall_s,
    )


# --------------------------------------------------------------------------------------------- outputs


def _status(r: ScenarioResult, *, fail_on_baseline: bool) -> str:
    if r.invalid:
        return "INVALID"
    return "PASS" if r.passed(fail_on_baseline=fail_on_baseline) else "FAIL"


def summary_document(
    results: Sequence[ScenarioResult],
    *,
    exit_code: int,
    localizer_config: str | Path | None = None,
    fail_on_baseline: bool = True,
) -> dict[str, Any]:
    """The ``summary.json`` object: a function of the cases' results only (how and where they ran, and how
    long it took, go to :func:`execution_document`), so a re-run served from the cache writes the same
    bytes."""
    scenarios: list[dict[str, Any]] = []
    for r in results:
        entry: dict[str, Any] = {
            "name": r.name,
            "path": r.path,
            "status": _status(r, fail_on_baseline=fail_on_baseline),
            "error": r.error,
            "scenario_sha256": r.scenario_sha256,
            "seeds": list(r.seeds),
            "methods": list(r.methods),
        }
        entry["cases"] = [
            {
                "seed": c.seed,
                "status": c.status.value,
                "error": c.error,
                "metrics": json_clean(m) if m is not None else None,
                "evaluation": c.metrics,
            }
            for c, m in zip(r.cases, r.per_seed, strict=True)
        ]
        entry["aggregates"] = json_clean(r.aggregates)
        entry["expectations"] = [
            {
                "key": e.expectation.name,
                "bound": e.expectation.describe(),
                "line": e.expectation.line,
                "scope": e.expectation.spec.scope.value,
                "passed": e.passed,
                "observed": json_clean(e.observed),
                "failing_seeds": list(e.failing_seeds),
                "message": e.message,
            }
            for e in r.expectations
        ]
        entry["baseline"] = (
            None
            if r.baseline_file is None
            else {
                "file": r.baseline_file,
                "note": r.baseline_note,
                "checks": [
                    {
                        "key": b.key,
                        "baseline": json_clean(b.baseline),
                        "current": json_clean(b.current),
                        "worse": b.worse,
                        "enforced": b.enforced,
                        "improved": b.improved,
                        "message": b.message,
                    }
                    for b in r.baseline_checks
                ],
            }
        )
        scenarios.append(entry)
    return {
        "format": SUMMARY_FORMAT,
        "tool": "histloc regress",
        "histloc_version": histloc_cli.__version__,
        "complete": True,
        "exit_code": exit_code,
        "passed": exit_code == 0,
        "settings": {
            "localizer_config": str(localizer_config) if localizer_config is not None else None,
            "fail_on_baseline": fail_on_baseline,
        },
        "totals": {
            "scenarios": len(results),
            "invalid_scenarios": sum(1 for r in results if r.invalid),
            "cases": sum(len(r.cases) for r in results),
            "failed_cases": sum(len(r.failed_cases) for r in results),
            "expectations": sum(len(r.expectations) for r in results),
            "failed_expectations": sum(len(r.failed_expectations) for r in results),
            "baseline_regressions": sum(len(r.baseline_regressions) for r in results),
        },
        "scenarios": scenarios,
    }


def execution_document(
    results: Sequence[ScenarioResult], *, description: str, wall_s: float
) -> dict[str, Any]:
    """The ``execution.json`` object: executor, wall time, and per case its time, worker and cache hit."""
    cases = [
        {
            "scenario": r.name,
            "seed": c.seed,
            "status": c.status.value,
            "elapsed_s": round(c.elapsed_s, 6),
            "cached": c.cached,
            "worker": c.worker,
        }
        for r in results
        for c in r.cases
    ]
    return {"format": SUMMARY_FORMAT, "executor": description, "wall_s": round(wall_s, 3), "cases": cases}


def _mean_ci(aggregates: Mapping[str, float | None], key: str, digits: int) -> str:
    mean = aggregates.get(f"{key}.mean")
    if mean is None:
        return "-"
    lo, hi = aggregates.get(f"{key}.ci95_low"), aggregates.get(f"{key}.ci95_high")
    if lo is None or hi is None:
        return f"{mean:.{digits}f}"
    return f"{mean:.{digits}f}±{(hi - lo) / 2:.{digits}f}"


_COLUMNS = (
    "scenario",
    "cases",
    "success",
    "pos RMSE conv [m]",
    "orient [deg]",
    "odom orient [deg]",
    "conv dist [m]",
    "expect",
    "baseline",
    "result",
)


def _rows(results: Sequence[ScenarioResult], *, fail_on_baseline: bool) -> list[tuple[str, ...]]:
    rows: list[tuple[str, ...]] = []
    for r in results:
        if r.invalid:
            rows.append((r.name, "-", "-", "-", "-", "-", "-", "-", "-", "INVALID"))
            continue
        for method in r.methods:
            rows.append(_row(r, method, fail_on_baseline=fail_on_baseline))
    return rows


def _row(r: ScenarioResult, method: str, *, fail_on_baseline: bool) -> tuple[str, ...]:
    """One scenario's table row for one method (named ``scenario [method]`` when it runs several)."""
    a = r.aggregates
    ok = len(r.cases) - len(r.failed_cases)
    rate = a.get(f"{method}.success_rate")
    n_exp = len(r.expectations)
    n_pass = n_exp - len(r.failed_expectations)
    if r.baseline_file is None:
        base = "-"
    elif r.baseline_regressions:
        base = f"{len(r.baseline_regressions)} worse"
    elif r.baseline_warnings:
        base = f"{len(r.baseline_warnings)} warn"
    else:
        base = "ok"
    return (
        r.name if r.methods == ("histloc",) else f"{r.name} [{method}]",
        f"{ok}/{len(r.cases)}",
        "-" if rate is None else f"{100 * rate:.0f}%",
        _mean_ci(a, f"{method}.position_rmse_converged_m", 3),
        _mean_ci(a, f"{method}.orientation_rmse_deg", 2),
        _mean_ci(a, "odometry.orientation_rmse_deg", 2),
        _mean_ci(a, f"{method}.convergence_distance_m", 1),
        f"{n_pass}/{n_exp}",
        base,
        _status(r, fail_on_baseline=fail_on_baseline),
    )


def _problems(results: Sequence[ScenarioResult], *, fail_on_baseline: bool) -> list[str]:
    lines: list[str] = []
    for r in results:
        if r.invalid:
            lines.append(f"INVALID {r.name}: {r.error}")
            continue
        if r.baseline_error:
            lines.append(f"ERROR {r.name}: {r.baseline_error}")
        for c in r.failed_cases:
            lines.append(
                f"ERROR {r.name} seed {c.seed} ({c.status.value}): {c.error}  "
                f"[reproduce: histloc run {r.path} --seed {c.seed} -o out/{r.name}-{c.seed}]"
            )
        for e in r.failed_expectations:
            where = f" (line {e.expectation.line})" if e.expectation.line else ""
            lines.append(f"FAIL {r.name}: expect.{e.expectation.name}{where}: {e.message}")
        for b in r.baseline_regressions:
            tag = "FAIL" if fail_on_baseline else "WARN"
            lines.append(f"{tag} {r.name}: baseline {b.message}")
        for b in r.baseline_warnings:
            lines.append(f"WARN {r.name}: baseline {b.message}")
        if r.baseline_note and (r.baseline_regressions or r.baseline_warnings):
            lines.append(f"NOTE {r.name}: {r.baseline_note}")
    return lines


def summary_table(
    results: Sequence[ScenarioResult],
    *,
    exit_code: int,
    n_cached: int = 0,
    wall_s: float = 0.0,
    fail_on_baseline: bool = True,
    verdict_text: str | None = None,
) -> str:
    """The text table printed by ``histloc regress``: one row per scenario, then every problem, then totals.

    Numbers are means over seeds ± half the 95 % confidence interval; ``success`` is the share of seeds
    that converged (and recovered from every kidnap).
    """
    rows = _rows(results, fail_on_baseline=fail_on_baseline)
    widths = [max(len(h), *(len(row[i]) for row in rows)) if rows else len(h) for i, h in enumerate(_COLUMNS)]
    right = {1, 2, 3, 4, 5, 6, 7}

    def fmt(row: Sequence[str]) -> str:
        return "  ".join(
            c.rjust(w) if i in right else c.ljust(w) for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ).rstrip()

    lines = [fmt(_COLUMNS), fmt(["-" * w for w in widths])]
    lines += [fmt(row) for row in rows]
    problems = _problems(results, fail_on_baseline=fail_on_baseline)
    if problems:
        lines.append("")
        lines += problems
    n_cases = sum(len(r.cases) for r in results)
    n_failed = sum(len(r.failed_cases) for r in results)
    n_exp = sum(len(r.expectations) for r in results)
    n_exp_failed = sum(len(r.failed_expectations) for r in results)
    verdict = verdict_text or {0: "PASS", 1: "FAIL", 2: "INVALID INPUT"}.get(exit_code, "FAIL")
    lines.append("")
    lines.append(
        f"{verdict}: {len(results)} scenario(s), {n_cases} case(s) ({n_cached} cached, {n_failed} failed), "
        f"{n_exp - n_exp_failed}/{n_exp} expectations hold, {_duration(wall_s)}"
    )
    return "\n".join(lines)


def _duration(seconds: float) -> str:
    if seconds < 60:
        return f"{seconds:.1f} s"
    return f"{int(seconds // 60)} min {seconds % 60:.0f} s"


def summary_markdown(
    results: Sequence[ScenarioResult], *, exit_code: int = 0, fail_on_baseline: bool = True
) -> str:
    """``summary.md``: the table as Markdown, then each scenario's expectations."""
    rows = _rows(results, fail_on_baseline=fail_on_baseline)
    out = [
        "# histloc regress",
        "",
        f"Result: **{ {0: 'PASS', 1: 'FAIL', 2: 'INVALID INPUT'}.get(exit_code, 'FAIL') }** "
        f"(exit code {exit_code}). Numbers are means over seeds ± half the 95 % confidence interval.",
        "",
        "| " + " | ".join(_COLUMNS) + " |",
        "|" + "|".join("---" for _ in _COLUMNS) + "|",
    ]
    out += ["| " + " | ".join(_md(c) for c in row) + " |" for row in rows]
    for r in results:
        out += ["", f"## {r.name}", "", f"Scenario `{r.path}`, seeds {_seed_text(r.seeds)}.", ""]
        if r.invalid:
            out += [f"Invalid: `{_md(r.error or '')}`"]
            continue
        if r.expectations:
            out += ["| expectation | bound | result | detail |", "|---|---|---|---|"]
            out += [
                f"| `{e.expectation.name}` | {_md(e.expectation.describe())} "
                f"| {'pass' if e.passed else '**FAIL**'} | {_md(e.message)} |"
                for e in r.expectations
            ]
        else:
            out += ["No expectations."]
        for c in r.failed_cases:
            out += ["", f"- seed {c.seed}: {c.status.value}: `{_md(c.error or '')}`"]
        if r.baseline_checks:
            out += [
                "",
                f"Baseline `{r.baseline_file}`"
                + (f" ({_md(r.baseline_note)})" if r.baseline_note else "")
                + ":",
                "",
            ]
            out += [
                f"- {'**worse**' if b.worse else ('better' if b.improved else 'ok')}: {_md(b.message)}"
                for b in r.baseline_checks
            ]
    return "\n".join(out) + "\n"


def _md(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def junit_suites(results: Sequence[ScenarioResult], *, fail_on_baseline: bool = True) -> list[JUnitSuite]:
    """One suite per scenario: a test case per expectation, per failed case, per baseline metric."""
    suites: list[JUnitSuite] = []
    for r in results:
        cls = f"histloc.regress.{r.name}"
        props = {"scenario": r.path, "seeds": _seed_text(r.seeds)}
        if r.invalid:
            suites.append(
                JUnitSuite(
                    r.name,
                    [
                        JUnitCase(
                            "scenario", cls, error=r.error, kind="invalid scenario", detail=r.error or ""
                        )
                    ],
                    properties=props,
                )
            )
            continue
        cases: list[JUnitCase] = []
        for c in r.cases:
            if not c.ok:
                cases.append(
                    JUnitCase(
                        f"seed {c.seed}",
                        cls,
                        time_s=c.elapsed_s,
                        error=c.error,
                        kind=c.status.value,
                        detail=c.detail or c.error or "",
                    )
                )
        for e in r.expectations:
            cases.append(
                JUnitCase(
                    f"expect.{e.expectation.name}",
                    cls,
                    failure=None if e.passed else e.message,
                    kind="expectation",
                    detail="" if e.passed else f"{r.path}:{e.expectation.line}: {e.message}",
                )
            )
        for b in r.baseline_checks:
            failed = b.worse and b.enforced and fail_on_baseline
            cases.append(
                JUnitCase(
                    f"baseline.{b.key}",
                    cls,
                    failure=b.message if failed else None,
                    kind="baseline",
                    detail=b.message if failed else "",
                )
            )
        if r.baseline_error:
            cases.append(
                JUnitCase("baseline", cls, error=r.baseline_error, kind="baseline", detail=r.baseline_error)
            )
        time_s = math.fsum(c.elapsed_s for c in r.cases)  # cached cases: the time they took when run
        suites.append(JUnitSuite(r.name, cases, time_s=time_s, properties=props))
    return suites
