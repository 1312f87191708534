"""The voting switcher: masking from the first distorted sample, EMI, coasting, alarm."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from maglev_spd.config import vehicle_from_toml_text
from maglev_spd.errors import ConfigError, InputError
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.longstator.switching import EVENT_KINDS, switcher_from_config
from maglev_spd.longstator.voting import VotingSwitcher

from signals import two_sensors as _two_sensors
from stage_contract import check_stage_contract, split_points

# the start-up plausibility rules judge a first step against the speed of use: these tests
# use a low-speed line's (the default, what the sample period allows, is 103 m/s)
LOW_SPEED_OF_USE_MPS = 8.0


def _kinds(out: dict[str, np.ndarray]) -> list[str]:
    return [EVENT_KINDS[int(k)] for k in out["event_kind"]]


@pytest.mark.parametrize("slope", [1.5, -1.5, 0.05])
def test_lost_counts_masked_at_first_sample(slope: float) -> None:
    loss = (300, 700) if slope > 0 else (700, 300)
    # 25° into a period: a start at the edge is an alarm until the phase moves on
    true, n1, p1, n2, p2 = _two_sensors(slope=slope, loss_at=loss, start=60.0 * 65530 + 25.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    np.testing.assert_allclose(out["phase_unwrapped_deg"], true, atol=1e-9)
    assert not out["alarm"].any()
    assert _kinds(out).count("count-correction") == 2


def _noisy(true: np.ndarray, seed: int = 0, sigma: float = 0.2):
    rng = np.random.default_rng(seed)
    a = true + rng.normal(0, sigma, len(true))
    b = true - 180.0 + rng.normal(0, sigma, len(true))
    n1, n2 = np.floor(a / 60).astype(np.int64), np.floor(b / 60).astype(np.int64)
    return a - 60 * n1, n1, b - 60 * n2, n2


def test_emi_on_healthy_sensor_is_masked_without_alarm() -> None:
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(2000)
    p1, n1, p2, n2 = _noisy(true)
    p1[[400, 401, 1200]] = np.mod(p1[[400, 401, 1200]] + 35.0, 60.0)  # EMI hits, sensor 1
    p2[900] = np.mod(p2[900] - 25.0, 60.0)  # and sensor 2
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    err = np.abs(out["phase_unwrapped_deg"] - true)
    assert err.max() < 1.5  # within the healthy sensors' noise floor (sigma 0.2)
    assert not out["alarm"].any()


def test_emi_on_both_sensors_coasts_without_alarm() -> None:
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(1000)
    p1, n1, p2, n2 = _noisy(true, seed=1)
    p1[500] = np.mod(p1[500] + 30.0, 60.0)
    p2[500] = np.mod(p2[500] - 30.0, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert "coast" in _kinds(out) and not out["alarm"].any()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 1.5


def test_both_sensors_distorted_raises_alarm() -> None:
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(1000)
    p1, n1, p2, n2 = _noisy(true, seed=2)
    rng = np.random.default_rng(5)
    p1[400:460] = rng.uniform(0, 60, 60)
    p2[400:460] = rng.uniform(0, 60, 60)
    out = VotingSwitcher(max_coast_samples=10, pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert out["alarm"][412:460].all() and (out["active"][412:460] == 0).all()


@given(splits=split_points(1200))
def test_voting_chunked(splits: list[int]) -> None:
    _, n1, p1, n2, p2 = _two_sensors()
    check_stage_contract(lambda: VotingSwitcher(pair_offset_deg=0.0), [p1, n1, p2, n2], splits)


def _stalling_zone(true: np.ndarray, lo: int, hi: int, depth_deg: float) -> np.ndarray:
    """A gradual stall: the phase lags by up to ``depth_deg`` inside [lo, hi), then the
    sensor has lost one count (-60°) after the zone."""
    lag = np.zeros(len(true))
    k = np.arange(hi - lo)
    lag[lo:hi] = depth_deg * np.sin(np.pi * k / (hi - lo)) + 60.0 * k / (hi - lo)
    lag[hi:] = 60.0
    return true - lag


def test_slow_stall_of_leading_sensor_never_reaches_output() -> None:
    """A stall that grows slowly (below the agreement tolerance for many samples) on the
    leading sensor, then the same gap 3 periods later on the trailing one: the output
    stays on the sensor that cannot be entering the gap, at the healthy noise floor."""
    slope = 0.4  # deg/sample: ~1.2 km/h
    n = 2600
    true = 60.0 * 500 + 25.0 + slope * np.arange(n)
    rng = np.random.default_rng(3)
    s1 = _stalling_zone(true, 600, 900, 4.0) + rng.normal(0, 0.1, n)
    zone2 = (600 + int(180 / slope), 900 + int(180 / slope))  # the same gap reaches sensor 2
    s2 = _stalling_zone(true - 180.0, *zone2, 4.0) + rng.normal(0, 0.1, n)
    n1, n2 = np.floor(s1 / 60).astype(np.int64), np.floor(s2 / 60).astype(np.int64)
    out = VotingSwitcher(pair_offset_deg=0.0).process(s1 - 60 * n1, n1, s2 - 60 * n2, n2)
    err = np.abs(out["phase_unwrapped_deg"] - true)
    assert err.max() < 0.6  # 6σ of one healthy sensor, while each stall reaches 4° + 60°
    assert not out["alarm"].any()
    assert _kinds(out).count("count-correction") == 2


@pytest.mark.parametrize("second", [0.0, -1.4])
def test_emi_on_output_sensor_is_held_not_handed_to_the_stalling_one(second: float) -> None:
    """The leading sensor (1) has a small stall (1.2°, under the tolerance) as it nears a
    gap; an EMI hit on the output sensor (2) for two samples, the second one smaller
    (``second`` degrees: within the tolerance of sensor 1 and under the spike test). The
    output is held on the local prediction over the hit, not handed to the stalling
    sensor (1.2° off until sensor 2 was re-admitted), and the hit's second sample is not
    taken for healthy. A longer hit is handed over after the hold."""
    n = 1500
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(n)
    rng = np.random.default_rng(12)
    lag = np.interp(np.arange(n), [500, 650, 900, 1000], [0.0, 1.2, 1.2, 0.0])
    s1 = true - lag + rng.normal(0, 0.05, n)
    s2 = true - 180.0 + rng.normal(0, 0.05, n)
    s2[700] += 20.0
    s2[701] += second
    s2[1200:1230] += 20.0  # not an EMI hit of 1-2 samples
    n1, n2 = np.floor(s1 / 60).astype(np.int64), np.floor(s2 / 60).astype(np.int64)
    out = VotingSwitcher(pair_offset_deg=0.0).process(s1 - 60 * n1, n1, s2 - 60 * n2, n2)
    assert (out["active"][600:900] == 2).all()
    assert np.abs(out["phase_unwrapped_deg"][:1100] - true[:1100]).max() < 0.5
    assert out["flag2"][1202:1230].all() and (out["active"][1202:1230] == 1).all()
    assert not out["alarm"].any()


def test_emi_on_output_sensor_within_tol_of_the_track_is_held() -> None:
    """Sensor 1 (leading) is 0.9° ahead of sensor 2, under the tolerance; a 1.0° EMI hit
    on the output sensor 2 away from it makes them disagree, but it is within the
    tolerance of the slow track (the mean of the two): the output sensor is the one that
    jumped away from the local prediction, so the output is held - sensor 1 is not masked
    and the hit is not passed on."""
    n = 1200
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(n)
    rng = np.random.default_rng(13)
    lag = np.interp(np.arange(n), [300, 450, 800, 900], [0.0, -0.9, -0.9, 0.0])
    s1 = true - lag + rng.normal(0, 0.05, n)
    s2 = true - 180.0 + rng.normal(0, 0.05, n)
    s2[600] -= 1.0
    n1, n2 = np.floor(s1 / 60).astype(np.int64), np.floor(s2 / 60).astype(np.int64)
    out = VotingSwitcher(pair_offset_deg=0.0).process(s1 - 60 * n1, n1, s2 - 60 * n2, n2)
    assert not out["flag1"].any() and (out["active"][400:800] == 2).all()
    # the hit is not passed on; elsewhere the output is within the sensors' 0.9° spread
    # (referred to sensor 1, it learns part of that spread as the pair's offset)
    r = out["phase_unwrapped_deg"]
    assert abs(r[600] - 0.5 * (r[599] + r[601])) < 0.3
    assert np.abs(r - true).max() < 1.0


def _agreeing(sigma: float, seed: int, n: int = 1000):
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(n)
    rng = np.random.default_rng(seed)
    return true, true + rng.normal(0, sigma, n), true - 180.0 + rng.normal(0, sigma, n)


def _vote(s1: np.ndarray, s2: np.ndarray) -> dict[str, np.ndarray]:
    n1, n2 = np.floor(s1 / 60).astype(np.int64), np.floor(s2 / 60).astype(np.int64)
    return VotingSwitcher(pair_offset_deg=0.0).process(s1 - 60 * n1, n1, s2 - 60 * n2, n2)


@pytest.mark.parametrize(("sigma", "hit"), [(0.05, 1.2), (0.3, 1.6)])
def test_small_common_mode_emi_is_held(sigma: float, hit: float) -> None:
    """Both agreeing sensors thrown ``hit`` degrees for one sample, under the tolerance
    and the gate: a jump of more than 3 σ_loc of the local predictor (at least tol_min/2)
    is held. (With tol_min as the least jump, 1.2° at low noise passed; with 6 σ_loc,
    1.6° at σ = 0.3°.)"""
    true, s1, s2 = _agreeing(sigma, seed=20)
    s1[600] += hit
    s2[600] += hit
    out = _vote(s1, s2)
    assert abs(out["phase_unwrapped_deg"][600] - true[600]) < 0.5 * hit
    assert not out["alarm"].any()


def test_return_from_a_common_excursion_is_not_held() -> None:
    """Both sensors drift 1.5° off over 4 samples and snap back: the local predictor
    followed the excursion, so the return is a jump from it - but back towards where the
    output was before, so it is not held; and the local predictor starts again from the
    output (re-converging, it made the next samples look like hits)."""
    true, s1, s2 = _agreeing(0.05, seed=20)
    ex = -1.5 * np.arange(1, 5) / 4
    s1[600:604] += ex
    s2[600:604] += ex
    out = _vote(s1, s2)
    assert np.abs(out["phase_unwrapped_deg"][604:] - true[604:]).max() < 0.3


def test_emi_hit_out_of_a_common_mode_coast_is_held() -> None:
    """A two-sample common-mode EMI hit: at the first sample sensor 2 is beyond the gate
    and sensor 1 just inside it (they agree, so the output coasts); at the second, sensor
    1 alone is still 5.5° off, inside the gate. Coming out of the coast onto it is a
    switch, but the output was the prediction: the jump is held, not passed on."""
    true, s1, s2 = _agreeing(0.05, seed=21)
    s1[600] += 5.8
    s2[600] += 6.3
    s1[601] += 5.5
    s2[601] += 6.3
    out = _vote(s1, s2)
    assert "coast" in _kinds(out)
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 0.5
    assert not out["alarm"].any()


def test_sensor_standing_in_gap_is_not_readmitted_without_travel() -> None:
    """Stopped with sensor 1 in a gap: its phase jitters around two lost counts. It must
    stay masked (no count 'correction' from chance agreement) until the train moves."""
    n = 3000
    # 0.29 m/s braking at 1 m/s² to a stop at sample ~573 [deg/sample, deg/sample²]
    speed = np.maximum(0.1 - 1.744e-4 * np.arange(n), 0.0)
    true = 60.0 * 500 + 25.0 + np.cumsum(speed)
    rng = np.random.default_rng(4)
    s1 = true.copy()
    s1[400:] -= 120.0 + rng.uniform(-1.0, 1.0, n - 400)  # in the gap, lost two counts
    s1[380:400] = true[380:400] - np.linspace(0, 120, 20)  # stalling on the way in
    s2 = true - 180.0 + rng.normal(0, 0.05, n)
    n1, n2 = np.floor(s1 / 60).astype(np.int64), np.floor(s2 / 60).astype(np.int64)
    out = VotingSwitcher(tol_min_deg=2.5, pair_offset_deg=0.0).process(
        s1 - 60 * n1, n1, s2 - 60 * n2, n2
    )
    assert "count-correction" not in _kinds(out)
    assert out["flag1"][420:].all() and (out["active"][420:] == 2).all()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 0.5


def test_disagreement_before_any_consensus_raises_alarm() -> None:
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(400)
    p1, n1, p2, n2 = _noisy(true, seed=6)
    p1[:2] = np.mod(p1[:2] + 13.0, 60.0)  # EMI on sensor 1 at the first two samples
    out = VotingSwitcher(readmit_samples=8, pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert out["alarm"][:2].all() and (out["active"][:2] == 0).all()
    # consensus once the masked sensor is re-admitted (8 agreeing samples)
    assert not out["alarm"][2 + 8 :].any()
    assert _kinds(out).count("alarm-on") == 1


def test_start_up_alarm_ends_at_the_first_agreement_after_a_hit() -> None:
    """EMI on sensor 1 at the first two samples (no consensus yet: alarm). At the first
    sample where it agrees with sensor 2 again (no count to correct, sensor 2 moved
    plausibly) it is re-admitted before the vote and the alarm ends there, without waiting
    ``confirm_samples`` more with both sensors right."""
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(400)
    p1, n1, p2, n2 = _noisy(true, seed=6)
    p1[:2] = np.mod(p1[:2] + 13.0, 60.0)
    out = VotingSwitcher(readmit_samples=8, confirm_samples=3, pair_offset_deg=0.0).process(
        p1, n1, p2, n2
    )
    assert out["alarm"][:2].all()
    assert not out["alarm"][2:].any()
    assert np.abs(out["phase_unwrapped_deg"][2:] - true[2:]).max() < 1.5


def test_start_up_agreement_made_by_a_common_mode_hit_is_not_a_consensus() -> None:
    """EMI on sensor 2 at the first sample, then both sensors thrown 12° together at
    samples 1-2: they agree, but neither moved plausibly since the last sample, so that
    agreement is not the first consensus - every sample the output is wrong is alarmed."""
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(400)
    p1, n1, p2, n2 = _noisy(true, seed=6, sigma=0.1)
    p2[0] = np.mod(p2[0] - 5.0, 60.0)
    for p in (p1, p2):
        p[1:3] = np.mod(p[1:3] + 12.0, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0, max_speed_mps=LOW_SPEED_OF_USE_MPS).process(
        p1, n1, p2, n2
    )
    wrong = np.abs(out["phase_unwrapped_deg"] - true) > 1.5
    assert wrong[1:3].all() and out["alarm"][wrong].all()
    assert not out["alarm"][40:].any()


def test_small_emi_on_lone_sensor_is_held_on_local_prediction() -> None:
    """Sensor 2 is masked in a gap zone; a 3.5° EMI hit (inside the 6° prediction gate) on
    the lone healthy sensor 1 is held on the local α-β prediction, not passed on."""
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(1500)
    p1, n1, p2, n2 = _noisy(true, seed=7, sigma=0.05)
    rng = np.random.default_rng(8)
    p2[700:900] = rng.uniform(0, 60, 200)  # sensor 2 in a gap zone
    p1[800] = np.mod(p1[800] + 3.5, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert out["flag2"][800] and out["active"][800] == 1
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 0.5
    assert not out["alarm"].any()


@pytest.mark.parametrize("hit", [30, 49])
def test_common_mode_emi_before_the_track_has_learnt_the_speed_is_held(hit: int) -> None:
    """Both sensors thrown 18° for two samples while the slow track is still learning the
    speed (its first 50 agreeing samples; also after the two sensors overrule it), so its
    gate is open: the local α-β predictor (warm after 20) holds the output, and the held
    hit is not fed to the track (at sample 49 it would end the warm-up on the hit and
    coast 18° off)."""
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(600)
    p1, n1, p2, n2 = _noisy(true, seed=9, sigma=0.2)
    for p in (p1, p2):
        p[hit : hit + 2] = np.mod(p[hit : hit + 2] + 18.0, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 1.5
    assert not out["alarm"].any()


def test_common_mode_emi_in_the_first_samples_raises_the_alarm() -> None:
    """Both sensors thrown 8° at samples 2-3, before anything knows the speed: no train
    moves that far in one sample (max_speed_mps), so those samples are alarmed, not
    passed on silently; the alarm ends once the output has moved plausibly again."""
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(600)
    p1, n1, p2, n2 = _noisy(true, seed=10, sigma=0.2)
    for p in (p1, p2):
        p[2:4] = np.mod(p[2:4] - 8.0, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0, max_speed_mps=LOW_SPEED_OF_USE_MPS).process(
        p1, n1, p2, n2
    )
    wrong = np.abs(out["phase_unwrapped_deg"] - true) > 1.5
    assert wrong[2:4].all() and out["alarm"][wrong].all()
    # the output comes back within a plausible travel of sample 1 two samples later: the
    # excursion was the hit, and the alarm ends there (it lasted 20 samples more before)
    assert not out["alarm"][4:].any()
    assert np.abs(out["phase_unwrapped_deg"][4:] - true[4:]).max() < 1.5


def test_common_mode_start_up_step_that_lasts_keeps_the_alarm() -> None:
    """The same step lasting 5 samples is longer than an EMI hit: which side of it is
    right is not known, so the alarm stays up until the output has moved plausibly for
    the local predictor's warm-up (20 samples) after the step back."""
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(600)
    p1, n1, p2, n2 = _noisy(true, seed=10, sigma=0.2)
    for p in (p1, p2):
        p[2:7] = np.mod(p[2:7] - 8.0, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0, max_speed_mps=LOW_SPEED_OF_USE_MPS).process(
        p1, n1, p2, n2
    )
    assert out["alarm"][2 : 7 + 19].all()
    assert not out["alarm"][40:].any()


@pytest.mark.parametrize("lag", [1, 2, 4])
def test_count_lagging_its_phase_wrap_at_the_first_sample(lag: int) -> None:
    """Sensor 2's phase wrapped just before the recording began and its count follows
    ``lag`` samples late: its first samples read a whole period low (a phase-edge spike),
    both phases just above 0. A count can only lag there, so the lower reading is the
    spike: sensor 1 is right from the first sample, no alarm (33 alarm samples in the full
    suite's stop-in-gap seed 35 before, which had the phases on both sides of the edge)."""
    true = 60.0 * 500 + 0.6 + 0.5 * np.arange(400)  # phase 0.6° at the first sample
    p1, n1, p2, n2 = _noisy(true, seed=11, sigma=0.05)
    n2[:lag] -= 1
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert not out["alarm"].any()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 0.5
    assert "count-correction" not in _kinds(out)


def test_count_leading_its_phase_wrap_at_the_first_sample() -> None:
    """Sensor 1's count stepped just before the recording began, its phase wraps 3
    samples later: it reads a whole period high, both phases just below 60. A count can
    only lead there, so the higher reading is the spike: sensor 2 is right from the first
    sample, no alarm (sensor 1's converter carries the spike by continuity until its phase
    leaves the edge window, then it is re-admitted without a count correction)."""
    true = 60.0 * 500 + 59.4 + 0.2 * np.arange(600)  # wraps at sample 3
    p1, n1, p2, n2 = _noisy(true, seed=13, sigma=0.05)
    n1[:3] += 1
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert not out["alarm"].any()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 0.5
    assert out["flag1"][0] and not out["flag1"][-1]
    assert "count-correction" not in _kinds(out)


def test_period_apart_on_both_sides_of_the_edge_at_the_first_sample_is_an_alarm() -> None:
    """Sensor 1 reads just below 60 (right), sensor 2 just above 0 with its count lagging
    (a period low): either could be the spike (a lead below 60, a lag above 0), so the
    first samples are an alarm - until sensor 2's late count edge comes (the converter
    takes it) and the two agree."""
    true = 60.0 * 500 + 59.95 + 0.5 * np.arange(400)
    p1, n1, p2, n2 = _noisy(true, seed=14, sigma=0.0)
    p1[0], n1[0] = 59.9, 500  # noise just below the edge: 0.05° off, its count right
    p2[0] = 0.1
    n2[:3] = 500 - 3  # sensor 2's count follows its wrap 3 samples late
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert out["alarm"][0] and (out["active"][0] == 0)
    assert not out["alarm"][4:].any()
    assert np.abs(out["phase_unwrapped_deg"][4:] - true[4:]).max() < 0.5


def test_sensor_standing_in_gap_is_not_readmitted_during_a_coast() -> None:
    """Stopped with sensor 1 in a gap (its phase off by up to 1.4°, count kept), sensor 2
    the output; an EMI hit on sensor 2 for 3 samples makes the output coast. Sensor 1,
    masked for long, agreed with the output until then by chance; it must not end the coast
    after the 3 confirm samples of an EMI mask (agreement counts from the coast's start,
    and a long mask needs readmit samples): the output comes back to sensor 2."""
    n = 3000
    speed = np.maximum(0.1 - 1.744e-4 * np.arange(n), 0.0)
    true = 60.0 * 500 + 25.0 + np.cumsum(speed)
    rng = np.random.default_rng(11)
    s1 = true.copy()
    s1[380:400] = true[380:400] - np.linspace(0, 30, 20)  # stalling on the way in
    s1[400:] -= np.resize([1.4, -1.4], n - 400)  # standing in the gap
    s2 = true - 180.0 + rng.normal(0, 0.05, n)
    s2[1500:1503] += 25.0  # EMI on the output sensor
    n1, n2 = np.floor(s1 / 60).astype(np.int64), np.floor(s2 / 60).astype(np.int64)
    out = VotingSwitcher(tol_min_deg=2.5, pair_offset_deg=0.0).process(
        s1 - 60 * n1, n1, s2 - 60 * n2, n2
    )
    assert out["flag1"][420:].all()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 0.5


def test_config_geometry_and_speed_limit_reach_the_voting_switcher() -> None:
    """The configured sample period, tooth-slot period and voting max_speed_mps set the
    switcher's acceleration and start-up step limits (they were left at the defaults)."""
    v = vehicle_from_toml_text(
        "[longstator]\nsample_period_s = 0.00025\ntooth_slot_period_mm = 80.0\n"
        "[switching.voting]\nmax_speed_mps = 4.0\n"
    )
    sw = switcher_from_config(v.longstator, v.switching, "voting")
    assert isinstance(sw, VotingSwitcher)
    assert (sw.sample_period_s, sw.tooth_slot_period_mm, sw.max_speed_mps) == (2.5e-4, 80.0, 4.0)
    assert sw._step_max_deg == pytest.approx(2 * 1.5 + 4.0 * 2.5e-4 * 60 / 0.080)


def test_small_emi_on_the_output_sensor_is_replaced_by_the_other_one() -> None:
    """A 0.6° hit on the output sensor (sensor 2, the trailing one going forwards) is
    under the tolerance and the spike threshold (0.75°), but the two sensors' disagreement
    jumps from its steady mean by 8 σ: the output is sensor 1 plus the mean disagreement
    there (it was sensor 2, 0.6° off)."""
    true = 60.0 * 500 + 25.0 + 1.2 * np.arange(600)
    p1, n1, p2, n2 = _noisy(true, seed=12, sigma=0.05)
    p2 = p2.copy()
    p2[400] += 0.6
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert out["active"][399] == 2 and out["active"][400] == 2
    assert abs(out["phase_unwrapped_deg"][400] - true[400]) < 0.25
    ref = VotingSwitcher(pair_offset_deg=0.0).process(
        p1, n1, *_noisy(true, seed=12, sigma=0.05)[2:]
    )
    assert np.abs(ref["phase_unwrapped_deg"] - true).max() < 0.25
    assert not out["alarm"].any()


def test_pair_a_whole_period_off_a_long_coast_is_count_corrected() -> None:
    """Sensor 1 is in a gap zone (masked); the lone sensor 2 loses a count (masked: a
    coast, then the alarm); sensor 1 comes back with a lost count of its own. The coast's
    prediction cannot have drifted by half the tolerance at the acceleration limit, so it
    stays the reference past ``max_coast_samples``: sensor 2, a whole period off it, is
    count-corrected to it and ends the alarm (sample 322); sensor 1 follows. No slip."""
    true = 60.0 * 500 + 25.0 + 1.0 * np.arange(800)
    p1, n1, p2, n2 = _noisy(true, seed=15, sigma=0.05)
    rng = np.random.default_rng(16)
    p1[290:400] = rng.uniform(0, 60, 110)  # sensor 1 in a gap zone
    n1[400:] -= 1  # ... it lost a count there
    n2[300:] -= 1  # the lone sensor 2 loses one too
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    ok = ~out["alarm"]
    alarm = np.flatnonzero(out["alarm"])
    assert alarm.min() == 310 and alarm.max() < 330  # the coast's alarm, then sensor 2
    assert np.abs(out["phase_unwrapped_deg"] - true)[ok].max() < 0.5
    assert not out["alarm"][-100:].any()
    assert _kinds(out).count("count-correction") >= 2


def test_lone_sensor_hit_by_emi_while_accelerating_comes_back() -> None:
    """Sensor 1 in a long gap zone, the train accelerating at 2.5 m/s², the lone sensor 2
    thrown 20° for one sample: masked, the output coasts on the prediction plus the lag the
    slow lone track had behind sensor 2, which is re-admitted against the same - not an
    alarm for the rest of the zone with the output drifting (the holdout suite's
    stop-and-go/high/*/seed118: 638 alarm samples, then a slip)."""
    k = np.arange(3000)
    dt, tau = 5e-4, 0.086
    true = 60.0 * 500 + 25.0 + (1.0 * k * dt + 0.5 * 2.5 * (k * dt) ** 2) * 60.0 / tau
    p1, n1, p2, n2 = _noisy(true, seed=17, sigma=0.2)
    rng = np.random.default_rng(18)
    p1[1000:2500] = rng.uniform(0, 60, 1500)  # sensor 1 in a gap zone
    p2[1600] = np.mod(p2[1600] + 20.0, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert not out["alarm"].any()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 1.0


def test_a_common_mode_hit_does_not_count_towards_the_pair_overruling_the_track() -> None:
    """Both sensors thrown 20° together for two samples: the output coasts, and both come
    back against the prediction. The hit's samples (the two agree with each other there)
    must not count towards the pair's run that overrules the prediction - that restarted
    the track, whose open gate then passed a second hit 10 samples later (17.6° in the
    holdout suite's stop-and-go/high/*/seed128)."""
    true = 60.0 * 500 + 25.0 + 0.8 * np.arange(600)
    p1, n1, p2, n2 = _noisy(true, seed=19, sigma=0.2)
    for p in (p1, p2):
        p[300:302] = np.mod(p[300:302] + 20.0, 60.0)
        p[312:314] = np.mod(p[312:314] - 15.0, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert "readmit-unreferenced" not in _kinds(out)
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 1.5
    assert not out["alarm"].any()


def test_a_common_mode_hit_lasting_four_samples_does_not_overrule_a_short_coast() -> None:
    """``brake-to-stop/high/mixed/seed518`` (fresh seeds 500-539): both sensors thrown
    8.2, 8.1, 6.2, 5.8° for 4 samples. The two agreed with each other for
    ``confirm_samples`` (3) and overruled the coast's prediction: 6.3° without alarm.
    Three samples into a coast the prediction cannot have drifted 6°: the coast goes on
    and both sensors come back against it."""
    true = 60.0 * 500 + 25.0 + 0.66 * np.arange(600)
    p1, n1, p2, n2 = _noisy(true, seed=24, sigma=0.2)
    for p in (p1, p2):
        p[300:304] = np.mod(p[300:304] + np.array([8.2, 8.1, 6.2, 5.8]), 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert not out["alarm"].any()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 1.5


def test_a_start_up_hit_does_not_teach_the_local_predictor_its_noise() -> None:
    """``stop-and-go/high/mixed/seed909`` (fresh seeds 900-939): EMI on sensor 2 at sample
    9, then 46° on sensor 1 at sample 10 - an alarm, the local predictor restarted - and
    σ_loc had learnt the excursion (6.8°, decaying over hundreds of samples): a 4°
    common-mode hit at sample 49 passed (2.8° above the floor). σ_loc learns from trusted
    outputs only."""
    true = 60.0 * 500 + 25.0 + 1.04 * np.arange(400)
    p1, n1, p2, n2 = _noisy(true, seed=25, sigma=0.1)
    p2[9] = np.mod(p2[9] - 7.0, 60.0)
    p1[10] = np.mod(p1[10] - 46.0, 60.0)
    for p in (p1, p2):
        p[49] = np.mod(p[49] + 4.1, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0, max_speed_mps=LOW_SPEED_OF_USE_MPS).process(
        p1, n1, p2, n2
    )
    assert not out["alarm"][12:].any()
    assert np.abs(out["phase_unwrapped_deg"] - true)[~out["alarm"]].max() < 1.0


def test_a_common_mode_hit_while_the_local_predictor_warms_up_is_held() -> None:
    """``stop-and-go/high/mixed/seed222`` (fresh seeds 200-239): a 3.5° common-mode hit at
    sample 16, before the local predictor's 20-sample warm-up, passed (2.35° above the
    floor). The track's warm-up prediction (the mean slope since the first agreement) is
    the reference there: the hit is held."""
    true = 60.0 * 500 + 25.0 + 1.16 * np.arange(300)
    p1, n1, p2, n2 = _noisy(true, seed=26, sigma=0.2)
    for p in (p1, p2):
        p[16] = np.mod(p[16] + 3.5, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert not out["alarm"].any()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 1.2


def test_a_hold_on_a_small_jump_does_not_use_up_the_hold_of_a_large_hit() -> None:
    """While the slow track still learns the speed (its gate is open), a 1.2° common-mode
    jump is held on the local prediction, and a 15° common-mode hit on the next two
    samples must be held too: a jump larger than gate_deg gets two more samples of hold."""
    true = 60.0 * 500 + 25.0 + 0.8 * np.arange(200)
    p1, n1, p2, n2 = _noisy(true, seed=20, sigma=0.05)
    for p in (p1, p2):
        p[30] = np.mod(p[30] + 1.2, 60.0)
        p[31:33] = np.mod(p[31:33] + 15.0, 60.0)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 1.5


def test_restore_refuses_a_snapshot_of_another_state_layout() -> None:
    """The voting kernel indexes its state arrays without bounds checks: a snapshot of an
    earlier version (fewer slots) is refused with a message naming the array."""
    sw = VotingSwitcher(pair_offset_deg=0.0)
    snap = sw.snapshot()
    snap["st"] = snap["st"][:24]
    with pytest.raises(InputError, match="'st' has shape"):
        VotingSwitcher(pair_offset_deg=0.0).restore(snap)


def _led_start(true: np.ndarray, lag_deg: float = 0.1):
    """Both sensors' phases read ``lag_deg`` behind the truth and their counts step at the
    true wrap: a recording that begins just after a wrap begins with both counts past it
    and both phases not yet, a period high."""
    a, b = true - lag_deg, true - 180.0 - lag_deg
    n1, n2 = np.floor(true / 60).astype(np.int64), np.floor((true - 180.0) / 60).astype(np.int64)
    return np.mod(a, 60.0), n1, np.mod(b, 60.0), n2


def test_start_at_a_wrap_with_both_counts_past_it_is_an_alarm_not_a_period_off() -> None:
    """``stop-in-gap/low/mixed/seed514`` (fresh seeds 500-539): both sensors' counts had
    stepped just before the recording began, their phases (0.1° behind) had not wrapped
    yet - the first sample reads a period high on both, then right. The converters took
    the first sample as their reference and read a period high until the phases left the
    12° edge window: 60° without alarm for 33 samples, then a silent jump. Either the
    first counts had led their wraps or the later ones lag them, and the two sensors
    cannot tell (their phases match): alarm until the converters do."""
    true = 60.0 * 500 + 0.05 + 0.4 * np.arange(300)
    p1, n1, p2, n2 = _led_start(true)
    exit_ = 1 + int(np.argmax(p1[1:] >= 12.0))  # the phase leaves the edge window
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    err = np.abs(out["phase_unwrapped_deg"] - true)
    assert err[~out["alarm"]].max() < 0.5
    assert out["alarm"][:exit_].all() and (out["active"][:exit_] == 0).all()
    assert not out["alarm"][exit_ + 2 :].any()
    assert "count-correction" not in _kinds(out)
    conv = PhaseConverter(edge_rule="nearest").process(p1, n1)
    assert (conv["start_open"][1:exit_] == 3).all() and not conv["start_open"][exit_:].any()


@given(
    st.floats(-14.0, 14.0),
    st.floats(0.02, 1.0),
    st.sampled_from([1.0, -1.0]),
    st.floats(-2.0, 2.0),
    st.floats(-2.0, 2.0),
)
def test_a_start_near_a_wrap_is_never_a_silent_period_off(
    start_deg: float, speed_deg: float, sign: float, offset1_deg: float, offset2_deg: float
) -> None:
    """Any start near a wrap (``start_deg`` from it), either direction, each sensor's
    count edge up to 2° before or after its phase wrap: wherever the output carries no
    alarm it is right - from the first sample on. (A first sample just below 60 whose
    counts had both led their wraps read 60° high without alarm: 11 of 3600 fresh runs.)"""
    n = int(40.0 / speed_deg) + 1  # 40° of travel: out of the edge window at the end
    true = 60.0 * 500 + start_deg + sign * speed_deg * np.arange(n)
    p1, p2 = np.mod(true, 60.0), np.mod(true - 180.0, 60.0)
    n1 = np.floor((true - offset1_deg) / 60.0).astype(np.int64)
    n2 = np.floor((true - 180.0 - offset2_deg) / 60.0).astype(np.int64)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    quiet = ~out["alarm"]
    assert quiet[-1]
    np.testing.assert_allclose(out["phase_unwrapped_deg"][quiet], true[quiet], atol=1e-6)


def test_standing_at_a_wrap_with_both_counts_past_it_stays_an_alarm() -> None:
    """A train standing 0.1° before a wrap whose counts have both stepped already: each
    reads 60° high, and nothing can tell while it stands - alarm, not a silent period off,
    until the train moves back and the counts step back (a count step with no wrap: they
    had led); from there on the output is right without alarm."""
    standing = np.full(400, 60.0 * 500 - 0.1)
    true = np.concatenate([standing, standing[0] - 0.2 * np.arange(1, 200)])
    p1, p2 = np.mod(true, 60.0), np.mod(true - 180.0, 60.0)
    n1 = np.floor((true + 0.5) / 60.0).astype(np.int64)  # count edges 0.5° before the wrap
    n2 = np.floor((true - 180.0 + 0.5) / 60.0).astype(np.int64)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    told = int(np.argmax(n1 != n1[0]))  # the counts step back
    assert told > 400
    assert out["alarm"][:told].all() and (out["active"][:told] == 0).all()
    assert not out["alarm"][told:].any()
    err = np.abs(out["phase_unwrapped_deg"] - true)
    assert err[~out["alarm"]].max() < 1e-6


def test_start_before_a_wrap_with_both_counts_lagging_it_is_a_short_alarm() -> None:
    """The other reading of the same samples: the first sample right just below 60, the
    counts stepping 3 samples after the wrap. The alarm lasts until the count step tells
    (3 samples), and the output is right from it on."""
    true = 60.0 * 500 + 59.5 + 0.4 * np.arange(300)  # wraps at sample 2
    p1, n1, p2, n2 = _noisy(true, seed=17, sigma=0.0)
    n1[2:5] -= 1
    n2[2:5] -= 1
    conv = PhaseConverter(edge_rule="nearest").process(p1, n1)
    np.testing.assert_allclose(conv["p_ha"], true, atol=1e-9)
    assert (conv["start_open"][:2] == 2).all() and (conv["start_open"][2:5] == 3).all()
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert out["alarm"][2:5].all() and not out["alarm"][5:].any()
    assert np.abs(out["phase_unwrapped_deg"] - true)[~out["alarm"]].max() < 0.5


def test_sensor_back_from_its_gap_with_a_lost_count_ends_a_coast() -> None:
    """``reverse/nominal/*/seed118`` (holdout): sensor 2 leaves its gap zone a period off
    (a lost count) and sensor 1 enters its own 4 samples later, before sensor 2 was
    re-admitted against it. The coast that follows ended only when sensor 1 came back: 83
    alarm samples with sensor 2 healthy. Sensor 2 agrees with the short coast's
    prediction by a whole period over the travel: its count is corrected to it, and the
    coast ends before the alarm."""
    true = 60.0 * 500 + 25.0 - 1.0 * np.arange(900)
    p1, n1, p2, n2 = _noisy(true, seed=18, sigma=0.05)
    rng = np.random.default_rng(19)
    p2[200:376] = rng.uniform(0, 60, 176)  # sensor 2 (leading in reverse) in its zone
    n2[376:] += 1  # ... a count lost there (going backwards: one decrement missed)
    p1[380:556] = rng.uniform(0, 60, 176)  # sensor 1 in the same gap, 4 samples later
    n1[556:] += 1
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert not out["alarm"].any()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 0.5
    assert _kinds(out).count("count-correction") >= 2


def test_common_mode_emi_hit_while_the_start_is_open_is_no_fresh_start() -> None:
    """``accelerate/nominal/abrupt/seed833`` (fresh seeds 800-839): both phases crossed
    the wrap before their counts (the start open, an alarm), then a common-mode EMI hit
    threw both 15° out of the edge window. That closed both starts, and the switcher's
    fresh start took the hit for its first consensus: 44° without alarm for 2 samples. A
    phase thrown out of the window without a period jump tells nothing: the start stays
    open through it."""
    true = 60.0 * 500 + 59.0 + 0.1 * np.arange(400)  # wraps at sample 10
    p1, n1, p2, n2 = _noisy(true, seed=20, sigma=0.0)
    n1[10:22] -= 1  # both counts follow the wrap 12 samples late
    n2[10:22] -= 1
    for p in (p1, p2):
        p[14:16] += 15.6  # common-mode EMI
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    err = np.abs(out["phase_unwrapped_deg"] - true)
    assert err[~out["alarm"]].max() < 0.5
    assert out["alarm"][10:22].all()


def test_a_hold_on_a_small_jump_does_not_use_up_the_hold_of_a_hit_under_the_gate() -> None:
    """``stop-in-gap/high/*/seed128`` (holdout) and ``stop-in-gap/high/gradual/seed713``:
    sensor 1 stands in its gap (masked), the lone sensor 2 jumps 0.9° (noise, held), then
    a 2-sample EMI hit of 5.3° - under gate_deg (6°), so the two more samples of hold did
    not apply and the hit's second sample passed (3.6° above the floor). A jump larger
    than tol gets them too."""
    true = 60.0 * 500 + 25.0 + 0.3 * np.arange(600)
    p1, n1, p2, n2 = _noisy(true, seed=21, sigma=0.05)
    rng = np.random.default_rng(22)
    p1[100:] = rng.uniform(0, 60, 500)  # sensor 1 in a gap zone from sample 100
    p2[400] += 0.9
    p2[401:403] += 5.3
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    assert out["flag1"][150:].all() and not out["alarm"][150:].any()
    assert np.abs(out["phase_unwrapped_deg"] - true)[150:].max() < 1.5


def test_after_a_start_the_counts_lagged_the_switcher_goes_on_warm() -> None:
    """``accelerate/high/mixed/seed614`` (fresh seeds 600-639): both counts lagged the wrap
    after an open start (alarm until they stepped). The switcher then started afresh, its
    local predictor cold, and a 4.8° common-mode EMI hit 11 samples later passed (3.2°
    above the floor). The counts lagged, so what came before was right: it goes on warm,
    and the hit is held."""
    true = 60.0 * 500 + 52.1 + 0.4 * np.arange(300)  # wraps at sample 20
    p1, n1, p2, n2 = _noisy(true, seed=23, sigma=0.0)
    n1[20:23] -= 1  # both counts follow the wrap 3 samples late
    n2[20:23] -= 1
    for p in (p1, p2):
        p[34] += 4.8  # common-mode EMI, 11 samples after the alarm
    # the first sample 7.9 deg from the wrap: a count edge reaching 9 deg may have led it
    out = VotingSwitcher(pair_offset_deg=0.0, count_edge_misalignment_deg=9.0).process(
        p1, n1, p2, n2
    )
    assert out["alarm"][20:23].all() and not out["alarm"][23:].any()
    assert np.abs(out["phase_unwrapped_deg"] - true)[~out["alarm"]].max() < 0.5
    # ... one reaching 2.5 deg cannot have: the crossing without a count step is the
    # registers' lag, which the converters' continuity reads right - no alarm
    out = VotingSwitcher(pair_offset_deg=0.0, count_edge_misalignment_deg=2.5).process(
        p1, n1, p2, n2
    )
    assert not out["alarm"][1:].any()
    assert np.abs(out["phase_unwrapped_deg"] - true)[1:].max() < 0.5


def test_a_known_smaller_count_edge_misalignment_shortens_the_start_up_alarm() -> None:
    """A slow start 0.4° after the phase wrap, both counts right: with 2.5° configured
    the switcher cannot know both counts are not lagging until a phase has left 2.5° (53
    samples at 0.04°/sample); configured to 0.5°, until it has left 0.5°. Neither
    emits a wrong value unflagged, and the setting reaches it from vehicle.toml."""
    true = 60.0 * 500 + 0.4 + 0.04 * np.arange(200)
    p1, n1, p2, n2 = _noisy(true, seed=21, sigma=0.0)
    alarms = {}
    for deg in (2.5, 0.5):
        v = vehicle_from_toml_text(
            "[longstator]\npair_offset_deg = 0.0\n"
            f"[switching.voting]\ncount_edge_misalignment_deg = {deg}\n"
        )
        sw = switcher_from_config(v.longstator, v.switching, "voting")
        out = sw.process(p1, n1, p2, n2)
        alarms[deg] = int(out["alarm"].sum())
        assert not out["alarm"][alarms[deg] :].any()  # one alarm, from the first sample
        assert np.abs(out["phase_unwrapped_deg"] - true)[~out["alarm"]].max() < 1e-6
    assert alarms[2.5] == 53 and alarms[0.5] == 3
    with pytest.raises(InputError, match="count_edge_misalignment_deg"):
        VotingSwitcher(count_edge_misalignment_deg=12.0)
    with pytest.raises(ConfigError, match="below spike_edge_window_deg"):
        vehicle_from_toml_text("[switching]\nspike_edge_window_deg = 2.0\n")


def test_state_slot_constants_follow_the_legend() -> None:
    """Each ``ST_*`` / ``SF_*`` slot constant is its field's offset in ``ST_FIELDS`` /
    ``SF_FIELDS`` (the kernel's legend), and the state arrays have the tables' sizes."""
    from maglev_spd.longstator import voting_state as vs

    for prefix, fields, key in (
        ("ST_", vs.ST_FIELDS, "st"),
        ("SF_", vs.SF_FIELDS, "sf"),
    ):
        names = [name for name, _, _ in fields]
        assert len(set(names)) == len(names)
        offset = 0
        for name, width, meaning in fields:
            assert getattr(vs, prefix + name.upper()) == offset, name
            assert width >= 1 and meaning
            offset += width
        assert getattr(vs, prefix + "SIZE") == offset
        assert len(VotingSwitcher().snapshot()[key]) == offset
    assert dict((n, w) for n, w, _ in vs.SF_FIELDS)["out_ring"] == vs.SPIKE_REF_SAMPLES
    for i, name in enumerate(vs.GAIN_NAMES):
        assert getattr(vs, "G_" + name.upper()) == i
    assert len(VotingSwitcher()._gains) == len(vs.GAIN_NAMES)
