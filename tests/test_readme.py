"""Every command in the README runs as typed, in order, on a copy of the project (issue 12).

The README's ```` ```sh ```` blocks are extracted and run one after the other with bash in a temporary
copy of ``scenarios/``, ``data/`` and ``README.md`` (what a fresh clone has beside the package), so
each command finds the files the commands before it wrote. Left out, each for a stated reason:

* ``make ...`` lines: they install the virtualenv and run this very suite (CI runs them itself);
* lines with ``--scheduler``: they need a Dask cluster;
* lines whose comment says what they need that a clone does not have: ``# needs: your own ROS 1 bag``.

Two overrides keep the run short, applied to the command text before it runs (the commands stay as
typed otherwise, :data:`OVERRIDES`): ``--seeds N`` becomes ``--seeds 1`` (10 or 20 seeds per scenario
take minutes; one seed takes the same code path), and ``histloc regress`` without scenarios (every
shipped scenario: about two minutes of CPU for one seed each, 12 scenarios on 2026-12-16) gets the smoke
and kidnapping scenarios. ``make regress`` runs the full set.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"

#: (pattern, replacement) applied to each command line before it runs; see the module docstring.
OVERRIDES: tuple[tuple[str, str], ...] = (
    (r"--seeds\s+\d+", "--seeds 1"),
    (r"^histloc regress (?=--)", "histloc regress scenarios/smoke.yaml scenarios/kidnapping.yaml "),
)


def sh_blocks(text: str) -> list[list[str]]:
    """The commands of every ```` ```sh ```` block, in order: blank and comment-only lines dropped, lines
    continued with a backslash joined into one command."""
    blocks: list[list[str]] = []
    current: list[str] | None = None
    for line in text.splitlines():
        stripped = line.strip()
        if current is None:
            if stripped.startswith("```sh"):
                current = []
            continue
        if stripped.startswith("```"):
            blocks.append(current)
            current = None
            continue
        if current and current[-1].endswith("\\"):  # a continued line: one command
            current[-1] = current[-1][:-1].rstrip() + " " + stripped
        elif stripped and not stripped.startswith("#"):
            current.append(stripped)
    return blocks


def skip_reason(command: str) -> str | None:
    """Why a README command is not run here, or None to run it."""
    if command.startswith("make "):
        return "installs the virtualenv / runs this test suite"
    if "--scheduler" in command:
        return "needs a Dask cluster"
    marker = re.search(r"#\s*needs[: ]\s*(.+)$", command)
    if marker:  # the README says so to its reader too, e.g. "# needs: your own ROS 1 bag"
        return "needs " + marker.group(1).strip()
    return None


def prepared(command: str) -> str:
    for pattern, replacement in OVERRIDES:
        command = re.sub(pattern, replacement, command)
    return command


def test_sh_blocks_are_found_and_parsed() -> None:
    text = "x\n```sh\na --seeds 10  # c\n\n# only a comment\n```\n```yaml\nb: 1\n```\n```sh\nc \\\n  d\n```\n"
    blocks = sh_blocks(text)
    assert blocks == [["a --seeds 10  # c"], ["c d"]]
    assert prepared("histloc regress scenarios/a.yaml --seeds 20 --workers 2") == (
        "histloc regress scenarios/a.yaml --seeds 1 --workers 2"
    )
    assert prepared("histloc regress --seeds 10") == (
        "histloc regress scenarios/smoke.yaml scenarios/kidnapping.yaml --seeds 1"
    )
    assert skip_reason("make demo") and skip_reason("histloc regress --scheduler tcp://x:1")
    assert skip_reason("histloc validate scenarios/*.yaml") is None
    assert skip_reason("histloc import rosbag1 my.bag -o r.mcap   # needs: your own ROS 1 bag") == (
        "needs your own ROS 1 bag"
    )


@pytest.mark.slow
def test_every_readme_command_runs_as_typed(tmp_path: Path) -> None:
    blocks = sh_blocks(README.read_text(encoding="utf-8"))
    commands = [c for block in blocks for c in block]
    assert any(c.startswith("histloc ") for c in commands), "no histloc command found in the README"
    work = tmp_path / "clone"
    work.mkdir()
    for name in ("scenarios", "data"):
        shutil.copytree(ROOT / name, work / name, ignore=shutil.ignore_patterns("__pycache__"))
    shutil.copy2(README, work / "README.md")
    bin_dir = str(Path(sys.executable).parent)
    env = {**os.environ, "PATH": bin_dir + os.pathsep + os.environ.get("PATH", ""), "CI": "true"}
    env.pop("HISTLOC_ONLY", None)
    ran = 0
    for command in commands:
        if skip_reason(command) is not None:
            continue
        done = subprocess.run(["bash", "-euo", "pipefail", "-c", prepared(command)], cwd=work, env=env,
                              capture_output=True, text=True, timeout=600)  # fmt: skip
        assert done.returncode == 0, (
            f"README command failed (exit {done.returncode}): {command}\n"
            f"stdout:\n{done.stdout[-2000:]}\nstderr:\n{done.stderr[-2000:]}"
        )
        ran += 1
    assert ran >= 10  # the README's examples (less the make and cluster lines)


@pytest.mark.parametrize("command", ["make demo", "histloc regress --scheduler tcp://dask-scheduler:8786"])
def test_skipped_commands_are_only_the_named_kinds(command: str) -> None:
    assert skip_reason(command) is not None
