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


# ------------------------------------------------------------------------------- the compile notice


class _FakeEvent:
    def __init__(self, module: str, name: str = "kern") -> None:
        def func() -> None:
            return None

        func.__module__ = module
        func.__name__ = name
        self.data = {"dispatcher": type("D", (), {"py_func": staticmethod(func)})()}


def test_compile_notice_says_once_per_stage_what_compiles() -> None:
    import io

    out = io.StringIO()  # not a terminal: the one line only, no status line, no escape codes
    notice = jit.CompileNotice(out)
    sim = _FakeEvent("histloc_cli.simulate.engine", "_drive")
    notice.on_start(sim)
    notice.on_start(_FakeEvent("numba.np.arrayobj"))  # a callee compiled inside: nested, says nothing
    notice.on_end(None)
    notice.on_end(None)
    notice.on_start(_FakeEvent("histloc_cli.simulate.sonar"))  # the same stage again: no second line
    notice.on_end(None)
    notice.on_start(_FakeEvent("histloc_cli.localize.step_kernels"))
    notice.on_end(None)
    notice.on_start(_FakeEvent("some_other_package.mod"))  # not histloc's: nothing
    notice.on_end(None)
    lines = out.getvalue().splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("histloc: compiling the simulator's kernels once (about ")
    assert lines[1].startswith("histloc: compiling the localizer's kernels once (about ")
    assert "\x1b" not in out.getvalue() and "\r" not in out.getvalue()
    assert notice.announced() == ["histloc_cli.localize", "histloc_cli.simulate"]


def test_the_estimate_counts_only_kernels_not_cached(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(jit, "ENTRY_KERNEL_COMPILE_S", {"histloc_cli.simulate.a.k": 4.0,
                                                        "histloc_cli.simulate.b.k": 2.0,
                                                        "histloc_cli.localize.c.k": 9.0})
    cached = {"histloc_cli.simulate.a.k": True, "histloc_cli.simulate.b.k": False}
    monkeypatch.setattr(jit, "kernel_is_cached", lambda q: cached.get(q))
    assert jit.cold_compile_estimate_s("histloc_cli.simulate") == 2.0
    assert jit.cold_compile_estimate_s("histloc_cli.localize") == 9.0  # unknown state counts as cold


def test_kernel_is_cached_is_none_for_what_is_no_cached_kernel() -> None:
    assert jit.kernel_is_cached("histloc_cli.no_such_module.f") is None
    assert jit.kernel_is_cached("histloc_cli.jit.njit") is None  # a plain function
    table = jit.ENTRY_KERNEL_COMPILE_S
    assert table and all(q.startswith("histloc_cli.") for q in table)


_KERNEL_SCRIPT = """
import sys
sys.path.insert(0, sys.argv[1])
from histloc_cli import jit
jit.STAGE_NAMES["fh_kern"] = "the test's kernels"
jit.install_compile_notice()
import fh_kern
print(fh_kern.twice(3.0))
"""


def test_the_notice_comes_on_a_cold_cache_and_never_on_a_warm_one(tmp_path: Path) -> None:
    """Two fresh processes on one numba cache: the first compiles and says so, the second loads the
    kernel from the cache and prints nothing but its result (numba fires no compile event on a hit)."""
    import subprocess
    import sys

    (tmp_path / "fh_kern.py").write_text(
        "from histloc_cli.jit import njit\n\n\n@njit\ndef twice(x):\n    return 2.0 * x\n"
    )
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "CI": "true"}
    env.pop("NUMBA_DISABLE_JIT", None)
    env.pop(jit.NOTICE_ENV, None)
    argv = [sys.executable, "-c", _KERNEL_SCRIPT, str(tmp_path)]
    runs = [subprocess.run(argv, env=env, capture_output=True, text=True, check=True) for _ in range(2)]
    assert [r.stdout.strip() for r in runs] == ["6.0", "6.0"]
    assert runs[0].stderr.startswith("histloc: compiling the test's kernels once (about ")
    assert runs[1].stderr == ""


def test_warmup_reports_a_missing_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from histloc_cli import warmup

    assert warmup.main(["--root", str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: ") and "smoke.yaml: scenario: file not found" in err[0]
