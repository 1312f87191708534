"""Track condition from a fleet's joint events: a history of every rail joint's width and
height step in an embedded DuckDB database (``docs/fleet.md``).

Every train that crosses a joint measures its width and height step (paper B's bump,
design.md §5). :func:`ingest` loads the ``joint_events`` of a ``batch`` dataset into one
table, ``joint_observations`` (one row per levitation point's crossing), and creates the
views a track engineer queries:

``joint_ok``
    The observations that count: a joint of the line's map (``on_map``: the recording was
    processed with a joint map and the event carries the map's id) with status ``ok``
    and a finite width. Degraded and fault events are kept in the table but left out here.
``joint_daily``
    Per joint (``joint``, ``side``) and day: observations, median and spread of width and
    step [mm], median speed [m/s].
``joint_trend``
    Per joint: days and observations, first and latest day, the first and latest day's
    median width and step, their change (``width_growth_mm``), the least-squares slopes
    over all observations [mm/day] and the number of flagged (not ``ok``) observations.

The database is rebuilt from the dataset at every ingest (the dataset is the record; the
database is an index of it), and written like every output: whole or not at all.

Requires the ``track`` extra (``pip install 'maglev-spd[track]'``, DuckDB).
"""

from __future__ import annotations

import contextlib
import importlib.util
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from maglev_spd.errors import ConfigError, RecordingError

__all__ = ["TREND_COLUMNS", "IngestSummary", "ingest", "joint_report", "open_db"]

#: ``joint_observations``: the events' columns, the partitions and a time stamp
OBSERVATIONS_SQL = """
CREATE TABLE joint_observations AS
SELECT
    e.joint::BIGINT AS joint,
    e.side::VARCHAR AS side,
    e.point::BIGINT AS point,
    e.train::VARCHAR AS train,
    e.date::DATE AS date,
    e.recording::VARCHAR AS recording,
    e.t AS t_s,
    COALESCE(TRY_CAST(NULLIF(s.start, '') AS TIMESTAMPTZ), e.date::DATE::TIMESTAMPTZ)
        + to_microseconds(CAST(round(e.t * 1e6) AS BIGINT)) AS time,
    e.speed_mps,
    e.position_m,
    e.width_mm,
    e.step_mm,
    e.probes,
    e.status,
    split_part(e.status, ':', 1) AS status_class,
    (e.joint_source = 'map' AND e.joint >= 0) AS on_map
FROM read_parquet(?, hive_partitioning = true, hive_types_autocast = false) AS e
LEFT JOIN read_parquet(?) AS s ON s.recording = e.recording
"""

VIEWS_SQL = """
CREATE VIEW joint_ok AS
SELECT * FROM joint_observations
WHERE on_map AND status_class = 'ok' AND isfinite(width_mm);

CREATE VIEW joint_daily AS
SELECT joint, side, date,
       count(*) AS observations,
       median(width_mm) AS width_mm,
       stddev_samp(width_mm) AS width_std_mm,
       median(step_mm) AS step_mm,
       stddev_samp(step_mm) AS step_std_mm,
       median(speed_mps) AS speed_mps
FROM joint_ok
GROUP BY joint, side, date;

CREATE VIEW joint_trend AS
WITH days AS (
    SELECT joint, side,
           count(*) AS days,
           min(date) AS first_date,
           max(date) AS last_date,
           arg_min(width_mm, date) AS first_width_mm,
           arg_max(width_mm, date) AS latest_width_mm,
           arg_min(step_mm, date) AS first_step_mm,
           arg_max(step_mm, date) AS latest_step_mm
    FROM joint_daily GROUP BY joint, side
), obs AS (
    SELECT joint, side,
           count(*) AS observations,
           stddev_samp(width_mm) AS width_std_mm,
           regr_slope(width_mm, epoch(time) / 86400.0) AS width_slope_mm_per_day,
           regr_slope(step_mm, epoch(time) / 86400.0) AS step_slope_mm_per_day
    FROM joint_ok GROUP BY joint, side
), flagged AS (
    SELECT joint, side, count(*) AS flagged
    FROM joint_observations WHERE on_map AND status_class <> 'ok'
    GROUP BY joint, side
)
SELECT d.joint, d.side, o.observations, d.days, d.first_date, d.last_date,
       d.first_width_mm, d.latest_width_mm,
       d.latest_width_mm - d.first_width_mm AS width_growth_mm,
       o.width_std_mm, o.width_slope_mm_per_day,
       d.first_step_mm, d.latest_step_mm, o.step_slope_mm_per_day,
       COALESCE(f.flagged, 0) AS flagged
FROM days AS d
JOIN obs AS o USING (joint, side)
LEFT JOIN flagged AS f USING (joint, side)
ORDER BY d.joint, d.side;
"""

#: the columns of :func:`joint_report`'s rows (``joint_trend``'s)
TREND_COLUMNS = (
    "joint",
    "side",
    "observations",
    "days",
    "first_date",
    "last_date",
    "first_width_mm",
    "latest_width_mm",
    "width_growth_mm",
    "width_std_mm",
    "width_slope_mm_per_day",
    "first_step_mm",
    "latest_step_mm",
    "step_slope_mm_per_day",
    "flagged",
)


@dataclass(frozen=True)
class IngestSummary:
    """What :func:`ingest` loaded: observations, of them on the map and ``ok``, joints,
    recordings, days."""

    observations: int
    usable: int
    joints: int
    recordings: int
    days: int


def _duckdb() -> Any:
    if importlib.util.find_spec("duckdb") is None:
        raise ConfigError(
            "the track history needs DuckDB: install maglev-spd's track extra (pip install duckdb)"
        )
    import duckdb

    return duckdb


def ingest(dataset: str | Path, db: str | Path) -> IngestSummary:
    """Load the dataset's joint events into a new DuckDB database ``db`` (replaced whole).

    Raises
    ------
    RecordingError
        The dataset has no joint events or no status table.
    """
    from maglev_spd.outputs import atomic_path

    duckdb = _duckdb()
    dataset = Path(dataset)
    events = dataset / "joint_events"
    status = dataset / "status.parquet"
    if not status.exists():
        raise RecordingError(
            "no status.parquet: not a dataset written by `maglev-spd batch`", path=str(dataset)
        )
    files = sorted(events.glob("train=*/date=*/*.parquet")) if events.is_dir() else []
    if not files:
        raise RecordingError(
            "no joint events (joint_events/train=*/date=*/*.parquet): no short-stator "
            "recording was processed into it",
            path=str(dataset),
        )
    with atomic_path(db) as tmp:
        con = duckdb.connect(str(tmp))
        try:
            con.execute(OBSERVATIONS_SQL, [[str(f) for f in files], str(status)])
            con.execute(VIEWS_SQL)
            row = con.execute(
                "SELECT count(*), (SELECT count(*) FROM joint_ok), "
                "(SELECT count(*) FROM (SELECT DISTINCT joint, side FROM joint_ok)), "
                "count(DISTINCT recording), count(DISTINCT date) FROM joint_observations"
            ).fetchone()
            con.execute("CHECKPOINT")
        finally:
            con.close()
        Path(str(tmp) + ".wal").unlink(missing_ok=True)
    return IngestSummary(*(int(x) for x in row))


@contextlib.contextmanager
def open_db(db: str | Path) -> Iterator[Any]:
    """A read-only DuckDB connection to the track database ``db`` (one-line errors for a
    missing file or another kind of file)."""
    duckdb = _duckdb()
    if not Path(db).exists():
        raise RecordingError(
            "no such database (run `maglev-spd track ingest DATASET --db ...` first)",
            path=str(db),
        )
    try:
        con = duckdb.connect(str(db), read_only=True)
    except duckdb.Error as exc:
        raise RecordingError(
            f"not a track database ({' '.join(str(exc).split())})", path=str(db)
        ) from None
    try:
        yield con
    finally:
        con.close()


def joint_report(
    db: str | Path,
    *,
    growth_mm: float | None = None,
    step_mm: float | None = None,
    only_alerts: bool = False,
) -> list[dict[str, Any]]:
    """Rows of ``joint_trend`` (see :data:`TREND_COLUMNS`, by joint), each with
    ``alerts``: the joint's width change from the first to the latest day above
    ``growth_mm`` [mm] (``width``) and the latest day's |step| above ``step_mm``
    [mm] (``step``), comma-separated, ``""`` without. With ``only_alerts`` only the joints with an
    alert, largest width growth first."""
    with open_db(db) as con:
        try:
            rel = con.execute("SELECT * FROM joint_trend")
        except Exception as exc:
            raise RecordingError(
                f"not a track database ({' '.join(str(exc).split())})", path=str(db)
            ) from None
        names = [d[0] for d in rel.description]
        rows = [dict(zip(names, r, strict=True)) for r in rel.fetchall()]
    for r in rows:
        alerts = []
        growth = r["width_growth_mm"]
        if growth_mm is not None and growth is not None and growth > growth_mm:
            alerts.append("width")
        step = r["latest_step_mm"]
        if step_mm is not None and step is not None and abs(step) > step_mm:
            alerts.append("step")
        r["alerts"] = ", ".join(alerts)
    if not only_alerts:
        return rows
    hits = [r for r in rows if r["alerts"]]
    return sorted(hits, key=lambda r: -(r["width_growth_mm"] or 0.0))
