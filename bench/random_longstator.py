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

Besides the contract's scores, each case reports the switching delay (the first
``masked`` event of a sensor against the first sample of its gap zone where its own phase
is more than 5° off, in samples) and, for the randomised suites, each sensor's count edge
and register lag as the voting learnt them online against the simulator's truth
(``--calibrate``: also as ``calibrate`` estimates them from the whole recording). The
truth of an edge is where the simulated counter steps off the reported phase wrap in the
direction of travel: the drawn ``count_edge_deg`` plus the comparator's offset and
hysteresis.

``--edge-prior DEG`` runs the voting with ``[switching.voting] count_edge_misalignment_deg = DEG``.

Usage: ``python bench/random_longstator.py [--suite random|holdout|fast|standard]
[--calibrate] [--edge-prior DEG] [--json F]``
"""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from maglev_spd.config import VehicleConfig
from maglev_spd.errors import RecordingError
from maglev_spd.evaluation.longstator_contract import (
    evaluate_switching_contract,
    first_second_median,
)
from maglev_spd.evaluation.suite_longstator import Case, simulate_case, suite_cases
from maglev_spd.longstator.calibration import calibrate_longstator
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.recording import Recording
from maglev_spd.simulation.longstator import (
    NOISE_LEVELS,
    SCENARIOS,
    PairImperfections,
    SensorModel,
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
    recording_sensor: SensorModel


def draw_pair(seed: int, fast: bool) -> RandomPair:
    """The case of ``seed``: scenario (``constant`` when ``fast``), noise level, the pair's
    imperfections and, when ``fast``, a constant speed of 60-360 km/h for 1 s."""
    rng = np.random.default_rng(seed)
    scenario = "constant" if fast else str(rng.choice(SCENARIOS))
    noise = str(rng.choice(NOISE_LEVELS))
    imp = PairImperfections.random(rng)
    speed = float(rng.uniform(60.0, 360.0)) if fast else None
    v = VehicleConfig()
    # the sensor simulate_longstator draws from ``seed`` (its first spawned stream)
    sensor = SensorModel.random(
        np.random.default_rng(seed).spawn(7)[0], v.longstator.tooth_slot_period_mm
    )
    rec = simulate_longstator(
        scenario,
        seed=seed,
        sensor=sensor,
        noise=noise,
        speed_kmh=speed,
        imperfections=imp,
        vehicle=v,
        duration_s=1.0 if fast else None,
    )
    return RandomPair(scenario, noise, speed, imp, v, rec, sensor)


def switching_delays(run_events: dict[str, np.ndarray], cols: dict[str, np.ndarray]) -> list[int]:
    """Per gap zone of either sensor whose own phase goes more than 5° off: the first
    ``masked`` event of that sensor within 20 samples of the zone, less the zone's first
    such sample [samples] (the contract's truth only)."""
    t = np.asarray(cols["t"], np.float64)
    ideal = 60.0 * np.asarray(cols["truth_position_m"]) / 0.086
    kind = np.asarray(run_events["kind"]).astype(str)
    index = np.asarray(run_events["index"], np.int64)
    sensor = np.asarray(run_events["sensor"], np.int64)
    delays = []
    for i in (1, 2):
        valid = np.asarray(cols[f"truth_s{i}_valid"], bool)
        e = np.asarray(cols[f"s{i}_phase"], np.float64) - ideal
        e -= 60.0 * np.round(e / 60.0)
        e -= first_second_median(e, t, valid)
        off = np.abs(e - 60.0 * np.round(e / 60.0)) > 5.0
        masks = index[(kind == "masked") & (sensor == i)]
        edges = np.flatnonzero(np.diff(np.r_[0, (~valid).astype(np.int8), 0]))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            bad = np.flatnonzero(off[a:b])
            if len(bad) == 0:
                continue
            hit = masks[(masks >= a - 20) & (masks < b + 20)]
            if len(hit):
                delays.append(int(hit.min()) - int(a) - int(bad[0]))
    return delays


def edge_truth(case: RandomPair, sensor: int) -> tuple[float, float]:
    """Sensor ``sensor`` (0-based)'s true count edge past its reported phase wrap in the
    direction of travel [deg], and its register lag [samples]."""
    model = case.recording_sensor
    imp = case.imperfections
    edges = getattr(imp, "count_edge_deg", None)
    edge = edges[sensor] if edges else imp.phase_zero_deg[sensor]
    h, o = model.hysteresis[sensor], model.edge_offset[sensor]
    if case.scenario == "reverse":
        edge = -(edge + np.degrees(np.arcsin(o - h)) / 6.0)
    else:
        edge = edge + np.degrees(np.arcsin(o + h)) / 6.0
    return float(edge), float(imp.register_lag_samples[sensor])


def edge_rows(case: RandomPair, edges: tuple[object, object], prefix: str) -> dict[str, object]:
    """The learnt edges and lags against the truth, per sensor."""
    row: dict[str, object] = {}
    for i, e in enumerate(edges):
        true_edge, true_lag = edge_truth(case, i)
        row[f"s{i + 1}_edge_true_deg"] = true_edge
        row[f"s{i + 1}_lag_true"] = true_lag
        if e is None:
            row[f"{prefix}s{i + 1}_edge_err_deg"] = None
            row[f"{prefix}s{i + 1}_lag_err"] = None
            row[f"{prefix}s{i + 1}_separable"] = None
            continue
        row[f"{prefix}s{i + 1}_edge_err_deg"] = float(e.edge_offset_deg - true_edge)
        row[f"{prefix}s{i + 1}_edge_std_deg"] = float(e.edge_offset_std_deg)
        row[f"{prefix}s{i + 1}_separable"] = bool(getattr(e, "lag_separable", True))
        row[f"{prefix}s{i + 1}_lag_err"] = float(e.register_lag_samples - true_lag)
        row[f"{prefix}s{i + 1}_lag_std"] = float(e.register_lag_std_samples)
    return row


#: ``--edge-prior DEG``: the voting's count-edge prior (None: the configured default)
EDGE_PRIOR: list[float | None] = [None]


def _switching(v: VehicleConfig) -> object:
    if EDGE_PRIOR[0] is None:
        return v.switching
    voting = v.switching.voting.model_copy(update={"count_edge_misalignment_deg": EDGE_PRIOR[0]})
    return v.switching.model_copy(update={"voting": voting})


def run_one(seed: int, fast: bool, calibrate: bool = False) -> dict[str, object]:
    case = draw_pair(seed, fast)
    v, imp, cols = case.vehicle, case.imperfections, case.recording.columns
    sw = switcher_from_config(v.longstator, _switching(v), "voting")  # type: ignore[arg-type]
    run = run_switching(cols, sw)
    m = evaluate_switching_contract(run.output, cols).as_dict()
    m["delays_samples"] = switching_delays(run.events, cols)
    m.update(edge_rows(case, sw.count_edges, "online_"))  # type: ignore[attr-defined]
    if calibrate:
        try:
            edges = calibrate_longstator(cols, v.longstator).edges
        except RecordingError:  # too short or too still to calibrate from: refused
            edges = (None, None)
        m.update(edge_rows(case, edges, "calibrate_"))
        m["calibrate_refused"] = edges == (None, None)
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
    sw = switcher_from_config(v.longstator, _switching(v), "voting")  # type: ignore[arg-type]
    run = run_switching(cols, sw)
    m = evaluate_switching_contract(run.output, cols).as_dict()
    m["delays_samples"] = switching_delays(run.events, cols)
    est = float(sw.pair_offset_estimate_deg)  # type: ignore[attr-defined]
    m.update(case=case.name, speed_kmh=None, pair_offset_true_deg=0.0)
    m.update(pair_offset_estimate_deg=est, pair_offset_error_deg=est)
    return m


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", default="random", choices=sorted(SUITES))
    ap.add_argument("--json", default=None)
    ap.add_argument("--calibrate", action="store_true", help="also score calibrate's fit")
    ap.add_argument("--edge-prior", type=float, default=None, help="count-edge prior [deg]")
    args = ap.parse_args()
    EDGE_PRIOR[0] = args.edge_prior
    if args.suite == "standard":
        rows = [run_standard_case(c) for c in suite_cases("standard")]
    else:
        fast = args.suite == "fast"
        rows = [run_one(seed, fast, args.calibrate) for seed in SUITES[args.suite]]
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
    delays = np.array([d for m in rows for d in m["delays_samples"]], float)  # type: ignore[attr-defined]
    if len(delays):
        total.update(
            delay_zones=len(delays),
            delay_median_samples=float(np.median(delays)),
            delay_p99_samples=float(np.quantile(delays, 0.99)),
            delay_max_samples=float(delays.max()),
        )
    for prefix in ("online_", "calibrate_"):
        for what in ("edge_err_deg", "lag_err"):
            vals = [
                m[f"{prefix}s{i}_{what}"]
                for m in rows
                for i in (1, 2)
                if m.get(f"{prefix}s{i}_separable") and m.get(f"{prefix}s{i}_{what}") is not None
            ]
            vals = np.abs(np.array(vals, float))
            vals = vals[np.isfinite(vals)]
            if len(vals):
                total[f"{prefix}{what}_abs_p50"] = float(np.quantile(vals, 0.5))
                total[f"{prefix}{what}_abs_p95"] = float(np.quantile(vals, 0.95))
                total[f"{prefix}{what}_abs_max"] = float(vals.max())
        sep = [m.get(f"{prefix}s{i}_separable") for m in rows for i in (1, 2)]
        if any(x is not None for x in sep):
            total[f"{prefix}sensors_separable"] = int(sum(bool(x) for x in sep))
            total[f"{prefix}sensors_not_separable"] = int(sum(x is False for x in sep))
            total[f"{prefix}sensors_not_learnt"] = int(sum(x is None for x in sep))
    print(json.dumps(total, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps({"total": total, "runs": rows}, indent=1))


if __name__ == "__main__":
    main()
