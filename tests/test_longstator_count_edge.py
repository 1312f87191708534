"""Count edges learnt online (longstator/count_edge.py) and what the voting switcher makes
of them: the register lag, and how far the absolute count may be off at speed."""

import numpy as np
import pytest
from hypothesis import given, settings

from maglev_spd.config import VehicleConfig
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
