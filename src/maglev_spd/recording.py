"""Recordings: one table of samples, column ``t`` [s] plus channel columns (design.md §2).

Parquet (default) and CSV with a header row are read and written here; a recording written
by the simulator embeds its ``vehicle.toml`` and ``line.toml`` text in the Parquet key-value
metadata so it is self-describing. Truth columns start with ``truth_``; algorithms never read
them. Validation reports the file, the column and the first bad row in one line.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> rec = Recording({"t": np.arange(3) * 5e-4, "s1_phase": np.array([1.0, 2.0, 3.0])})
>>> path = pathlib.Path(tempfile.mkdtemp()) / "r.parquet"
>>> write_recording(rec, path)
>>> read_recording(path).columns["s1_phase"].tolist()
[1.0, 2.0, 3.0]
"""

from __future__ import annotations

import re
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from maglev_spd.errors import RecordingError
from maglev_spd.outputs import atomic_path

__all__ = [
    "LONGSTATOR_CHANNELS",
    "Recording",
    "check_longstator",
    "check_sample_rate",
    "check_time",
    "describe_time_holes",
    "read_parquet",
    "read_recording",
    "read_table",
    "shortstator_channels",
    "summarize",
    "time_holes",
    "write_recording",
    "write_table",
]

TRUTH_PREFIX = "truth_"
LONGSTATOR_CHANNELS = ("s1_phase", "s1_count", "s2_phase", "s2_count")
_META_VEHICLE = b"maglev_spd.vehicle_toml"
_META_LINE = b"maglev_spd.line_toml"
_META_KIND = b"maglev_spd.kind"
_GAP_RE = re.compile(r"^point(\d+)_gap(\d+)$")


@dataclass
class Recording:
    """A recording in memory: named float/int/bool columns of equal length.

    Parameters
    ----------
    columns
        Column name -> 1-D array; must contain ``t`` [s].
    vehicle_toml, line_toml
        Embedded configuration text (may be empty).
    kind
        ``"longstator"``, ``"shortstator"`` or ``""`` when unknown.
    path
        Where it was read from (for messages).
    """

    columns: dict[str, np.ndarray]
    vehicle_toml: str = ""
    line_toml: str = ""
    kind: str = ""
    path: str | None = field(default=None, compare=False)

    def __post_init__(self) -> None:
        lengths = {name: len(col) for name, col in self.columns.items()}
        if len(set(lengths.values())) > 1:
            raise RecordingError(f"columns have different lengths: {lengths}", path=self.path)

    def __len__(self) -> int:
        return len(self.columns["t"]) if "t" in self.columns else 0

    @property
    def t(self) -> np.ndarray:
        """Sample times [s]."""
        return self.columns["t"]

    @property
    def channels(self) -> list[str]:
        """Non-truth channel names (excluding ``t``)."""
        return [c for c in self.columns if c != "t" and not c.startswith(TRUTH_PREFIX)]

    @property
    def truth(self) -> list[str]:
        """Truth column names."""
        return [c for c in self.columns if c.startswith(TRUTH_PREFIX)]

    def require(self, names: Iterable[str]) -> None:
        """Raise :class:`RecordingError` naming the first missing column."""
        missing = [n for n in names if n not in self.columns]
        if missing:
            have = ", ".join(self.columns) or "none"
            raise RecordingError(
                f"missing column(s) {', '.join(missing)} (have: {have})", path=self.path
            )


def _to_table(columns: Mapping[str, np.ndarray]) -> pa.Table:
    return pa.table({name: pa.array(np.asarray(col)) for name, col in columns.items()})


def write_table(columns: Mapping[str, np.ndarray], path: str | Path) -> None:
    """Write plain columns to ``.parquet`` or ``.csv`` (chosen by suffix).

    The file is written safely (:func:`maglev_spd.outputs.atomic_path`): a temporary file
    beside it, ``fsync``, rename; an old file of that name stays intact on any error.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in (".csv", ".parquet"):
        raise RecordingError(
            f"unknown table format {suffix!r} (expected .parquet or .csv)", path=str(path)
        )
    table = _to_table(columns)
    with atomic_path(path) as tmp:
        if suffix == ".csv":
            pacsv.write_csv(table, tmp)
        else:
            pq.write_table(table, tmp)


def write_recording(rec: Recording, path: str | Path) -> None:
    """Write a recording; Parquet embeds the config text in its metadata (``.mf4``: MDF4).

    Written safely, as :func:`write_table`.
    """
    from maglev_spd.io.formats import writer_for

    path = Path(path)
    writer = writer_for(path)
    if writer is not None:
        writer(rec, path)
        return
    if path.suffix.lower() != ".parquet":
        write_table(rec.columns, path)
        return
    table = _to_table(rec.columns)
    meta = dict(table.schema.metadata or {})
    meta[_META_VEHICLE] = rec.vehicle_toml.encode()
    meta[_META_LINE] = rec.line_toml.encode()
    meta[_META_KIND] = rec.kind.encode()
    with atomic_path(path) as tmp:
        pq.write_table(table.replace_schema_metadata(meta), tmp)


def read_parquet(path: str | Path) -> pa.Table:
    """Read one Parquet file whole, schema metadata included.

    Through :class:`pyarrow.parquet.ParquetFile`, not :func:`pyarrow.parquet.read_table`:
    the latter goes through ``pyarrow.dataset``, whose import (it pulls in pandas) would
    dominate a short command's start-up. A directory (a partitioned dataset) still goes
    through :func:`~pyarrow.parquet.read_table`.
    """
    if Path(path).is_dir():
        return pq.read_table(path)
    with pq.ParquetFile(path) as f:
        return f.read()


def read_table(
    path: str | Path, *, allow_text: bool = False, allow_nan: bool = False
) -> tuple[dict[str, np.ndarray], dict[bytes, bytes]]:
    """Read any ``.parquet``/``.csv`` table into numpy columns plus Parquet metadata.

    Text columns are refused unless ``allow_text`` (events tables have a ``kind`` column);
    empty/NaN values are refused unless ``allow_nan`` (float columns only: an alarm event
    has no speed).
    """
    path = Path(path)
    if not path.exists():
        raise RecordingError("file does not exist", path=str(path))
    suffix = path.suffix.lower()
    try:
        if suffix == ".parquet":
            table = read_parquet(path)
        elif suffix == ".csv":
            table = pacsv.read_csv(path)
        else:
            raise RecordingError(
                f"unknown format {suffix!r} (expected .parquet or .csv)", path=str(path)
            )
        names = table.column_names
    except RecordingError:
        raise
    except (pa.ArrowInvalid, pa.ArrowTypeError, OSError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise RecordingError(f"unreadable or truncated file ({first})", path=str(path)) from None
    except UnicodeDecodeError:
        raise RecordingError(
            "unreadable file (column names are not UTF-8 text)", path=str(path)
        ) from None
    if table.num_rows == 0:
        raise RecordingError("recording has no rows", path=str(path))
    columns: dict[str, np.ndarray] = {}
    for name in names:
        col = table.column(name)
        if allow_nan and pa.types.is_null(col.type):  # a CSV column of only "nan"
            col = col.cast(pa.float64())
        if col.null_count and not (allow_nan and pa.types.is_floating(col.type)):
            row = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
            raise RecordingError("empty or NaN value", path=str(path), column=name, row=row)
        text = pa.types.is_string(col.type) or pa.types.is_large_string(col.type)
        if not (
            pa.types.is_integer(col.type)
            or pa.types.is_floating(col.type)
            or pa.types.is_boolean(col.type)
            or (allow_text and text)
        ):
            raise RecordingError(
                f"expected numbers, got type {col.type}", path=str(path), column=name
            )
        columns[name] = col.to_numpy(zero_copy_only=False)
    return columns, dict(table.schema.metadata or {})


def read_recording(path: str | Path) -> Recording:
    """Read a recording and check its time column.

    Raises
    ------
    RecordingError
        Unreadable, truncated or empty file, missing/invalid ``t``.
    """
    from maglev_spd.io.formats import reader_for

    reader = reader_for(path)
    if reader is not None:
        rec = reader(path)
        _infer_kind(rec)
        check_time(rec)
        return rec
    columns, meta = read_table(path)
    try:
        texts = [meta.get(k, b"").decode() for k in (_META_VEHICLE, _META_LINE, _META_KIND)]
    except UnicodeDecodeError:
        raise RecordingError(
            "unreadable file (its embedded configuration is not UTF-8 text)", path=str(path)
        ) from None
    rec = Recording(
        columns, vehicle_toml=texts[0], line_toml=texts[1], kind=texts[2], path=str(path)
    )
    _infer_kind(rec)
    check_time(rec)
    return rec


def _infer_kind(rec: Recording) -> None:
    if not rec.kind:
        if all(c in rec.columns for c in LONGSTATOR_CHANNELS):
            rec.kind = "longstator"
        elif any(_GAP_RE.match(c) for c in rec.columns):
            rec.kind = "shortstator"


def check_sample_rate(
    t: np.ndarray,
    sample_rate_hz: float,
    path: str | None = None,
    rel_tol: float = 0.01,
    key: str = "gap_sensor.sample_rate_hz",
) -> float:
    """The recording's sample rate, ``1 / median(diff(t))`` [Hz]; a
    :class:`~maglev_spd.errors.RecordingError` naming both rates if it differs from the
    configured ``sample_rate_hz`` by more than ``rel_tol`` (``t`` in milliseconds, or a
    recording at another rate than its configuration says: the stages' time constants
    and sample counts would all be off). ``key`` names the configuration key in the
    message (a ``..._period_s`` key is shown as a period).

    Examples
    --------
    >>> round(check_sample_rate(np.arange(10) / 5000.0, 5000.0))
    5000
    >>> try:
    ...     check_sample_rate(np.arange(10) * 0.2, 5000.0, "r.parquet")
    ... except RecordingError as exc:
    ...     print(str(exc)[:56])
    r.parquet, column 't': sample rate 5 Hz (median step 0.2
    """
    dt = np.diff(np.asarray(t, dtype=np.float64))
    if len(dt) == 0:
        return float("nan")
    step = float(np.median(dt))
    rate = 1.0 / step if step > 0 else float("inf")
    if not abs(rate - sample_rate_hz) <= rel_tol * sample_rate_hz:
        configured = (
            f"{1.0 / sample_rate_hz:g} s ({sample_rate_hz:g} Hz)"
            if key.endswith("_period_s")
            else f"{sample_rate_hz:g} Hz"
        )
        raise RecordingError(
            f"sample rate {rate:.6g} Hz (median step {step:.6g} s) differs from the "
            f"configured {key} = {configured} by more than {rel_tol:.0%} (is t in seconds?)",
            path=path,
            column="t",
        )
    return rate


def _first_bad(mask: np.ndarray) -> int:
    return int(np.flatnonzero(mask)[0])


def check_time(rec: Recording) -> None:
    """``t`` exists, is finite and strictly increasing; the recording is not empty."""
    rec.require(["t"])
    if len(rec) == 0:
        raise RecordingError("recording has no rows", path=rec.path)
    t = np.asarray(rec.t)
    if not np.issubdtype(t.dtype, np.number):
        raise RecordingError(f"expected float seconds, got {t.dtype}", path=rec.path, column="t")
    t = t.astype(np.float64)
    bad = ~np.isfinite(t)
    if bad.any():
        raise RecordingError("not finite", path=rec.path, column="t", row=_first_bad(bad))
    dt = np.diff(t)
    if (dt <= 0).any():
        row = _first_bad(dt <= 0) + 1
        what = "duplicated" if dt[row - 1] == 0 else "goes backwards"
        raise RecordingError(
            f"time {what} (t must be strictly increasing)", path=rec.path, column="t", row=row
        )


def check_longstator(rec: Recording, count_modulus: int | None = None) -> None:
    """Long-stator channels exist, phases are finite in [0, 60), counts are integers in
    ``[0, count_modulus)`` (the firmware's counter wraps at ``count_modulus``; a count at or
    above it, like a negative one, is not a reading of that counter)."""
    rec.require(LONGSTATOR_CHANNELS)
    for i in (1, 2):
        phase = np.asarray(rec.columns[f"s{i}_phase"])
        name = f"s{i}_phase"
        if not np.issubdtype(phase.dtype, np.number):
            raise RecordingError(f"expected degrees, got {phase.dtype}", path=rec.path, column=name)
        phase = phase.astype(np.float64)
        bad = ~np.isfinite(phase)
        if bad.any():
            raise RecordingError(
                "NaN or infinite phase", path=rec.path, column=name, row=_first_bad(bad)
            )
        bad = (phase < 0.0) | (phase >= 60.0)
        if bad.any():
            row = _first_bad(bad)
            raise RecordingError(
                f"phase {float(phase[row])!r} outside [0, 60) degrees",
                path=rec.path,
                column=name,
                row=row,
            )
        name = f"s{i}_count"
        count = np.asarray(rec.columns[name])
        if count.dtype == np.bool_ or not np.issubdtype(count.dtype, np.number):
            raise RecordingError(
                f"expected integer counts, got {count.dtype}", path=rec.path, column=name
            )
        if not np.issubdtype(count.dtype, np.integer):
            c = count.astype(np.float64)
            bad = ~np.isfinite(c) | (c != np.round(c))
            if bad.any():
                row = _first_bad(bad)
                raise RecordingError(
                    f"count {float(c[row])!r} is not an integer",
                    path=rec.path,
                    column=name,
                    row=row,
                )
        if (np.asarray(count) < 0).any():
            row = _first_bad(np.asarray(count) < 0)
            raise RecordingError("negative count", path=rec.path, column=name, row=row)
        if count_modulus is not None and (np.asarray(count) >= count_modulus).any():
            row = _first_bad(np.asarray(count) >= count_modulus)
            raise RecordingError(
                f"count {int(np.asarray(count)[row])} >= longstator.count_modulus = "
                f"{count_modulus} (the counter wraps below it)",
                path=rec.path,
                column=name,
                row=row,
            )


def time_holes(t: np.ndarray, factor: float = 5.0) -> list[tuple[int, float]]:
    """``(row, length_s)`` of every step of ``t`` longer than ``factor`` median sample
    periods: samples are missing there (a logger pause, a cut-and-joined file), and a stage
    that integrates across the hole dead-reckons over it. ``row`` is the first sample
    after the hole.

    Examples
    --------
    >>> time_holes(np.array([0.0, 1e-3, 2e-3, 12e-3, 13e-3]))
    [(3, 0.01)]
    """
    dt = np.diff(np.asarray(t, np.float64))
    if len(dt) == 0:
        return []
    bad = np.flatnonzero(dt > factor * float(np.median(dt)))
    return [(int(k) + 1, round(float(dt[k]), 12)) for k in bad]


def describe_time_holes(rec: Recording, factor: float = 5.0) -> str | None:
    """One line on the holes in a recording's ``t`` (:func:`time_holes`), or ``None``."""
    holes = time_holes(rec.t, factor)
    if not holes:
        return None
    row, length = max(holes, key=lambda h: h[1])
    return (
        f"{rec.path or '<recording>'}, column 't': {len(holes)} hole(s) longer than "
        f"{factor:g} sample periods (largest {length:.6g} s before row {row}); the stages "
        "restart after each hole, and their results are flagged until the position is "
        "re-established"
    )


def shortstator_channels(rec: Recording) -> dict[int, list[str]]:
    """Map levitation point -> its gap channel names ordered by probe number."""
    points: dict[int, dict[int, str]] = {}
    for name in rec.columns:
        m = _GAP_RE.match(name)
        if m:
            points.setdefault(int(m.group(1)), {})[int(m.group(2))] = name
    return {p: [probes[j] for j in sorted(probes)] for p, probes in sorted(points.items())}


def summarize(rec: Recording) -> dict[str, object]:
    """Duration, sample rate, channels, time gaps and truth presence of a recording."""
    t = rec.t.astype(np.float64)
    dt = np.diff(t)
    median_dt = float(np.median(dt)) if len(dt) else float("nan")
    gaps = int(np.count_nonzero(dt > 1.5 * median_dt)) if len(dt) else 0
    return {
        "path": rec.path,
        "kind": rec.kind or "unknown",
        "rows": len(rec),
        "duration_s": float(t[-1] - t[0]) if len(t) else 0.0,
        "sample_rate_hz": 1.0 / median_dt if len(dt) else float("nan"),
        "time_gaps": gaps,
        "largest_time_gap_s": float(dt.max()) if len(dt) else 0.0,
        "channels": rec.channels,
        "truth": rec.truth,
        "embedded_config": bool(rec.vehicle_toml or rec.line_toml),
    }
