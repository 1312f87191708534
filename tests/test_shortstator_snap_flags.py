"""Panel snapping without a map when a decision is ambiguous (the goal: no silently wrong
position). An unseen stop that explains an interval as well as a missed joint, a
crawl's uncertain interval between panels 3 m apart, a reversal at a stop: without a map
nothing later tells which was right, so ``SnapPositioner`` flags the event and every one
after it (``position_status`` ``degraded: position uncertain by … m since t=… s``) instead
of reporting a position that may be whole panels off as ``ok``. The flag never changes a
decision: the positions are those of ``ambiguity_margin=0``, bit for bit.

The event streams are exact crossings of piecewise-constant-acceleration profiles (as in
``tests/signals.py``, shared with ``test_shortstator_mapmatch.py``) over 12 m panels with
9 m and 6 m closure panels.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings

from maglev_spd.shortstator.position_map import FIRST, SnapPositioner, interval_distance

from signals import JOINTS_M, profile_crossings, reversal_after_missed_stream, unseen_stop_stream
from stage_contract import check_stage_contract, split_points

PANELS_M = (12.0, 9.0, 6.0)


def _crossings(phases, x0, v0, missed):
    """:func:`signals.profile_crossings` with the true probe-1 positions [m] of the joints."""
    t, v, k = profile_crossings(phases, x0, v0, missed)
    return t, v, np.asarray(JOINTS_M)[k]


def _unseen_stop():
    t, v, k, v0 = unseen_stop_stream()
    return t, v, np.asarray(JOINTS_M)[k], v0


def _reversal_after_missed():
    t, v, k, v0 = reversal_after_missed_stream()
    return t, v, np.asarray(JOINTS_M)[k], v0


STREAMS = {"unseen_stop": _unseen_stop, "reversal_after_missed": _reversal_after_missed}


def _snap(stream, **kw):
    t, v, _x, v0 = stream
    return SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=v0, **kw).process(
        t, v
    )


@pytest.mark.parametrize("name", list(STREAMS))
def test_a_position_that_may_have_slipped_is_flagged(name):
    stream = STREAMS[name]()
    out = _snap(stream)
    err = out["position_m"] - stream[2]
    status = out["position_status"]
    flagged = status != "ok"
    assert np.abs(err).max() > 1.0  # a slip the stream provokes ...
    assert not np.any((np.abs(err) > 1.0) & ~flagged)  # ... is never reported ok
    # from the ambiguous decision on, every event carries the caveat with its range
    uncertain = np.char.startswith(status.astype(str), "degraded: position uncertain by ")
    first = int(np.flatnonzero(uncertain)[0])
    assert uncertain[first:].all() and np.abs(err[:first]).max() < 0.1
    assert f"since t={stream[0][first]:.3f} s" in str(status[-1])


@pytest.mark.parametrize("name", list(STREAMS))
def test_the_flag_changes_no_position(name):
    # the check can fail: without it the same (slipped) positions are reported ok
    stream = STREAMS[name]()
    plain = _snap(stream, ambiguity_margin=0.0)
    assert not any("uncertain" in s for s in plain["position_status"])
    assert np.abs(plain["position_m"] - stream[2]).max() > 1.0
    np.testing.assert_array_equal(_snap(stream)["position_m"], plain["position_m"])


def test_the_uncertainty_names_the_alternative_shift():
    # the unseen stop was taken for a stop (12 m): the alternative is the missed joint, one
    # panel further on; the position may be short by 12 m, and it is
    stream = _unseen_stop()
    out = _snap(stream)
    status = out["position_status"].astype(str)
    first = int(np.flatnonzero(np.char.startswith(status, "degraded: position uncertain"))[0])
    assert "+12.0 m since" in status[first]
    np.testing.assert_allclose(out["position_m"][first] - stream[2][first], -12.0, atol=0.01)


def test_a_clear_run_is_not_flagged():
    # cruising at 15 m/s over the same panels with one missed joint: nothing is ambiguous
    t, v, x = _crossings([(300.0 / 15.0, 0.0)], 0.0, 15.0, missed={5})
    out = SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=15.0).process(t, v)
    np.testing.assert_allclose(out["position_m"], x, atol=1e-6)
    assert np.all(out["position_status"] == "ok")


def _sigma_in(status: str) -> float:
    """The σ [m] a ``position dead-reckoned (σ … m)`` status gives."""
    return float(status.split("(σ ")[1].split(" m")[0])


def test_a_first_joint_dead_reckoned_from_rest_is_flagged():
    # a dwell of 2 s at the station, then 0.6 m/s²: nothing before the first joint tells
    # when the train left, so the first joint is integrated, not snapped, off by metres and
    # flagged with a σ that covers it; the one-event-late revision (the slope after it
    # places the departure) corrects the anchor, so the later joints are exact
    t, v, x = _crossings([(2.0, 0.0), (12.0, 0.6), (10.0, 0.0)], 0.0, 0.0, missed=set())
    out = SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=0.0).process(t, v)
    err = out["position_m"] - x
    first = str(out["position_status"][0])
    assert abs(err[0]) > 1.0 and np.abs(err[1:]).max() < 0.1
    assert first.startswith("degraded: position dead-reckoned")
    assert abs(err[0]) <= 3 * _sigma_in(first)


def test_a_first_joint_after_a_departure_at_once_is_within_its_sigma():
    # leaving at once at 0.6 m/s²: the same events' timing, and the first joint's σ spans
    # both departures (the old model assumed 1 m/s² from the first sample and put a
    # station dwell's first joint metres off with a σ that did not cover it)
    t, v, x = _crossings([(12.0, 0.6), (10.0, 0.0)], 0.0, 0.0, missed=set())
    out = SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=0.0).process(t, v)
    err = out["position_m"] - x
    first = str(out["position_status"][0])
    assert first.startswith("degraded: position dead-reckoned")
    assert abs(err[0]) <= 3 * _sigma_in(first) and np.abs(err[1:]).max() < 0.1
    assert np.all(out["position_status"][1:] == "ok")


def test_a_first_joint_from_rest_that_stays_uncertain_flags_every_later_position():
    # the full suite's accelerate/gains/0-10/seed2, point 19: from rest at 0.6 m/s² to
    # 2.2 m/s, then cruising; the first joint comes after the acceleration ended, so the
    # slope after it (0) does not tell when the train left or where it reached its speed:
    # dead-reckoned in the middle of the range (a late departure at the service rate to one
    # at once; 4 m off, σ 3.2 m), and every joint snapped from it is as far off: without a
    # map nothing tells, so they are flagged
    t, v, x = _crossings([(2.2 / 0.6, 0.6), (60.0, 0.0)], 0.0, 0.0, missed=set())
    out = SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=0.0).process(t, v)
    err = out["position_m"] - x
    status = out["position_status"].astype(str)
    assert len(t) >= 5 and np.all(np.abs(err - err[0]) < 0.05)
    assert status[0].startswith("degraded: position dead-reckoned (σ 3.2 m)")
    assert abs(err[0]) <= 3 * _sigma_in(status[0])
    carried = "the first joint dead-reckoned from rest, σ 3.2 m; no joint map to tell)"
    assert all(s.startswith("degraded: position uncertain by ") for s in status[1:])
    assert all(f"since t={t[0]:.3f} s (" in s and carried in s for s in status[1:])
    # ±3σ, with no ambiguous decision (the second event's is revised away one event later)
    assert str(status[-1]).startswith("degraded: position uncertain by -9.6..+9.6 m ")


@settings(max_examples=10, deadline=None)
@given(data=split_points(11, max_splits=6))
def test_contract_through_a_start_from_rest(data):
    t, v, _x = _crossings([(2.2 / 0.6, 0.6), (60.0, 0.0)], 0.0, 0.0, missed=set())
    assert len(t) == 11
    check_stage_contract(lambda: SnapPositioner(PANELS_M, initial_speed_mps=0.0), [t, v], data)


def test_the_revised_start_from_rest_has_an_honest_sigma():
    # one event late the slope after the first joint gives the start: standing until tb,
    # then that rate; every profile with one change of acceleration lies between that and
    # the constant rate from the start (the trapezoid), which is 2σ away
    for stand_s in (0.0, 0.5, 2.0):
        a, u = 0.6, 3.0
        dt = stand_s + u / a
        iv = interval_distance(dt, 0.0, math.nan, u, a, first=True)
        assert iv.kind == FIRST and abs(iv.distance_m - u * u / (2 * a)) < 1e-9
        trap = 0.5 * u * dt
        sd = math.sqrt(iv.var_m2)
        assert sd < 0.05 + (trap - iv.distance_m) / 2  # was 5 % of the distance, 0.38 m
        assert abs(trap - iv.distance_m) <= 2 * sd + 1e-9


@pytest.mark.parametrize("spurious_per_m", [2e-3, 0.0])
def test_a_feature_matched_by_an_unseen_braking_is_flagged(spurious_per_m):
    # the full suite's stop-and-go/missed-spurious/10-40/seed1, point 13, as it was: braking
    # began 0.5 s after the joint at 36 m, so only an unseen braking explains the feature
    # 10.4 m after it as the 9 m panel; a rail feature explains it about as well, and the
    # event, already output when the joint 1.6 m later re-reads it, says so (it was 1.4 m
    # off and ok)
    v0, lag = 6.95, 0.5
    t, v, k = profile_crossings([(36.0 / v0 + lag, 0.0), (5.0, -0.7), (30.0, 0.0)], 0.0, v0, set())
    x = np.asarray(JOINTS_M)[k]
    tau = (v0 - np.sqrt(v0**2 - 1.4 * (10.4 - lag * v0))) / 0.7
    i = int(np.searchsorted(x, 46.4))
    t = np.insert(t, i, 36.0 / v0 + lag + tau)
    v, x = np.insert(v, i, v0 - 0.7 * tau), np.insert(x, i, 46.4)
    snap = SnapPositioner(
        PANELS_M, initial_position_m=0.0, initial_speed_mps=v0, spurious_per_m=spurious_per_m
    )
    out = snap.process(t, v)
    err = out["position_m"] - x
    status = out["position_status"].astype(str)
    assert abs(err[i] + 1.4) < 0.05 and np.abs(np.delete(err, i)).max() < 0.05
    if spurious_per_m == 0.0:
        assert status[i] == "ok"
        return
    assert status[i].startswith("degraded: a joint or a rail feature (slow-down range 2.54 m)")
    assert status[i].endswith("position may be off by +1.2 m")
    assert not np.any((np.abs(err) > 1.0) & (status == "ok"))


def _crawl_back_over_features():
    """The full suite's shuttle/missed-spurious/0-10/seed2, point 2, moved to this line: a
    crawl at 0.862 m/s from 8 m over rail features at 9.905 m and 15.951 m and the joint at
    12 m between them, a stop near 20 m, back at the same crawl: (t, v, true position)."""
    v0 = 0.862
    phases = [(11.5 / v0, 0.0), (v0 / 0.6, -0.6), (2.0, 0.0), (v0 / 0.6, -0.6), (15.0, 0.0)]
    places = (9.905, 12.0, 15.951, 24.0)
    t, v, k = profile_crossings(phases, 8.0, v0, missed=set(), positions_m=places)
    return t, v, np.array(places)[k]


@pytest.mark.parametrize("spurious_per_m", [2e-3, 0.0])
def test_a_match_a_rail_feature_explains_as_well_is_flagged(spurious_per_m):
    # the first feature is taken for the first joint, the second for a 6 m panel after it
    # (0.05 m off) and the joint between for a feature (dead-reckoned, right); crawling back
    # over the joint, the first feature is 6.0 m from the second where the dead reckoning
    # says 3.95 m: 3.0σ, only an unseen slow-down explains it, and it was taken (2.1 m off,
    # reported ok; the next event re-reads it as a feature). A rail feature in that gate is
    # about as likely: the event says so
    t, v, x = _crawl_back_over_features()
    snap = SnapPositioner(
        PANELS_M, initial_position_m=8.0, initial_speed_mps=0.862, spurious_per_m=spurious_per_m
    )
    out = snap.process(t, v)
    err = out["position_m"] - x
    status = out["position_status"].astype(str)
    assert len(t) == 6 and abs(err[4] + 2.095) < 0.01 and np.abs(np.delete(err, 4)).max() < 0.05
    assert "re-read as a rail feature" in status[5]
    if spurious_per_m == 0.0:  # what the suite saw
        assert status[4] == "ok"
        return
    assert (
        status[4] == "degraded: a joint or a rail feature (slow-down range 7.60 m); "
        "position may be off by +2.0 m"
    )
    assert not np.any((np.abs(err) > 1.0) & (status == "ok"))


def test_ambiguity_margin_is_validated():
    with pytest.raises(ValueError, match="ambiguity_margin"):
        SnapPositioner(ambiguity_margin=-1.0)
    with pytest.raises(ValueError, match="spurious_per_m"):
        SnapPositioner(spurious_per_m=-1e-3)


@settings(max_examples=10, deadline=None)
@given(data=split_points(20, max_splits=6))
def test_contract_through_an_ambiguous_decision(data):
    t, v, _x, v0 = _unseen_stop()
    n = 20
    assert len(t) >= n
    check_stage_contract(
        lambda: SnapPositioner(PANELS_M, initial_speed_mps=v0), [t[:n], v[:n]], data
    )


def test_a_rail_feature_at_constant_speed_is_not_a_slowed_down_panel():
    # cruising at 6.95 m/s, a rail feature 10.4 m after the joint at 36 m: the kinematic
    # slow-down range ends at 9.58 m, and the 0.6 m snap tolerance added to it let the
    # feature pass as the 9 m closure panel after an unseen slow-down (1.4 m off, and every
    # later joint 3 m off, unflagged: the full suite's stop-and-go/missed-spurious/10-40/
    # seed1); widened by 3σ of the dead reckoning it is a spurious event, dead-reckoned
    v0 = 6.95
    t, v, x = _crossings([(80.0 / v0, 0.0)], 0.0, v0, missed=set())
    k = int(np.searchsorted(x, 46.4))
    t, v, x = np.insert(t, k, 46.4 / v0), np.insert(v, k, v0), np.insert(x, k, 46.4)
    out = SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=v0).process(t, v)
    assert len(t) >= 7
    assert np.abs(out["position_m"] - x).max() < 0.1


def _feature_while_braking():
    """Braking at 0.7 m/s² from 6.95 m/s past the joint at 36 m; a rail feature 10.4 m
    after it (a harder braking makes that the 9 m panel), the joint at 48 m 1.6 m later."""
    v0 = 6.95
    t, v, k = profile_crossings([(36.0 / v0, 0.0), (5.0, -0.7), (30.0, 0.0)], 0.0, v0, set())
    x = np.asarray(JOINTS_M)[k]
    tau = (v0 - np.sqrt(v0**2 - 4 * 0.35 * 10.4)) / 0.7  # 10.4 m at -0.7 m/s²
    i = int(np.searchsorted(x, 46.4))
    return np.insert(t, i, 36.0 / v0 + tau), np.insert(v, i, v0 - 0.7 * tau), np.insert(x, i, 46.4)


@pytest.mark.parametrize("relook", [True, False])
def test_a_feature_taken_for_a_joint_is_re_read_when_the_joint_follows(relook):
    # the full suite's stop-and-go/missed-spurious/10-40/seed1, point 13: the feature was
    # snapped as the 9 m panel, the joint 1.6 m after it taken for a feature, and every
    # later position was 3 m off, unflagged. Two joints 1.6 m apart cannot both be: the
    # event after the feature decides the feature again as one (relook_previous)
    t, v, x = _feature_while_braking()
    snap = SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=6.95)
    snap.relook_previous = relook
    out = snap.process(t, v)
    err = out["position_m"] - x
    i = int(np.searchsorted(x, 46.4))
    # the feature itself, already output when the joint tells: a rail feature explains it
    # about as well as a harder braking does (its slow-down range is 3.58 m wide), so it
    # says so (test_a_feature_in_steady_braking_taken_for_a_shorter_panel_is_flagged: the
    # narrower ranges the braking's discounted penalty let pass)
    assert abs(err[i] + 1.4) < 0.05
    assert str(out["position_status"][i]).endswith("position may be off by +1.4 m")
    off = np.abs(err[i + 1 :]) > 1.0
    unflagged = out["position_status"][i + 1 :] == "ok"
    if not relook:  # without it, what the suite saw: 3 m off, and said to be ok
        assert np.all(np.abs(err[i + 2 :] + 3.0) < 0.05)
        assert np.any(off & unflagged)
        return
    assert np.abs(err[i + 1 :]).max() < 0.05
    assert "t=6.810 s re-read as a rail feature" in out["position_status"][i + 1]
    # a harder braking explained the feature within ambiguity_margin: flagged from there
    assert out["position_status"][i + 1].startswith("degraded: position uncertain by -3.0")


def _feature_in_steady_braking(feature_m, decel_mps2, speed_at_joint_mps):
    """Braking steadily over 12 m panels; the joint at 36 m is crossed at
    ``speed_at_joint_mps``, a rail feature ``feature_m`` after it; the train stops before
    the joint at 48 m: (t, v, true position, v0)."""
    v0 = float(np.sqrt(speed_at_joint_mps**2 + 2 * decel_mps2 * 36.0))
    places = (12.0, 24.0, 36.0, 36.0 + feature_m, 48.0)
    t, v, k = profile_crossings(
        [(v0 / decel_mps2, -decel_mps2), (5.0, 0.0)], 0.0, v0, set(), positions_m=places
    )
    return t, v, np.array(places)[k], v0


@pytest.mark.parametrize(
    ("feature_m", "decel_mps2", "speed_at_joint_mps"),
    [(8.0, 0.8, 3.87), (10.3, 0.7, 4.5)],
)
def test_a_feature_in_steady_braking_taken_for_a_shorter_panel_is_flagged(
    feature_m, decel_mps2, speed_at_joint_mps
):
    # the fresh seed 201's brake/missed-spurious/70-100, point 29 (next test), in exact
    # crossings: braking steadily, a rail feature 8.0 m (10.3 m) after the joint at 36 m is
    # taken for the 6 m (9 m) panel after an unseen harder braking, 2.0 m (1.3 m) off. The
    # slope across the interval is the braking's before it, so nothing shows a harder
    # braking: against a rail feature the slow-down costs its full prior, and the event
    # says "position may be off" (it was ok)
    t, v, x, v0 = _feature_in_steady_braking(feature_m, decel_mps2, speed_at_joint_mps)
    out = SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=v0).process(t, v)
    err = out["position_m"] - x
    status = out["position_status"].astype(str)
    i = int(np.flatnonzero(x == 36.0 + feature_m)[0])
    assert abs(err[i]) > 1.0 and np.abs(err[:i]).max() < 0.01
    assert status[i].startswith("degraded: a joint or a rail feature (slow-down range ")
    assert status[i].endswith(f"position may be off by {-err[i]:+.1f} m")
    assert np.all(status[:i] == "ok")
    assert not np.any((np.abs(err) > 1.0) & (status == "ok"))


def test_the_flag_leaves_the_steady_braking_run_without_a_feature_ok():
    # the first run without the feature (put beyond the stop): every joint found, none
    # flagged (the joints themselves match the dead reckoning, not a slow-down)
    t, v, x, v0 = _feature_in_steady_braking(20.0, 0.8, 3.87)
    assert len(t) == 3
    out = SnapPositioner(PANELS_M, initial_position_m=0.0, initial_speed_mps=v0).process(t, v)
    np.testing.assert_allclose(out["position_m"], x, atol=0.01)
    assert np.all(out["position_status"] == "ok")


def test_the_seeded_feature_in_steady_braking_is_flagged():
    """The recording (fresh seed 201 of the holdout grid; ≈ 3 s): point 29 brakes steadily
    at 0.80 m/s² from 13.9 km/h at the joint at 612.0 m; 8.42 m on (dead reckoning 8.38 ±
    0.04 m) a rail feature was placed as the 6 m panel, 2.4 m off, ``ok``."""
    from maglev_spd.config import LineConfig, VehicleConfig
    from maglev_spd.evaluation.shortstator import match_events
    from maglev_spd.evaluation.suite_shortstator import (
        SLIP_M,
        parse_case,
        position_flagged,
        simulate_case,
    )
    from maglev_spd.shortstator.pipeline import analyze_gaps

    vehicle, line = VehicleConfig(), LineConfig()
    sim = simulate_case(parse_case("shortstator/brake/missed-spurious/70-100/seed201"))
    c = sim.recording.columns
    ev = analyze_gaps(
        c["t"],
        {29: [c[f"point29_gap{j}"] for j in range(1, 5)]},
        vehicle,
        line,
        initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=float(c["truth_speed_mps"][0]),
        position="snap",
    )
    m = match_events(ev, c, sim.joints, vehicle)
    err = ev["position_m"] - m["truth_position_m"]
    flagged = position_flagged(ev["status"])
    k = int(np.argmin(np.abs(ev["t"] - 37.562)))
    assert m["joint_true"][k] == -1 and abs(err[k] + 2.415) < 0.01  # the feature, 2.4 m off
    assert "position may be off by +2.4 m" in str(ev["status"][k])
    assert not np.any((np.abs(err) > SLIP_M) & ~flagged)
    assert flagged.sum() == 1  # that event alone


@pytest.mark.parametrize(
    ("name", "point", "t_s", "joint"),
    [
        # a speed biased by two faulty probes put the joint 0.15 m beyond the dead
        # reckoning: inside the slow-down range only by its widening, no slow-down needed
        ("shortstator/brake/fault2/40-70/seed202", 26, 19.116, 36),
        # an event without a speed (alarm): its slope is the last one, steady by construction
        ("shortstator/reverse/fault2/10-40/seed200", 9, 5.993, 7),
    ],
)
def test_the_full_slow_penalty_needs_a_shortfall_and_measured_slopes(name, point, t_s, joint):
    """The map matcher shares the weighing: without these two conditions these joints'
    ids were withheld (`or a rail feature next to it`) on the fresh seeds, both right."""
    from maglev_spd.config import LineConfig, VehicleConfig
    from maglev_spd.evaluation.suite_shortstator import parse_case, simulate_case
    from maglev_spd.shortstator.pipeline import analyze_gaps

    vehicle, line = VehicleConfig(), LineConfig()
    sim = simulate_case(parse_case(name))
    c = sim.recording.columns
    ev = analyze_gaps(
        c["t"],
        {point: [c[f"point{point}_gap{j}"] for j in range(1, 5)]},
        vehicle,
        line,
        initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=float(c["truth_speed_mps"][0]),
        joint_map=sim.joints,
    )
    k = int(np.argmin(np.abs(ev["t"] - t_s)))
    assert abs(ev["t"][k] - t_s) < 1e-3
    assert ev["joint"][k] == joint and "withheld" not in str(ev["status"][k])
