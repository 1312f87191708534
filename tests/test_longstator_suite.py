"""Seeded scenario suites on the coil-level simulator: the pinned outcomes of the switchers.

Paper A's detectors see abrupt changes: on the suite of abrupt (end-face, paper A Fig. 6)
distortions at low noise they switch without a single count slip or false switch. On
gradual stalls they cannot (docs/longstator.md shows the measured table); the voting
switcher must then still keep every count.
"""

import pytest

from maglev_spd.config import VehicleConfig
from maglev_spd.evaluation.suite_longstator import Case, aggregate, parse_case, run_case

SCENARIOS = ("constant", "accelerate", "brake-to-stop", "stop-in-gap", "reverse", "stop-and-go")

# the error of the pair-offset estimate that the output carries on sensor 2 [deg]
OFFSET_ERROR_DEG = 0.05
# the start-up rules, with the pair's offset given (this simulator's suites place the pair
# exactly): no acquisition window at the start
KNOWN_OFFSET = VehicleConfig(longstator={"pair_offset_deg": 0.0})


@pytest.fixture(scope="module")
def abrupt_low() -> dict[str, dict[str, object]]:
    cases = [Case(s, "low", seed, "abrupt") for s in SCENARIOS for seed in range(3)]
    return aggregate([(c, run_case(c, ("full", "simplified", "voting"))) for c in cases])


@pytest.mark.parametrize("algorithm", ["full", "simplified", "voting"])
def test_no_slip_no_false_switch_on_abrupt_distortions(
    abrupt_low: dict[str, dict[str, object]], algorithm: str
) -> None:
    m = abrupt_low[algorithm]
    assert m["gap_crossings"] == 42 and m["distorted_crossings"] == 42
    assert m["count_slips"] == 0
    assert m["missed_switches"] == 0
    if algorithm != "voting":  # voting also hands over between two healthy sensors
        assert m["false_switches"] == 0


def test_paper_delays_on_abrupt_distortions(abrupt_low: dict[str, dict[str, object]]) -> None:
    # measured from the first distorted sample (> 5 deg off truth) to the detector's flag
    assert abrupt_low["simplified"]["delay_median"] <= 2  # Eq. 15: 2 samples
    assert abrupt_low["full"]["delay_median"] <= 4  # Eq. 14: 4 samples
    assert abrupt_low["voting"]["delay_median"] <= 0  # masked at the first distorted sample


@pytest.mark.parametrize(
    "name",
    [
        # sensor 1's long mask in its gap zone ended during a coast, and the zone was not
        # recorded, so sensor 2's stall in the same gap 3 periods on came before the
        # window that makes it "the sensor entering a gap": 3 slips
        "stop-in-gap/high/gradual/seed32",
        # a common-mode EMI hit on the track's last warm-up sample was learnt by the
        # track: it then coasted 20° off
        "brake-to-stop/high/abrupt/seed29",
    ],
)
def test_voting_pinned_worst_cases_of_the_full_suite(name: str) -> None:
    """Former worst cases of ``evaluate --suite full`` at high noise: no slip, and the
    error without an alarm within 1.5x the healthy-sensor floor (2.06° at high noise)."""
    m = run_case(parse_case(name), ("voting",))["voting"]
    assert m["count_slips"] == 0
    assert m["max_unflagged_error_deg"] < 1.5 * m["healthy_floor_deg"]


@pytest.mark.parametrize(
    "name",
    [
        # sensor 1's gradual stall stayed under tol_min (+1.4°) and passed through zero
        # before it grew: with "close agreement" at tol_min its zone was recorded from 36°
        # too late, the window that makes sensor 2 "the sensor entering the gap" opened after
        # sensor 2's stall began, and the output followed that stall (1.96° at a 0.43° floor)
        "stop-in-gap/low/gradual/seed11",
        # reverse: with the zone onset recorded closely, a window opening 20° before it
        # opened while sensor 2 was still stalling in its zone and handed the output to it
        # (2.22° at a 0.98° floor)
        "reverse/high/gradual/seed1",
        # the holdout's: sensor 1's stall was masked, re-admitted for 9 samples as it
        # passed through zero, and masked again 25° on; its zone was recorded from the
        # second mask, 37° late, and the output followed sensor 2's stall (4.65° at a
        # 1.08° floor)
        "constant/high/mixed/seed128",
    ],
)
def test_voting_output_stays_off_the_stalling_trailing_sensor(name: str) -> None:
    """The trailing sensor meeting the gap the leading one recorded: the output stays on
    the healthy one, at this run's healthy-sensor floor."""
    m = run_case(parse_case(name), ("voting",))["voting"]
    assert m["count_slips"] == 0
    assert m["max_unflagged_error_deg"] <= 1.02 * m["healthy_floor_deg"] + OFFSET_ERROR_DEG


@pytest.mark.parametrize(
    "name",
    [
        # a common-mode EMI hit of 1.2° then 0.6° on both sensors passed (under tol_min,
        # the least jump the hold tested), and the return from it was held: 2.41° at a
        # 1.16° floor
        "brake-to-stop/nominal/abrupt/seed13",
        # a hold over an EMI hit on the output sensor chained to a spike hold: the local
        # prediction, its speed lagging an acceleration, drifted 1.8° in 4 samples
        "accelerate/high/abrupt/seed0",
        # fresh seeds (200-239): a common-mode hit at a hand-over (4.2° and 2.1°, under
        # tol_max) was not held - the jump of the output at a hand-over was taken for the
        # sensors' disagreement (3.33° at a 1.75° floor, 2.81° at 1.84°)
        "accelerate/high/mixed/seed200",
        "brake-to-stop/high/mixed/seed233",
        # fresh seeds (300-339): a common-mode hit right after a hold over an EMI hit on
        # the output sensor was not held - a spike hold is not chained to an EMI hold,
        # unless (now) the jump is larger than tol (3.42° and 1.90° above the floor)
        "constant/high/mixed/seed338",
        "brake-to-stop/nominal/mixed/seed301",
    ],
)
def test_voting_emi_holds_stay_at_the_floor(name: str) -> None:
    """Former worst cases of the full suites' EMI holds: at this run's floor."""
    m = run_case(parse_case(name), ("voting",))["voting"]
    assert m["count_slips"] == 0
    assert m["max_unflagged_error_deg"] <= 1.02 * m["healthy_floor_deg"] + OFFSET_ERROR_DEG


def test_voting_no_alarm_with_one_healthy_sensor_after_a_common_mode_hit() -> None:
    """``stop-and-go/high/mixed/seed29``: sensor 2 stalls in its zone (2-4° under the
    gate), sensor 1 healthy, then a common-mode EMI hit makes the output coast. The track
    was fed the mean of the two agreeing sensors before sensor 2 was masked, so it carried
    part of the stall and lagged sensor 1 by about tol: sensor 1 could not end the coast
    and 51 samples were alarmed with a healthy sensor. The track follows the output
    sensor: no alarm after the start (sample 23 is one: the recording began 8° before a
    wrap and both phases crossed it before their counts, see
    ``test_start_before_a_wrap_with_both_counts_lagging_it_is_a_short_alarm``)."""
    m = run_case(parse_case("stop-and-go/high/mixed/seed29"), ("voting",), KNOWN_OFFSET)["voting"]
    assert m["count_slips"] == 0
    assert m["alarm_samples"] <= 1
    assert m["max_unflagged_error_deg"] <= 1.02 * m["healthy_floor_deg"] + OFFSET_ERROR_DEG


def test_voting_start_at_the_phase_edge_with_both_counts_lagging_gives_no_long_alarm() -> None:
    """``accelerate/nominal/mixed/seed407`` (fresh seeds 400-439) starts at the phase edge:
    sensor 2's first sample wrapped before its count, sensor 1's count lags the wrap one
    sample later. Sensor 2's converter kept the first sample as its reference and read a
    period low until its phase left the edge window, and the switcher alarmed for 97
    samples (93 of them false) although both sensors read right from sample 2."""
    case = parse_case("accelerate/nominal/mixed/seed407")
    m = run_case(case, ("voting",), KNOWN_OFFSET)["voting"]
    assert m["count_slips"] == 0
    assert m["alarm_samples"] <= 2
    assert m["false_alarm_samples"] == 0
    assert m["max_unflagged_error_deg"] <= 1.02 * m["healthy_floor_deg"] + OFFSET_ERROR_DEG
