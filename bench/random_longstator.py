"""Voting on randomised sensor pairs, scored from the contract's truth alone.

Each case draws, from its seed, a scenario, a noise level, a sensor model and the pair's
imperfections (:class:`~maglev_spd.simulation.longstator.PairImperfections`: mounting offset
±20 mm, phase zeros ±3°, register lags 0–3 samples, start time). Suites:

- ``random``: seeds 1000-1059, for development;
- ``holdout``: seeds 9000-9059, which no tuning uses: run it to check, never to tune;
- ``fast``: seeds 2000-2019 at constant speeds of 60-360 km/h (up to 0.58 periods per
  sample at 500 µs);
- ``standard``: the old ``evaluate --suite standard`` grid (every scenario × noise level ×
  seeds 0-5, mixed distortion, no pair imperfections), scored with the same contract.

Usage: ``python bench/random_longstator.py [--suite random|holdout|fast|standard] [--json F]``
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maglev_spd.config import VehicleConfig
from maglev_spd.evaluation.longstator_contract import evaluate_switching_contract
from maglev_spd.evaluation.suite_longstator import Case, simulate_case, suite_cases
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.recording import Recording
from maglev_spd.simulation.longstator import (
    NOISE_LEVELS,
    SCENARIOS,
    PairImperfections,
    simulate_longstator,
)

SUITES = {
    "random": range(1000, 1060),
    "holdout": range(9000, 9060),
    "fast": range(2000, 2020),
    "standard": range(6),
}


@dataclass(frozen=True)
class RandomPair:
    """One case of a suite: what its seed drew, and the recording."""

    scenario: str
    noise: str
    speed_kmh: float | None
    imperfections: PairImperfections
    vehicle: VehicleConfig
    recording: Recording


def draw_pair(seed: int, fast: bool) -> RandomPair:
    """The case of ``seed``: scenario (``constant`` when ``fast``), noise level, the pair's
    imperfections and, when ``fast``, a constant speed of 60-360 km/h for 1 s."""
    rng = np.random.default_rng(seed)
    scenario = "constant" if fast else str(rng.choice(SCENARIOS))
    noise = str(rng.choice(NOISE_LEVELS))
    imp = PairImperfections.random(rng)
    speed = float(rng.uniform(60.0, 360.0)) if fast else None
    v = VehicleConfig()
    rec = simulate_longstator(
        scenario,
        seed=seed,
        noise=noise,
        speed_kmh=speed,
        imperfections=imp,
        vehicle=v,
        duration_s=1.0 if fast else None,
    )
    return RandomPair(scenario, noise, speed, imp, v, rec)


def run_one(seed: int, fast: bool) -> dict[str, object]:
    case = draw_pair(seed, fast)
    v, imp, cols = case.vehicle, case.imperfections, case.recording.columns
    sw = switcher_from_config(v.longstator, v.switching, "voting")
    run = run_switching(cols, sw)
    m = evaluate_switching_contract(run.output, cols).as_dict()
    true_deg = imp.pair_offset_mm * 60.0 / v.longstator.tooth_slot_period_mm
    true_deg += imp.phase_zero_deg[0] - imp.phase_zero_deg[1]
    est = sw.pair_offset_estimate_deg  # type: ignore[attr-defined]
    m.update(
        case=f"{case.scenario}/{case.noise}/seed{seed}",
        speed_kmh=case.speed_kmh,
        pair_offset_true_deg=true_deg,
        pair_offset_estimate_deg=est,
        pair_offset_error_deg=float(est - true_deg),
    )
    return m


def run_standard_case(case: Case) -> dict[str, object]:
    """One case of the old standard grid (pair exactly 3τ apart), scored by the contract."""
    v = VehicleConfig()
    cols = simulate_case(case, v).columns
    sw = switcher_from_config(v.longstator, v.switching, "voting")
    run = run_switching(cols, sw)
    m = evaluate_switching_contract(run.output, cols).as_dict()
    est = float(sw.pair_offset_estimate_deg)  # type: ignore[attr-defined]
    m.update(case=case.name, speed_kmh=None, pair_offset_true_deg=0.0)
    m.update(pair_offset_estimate_deg=est, pair_offset_error_deg=est)
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="random", choices=sorted(SUITES))
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    if args.suite == "standard":
        rows = [run_standard_case(c) for c in suite_cases("standard")]
    else:
        rows = [run_one(seed, args.suite == "fast") for seed in SUITES[args.suite]]
    for m in rows:
        print(
            f"{m['case']:32s} slips={m['count_slips']} silent={m['silent_samples']} "
            f"excess={m['max_unflagged_excess_deg']:.2f} "
            f"alarm_after={m['alarm_samples_after_start']} "
            f"({100 * m['alarm_share_after_start']:.3f} %) "
            f"offset err={m['pair_offset_error_deg']:+.3f}"
        )
    err = np.array([m["pair_offset_error_deg"] for m in rows])
    total = {
        "runs": len(rows),
        "count_slips": int(sum(m["count_slips"] for m in rows)),
        "silent_samples": int(sum(m["silent_samples"] for m in rows)),
        "runs_with_alarm_share_over_0.1%": int(
            sum(m["alarm_share_after_start"] > 1e-3 for m in rows)
        ),
        "alarm_samples_after_start": int(sum(m["alarm_samples_after_start"] for m in rows)),
        "samples": int(sum(m["samples"] for m in rows)),
        "offset_error_abs_p50_deg": float(np.quantile(np.abs(err), 0.5)),
        "offset_error_abs_p99_deg": float(np.quantile(np.abs(err), 0.99)),
        "offset_error_abs_max_deg": float(np.abs(err).max()),
    }
    print(json.dumps(total, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps({"total": total, "runs": rows}, indent=1))


if __name__ == "__main__":
    main()
