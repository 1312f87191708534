"""Seeded Monte-Carlo suites for the long-stator switchers: every scenario × noise level ×
seed, every switching algorithm on the same recordings, scored with :func:`evaluate_switching`."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np

from maglev_spd.config import VehicleConfig
from maglev_spd.errors import ConfigError
from maglev_spd.evaluation.longstator import evaluate_switching
from maglev_spd.evaluation.workers import worker_ignores_interrupts
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import ALGORITHMS, switcher_from_config
from maglev_spd.recording import Recording

__all__ = [
    "SPEED_BANDS_KMH",
    "SUITES",
    "Case",
    "aggregate",
    "by_group",
    "parse_case",
    "run_case",
    "run_suite",
    "simulate_case",
    "suite_cases",
]

#: speed bands of the report [km/h]
SPEED_BANDS_KMH = ((0.0, 5.0), (5.0, 10.0), (10.0, 15.0), (15.0, 21.0))

#: name -> seeds of every (scenario, noise level); ``holdout``'s seeds are in no other
#: suite and were not looked at while the algorithms were tuned: a check that they
#: generalise, not a development set
SUITES = {
    "quick": range(1),
    "standard": range(6),
    "full": range(40),
    "holdout": range(100, 140),
}


@dataclass(frozen=True)
class Case:
    """One seeded recording of a suite."""

    scenario: str
    noise: str
    seed: int
    distortion: str = "mixed"

    @property
    def name(self) -> str:
        return f"{self.scenario}/{self.noise}/{self.distortion}/seed{self.seed}"


def suite_cases(name: str, distortion: str = "mixed", seeds: range | None = None) -> list[Case]:
    """The cases of a named suite: every scenario × noise level × seed, one distortion mode;
    ``seeds`` replaces the suite's own seeds (e.g. fresh ones, to check that a change
    generalises)."""
    from maglev_spd.simulation.longstator import DISTORTIONS, NOISE_LEVELS, SCENARIOS

    if name not in SUITES:
        raise ConfigError(f"suite {name!r} unknown; choose one of {', '.join(SUITES)}")
    if distortion not in DISTORTIONS:
        raise ConfigError(
            f"distortion {distortion!r} unknown; choose one of {', '.join(DISTORTIONS)}"
        )
    return [
        Case(s, z, seed, distortion)
        for s in SCENARIOS
        for z in NOISE_LEVELS
        for seed in (SUITES[name] if seeds is None else seeds)
    ]


def parse_case(name: str) -> Case:
    """The case of a name as reports list it: ``scenario/noise/distortion/seedN``."""
    parts = name.split("/")
    if len(parts) != 4 or not parts[3].startswith("seed") or not parts[3][4:].isdigit():
        raise ConfigError(
            f"case {name!r}: expected scenario/noise/distortion/seedN, "
            "e.g. constant/high/mixed/seed3"
        )
    return Case(parts[0], parts[1], int(parts[3][4:]), parts[2])


def simulate_case(case: Case, vehicle: VehicleConfig | None = None) -> Recording:
    """The recording of one case (the same one the suite scored)."""
    from maglev_spd.simulation.longstator import simulate_longstator

    return simulate_longstator(
        case.scenario,
        seed=case.seed,
        noise=case.noise,
        vehicle=vehicle or VehicleConfig(),
        distortion=case.distortion,
    )


def run_case(
    case: Case,
    detectors: Iterable[str] = ALGORITHMS,
    vehicle: VehicleConfig | None = None,
) -> dict[str, dict]:
    """Simulate one case and score every algorithm on it (plus its crossing speed)."""
    vehicle = vehicle or VehicleConfig()
    rec = simulate_case(case, vehicle)
    in_zone = ~(rec.columns["truth_s1_valid"] & rec.columns["truth_s2_valid"])
    speeds = np.abs(rec.columns["truth_speed_mps"][in_zone]) * 3.6
    crossing_kmh = float(np.mean(speeds)) if len(speeds) else 0.0
    out = {}
    for det in detectors:
        sw = switcher_from_config(vehicle.longstator, vehicle.switching, det)
        run = run_switching(rec.columns, sw)
        m = evaluate_switching(
            run.output,
            run.events,
            rec.columns,
            spacing_periods=vehicle.longstator.sensor_spacing_periods,
            count_modulus=vehicle.longstator.count_modulus,
            statistics=run.statistics,
        )
        out[det] = {**m.as_dict(), "crossing_speed_kmh": crossing_kmh}
    return out


def run_suite(
    cases: list[Case],
    *,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    vehicle: VehicleConfig | None = None,
) -> list[tuple[Case, dict[str, dict]]]:
    """Run all cases (in parallel on the machine's cores); results in case order."""
    workers = workers or min(len(cases), os.cpu_count() or 1)
    if workers <= 1:
        results = []
        for i, c in enumerate(cases):
            results.append((c, run_case(c, vehicle=vehicle)))
            if progress:
                progress(i + 1)
        return results
    pool = ProcessPoolExecutor(max_workers=workers, initializer=worker_ignores_interrupts)
    try:
        futures = [pool.submit(run_case, c, ALGORITHMS, vehicle) for c in cases]
        results = []
        for i, (c, f) in enumerate(zip(cases, futures, strict=True)):
            results.append((c, f.result()))
            if progress:
                progress(i + 1)
    except BaseException:
        # Ctrl-C (or an error): drop the queued cases instead of running them all first
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return results


_FLOOR_ROUNDING_DEG = 1e-6


def aggregate(results: list[tuple[Case, dict[str, dict]]]) -> dict[str, dict[str, object]]:
    """Per detector: totals, delay quantiles, worst phase errors and peak-to-noise ratios."""
    table: dict[str, dict[str, object]] = {}
    for det in results[0][1]:
        ms = [r[det] for _, r in results]
        delays = np.array([d for m in ms for d in m["delays_samples"]], float)
        peaks = np.array([p for m in ms for p in m["peak_statistic"]], float)
        noise_p999 = np.array([m["noise_statistic_p999"] for m in ms], float)
        noise_max = np.array([m["noise_statistic_max"] for m in ms], float)
        worst = max(results, key=lambda cr: float(cr[1][det]["max_phase_error_excl_deg"]))
        table[det] = {
            "runs": len(ms),
            "gap_crossings": int(sum(m["zones"] for m in ms)),
            "distorted_crossings": int(sum(m["distorted_zones"] for m in ms)),
            "count_slips": int(sum(m["count_slips"] for m in ms)),
            "false_switches": int(sum(m["false_switches"] for m in ms)),
            "false_switches_reading_right": int(sum(m["false_switches_reading_right"] for m in ms)),
            "false_detections": int(sum(m["false_detections"] for m in ms)),
            "missed_switches": int(sum(m["missed_switches"] for m in ms)),
            "delay_median": float(np.median(delays)) if len(delays) else float("nan"),
            "delay_p99": float(np.quantile(delays, 0.99)) if len(delays) else float("nan"),
            "delays_samples": delays.astype(int).tolist(),
            "max_phase_error_deg": float(max(m["max_phase_error_deg"] for m in ms)),
            "max_phase_error_excl_deg": float(max(m["max_phase_error_excl_deg"] for m in ms)),
            "max_unflagged_error_deg": float(max(m["max_unflagged_error_deg"] for m in ms)),
            "healthy_floor_deg": float(max(m["healthy_floor_deg"] for m in ms)),
            # runs whose unflagged output error exceeds that run's healthy-sensor floor
            "max_excess_over_floor_deg": float(
                max(m["max_unflagged_error_deg"] - m["healthy_floor_deg"] for m in ms)
            ),
            # (by more than _FLOOR_ROUNDING_DEG: an output that is the sensor itself at the
            # floor's sample differs from it by float rounding, ~1e-12°)
            "runs_above_floor": int(
                sum(
                    m["max_unflagged_error_deg"] > m["healthy_floor_deg"] + _FLOOR_ROUNDING_DEG
                    for m in ms
                )
            ),
            "alarm_samples": int(sum(m["alarm_samples"] for m in ms)),
            "false_alarm_samples": int(sum(m["false_alarm_samples"] for m in ms)),
            "false_alarm_samples_at_start": int(
                sum(m.get("false_alarm_samples_at_start", 0) for m in ms)
            ),
            "peak_median": float(np.median(peaks)) if len(peaks) else float("nan"),
            "noise_p999_median": float(np.median(noise_p999)),
            "noise_max": float(np.max(noise_max)),
            "pnr_median_over_p999": float(np.median(peaks) / max(np.median(noise_p999), 1e-12))
            if len(peaks)
            else float("nan"),
            "peak_min": float(np.min(peaks)) if len(peaks) else float("nan"),
            "worst_case": worst[0].name,
        }
    return table


def by_group(
    results: list[tuple[Case, dict[str, dict]]], key: str
) -> dict[str, dict[str, dict[str, object]]]:
    """:func:`aggregate` per scenario (``key="scenario"``), noise level (``"noise"``) or
    crossing-speed band (``"speed"``)."""
    groups: dict[str, list[tuple[Case, dict[str, dict]]]] = {}
    for case, res in results:
        if key == "speed":
            v = next(iter(res.values()))["crossing_speed_kmh"]
            label = next(
                f"{lo:.0f}-{hi:.0f} km/h"
                for lo, hi in SPEED_BANDS_KMH
                if lo <= v < hi or hi == SPEED_BANDS_KMH[-1][1]
            )
        else:
            label = str(getattr(case, key))
        groups.setdefault(label, []).append((case, res))
    return {label: aggregate(rs) for label, rs in sorted(groups.items())}
