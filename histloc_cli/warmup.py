"""Compile every numba kernel once, ahead of the first real run: ``python -m histloc_cli.warmup``.

``make venv`` runs this right after installing, so that ``make demo``, ``make test`` and CI find numba's
cache warm and pay no compilation (a fresh install otherwise spends about 45 s compiling on the
project's 2-core VM, more on a busy one; see :mod:`histloc_cli.jit`).

Numba compiles a kernel lazily on its first call, for the argument types of that call, and which
kernels a command calls depends on what happens in the run (a kidnap calls the recovery search, a
disturbed compass other branches). So the warm-up does not call kernels on made-up arrays: it runs the
real pipeline, ``simulate`` -> MCAP -> ``localize`` -> MCAP -> read back, on shipped scenarios chosen
to take every path (default :data:`DEFAULT_SCENARIOS`: the smoke world and the kidnapping run), with
the default localizer settings and any ``--config`` given, and with the Monte Carlo baseline
(``--method mcl``), and builds the first scenario's hybrid map
from scratch (a cached map would skip its kernels). The outputs go to a temporary folder and are
deleted; only numba's cache (next to the kernel modules, or ``NUMBA_CACHE_DIR``) keeps anything.

A second warm-up finds every kernel cached and only replays (a few seconds).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

#: Scenarios replayed by default, relative to the project root (the folder holding ``scenarios/``).
#: smoke: every sensor and noise model, the global search and tracking; kidnapping: the recovery path.
DEFAULT_SCENARIOS: tuple[str, ...] = ("scenarios/smoke.yaml", "scenarios/kidnapping.yaml")


@dataclass
class WarmupResult:
    """What a warm-up did: scenarios replayed, kernels compiled (numba cache misses), seconds."""

    scenarios: list[Path] = field(default_factory=list)
    compiled: list[str] = field(default_factory=list)
    compile_s: float = 0.0
    total_s: float = 0.0


class _CompileCounter:
    """Counts outermost numba compilations (cache misses) and their wall time, via numba's events."""

    def __init__(self) -> None:
        self.depth = 0
        self.started = 0.0
        self.compiled: list[str] = []
        self.seconds = 0.0

    def on_start(self, event: Any) -> None:
        self.depth += 1
        if self.depth == 1:
            self.started = time.perf_counter()
            func = getattr(event.data.get("dispatcher"), "py_func", None)
            self.compiled.append(f"{getattr(func, '__module__', '?')}.{getattr(func, '__name__', '?')}")

    def on_end(self, event: Any) -> None:
        del event
        self.depth -= 1
        if self.depth == 0:
            self.seconds += time.perf_counter() - self.started


def warm_up(scenarios: Sequence[Path], *, config_paths: Sequence[Path] = ()) -> WarmupResult:
    """Simulate each scenario, localize the log with the default settings (and each config file), read
    both logs back; numba compiles (and caches) every kernel on the way. Raises the stages' own errors
    (:class:`~histloc_cli.errors.HistlocError`) for a broken scenario or config."""
    from numba.core import event as numba_event

    from histloc_cli.localize import build_hybrid_map, localize
    from histloc_cli.localize.config import FitConfig, FitMode, LocalizerConfig, load_localizer_config
    from histloc_cli.log.reader import load_localization, load_simulation
    from histloc_cli.log.writer import write_localization, write_simulation
    from histloc_cli.maps import load_map
    from histloc_cli.scenario import load_scenario
    from histloc_cli.simulate import simulate

    # the 2-D fit runs by default on laser logs only: switched on here, so that its kernel compiles too
    with_fit = LocalizerConfig(fit=FitConfig(mode=FitMode.on))
    configs = [LocalizerConfig(), with_fit, *(load_localizer_config(p) for p in config_paths)]
    mcl: tuple[Any, Any] | None
    try:
        from histloc_cli.localize.mcl import MclConfig, localize_mcl

        mcl = (MclConfig, localize_mcl)
    except ImportError:  # a histloc without the Monte Carlo baseline
        mcl = None
    counter = _CompileCounter()
    listener = _Forward(counter)
    result = WarmupResult(scenarios=list(scenarios))
    t0 = time.perf_counter()
    numba_event.register("numba:compile", listener)
    try:
        with tempfile.TemporaryDirectory(prefix="histloc-warmup-") as tmp:
            for i, path in enumerate(scenarios):
                run_path = Path(tmp) / f"run{i}.mcap"
                loaded = load_scenario(path)
                if i == 0:  # the hybrid map's build kernels: a build from scratch, the disk cache bypassed
                    for config in (c for c in configs if c is not with_fit):  # the same map as the first
                        build_hybrid_map(load_map(loaded.map_path()), config, use_cache=False)
                write_simulation(simulate(loaded), run_path)
                load_simulation(run_path)
                for j, config in enumerate(configs):
                    loc_path = Path(tmp) / f"loc{i}_{j}.mcap"
                    write_localization(localize(run_path, config=config), loc_path)
                    load_localization(loc_path)
                if mcl is not None:  # the second method (histloc localize --method mcl)
                    mcl_path = Path(tmp) / f"loc{i}_mcl.mcap"
                    write_localization(mcl[1](run_path, config=mcl[0]()), mcl_path)
                    load_localization(mcl_path)
    finally:
        numba_event.unregister("numba:compile", listener)
    result.compiled = counter.compiled
    result.compile_s = counter.seconds
    result.total_s = time.perf_counter() - t0
    return result


class _Forward:
    """A numba event listener (built lazily so that importing this module does not import numba)."""

    def __new__(cls, counter: _CompileCounter) -> Any:
        from numba.core import event as numba_event

        class Listener(numba_event.Listener):
            def on_start(self, event: Any) -> None:
                counter.on_start(event)

            def on_end(self, event: Any) -> None:
                counter.on_end(event)

        return Listener()


def _default_scenarios(root: Path) -> list[Path]:
    return [root / s for s in DEFAULT_SCENARIOS]


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m histloc_cli.warmup [SCENARIO.yaml ...] [--config LOC.yaml ...] [--root DIR]``."""
    parser = argparse.ArgumentParser(
        prog="python -m histloc_cli.warmup",
        description="Compile histloc's numba kernels once (make venv runs this), by replaying shipped "
        "scenarios through simulate and localize.",
    )
    parser.add_argument("scenarios", nargs="*", type=Path, metavar="SCENARIO.yaml",
                        help=f"scenarios to replay (default: {', '.join(DEFAULT_SCENARIOS)} under --root)")
    parser.add_argument("--config", action="append", type=Path, default=[], metavar="LOC.yaml",
                        help="also localize with these localizer settings (repeatable)")
    parser.add_argument("--root", type=Path, default=Path.cwd(), metavar="DIR",
                        help="project root holding scenarios/ (default: the current folder)")
    args = parser.parse_args(argv)
    scenarios = list(args.scenarios) or _default_scenarios(args.root)
    missing = [p for p in scenarios if not p.is_file()]
    if missing:
        print(f"error: {missing[0]}: scenario: file not found (run from the project root or pass --root)",
              file=sys.stderr)
        return 2
    os.environ.setdefault("HISTLOC_COMPILE_NOTICE", "1")
    from histloc_cli import jit
    from histloc_cli.errors import HistlocError

    if os.environ.get(jit.NOTICE_ENV) == "1":
        jit.install_compile_notice()
    try:
        result = warm_up(scenarios, config_paths=args.config)
    except HistlocError as err:
        print(f"error: {err}", file=sys.stderr)
        return err.exit_code
    if result.compiled:
        print(f"warmup: compiled {len(result.compiled)} kernels in {result.compile_s:.1f} s "
              f"({result.total_s:.1f} s in all, {len(scenarios)} scenarios replayed); later runs load them "
              "from numba's cache", file=sys.stderr)
    else:
        print(f"warmup: every kernel was cached already ({result.total_s:.1f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
