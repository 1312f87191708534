"""The switcher at speed on simulated pairs (longstator/voting.py, PhaseConverter's motion
rule), scored from the contract's truth."""

import pytest

from maglev_spd.config import VehicleConfig
from maglev_spd.evaluation.longstator_contract import evaluate_switching_contract
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.simulation.longstator import PairImperfections, simulate_longstator


@pytest.mark.parametrize("speed_kmh", [108.0, 197.0, 280.0])
def test_a_lone_sensor_crossing_its_gap_soon_after_the_start_is_not_followed(
    speed_kmh: float,
) -> None:
    """A run that starts in motion just before a gap: sensor 1 is masked in its zone 30
    samples after the vote starts, and sensor 2, lone, crosses its own gap (with a 2-sample
    register lag) before the track has learnt the speed. Judged against the warm local
    predictor, its excursion is coasted over, not followed: no count slip, nothing silently
    off (at 197 km/h the output followed it and slipped twice)."""
    imp = PairImperfections(
        pair_offset_mm=-2.31,
        phase_zero_deg=(-0.96, 2.81),
        register_lag_samples=(0, 2),
        start_time_s=4307.343,
    )
    v = VehicleConfig()
    rec = simulate_longstator(
        "constant", seed=2019, noise="low", speed_kmh=speed_kmh, imperfections=imp,
        vehicle=v, duration_s=1.0,
    )  # fmt: skip
    run = run_switching(rec.columns, switcher_from_config(v.longstator, v.switching))
    m = evaluate_switching_contract(run.output, rec.columns)
    assert m.count_slips == 0
    assert m.silent_samples == 0


@pytest.mark.parametrize("seed", [5, 7, 14, 17])
def test_at_360_kmh_gaps_next_to_the_start_and_double_coasts_slip_nothing(seed: int) -> None:
    """A perfect pair (no imperfections) at 360 km/h, 0.58 periods per sample:

    - seeds 5 and 7 start within 15 samples of a gap where both sensors lose a count: the
      lone sensor crossing its own gap is judged against the track's warm-up prediction
      (its first stalled sample held on it), and is an alarm while nothing can check it;
    - seeds 14 and 17 coast over both sensors' zones, and the two come back a whole number
      of periods off the prediction by the sensors' phase ripple (±1° at this speed, not
      in their disagreement): their counts are corrected, not taken as they are (a 180°
      jump before, 3 and 2 count slips)."""
    v = VehicleConfig()
    rec = simulate_longstator(
        "constant", seed=seed, noise="low", speed_kmh=360.0, vehicle=v, duration_s=1.0
    )
    run = run_switching(rec.columns, switcher_from_config(v.longstator, v.switching))
    m = evaluate_switching_contract(run.output, rec.columns)
    assert m.count_slips == 0
    assert m.silent_samples == 0


@pytest.mark.parametrize(
    ("seed", "speed_kmh", "imp"),
    [
        (14, 360.0, None),
        (
            2014,
            259.16,
            PairImperfections(
                pair_offset_mm=8.57,
                phase_zero_deg=(-1.41, 0.16),
                register_lag_samples=(3, 2),
                start_time_s=9916.569,
            ),
        ),
    ],
)
def test_a_coast_over_both_zones_at_speed_is_not_an_alarm(
    seed: int, speed_kmh: float, imp: PairImperfections | None
) -> None:
    """At speed the two sensors' zones pass within a few samples, both counts lost: each
    sensor is back whole periods off the prediction within the samples an EMI mask may
    last, and agrees with it over a period of travel in 3 samples. It is re-synchronised
    then, not after ``readmit_samples`` (8 samples: several periods at this speed), so the
    coast ends within ``max_coast_samples`` (3 and 5 alarm samples before)."""
    v = VehicleConfig()
    rec = simulate_longstator(
        "constant", seed=seed, noise="nominal", speed_kmh=speed_kmh, imperfections=imp,
        vehicle=v, duration_s=1.0,
    )  # fmt: skip
    run = run_switching(rec.columns, switcher_from_config(v.longstator, v.switching))
    m = evaluate_switching_contract(run.output, rec.columns)
    assert m.count_slips == 0
    assert m.silent_samples == 0
    assert m.alarm_share_after_start <= 1e-3
