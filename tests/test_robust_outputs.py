"""Issue 11, outputs and faults: never destroy an input or a device, refuse before writing, lock, clean up
after a killed run, SIGTERM like SIGINT, a full or read-only disk as one line, ``--timeout`` in process."""

from __future__ import annotations

import errno
import fcntl
import hashlib
import os
import signal
import stat
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner
from conftest import DATA_DIR, REPO_ROOT, SCENARIO_DIR

from histloc_cli.cli.main import EXIT_TERMINATED, cli


def _sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _one_error(stderr: str) -> str:
    lines = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in stderr, stderr
    return lines[0]


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("robust_outputs")
    text = (SCENARIO_DIR / "smoke.yaml").read_text()
    text = text.replace("../data/smoke.world", str(DATA_DIR / "smoke.world"))
    scenario = folder / "short.yaml"
    scenario.write_text(text.replace("duration_s: 45", "duration_s: 8"))
    run = folder / "run.mcap"
    result = CliRunner().invoke(cli, ["simulate", str(scenario), "-o", str(run)])
    assert result.exit_code == 0, result.stderr
    return {"scenario": scenario, "run": run, "folder": folder}


def _invoke(*args: str) -> Any:
    return CliRunner().invoke(cli, list(args))


# ------------------------------------------------------------------------------------ inputs, devices


def test_output_equal_to_an_input_is_refused(files: dict[str, Path], tmp_path: Path) -> None:
    run, scenario = files["run"], files["scenario"]
    before = (_sha(run), _sha(scenario))
    for args in (
        ("localize", str(run), "-o", str(run)),
        ("simulate", str(scenario), "-o", str(scenario)),
        ("localize", str(run), "-o", str(run.parent / "." / run.name)),  # another spelling
    ):
        result = _invoke(*args)
        assert result.exit_code == 2 and "is also an input of this command" in _one_error(result.stderr)
    hard = tmp_path / "hard.mcap"
    os.link(run, hard)
    soft = tmp_path / "soft.mcap"
    soft.symlink_to(run)
    for out in (hard, soft):
        result = _invoke("localize", str(run), "-o", str(out))
        assert result.exit_code == 2 and "is also an input" in _one_error(result.stderr)
    assert (_sha(run), _sha(scenario)) == before


def test_device_and_fifo_are_never_replaced(files: dict[str, Path], tmp_path: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    for out, kind in ((Path("/dev/null"), "a device node"), (fifo, "a FIFO")):
        result = _invoke("simulate", str(files["scenario"]), "-o", str(out))
        assert result.exit_code == 2, result.stderr
        assert f"exists and is {kind}" in _one_error(result.stderr)
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode) and stat.S_ISFIFO(os.stat(fifo).st_mode)
    result = _invoke("schema", "-o", "/dev/null")
    assert result.exit_code == 2 and stat.S_ISCHR(os.stat("/dev/null").st_mode)


def test_run_refuses_before_writing_anything(files: dict[str, Path], tmp_path: Path) -> None:
    """``run -o DIR`` replaced DIR/run.mcap and DIR/loc.mcap, then refused DIR/report."""
    out = tmp_path / "out"
    (out / "report").mkdir(parents=True)
    (out / "report" / "thesis.tex").write_text("mine")
    (out / "run.mcap").write_bytes(b"old run")
    result = _invoke("run", str(files["scenario"]), "-o", str(out))
    assert result.exit_code == 2 and "not a histloc report directory" in _one_error(result.stderr)
    assert (out / "run.mcap").read_bytes() == b"old run" and not (out / "loc.mcap").exists()
    assert sorted(p.name for p in out.iterdir()) == ["report", "run.mcap"]


def test_report_folder_holding_an_input_is_refused(files: dict[str, Path], tmp_path: Path) -> None:
    folder = tmp_path / "rep"
    folder.mkdir()
    run = folder / "metrics.json"  # an input inside the folder that replacing the report would delete
    run.write_bytes(files["run"].read_bytes())
    result = _invoke("report", str(run), str(run), "-o", str(folder))
    assert result.exit_code == 2 and "holds the input" in _one_error(result.stderr)
    assert run.is_file()


# ---------------------------------------------------------------------------------------------- locks


def test_a_locked_output_is_refused(files: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    lock = tmp_path / ".run.mcap.lock"
    fd = os.open(lock, os.O_RDWR | os.O_CREAT)
    try:
        os.write(fd, b"4242\n")
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        result = _invoke("simulate", str(files["scenario"]), "-o", str(out))
        assert result.exit_code == 2
        assert "another histloc command (pid 4242) is writing this output now" in _one_error(result.stderr)
        assert not out.exists()
        regress_out = tmp_path / "regress"
        regress_out.mkdir()
        rfd = os.open(tmp_path / ".regress.lock", os.O_RDWR | os.O_CREAT)
        fcntl.flock(rfd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        result = _invoke("regress", str(files["scenario"]), "--out", str(regress_out), "--no-cache")
        os.close(rfd)
        assert result.exit_code == 2 and "another histloc command" in _one_error(result.stderr)
    finally:
        os.close(fd)
    # the next command takes the (now free) lock, and removes it when done: nothing is left beside the output
    (tmp_path / ".regress.lock").unlink()
    result = _invoke("simulate", str(files["scenario"]), "-o", str(out))
    assert result.exit_code == 0, result.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["regress", "run.mcap"]


def _dead_pid() -> int:
    proc = subprocess.Popen([sys.executable, "-c", "pass"])
    proc.wait()
    return proc.pid


def test_stale_temporaries_of_a_killed_run_are_removed(files: dict[str, Path], tmp_path: Path) -> None:
    dead = _dead_pid()
    stale = tmp_path / f".run.mcap.{dead}.x1y2z3.tmp"
    stale.write_bytes(b"x" * 1000)
    live = tmp_path / f".run.mcap.{os.getppid()}.a1b2c3.tmp"  # a process that lives: not touched
    live.write_bytes(b"y")
    other = tmp_path / f".other.mcap.{dead}.q.tmp"  # another output's: not touched
    other.write_bytes(b"z")
    result = _invoke("simulate", str(files["scenario"]), "-o", str(tmp_path / "run.mcap"))
    assert result.exit_code == 0, result.stderr
    assert not stale.exists() and live.exists() and other.exists()


def test_stale_report_folders_are_removed_or_restored(files: dict[str, Path], tmp_path: Path) -> None:
    from histloc_cli.cli import options

    rep = tmp_path / "rep"
    tmp_dir = tmp_path / ".rep.k2j3h4.tmp"
    (tmp_dir / "figures").mkdir(parents=True)
    old = tmp_path / ".rep.m5n6b7.old"
    old.mkdir()
    (old / "metrics.json").write_text("{}")
    options.lock_output(rep)
    try:
        removed = options.remove_stale_temporaries(rep)
    finally:
        options._HELD[options._lock_key(rep)].release()
    assert removed == [tmp_dir] and not tmp_dir.exists()
    assert (rep / "metrics.json").read_text() == "{}" and not old.exists()  # the old report is back


# ---------------------------------------------------------------------------------- signals and disks


def test_sigterm_is_handled_like_sigint(files: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"previous")
    marker = tmp_path / "started"
    code = (
        "import pathlib, time\n"
        "import histloc_cli.simulate as s\n"
        "def slow(*a, **k):\n"
        f"    pathlib.Path({str(marker)!r}).write_text('x')\n"
        "    time.sleep(60)\n"
        "s.simulate = slow\n"
        "from histloc_cli.cli.main import main\n"
        f"main(['simulate', {str(files['scenario'])!r}, '-o', {str(out)!r}])\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stderr=subprocess.PIPE, text=True, cwd=REPO_ROOT)
    deadline = time.monotonic() + 60
    while not marker.exists() and time.monotonic() < deadline and proc.poll() is None:
        time.sleep(0.05)
    proc.send_signal(signal.SIGTERM)
    _, stderr = proc.communicate(timeout=60)
    assert proc.returncode == EXIT_TERMINATED == 143, stderr
    assert stderr.strip().splitlines()[-1] == "error: terminated"
    assert out.read_bytes() == b"previous"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap", "started"]  # no temp, no lock


class _FullDisk:
    """A file object whose writes fail as on a full disk."""

    def __init__(self, fh: Any) -> None:
        self._fh = fh

    def write(self, _data: Any) -> int:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __enter__(self) -> _FullDisk:
        return self

    def __exit__(self, *exc: object) -> None:
        self._fh.close()

    def fileno(self) -> int:
        return int(self._fh.fileno())


def test_full_disk_is_one_line_and_keeps_the_old_file(files: dict[str, Path], tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run.mcap"
    out.write_bytes(b"previous")
    real_fdopen = os.fdopen
    monkeypatch.setattr(os, "fdopen", lambda fd, *a, **k: _FullDisk(real_fdopen(fd, *a, **k)))
    result = _invoke("simulate", str(files["scenario"]), "-o", str(out))
    monkeypatch.undo()
    assert result.exit_code == 2
    assert _one_error(result.stderr) == f"error: {out}: could not write: No space left on device"
    assert out.read_bytes() == b"previous" and [p.name for p in tmp_path.iterdir()] == ["run.mcap"]
    monkeypatch.setattr(os, "fdopen", lambda fd, *a, **k: _FullDisk(real_fdopen(fd, *a, **k)))
    result = _invoke("schema", "-o", str(tmp_path / "schema.json"))
    monkeypatch.undo()
    assert result.exit_code == 2 and "could not write: No space left on device" in _one_error(result.stderr)


def test_read_only_folder_is_refused_before_work(files: dict[str, Path], tmp_path: Path,
                                                 monkeypatch: pytest.MonkeyPatch) -> None:
    import tempfile

    def read_only(*_a: object, **_k: object) -> Any:
        raise OSError(errno.EROFS, os.strerror(errno.EROFS))

    monkeypatch.setattr(tempfile, "mkstemp", read_only)
    for args in (("simulate", str(files["scenario"]), "-o", str(tmp_path / "r.mcap")),
                 ("localize", str(files["run"]), "-o", str(tmp_path / "l.mcap")),
                 ("schema", "-o", str(tmp_path / "s.json"))):
        result = _invoke(*args)
        assert result.exit_code == 2, result.stderr
        assert f"could not write in {tmp_path}: Read-only file system" in _one_error(result.stderr)


def test_os_and_memory_errors_elsewhere_are_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    def boom(exc: BaseException) -> Any:
        def raiser(*_a: object, **_k: object) -> Any:
            raise exc
        return raiser

    monkeypatch.setattr("histloc_cli.scenario.scenario_json_schema",
                        boom(OSError(errno.EROFS, "Read-only file system", "/x/y.json")))
    result = _invoke("schema")
    assert result.exit_code == 2
    assert result.stderr == "error: /x/y.json: could not write: Read-only file system\n"
    monkeypatch.setattr("histloc_cli.scenario.scenario_json_schema", boom(MemoryError()))
    result = _invoke("schema")
    assert result.exit_code == 2 and _one_error(result.stderr).startswith("error: out of memory")


# ---------------------------------------------------------------------------------------------- regress


def _slow_case(spec: Any) -> dict[str, Any]:
    if spec.seed == 1:
        time.sleep(30)
    return {"seed": spec.seed}


def test_timeout_with_workers_0() -> None:
    """``--timeout`` was ignored with ``--workers 0``: the in-process executor honours it now."""
    from histloc_cli.batch.case import CaseSpec, CaseStatus
    from histloc_cli.batch.executors import SerialExecutor

    specs = [CaseSpec("s", "/s.yaml", "", seed) for seed in (0, 1, 2)]
    start = time.monotonic()
    with SerialExecutor(_slow_case, case_timeout_s=0.5) as ex:
        outcomes = list(ex.run(specs))
    assert time.monotonic() - start < 20
    assert [o.status for o in outcomes] == [CaseStatus.ok, CaseStatus.timeout, CaseStatus.ok]
    assert "longer than 0.5 s" in (outcomes[1].error or "")
    assert signal.getitimer(signal.ITIMER_REAL) == (0.0, 0.0)


def test_regress_never_leaves_the_previous_junit_as_current(files: dict[str, Path], tmp_path: Path,
                                                          monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "regress"
    out.mkdir()
    for name in ("junit.xml", "summary.json", "summary.md"):
        (out / name).write_text("from the previous run")
    junit = tmp_path / "ci.xml"
    junit.write_text("from the previous run")

    def dies(*_a: object, **_k: object) -> Any:
        raise KeyboardInterrupt()

    monkeypatch.setattr("histloc_cli.batch.regress.regress", dies)
    result = _invoke("regress", str(files["scenario"]), "--out", str(out), "--junit", str(junit),
                     "--workers", "0")
    assert result.exit_code == 130
    assert list(out.iterdir()) == [] and not junit.exists()
