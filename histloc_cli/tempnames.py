"""Names of the temporary files and folders histloc writes outputs through, and whose they are.

Every output is written to a temporary sibling and renamed into place (DESIGN.md, "Commands"). The
temporary name carries the writer's process id, ``.NAME.PID.RANDOM.tmp``, so that a later run can tell
the leftovers of a killed run (SIGKILL, power loss: its pid no longer lives) from the files of a run that
is still writing, and remove only the former (:func:`stale_temporaries`). Standard library only, cheap
to import.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

#: ``.NAME.PID.RANDOM.tmp`` (files, from :func:`temp_prefix`) and ``.NAME.RANDOM.tmp`` / ``.old``
#: (folders of older writers without a pid, e.g. report folders).
_TEMP_RE = re.compile(r"^\.(?P<name>.+?)\.(?:(?P<pid>\d+)\.)?(?P<rand>[A-Za-z0-9_]+)\.(?P<kind>tmp|old)$")


def temp_prefix(name: str) -> str:
    """``tempfile.mkstemp`` / ``mkdtemp`` prefix for a temporary sibling of output ``name`` (add
    ``suffix=".tmp"``): ``.NAME.PID.``."""
    return f".{name}.{os.getpid()}."


def pid_alive(pid: int) -> bool:
    """Whether process ``pid`` exists (on this host); a pid we may not signal exists too."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    except OSError:
        return False
    return True


def temp_owner(entry_name: str, output_name: str) -> tuple[bool, int | None]:
    """Whether ``entry_name`` is a temporary sibling of ``output_name``, and the pid it carries (None for
    names without one)."""
    m = _TEMP_RE.match(entry_name)
    if m is None or m.group("name") != output_name:
        return False, None
    pid = m.group("pid")
    return True, int(pid) if pid is not None else None


def stale_temporaries(output: Path, *, include_pidless: bool) -> list[Path]:
    """Temporary siblings of ``output`` left by runs that are gone: those whose pid is dead, and (when
    ``include_pidless``: the caller holds the output's lock, so no other histloc writes it) those
    without a pid. The own process's are never listed."""
    folder = output.parent if str(output.parent) else Path(".")
    out: list[Path] = []
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return out
    me = os.getpid()
    for entry in entries:
        ours, pid = temp_owner(entry.name, output.name)
        if not ours:
            continue
        if pid is None:
            if include_pidless:
                out.append(Path(entry.path))
        elif pid != me and not pid_alive(pid):
            out.append(Path(entry.path))
    return sorted(out)
