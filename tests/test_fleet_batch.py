"""``maglev-spd batch`` on dask.distributed: a local cluster of 2 worker processes, an
existing scheduler, a corrupt recording among good ones, and a rerun that skips what is
done (the ``cluster`` extra; skipped without it)."""

from __future__ import annotations

import os
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path

import pytest

pytest.importorskip("distributed")

import pyarrow.dataset as pads
import pyarrow.parquet as pq

from maglev_spd.cli import main
from maglev_spd.fleet.batch import recording_id
from maglev_spd.fleet.cluster import run_batch
from maglev_spd.fleet.manifest import read_manifest

from fleet_data import write_longstator, write_shortstator


def run_cli(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, " ".join(cap.out.split()), cap.err  # stdout unwrapped (long paths)


def status_rows(ds: Path) -> dict[str, dict[str, object]]:
    rows = pq.read_table(ds / "status.parquet").to_pylist()
    return {Path(str(r["path"])).name: r for r in rows}


@pytest.fixture(scope="module")
def fleet(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("fleet")
    write_longstator(d / "ls.parquet", seed=2)
    write_shortstator(d / "ss.parquet", seed=3)
    (d / "bad.parquet").write_bytes(b"PAR1 this is not a parquet file")
    (d / "fleet.csv").write_text(
        "recording,train,date,joint_map\n"
        "ls.parquet,T01,2026-03-01,\n"
        "ss.parquet,T02,2026-03-02,ss.joints.parquet\n"
        "bad.parquet,T02,2026-03-02,\n"
    )
    return d


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """An existing cluster to hand to ``--scheduler``: in-process, one thread (cheap)."""
    from distributed import LocalCluster

    with LocalCluster(
        n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None
    ) as cluster:
        yield cluster.scheduler_address


def test_two_local_workers_process_the_fleet_and_report_the_corrupt_file(
    fleet: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = fleet / "ds"
    code, out, err = run_cli(
        ["batch", str(fleet / "fleet.csv"), "-o", str(ds), "--workers", "2"], capsys
    )
    assert code == 2, err
    assert "bad.parquet: unreadable or truncated file" in err
    assert "1 of 3 recording(s) failed" in err and "Traceback" not in err
    assert "2 ok, 1 failed, 0 skipped" in out and "2 worker(s)" in out
    rows = status_rows(ds)
    assert {k: r["status"] for k, r in rows.items()} == {
        "ls.parquet": "ok",
        "ss.parquet": "ok",
        "bad.parquet": "failed",
    }
    assert rows["ss.parquet"]["system"] == "shortstator" and rows["ss.parquet"]["rows"] > 0
    # hive partitions by train and date, read back with pyarrow.dataset
    events = pads.dataset(ds / "joint_events", partitioning="hive", format="parquet").to_table()
    assert set(events.column("train").to_pylist()) == {"T02"}
    assert set(events.column("recording").to_pylist()) == {recording_id(fleet / "ss.parquet")}
    switch = pads.dataset(ds / "switch", partitioning="hive", format="parquet").to_table()
    assert switch.num_rows == rows["ls.parquet"]["rows"]
    assert sorted(p.parent.name for p in (ds / "tracks").rglob("*.parquet")) == ["date=2026-03-02"]
    assert not list(ds.rglob("*.partial*"))


def test_a_rerun_on_an_existing_scheduler_skips_the_finished_recordings(
    fleet: Path, scheduler: str, capsys: pytest.CaptureFixture[str]
) -> None:
    ds = fleet / "ds-rerun"
    argv = ["batch", str(fleet / "fleet.csv"), "-o", str(ds), "--scheduler", scheduler]
    code, out, err = run_cli(argv, capsys)
    assert code == 2 and "2 ok, 1 failed, 0 skipped" in out, err
    before = {p: p.stat().st_mtime_ns for p in ds.rglob("*.parquet") if p.name != "status.parquet"}
    code, out, err = run_cli(argv, capsys)
    # the corrupt file is tried again (it is not done); the two others are skipped
    assert code == 2 and "0 ok, 1 failed, 2 skipped" in out, err
    after = {p: p.stat().st_mtime_ns for p in ds.rglob("*.parquet") if p.name != "status.parquet"}
    assert after == before
    # a changed input is done again; its previous partition's files are removed
    entries = read_manifest(fleet / "fleet.csv")
    moved = [replace(e, train="T09") if e.recording.name == "ls.parquet" else e for e in entries]
    moved = moved[:2]
    summary = run_batch(moved, ds, scheduler=scheduler)
    assert [r.recording for r in summary.ran] == [recording_id(fleet / "ls.parquet")]
    assert summary.skipped == [recording_id(fleet / "ss.parquet")]
    trains = sorted(p.parent.parent.name for p in (ds / "switch").rglob("*.parquet"))
    assert trains == ["train=T09"]


def test_an_unreachable_scheduler_is_a_one_line_error(
    fleet: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr("maglev_spd.fleet.cluster.CONNECT_TIMEOUT_S", 1.0)
    argv = ["batch", str(fleet / "fleet.csv"), "-o", str(tmp_path / "ds"), "--force"]
    argv += ["--scheduler", "tcp://127.0.0.1:9"]
    code, _, err = run_cli(argv, capsys)
    assert code == 2 and "--scheduler tcp://127.0.0.1:9: cannot connect" in err, err
    assert len(err.strip().splitlines()) == 1


@pytest.mark.skipif(os.name != "posix", reason="file modes")
def test_a_dataset_path_that_is_a_file_is_refused(
    fleet: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    target = tmp_path / "ds"
    target.write_text("x")
    code, _, err = run_cli(["batch", str(fleet / "fleet.csv"), "-o", str(target)], capsys)
    assert code == 2 and "is a file" in err


def test_a_directory_with_the_options_as_defaults(
    tmp_path: Path, scheduler: str, capsys: pytest.CaptureFixture[str]
) -> None:
    (tmp_path / "logs").mkdir()
    write_longstator(tmp_path / "logs" / "a.parquet", seed=4, duration_s=0.5)
    ds = tmp_path / "logs" / "ds"  # inside the folder: never taken for a recording
    argv = ["batch", str(tmp_path / "logs"), "-o", str(ds), "--scheduler", scheduler]
    argv += ["--train", "T5", "--date", "2026-01-02"]
    code, out, err = run_cli(argv, capsys)
    assert code == 0, err
    assert "1 ok, 0 failed, 0 skipped" in out
    (part,) = (ds / "switch").rglob("*.parquet")
    assert part.parent.relative_to(ds).as_posix() == "switch/train=T5/date=2026-01-02"
    code, out, err = run_cli(argv, capsys)  # the dataset is not an input the second time
    assert code == 0 and "0 ok, 0 failed, 1 skipped" in out, err
