"""One error root for everything a user can get wrong.

The CLI turns a :class:`HistlocError` into one line on stderr and exit code 2
(:class:`ExpectationFailed` gives exit code 1). Each subclass builds a full sentence.
"""

from __future__ import annotations

from pathlib import Path


class HistlocError(Exception):
    """Base of all user-facing errors; ``str(err)`` is the one line printed."""

    exit_code = 2


class InputError(HistlocError):
    """A file or value given by the user is wrong.

    Rendered as ``FILE[:LINE[:COL]]: FIELD: MESSAGE`` (the parts that are known).
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | Path | None = None,
        field: str | None = None,
        line: int | None = None,
        column: int | None = None,
    ) -> None:
        self.file = str(file) if file is not None else None
        self.field = field
        self.line = line
        self.column = column
        self.message = message
        where = ""
        if self.file is not None:
            where = self.file
            if line is not None:
                where += f":{line}"
                if column is not None:
                    where += f":{column}"
        parts = [p for p in (where, field) if p]
        super().__init__(": ".join([*parts, message]))


class ScenarioError(InputError):
    """A scenario YAML file does not follow the schema."""


class ConfigError(InputError):
    """A localizer configuration file does not follow its schema."""


class MapError(InputError):
    """A map file is missing, unreadable or inconsistent."""


class LogFormatError(InputError):
    """An MCAP file is truncated, foreign, or lacks a required topic."""


class OutputError(InputError):
    """An output cannot be written: it would replace an input or something that is not a regular file,
    its folder is read-only or full, or another histloc command is writing it."""


class ExpectationFailed(HistlocError):
    """A regression or evaluation expectation did not hold (exit code 1)."""

    exit_code = 1
