"""The track-condition history in DuckDB: simulated days in which two joints widen on
purpose and one has a height step; the report finds exactly those (the ``track`` extra;
skipped without it)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("duckdb")

from maglev_spd.cli import main
from maglev_spd.fleet.batch import dataset_path, process_recording
from maglev_spd.fleet.cluster import write_status
from maglev_spd.fleet.manifest import ManifestEntry
from maglev_spd.fleet.track_history import ingest, joint_report
from maglev_spd.recording import read_table, write_table
from maglev_spd.shortstator.joint_table import read_joint_table

from fleet_data import write_shortstator

WIDEN_MM_PER_DAY = 3.0
STEP_MM = 1.5
DAYS = ("2026-03-01", "2026-03-02", "2026-03-03")
# the simulator's start: a 30 m run crosses too few joints to find its start on the map
SIM_START_M = 60.0


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


@pytest.fixture(scope="module")
def history(tmp_path_factory: pytest.TempPathFactory) -> dict[str, object]:
    d = tmp_path_factory.mktemp("track")
    write_shortstator(d / "survey.parquet", seed=10, distance_m=30.0)
    survey = d / "survey.joints.parquet"  # the line's joint map, as surveyed
    base = read_joint_table(survey)
    # which joints a run crosses, from a dry run on the surveyed line
    dry = process_recording(
        ManifestEntry(d / "survey.parquet", joint_map=survey, initial_position_m=SIM_START_M),
        d / "dry",
    )
    assert dry.status == "ok", dry.error
    seen = np.unique(
        read_table(d / "dry" / dry.outputs.split(";")[0], allow_text=True, allow_nan=True)[0][
            "joint"
        ]
    )
    seen = seen[seen >= 0]
    assert len(seen) >= 4
    widened, stepped = {int(seen[0]), int(seen[-1])}, int(seen[1])
    ds = d / "ds"
    rows = []
    for k, day in enumerate(DAYS):
        line = {key: np.array(v, copy=True) for key, v in base.items()}
        for j in widened:
            line["width_mm"][line["joint"] == j] += WIDEN_MM_PER_DAY * k
        line["step_mm"][line["joint"] == stepped] = STEP_MM
        rec = d / f"day{k}.parquet"
        write_shortstator(rec, seed=20 + k, joint_map=line, distance_m=30.0)
        entry = ManifestEntry(
            rec, train="T01", date=day, joint_map=survey, initial_position_m=SIM_START_M
        )
        row = process_recording(entry, ds)
        assert row.status == "ok", row.error
        rows.append(row.as_dict())
    # a flagged observation on the last day, far off: shown apart, never in the trend
    flagged = {
        "t": np.array([0.5]),
        "point": np.array([1]),
        "joint": np.array([min(widened)]),
        "speed_mps": np.array([16.0]),
        "position_m": np.array([66.0]),
        "width_mm": np.array([90.0]),
        "step_mm": np.array([9.0]),
        "probes": np.array(["1,2,3,4"]),
        "status": np.array(["degraded: probe 2 noisy"]),
        "side": np.array(["left"]),
        "joint_source": np.array(["map"]),
        "recording": np.array(["flagged-0"]),
    }
    write_table(flagged, dataset_path(ds, "joint_events", "T02", DAYS[-1], "flagged-0"))
    rows.append({**rows[-1], "recording": "flagged-0", "train": "T02", "start": ""})
    write_status(ds, rows)
    return {"ds": ds, "widened": widened, "stepped": stepped, "dir": d}


def test_the_report_finds_exactly_the_widened_and_stepped_joints(
    history: dict[str, object],
) -> None:
    ds, d = Path(str(history["ds"])), Path(str(history["dir"]))
    s = ingest(ds, d / "t.duckdb")
    assert (s.recordings, s.days) == (4, 3) and s.observations == s.usable + 1
    hits = joint_report(d / "t.duckdb", growth_mm=2.0, step_mm=1.0, only_alerts=True)
    width = {r["joint"] for r in hits if "width" in r["alerts"]}
    step = {r["joint"] for r in hits if "step" in r["alerts"]}
    assert width == history["widened"]
    assert step == {history["stepped"]}
    rows = {r["joint"]: r for r in joint_report(d / "t.duckdb")}
    for j in history["widened"]:  # type: ignore[attr-defined]
        grown = WIDEN_MM_PER_DAY * (len(DAYS) - 1)
        assert rows[j]["width_growth_mm"] == pytest.approx(grown, abs=1.5)
        assert rows[j]["width_slope_mm_per_day"] == pytest.approx(WIDEN_MM_PER_DAY, abs=0.75)
        assert rows[j]["days"] == len(DAYS)
    assert rows[min(history["widened"])]["flagged"] == 1  # type: ignore[call-overload]
    assert rows[history["stepped"]]["latest_step_mm"] == pytest.approx(STEP_MM, abs=1.0)
    others = [r for j, r in rows.items() if j not in history["widened"]]  # type: ignore[operator]
    assert others and all(abs(r["width_growth_mm"]) < 1.5 for r in others)


def test_track_commands_ingest_and_report(
    history: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    ds, d = Path(str(history["ds"])), Path(str(history["dir"]))
    db = d / "cli.duckdb"
    for _ in range(2):  # ingest rebuilds the database: the same answer twice
        code, out, err = run_cli(["track", "ingest", str(ds), "--db", str(db)], capsys)
        assert code == 0, err
        assert "from 4 recording(s) over 3 day(s)" in " ".join(out.split())
    assert not list(d.glob("*.partial*")) and not list(d.glob("*.wal"))
    code, out, err = run_cli(["track", "report", "--db", str(db), "--step-mm", "1"], capsys)
    assert code == 0, err
    assert "3 of 5 joints with an alert" in " ".join(out.split())
    lines = {int(x.split("│")[1]): x for x in out.splitlines() if x[:2] == "│ " and
             x.split("│")[1].strip().isdigit()}  # fmt: skip
    assert set(lines) == {*history["widened"], history["stepped"]}  # type: ignore[misc]
    for j in history["widened"]:  # type: ignore[attr-defined]
        assert "width" in lines[j]


def test_track_mistakes_are_one_line_errors(
    history: dict[str, object], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = run_cli(["track", "report", "--db", str(tmp_path / "no.duckdb")], capsys)
    assert code == 2 and "no such database" in err
    (tmp_path / "ds").mkdir()
    code, _, err = run_cli(["track", "ingest", str(tmp_path / "ds"), "--db", "x.duckdb"], capsys)
    assert code == 2 and "no status.parquet" in err and len(err.strip().splitlines()) == 1


def test_the_html_report_shows_the_widened_joints_and_the_flagged_apart(
    history: dict[str, object], capsys: pytest.CaptureFixture[str]
) -> None:
    import re

    ds, d = Path(str(history["ds"])), Path(str(history["dir"]))
    db = d / "html.duckdb"
    ingest(ds, db)
    page_path = d / "report.html"
    code, _, err = run_cli(
        ["track", "report", "--db", str(db), "--step-mm", "1", "-o", str(page_path)], capsys
    )
    assert code == 0, err
    page = page_path.read_text()
    alerts = page[page.index('id="alerts"') : page.index("<h2>Along the line")]
    flagged = page[page.index('id="flagged"') :]
    every = page[page.index('id="joints"') : page.index('id="flagged"')]
    alert_joints = {int(j) for j in re.findall(r'<tr class="alert"><td>(\d+)</td>', alerts)}
    assert alert_joints == {*history["widened"], history["stepped"]}  # type: ignore[misc]
    assert len(re.findall(r"<tr[^>]*><td>\d+</td>", every)) == 5
    # the flagged observation is listed apart, once, and is in no trend
    assert flagged.count("degraded: probe 2 noisy") == 1 and "90.00" in flagged
    assert "90.00" not in every
    # one figure along the line, one per joint with an alert
    assert page.count("data:image/png;base64,") == 1 + len(alert_joints)
    for j in alert_joints:
        assert f"<h2>Joint {j} (" in page
