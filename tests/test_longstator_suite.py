"""Seeded scenario suites on the coil-level simulator: the pinned outcomes of the switchers.

Paper A's detectors see abrupt changes: on the suite of abrupt (end-face, paper A Fig. 6)
distortions at low noise they switch without a single count slip or false switch. On
gradual stalls they cannot (docs/longstator.md shows the measured table); the voting
switcher must then still keep every count.
"""

import pytest

from maglev_spd.evaluation.suite_longstator import Case, aggregate, run_case

SCENARIOS = ("constant", "accelerate", "brake-to-stop", "stop-in-gap", "reverse", "stop-and-go")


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
