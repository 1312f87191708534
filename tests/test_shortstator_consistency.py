"""The train-level check of each joint event against the other points' events."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from maglev_spd.errors import InputError
from maglev_spd.shortstator.consistency import TrainConsistencyCheck, check_train_consistency

from stage_contract import check_stage_contract, split_points


def _train_events(n: int, seed: int, slip_at: int | None = None):
    """Events of 3 points of a train accelerating at 0.8 m/s² from 5 m/s, in time order;
    the event ``slip_at`` reads 2.4 m ahead (a rail feature taken for the next joint)."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.05, 0.6, n))
    x = 100.0 + 5.0 * t + 0.4 * t * t + rng.normal(0, 0.003, n)
    v = 5.0 + 0.8 * t + rng.normal(0, 0.01, n)
    point = rng.integers(1, 4, n)
    if slip_at is not None:
        x[slip_at] += 2.4
    return t, point, x, v, np.ones(n, dtype=bool)


@settings(max_examples=30)
@given(st.integers(0, 10**6), split_points(60))
def test_chunked_equals_whole(seed: int, splits: list[int]) -> None:
    t, point, x, v, ok = _train_events(60, seed, slip_at=30)
    ok[::7] = False
    check_stage_contract(lambda: TrainConsistencyCheck(3), [t, point, x, v, ok], splits)


def test_a_slipped_event_is_inconsistent_and_the_rest_are_not() -> None:
    """A train's events lie within the range the two speeds allow; the one 2.4 m off is
    flagged, and it is no reference for the next ones."""
    t, point, x, v, ok = _train_events(80, seed=3, slip_at=40)
    out = TrainConsistencyCheck(3).process(t, point, x, v, ok)
    assert np.flatnonzero(out["inconsistent"]).tolist() == [40]
    assert 2.0 < out["off_m"][40] <= 2.4  # outside the range the two speeds allow
    assert out["reference_point"][40] != point[40]
    assert np.isnan(out["off_m"][0])  # no reference yet


def test_an_untrusted_event_is_no_reference() -> None:
    """A flagged event (its own positioner doubts it) is not compared against; the next
    point's event, with no other reference within the horizon, is not judged."""
    t = np.array([1.0, 1.1])
    out = TrainConsistencyCheck(2).process(
        t, np.array([1, 2]), np.array([50.0, 53.5]), np.full(2, 5.0), np.array([False, True]),
    )  # fmt: skip
    assert not out["inconsistent"].any() and np.isnan(out["off_m"][1])


def test_the_tolerance_grows_with_the_time_between_the_events() -> None:
    """0.5 m more than 5 m/s gives, 0.2 s after the reference, is more than 2.5 m/s² allows
    between two speeds of 5 m/s; 0.9 s after it, it is within; beyond the horizon no
    verdict."""
    chk = TrainConsistencyCheck(2)
    for dt, expect in ((0.2, True), (0.9, False)):
        chk.reset()
        out = chk.process(
            np.array([0.0, dt]), np.array([1, 2]), np.array([0.0, 5.0 * dt + 0.5]),
            np.full(2, 5.0), np.ones(2, bool),
        )  # fmt: skip
        assert bool(out["inconsistent"][1]) is expect
    chk.reset()
    out = chk.process(
        np.array([0.0, 1.5]), np.array([1, 2]), np.array([0.0, 20.0]), np.full(2, 5.0),
        np.ones(2, bool),
    )  # fmt: skip
    assert not out["inconsistent"][1] and out["reference_point"][1] == 0


def test_bad_parameters_and_inputs_are_errors() -> None:
    with pytest.raises(InputError, match="n_points"):
        TrainConsistencyCheck(0)
    with pytest.raises(InputError, match="tol_m"):
        TrainConsistencyCheck(2, tol_m=-1.0)
    with pytest.raises(InputError, match="1..2"):
        TrainConsistencyCheck(2).process(
            np.zeros(1), np.array([3]), np.zeros(1), np.zeros(1), np.ones(1, bool)
        )
    with pytest.raises(InputError, match="length"):
        TrainConsistencyCheck(2).process(
            np.zeros(2), np.array([1]), np.zeros(2), np.zeros(2), np.ones(2, bool)
        )


def test_folding_flags_the_event_and_withholds_its_map_id() -> None:
    """In emission order (``t_emit``): the event crossed earlier but emitted later is the
    one judged; its status gains the reason and its map id is withheld."""
    ev = {
        "t": np.array([1.0, 1.1]),
        "t_emit": np.array([1.3, 1.2]),  # point 2's event is out first
        "point": np.array([1, 2]),
        "position_m": np.array([52.9, 50.5]),
        "speed_mps": np.full(2, 5.0),
        "joint": np.array([7, 3]),
        "status": np.array(["ok", "ok"]),
    }
    out = check_train_consistency(TrainConsistencyCheck(2), ev, uses_map=True)
    assert out["status"][1] == "ok" and out["joint"][1] == 3
    assert out["status"][0].startswith("degraded: position may be off by +2.89 m against point 2")
    assert out["joint"][0] == -1 and "joint id withheld" in out["status"][0]
    assert ev["joint"][0] == 7  # the input is not changed


def test_a_feature_taken_for_a_joint_after_a_start_from_rest_is_flagged() -> None:
    """``accelerate/missed-spurious/40-70/seed102`` (holdout): point 1's first event after
    a start from rest, a rail feature 2.6 m before joint 10, was named joint 10, ``ok``
    (its own dead reckoning over 3.5 s from rest allowed it: σ 0.78 m). Point 28 had
    crossed joint 3 0.115 s before: the train was 2.62 m behind. The event is flagged and
    its id withheld; no right event of the run is flagged by the check."""
    from maglev_spd.config import LineConfig, VehicleConfig
    from maglev_spd.evaluation.suite_shortstator import match_events, parse_case, simulate_case
    from maglev_spd.shortstator.pipeline import analyze_gaps

    vehicle, line = VehicleConfig(), LineConfig()
    sim = simulate_case(parse_case("shortstator/accelerate/missed-spurious/40-70/seed102"))
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    ev = analyze_gaps(
        c["t"], chans, vehicle, line, initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=float(c["truth_speed_mps"][0]), speed="lsq", position="map",
        joint_map=sim.joints,
    )  # fmt: skip
    m = match_events(ev, c, sim.joints, vehicle)
    err = np.abs(ev["position_m"] - m["truth_position_m"])
    by_check = np.char.find(ev["status"].astype(str), "against point") >= 0
    slip = np.flatnonzero(err > 1.0)
    assert len(slip) and by_check[slip[0]] and ev["joint"][slip[0]] == -1
    assert not (by_check & (err < 0.3)).any()


def test_the_lines_feature_rate_is_what_the_matcher_weighs() -> None:
    """The same holdout event with the check off: told a line of 0.1 rail features per km
    the matcher names the feature joint 10; at the simulator's 4 per km (``line.toml``
    ``shortstator.spurious_features_per_km``) it withholds the id itself (the first joint
    after a start from rest is matched in a gate of σ 1.15 m, the departure unseen)."""
    from maglev_spd.config import LineConfig, ShortStatorLineConfig, VehicleConfig
    from maglev_spd.evaluation.suite_shortstator import match_events, parse_case, simulate_case
    from maglev_spd.shortstator.pipeline import analyze_gaps

    vehicle = VehicleConfig()
    sim = simulate_case(parse_case("shortstator/accelerate/missed-spurious/40-70/seed102"))
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    named = []
    for rate in (0.1, 4.0):
        line = LineConfig(shortstator=ShortStatorLineConfig(spurious_features_per_km=rate))
        ev = analyze_gaps(
            c["t"], chans, vehicle, line, initial_position_m=float(c["truth_position_m"][0]),
            initial_speed_mps=float(c["truth_speed_mps"][0]), speed="lsq", position="map",
            joint_map=sim.joints, train_check=False,
        )  # fmt: skip
        m = match_events(ev, c, sim.joints, vehicle)
        slip = np.abs(ev["position_m"] - m["truth_position_m"]) > 1.0
        named.append(int(ev["joint"][np.flatnonzero(slip)[0]]))
    assert named == [10, -1]
