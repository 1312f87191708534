"""MDF4 recordings: round trip through read_recording/write_recording; bad files."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("asammdf")
from maglev_spd.cli import main
from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import RecordingError
from maglev_spd.io.mdf import channel_unit
from maglev_spd.recording import read_recording, write_recording
from maglev_spd.simulation.longstator import simulate_longstator
from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator

# asammdf's MDF4.__del__ fails on an object whose open failed (truncated file); harmless.
pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


@pytest.fixture(scope="module")
def long_rec():
    return simulate_longstator("constant", seed=5, duration_s=0.5)


def test_longstator_round_trip(long_rec, tmp_path):
    path = tmp_path / "run.mf4"
    write_recording(long_rec, path)
    back = read_recording(path)
    assert back.kind == "longstator"
    assert back.vehicle_toml == long_rec.vehicle_toml and back.line_toml == long_rec.line_toml
    assert list(back.columns) == list(long_rec.columns)
    for name, col in long_rec.columns.items():
        np.testing.assert_array_equal(back.columns[name], col, err_msg=name)
        assert back.columns[name].dtype == np.asarray(col).dtype, name


def test_shortstator_round_trip_and_units(tmp_path):
    rec = simulate_shortstator(
        VehicleConfig(), LineConfig(), ShortStatorScenario(speed_kmh=36, distance_m=10, points=[1])
    ).recording
    path = tmp_path / "gaps.mf4"
    write_recording(rec, path)
    back = read_recording(path)
    assert back.kind == "shortstator"
    np.testing.assert_array_equal(back.columns["point1_gap3"], rec.columns["point1_gap3"])
    from asammdf import MDF

    with MDF(str(path)) as mdf:
        assert mdf.get("point1_gap1").unit == "mm"
        assert mdf.get("truth_speed_mps").unit == "m/s"


@pytest.mark.parametrize(
    ("name", "unit"),
    [
        ("s1_phase", "deg"),
        ("s2_count", "count"),
        ("point12_gap4", "mm"),
        ("truth_position_m", "m"),
        ("truth_speed_mps", "m/s"),
        ("truth_s1_valid", ""),
    ],
)
def test_units_follow_design_names(name, unit):
    assert channel_unit(name) == unit


def test_bad_and_truncated_files_raise_recording_error(long_rec, tmp_path):
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(b"not an mdf file at all" * 10)
    with pytest.raises(RecordingError, match="bad.mf4"):
        read_recording(bad)
    good = tmp_path / "good.mf4"
    write_recording(long_rec, good)
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(good.read_bytes()[:300])
    with pytest.raises(RecordingError, match="cut.mf4"):
        read_recording(cut)
    with pytest.raises(RecordingError, match="does not exist"):
        read_recording(tmp_path / "missing.mf4")


def test_cli_info_and_switch_accept_mf4(long_rec, tmp_path, capsys):
    path = tmp_path / "run.mf4"
    write_recording(long_rec, path)
    main(["info", str(path)])
    assert "longstator" in capsys.readouterr().out
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(b"\x00" * 64)
    with pytest.raises(SystemExit) as e:
        main(["info", str(bad)])
    assert e.value.code == 2
