"""Keep pandas out of the commands that never use it.

pyarrow, when pandas is installed, imports it the first time it converts numpy data or
Python lists (to recognise pandas objects among its inputs): about half a second of a
short command's start-up, for nothing, since the offline commands hand pyarrow numpy
arrays only. :func:`pandas_hidden` makes ``import pandas`` fail while a command runs, so
pyarrow takes pandas to be absent and converts as it does without it; it leaves an
interpreter that has pandas imported already as it is, and is undone on exit.

:data:`COMMANDS` names the commands it applies to (those the CLI runs with it); the
fleet commands (``batch``, ``track``) use pandas through dask and DuckDB and are not
among them.

Examples
--------
>>> import sys
>>> with pandas_hidden():
...     try:
...         import pandas
...         hidden = False
...     except ImportError:
...         hidden = True
>>> hidden or "pandas" in sys.modules     # hidden, unless imported before
True
"""

from __future__ import annotations

import contextlib
import importlib.abc
import importlib.machinery
import sys
from collections.abc import Iterator, Sequence

__all__ = ["COMMANDS", "pandas_hidden", "pandas_hidden_for"]

#: the subcommands run with pandas hidden (they convert numpy arrays only)
COMMANDS = frozenset({"switch", "gaps", "fuse", "evaluate", "evaluate-gaps", "simulate", "info"})


class _NoPandas(importlib.abc.MetaPathFinder):
    """A finder that refuses ``pandas`` and its submodules."""

    def find_spec(
        self, fullname: str, path: Sequence[str] | None = None, target: object = None
    ) -> importlib.machinery.ModuleSpec | None:
        if fullname == "pandas" or fullname.startswith("pandas."):
            raise ImportError(f"{fullname} is hidden while this command runs")
        return None


@contextlib.contextmanager
def pandas_hidden(active: bool = True) -> Iterator[None]:
    """Within the block, ``import pandas`` raises :class:`ImportError` (when ``active``
    and pandas is not imported yet)."""
    if not active or "pandas" in sys.modules:
        yield
        return
    finder = _NoPandas()
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        with contextlib.suppress(ValueError):
            sys.meta_path.remove(finder)


def pandas_hidden_for(argv: Sequence[str] | None) -> contextlib.AbstractContextManager[None]:
    """:func:`pandas_hidden` for a command line (``argv`` without the program; ``None``:
    ``sys.argv[1:]``) whose subcommand is in :data:`COMMANDS`."""
    args = list(sys.argv[1:] if argv is None else argv)
    command = next((a for a in args if not a.startswith("-")), "")
    return pandas_hidden(command in COMMANDS)
