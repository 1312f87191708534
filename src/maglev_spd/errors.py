"""The one exception hierarchy of maglev-spd.

Every error a user can cause derives from :class:`SpdError` and from the builtin
exception it resembles, so callers may catch either. Messages say what was expected
and what was received; the command line prints them as one line and exits with code 2.
"""

from __future__ import annotations

__all__ = [
    "ConfigError",
    "InputError",
    "OutputError",
    "RecordingError",
    "SpdError",
    "StageError",
]


class SpdError(Exception):
    """Root of every maglev-spd error."""


class ConfigError(SpdError, ValueError):
    """A configuration file or parameter is invalid (names the key, value and allowed range)."""


class RecordingError(SpdError, ValueError):
    """A recording file is unreadable or violates the recording contract (design.md §2).

    Parameters
    ----------
    message
        What is wrong.
    path
        The file, when known.
    column
        The offending column, when known.
    row
        The first offending row (0-based data row), when known.
    """

    def __init__(
        self,
        message: str,
        *,
        path: str | None = None,
        column: str | None = None,
        row: int | None = None,
    ) -> None:
        self.path = path
        self.column = column
        self.row = row
        where = []
        if path is not None:
            where.append(str(path))
        if column is not None:
            where.append(f"column {column!r}")
        if row is not None:
            where.append(f"row {row}")
        prefix = ": ".join([", ".join(where)]) + ": " if where else ""
        super().__init__(prefix + message)


class InputError(SpdError, ValueError):
    """Arguments given to a function or stage are invalid (shape, dtype, range)."""


class StageError(SpdError, RuntimeError):
    """A streaming stage was used out of order (e.g. time going backwards between blocks)."""


class OutputError(SpdError, OSError):
    """An output cannot be written where asked (a folder, an input of the same command,
    no permission, disk full): nothing was replaced.

    Parameters
    ----------
    message
        What is wrong.
    path
        The output, when known.
    """

    def __init__(self, message: str, *, path: str | None = None) -> None:
        self.path = path
        super().__init__(f"{path}: {message}" if path is not None else message)

    def __str__(self) -> str:
        return str(self.args[0])
