"""The way to the first joint, which no joint saw: a station dwell, a departure at once, a
speed unknown at the first sample. The first joint's position carries the σ of that range
(``position_std_m``), is flagged, and a map match waits for the joints after it; the fused
track takes such a position at its σ."""

import numpy as np
import pytest

from maglev_spd.shortstator.fusion import TrainFusion
from maglev_spd.shortstator.position_map import MapMatcher, SnapPositioner

from signals import JOINTS_M, PANEL_LENGTHS_M, profile_crossings

#: departures from a station at 0 m: (phases, start speed [m/s]); the train reaches 8 m/s
DEPARTURES = {
    "dwell 3 s, 0.6 m/s²": [(3.0, 0.0), (8.0 / 0.6, 0.6), (40.0, 0.0)],
    "at once, 1.2 m/s²": [(8.0 / 1.2, 1.2), (40.0, 0.0)],
    "dwell 1 s, 0.9 m/s²": [(1.0, 0.0), (8.0 / 0.9, 0.9), (40.0, 0.0)],
}


@pytest.mark.parametrize("initial_speed_mps", [0.0, None])
@pytest.mark.parametrize("name", list(DEPARTURES))
def test_no_joint_is_named_wrongly_after_a_departure_from_a_station(name, initial_speed_mps):
    t, v, k = profile_crossings(DEPARTURES[name], 0.0, 0.0, missed=set())
    mm = MapMatcher(
        panel_lengths_m=tuple(PANEL_LENGTHS_M),
        joint_positions_m=JOINTS_M,
        initial_position_m=0.0,
        initial_speed_mps=initial_speed_mps,
    )
    out = mm.process(t, v)
    named = out["map_joint"] >= 0
    assert np.array_equal(out["map_joint"][named], k[named])
    err = np.abs(out["position_m"] - np.asarray(JOINTS_M)[k])
    ok = out["position_status"] == "ok"
    assert np.all(err[ok] < 0.01)
    # a dead-reckoned position is within 3σ of its own standard deviation
    dr = np.char.find(out["position_status"].astype(str), "dead-reckoned") >= 0
    assert np.all(err[dr] <= 3 * out["position_std_m"][dr] + 0.01)
    assert np.all(out["position_std_m"][ok] == 0.0)
    # the joints tell within a few events
    assert ok[-5:].all()


@pytest.mark.parametrize("name", list(DEPARTURES))
def test_the_first_joint_dead_reckoned_says_its_sigma(name):
    t, v, k = profile_crossings(DEPARTURES[name], 0.0, 0.0, missed=set())
    out = SnapPositioner(
        tuple(PANEL_LENGTHS_M), initial_position_m=0.0, initial_speed_mps=0.0
    ).process(t, v)
    sd = out["position_std_m"][0]
    status = str(out["position_status"][0])
    assert status.startswith(f"degraded: position dead-reckoned (σ {sd:.1f} m)")
    assert abs(out["position_m"][0] - JOINTS_M[k[0]]) <= 3 * sd


def test_the_fused_track_takes_a_dead_reckoned_position_at_its_sigma():
    # one point, the first event 3 m off with σ 2 m, the next ones exact, 10 m/s
    te = np.array([1.0, 2.0, 3.0, 4.0])
    pos = 10.0 * te + np.array([3.0, 0.0, 0.0, 0.0])
    sd = np.array([2.0, 0.0, 0.0, 0.0])
    args = (np.array([0.0, 4.5]), te, te + 0.001, np.ones(4, int), pos, np.full(4, 10.0))
    with_sd = TrainFusion(output_rate_hz=100.0, event_delay_s=0.0).process(
        *args, ev_position_std_m=sd
    )
    without = TrainFusion(output_rate_hz=100.0, event_delay_s=0.0).process(*args)
    zeros = TrainFusion(output_rate_hz=100.0, event_delay_s=0.0).process(
        *args, ev_position_std_m=np.zeros(4)
    )
    i = np.searchsorted(with_sd["t"], 1.5)
    assert with_sd["position_std_m"][i] >= 2.0 > without["position_std_m"][i]
    assert abs(with_sd["position_m"][i] - 15.0) <= 3 * with_sd["position_std_m"][i]
    # the exact events after it take over
    assert abs(with_sd["position_m"][-1] - 45.0) < 0.05
    # σ 0 is the track without the input, bit for bit
    for key in ("position_m", "speed_mps", "position_std_m"):
        np.testing.assert_array_equal(zeros[key], without[key])


#: a line of mixed panels (12, 9, 6 m), so that its pattern places the train within a
#: few joints
MIXED_M = tuple(float(x) for x in np.cumsum(np.random.default_rng(5).choice([12.0, 9.0, 6.0], 40)))


def test_events_without_speed_after_an_unknown_start_leave_the_position_unknown():
    # cruising at 15 m/s from an unknown speed; the first three events alarm (no speed):
    # "standing at the start" would put them at the start, metres off; the map matcher
    # says it does not know and finds the train on the map from the events after
    t, v, k = profile_crossings([(25.0, 0.0)], 0.0, 15.0, missed=set(), positions_m=MIXED_M)
    v = v.copy()
    v[:3] = np.nan
    out = MapMatcher(
        panel_lengths_m=(12.0, 9.0, 6.0),
        joint_positions_m=MIXED_M,
        initial_position_m=0.0,
        initial_speed_mps=None,
    ).process(t, v)
    st = out["position_status"].astype(str)
    assert np.all(np.isnan(out["position_m"][:3]))
    assert all("position unknown" in s for s in st[:3])
    err = np.abs(out["position_m"] - np.asarray(MIXED_M)[k])
    named = out["map_joint"] >= 0
    assert named[-5:].all() and np.array_equal(out["map_joint"][named], k[named])
    assert np.all(err[np.isfinite(err)] < 0.01)
