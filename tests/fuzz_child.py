"""Child process of the fuzz suite (``tests/test_fuzz.py``): runs many CLI cases in ONE interpreter.

Protocol: one JSON object per line on stdin, ``{"id": N, "argv": [...]}``; for each, one JSON line on the
original stdout, ``{"id": N, "exit": CODE, "stderr": TEXT, "traceback": TEXT}``, after the case ran
through the real command group in process (``click.testing.CliRunner``: same code path as ``histloc``,
warnings shown as ``warning:`` lines). File descriptor 1 is pointed at stderr, so nothing else a case
prints can corrupt the protocol. A case that kills this process (a segfault in a compiled kernel) is
seen by the parent as the end of the stream: it records that case and starts a new child for the rest.
"""

from __future__ import annotations

import json
import os
import sys
import traceback
import warnings


def main() -> None:
    protocol = os.fdopen(os.dup(1), "w", buffering=1)
    os.dup2(2, 1)  # anything written to fd 1 (C code, stray prints) goes to stderr instead
    from click.testing import CliRunner

    from histloc_cli.cli.main import _show_warning, cli

    warnings.showwarning = _show_warning
    warnings.simplefilter("always")
    runner = CliRunner()
    protocol.write(json.dumps({"ready": True}) + "\n")
    for line in sys.stdin:
        case = json.loads(line)
        tb = ""
        try:
            result = runner.invoke(cli, case["argv"], catch_exceptions=True)
            code = result.exit_code
            stderr = result.stderr
            if result.exception is not None and not isinstance(result.exception, SystemExit):
                tb = "".join(traceback.format_exception(*result.exc_info)) if result.exc_info else repr(
                    result.exception
                )
        except BaseException as exc:  # the runner itself failed: report it as this case's traceback
            code, stderr, tb = -1, "", "".join(traceback.format_exception(exc))
        protocol.write(json.dumps({"id": case["id"], "exit": code, "stderr": stderr, "traceback": tb}) + "\n")


if __name__ == "__main__":
    main()
