"""Processing cost of the short-stator chain per sample per probe: paper B's baseline stages
and the improved ones, in the same run, and the real-time factor for the default train.

Run: PYTHONPATH=src python bench/bench_shortstator.py [--json FILE]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.shortstator.fusion import TrainFusion
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.shortstator.simulate import ShortStatorScenario, simulate_shortstator

VARIANTS = {"baseline pair+panel": ("pair", "panel", False),
            "lsq+snap": ("lsq", "snap", False),
            "baseline pair+panel, map": ("pair", "panel", True),
            "lsq+map": ("lsq", "map", True)}


def _best(fn: Callable[[], object], repeat: int = 3) -> float:
    best = np.inf
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    v, ln = VehicleConfig(), LineConfig()
    sim = simulate_shortstator(v, ln, ShortStatorScenario(speed_kmh=60, distance_m=100.0,
                                                          points=[1, 2, 3, 4]))
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    n = len(c["t"])
    values = n * 4 * len(chans)
    duration = float(c["t"][-1] - c["t"][0])
    n_points = len(v.levitation_points)
    out: dict[str, object] = {"samples": n, "points_run": len(chans),
                              "sample_rate_hz": v.gap_sensor.sample_rate_hz,
                              "train_points": n_points}
    analyze_gaps(c["t"][:2000], {1: [g[:2000] for g in chans[1]]}, v, ln)  # warm up (JIT)
    stages: dict[str, dict[str, float]] = {}
    ev = None
    for name, (sp, pos, with_map) in VARIANTS.items():
        def run(sp: str = sp, pos: str = pos, with_map: bool = with_map) -> object:
            return analyze_gaps(c["t"], chans, v, ln, initial_position_m=60.0, speed=sp,
                                position=pos, joint_map=sim.joints if with_map else None)
        sec = _best(run)
        stages[name] = {"ns_per_sample_per_probe": sec / values * 1e9,
                        "real_time_factor_default_train":
                            duration / (sec * n_points / len(chans))}
        if name == "lsq+map":
            ev = run()
    assert ev is not None
    fus = TrainFusion()
    fus.process(c["t"][:10], ev["t"][:3], ev["t_emit"][:3], ev["point"][:3],
                ev["position_m"][:3], ev["speed_mps"][:3])  # warm up (JIT)

    def fuse() -> object:
        return TrainFusion().process(c["t"], ev["t"], ev["t_emit"], ev["point"],
                                     ev["position_m"], ev["speed_mps"])

    sec = _best(fuse)
    stages["fusion (TrainFusion, 200 Hz)"] = {
        "ns_per_sample_per_probe": sec / values * 1e9, "ns_per_event": sec / len(ev["t"]) * 1e9,
        "events": len(ev["t"])}
    out["stages"] = stages
    # the baseline's headline numbers under their earlier names
    base = stages["baseline pair+panel"]
    out["ns_per_sample_per_probe"] = base["ns_per_sample_per_probe"]
    out["real_time_factor_default_train"] = base["real_time_factor_default_train"]
    print(json.dumps(out, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
