"""The ``histloc`` command group: global options, command registry, errors -> exit codes.

Exit codes (DESIGN.md "Commands"):

====  =====================================================================================
0     success
1     an expectation failed (:class:`~histloc_cli.errors.ExpectationFailed`)
2     bad input or usage: a :class:`~histloc_cli.errors.HistlocError` (one line ``error: ...`` on
      stderr, no traceback unless ``--debug``) or a click usage error
130   interrupted (Ctrl-C), no traceback
143   terminated (SIGTERM): handled like Ctrl-C (temporary files removed, old outputs kept)
141   stdout closed early (``histloc schema | head``): 128 + SIGPIPE, as a C tool killed by it
====  =====================================================================================
"""

from __future__ import annotations

import errno
import os
import signal
import sys
import traceback
import warnings
from typing import Any

import click

from histloc_cli import __version__
from histloc_cli.cli import import_cmd, localize, map_cmd, regress, report, run, schema, simulate, validate
from histloc_cli.errors import HistlocError

EXIT_INTERRUPTED = 130
EXIT_BROKEN_PIPE = 141
EXIT_TERMINATED = 143


class Terminated(KeyboardInterrupt):
    """Raised in the main thread on SIGTERM, so every ``except BaseException`` cleanup (temporary files,
    temporary report folders, worker processes) runs exactly as on Ctrl-C."""


def _on_sigterm(signum: int, frame: Any) -> None:
    del signum, frame
    raise Terminated()


def _os_error_line(exc: OSError) -> str:
    """``PATH: could not write: STRERROR`` (or read), one line."""
    where = f"{exc.filename}: " if exc.filename else ""
    verb = "could not write" if exc.errno in (errno.EROFS, errno.ENOSPC, errno.EDQUOT, errno.EACCES,
                                              errno.EPERM, errno.EFBIG) else "could not read or write"
    return f"{where}{verb}: {exc.strerror or exc}"


class HistlocGroup(click.Group):
    """A click group that turns library errors into one line and an exit code.

    Commands are listed in pipeline order (as added), not alphabetically.
    """

    def list_commands(self, ctx: click.Context) -> list[str]:
        return list(self.commands)

    def invoke(self, ctx: click.Context) -> Any:
        debug = bool(ctx.params.get("debug"))
        try:
            return super().invoke(ctx)
        except HistlocError as err:
            if debug:
                raise
            click.echo(f"error: {err}", err=True)
            ctx.exit(err.exit_code)
        except KeyboardInterrupt as exc:
            if debug:
                traceback.print_exc()
            terminated = isinstance(exc, Terminated)
            click.echo(f"error: {'terminated' if terminated else 'interrupted'}", err=True)
            ctx.exit(EXIT_TERMINATED if terminated else EXIT_INTERRUPTED)
        except BrokenPipeError:
            _silence_stdout()
            ctx.exit(EXIT_BROKEN_PIPE)
        except OSError as exc:  # read-only folder (EROFS), full disk (ENOSPC), ... outside the writers
            if debug:
                raise
            click.echo(f"error: {_os_error_line(exc)}", err=True)
            ctx.exit(2)
        except MemoryError:
            if debug:
                raise
            click.echo("error: out of memory (the input asks for more than this machine has; lower its "
                       "sizes or rates)", err=True)
            ctx.exit(2)
        return None


def _silence_stdout() -> None:
    """After EPIPE, point stdout at /dev/null so the interpreter's final flush does not fail again."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError):
        pass


@click.group(cls=HistlocGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, "--version", prog_name="histloc", message="%(prog)s %(version)s")
@click.option("--debug", is_flag=True, help="Show full tracebacks instead of one-line errors.")
@click.pass_context
def cli(ctx: click.Context, debug: bool) -> None:
    """histloc: histogram-based mobile robot localization (ERK 2005) as a batch evaluation tool.

    \b
    scenario.yaml --simulate--> run.mcap --localize--> loc.mcap --report--> report/
    regress: scenarios x seeds -> pass/fail, JUnit XML

    Exit codes: 0 success, 1 an expectation failed, 2 bad input or usage.
    """
    ctx.ensure_object(dict)
    ctx.obj["debug"] = debug


for _command in (
    simulate.simulate_cmd,
    localize.localize_cmd,
    report.report_cmd,
    run.run_cmd,
    validate.validate_cmd,
    regress.regress_cmd,
    map_cmd.map_group,
    import_cmd.import_group,
    schema.schema_cmd,
):
    cli.add_command(_command)


def _show_warning(
    message: Warning | str,
    category: type[Warning],
    filename: str,
    lineno: int,
    file: Any = None,
    line: str | None = None,
) -> None:
    """Warnings (e.g. a truncated log read in part) as one ``warning: ...`` line, like errors."""
    del category, filename, lineno, file, line
    click.echo(f"warning: {message}", err=True)


def main(argv: list[str] | None = None) -> None:
    """Console entry point (``histloc``); ``argv`` defaults to ``sys.argv[1:]``."""
    warnings.showwarning = _show_warning
    try:
        signal.signal(signal.SIGTERM, _on_sigterm)
    except (ValueError, OSError):  # not the main thread of the main interpreter
        pass
    os.environ.setdefault("HISTLOC_COMPILE_NOTICE", "1")  # jit.CompileNotice: say so when kernels compile
    cli.main(args=argv, prog_name="histloc")
