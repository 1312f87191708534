"""The sensor pair's fractional phase offset: learnt online, tracked, and used by voting
(longstator/pair_offset.py, longstator/voting.py)."""

import numpy as np
import pytest
from hypothesis import given

from maglev_spd.errors import InputError
from maglev_spd.longstator.pair_offset import PairOffsetEstimator
from maglev_spd.longstator.voting import VotingSwitcher

from signals import split
from stage_contract import check_stage_contract, split_points


def _pair(n: int, speed_deg: float, offset_deg: float, sigma: float, seed: int):
    """Sensor 1's converted phase along the true travel, sensor 2 three periods behind and
    ``offset_deg`` short of it (sensor 2 + 180° + offset reads sensor 1)."""
    rng = np.random.default_rng(seed)
    true = 60.0 * 800 + 17.0 + speed_deg * np.arange(n)
    u1 = true + rng.normal(0, sigma, n)
    u2 = true - 180.0 - offset_deg + rng.normal(0, sigma, n)
    return true, u1, u2


@pytest.mark.parametrize("offset", [-14.5, -3.1, 0.0, 1.3, 9.7])
def test_offset_is_acquired_and_averaged(offset: float) -> None:
    _, u1, u2 = _pair(4000, 1.1, offset, 0.4, seed=3)
    out = PairOffsetEstimator().process(u1, u2)
    assert not out["pair_offset_known"][0] and out["pair_offset_known"][40:].all()
    assert list(out["event_kind"]) == [1]  # acquired once
    assert abs(out["pair_offset_deg"][-1] - offset) < 0.05


def test_a_slow_drift_is_followed() -> None:
    """The offset drifts by 2° over 24,000 samples (26,400° = 38 m of travel): the
    estimate follows within 0.25° (its lag is the drift over ``track_travel_deg``)."""
    n = 24000
    _, u1, u2 = _pair(n, 1.1, 2.0, 0.3, seed=4)
    drift = np.linspace(0.0, 2.0, n)
    out = PairOffsetEstimator().process(u1, u2 - drift)
    err = out["pair_offset_deg"] - (2.0 + drift)
    assert np.abs(err[2000:]).max() < 0.25


def test_a_sensor_standing_still_slightly_off_does_not_pull_it() -> None:
    """The train stops with sensor 2 over a gap, reading 2° off (inside the tracking
    gate) for 20,000 samples: learnt per travel, the offset does not move."""
    _, u1, u2 = _pair(2000, 1.0, 4.0, 0.2, seed=5)
    still = np.full(20000, u1[-1])
    rng = np.random.default_rng(6)
    u1s = np.r_[u1, still + rng.normal(0, 0.2, 20000)]
    u2s = np.r_[u2, still - 180.0 - 4.0 - 2.0 + rng.normal(0, 0.2, 20000)]
    out = PairOffsetEstimator().process(u1s, u2s)
    assert abs(out["pair_offset_deg"][-1] - 4.0) < 0.1


def test_a_wrong_acquisition_at_standstill_is_reacquired_after_travel() -> None:
    """Acquired at standstill over a gap (sensor 2 reading 9° off), the estimate is
    replaced once the two sensors have agreed on the true offset over more than a gap's
    length of travel."""
    rng = np.random.default_rng(7)
    true = 60.0 * 900 + 5.0 + np.r_[np.zeros(500), 1.0 * np.arange(3000)]
    u1 = true + rng.normal(0, 0.2, 3500)
    u2 = true - 180.0 + 2.0 + rng.normal(0, 0.2, 3500)  # offset -2° ...
    u2[:500] += 5.0  # ... read as -7° while standing over the gap
    out = PairOffsetEstimator().process(u1, u2)
    assert abs(out["pair_offset_deg"][400] - (-7.0)) < 0.5
    assert list(out["event_kind"]) == [1, 2]
    assert abs(out["pair_offset_deg"][-1] - (-2.0)) < 0.1


def test_a_given_offset_is_used_from_the_first_sample() -> None:
    _, u1, u2 = _pair(300, 1.0, 3.0, 0.2, seed=9)
    out = PairOffsetEstimator(initial_offset_deg=3.0).process(u1, u2)
    assert out["pair_offset_known"].all() and len(out["event_kind"]) == 0
    with pytest.raises(InputError, match="initial_offset_deg"):
        PairOffsetEstimator(initial_offset_deg=45.0)


@given(split_points(1500))
def test_estimator_streaming_contract(splits: list[int]) -> None:
    _, u1, u2 = _pair(1500, 0.8, -5.0, 0.3, seed=10)
    check_stage_contract(lambda: PairOffsetEstimator(), [u1, u2], splits)


@pytest.mark.parametrize("offset", [-12.0, -4.0, -1.5, 1.5, 4.0, 12.0])
@pytest.mark.parametrize("lost", [1, 2])
def test_voting_keeps_the_count_for_an_offset_pair(offset: float, lost: int) -> None:
    """A pair ``offset`` degrees off its nominal spacing: sensor ``lost`` loses a count in
    a gap and comes back; with the offset assumed 0 (beyond the tolerance) the vote
    lost it or alarmed; learnt, the output keeps every count, in sensor 1's frame."""
    n = 3000
    true, u1, u2 = _pair(n, 1.2, offset, 0.2, seed=11)
    zone = slice(1500, 1560)
    u = u1 if lost == 1 else u2
    u[zone] = u[zone.start] + 0.1 * np.arange(60)  # a stall over the gap ...
    u[zone.stop :] -= 60.0  # ... that loses a count
    p1, n1 = split(u1)
    p2, n2 = split(u2)
    out = VotingSwitcher().process(p1, n1, p2, n2)
    err = out["phase_unwrapped_deg"] - true
    ok = ~out["alarm"]
    assert ok[100:].all()  # no alarm after the 16 ms acquisition
    assert np.abs(err[ok]).max() < 2.0  # no count slip, no stall passed on
    assert abs(out["pair_offset_deg"][-1] - offset) < 0.1


def test_faster_than_the_speed_of_use_is_a_loud_alarm() -> None:
    """A clean pair at 30 m/s (12.6° per sample), above a configured ``max_speed_mps`` of
    8 m/s: every sample after the guard's 20-sample window is ``alarm`` with no active
    sensor, and the event says why; at 6 m/s nothing is alarmed."""
    for speed_mps, expect_alarm in ((30.0, True), (6.0, False)):
        step = speed_mps * 5e-4 / 0.086 * 60.0
        # mid-period start: clear of the count edges' reach (their start-up rule)
        true = 60.0 * 700 + 30.0 + step * np.arange(4000)
        p1, n1 = split(true)
        p2, n2 = split(true - 180.0)
        out = VotingSwitcher(pair_offset_deg=0.0, max_speed_mps=8.0).process(p1, n1, p2, n2)
        kinds = [int(k) for k in out["event_kind"]]
        if expect_alarm:
            assert out["alarm"][20:].all() and (out["active"][20:] == 0).all()
            assert 14 in kinds  # over-speed
        else:
            assert not out["alarm"].any() and 14 not in kinds


@pytest.mark.parametrize("speed_mps", [-100.0, -30.0, 30.0, 60.0, 100.0])
@pytest.mark.parametrize("lag", [0, 3])
def test_the_default_speed_range_reaches_100_mps(speed_mps: float, lag: int) -> None:
    """Up to 100 m/s (0.58 periods per sample at 500 µs, 86 mm), both directions, with
    both count registers ``lag`` samples late: the default switcher (its speed of use from
    the sample period) keeps every count with no alarm after the acquisition, and sensor
    2's lost count in a gap is corrected."""
    n = 3000
    step = speed_mps * 5e-4 / 0.086 * 60.0
    rng = np.random.default_rng(12)
    true = 60.0 * 5000 + 7.0 + step * np.arange(n)
    u2 = true - 180.0 - 2.0 + rng.normal(0, 0.2, n)
    k = 1500
    u2[k : k + 6] = u2[k]  # a stall over the gap ...
    u2[k + 6 :] -= 60.0 * np.sign(speed_mps)  # ... that loses a count
    p1, n1 = split(true + rng.normal(0, 0.2, n))
    p2, n2 = split(u2)
    if lag:
        n1 = np.r_[np.full(lag, n1[0]), n1[:-lag]]
        n2 = np.r_[np.full(lag, n2[0]), n2[:-lag]]
    out = VotingSwitcher().process(p1, n1, p2, n2)
    err = out["phase_unwrapped_deg"] - true
    ok = ~out["alarm"]
    assert ok[100:].all()
    # no count slips: one whole-period frame after the start ...
    frame = 60.0 * np.round(err[100] / 60.0)
    assert np.abs(err[100:] - frame).max() < 2.0
    if lag == 0:  # ... and it is the true one (a lagging register's first count is not)
        assert frame == 0.0
