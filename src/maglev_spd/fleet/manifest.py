"""Which recordings a batch processes, and with what: the manifest (``docs/fleet.md``).

A manifest is a CSV file with a header row or a TOML file; each row (CSV) or
``[[recording]]`` table (TOML) names one recording and, optionally, what the recording
itself cannot say:

=====================  =============================================================
key                    meaning
=====================  =============================================================
``recording``          the recording's path (required; relative to the manifest's folder)
``train``              train id: letters, digits, ``_ . -`` (partition ``train=...``)
``date``               service day, ``YYYY-MM-DD`` (partition ``date=...``)
``start``              ISO date-time of the recording's first sample (UTC unless it
                       names a zone); gives ``date`` when that is empty
``vehicle``            vehicle.toml (default: the recording's embedded one, else defaults)
``line``               line.toml (default: embedded, else defaults)
``joint_map``          joint table of the line (short-stator: map joint ids, needed for
                       the track history)
``initial_position_m`` short-stator train reference position at the first sample [m], or
                       ``unknown`` (found by matching the joint map); default: as
                       ``gaps`` (:mod:`~maglev_spd.shortstator.start`)
=====================  =============================================================

An empty CSV cell or a missing TOML key takes the command's default (``--train``,
``--date``, ``--vehicle``, ``--line``, ``--joint-map``); a TOML ``[defaults]`` table gives
defaults for every ``[[recording]]`` of its file. Without a date anywhere, the date is the
recording file's modification day (UTC). A directory instead of a manifest lists every
recording (``.parquet``, ``.csv``, ``.mf4``) under it, joint and events tables and batch
datasets excepted.

Examples
--------
>>> import pathlib, tempfile
>>> folder = pathlib.Path(tempfile.mkdtemp())
>>> _ = (folder / "fleet.csv").write_text(
...     "recording,train,date\\nrun1.parquet,T07,2026-03-02\\nrun2.parquet,T07,\\n")
>>> rows = read_manifest(folder / "fleet.csv", defaults={"date": "2026-03-01"})
>>> [(r.recording.name, r.train, r.date) for r in rows]
[('run1.parquet', 'T07', '2026-03-02'), ('run2.parquet', 'T07', '2026-03-01')]
"""

from __future__ import annotations

import csv
import datetime as dt
import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from maglev_spd.errors import ConfigError

__all__ = ["MANIFEST_KEYS", "ManifestEntry", "read_manifest", "scan_directory"]

MANIFEST_KEYS = (
    "recording",
    "train",
    "date",
    "start",
    "vehicle",
    "line",
    "joint_map",
    "initial_position_m",
)
_PATH_KEYS = ("vehicle", "line", "joint_map")
_TRAIN_RE = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
RECORDING_SUFFIXES = (".parquet", ".csv", ".mf4")
_NOT_RECORDINGS = (".joints", ".events")


@dataclass(frozen=True)
class ManifestEntry:
    """One recording of a batch and what to process it with.

    Parameters
    ----------
    recording
        Path of the recording.
    train, date
        Train id and service day (``YYYY-MM-DD``): the dataset's partitions.
    start
        ISO date-time of the first sample (UTC), or ``""`` when unknown.
    vehicle, line, joint_map
        Configuration files (``None``: embedded in the recording, else defaults; no map).
    initial_position_m
        Short-stator start position [m]; ``None``: not given (the rule of
        :func:`~maglev_spd.shortstator.start.resolve_initial_position_m`).
    unknown_start
        The manifest says ``unknown``: the start is found on the joint map.
    """

    recording: Path
    train: str = "unknown"
    date: str = ""
    start: str = ""
    vehicle: Path | None = None
    line: Path | None = None
    joint_map: Path | None = None
    initial_position_m: float | None = None
    unknown_start: bool = False


def _where(source: str, row: int | None) -> str:
    return f"{source}, row {row}" if row is not None else source


def _check_train(value: str, where: str) -> str:
    if not _TRAIN_RE.match(value):
        raise ConfigError(
            f"{where}: train {value!r}: allowed 1-64 letters, digits, '_', '.', '-' "
            "(starting with a letter or digit)"
        )
    return value


def _check_date(value: str, where: str) -> str:
    try:
        return dt.date.fromisoformat(value).isoformat()
    except ValueError:
        raise ConfigError(f"{where}: date {value!r}: expected YYYY-MM-DD") from None


def _check_start(value: str, where: str) -> dt.datetime:
    try:
        start = dt.datetime.fromisoformat(value)
    except ValueError:
        raise ConfigError(
            f"{where}: start {value!r}: expected an ISO date-time, e.g. 2026-03-02T08:15:00"
        ) from None
    if start.tzinfo is None:
        start = start.replace(tzinfo=dt.UTC)
    return start.astimezone(dt.UTC)


def _file_day(path: Path) -> str:
    try:
        stamp = path.stat().st_mtime
    except OSError:  # a missing recording is reported by its own status row
        return "1970-01-01"
    return dt.datetime.fromtimestamp(stamp, dt.UTC).date().isoformat()


def _entry(
    values: Mapping[str, object], base: Path, defaults: Mapping[str, object], where: str
) -> ManifestEntry:
    unknown = sorted(set(values) - set(MANIFEST_KEYS))
    if unknown:
        raise ConfigError(
            f"{where}: unknown key {unknown[0]!r} (allowed: {', '.join(MANIFEST_KEYS)})"
        )

    def get(key: str) -> str:
        v = values.get(key)
        if v is None or str(v).strip() == "":
            v = defaults.get(key)
        return "" if v is None else str(v).strip()

    rec = get("recording")
    if not rec:
        raise ConfigError(f"{where}: no recording path")
    recording = (base / rec) if not Path(rec).is_absolute() else Path(rec)
    paths: dict[str, Path | None] = {}
    for key in _PATH_KEYS:
        text = get(key)
        paths[key] = None if not text else (Path(text) if Path(text).is_absolute() else base / text)
    start_text = get("start")
    start = _check_start(start_text, where) if start_text else None
    date_text = get("date")
    if date_text:
        date = _check_date(date_text, where)
    elif start is not None:
        date = start.date().isoformat()
    else:
        date = _file_day(recording)
    pos_text = get("initial_position_m")
    initial: float | None = None
    if pos_text.lower() == "unknown":
        pass
    elif pos_text:
        try:
            initial = float(pos_text)
        except ValueError:
            initial = float("nan")
        if initial != initial or abs(initial) == float("inf"):
            raise ConfigError(
                f"{where}: initial_position_m {pos_text!r}: expected metres or 'unknown'"
            )
    return ManifestEntry(
        recording=recording,
        train=_check_train(get("train") or "unknown", where),
        date=date,
        start=start.isoformat() if start is not None else "",
        vehicle=paths["vehicle"],
        line=paths["line"],
        joint_map=paths["joint_map"],
        initial_position_m=initial,
        unknown_start=pos_text.lower() == "unknown",
    )


def _unique(entries: list[ManifestEntry], source: str) -> list[ManifestEntry]:
    seen: dict[str, int] = {}
    for i, e in enumerate(entries):
        key = str(e.recording.resolve())
        if key in seen:
            raise ConfigError(
                f"{source}: recording {e.recording} listed twice (entries {seen[key] + 1} "
                f"and {i + 1})"
            )
        seen[key] = i
    return entries


def read_manifest(
    path: str | Path, defaults: Mapping[str, object] | None = None
) -> list[ManifestEntry]:
    """The entries of a CSV or TOML manifest (see the module's table of keys).

    Parameters
    ----------
    path
        ``.csv`` (header row with keys of :data:`MANIFEST_KEYS`) or ``.toml``
        (``[[recording]]`` tables, optional ``[defaults]``).
    defaults
        Values for keys a row leaves empty (the command's options).

    Raises
    ------
    ConfigError
        Naming the file, the row and the key: unknown key, bad train id, date or start,
        a recording listed twice, no recording.
    """
    path = Path(path)
    base = path.parent
    defaults = dict(defaults or {})
    source = str(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = getattr(exc, "strerror", None) or type(exc).__name__
        raise ConfigError(f"{source}: cannot read the manifest ({reason})") from None
    entries: list[ManifestEntry] = []
    if path.suffix.lower() == ".toml":
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"{source}: invalid TOML ({exc})") from None
        extra = sorted(set(doc) - {"defaults", "recording"})
        if extra:
            raise ConfigError(
                f"{source}: unknown table {extra[0]!r} (allowed: defaults, recording)"
            )
        file_defaults = {**defaults, **doc.get("defaults", {})}
        tables = doc.get("recording", [])
        if not isinstance(tables, list):
            raise ConfigError(f"{source}: 'recording' must be an array of tables [[recording]]")
        for i, table in enumerate(tables):
            entries.append(_entry(table, base, file_defaults, f"{source}, recording {i + 1}"))
    elif path.suffix.lower() == ".csv":
        reader = csv.DictReader(text.splitlines())
        header = reader.fieldnames or []
        if "recording" not in header:
            raise ConfigError(
                f"{source}: expected a header row with a 'recording' column (have: "
                f"{', '.join(header) or 'none'})"
            )
        for i, row in enumerate(reader, start=1):
            if None in row:
                raise ConfigError(f"{_where(source, i)}: more cells than header columns")
            entries.append(_entry(row, base, defaults, _where(source, i)))
    else:
        raise ConfigError(
            f"{source}: unknown manifest format {path.suffix!r} (expected .csv or .toml, or "
            "a directory of recordings)"
        )
    if not entries:
        raise ConfigError(f"{source}: the manifest lists no recording")
    return _unique(entries, source)


def scan_directory(
    folder: str | Path,
    defaults: Mapping[str, object] | None = None,
    exclude: Path | None = None,
) -> list[ManifestEntry]:
    """An entry per recording under ``folder`` (sorted by path; ``.joints.*`` and
    ``.events.*`` tables, hidden files, batch datasets (folders with a
    ``status.parquet``) and anything under ``exclude`` left out), each with ``defaults``
    (the command's options)."""
    folder = Path(folder)
    if exclude is not None and folder.resolve().is_relative_to(exclude.resolve()):
        raise ConfigError(
            f"{folder}: the output dataset {exclude} is this directory or holds it; give -o "
            "a folder outside the recordings' directory (or inside it, as a subfolder)"
        )
    if (folder / "status.parquet").is_file():
        raise ConfigError(
            f"{folder}: a batch dataset (it has status.parquet), not a directory of "
            "recordings: give the recordings' directory or a manifest"
        )
    skip = [d.parent.resolve() for d in folder.rglob("status.parquet")]  # batch datasets
    if exclude is not None:
        skip.append(exclude.resolve())
    found = []
    for p in sorted(folder.rglob("*")):
        if not p.is_file() or p.suffix.lower() not in RECORDING_SUFFIXES:
            continue
        if any(part.startswith(".") for part in p.relative_to(folder).parts):
            continue
        if any(p.stem.endswith(mark) for mark in _NOT_RECORDINGS):
            continue
        if any(p.resolve().is_relative_to(d) for d in skip):
            continue
        found.append(p)
    if not found:
        raise ConfigError(
            f"{folder}: no recordings (.parquet, .csv, .mf4) in this directory or below"
        )
    rows = [{"recording": str(p.resolve())} for p in found]
    return [
        _entry(r, folder, defaults or {}, f"{folder} ({Path(str(r['recording'])).name})")
        for r in rows
    ]
