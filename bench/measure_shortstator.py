"""Accuracy figures for docs/shortstator.md (seeded; prints JSON lines).

Run: PYTHONPATH=src python bench/measure_shortstator.py
"""

from __future__ import annotations

import itertools
import json

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation.shortstator import evaluate_gaps
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.shortstator import ProbeFault, ShortStatorScenario, simulate_shortstator

V, L = VehicleConfig(), LineConfig()


def run(**kw: object) -> tuple[dict, dict]:
    sim = simulate_shortstator(V, L, ShortStatorScenario(**kw))  # type: ignore[arg-type]
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    ev = analyze_gaps(
        c["t"],
        chans,
        V,
        L,
        initial_position_m=float(c["truth_position_m"][0]),
        speed="pair",
        position="panel",
    )  # paper B baseline
    return ev, evaluate_gaps(ev, c, sim.joints, V)


def main() -> None:
    for kmh in (5, 30, 60, 100):
        _, m = run(
            speed_kmh=kmh, distance_m=100.0 if kmh == 5 else 400.0, points=[1, 2, 11, 30], seed=kmh
        )
        print(
            json.dumps(
                {
                    "speed_kmh": kmh,
                    "recall": m["recall"],
                    "precision": m["precision"],
                    "events": m["events"],
                    "speed_err_kmh": m["speed_err_kmh"],
                    "speed_err_pct": m["speed_err_pct"],
                    "width_err_mm": m["width_err_mm"],
                    "step_err_mm": m["step_err_mm"],
                }
            )
        )
    for motion in ("constant", "stop-and-go"):
        _, m = run(
            motion=motion,
            speed_kmh=100.0 if motion == "constant" else 60.0,
            distance_m=5000.0,
            line_length_m=5300.0,
            points=[1, 2],
            seed=5,
        )
        print(
            json.dumps(
                {
                    "position_5km": motion,
                    "recall": m["recall"],
                    "precision": m["precision"],
                    "position_err_m": m["position_err_m"],
                    "speed_err_kmh": m["speed_err_kmh"],
                }
            )
        )
    patterns = [(p,) for p in range(1, 5)] + list(itertools.combinations(range(1, 5), 2))
    for kind in ("dead", "stuck", "noisy", "dropout"):
        for pat in patterns:
            faults = tuple(ProbeFault(1, p, kind, 0.0) for p in pat)  # type: ignore[arg-type]
            ev, m = run(speed_kmh=60.0, distance_m=100.0, points=[1], faults=faults, seed=11)
            print(
                json.dumps(
                    {
                        "fault": kind,
                        "probes": pat,
                        "pairs": sorted(set(ev["probes"])),
                        "events": m["events"],
                        "recall": m["recall"],
                        "alarms": m["status_fault"],
                        "speed_err_kmh_max": m["speed_err_kmh"]["max"],
                    }
                )
            )


if __name__ == "__main__":
    main()
