"""Processing cost of paper B's chain per sample per probe, and the real-time factor.

Run: PYTHONPATH=src python bench/bench_shortstator.py
"""

from __future__ import annotations

import json
import time

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.shortstator.simulate import ShortStatorScenario, simulate_shortstator


def main() -> None:
    v, ln = VehicleConfig(), LineConfig()
    sim = simulate_shortstator(
        v, ln, ShortStatorScenario(speed_kmh=60, distance_m=100.0, points=[1, 2, 3, 4])
    )
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    analyze_gaps(c["t"][:2000], {1: [g[:2000] for g in chans[1]]}, v, ln)  # warm up (JIT)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        analyze_gaps(c["t"], chans, v, ln, initial_position_m=60.0)
        best = min(best, time.perf_counter() - t0)
    n = len(c["t"])
    values = n * 4 * len(chans)
    ns = best / values * 1e9
    duration = float(c["t"][-1] - c["t"][0])
    n_points = len(v.levitation_points)
    # whole default train: the cost scales with points × probes × samples
    rt = duration / (best * n_points / len(chans))
    out = {
        "ns_per_sample_per_probe": ns,
        "samples": n,
        "points_run": len(chans),
        "sample_rate_hz": v.gap_sensor.sample_rate_hz,
        "train_points": n_points,
        "real_time_factor_default_train": rt,
        "seconds": best,
    }
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
