"""The batch's manifest and its per-recording processing (no cluster: the function each
dask task runs, called here directly)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from maglev_spd.cli import main
from maglev_spd.errors import ConfigError, RecordingError
from maglev_spd.fleet.batch import (
    dataset_path,
    detect_system,
    process_recording,
    recording_id,
)
from maglev_spd.fleet.manifest import ManifestEntry, read_manifest, scan_directory
from maglev_spd.recording import Recording, read_table

from fleet_data import write_longstator, write_shortstator


def test_csv_manifest_paths_defaults_and_start(tmp_path: Path) -> None:
    (tmp_path / "m.csv").write_text(
        "recording,train,date,start,joint_map,initial_position_m\n"
        "a.parquet,T1,2026-03-02,,j.parquet,12.5\n"
        "sub/b.csv,,,2026-03-04T23:30:00-02:00,,unknown\n"
    )
    a, b = read_manifest(tmp_path / "m.csv", defaults={"train": "T9"})
    assert a.recording == tmp_path / "a.parquet" and a.joint_map == tmp_path / "j.parquet"
    assert (a.train, a.date, a.initial_position_m) == ("T1", "2026-03-02", 12.5)
    # the start gives the day in UTC (23:30 at -02:00 is 01:30 the next day)
    assert (b.train, b.date, b.initial_position_m) == ("T9", "2026-03-05", None)
    assert b.unknown_start and not a.unknown_start
    assert b.start == "2026-03-05T01:30:00+00:00"


def test_toml_manifest_with_defaults_table(tmp_path: Path) -> None:
    (tmp_path / "m.toml").write_text(
        '[defaults]\ntrain = "T3"\nvehicle = "v.toml"\n\n'
        '[[recording]]\nrecording = "a.parquet"\ndate = "2026-01-05"\n\n'
        '[[recording]]\nrecording = "b.parquet"\ndate = "2026-01-06"\ntrain = "T4"\n'
    )
    a, b = read_manifest(tmp_path / "m.toml")
    assert (a.train, b.train, a.vehicle) == ("T3", "T4", tmp_path / "v.toml")
    assert (a.date, b.date) == ("2026-01-05", "2026-01-06")


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("recording,speed\na.parquet,3\n", "unknown key 'speed'"),
        ("recording,train\na.parquet,T/1\n", "train 'T/1'"),
        ("recording,date\na.parquet,03/02/2026\n", "date '03/02/2026': expected YYYY-MM-DD"),
        ("recording,initial_position_m\na.parquet,far\n", "expected metres or 'unknown'"),
        ("recording\na.parquet\n./a.parquet\n", "listed twice"),
        ("train\nT1\n", "'recording' column"),
        ("recording\n", "lists no recording"),
    ],
)
def test_manifest_mistakes_are_one_line_errors(tmp_path: Path, text: str, message: str) -> None:
    (tmp_path / "m.csv").write_text(text)
    with pytest.raises(ConfigError, match="m.csv") as exc:
        read_manifest(tmp_path / "m.csv", defaults={"date": "2026-01-01"})
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_scan_directory_leaves_out_tables_and_the_dataset(tmp_path: Path) -> None:
    for name in ("a.parquet", "b.csv", "a.joints.parquet", "o.events.csv", "notes.txt"):
        (tmp_path / name).write_text("x")
    (tmp_path / "ds" / "switch").mkdir(parents=True)
    (tmp_path / "ds" / "switch" / "r.parquet").write_text("x")
    rows = scan_directory(tmp_path, {"train": "T5", "date": "2026-02-01"}, exclude=tmp_path / "ds")
    assert [r.recording.name for r in rows] == ["a.parquet", "b.csv"]
    assert {r.train for r in rows} == {"T5"}
    (tmp_path / "ds" / "status.parquet").write_text("x")  # a dataset is never an input
    assert [r.recording.name for r in scan_directory(tmp_path, {"date": "2026-02-01"})] == [
        "a.parquet",
        "b.csv",
    ]
    with pytest.raises(ConfigError, match="a batch dataset"):
        scan_directory(tmp_path / "ds")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ConfigError, match="no recordings"):
        scan_directory(tmp_path / "empty", exclude=tmp_path / "other")


@pytest.mark.parametrize("out", [".", "..", "sub/.."])
def test_output_dataset_equal_to_or_holding_the_input_is_a_clear_error(
    tmp_path: Path, out: str
) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "a.parquet").write_text("x")
    with pytest.raises(ConfigError, match="is this directory or holds it") as exc:
        scan_directory(tmp_path / "sub", exclude=tmp_path / "sub" / out)
    assert "\n" not in str(exc.value)


def test_detect_system_from_columns() -> None:
    t = np.arange(4) * 5e-4
    long = {c: t for c in ("s1_phase", "s1_count", "s2_phase", "s2_count")}
    assert detect_system(Recording({"t": t, **long})) == "longstator"
    with pytest.raises(RecordingError, match="both long-stator"):
        detect_system(Recording({"t": t, **long, "point1_gap1": t}))
    with pytest.raises(RecordingError, match="neither long-stator"):
        detect_system(Recording({"t": t, "s1_phase": t}))


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> int:
    try:
        main(argv)
    except SystemExit as exc:
        return int(exc.code or 0)
    finally:
        capsys.readouterr()
    return 0


def _same_columns(got: dict[str, np.ndarray], want: dict[str, np.ndarray]) -> None:
    for name, col in want.items():
        if col.dtype.kind == "f":
            np.testing.assert_array_equal(got[name], col, err_msg=name)  # NaN == NaN here
        else:
            assert np.array_equal(got[name], col), name


def test_process_recording_gives_the_per_file_cli_results(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # the CLI feeds 20 ms blocks, the batch one block: the stages promise the same output
    ls = write_longstator(tmp_path / "ls.parquet")
    write_shortstator(tmp_path / "ss.parquet")
    jm = tmp_path / "ss.joints.parquet"
    assert run_cli(["switch", str(ls), "-o", str(tmp_path / "sw.parquet")], capsys) == 0
    argv = ["gaps", str(tmp_path / "ss.parquet"), "-o", str(tmp_path / "ev.parquet")]
    argv += ["--joint-map", str(jm), "--track", str(tmp_path / "tr.parquet")]
    assert run_cli(argv, capsys) == 0
    ds = tmp_path / "ds"
    entries = [
        ManifestEntry(ls, train="T1", date="2026-03-01"),
        ManifestEntry(tmp_path / "ss.parquet", train="T2", date="2026-03-02", joint_map=jm),
    ]
    rows = [process_recording(e, ds) for e in entries]
    assert [r.status for r in rows] == ["ok", "ok"], [r.error for r in rows]
    assert [r.system for r in rows] == ["longstator", "shortstator"]
    assert rows[0].rows == 2001 and rows[0].duration_s == pytest.approx(1.0)

    def part(table: str, e: ManifestEntry) -> dict[str, np.ndarray]:
        path = dataset_path(ds, table, e.train, e.date, recording_id(e.recording))
        return read_table(path, allow_text=True, allow_nan=True)[0]

    want = {
        ("switch", 0): "sw.parquet",
        ("switch_events", 0): "sw.events.parquet",
        ("joint_events", 1): "ev.parquet",
        ("tracks", 1): "tr.parquet",
    }
    for (table, i), name in want.items():
        cli_cols = read_table(tmp_path / name, allow_text=True, allow_nan=True)[0]
        got = part(table, entries[i])
        assert len(got["t"]) == len(cli_cols["t"]) > 0, table
        _same_columns(got, cli_cols)
        assert set(got["recording"]) == {recording_id(entries[i].recording)}
    ev = part("joint_events", entries[1])
    assert set(ev["joint_source"]) == {"map"} and set(ev["side"]) <= {"left", "right"}
    # point 1 is on the left, point 2 on the right (the default vehicle)
    assert set(ev["side"][ev["point"] == 1]) == {"left"}
    assert rows[0].outputs.split(";") == [
        f"switch/train=T1/date=2026-03-01/{recording_id(ls)}.parquet",
        f"switch_events/train=T1/date=2026-03-01/{recording_id(ls)}.parquet",
    ]


def test_a_corrupt_recording_is_a_failed_row_without_outputs(tmp_path: Path) -> None:
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"PAR1 not really")
    row = process_recording(ManifestEntry(bad, date="2026-03-01"), tmp_path / "ds")
    assert row.status == "failed" and "unreadable or truncated file" in row.error
    assert "\n" not in row.error and row.outputs == ""
    assert not (tmp_path / "ds").exists()
    nothing = tmp_path / "none.csv"
    nothing.write_text("t,x\n0,1\n0.001,2\n")
    row = process_recording(ManifestEntry(nothing, date="2026-03-01"), tmp_path / "ds")
    assert row.status == "failed" and "neither long-stator" in row.error
    assert (row.rows, row.system) == (2, "")


def test_batch_into_its_own_input_directory_exits_2(tmp_path: Path) -> None:
    from cli_run import run_cli

    (tmp_path / "a.parquet").write_text("x")
    code, out, err = run_cli(["batch", str(tmp_path), "-o", str(tmp_path)])
    assert code == 2, (out, err)
    assert "is this directory or holds it" in err and "no recordings" not in err
