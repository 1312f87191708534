"""One recording of a batch: recognise its system, run the library's stages, write its
part of the dataset (``docs/fleet.md``).

The dataset is a folder of hive-partitioned Parquet tables, one file per recording and
table::

    DATASET/switch/train=T07/date=2026-03-02/<recording id>.parquet
    DATASET/switch_events/train=.../date=.../<recording id>.parquet
    DATASET/joint_events/...   DATASET/tracks/...
    DATASET/status.parquet     one row per recording (see STATUS_COLUMNS)

The system is recognised from the recording's columns: the four long-stator channels
(``s1_phase, s1_count, s2_phase, s2_count``) give ``switch`` (the switching result, with
position and speed) and ``switch_events``; gap channels ``point{p}_gap{j}`` give
``joint_events`` (the design's joint-event columns plus ``side``, ``joint_source`` and
``recording``) and the fused ``tracks``. The stages are exactly those of ``maglev-spd
switch`` (the configured algorithm, one block: the stages give the same output for any
block size) and ``maglev-spd gaps --track`` (with the entry's joint map and start
position). Every row carries its recording id; a table without rows is not written.

Each file is written through :func:`maglev_spd.outputs.atomic_path` and so appears whole
or not at all; a recording that fails leaves a status row with its one-line error and no
outputs.

Examples
--------
>>> import pathlib
>>> recording_id(pathlib.Path("/data/T07/run1.parquet"))[:5]
'run1-'
>>> dataset_path(pathlib.Path("ds"), "tracks", "T07", "2026-03-02", "run1-0a1b").as_posix()
'ds/tracks/train=T07/date=2026-03-02/run1-0a1b.parquet'
"""

from __future__ import annotations

import contextvars
import hashlib
import json
import time
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from maglev_spd.errors import RecordingError, SpdError
from maglev_spd.fleet.manifest import ManifestEntry

if TYPE_CHECKING:
    import numpy as np

    from maglev_spd.recording import Recording

__all__ = [
    "STATUS_COLUMNS",
    "TABLES",
    "RecordingStatus",
    "dataset_path",
    "detect_system",
    "entry_fingerprint",
    "failed_status",
    "process_recording",
    "recording_id",
]

#: the dataset's per-recording tables, by system
TABLES = {
    "longstator": ("switch", "switch_events"),
    "shortstator": ("joint_events", "tracks"),
}
STATUS_FILE = "status.parquet"
#: the status table's columns
STATUS_COLUMNS = (
    "recording",
    "path",
    "train",
    "date",
    "start",
    "system",
    "status",
    "error",
    "warning",
    "rows",
    "duration_s",
    "run_s",
    "outputs",
    "fingerprint",
    "version",
)


@dataclass(frozen=True)
class RecordingStatus:
    """One row of the status table.

    ``status`` is ``ok`` or ``failed`` (then ``error`` is the one-line reason); ``rows``
    and ``duration_s`` [s] describe the recording (0 when it could not be read),
    ``run_s`` [s] the wall time of its processing; ``outputs`` are the files written,
    relative to the dataset, separated by ``;``; ``warning`` a note such as holes in
    ``t`` (the results after one may be wrong until re-established).
    """

    recording: str
    path: str
    train: str
    date: str
    start: str
    system: str
    status: str
    error: str
    warning: str
    rows: int
    duration_s: float
    run_s: float
    outputs: str
    fingerprint: str
    version: str

    def as_dict(self) -> dict[str, Any]:
        """The row as a dict keyed by :data:`STATUS_COLUMNS`."""
        return {k: getattr(self, k) for k in STATUS_COLUMNS}


def recording_id(path: Path) -> str:
    """A stable id of a recording: its file stem and 8 hex digits of its resolved path
    (two ``run1.parquet`` in different folders get different ids)."""
    digest = hashlib.sha1(str(Path(path).resolve()).encode()).hexdigest()[:8]
    return f"{Path(path).stem}-{digest}"


def dataset_path(dataset: Path, table: str, train: str, date: str, rec_id: str) -> Path:
    """Where one recording's ``table`` lives in the dataset (hive partitions)."""
    return Path(dataset) / table / f"train={train}" / f"date={date}" / f"{rec_id}.parquet"


def _file_digest(path: Path | None) -> str:
    if path is None:
        return ""
    try:
        return hashlib.sha256(Path(path).read_bytes()).hexdigest()
    except OSError:
        return "unreadable"


def entry_fingerprint(entry: ManifestEntry) -> str:
    """What a recording's results depend on: the package version, the recording file
    (resolved path, size, modification time), the contents of its vehicle, line and
    joint-map files, its start position, train, date and start. A rerun skips a recording
    whose fingerprint matches its ``ok`` status row."""
    from maglev_spd import __version__

    try:
        st = Path(entry.recording).stat()
        stamp = [st.st_size, st.st_mtime_ns]
    except OSError:
        stamp = [-1, -1]
    key = {
        "version": __version__,
        "recording": str(Path(entry.recording).resolve()),
        "stat": stamp,
        "vehicle": _file_digest(entry.vehicle),
        "line": _file_digest(entry.line),
        "joint_map": _file_digest(entry.joint_map),
        "initial_position_m": entry.initial_position_m,
        "unknown_start": entry.unknown_start,
        "partition": [entry.train, entry.date, entry.start],
    }
    return hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()[:16]


def detect_system(rec: Recording) -> str:
    """``longstator`` or ``shortstator`` from the recording's columns.

    Raises
    ------
    RecordingError
        Neither system's channels, or both.

    Examples
    --------
    >>> import numpy as np
    >>> from maglev_spd.recording import Recording
    >>> t = np.arange(3) * 2e-4
    >>> detect_system(Recording({"t": t, "point1_gap1": t, "point1_gap2": t}))
    'shortstator'
    """
    from maglev_spd.recording import LONGSTATOR_CHANNELS, shortstator_channels

    long = all(c in rec.columns for c in LONGSTATOR_CHANNELS)
    short = bool(shortstator_channels(rec))
    if long and short:
        raise RecordingError(
            "has both long-stator (s1_phase, ...) and short-stator (point{p}_gap{j}) "
            "channels: one system per recording",
            path=rec.path,
        )
    if long:
        return "longstator"
    if short:
        return "shortstator"
    raise RecordingError(
        "neither long-stator channels (s1_phase, s1_count, s2_phase, s2_count) nor "
        f"short-stator gap channels point{{p}}_gap{{j}} (have: {', '.join(rec.channels)})",
        path=rec.path,
    )


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split())
    if isinstance(exc, SpdError):
        return text or type(exc).__name__
    if isinstance(exc, OSError) and exc.strerror:
        return f"{exc.filename or ''}: {exc.strerror}".lstrip(": ")
    return f"internal error: {type(exc).__name__}: {text}" if text else type(exc).__name__


def failed_status(entry: ManifestEntry, error: str, run_s: float = 0.0) -> RecordingStatus:
    """A ``failed`` status row for ``entry`` with the one-line ``error``."""
    from maglev_spd import __version__

    return RecordingStatus(
        recording=recording_id(entry.recording),
        path=str(entry.recording),
        train=entry.train,
        date=entry.date,
        start=entry.start,
        system="",
        status="failed",
        error=error,
        warning="",
        rows=0,
        duration_s=0.0,
        run_s=run_s,
        outputs="",
        fingerprint=entry_fingerprint(entry),
        version=__version__,
    )


def _switch_tables(rec: Recording, entry: ManifestEntry) -> dict[str, dict[str, np.ndarray]]:
    from maglev_spd.config import recording_configs
    from maglev_spd.longstator.run import run_switching
    from maglev_spd.longstator.switching import switcher_from_config
    from maglev_spd.recording import check_longstator, check_sample_rate

    v, _ = recording_configs(rec, entry.vehicle, entry.line)
    check_longstator(rec, v.longstator.count_modulus)
    check_sample_rate(
        rec.t, 1.0 / v.longstator.sample_period_s, rec.path, key="longstator.sample_period_s"
    )
    sw = switcher_from_config(v.longstator, v.switching, v.switching.algorithm)
    run = run_switching(
        rec.columns,
        sw,
        tooth_slot_period_mm=v.longstator.tooth_slot_period_mm,
        sample_period_s=v.longstator.sample_period_s,
    )
    return {"switch": dict(run.output), "switch_events": dict(run.events)}


def _gap_tables(rec: Recording, entry: ManifestEntry) -> dict[str, dict[str, np.ndarray]]:
    import numpy as np

    from maglev_spd.config import recording_configs
    from maglev_spd.shortstator.joint_table import read_joint_table
    from maglev_spd.shortstator.pipeline import EVENTS_COLUMNS
    from maglev_spd.shortstator.run import run_fusion, run_gaps

    v, ln = recording_configs(rec, entry.vehicle, entry.line)
    jm = read_joint_table(entry.joint_map) if entry.joint_map is not None else None
    from maglev_spd.shortstator.start import resolve_initial_position_m

    x0 = resolve_initial_position_m(entry.initial_position_m, jm, unknown_start=entry.unknown_start)
    ev = run_gaps(rec, v, ln, joint_map=jm, initial_position_m=x0)
    events = {k: ev[k] for k in EVENTS_COLUMNS}
    sides = np.array([pt.side for pt in v.levitation_points])
    point = np.asarray(events["point"], np.int64)
    events["side"] = sides[point - 1] if len(point) else np.zeros(0, dtype="<U5")
    source = "map" if jm is not None else "running"
    events["joint_source"] = np.full(len(point), source)
    return {"joint_events": events, "tracks": run_fusion(rec, ev, v)}


def _write(columns: Mapping[str, np.ndarray], path: Path, rec_id: str) -> None:
    import numpy as np

    from maglev_spd.recording import write_table

    n = len(next(iter(columns.values())))
    write_table({**columns, "recording": np.full(n, rec_id)}, path)


def process_recording(entry: ManifestEntry, dataset: str | Path) -> RecordingStatus:
    """Process one recording into ``dataset`` and return its status row; never raises
    for a bad recording (the row says ``failed`` and why).

    Runs where it is called: a dask worker in ``batch``. Its files are written at once,
    each atomically, whatever output set the caller has open (a finished recording
    stays finished if the batch is interrupted later).
    """
    from maglev_spd import __version__
    from maglev_spd.recording import describe_time_holes, read_recording

    t0 = time.perf_counter()
    rec_id = recording_id(entry.recording)
    fingerprint = entry_fingerprint(entry)
    dataset = Path(dataset)
    rows, duration_s, system, warning = 0, 0.0, "", ""
    written: list[Path] = []
    try:
        rec = read_recording(entry.recording)
        rows = len(rec)
        duration_s = float(rec.t[-1] - rec.t[0])
        system = detect_system(rec)
        tables = _switch_tables(rec, entry) if system == "longstator" else _gap_tables(rec, entry)
        warning = describe_time_holes(rec) or ""
        for name, columns in tables.items():
            if not len(next(iter(columns.values()))):
                continue
            path = dataset_path(dataset, name, entry.train, entry.date, rec_id)
            # a fresh context: no output set of the caller's (each file commits now)
            contextvars.Context().run(_write, columns, path, rec_id)
            written.append(path)
    except Exception as exc:
        for path in written:  # no partial set of outputs for a failed recording
            path.unlink(missing_ok=True)
        row = failed_status(entry, _one_line(exc), time.perf_counter() - t0)
        return RecordingStatus(
            **{**row.as_dict(), "rows": rows, "duration_s": duration_s, "system": system}
        )
    return RecordingStatus(
        recording=rec_id,
        path=str(entry.recording),
        train=entry.train,
        date=entry.date,
        start=entry.start,
        system=system,
        status="ok",
        error="",
        warning=warning,
        rows=rows,
        duration_s=duration_s,
        run_s=time.perf_counter() - t0,
        outputs=";".join(p.relative_to(dataset).as_posix() for p in written),
        fingerprint=fingerprint,
        version=__version__,
    )
