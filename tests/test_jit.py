"""jit.py's guard against numba's per-file cache check (a caller kernel keeping an edited callee's code)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from histloc_cli import jit


def _tree(tmp_path: Path) -> tuple[Path, Path, Path]:
    pkg = tmp_path / "pkg"
    (pkg / "__pycache__").mkdir(parents=True)
    kernel = pkg / "kern.py"
    kernel.write_text("from histloc_cli.jit import njit\n")
    plain = pkg / "plain.py"
    plain.write_text("x = 1\n")
    cached = pkg / "__pycache__" / "kern.f-10.py311.nbi"
    return kernel, plain, cached


def _touch_later(path: Path, text: str) -> None:
    st = path.stat()
    path.write_text(text)
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns + 10**9))


def test_cached_kernels_are_dropped_only_when_a_kernel_module_changes(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    kernel, plain, cached = _tree(tmp_path)
    monkeypatch.setattr(jit, "_PACKAGE", tmp_path / "pkg")
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.delenv("NUMBA_DISABLE_JIT", raising=False)
    jit._drop_stale_caches()  # first run: no stamp yet, whatever is cached is of unknown age
    cached.write_bytes(b"machine code")
    jit._drop_stale_caches()
    assert cached.exists()  # nothing changed
    _touch_later(plain, "x = 2\n")
    jit._drop_stale_caches()
    assert cached.exists()  # a module without kernels changed
    _touch_later(kernel, "from histloc_cli.jit import njit\n# edited\n")
    jit._drop_stale_caches()
    assert not cached.exists()  # a kernel module changed: every cached kernel goes


def test_a_separate_numba_cache_dir_is_left_alone(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    kernel, _plain, cached = _tree(tmp_path)
    monkeypatch.setattr(jit, "_PACKAGE", tmp_path / "pkg")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "elsewhere"))
    cached.write_bytes(b"machine code")
    _touch_later(kernel, "from histloc_cli.jit import njit\n# edited\n")
    jit._drop_stale_caches()
    assert cached.exists() and not (tmp_path / "pkg" / "__pycache__" / "numba_sources.txt").exists()
