"""Count edges learnt online (longstator/count_edge.py) and what the voting switcher makes
of them: the register lag, and how far the absolute count may be off at speed."""

import numpy as np
import pytest
from hypothesis import given, settings

from maglev_spd.config import VehicleConfig
from maglev_spd.evaluation.longstator_contract import evaluate_switching_contract
from maglev_spd.longstator.calibration import calibrate_longstator, count_edge_bound_deg
from maglev_spd.longstator.count_edge import CountEdgeEstimator, fit_count_edge
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.simulation.longstator import PairImperfections, simulate_longstator

from stage_contract import check_stage_contract, run_chunked, split_points


def _lagged(n: int, lag: int, wrap_at: int = 65536):
    k = np.arange(n)
    true = 60.0 * 65400 + 0.3 * k + 0.0002 * k**2  # accelerating, through the counter wrap
    late = np.r_[np.full(lag, true[0]), true[: n - lag]]
    return np.mod(true, 60.0), (late // 60).astype(np.int64) % wrap_at


@settings(max_examples=25, deadline=None)
@given(split_points(4000))
def test_estimator_streaming_contract(splits: list[int]) -> None:
    """Any chunking gives the same per-sample output and the same estimate."""
    phase, count = _lagged(4000, 2)
    check_stage_contract(lambda: CountEdgeEstimator(), [phase, count], splits)
    whole, chunked = CountEdgeEstimator(), CountEdgeEstimator()
    whole.process(phase, count)
    run_chunked(chunked, [phase, count], splits)
    assert whole.estimate == chunked.estimate


@pytest.mark.parametrize("lag", [0, 1, 3])
def test_the_online_fit_finds_the_register_lag_of_an_accelerating_sensor(lag: int) -> None:
    phase, count = _lagged(8000, lag)
    est = CountEdgeEstimator()
    est.process(phase, count)
    e = est.estimate
    assert e is not None
    assert abs(e.register_lag_samples - lag) < 0.3
    assert abs(e.edge_offset_deg) < 0.5


def test_too_few_count_steps_give_no_estimate() -> None:
    assert fit_count_edge(np.zeros(5), np.ones(5)) is None
    est = CountEdgeEstimator()
    est.process(np.full(100, 30.0), np.full(100, 7))
    assert est.estimate is None


def _accelerating(lag: int, seed: int = 1):
    imp = PairImperfections(
        pair_offset_mm=3.0,
        phase_zero_deg=(0.5, -0.4),
        register_lag_samples=(lag, lag),
        start_time_s=100.0,
    )
    v = VehicleConfig()
    return v, simulate_longstator(
        "accelerate", seed=seed, noise="low", speed_kmh=30.0, imperfections=imp, vehicle=v
    )


@pytest.mark.parametrize("lag", [0, 3])
def test_the_voting_learns_the_register_lag_as_calibrate_does(lag: int) -> None:
    """The voting's online estimate is the commissioning fit's maths on the same count
    steps (the last ``BUFFER_STEPS`` of them): both find the simulated lag."""
    v, rec = _accelerating(lag)
    c = rec.columns
    sw = switcher_from_config(v.longstator, v.switching)
    sw.process(c["s1_phase"], c["s1_count"], c["s2_phase"], c["s2_count"])
    cal = calibrate_longstator(c, v.longstator)
    for i in range(2):
        online, offline = sw.count_edges[i], cal.edges[i]
        assert online is not None
        assert abs(online.register_lag_samples - lag) < 0.5
        assert abs(offline.register_lag_samples - lag) < 0.5
        learnt = sw.learnt_register_lag(i)
        assert learnt is not None and abs(learnt - lag) < 0.6
    assert sw.absolute_count_uncertainty_periods == 0  # at 30 km/h a lag is told at the start
    bound = count_edge_bound_deg(cal.edges, v.switching.spike_edge_window_deg)
    assert bound is not None and bound < v.switching.spike_edge_window_deg


@pytest.mark.parametrize("lag", [0, 3])
def test_at_360_kmh_the_absolute_count_is_flagged_not_silently_off(lag: int) -> None:
    """At 0.58 periods per sample a 3-sample register lag leaves the first sample's count,
    the output's origin, 2-3 periods low, and at a constant speed no fit can tell the lag
    from the edge offset: the switcher says by how much the absolute count may be off (at
    least what it is), instead of presenting it as right."""
    imp = PairImperfections(
        pair_offset_mm=0.0, phase_zero_deg=(0.0, 0.0), register_lag_samples=(lag, lag),
        start_time_s=100.0,
    )  # fmt: skip
    v = VehicleConfig()
    rec = simulate_longstator(
        "constant", seed=2, noise="low", speed_kmh=360.0, imperfections=imp, vehicle=v,
        duration_s=0.5,
    )  # fmt: skip
    c = rec.columns
    sw = switcher_from_config(v.longstator, v.switching)
    out = sw.process(c["s1_phase"], c["s1_count"], c["s2_phase"], c["s2_count"])
    ok = ~out["alarm"]
    err = out["phase_unwrapped_deg"] - (60.0 * c["truth_count"] + c["truth_phase_deg"])
    periods_low = -int(np.round(np.median(err[ok]) / 60.0))
    assert sw.absolute_count_uncertainty_periods >= max(periods_low, 1)
    assert any("absolute count" in line for line in sw.summary_lines())


@pytest.mark.parametrize("lag", [0, 3])
def test_at_a_constant_speed_the_lag_is_not_separable_from_the_edge(lag: int) -> None:
    """A noisy phase at a constant speed: the step into a count step's sample shares its
    noise, which once gave a lag of 0 with a small uncertainty. The fit says instead that
    lag and edge are one number, and bounds the edge by the lag's range."""
    rng = np.random.default_rng(lag)
    k = np.arange(20000)
    true = 60.0 * 400 + 1.1 * k + 2.0  # 1.1 deg/sample; the count edge at the phase wrap
    late = np.r_[np.full(lag, true[0]), true[: len(k) - lag]]
    phase = np.mod(true + 0.2 * rng.standard_normal(len(k)), 60.0)
    est = CountEdgeEstimator()
    est.process(phase, (late // 60).astype(np.int64))
    e = est.estimate
    assert e is not None and not e.lag_separable
    assert np.isnan(e.register_lag_samples) and e.register_lag_std_samples == np.inf
    assert "speed" in e.reason and "not separable" in e.describe()
    # the offset's bound (a lag of 0-3 samples' travel) holds the truth, 0
    assert abs(e.edge_offset_deg) < 2.0 * e.edge_offset_std_deg + 0.3
    assert e.edge_offset_std_deg > 0.5  # the travel of 3 samples' lag: not known better


def test_where_the_phase_at_a_count_step_may_wrap_nothing_is_estimated() -> None:
    k = np.arange(4000)
    true = 60.0 * 400 + 20.0 * k + 0.0005 * k**2  # 20-24 deg/sample
    late = np.r_[np.full(3, true[0]), true[:-3]]
    est = CountEdgeEstimator()
    est.process(np.mod(true, 60.0), (late // 60).astype(np.int64))
    e = est.estimate
    assert e is not None and not e.lag_separable
    assert np.isnan(e.edge_offset_deg) and "modulo a period" in e.reason


@pytest.mark.parametrize("seed", [0, 1])
def test_the_learnt_edge_and_lag_hold_the_simulated_truth(seed: int) -> None:
    """An accelerating run with count edges ±6° off the phase wrap: the fit finds each
    sensor's lag, and its edge within the comparators' hysteresis (< 1.5°) plus 3 σ."""
    imp = PairImperfections(
        pair_offset_mm=2.0, phase_zero_deg=(1.0, -1.0), register_lag_samples=(3, 1),
        count_edge_deg=(5.0, -6.0), start_time_s=10.0,
    )  # fmt: skip
    v = VehicleConfig()
    rec = simulate_longstator("accelerate", seed=seed, noise="low", imperfections=imp, vehicle=v)
    c = rec.columns
    sw = switcher_from_config(v.longstator, v.switching)
    out = sw.process(c["s1_phase"], c["s1_count"], c["s2_phase"], c["s2_count"])
    for i in range(2):
        e = sw.count_edges[i]
        assert e is not None and e.lag_separable
        assert abs(e.register_lag_samples - imp.register_lag_samples[i]) < 0.5
        edge = imp.count_edge_deg[i]
        assert (
            -3 * e.edge_offset_std_deg < e.edge_offset_deg - edge < 1.5 + 3 * e.edge_offset_std_deg
        )
        # the per-sample band the vote uses: the prior until told, then the learnt reach
        band = out[f"edge_band{i + 1}_deg"]
        assert (
            band[0] == v.switching.voting.count_edge_misalignment_deg
            and abs(band[-1] - (abs(e.edge_offset_deg) + 3 * e.edge_offset_std_deg)) < 1.0
        )


def test_calibrate_says_when_the_lag_is_not_separable() -> None:
    from maglev_spd.config import LongStatorSensorConfig, to_toml_text
    from maglev_spd.longstator.calibration import calibrated_vehicle_toml

    imp = PairImperfections(register_lag_samples=(2, 2), count_edge_deg=(3.0, 3.0))
    rec = simulate_longstator("constant", seed=3, speed_kmh=15.0, imperfections=imp)
    cal = calibrate_longstator(rec.columns)
    assert all(not e.lag_separable for e in cal.edges) or all(
        e.register_lag_std_samples > 0.2 for e in cal.edges
    )
    text = calibrated_vehicle_toml(cal, to_toml_text(VehicleConfig()), LongStatorSensorConfig())
    if not cal.edges[0].lag_separable:
        assert "not separable" in text


def test_a_lone_sensor_meeting_the_other_ones_gap_at_speed_is_held_to_the_tolerance() -> None:
    """At 100 m/s sensor 2 reaches the gap that masked sensor 1, 3τ back, 5 samples
    later, before sensor 1 can be re-admitted: its first gap step (under the 6° gate) is
    not followed - the output coasts on the prediction instead."""
    v = VehicleConfig()
    rec = simulate_longstator("constant", seed=11, speed_kmh=360.0, noise="low", vehicle=v)
    c = rec.columns
    sw = switcher_from_config(v.longstator, v.switching)
    out = sw.process(c["s1_phase"], c["s1_count"], c["s2_phase"], c["s2_count"])
    m = evaluate_switching_contract(out, c)
    assert m.count_slips == 0 and m.silent_samples == 0 and m.max_unflagged_excess_deg < 3.0
    assert m.alarm_samples_after_start == 0


def test_a_lone_start_at_speed_is_not_held_against_an_unlearnt_prediction() -> None:
    """Sensor 1 a period off at a start at 268 km/h (its count edge 5.6° before the wrap,
    lag 2), masked; sensor 2 alone while the track has not learnt the speed from two
    agreeing sensors: the gap check of a lone sensor has no reference yet and must not
    turn the output into a coast on that prediction."""
    imp = PairImperfections(
        pair_offset_mm=-9.92408072927789, phase_zero_deg=(1.0965674401331507, -1.576950555404343),
        register_lag_samples=(2, 1), start_time_s=3858.98,
        count_edge_deg=(-5.605060184326307, -3.8039030792667217),
    )  # fmt: skip
    v = VehicleConfig()
    rec = simulate_longstator(
        "constant", seed=2011, noise="high", speed_kmh=268.26907009833235, imperfections=imp,
        vehicle=v, duration_s=1.0,
    )  # fmt: skip
    c = rec.columns
    sw = switcher_from_config(v.longstator, v.switching)
    out = sw.process(c["s1_phase"], c["s1_count"], c["s2_phase"], c["s2_count"])
    m = evaluate_switching_contract(out, c)
    assert m.count_slips == 0 and m.silent_samples == 0
    assert m.alarm_share_after_start < 1e-3
