"""Fault rows independent of joints: with fewer than two healthy probes no crossing can
give a speed, so the point says so at once, standing or moving, in the events table."""

import functools

import numpy as np
import pytest
from hypothesis import given, settings

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.shortstator.pipeline import GapPointPipeline, analyze_gaps
from maglev_spd.simulation.shortstator import ProbeFault, ShortStatorScenario, simulate_shortstator

from stage_contract import check_stage_contract, split_points

V, L = VehicleConfig(), LineConfig()


def _standing(dead, onset_s=0.5, value="zero", duration_s=2.0):
    sc = ShortStatorScenario(
        motion="landed",
        duration_s=duration_s,
        points=[1],
        faults=tuple(ProbeFault(1, p, "dead", onset_s, value) for p in dead),
        seed=3,
    )
    c = simulate_shortstator(V, L, sc).recording.columns
    return c["t"], [c[f"point1_gap{j}"].astype(float) for j in range(1, 5)]


@pytest.mark.parametrize("dead", [(1, 2, 3), (2, 3, 4), (1, 2, 3, 4)])
@pytest.mark.parametrize("value", ["zero", "max"])
def test_three_or_more_dead_probes_alarm_with_no_joint_seen(dead, value):
    t, gaps = _standing(dead, value=value)
    ev = analyze_gaps(t, {1: gaps}, V, L, initial_position_m=60.0)
    st = ev["status"].astype(str)
    assert len(st) >= 1 and all(s.startswith("fault: ") and "(alarm)" in s for s in st)
    # at the onset (within the fault monitor's judgement), naming every dead probe at last
    assert 0.5 <= ev["t"][0] <= 0.5 + 0.15
    assert all(f"probe {p} " in st[-1] for p in dead)
    assert np.all(np.isnan(ev["speed_mps"])) and np.all(ev["point"] == 1)


@pytest.mark.parametrize("dead", [(), (2,), (1, 3), (2, 4)])
def test_two_healthy_probes_raise_no_fault_row(dead):
    t, gaps = _standing(dead)
    ev = analyze_gaps(t, {1: gaps}, V, L, initial_position_m=60.0)
    assert len(ev["t"]) == 0


def test_fault_rows_are_the_same_with_and_without_the_fused_kernel():
    t, gaps = _standing((1, 2, 4))
    a = GapPointPipeline(V, initial_position_m=60.0).process(t, *gaps)
    b = GapPointPipeline(V, initial_position_m=60.0, fused=False).process(t, *gaps)
    assert len(a["t"]) >= 1
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


_T, _GAPS = _standing((1, 2, 3), onset_s=0.2, duration_s=0.6)


@settings(max_examples=15, deadline=None)
@given(data=split_points(len(_T)))
def test_contract_through_a_fault_alarm(data):
    check_stage_contract(
        functools.partial(GapPointPipeline, V, initial_position_m=60.0), [_T, *_GAPS], data
    )


@pytest.mark.parametrize("kind", ["stuck", "noisy"])
@pytest.mark.parametrize("motion", ["landed", "constant"])
def test_three_faulty_probes_of_any_kind_alarm_with_no_joint_seen(kind, motion):
    # three noisy probes: against the median of the others (noisy too) none was noisy
    sc = ShortStatorScenario(
        motion=motion,
        duration_s=2.0 if motion == "landed" else None,
        distance_m=15.0,
        speed_kmh=30.0,
        points=[1],
        faults=tuple(ProbeFault(1, p, kind, 0.5) for p in (1, 2, 3)),
        seed=3,
    )
    c = simulate_shortstator(V, L, sc).recording.columns
    gaps = [c[f"point1_gap{j}"].astype(float) for j in range(1, 5)]
    ev = analyze_gaps(c["t"], {1: gaps}, V, L, initial_position_m=60.0)
    st = ev["status"].astype(str)
    rows = np.char.find(st, "fewer than two healthy probes") >= 0
    assert rows.any(), st
    first = float(ev["t"][rows][0])
    assert 0.5 <= first <= 0.5 + 0.3  # within the monitor's judgement of the onset
    assert all(f"probe {p} {kind}" in str(st[rows][-1]) for p in (1, 2, 3))
    # and no speed after the onset from the three faulty probes' bumps
    after = ev["t"] > first
    assert np.all(np.isnan(ev["speed_mps"][after]))
