"""The registry of recording formats beyond Parquet/CSV, chosen by file suffix.

:func:`maglev_spd.recording.read_recording` and :func:`~maglev_spd.recording.write_recording`
ask :func:`reader_for`/:func:`writer_for` first; adding a format touches only this table.

Examples
--------
>>> reader_for("run.mf4").__name__, reader_for("run.parquet")
('read_mdf', None)
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["FORMATS", "reader_for", "writer_for"]

#: suffix -> (module, reader name, writer name)
FORMATS: dict[str, tuple[str, str, str]] = {
    ".mf4": ("maglev_spd.io.mdf", "read_mdf", "write_mdf"),
}


def _lookup(path: str | Path, which: int) -> Callable[..., Any] | None:
    entry = FORMATS.get(Path(path).suffix.lower())
    if entry is None:
        return None
    import importlib

    fn: Callable[..., Any] = getattr(importlib.import_module(entry[0]), entry[which])
    return fn


def reader_for(path: str | Path) -> Callable[..., Any] | None:
    """The registered reader of ``path``'s suffix, or ``None`` (Parquet/CSV)."""
    return _lookup(path, 1)


def writer_for(path: str | Path) -> Callable[..., Any] | None:
    """The registered writer of ``path``'s suffix, or ``None`` (Parquet/CSV)."""
    return _lookup(path, 2)
