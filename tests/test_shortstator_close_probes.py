"""Probes close enough for two to be over one joint at once (uneven 0/38/104/147 mm).

The probes' bumps overlap in time (probes 1–2 and 3–4 are closer than a bump's 50–80 mm
length); the crossing detector must time each probe's own bump, with no probe called
faulty or inconsistent for its neighbour's bump, and the speed and position must be as
good as with the default 80 mm spacing.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from maglev_spd.config import GapSensorConfig, LineConfig, VehicleConfig
from maglev_spd.dsp.shortstator_filters import ProbeFilter
from maglev_spd.evaluation.contract_shortstator import evaluate_joint_events_contract
from maglev_spd.shortstator.faults import ProbeFaultMonitor
from maglev_spd.shortstator.joints import CrossingDetector, near_masks
from maglev_spd.shortstator.kernel import run_fused
from maglev_spd.shortstator.pipeline import GapPointPipeline, analyze_gaps
from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator

from stage_contract import check_stage_contract, split_points

OFFSETS_MM = [0.0, 38.0, 104.0, 147.0]
V = VehicleConfig(gap_sensor=GapSensorConfig(probe_offsets_mm=OFFSETS_MM))
L = LineConfig()
SPEED_P99_KMH = 0.3  # the default spacing gives 0.12 at 100 km/h
POSITION_P99_M = 0.02  # and 0.006 m with the map
FALSE_FAULT_RATE = 0.001  # a healthy probe is (almost) never marked faulty


def _sim(kmh: float, seed: int, distance_m: float = 100.0):
    sc = ShortStatorScenario(speed_kmh=kmh, distance_m=distance_m, points=[1, 2, 3, 4], seed=seed)
    return simulate_shortstator(V, L, sc)


@pytest.mark.parametrize(("kmh", "seed"), [(100.0, 1), (60.0, 2), (20.0, 3)])
@pytest.mark.parametrize("speed", ["lsq", "pair"])
def test_close_uneven_probes_time_every_joint_without_false_faults(kmh, seed, speed):
    sim = _sim(kmh, seed)
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    ev = analyze_gaps(
        c["t"],
        chans,
        V,
        L,
        initial_position_m=float(c["truth_position_m"][0]),
        joint_map=sim.joints,
        speed=speed,
        position="map",
    )
    m = evaluate_joint_events_contract(ev, c, V, sim.joints, points=sim.points)
    assert m["recall"] == 1.0 and m["precision"] == 1.0 and m["wrong_names"] == 0
    assert m["false_fault_marks"] <= FALSE_FAULT_RATE * m["healthy_crossings"]
    assert m["false_alarms"] == 0
    assert m["speed_err_kmh"]["all"]["p99"] < SPEED_P99_KMH
    assert m["position_err_m"]["p99"] < POSITION_P99_M


def test_near_masks_follow_the_configured_offsets():
    # reach 80 mm (40 mm footprint + 40 mm joint): 1-2, 2-3 and 3-4 are neighbours
    assert near_masks(tuple(OFFSETS_MM), 4, 80.0).tolist() == [0b0011, 0b0111, 0b1110, 0b1100]
    # the default 80 mm spacing: none (the detector then works as without offsets)
    assert near_masks((0.0, 80.0, 160.0, 240.0), 4, 80.0).tolist() == [1, 2, 4, 8]


@pytest.fixture(scope="module")
def close_run():
    sim = simulate_shortstator(
        V, L, ShortStatorScenario(speed_kmh=60.0, distance_m=15.0, points=[1], seed=7)
    )
    c = sim.recording.columns
    return c["t"], [c[f"point1_gap{j}"].astype(np.float64) for j in range(1, 5)]


@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=split_points(4500))
def test_contract_with_close_probes(close_run, data):
    t, gaps = close_run
    f = ProbeFilter(4).process(*gaps)
    codes = ProbeFaultMonitor(4).process(*gaps)
    ins = [t, *[f[f"s{j}"] for j in range(1, 5)], *[codes[f"fault{j}"] for j in range(1, 5)]]
    check_stage_contract(lambda: CrossingDetector(4, probe_offsets_mm=tuple(OFFSETS_MM)), ins, data)
    check_stage_contract(
        functools.partial(GapPointPipeline, V, offset_m=1.0, initial_position_m=60.0),
        [t, *gaps],
        data,
    )


def test_fused_kernel_equals_separate_stages_with_close_probes(close_run):
    # the four-probe kernel (state in locals) and the general one (state in arrays) apply
    # the close-probe reference alike
    t, gaps = close_run
    x = np.vstack(gaps)
    x[2, ::53] = np.nan
    mk = lambda: (  # noqa: E731
        ProbeFilter(4),
        ProbeFaultMonitor(4),
        CrossingDetector(4, probe_offsets_mm=tuple(OFFSETS_MM)),
    )
    fused, alone = mk(), mk()
    got = run_fused(*fused, t, x)
    f = alone[0].process(*x)
    codes = alone[1].process(*x)
    s = [f[f"s{j}"] for j in range(1, 5)]
    want = alone[2].process(t, *s, *[codes[f"fault{j}"] for j in range(1, 5)])
    assert len(want["t_cross"]) >= 8
    for k in want:
        np.testing.assert_array_equal(got[k], want[k], err_msg=k)
    for k, v in alone[2].snapshot().items():
        np.testing.assert_array_equal(fused[2].snapshot()[k], v, err_msg=k)


@pytest.mark.parametrize("command", ["gaps", "fuse"])
def test_a_recording_in_milliseconds_is_refused(tmp_path, capsys, command):
    from maglev_spd.cli import main
    from maglev_spd.recording import Recording, write_recording

    sim = simulate_shortstator(
        V, L, ShortStatorScenario(speed_kmh=36.0, distance_m=20.0, points=[1], seed=3)
    )
    cols = dict(sim.recording.columns)
    path = tmp_path / "r.parquet"
    write_recording(Recording(columns=cols, vehicle_toml=sim.recording.vehicle_toml), path)
    args = [command, str(path), "-o", str(tmp_path / "o.parquet")]
    main(args)  # in seconds: accepted
    cols["t"] = cols["t"] * 1000.0  # the same recording with t in milliseconds
    write_recording(Recording(columns=cols, vehicle_toml=sim.recording.vehicle_toml), path)
    capsys.readouterr()
    with pytest.raises(SystemExit) as exc:
        main(args)
    err = capsys.readouterr().err
    assert exc.value.code == 2
    assert "sample rate 5 Hz" in err and "5000 Hz" in err and "column 't'" in err
