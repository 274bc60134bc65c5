"""Options shared by several commands, the progress bar, and small helpers for command bodies.

Everything here is cheap to import (click and the standard library only).
"""

from __future__ import annotations

import os
import stat
import sys
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, TypeVar

import click

from histloc_cli.errors import InputError, OutputError

F = TypeVar("F", bound=Callable[..., Any])

#: Largest seed accepted on the command line (the scenario schema's bound: numpy's PCG64 takes any
#: non-negative integer, the log's metadata stores it as a signed 64-bit decimal).
MAX_SEED = 2**63 - 1

#: Resolution of the progress bar: updates are quantized to 1/PROGRESS_STEPS of the work.
PROGRESS_STEPS = 1000


def output_option(metavar: str, help_text: str) -> Callable[[F], F]:
    """``-o/--output PATH`` (required)."""
    return click.option(
        "-o",
        "--output",
        "output",
        required=True,
        metavar=metavar,
        type=click.Path(path_type=Path),
        help=help_text,
    )


def _check_seed(_ctx: click.Context, _param: click.Parameter, value: int | None) -> int | None:
    if value is not None and value > MAX_SEED:
        raise click.BadParameter(f"must be <= {MAX_SEED} (a signed 64-bit integer), got {value}")
    return value


seed_option = click.option(
    "--seed",
    type=click.IntRange(min=0),
    default=None,
    metavar="N",
    callback=_check_seed,
    help="Random seed (default: the scenario's `seed`). Same scenario + seed = byte-identical log.",
)

config_option = click.option(
    "--config",
    "config_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="LOC.yaml",
    help="Localizer settings (YAML; every parameter the paper leaves open). Default: built-in defaults.",
)

map_option = click.option(
    "--map",
    "map_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    metavar="MAP.yaml",
    help="Localize against this map (map_server .yaml or .world) instead of the log's /map.",
)


def require_file(path: Path, *, what: str) -> Path:
    """``path`` if it is an existing file, else an :class:`InputError` naming it."""
    if path.is_dir():
        raise InputError(f"expected a {what} file, got a folder", file=path)
    if not path.is_file():
        raise InputError(f"{what} file not found", file=path)
    return path


def prepare_output_file(path: Path, *, inputs: Sequence[Path | None] = ()) -> Path:
    """Check that ``path`` can be written as a file (creating its parent folders), then lock it for this
    command (:func:`lock_output`) and remove what killed runs left next to it.

    Refused with one :class:`OutputError` before anything is written: ``path`` is one of ``inputs`` (the
    same file by resolved path or ``os.path.samefile``), exists and is not a regular file (a device node
    such as ``/dev/null``, a FIFO, a socket), or lies in a folder that cannot be written (read-only, full).
    """
    prepare_outputs(files=[path], inputs=_given(inputs))
    return path


def prepare_output_dir(path: Path, *, inputs: Sequence[Path | None] = ()) -> Path:
    """Create output folder ``path`` (and its parents) if needed, after the checks of
    :func:`prepare_outputs`; the folder is locked for this command."""
    prepare_outputs(dirs=[path], inputs=_given(inputs))
    return path


def prepare_outputs(
    *, files: Sequence[Path] = (), dirs: Sequence[Path] = (), inputs: Sequence[Path] = ()
) -> None:
    """Check every output of a (multi-file) command before any is written, then lock them all.

    ``files`` are written as files, ``dirs`` as folders (created here). Every check runs on every output
    first (:func:`check_output`), so ``histloc run -o DIR`` refuses before it writes ``DIR/run.mcap`` when
    ``DIR/report`` cannot be written. Then each output is locked (:func:`lock_output`) and the temporary
    files of killed runs next to it are removed (:func:`remove_stale_temporaries`).
    """
    for f in files:
        check_output(f, inputs=inputs, folder=False)
    for d in dirs:
        check_output(d, inputs=inputs, folder=True)
    for d in dirs:
        _make_dirs(d, file=d)
    for f in files:
        _make_dirs(f.parent if str(f.parent) else Path("."), file=f)
    for out in [*files, *dirs]:
        _probe_writable(out.parent if str(out.parent) else Path("."), file=out)
    for d in dirs:
        _probe_writable(d, file=d)
    for out in [*files, *dirs]:
        lock_output(out)
        remove_stale_temporaries(out)


def prepare_output_dir_checked(path: Path, *, inputs: Sequence[Path | None] = ()) -> None:
    """For ``report -o DIR``: DIR must be new, empty or an earlier report (checked by the report's own
    rule, before anything is read); then locked as :func:`prepare_outputs` does, without creating it."""
    from histloc_cli.evaluate.report import check_out_dir

    given = _given(inputs)
    check_output(path, inputs=given, folder=True)
    check_out_dir(path)
    parent = path.parent if str(path.parent) else Path(".")
    _make_dirs(parent, file=path)
    _probe_writable(parent, file=path)
    lock_output(path)
    remove_stale_temporaries(path)


def prepare_run_outputs(
    folder: Path, files: Sequence[Path], report_dir: Path, *, inputs: Sequence[Path | None] = ()
) -> None:
    """For ``run -o DIR``: every file in DIR and the report folder are checked before the first is
    written (issue 11: ``DIR/run.mcap`` was replaced before ``DIR/report`` was refused)."""
    from histloc_cli.evaluate.report import check_out_dir

    given = _given(inputs)
    check_output(report_dir, inputs=given, folder=True)
    check_out_dir(report_dir)
    prepare_outputs(dirs=[folder], files=files, inputs=given)
    lock_output(report_dir)
    remove_stale_temporaries(report_dir)


#: Files ``histloc regress`` writes into ``--out``.
REGRESS_FILES = ("summary.json", "summary.md", "junit.xml", "execution.json")


def prepare_regress_outputs(out_dir: Path, junit_path: Path | None, *, inputs: Sequence[Path] = ()) -> None:
    """For ``regress``: lock ``--out`` (two regress runs on one folder at once: the second is refused), check
    every output, and remove the previous run's summary and JUnit files, so that a run that dies (a
    crashed in-process case, a kill) never leaves them in place as if they were its own."""
    files = [out_dir / name for name in REGRESS_FILES]
    if junit_path is not None:
        files.append(junit_path)
    prepare_outputs(dirs=[out_dir], files=files, inputs=inputs)
    for f in files:
        try:
            if f.is_file():
                f.unlink()
        except OSError as exc:
            raise OutputError(f"cannot remove the previous run's file: {exc.strerror}", file=f) from None


def _given(paths: Sequence[Path | None]) -> list[Path]:
    return [p for p in paths if p is not None]


def check_output(path: Path, *, inputs: Sequence[Path] = (), folder: bool = False) -> None:
    """Refuse (one :class:`OutputError`) an output that is an input of the same command, or that exists
    and is not what it would replace (a regular file; a folder for ``folder``)."""
    for inp in inputs:
        if _same_path(path, inp):
            raise OutputError(
                f"is also an input of this command ({inp}); refusing to overwrite it, choose another output",
                file=path,
            )
        if folder and _inside(inp, path):
            raise OutputError(
                f"holds the input {inp}, which replacing this folder would delete; choose another output",
                file=path,
            )
    try:
        st = os.stat(path)
    except FileNotFoundError:
        return
    except OSError as exc:
        raise OutputError(f"cannot check the output: {exc.strerror}", file=path) from None
    if folder:
        if not stat.S_ISDIR(st.st_mode):
            what = "an existing file" if stat.S_ISREG(st.st_mode) else _kind(st.st_mode)
            raise OutputError(f"output must be a folder, but this is {what}", file=path)
        return
    if stat.S_ISDIR(st.st_mode):
        raise OutputError("output must be a file name, but this is an existing folder", file=path)
    if not stat.S_ISREG(st.st_mode):
        raise OutputError(
            f"exists and is {_kind(st.st_mode)}, not a regular file; refusing to replace it "
            "(write to a file instead)",
            file=path,
        )


def _kind(mode: int) -> str:
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device node"
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "not a regular file"


def _same_path(a: Path, b: Path) -> bool:
    """Same file: equal resolved paths, or (both existing) ``os.path.samefile`` (hard links, bind mounts)."""
    try:
        if a.resolve() == b.resolve():
            return True
    except (OSError, RuntimeError):
        pass
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def _inside(child: Path, folder: Path) -> bool:
    try:
        return folder.resolve() in child.resolve().parents
    except (OSError, RuntimeError):
        return False


def _make_dirs(folder: Path, *, file: Path) -> None:
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create output folder {folder}: {exc.strerror}", file=file) from None


def _probe_writable(folder: Path, *, file: Path) -> None:
    """Create and remove a temporary file in ``folder``: a read-only or full file system (where root's
    ``os.access`` still says yes) fails here, before anything is written."""
    from histloc_cli.tempnames import temp_prefix

    try:
        fd, tmp = tempfile.mkstemp(prefix=temp_prefix("histloc-probe"), suffix=".tmp", dir=folder)
        os.close(fd)
        os.unlink(tmp)
    except OSError as exc:
        raise OutputError(f"could not write in {folder}: {exc.strerror}", file=file) from None


class _Lock:
    """An exclusive ``fcntl.flock`` on ``.NAME.lock`` next to an output, removed when released."""

    def __init__(self, output: Path) -> None:
        folder = output.parent if str(output.parent) else Path(".")
        self.path = folder / f".{output.name}.lock"
        self.output = output
        self.fd: int | None = None

    def acquire(self) -> None:
        import fcntl

        for _ in range(10):
            try:
                fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
            except OSError as exc:
                raise OutputError(f"cannot create the lock file {self.path}: {exc.strerror}",
                                  file=self.output) from None
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                holder = _read_pid(fd)
                os.close(fd)
                by = f" (pid {holder})" if holder else ""
                raise OutputError(
                    f"another histloc command{by} is writing this output now; wait for it or choose "
                    "another output", file=self.output,
                ) from None
            try:  # the file may have been removed by its last holder between our open and flock
                same = os.fstat(fd).st_ino == os.stat(self.path).st_ino
            except OSError:
                same = False
            if same:
                os.ftruncate(fd, 0)
                os.write(fd, f"{os.getpid()}\n".encode())
                self.fd = fd
                return
            os.close(fd)
        raise OutputError(f"cannot lock {self.path}", file=self.output)

    def release(self) -> None:
        if self.fd is None:
            return
        try:
            os.unlink(self.path)  # while still holding it: a waiter then sees a new inode and retries
        except OSError:
            pass
        os.close(self.fd)
        self.fd = None
        _HELD.pop(_lock_key(self.output), None)


def _read_pid(fd: int) -> int | None:
    try:
        text = os.pread(fd, 32, 0).decode(errors="replace").strip()
        return int(text) if text.isdigit() else None
    except OSError:
        return None


def _lock_key(output: Path) -> str:
    try:
        return str(output.resolve())
    except (OSError, RuntimeError):
        return str(output.absolute())


_HELD: dict[str, _Lock] = {}


def lock_output(output: Path) -> None:
    """Hold an exclusive lock on ``output`` until the command ends (released when the click context
    closes, else at exit): a second histloc writing the same file or folder at the same time gets one
    :class:`OutputError` instead of silently replacing the first one's output."""
    key = _lock_key(output)
    if key in _HELD:
        return
    lock = _Lock(output)
    lock.acquire()
    _HELD[key] = lock
    ctx = click.get_current_context(silent=True)
    if ctx is not None:
        ctx.call_on_close(lock.release)
    else:
        import atexit

        atexit.register(lock.release)


def remove_stale_temporaries(output: Path) -> list[Path]:
    """Remove the temporary siblings of ``output`` that killed runs left (their pid is dead; or, as this
    process holds the output's lock, ones without a pid, such as report folders). A ``.old`` report folder
    left by a run killed while it swapped folders is put back when ``output`` itself is missing. Returns
    what was removed."""
    import shutil

    from histloc_cli.tempnames import stale_temporaries

    removed: list[Path] = []
    held = _lock_key(output) in _HELD
    for tmp in stale_temporaries(output, include_pidless=held):
        try:
            if tmp.name.endswith(".old") and tmp.is_dir() and not output.exists():
                os.replace(tmp, output)
                continue
            if tmp.is_dir() and not tmp.is_symlink():
                shutil.rmtree(tmp)
            else:
                tmp.unlink()
            removed.append(tmp)
        except OSError:
            pass
    return removed


def note(message: str) -> None:
    """One line of information for the user, on stderr (stdout stays free for data)."""
    click.echo(message, err=True)


def progress_wanted() -> bool:
    """A progress bar only on an interactive terminal, never in CI (``CI`` set) or when stderr is piped."""
    if os.environ.get("CI", "").strip().lower() not in ("", "0", "false", "no"):
        return False
    try:
        return sys.stderr.isatty()
    except (AttributeError, ValueError):
        return False


class ProgressBar:
    """Callable passed to the library as ``progress``: ``progress(done, total)`` in any unit of work."""

    def __init__(self, bar: Any) -> None:
        self._bar = bar
        self._shown = 0

    def __call__(self, done: float, total: float | None = None) -> None:
        fraction = float(done) if total is None else (float(done) / float(total) if total else 1.0)
        step = int(round(min(max(fraction, 0.0), 1.0) * PROGRESS_STEPS))
        if step > self._shown:
            self._bar.update(step - self._shown)
            self._shown = step


@contextmanager
def progress_bar(label: str) -> Iterator[ProgressBar | None]:
    """Yield a :class:`ProgressBar` on a terminal, else None (the library then reports nothing)."""
    if not progress_wanted():
        yield None
        return
    with click.progressbar(length=PROGRESS_STEPS, label=label, file=sys.stderr, show_eta=True) as bar:
        yield ProgressBar(bar)


def evaluation_options(func: F) -> F:
    """``--converge-threshold-m``, ``--wrong-threshold-m``, ``--rpe-delta-m`` (report and run).

    Defaults are the evaluation's (``histloc_cli.evaluate.metrics``); repeated here as numbers so that
    ``--help`` imports nothing heavy, and checked equal by the tests.
    """
    func = click.option(
        "--rpe-delta-m", type=float, default=RPE_DELTA_M, show_default=True, metavar="M",
        help="Path length over which the relative (per metre) error is taken.",
    )(func)
    func = click.option(
        "--wrong-threshold-m", type=float, default=WRONG_THRESHOLD_M, show_default=True, metavar="M",
        help="Error above which a localizer that reports itself certain counts as confidently wrong.",
    )(func)
    func = click.option(
        "--converge-threshold-m", type=float, default=CONVERGE_THRESHOLD_M, show_default=True, metavar="M",
        help="Converged: the position error stays below this until the end or the next kidnap.",
    )(func)
    return func


#: Evaluation defaults (mirror ``histloc_cli.evaluate.metrics``; a test keeps them equal).
CONVERGE_THRESHOLD_M = 0.5
WRONG_THRESHOLD_M = 1.0
RPE_DELTA_M = 1.0
