"""The simulators (long- and short-stator) written block by block: the streamed
recording equals the whole one, value for value and type for type, for any block size
(random streams, filters, edge counters, register lags, the truth validity and the
probe faults carried across blocks)."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest

from maglev_spd.cli import main
from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import InputError
from maglev_spd.recording import write_recording
from maglev_spd.simulation.longstator import (
    PairImperfections,
    simulate_longstator,
    write_longstator,
)
from maglev_spd.simulation.shortstator import (
    ProbeFault,
    SensorImperfections,
    ShortStatorBlocks,
    ShortStatorScenario,
    simulate_shortstator,
)


def same_tables(a_path: Path, b_path: Path) -> list[str]:
    """Columns that differ (schema and metadata must be equal)."""
    a, b = pq.read_table(a_path), pq.read_table(b_path)
    assert a.schema.equals(b.schema, check_metadata=True)
    return [n for n in a.column_names if not np.array_equal(a[n].to_numpy(), b[n].to_numpy())]


@pytest.mark.parametrize(
    ("scenario", "kwargs", "block"),
    [
        ("constant", {"seed": 0}, 700),  # the default scenario and seed
        ("constant", {"seed": 0, "duration_s": 0.25}, 1),  # one sample per block
        ("constant", {"seed": 0, "speed_kmh": 18.0}, 7),
        ("stop-in-gap", {"seed": 1, "sensor_family": "long", "noise": "high"}, 333),
        (
            "reverse",
            {
                "seed": 2,
                "distortion": "abrupt",
                "imperfections": PairImperfections(
                    pair_offset_mm=4.0,
                    phase_zero_deg=(1.0, -2.0),
                    register_lag_samples=(3, 1),
                    start_time_s=12.5,
                ),
            },
            1234,
        ),
        ("accelerate", {"seed": 3}, 5000),
    ],
)
def test_longstator_blocks_equal_whole(
    tmp_path: Path, scenario: str, kwargs: dict, block: int
) -> None:
    whole = simulate_longstator(scenario, **kwargs)
    write_recording(whole, tmp_path / "whole.parquet")
    if block == 1:  # one-sample blocks are slow: keep the run short
        assert len(whole) <= 1_000
    rows, span_s = write_longstator(
        tmp_path / "blocks.parquet", scenario, block_samples=block, **kwargs
    )
    assert rows == len(whole)
    assert span_s == pytest.approx(float(whole.t[-1] - whole.t[0]))
    assert same_tables(tmp_path / "whole.parquet", tmp_path / "blocks.parquet") == []
    assert pq.ParquetFile(tmp_path / "blocks.parquet").num_row_groups == -(-rows // block)


def test_longstator_blocks_see_the_truth_validity(tmp_path: Path) -> None:
    """The long family at high noise loses counts: the validity columns are not trivial,
    so the equality above covers the settled-count rule across blocks."""
    rec = simulate_longstator("stop-in-gap", seed=1, sensor_family="long", noise="high")
    for i in (1, 2):
        valid = rec.columns[f"truth_s{i}_valid"]
        assert valid.any() and not valid.all()


def test_longstator_beyond_600_s_is_written(tmp_path: Path) -> None:
    """Past the whole simulator's limit the recording is still made (shortened here by a
    coarse sample period so the test stays fast)."""
    vehicle = VehicleConfig.model_validate({"longstator": {"sample_period_s": 0.01}})
    with pytest.raises(InputError, match="600"):
        simulate_longstator("constant", duration_s=700.0, vehicle=vehicle)
    rows, span_s = write_longstator(
        tmp_path / "long.parquet", duration_s=700.0, vehicle=vehicle, speed_kmh=0.3
    )
    assert rows == 70_001 and span_s == pytest.approx(700.0)
    t = pq.read_table(tmp_path / "long.parquet", columns=["t"])["t"].to_numpy()
    assert np.all(np.diff(t) > 0)


def test_simulate_cli_takes_any_duration(tmp_path: Path) -> None:
    out = tmp_path / "rec.parquet"
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        with pytest.raises(SystemExit) as exc:
            main(["simulate", "longstator", "-o", str(out), "--duration-s", "-1"])
    assert exc.value.code == 2 and not out.exists()
    with contextlib.redirect_stdout(io.StringIO()):
        with contextlib.suppress(SystemExit):
            main(["simulate", "longstator", "-o", str(out), "--duration-s", "2"])
    write_recording(simulate_longstator(duration_s=2.0), tmp_path / "whole.parquet")
    assert same_tables(tmp_path / "whole.parquet", out) == []


@pytest.mark.parametrize(
    ("scenario", "block"),
    [
        (ShortStatorScenario(seed=1, distance_m=30.0, line_length_m=300.0, points=[1, 2]), 1777),
        (
            ShortStatorScenario(
                motion="shuttle", seed=2, distance_m=12.0, line_length_m=300.0, points=[3]
            ),
            500,
        ),
        (
            ShortStatorScenario(
                seed=3,
                distance_m=25.0,
                line_length_m=300.0,
                points=[1, 2],
                missed_fraction=0.1,
                spurious_per_km=20.0,
                sensor=SensorImperfections.random(np.random.default_rng(5)),
                faults=(
                    ProbeFault(1, 2, "dead", 0.5, "zero"),
                    ProbeFault(1, 3, "stuck", 0.7),
                    ProbeFault(2, 1, "noisy", 0.3),
                    ProbeFault(2, 2, "drift", 0.2),
                    ProbeFault(1, 4, "dropout", 0.1),
                ),
            ),
            999,
        ),
        (ShortStatorScenario(motion="landed", seed=4, points=[1], duration_s=0.05), 1),
    ],
)
def test_shortstator_blocks_equal_whole(
    tmp_path: Path, scenario: ShortStatorScenario, block: int
) -> None:
    v, line = VehicleConfig(), LineConfig()
    sim = simulate_shortstator(v, line, scenario)
    write_recording(sim.recording, tmp_path / "whole.parquet")
    run = ShortStatorBlocks(v, line, scenario, block_samples=block)
    assert run.write(tmp_path / "blocks.parquet") == len(sim.recording)
    assert run.max_position_m == float(sim.recording.columns["truth_position_m"].max())
    assert same_tables(tmp_path / "whole.parquet", tmp_path / "blocks.parquet") == []
    assert {k: list(x) for k, x in run.joints.items()} == {
        k: list(x) for k, x in sim.joints.items()
    }


def test_shortstator_blocks_refuse_more_than_a_day() -> None:
    sc = ShortStatorScenario(distance_m=1e9, line_length_m=300.0, points=[1])
    with pytest.raises(InputError, match="a day"):
        ShortStatorBlocks(VehicleConfig(), LineConfig(), sc)
