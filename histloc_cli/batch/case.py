"""One regression case: a scenario and a seed, run through simulate -> localize -> metrics.

:func:`run_case` is the real case function: it simulates the scenario with the seed, writes the run MCAP
(so the localizer replays exactly what ``histloc simulate`` would write), localizes it, and returns the
evaluation's metrics dict (DESIGN.md "Report" keys). It imports the stages only when called, so importing
this module (in the parent, or to unpickle a task) compiles nothing.

:func:`execute_case` wraps any case function for the executors: it never raises for a failing case, it
returns a :class:`CaseOutcome` with the error instead, so one bad case never stops a batch.
"""

from __future__ import annotations

import importlib
import json
import math
import tempfile
import time
import traceback
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from enum import StrEnum
from pathlib import Path
from typing import Any

from histloc_cli.errors import HistlocError


class CaseStatus(StrEnum):
    ok = "ok"
    error = "error"  # the case function raised
    crashed = "crashed"  # the worker process died while running it
    timeout = "timeout"  # exceeded the per-case time limit and was killed
    invalid = "invalid"  # the scenario could not be loaded; nothing ran


@dataclass(frozen=True)
class CaseSpec:
    """What a worker needs to run one case; plain data, picklable, independent of the parent's cwd."""

    scenario_name: str
    scenario_path: str  # absolute; the map path in the scenario is relative to it
    scenario_text: str  # the YAML as read by the parent (the cache key hashes this text)
    seed: int
    localizer_config_path: str | None = None  # absolute, or None for the localizer's defaults
    localizer_config_text: str | None = None
    key: str = ""  # cache key (also names the task on a Dask cluster)
    methods: tuple[str, ...] = ("histloc",)  # localization methods to run: "histloc", "mcl"
    mcl_config_path: str | None = None  # absolute, or None for MCL's defaults
    mcl_config_text: str | None = None
    recorded_cache_dir: str | None = None  # absolute; recorded cases cache imported logs here (None: off)


@dataclass(frozen=True)
class CaseOutcome:
    """The result of one case."""

    scenario_name: str
    seed: int
    status: CaseStatus
    metrics: dict[str, Any] | None = None  # evaluation dict when status is ok
    error: str | None = None  # one line when status is not ok
    detail: str | None = None  # traceback or worker exit code, for the JUnit file
    elapsed_s: float = 0.0
    cached: bool = False
    worker: str = field(default="", compare=False)  # where it ran (not part of the result)

    @property
    def ok(self) -> bool:
        return self.status is CaseStatus.ok

    def with_execution(self, *, cached: bool | None = None, worker: str | None = None) -> CaseOutcome:
        return replace(
            self,
            cached=self.cached if cached is None else cached,
            worker=self.worker if worker is None else worker,
        )


CaseFunction = Callable[[CaseSpec], Mapping[str, Any]]


def function_ref(fn: Callable[..., Any]) -> str:
    """``module:qualname`` of a top-level function, so another process can import it."""
    module = getattr(fn, "__module__", None)
    qualname = getattr(fn, "__qualname__", None)
    if not module or not qualname or "<locals>" in qualname or module == "__main__":
        raise ValueError(f"case function {fn!r} must be a top-level function of an importable module")
    return f"{module}:{qualname}"


def resolve_function(ref: str) -> CaseFunction:
    """Import the function named by :func:`function_ref`."""
    module_name, _, qualname = ref.partition(":")
    obj: Any = importlib.import_module(module_name)
    for part in qualname.split("."):
        obj = getattr(obj, part)
    if not callable(obj):
        raise TypeError(f"{ref} is not callable")
    return obj


def json_clean(value: Any) -> Any:
    """``value`` with numpy scalars/arrays as Python numbers and lists, non-finite floats as None, and
    mapping keys as strings, so that ``json.dumps`` writes it and a JSON round trip returns it unchanged."""
    if isinstance(value, Mapping):
        return {str(k): json_clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_clean(v) for v in value]
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, int) and not isinstance(value, bool):
        return int(value)
    if hasattr(value, "tolist"):  # numpy scalar or array
        return json_clean(value.tolist())
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    try:
        as_float = float(value)
    except (TypeError, ValueError):
        return str(value)
    return as_float if math.isfinite(as_float) else None


def execute_case(case_fn: CaseFunction, spec: CaseSpec) -> CaseOutcome:
    """Run ``case_fn(spec)`` and turn whatever happens into a :class:`CaseOutcome`.

    The metrics are made JSON-clean here, in the worker, so every executor returns the same values.
    """
    start = time.perf_counter()
    try:
        with warnings.catch_warnings():
            # a case's warnings (no compass, a recovered truncated log) would repeat once per seed on the
            # terminal; the metrics say what happened
            warnings.simplefilter("ignore")
            raw = case_fn(spec)
        if not isinstance(raw, Mapping):
            raise TypeError(f"case function returned {type(raw).__name__}, expected a metrics mapping")
        metrics = json_clean(raw)
        json.dumps(metrics)  # fail here, in the case, rather than when the summary is written
    except HistlocError as exc:
        return CaseOutcome(
            spec.scenario_name,
            spec.seed,
            CaseStatus.error,
            error=str(exc),
            detail=traceback.format_exc(),
            elapsed_s=time.perf_counter() - start,
        )
    except Exception as exc:  # any crash inside one case is that case's failure, never the batch's
        first = str(exc).splitlines()[0] if str(exc) else ""
        return CaseOutcome(
            spec.scenario_name,
            spec.seed,
            CaseStatus.error,
            error=f"{type(exc).__name__}: {first}" if first else type(exc).__name__,
            detail=traceback.format_exc(),
            elapsed_s=time.perf_counter() - start,
        )
    return CaseOutcome(
        spec.scenario_name, spec.seed, CaseStatus.ok, metrics=metrics, elapsed_s=time.perf_counter() - start
    )


def run_case(spec: CaseSpec) -> dict[str, Any]:
    """simulate -> run MCAP -> localize (every method of ``spec.methods``) -> localization MCAPs -> metrics,
    for one scenario and seed; each method's metrics are under its name (``histloc``, ``mcl``).

    The logs are written (in a temporary folder, removed afterwards) and read back before the metrics are
    computed, so a case sees exactly what ``histloc run`` followed by ``histloc report`` would see, and the
    writers and readers are part of what the regression checks. Timing is recorded
    (``cpu_ms_per_update``), so CI can bound the localizer's speed too.
    """
    from histloc_cli.evaluate.metrics import evaluate_run
    from histloc_cli.log.reader import load_localization, load_simulation
    from histloc_cli.log.writer import write_simulation
    from histloc_cli.scenario import LoadedScenario, parse_scenario
    from histloc_cli.simulate import simulate

    scenario = parse_scenario(spec.scenario_text, file=spec.scenario_path)
    if scenario.recorded is not None:
        return run_recorded_case(spec)
    loaded = LoadedScenario(scenario=scenario, path=Path(spec.scenario_path), text=spec.scenario_text)
    with tempfile.TemporaryDirectory(prefix="histloc-case-") as tmp:
        run_path = Path(tmp) / "run.mcap"
        write_simulation(simulate(loaded, seed=spec.seed), run_path)
        loc_paths = _localize_every_method(spec, run_path, Path(tmp))
        metrics = evaluate_run(
            load_simulation(run_path), {m: load_localization(p) for m, p in loc_paths.items()}
        )
    return dict(metrics)


def recorded_inputs_sha256(loaded: Any, map_sha256: str) -> str:
    """``map_sha256`` combined with the bytes of a recorded scenario's log files (``"missing"`` if one
    cannot be read), so a case's cache key changes with the recording."""
    import hashlib

    rec = loaded.scenario.recorded
    h = hashlib.sha256(map_sha256.encode())
    for p in (rec.carmen, rec.truth, rec.log):
        if p is None:
            continue
        path = Path(p) if Path(p).is_absolute() else loaded.path.parent / p
        try:
            h.update(hashlib.sha256(path.read_bytes()).hexdigest().encode())
        except OSError:
            return "missing"
    return h.hexdigest()


def run_recorded_case(spec: CaseSpec) -> dict[str, Any]:
    """A recorded case (scenario with ``recorded:``): the seed's window of the recorded log -> localize
    (every method of ``spec.methods``) -> metrics against the log's ground truth.

    The recording is imported once per input and cached under ``spec.recorded_cache_dir``
    (:mod:`histloc_cli.recorded.replay`); the window MCAP holds the scenario's map as ``/map``. The run side
    of the evaluation is read from the window file as ``histloc report`` reads any log
    (:func:`histloc_cli.evaluate.truth.load_run`). The metrics gain ``recorded`` (source, start offset,
    window length).
    """
    from histloc_cli.evaluate.metrics import evaluate_run
    from histloc_cli.evaluate.truth import load_run
    from histloc_cli.log.reader import load_localization
    from histloc_cli.maps import load_map
    from histloc_cli.recorded.replay import replay_window
    from histloc_cli.scenario import LoadedScenario, parse_scenario

    scenario = parse_scenario(spec.scenario_text, file=spec.scenario_path)
    loaded = LoadedScenario(scenario=scenario, path=Path(spec.scenario_path), text=spec.scenario_text)
    rec = scenario.recorded
    if rec is None:
        raise ValueError(f"{spec.scenario_path}: not a recorded scenario")
    base = Path(spec.scenario_path).parent

    def here(p: str | None) -> Path | None:
        return None if p is None else (Path(p) if Path(p).is_absolute() else base / p)

    with tempfile.TemporaryDirectory(prefix="histloc-case-") as tmp:
        run_path = Path(tmp) / "run.mcap"
        replayed = replay_window(
            carmen=here(rec.carmen),
            truth=here(rec.truth),
            log_path=here(rec.log),
            sonar_from_laser=rec.sonar_from_laser,
            seed=spec.seed,
            duration_s=scenario.duration_s,
            start_offsets_s=rec.start_offsets_s,
            grid=load_map(loaded.map_path()),
            out_path=run_path,
            cache_dir=Path(spec.recorded_cache_dir) if spec.recorded_cache_dir else None,
        )
        loc_paths = _localize_every_method(spec, run_path, Path(tmp))
        run = load_run(run_path).record
        metrics = dict(evaluate_run(run, {m: load_localization(p) for m, p in loc_paths.items()}))
    metrics["recorded"] = replayed
    return metrics


def _localize_every_method(spec: CaseSpec, run_path: Path, folder: Path) -> dict[str, Path]:
    """Localize ``run_path`` with every method of ``spec.methods`` into ``folder/loc_METHOD.mcap``."""
    from histloc_cli.localize import localize
    from histloc_cli.log.writer import write_localization

    config = _load_localizer_config(spec)
    loc_paths: dict[str, Path] = {}
    for method in dict.fromkeys(spec.methods):
        loc_path = folder / f"loc_{method}.mcap"
        if method == "mcl":
            from histloc_cli.localize.mcl import localize_mcl

            write_localization(localize_mcl(run_path, config=_load_mcl_config(spec)), loc_path)
        elif method == "histloc":
            write_localization(localize(run_path, config=config), loc_path)
        else:
            raise ValueError(f"unknown localization method {method!r}; expected histloc or mcl")
        loc_paths[method] = loc_path
    return loc_paths


def _load_mcl_config(spec: CaseSpec) -> Any:
    """The MCL configuration of ``spec`` (None: MCL's defaults)."""
    if spec.mcl_config_text is None:
        return None
    return parse_mcl_config_text(spec.mcl_config_text, file=spec.mcl_config_path or "<mcl config>")


def parse_mcl_config_text(text: str, *, file: str) -> Any:
    """Validate MCL YAML ``text`` (raises :class:`~histloc_cli.errors.ConfigError`)."""
    from histloc_cli.localize.mcl.config import parse_mcl_config

    return parse_mcl_config(text, file=file)


def _load_localizer_config(spec: CaseSpec) -> Any:
    """The localizer configuration of ``spec`` (None: the localizer's defaults)."""
    if spec.localizer_config_text is None:
        return None
    return parse_localizer_config_text(
        spec.localizer_config_text, file=spec.localizer_config_path or "<config>"
    )


def parse_localizer_config_text(text: str, *, file: str) -> Any:
    """Validate localizer YAML ``text`` (raises :class:`~histloc_cli.errors.ConfigError`); regress calls this
    up front so a bad configuration stops the batch before any case runs."""
    from histloc_cli.localize.config import parse_localizer_config

    return parse_localizer_config(text, file=file)
