"""Bounded-memory streaming (maglev_spd.streaming): a recording read in batches and the
result written incrementally give exactly the whole-file results, for any batch and block
size; the batches are checked like a whole file (rows counted in the whole file)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import maglev_spd.streaming as streaming
from maglev_spd.config import VehicleConfig
from maglev_spd.errors import RecordingError
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.recording import Recording, read_table, write_recording
from maglev_spd.simulation.longstator import simulate_longstator
from maglev_spd.streaming import RecordingStream, TableWriter

from cli_run import run_cli

V = VehicleConfig()
CHANNELS = ("s1_phase", "s1_count", "s2_phase", "s2_count")


@pytest.fixture(scope="module")
def long_rec(tmp_path_factory: pytest.TempPathFactory) -> tuple[Recording, Path]:
    rec = simulate_longstator("stop-in-gap", seed=2, duration_s=4.0)
    cols = dict(rec.columns)
    t = np.asarray(cols["t"])
    cols["t"] = np.where(np.arange(len(t)) >= 5000, t + 3.0, t)  # and a hole in t
    rec = Recording(cols, vehicle_toml=rec.vehicle_toml, line_toml=rec.line_toml, kind=rec.kind)
    path = tmp_path_factory.mktemp("stream") / "ls.parquet"
    write_recording(rec, path)
    return rec, path


def whole_switch(rec: Recording) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    sw = switcher_from_config(V.longstator, V.switching)
    run = run_switching(
        rec.columns,
        sw,
        tooth_slot_period_mm=V.longstator.tooth_slot_period_mm,
        sample_period_s=V.longstator.sample_period_s,
        count_modulus=V.longstator.count_modulus,
    )
    return run.output, run.events


@pytest.mark.parametrize(
    ("suffix", "batch_rows", "block_ms"),
    [(".parquet", 1000, 0.0), (".parquet", 4999, 20.0), (".parquet", 65536, 5000.0),
     (".csv", 3001, 7.5)],
)  # fmt: skip
def test_streamed_switch_equals_the_whole_file_run(
    long_rec: tuple[Recording, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    suffix: str,
    batch_rows: int,
    block_ms: float,
) -> None:
    rec, path = long_rec
    if suffix == ".csv":
        path = tmp_path / "ls.csv"
        write_recording(Recording({k: rec.columns[k] for k in ("t", *CHANNELS)}), path)
    monkeypatch.setattr(streaming, "DEFAULT_BATCH_ROWS", batch_rows)
    out = tmp_path / f"o{suffix}"
    code, _, err = run_cli(["switch", str(path), "-o", str(out), "--block-ms", str(block_ms)])
    assert code == 0, err
    got = read_table(out, allow_nan=True)[0]
    ev = read_table(out.with_name("o.events" + suffix), allow_text=True)[0]
    want, want_ev = whole_switch(rec)
    assert list(got) == list(want)
    for k in want:
        if suffix == ".csv" and want[k].dtype.kind == "f":  # text keeps 17 digits
            np.testing.assert_allclose(got[k], want[k], rtol=1e-15, atol=0, err_msg=k)
        else:
            np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    assert list(ev["kind"]) == list(want_ev["kind"])
    np.testing.assert_array_equal(ev["index"], want_ev["index"])
    if suffix == ".parquet" and batch_rows < 5000:  # written in row groups, not at once
        import pyarrow.parquet as pq

        assert pq.ParquetFile(out).metadata.num_row_groups > 1


def test_batches_are_checked_with_whole_file_rows(tmp_path: Path) -> None:
    t = np.arange(100) * 1e-3
    t[57] = t[56]
    path = tmp_path / "r.parquet"
    write_recording(Recording({"t": t, "x": np.ones(100)}), path)
    with pytest.raises(RecordingError, match=r"r.parquet, column 't', row 57: time duplicated"):
        list(RecordingStream(path, batch_rows=10).batches())
    csv = tmp_path / "r.csv"
    lines = ["t,x", *(f"{k * 1e-3},1.0" for k in range(100))]
    lines[74] = "0.073,"  # data row 73: an empty value
    csv.write_text("\n".join(lines) + "\n")
    with pytest.raises(RecordingError, match=r"r.csv, column 'x', row 73: empty or NaN"):
        list(RecordingStream(csv, batch_rows=10).batches())
    with pytest.raises(RecordingError, match=r"missing column\(s\) y"):
        list(RecordingStream(path).batches(["t", "y"]))


def test_table_writer_is_atomic(tmp_path: Path) -> None:
    """An error while writing leaves the old file and no temporary file."""
    out = tmp_path / "o.parquet"
    out.write_bytes(b"old")
    with pytest.raises(RuntimeError), TableWriter(out) as w:
        w.write({"a": np.arange(3)})
        raise RuntimeError("cut")
    assert out.read_bytes() == b"old" and sorted(p.name for p in tmp_path.iterdir()) == [
        "o.parquet"
    ]
    with TableWriter(out) as w:
        for k in range(3):
            w.write({"a": np.arange(k * 2, k * 2 + 2)})
    assert read_table(out)[0]["a"].tolist() == [0, 1, 2, 3, 4, 5]


@pytest.fixture(scope="module")
def short_rec(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("stream_ss")
    path = d / "ss.parquet"
    code, _, err = run_cli(
        ["simulate", "shortstator", "-o", str(path), "--distance-m", "40", "--points", "1,3",
         "--speed-kmh", "50"]
    )  # fmt: skip
    assert code == 0, err
    from maglev_spd.recording import read_recording

    rec = read_recording(path)
    cols = dict(rec.columns)
    t = np.asarray(cols["t"])
    cols["t"] = np.where(np.arange(len(t)) >= len(t) // 2, t + 1.0, t)  # a hole in t
    holed = d / "hole.parquet"
    write_recording(
        Recording(cols, vehicle_toml=rec.vehicle_toml, line_toml=rec.line_toml, kind=rec.kind),
        holed,
    )
    return holed


@pytest.mark.parametrize(("batch_rows", "block"), [(1000, []), (7777, ["--block-s", "0.02"])])
def test_streamed_gaps_and_fuse_equal_the_whole_file_run(
    short_rec: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, batch_rows: int, block: list
) -> None:
    from maglev_spd.config import recording_configs
    from maglev_spd.recording import read_recording
    from maglev_spd.shortstator.joint_table import joint_table_path, read_joint_table
    from maglev_spd.shortstator.run import run_fusion, run_gaps

    joints = joint_table_path(short_rec.with_name("ss.parquet"))
    rec = read_recording(short_rec)
    v, ln = recording_configs(rec, None, None)
    # the CLI's rule with a joint map and no start given: unknown, found on the map
    want = run_gaps(rec, v, ln, joint_map=read_joint_table(joints), initial_position_m=None)
    want_tr = run_fusion(rec, want, v)
    monkeypatch.setattr(streaming, "DEFAULT_BATCH_ROWS", batch_rows)
    ev_path, tr_path = tmp_path / "ev.parquet", tmp_path / "tr.parquet"
    argv = ["gaps", str(short_rec), "-o", str(ev_path), "--joint-map", str(joints), *block]
    code, _, err = run_cli([*argv, "--track", str(tr_path)])
    assert code == 0, err
    got = read_table(ev_path, allow_text=True, allow_nan=True)[0]
    assert len(got["t"]) > 4
    for k in got:
        if k == "status":
            assert list(got[k]) == [str(s) for s in want[k]]
        else:
            np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    tr = read_table(tr_path, allow_nan=True)[0]
    for k in want_tr:
        np.testing.assert_array_equal(tr[k], want_tr[k], err_msg=k)
    fused = tmp_path / "fuse.parquet"
    code, _, err = run_cli(["fuse", str(short_rec), "-o", str(fused), "--joint-map", str(joints)])
    assert code == 0, err
    tr2 = read_table(fused, allow_nan=True)[0]
    for k in want_tr:
        np.testing.assert_array_equal(tr2[k], want_tr[k], err_msg=k)
