"""Recordings as ASAM MDF4 (``.mf4``) files, through asammdf (extra ``mdf``).

One channel group with the master channel ``t`` [s] (stored as MDF's time master) and one
channel per recording column under its design.md §2 name, with its unit: ``s{i}_phase``
[deg], ``s{i}_count`` [count], ``point{p}_gap{j}`` [mm], ``truth_position_m`` [m],
``truth_speed_mps`` [m/s], ``truth_phase_deg`` [deg]; booleans are stored as uint8 with the
channel comment ``bool`` and come back as booleans. The embedded ``vehicle.toml`` and
``line.toml`` travel as embedded attachments, the recording kind in the file comment.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> from maglev_spd.recording import Recording
>>> rec = Recording({"t": np.arange(3) * 5e-4, "s1_phase": np.array([1.0, 2.0, 3.0])})
>>> path = pathlib.Path(tempfile.mkdtemp()) / "r.mf4"
>>> write_mdf(rec, path)
>>> read_mdf(path).columns["s1_phase"].tolist()
[1.0, 2.0, 3.0]
"""

from __future__ import annotations

import gc
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

from maglev_spd.errors import InputError, RecordingError
from maglev_spd.outputs import atomic_path
from maglev_spd.recording import Recording

__all__ = ["channel_unit", "read_mdf", "write_mdf"]

_UNITS = (
    (re.compile(r"^s\d+_phase$|_deg$"), "deg"),
    (re.compile(r"^s\d+_count$|^truth_count$"), "count"),
    (re.compile(r"^point\d+_gap\d+$|_mm$"), "mm"),
    (re.compile(r"_mps2$"), "m/s^2"),
    (re.compile(r"_mps$"), "m/s"),
    (re.compile(r"_m$"), "m"),
    (re.compile(r"_s$"), "s"),
)
_ATTACH = {"vehicle.toml": "vehicle_toml", "line.toml": "line_toml"}


def channel_unit(name: str) -> str:
    """The unit of a recording column from its design.md §2 name (``""`` if unitless)."""
    for pattern, unit in _UNITS:
        if pattern.search(name):
            return unit
    return ""


def _asammdf() -> Any:
    try:
        import asammdf
    except ImportError:  # pragma: no cover - depends on the installed extras
        raise InputError(
            "MDF4 support needs the 'mdf' extra: pip install 'maglev-spd[mdf]'"
        ) from None
    return asammdf


def write_mdf(rec: Recording, path: str | Path) -> None:
    """Write a recording as MDF 4.10 (safely: :func:`maglev_spd.outputs.atomic_path`)."""
    asammdf = _asammdf()
    path = Path(path)
    t = np.asarray(rec.t, np.float64)
    signals = []
    for name, col in rec.columns.items():
        if name == "t":
            continue
        a = np.asarray(col)
        comment = ""
        if a.dtype == np.bool_:
            a, comment = a.astype(np.uint8), "bool"
        elif not np.issubdtype(a.dtype, np.number):
            raise RecordingError(
                f"MDF4 takes numeric channels, got {a.dtype}", path=str(path), column=name
            )
        signals.append(asammdf.Signal(a, t, name=name, unit=channel_unit(name), comment=comment))
    mdf = asammdf.MDF(version="4.10")
    try:
        if signals:
            mdf.append(signals, common_timebase=True, comment="maglev-spd recording")
        for fname, attr in _ATTACH.items():
            text = getattr(rec, attr)
            if text:
                mdf.attach(text.encode(), file_name=fname, embedded=True)
        mdf.header.comment = f"maglev_spd.kind={rec.kind}"
        with atomic_path(path) as tmp:
            mdf.save(str(tmp), overwrite=True)
    finally:
        mdf.close()


def _open_mdf(asammdf: Any, path: Path) -> tuple[Any, str]:
    """``(MDF, "")``, or ``(None, reason)`` for a file asammdf cannot open.

    A half-built ``MDF4`` of a truncated file complains from its ``__del__``; it is
    collected here, with that complaint silenced, so the user sees one line only.
    """
    hook = sys.unraisablehook
    sys.unraisablehook = lambda unraisable: None
    try:
        try:
            return asammdf.MDF(str(path)), ""
        except Exception as exc:  # asammdf raises many types for a bad file
            first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        gc.collect()
    finally:
        sys.unraisablehook = hook
    return None, first


def read_mdf(path: str | Path) -> Recording:
    """Read an MDF4 recording written by :func:`write_mdf` or by a logger with §2 names.

    Raises
    ------
    RecordingError
        Missing, unreadable or truncated file; channels of different time bases.
    """
    asammdf = _asammdf()
    path = Path(path)
    if not path.exists():
        raise RecordingError("file does not exist", path=str(path))
    with path.open("rb") as fh:
        magic = fh.read(8)
    if magic != b"MDF     ":
        raise RecordingError(f"not an MDF file (starts with {magic[:8]!r})", path=str(path))
    mdf, first = _open_mdf(asammdf, path)
    if mdf is None:
        raise RecordingError(f"unreadable or truncated MDF4 file ({first})", path=str(path))
    try:
        columns: dict[str, np.ndarray] = {}
        t: np.ndarray | None = None
        for name in mdf.channels_db:
            if name in ("time", "t"):
                continue
            try:
                sig = mdf.get(name)
            except Exception as exc:
                raise RecordingError(
                    f"unreadable channel ({exc})", path=str(path), column=name
                ) from None
            ts = np.asarray(sig.timestamps, np.float64)
            if t is None:
                t = ts
            elif len(ts) != len(t) or not np.array_equal(ts, t):
                raise RecordingError(
                    "channels have different time bases (resample first)",
                    path=str(path),
                    column=name,
                )
            a = np.asarray(sig.samples)
            columns[name] = a.astype(bool) if (sig.comment or "") == "bool" else a
        if t is None:
            raise RecordingError("MDF4 file has no channels", path=str(path))
        texts = {}
        for i, at in enumerate(mdf.attachments):
            fname = Path(str(at.file_name)).name
            if fname in _ATTACH:
                data = mdf.extract_attachment(i)[0]
                texts[_ATTACH[fname]] = bytes(data).decode()
        comment = str(mdf.header.comment or "")
    finally:
        mdf.close()
    m = re.search(r"maglev_spd\.kind=(\w*)", comment)
    return Recording({"t": t, **columns}, kind=m.group(1) if m else "", path=str(path), **texts)
