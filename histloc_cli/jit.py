"""JIT options for every numba kernel, in one place.

Kernels are decorated with :func:`njit` (serial) or :func:`njit_parallel`. ``cache=True`` stores the
machine code next to the source (``__pycache__``), so only the first run pays for compilation.
``fastmath`` stays off: results must be bit-identical between runs and match the naive twins.
:func:`njit_leaf` compiles small per-element kernels that other kernels call in their inner loops
(one ray, one cell) without reference counting. Set ``NUMBA_DISABLE_JIT=1`` to run every kernel as plain
Python (coverage, debugging).

Numba checks a cached kernel only against its own source file: a kernel that calls a kernel of another
module keeps the old machine code of the callee after the callee's module was edited. On import, this
module therefore compares a fingerprint of every kernel module (name, size, mtime) with the one stored
beside the cache and drops the package's cached kernels when it changed (:func:`_drop_stale_caches`).

A fresh install compiles every kernel once (on the project's 2-core VM, 2026-12-16, nearly idle:
simulator 11 s, localizer 34 s, of which 7 s was numba's ``np.partition``, since replaced by
:func:`histloc_cli.localize.order_stat.kth_smallest`; three times as long under a load of 6). So
that this is never a silent minute, the command-line entry point sets ``HISTLOC_COMPILE_NOTICE=1``
and :class:`CompileNotice` then prints one line on stderr when numba actually starts compiling a
stage's kernels (a cache miss: numba fires its ``numba:compile`` event only then, so a warm run
prints nothing), with a live status line on a terminal. ``python -m histloc_cli.warmup`` (run by
``make venv``) compiles them ahead of time.
"""

from __future__ import annotations

import hashlib
import os
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO, TypeVar

import numba
from numba.core import event as numba_event

F = TypeVar("F", bound=Callable[..., Any])

_PACKAGE = Path(__file__).resolve().parent

JIT_OPTIONS: dict[str, Any] = {"cache": True, "nogil": True, "fastmath": False, "error_model": "numpy"}


def njit(func: F) -> F:
    """Compile ``func`` as a serial nopython kernel with the project's options."""
    return numba.njit(**JIT_OPTIONS)(func)


def njit_parallel(func: F) -> F:
    """Compile ``func`` as a parallel nopython kernel (use ``numba.prange`` inside)."""
    return numba.njit(parallel=True, **JIT_OPTIONS)(func)


def njit_leaf(func: F) -> F:
    """Compile ``func`` as a serial nopython kernel *without* reference counting (numba's ``_nrt=False``).

    Only for leaf kernels that read or write the arrays passed in and create no arrays (no allocation, no
    views): their callers own the arrays. Numba otherwise increments and decrements the reference count of
    every array argument on every call, two atomic operations: for the ray caster, which is called once
    per ray, dropping them saved about 7 ns of 55 ns per ray (bench/bench_raycast.py, 0.25 m rays)."""
    if not _nrt_option_known():  # a numba without the private option: plain njit, same results, ~10 % slower
        return njit(func)
    options: dict[str, Any] = {"_nrt": False, **JIT_OPTIONS}  # private option, absent from numba's stubs
    return numba.njit(**options)(func)


def _nrt_option_known() -> bool:
    """Whether this numba's CPU target still has the private ``_nrt`` option (0.59 to 0.68 do)."""
    try:
        from numba.core.cpu import CPUTargetOptions
    except ImportError:
        return False
    return hasattr(CPUTargetOptions, "_nrt")


def _kernel_modules() -> list[Path]:
    """The package's source files that define numba kernels (they import this module)."""
    found = []
    for path in sorted(_PACKAGE.rglob("*.py")):
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError):
            continue
        if "histloc_cli.jit import" in text or path.name == "jit.py":
            found.append(path)
    return found


def _fingerprint(paths: list[Path]) -> str:
    h = hashlib.sha256()
    for path in paths:
        st = path.stat()
        h.update(f"{path.relative_to(_PACKAGE)}:{st.st_size}:{st.st_mtime_ns}\n".encode())
    return h.hexdigest()


def _drop_stale_caches() -> None:
    """Delete the package's cached kernels (``*.nbi``, ``*.nbc``) when any kernel module changed since they
    were written, so no kernel runs with an edited callee's old code. The stamp beside the cache holds a
    fingerprint of all source files (a cheap stat of each: the usual case, nothing changed, costs ~0.3 ms)
    and one of the kernel modules (read only when the first differs). Nothing happens when the cache lives
    elsewhere (``NUMBA_CACHE_DIR``) or cannot be written; a failure here only costs a recompilation."""
    if os.environ.get("NUMBA_CACHE_DIR") or os.environ.get("NUMBA_DISABLE_JIT") == "1":
        return
    stamp = _PACKAGE / "__pycache__" / "numba_sources.txt"
    try:
        every = _fingerprint(sorted(_PACKAGE.rglob("*.py")))
        old = stamp.read_text().split() if stamp.is_file() else []
        if old[:1] == [every]:
            return
        kernels = _fingerprint(_kernel_modules())
        if old[1:2] != [kernels]:
            for cached in list(_PACKAGE.rglob("__pycache__/*.nb[ic]")):
                cached.unlink(missing_ok=True)
        stamp.parent.mkdir(exist_ok=True)
        tmp = stamp.with_suffix(f".tmp{os.getpid()}")
        tmp.write_text(f"{every}\n{kernels}\n")
        tmp.replace(stamp)
    except OSError:
        pass


_drop_stale_caches()

#: What each stage's kernels are called in the compile notice, by module prefix.
STAGE_NAMES: dict[str, str] = {
    "histloc_cli.simulate": "the simulator's kernels",
    "histloc_cli.localize": "the localizer's kernels",
    "histloc_cli.log": "the log reader's kernels",
}

#: Cold-cache compile time [s] of each kernel a command calls from Python (callees included, in the
#: order a paper_office run first calls them), measured with numba's ``numba:compile`` events on the
#: project's 2-core VM while it was otherwise idle, numba 0.68.1, 2026-12-16 (bench/bench_compile.py
#: repeats it; under a load of 6 on 2 cores the same compile took 3x as long). Only the estimate in
#: the notice uses them; a kernel missing here adds nothing to it.
ENTRY_KERNEL_COMPILE_S: dict[str, float] = {
    "histloc_cli.simulate.engine._drive": 4.4,
    "histloc_cli.simulate.sonar._fire_sonars_serial": 1.7,
    "histloc_cli.distance.squared_distance_transform": 0.8,
    "histloc_cli.simulate.navigation._label_components": 0.5,
    "histloc_cli.simulate.world._body_overlaps": 0.4,
    "histloc_cli.simulate.compass._compass_headings": 0.3,
    "histloc_cli.simulate.motion._wrap_angle": 0.1,
    "histloc_cli.log.container._copy_segments_kernel": 2.2,
    "histloc_cli.log.container._scan_records_kernel": 0.3,
    "histloc_cli.localize.step_kernels.tracking_step": 11.0,
    "histloc_cli.localize.hypotheses._select_candidates": 3.1,  # 9.8 s with np.partition (order_stat.py)
    "histloc_cli.localize.hybrid_map._clear_lattice": 0.2,
    "histloc_cli.localize.hybrid_map._node_histograms": 1.6,
    "histloc_cli.localize.step_kernels.global_match": 4.4,
    "histloc_cli.localize.step_kernels.observe": 2.5,
    "histloc_cli.localize.step_kernels.search_step": 1.7,
    "histloc_cli.localize.step_kernels.map_reference_polar": 1.6,
    "histloc_cli.localize.step_kernels.belief_quantize": 0.5,
    "histloc_cli.localize.step_kernels.matching_orientation": 0.4,
    "histloc_cli.localize.step_kernels.weighted_histograms": 0.4,
    "histloc_cli.localize.hypotheses._merge": 0.3,
    "histloc_cli.localize.step_kernels.belief_add_hypotheses": 0.2,
    "histloc_cli.localize.step_kernels.best_far_node": 0.2,
    "histloc_cli.localize.ovt._ovt_tables": 0.2,
}

NOTICE_ENV = "HISTLOC_COMPILE_NOTICE"


def kernel_is_cached(qualname: str) -> bool | None:
    """Whether numba's disk cache holds a fresh entry (same source stamp, same numba) for the kernel
    ``module.function``; None when the module is not imported or the object is not a cached kernel.
    Reads one small index file (numba's private ``IndexDataCacheFile``; any failure counts as unknown)."""
    module_name, _, name = qualname.rpartition(".")
    module = sys.modules.get(module_name)
    dispatcher = getattr(module, name, None) if module is not None else None
    cache = getattr(dispatcher, "_cache", None)
    try:
        return bool(cache._cache_file._load_index())  # type: ignore[union-attr]
    except Exception:  # noqa: BLE001 - an estimate only
        return None


def cold_compile_estimate_s(stage_prefix: str) -> float:
    """Seconds the kernels of a stage still to be compiled take, from :data:`ENTRY_KERNEL_COMPILE_S`
    (a kernel of an imported module whose cache entry is missing or stale counts; unknown ones too)."""
    total = 0.0
    for qualname, seconds in ENTRY_KERNEL_COMPILE_S.items():
        if qualname.startswith(stage_prefix + ".") and kernel_is_cached(qualname) is not True:
            total += seconds
    return total


def _terminal_wanted(stream: TextIO) -> bool:
    """A live status line only on an interactive terminal, never in CI (the CLI's progress rule)."""
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        return False
    try:
        return stream.isatty()
    except (AttributeError, ValueError):
        return False


class CompileNotice(numba_event.Listener):
    """Says on ``stream`` (stderr) when numba compiles histloc's kernels, so no first run is silent.

    Numba fires ``numba:compile`` only on a cache miss, and nests the events of the callees a kernel
    compiles. On the first outermost compile of a stage (:data:`STAGE_NAMES`) in this process, one
    line: ``histloc: compiling the localizer's kernels once (about 34 s) ...``. On a terminal a status
    line below it names the kernel being compiled and the seconds so far (a ticker thread: numba
    releases the GIL while LLVM works), erased when that kernel is done. Nothing on a warm run."""

    def __init__(self, stream: TextIO | None = None, *, tick_s: float = 0.5) -> None:
        self._stream = stream
        self._tick_s = tick_s
        self._depth = 0
        self._announced: set[str] = set()
        self._current = ""
        self._started = 0.0
        self._count: dict[str, int] = {}
        self._lock = threading.Lock()
        self._wake = threading.Event()
        self._ticker: threading.Thread | None = None

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def announced(self) -> list[str]:
        """The stages announced so far (module prefixes), for tests."""
        return sorted(self._announced)

    def on_start(self, event: Any) -> None:
        self._depth += 1
        if self._depth != 1:
            return
        dispatcher = event.data.get("dispatcher")
        func = getattr(dispatcher, "py_func", None)
        module = getattr(func, "__module__", "") or ""
        stage = next((p for p in STAGE_NAMES if module == p or module.startswith(p + ".")), None)
        if stage is None:
            return
        if stage not in self._announced:
            self._announced.add(stage)
            estimate_s = max(1.0, cold_compile_estimate_s(stage))
            self._write(f"histloc: compiling {STAGE_NAMES[stage]} once (about {estimate_s:.0f} s; "
                        f"later runs load them from the cache) ...\n", clear=True)
        self._count[stage] = self._count.get(stage, 0) + 1
        if _terminal_wanted(self.stream):
            with self._lock:
                self._current = f"{getattr(func, '__name__', '?')} (kernel {self._count[stage]})"
                self._started = time.monotonic()
            self._ensure_ticker()
            self._wake.set()

    def on_end(self, event: Any) -> None:
        del event
        self._depth = max(0, self._depth - 1)
        if self._depth == 0 and self._current:
            with self._lock:
                self._current = ""
                self._write("", clear=True)

    def _ensure_ticker(self) -> None:
        if self._ticker is None or not self._ticker.is_alive():
            self._ticker = threading.Thread(target=self._tick, name="histloc-compile-notice", daemon=True)
            self._ticker.start()

    def _tick(self) -> None:
        while True:
            self._wake.wait(self._tick_s)
            self._wake.clear()
            with self._lock:
                if not self._current:
                    return
                self._write(f"  compiling {self._current}: {time.monotonic() - self._started:.0f} s",
                            clear=True)

    def _write(self, text: str, *, clear: bool) -> None:
        stream = self.stream
        prefix = "\r\x1b[K" if clear and _terminal_wanted(stream) else ""
        if not prefix and not text:
            return
        try:
            stream.write(prefix + text)
            stream.flush()
        except (OSError, ValueError):
            pass


_NOTICE: CompileNotice | None = None


def install_compile_notice(stream: TextIO | None = None) -> CompileNotice:
    """Register (once per process) the :class:`CompileNotice` listener with numba."""
    global _NOTICE
    if _NOTICE is None:
        _NOTICE = CompileNotice(stream)
        numba_event.register("numba:compile", _NOTICE)
    return _NOTICE


if os.environ.get(NOTICE_ENV) == "1" and os.environ.get("NUMBA_DISABLE_JIT") != "1":
    install_compile_notice()
