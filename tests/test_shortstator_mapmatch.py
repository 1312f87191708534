"""Line-map matching when an association is ambiguous (the goal: zero joint-index errors
over a whole line): an unseen stop or slow-down that explains an interval as well as
a missed joint does. The matcher must not name a joint it cannot tell from its neighbour:
it withholds the id and flags the event (``position_status`` degraded) until the map's
panel pattern tells, then names the joints again — moving over if the pattern says so.

The event streams are exact crossings of piecewise-constant-acceleration profiles over a
map of 12 m panels with one 9 m and one 6 m panel, the two patterns of the 16.6 km service
run (``bench/compare_shortstator.py --only line``) that gave wrong ids.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings

from maglev_spd.shortstator.position_map import MapMatcher

from signals import JOINTS_M, profile_crossings, reversal_after_missed_stream, unseen_stop_stream
from stage_contract import check_stage_contract, split_points


@pytest.fixture(scope="module")
def unseen_stop():
    return unseen_stop_stream()


@pytest.fixture(scope="module")
def slow_down_before_reversal():
    return reversal_after_missed_stream()


def _match(stream, **kw):
    t, v, _truth, v0 = stream
    mm = MapMatcher(joint_positions_m=JOINTS_M, initial_position_m=0.0, initial_speed_mps=v0, **kw)
    return mm.process(t, v)


def _check_no_wrong_ids(stream, out):
    truth = stream[2]
    named = out["map_joint"] >= 0
    assert np.all(out["map_joint"][named] == truth[named])  # no wrong id
    flagged = np.char.startswith(out["position_status"], "degraded: joint ambiguous")
    # every withheld id is flagged, every flagged event withholds its id
    np.testing.assert_array_equal(flagged, ~named)
    assert np.all((out["position_status"] == "ok") | flagged)
    assert np.all(np.isfinite(out["position_m"]))
    return flagged


def test_unseen_stop_next_to_a_missed_joint_is_flagged_not_misnamed(unseen_stop):
    out = _match(unseen_stop)
    flagged = _check_no_wrong_ids(unseen_stop, out)
    truth = unseen_stop[2]
    # from the first event after the stop until the 9 m panel tells
    first = int(np.flatnonzero(truth == 3)[0])
    assert flagged[first] and not flagged[:first].any()
    assert "joint id withheld" in str(out["position_status"][first])
    tells = int(np.flatnonzero(truth == 14)[0])
    assert flagged[first:tells].all()
    # resolved to the alternative (the first choice was the unseen stop): named from there
    np.testing.assert_array_equal(out["map_joint"][tells:], truth[tells:])
    np.testing.assert_allclose(out["position_m"][tells:], np.array(JOINTS_M)[truth[tells:]])


def test_slow_down_or_missed_joint_before_a_reversal_is_flagged(slow_down_before_reversal):
    out = _match(slow_down_before_reversal)
    flagged = _check_no_wrong_ids(slow_down_before_reversal, out)
    truth = slow_down_before_reversal[2]
    first = int(np.flatnonzero(truth == 4)[0])
    assert flagged[first] and not flagged[:first].any()
    assert np.all(out["map_joint"][:first] == truth[:first])


@pytest.mark.parametrize("stream", ["unseen_stop", "slow_down_before_reversal"])
def test_without_the_ambiguity_check_the_ids_are_wrong(stream, request):
    # the check can fail: deciding every event as before names the wrong joints
    s = request.getfixturevalue(stream)
    out = _match(s, ambiguity_margin=0.0)
    named = out["map_joint"] >= 0
    assert np.any(out["map_joint"][named] != s[2][named])
    assert np.all(out["position_status"] == "ok")


def test_a_clear_run_is_not_flagged():
    # cruising over the same map with one missed joint: nothing is ambiguous
    t, v, truth = profile_crossings([(300.0 / 15.0, 0.0)], 0.0, 15.0, missed={5})
    out = MapMatcher(joint_positions_m=JOINTS_M, initial_speed_mps=15.0).process(t, v)
    np.testing.assert_array_equal(out["map_joint"], truth)
    assert np.all(out["position_status"] == "ok")


def test_ambiguity_margin_is_validated():
    with pytest.raises(ValueError, match="ambiguity_margin"):
        MapMatcher(joint_positions_m=JOINTS_M, ambiguity_margin=-1.0)


@settings(max_examples=10, deadline=None)
@given(data=split_points(26, max_splits=6))
def test_contract_through_an_open_ambiguity(data):
    v0 = 2.323
    brake_at = 36.0 + 6.96 - v0**2 / 2
    phases = [(brake_at / v0, 0.0), (v0, -1.0), (3.0, 0.0), (15.0, 0.8), (20.0, 0.0)]
    t, v, _ = profile_crossings(phases, 0.0, v0, missed={2}, step_s=1e-2)
    assert len(t) == 26
    check_stage_contract(
        lambda: MapMatcher(joint_positions_m=JOINTS_M, initial_speed_mps=v0), [t, v], data
    )


def test_a_rail_feature_in_a_wide_gate_after_a_stop_is_not_named():
    # braking to a stop between joints 3 and 4 and away at 0.8 m/s²: the gate at the
    # next joint is metres wide, and a rail feature 1.5 m before it arrives first
    v0 = 5.0
    phases = [(40.0 / v0, 0.0), (v0, -1.0), (3.0, 0.0), (8.0, 0.8), (10.0, 0.0)]
    t, v, truth = profile_crossings(phases, 0.0, v0, missed=set())
    k = int(np.flatnonzero(truth == 4)[0])  # the first joint after the stop (60 m)
    # the feature: where the train was 1.5 m before joint 4, at the speed there
    dt = 1.5 / v[k]
    t = np.insert(t, k, t[k] - dt)
    v = np.insert(v, k, v[k] - 0.8 * dt)
    truth = np.insert(truth, k, -1)
    kw = dict(joint_positions_m=JOINTS_M, initial_position_m=0.0, initial_speed_mps=v0)
    out = MapMatcher(**kw).process(t, v)
    named = out["map_joint"] >= 0
    assert np.all(out["map_joint"][named] == truth[named])  # no wrong id
    assert out["map_joint"][k] == -1
    assert str(out["position_status"][k]).startswith("degraded: joint 4 or a rail feature")
    # joint 4 itself, just after: the feature re-read as one (relook_previous), joint 4's
    # position, its id withheld (the first reading scored within ambiguity_margin)
    assert out["map_joint"][k + 1] == -1
    assert str(out["position_status"][k + 1]).endswith(
        "re-read as a rail feature; joint id withheld"
    )
    assert abs(out["position_m"][k + 1] - JOINTS_M[4]) < 0.05
    assert np.all(out["position_status"][k + 2 :] == "ok")
    # without the re-reading: dead-reckoned and flagged as possibly off
    first = MapMatcher(**kw)
    first.relook_previous = False
    once = first.process(t, v)
    assert once["map_joint"][k + 1] == -1
    assert "a rail feature may have made" in str(once["position_status"][k + 1])
    # and the check can fail: without the rail-feature alternative the feature is joint 4
    plain = MapMatcher(**kw, spurious_per_m=0.0).process(t, v)
    assert plain["map_joint"][k] == 4 and truth[k] == -1


def test_a_speedless_reversal_at_a_crawl_is_flagged_not_misnamed():
    # suite case shortstator/shuttle/healthy/0-10/seed0, point 26 (its events as the lsq
    # stage gave them): over joint 6 (42 m) forward and back again at a crawl, both
    # passages without a speed; the matcher cannot tell the second from a feature ahead,
    # so the next event (joint 4, 30 m, coming back) could be taken for joint 6 again
    jp = (6.0, 18.0, 30.0, 42.0, 54.0, 66.0, 78.0, 90.0, 102.0, 114.0, 126.0, 138.0)
    ids = (0, 2, 4, 6, 8, 10, 13, 15, 17, 19, 21, 23)
    t = np.array([2.962041, 9.089105, 12.136811, 18.455199])
    v = np.array([2.498655, np.nan, np.nan, -2.49859])
    truth = np.array([4, 6, 6, 4])
    kw = dict(
        offset_m=37.4,
        initial_position_m=60.0,
        initial_speed_mps=2.498550282755294,
        joint_positions_m=jp,
        joint_ids=ids,
    )
    out = MapMatcher(**kw).process(t, v)
    named = out["map_joint"] >= 0
    assert np.all(out["map_joint"][named] == truth[named])  # no wrong id
    assert out["map_joint"][0] == truth[0]
    # joint 6 without a speed, 6 s after the last event: only a slow-down range 11.75 m wide
    # places it, so a rail feature in that range is about as likely (withheld, flagged)
    assert out["map_joint"][1] == -1
    assert str(out["position_status"][1]).startswith("degraded: joint 6 or a rail feature")
    assert out["map_joint"][3] == -1
    assert str(out["position_status"][3]).startswith("degraded: joint ambiguous")
    plain = MapMatcher(**kw, ambiguity_margin=0.0).process(t, v)
    assert plain["map_joint"][3] == 6  # the check can fail: the anchor again


def test_unmatched_dead_reckoned_position_is_flagged():
    # a point's first joint after a start from rest has no map joint within its gate (its
    # joint missed, 3.5 s of acceleration since the start): the position is dead-reckoned,
    # 1.07 m off at σ 0.8 m, and was reported "ok"; an unmatched position with σ > 0.3 m
    # is flagged (every event off by more than 1 m in this case is then flagged)
    from maglev_spd.evaluation.suite_shortstator import parse_case, run_case

    r = run_case(parse_case("shortstator/accelerate/missed-spurious/70-100/seed0"), ("lsq+map",))
    m = r["lsq+map"]
    off = np.abs(np.nan_to_num(m["ev_position_err_m"])) > 1.0
    assert off.any()
    assert np.all(m["ev_position_flagged"][off])
    assert m["ev_position_flagged"].mean() < 0.1


def test_a_first_reading_that_wins_only_narrowly_is_flagged() -> None:
    """The holdout suite's accelerate/missed-spurious/40-70/seed102, point 1: a rail
    feature 2.6 m before the first joint after a start from rest took that joint's id;
    the joint itself then matched nothing, and re-reading the feature as a feature fitted
    within the ambiguity margin but lost - the joint's position, 2.6 m off, was "ok". A
    first reading that wins by less than the margin flags the event. With the first
    interval's range honest (a start from rest may have dwelt before leaving), the joint
    is placed within 0.1 m; every position more than 1 m off stays flagged."""
    from maglev_spd.config import LineConfig, VehicleConfig
    from maglev_spd.evaluation.suite_shortstator import (
        match_events,
        parse_case,
        position_flagged,
        simulate_case,
    )
    from maglev_spd.shortstator.pipeline import analyze_gaps

    vehicle, line = VehicleConfig(), LineConfig()
    sim = simulate_case(
        parse_case("shortstator/accelerate/missed-spurious/40-70/seed102"), vehicle, line
    )
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    ev = analyze_gaps(
        c["t"], chans, vehicle, line,
        initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=float(c["truth_speed_mps"][0]),
        speed="lsq", position="map", joint_map=sim.joints,
    )  # fmt: skip
    err = (
        np.asarray(ev["position_m"]) - match_events(ev, c, sim.joints, vehicle)["truth_position_m"]
    )
    flagged = position_flagged(np.asarray(ev["status"]))
    p1 = np.asarray(ev["point"]) == 1
    late = p1 & (np.asarray(ev["t"]) > 4.0) & (np.abs(err) > 1.0)
    assert flagged[late].all()
    joint = np.flatnonzero(p1 & (np.asarray(ev["t"]) > 4.0))[0]  # the joint after the feature
    assert abs(err[joint]) < 0.1


def _with_feature(v0_mps: float, joint: int, after_m: float, missed: set[int]):
    """Constant-speed crossings of :data:`JOINTS_M` with a rail feature ``after_m`` past
    joint ``joint`` (``(t, v, truth)``, the feature's truth −1) and its index."""
    t, v, truth = profile_crossings([(120.0 / v0_mps, 0.0)], 0.0, v0_mps, missed=missed)
    tf = (JOINTS_M[joint] + after_m) / v0_mps
    k = int(np.searchsorted(t, tf))
    return np.insert(t, k, tf), np.insert(v, k, v0_mps), np.insert(truth, k, -1), k


def test_a_feature_only_a_slow_down_explains_is_not_named() -> None:
    """Holdout shuttle/missed-spurious/70-100/seed100, points 20 and 28: joint 49 missed, a
    rail feature 0.64 m past it; the dead reckoning (σ 0.09 m) misses the joint by 7σ and
    only an unseen slow-down (penalty 7) explains it. The feature check weighed the joint
    as a normal of σ 0.09 m about the prediction (density 4.1 against the feature's 12.4:
    sure); a slow-down's match is spread over its range (about 1 m: 7.0, within the
    ambiguity margin), so the id is withheld."""
    t, v, truth, k = _with_feature(10.0, 5, 0.64, missed={5})
    kw = dict(joint_positions_m=JOINTS_M, initial_position_m=0.0, initial_speed_mps=10.0)
    out = MapMatcher(**kw).process(t, v)
    named = out["map_joint"] >= 0
    assert np.all(out["map_joint"][named] == truth[named])  # no wrong id
    assert out["map_joint"][k] == -1
    assert str(out["position_status"][k]).startswith(
        "degraded: joint 5 or a rail feature next to it (slow-down range"
    )
    np.testing.assert_array_equal(out["map_joint"][k + 2 :], truth[k + 2 :])
    # the check can fail: without the rail-feature alternative the feature is joint 5
    plain = MapMatcher(**kw, spurious_per_m=0.0).process(t, v)
    assert plain["map_joint"][k] == 5


def test_a_second_bump_just_beyond_the_duplicate_window_is_not_named() -> None:
    """Holdout reverse/missed-spurious/70-100/seed101, point 18: a rail feature 0.503 m
    past joint 26 at 80 km/h, dead-reckoned 0.499 m past it, was named joint 26 (a second
    event within 0.5 m is the joint's passage again). Named only when surely within
    0.5 m; a second bump 0.2 m past it still is."""
    kw = dict(joint_positions_m=JOINTS_M, initial_position_m=0.0, initial_speed_mps=22.3)
    t, v, truth, k = _with_feature(22.3, 4, 0.499, missed=set())
    out = MapMatcher(**kw).process(t, v)
    assert out["map_joint"][k - 1] == 4 and out["map_joint"][k] == -1
    assert str(out["position_status"][k]) == (
        "degraded: a second event 0.50 m after joint 4 (its passage again or a rail feature "
        "next to it); joint id withheld"
    )
    np.testing.assert_array_equal(out["map_joint"][k + 1 :], truth[k + 1 :])
    assert np.all(out["position_status"][k + 1 :] == "ok")
    t, v, truth, k = _with_feature(22.3, 4, 0.2, missed=set())
    near = MapMatcher(**kw).process(t, v)
    assert near["map_joint"][k] == 4 and near["position_status"][k] == "ok"


#: a map of 12 m panels with a 9 m and a 6 m one (fresh stop-and-go/fault2/10-40/seed200)
_FRESH_MAP_M = (12.0, 24.0, 36.0, 48.0, 60.0, 72.0, 84.0, 93.0, 105.0, 117.0, 129.0, 141.0,
                147.0, 159.0, 171.0, 183.0, 195.0, 207.0, 219.0)  # fmt: skip


def test_an_ambiguity_resolves_only_to_an_alignment_no_nearby_one_explains_as_well() -> None:
    """Fresh stop-and-go/fault2/10-40/seed200, point 17 (the events as the speed stage gave
    them): a faulty probe's unchecked speed of −1.93 m/s at joint 7 (the train went on)
    reads as a reversal back over joint 6; the ambiguity then opened (−1..+1 joints) was
    resolved to +1 on two events that +2, the truth, explained as well, and joints 9-11
    were named one panel short, "ok". Every nearby alignment competes now: the ids stay
    withheld until the panel pattern tells, then the right ones come back."""
    t = np.array([0.07, 1.473, 2.876, 4.412, 6.502, 10.328, 17.674, 19.833, 21.488, 22.913,
                  23.614, 25.017])  # fmt: skip
    v = np.array([8.56, 8.56, 8.56, 6.92, 4.51, -1.93, 4.63, 6.53, 7.99, 8.56, 8.56, 8.56])
    truth = np.arange(2, 14)
    out = MapMatcher(
        joint_positions_m=_FRESH_MAP_M, initial_position_m=35.4, initial_speed_mps=8.56
    ).process(t, v)
    named = out["map_joint"] >= 0
    np.testing.assert_array_equal(out["map_joint"][named], truth[named])  # no wrong id
    assert np.all(out["map_joint"][5:10] == -1)
    assert all(str(s).startswith("degraded: joint ambiguous") for s in out["position_status"][5:10])
    np.testing.assert_array_equal(out["map_joint"][10:], truth[10:])
    np.testing.assert_allclose(out["position_m"][10:], np.array(_FRESH_MAP_M)[truth[10:]])


def test_a_speedless_second_event_long_after_the_anchor_opens_an_ambiguity() -> None:
    """Fresh shuttle/fault2/10-40/seed202, point 4: the speed alarmed for 13 s around a
    stop at joint 8; the train came back over joints 7 and 6 while the dead reckoning,
    with no speed, had it standing at joint 8 and took joint 7's events for joint 8's
    passage again (withheld); it then named joint 7 where the train crossed joint 5,
    24 m off, "ok". Without a speed the train may have come back over the anchor: the ids
    stay withheld (a regular 12 m stretch cannot tell)."""
    jm = (*(6.0 + 12.0 * k for k in range(15)), 180.0, 192.0)
    t = np.array([1.568, 3.523, 5.936, 11.17, 14.267, 19.687, 19.737, 22.173, 24.131])
    v = np.array([6.19, 5.81, 4.11, np.nan, np.nan, np.nan, np.nan, -5.77, -6.19])
    truth = np.array([5, 6, 7, 8, 8, 7, 7, 6, 5])
    out = MapMatcher(joint_positions_m=jm, initial_position_m=56.3, initial_speed_mps=6.19).process(
        t, v
    )
    named = out["map_joint"] >= 0
    np.testing.assert_array_equal(out["map_joint"][named], truth[named])  # no wrong id
    assert np.all(out["map_joint"][5:] == -1)
    assert all("joint ambiguous since t=19.687 s" in str(s) for s in out["position_status"][5:])


def test_an_event_placed_before_the_map_alignment_is_found_is_not_ok() -> None:
    # an unknown start (no initial position): until the map's panel pattern places the
    # train, events have no position; each says so, and the first placed one is "ok"
    panels_m = np.random.default_rng(7).choice([6.0, 9.0, 12.0, 15.0], 40)  # no period
    jp = tuple(float(x) for x in np.cumsum(panels_m))
    t, v, truth = profile_crossings([(15.0, 0.0)], 40.0, 15.0, (), positions_m=jp)
    out = MapMatcher(joint_positions_m=jp, initial_position_m=None, initial_speed_mps=15.0).process(
        t, v
    )
    unknown = np.isnan(out["position_m"])
    assert 0 < unknown.sum() < len(t)
    assert np.all(
        out["position_status"][unknown] == "degraded: position unknown, acquiring on the joint map"
    )
    assert out["position_status"][np.argmin(unknown)] == "ok"
    assert np.all(out["map_joint"][unknown] == -1)
    placed = ~unknown
    np.testing.assert_array_equal(out["map_joint"][placed], truth[placed])
