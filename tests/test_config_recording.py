"""Config validation and the recording contract: every bad input gives one clear error."""

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from maglev_spd.config import (
    LineConfig,
    VehicleConfig,
    line_from_toml_text,
    load_vehicle,
    to_toml_text,
    vehicle_from_toml_text,
)
from maglev_spd.errors import ConfigError, RecordingError, SpdError
from maglev_spd.recording import (
    Recording,
    check_longstator,
    read_recording,
    summarize,
    write_recording,
)


def test_defaults_round_trip_through_toml() -> None:
    v = VehicleConfig()
    assert vehicle_from_toml_text(to_toml_text(v)) == v
    ln = LineConfig()
    assert line_from_toml_text(to_toml_text(ln)) == ln
    assert v.longstator.sensor_spacing_mm == pytest.approx(258.0)


def test_unknown_key_names_key_and_allowed() -> None:
    with pytest.raises(
        ConfigError,
        match=r"key longstator\.sample_perod = 1: unknown key "
        r"\(allowed: .*sample_period_s",
    ):
        vehicle_from_toml_text("[longstator]\nsample_perod = 1\n", "v.toml")


def test_out_of_range_names_value_and_range() -> None:
    with pytest.raises(
        ConfigError,
        match=r"v.toml: key longstator.tooth_slot_period_mm = "
        r"-3.0: .*allowed: >= 10.0 and <= 500.0",
    ):
        vehicle_from_toml_text("[longstator]\ntooth_slot_period_mm = -3.0\n", "v.toml")
    with pytest.raises(ConfigError, match=r"l.toml: key shortstator.spurious_features_per_km"):
        line_from_toml_text("[shortstator]\nspurious_features_per_km = -1.0\n", "l.toml")
    ln = line_from_toml_text("[shortstator]\nspurious_features_per_km = 4.0\n", "l.toml")
    assert ln.shortstator.spurious_features_per_km == 4.0


def test_bad_choice_and_bad_toml() -> None:
    with pytest.raises(ConfigError, match="switching.algorithm = 'magic'"):
        vehicle_from_toml_text('[switching]\nalgorithm = "magic"\n')
    with pytest.raises(ConfigError, match="not valid TOML"):
        vehicle_from_toml_text("[longstator\n")
    with pytest.raises(ConfigError, match="cannot read"):
        load_vehicle(Path("/nonexistent/vehicle.toml"))


def test_config_errors_are_value_errors() -> None:
    assert issubclass(ConfigError, ValueError) and issubclass(ConfigError, SpdError)
    assert issubclass(RecordingError, ValueError)


def _rec(n: int = 50) -> Recording:
    t = np.arange(n) * 5e-4
    phase = np.mod(np.arange(n) * 2.0, 60.0)
    count = (np.arange(n) * 2 // 60).astype(np.int64)
    return Recording(
        {"t": t, "s1_phase": phase, "s1_count": count, "s2_phase": phase, "s2_count": count},
        vehicle_toml=to_toml_text(VehicleConfig()),
        kind="longstator",
    )


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_round_trip(tmp_path: Path, suffix: str) -> None:
    rec = _rec()
    path = tmp_path / f"r{suffix}"
    write_recording(rec, path)
    back = read_recording(path)
    for k in rec.columns:
        np.testing.assert_array_equal(back.columns[k], rec.columns[k])
    assert back.kind == "longstator"
    check_longstator(back)
    if suffix == ".parquet":
        assert back.vehicle_toml == rec.vehicle_toml  # the config travels with the data


def _write_csv(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("body", "pattern"),
    [
        ("t,s1_phase\n0.0,1\n0.0,2\n", r"column 't', row 1: time duplicated"),
        ("t,s1_phase\n0.1,1\n0.0,2\n", r"column 't', row 1: time goes backwards"),
        ("t,s1_phase\n0.0,1\nnan,2\n", r"column 't', row 1: empty or NaN value"),
        ("t,s1_phase\n0.0,1\ninf,2\n", r"column 't', row 1: not finite"),
        ("t,s1_phase\n", r"recording has no rows"),
        ("", r"unreadable or truncated"),
        ("t,s1_phase\n0.0,1\n0.1\n", r"unreadable or truncated"),
        ("t,s1_phase\n0.0,abc\n0.1,2\n", r"column 's1_phase': expected numbers"),
        ("s1_phase\n1\n", r"missing column\(s\) t"),
    ],
)
def test_bad_files(tmp_path: Path, body: str, pattern: str) -> None:
    path = _write_csv(tmp_path / "bad.csv", body)
    with pytest.raises(RecordingError, match=pattern):
        read_recording(path)


def test_truncated_parquet(tmp_path: Path) -> None:
    path = tmp_path / "r.parquet"
    write_recording(_rec(), path)
    data = path.read_bytes()
    path.write_bytes(data[: len(data) // 2])
    with pytest.raises(RecordingError, match=r"r.parquet: unreadable or truncated"):
        read_recording(path)


@pytest.mark.parametrize(
    ("column", "value", "pattern"),
    [
        ("s1_phase", np.nan, r"column 's1_phase', row 7: NaN"),
        ("s2_phase", 60.0, r"column 's2_phase', row 7: phase 60.0 outside \[0, 60\)"),
        ("s1_phase", -0.5, r"row 7: phase -0.5 outside"),
        ("s1_count", 3.5, r"column 's1_count', row 7: count 3.5 is not an integer"),
        ("s2_count", -1, r"column 's2_count', row 7: negative count"),
    ],
)
def test_bad_longstator_values(column: str, value: float, pattern: str) -> None:
    rec = _rec()
    col = rec.columns[column].astype(np.float64)
    col[7] = value
    rec.columns[column] = col
    with pytest.raises(RecordingError, match=pattern):
        check_longstator(rec)


def test_missing_channel() -> None:
    rec = _rec()
    del rec.columns["s2_count"]
    with pytest.raises(RecordingError, match=r"missing column\(s\) s2_count"):
        check_longstator(rec)


@given(st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), min_size=1, max_size=30))
def test_any_phase_column_is_accepted_or_rejected_cleanly(values: list[float]) -> None:
    rec = _rec(len(values))
    rec.columns["s1_phase"] = np.asarray(values, np.float64)
    try:
        check_longstator(rec)
    except RecordingError as exc:
        assert "s1_phase" in str(exc)
    else:
        assert np.all((rec.columns["s1_phase"] >= 0) & (rec.columns["s1_phase"] < 60))


def test_summarize_reports_time_gaps() -> None:
    rec = _rec()
    rec.columns["t"] = np.r_[rec.t[:20], rec.t[20:] + 0.01]
    s = summarize(rec)
    assert s["time_gaps"] == 1 and s["sample_rate_hz"] == pytest.approx(2000.0)
