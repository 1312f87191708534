"""``ms.switch``/``ms.gaps``/``ms.fuse`` (pandas in and out) equal the commands' tables."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import maglev_spd as ms
from maglev_spd.errors import InputError
from maglev_spd.recording import read_table, write_recording
from maglev_spd.shortstator.joint_table import write_joint_table

from cli_run import run_cli


def _assert_same(frame: pd.DataFrame, path: Path) -> None:
    cols, _ = read_table(path, allow_text=True, allow_nan=True)
    assert list(frame.columns) == list(cols)
    for c in cols:
        a, b = frame[c].to_numpy(), np.asarray(cols[c])
        if a.dtype.kind in "fc":
            np.testing.assert_array_equal(a, b, err_msg=c)
        else:
            assert [str(x) for x in a] == [str(x) for x in b], c


def test_switch_equals_the_command(tmp_path: Path) -> None:
    rec = ms.simulate_longstator("stop-in-gap", seed=3, duration_s=2.0)
    write_recording(rec, tmp_path / "rec.parquet")
    assert (
        run_cli(["switch", str(tmp_path / "rec.parquet"), "-o", str(tmp_path / "out.parquet")])[0]
        == 0
    )
    samples, events = ms.switch(tmp_path / "rec.parquet")
    _assert_same(samples, tmp_path / "out.parquet")
    _assert_same(events, tmp_path / "out.events.parquet")
    # a DataFrame in gives the same samples (the recording's embedded config is the default)
    frame = pd.DataFrame(rec.columns)
    same, _ = ms.switch(frame, ms.VehicleConfig(), block_s=0.02)
    pd.testing.assert_frame_equal(same, samples)


def test_gaps_and_fuse_equal_the_commands(tmp_path: Path) -> None:
    sim = ms.simulate_shortstator(
        ms.VehicleConfig(),
        ms.LineConfig(),
        ms.ShortStatorScenario(speed_kmh=40.0, distance_m=40.0, points=[1, 2]),
    )
    write_recording(sim.recording, tmp_path / "rec.parquet")
    write_joint_table(sim.joints, tmp_path / "joints.parquet")
    args = ["--joint-map", str(tmp_path / "joints.parquet")]
    assert (
        run_cli(["gaps", str(tmp_path / "rec.parquet"), "-o", str(tmp_path / "ev.parquet"), *args])[
            0
        ]
        == 0
    )
    assert (
        run_cli(["fuse", str(tmp_path / "rec.parquet"), "-o", str(tmp_path / "tr.parquet"), *args])[
            0
        ]
        == 0
    )
    ev = ms.gaps(tmp_path / "rec.parquet", joint_map=tmp_path / "joints.parquet")
    _assert_same(ev, tmp_path / "ev.parquet")
    track = ms.fuse(tmp_path / "rec.parquet", joint_map=tmp_path / "joints.parquet")
    _assert_same(track, tmp_path / "tr.parquet")
    # the joint map as a DataFrame, the recording as a DataFrame, fed in 0.1 s blocks
    joints = pd.DataFrame(sim.joints)
    again = ms.gaps(pd.DataFrame(sim.recording.columns), joint_map=joints, block_s=0.1)
    pd.testing.assert_frame_equal(again, ev)


def test_bad_input_is_one_clear_error() -> None:
    with pytest.raises(InputError, match="pandas.DataFrame, got list"):
        ms.switch([1, 2, 3])
    with pytest.raises(ms.RecordingError, match="missing column"):
        ms.switch(pd.DataFrame({"t": [0.0, 5e-4]}))
