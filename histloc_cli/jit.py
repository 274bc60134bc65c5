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
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Callable
from pathlib import Path
from typing import Any, TypeVar

import numba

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
