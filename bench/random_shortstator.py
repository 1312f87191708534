"""The short-stator chains on randomised sensors and lines, scored from the contract's truth.

Each case draws, from its seed, what a real gap sensor and line do not guarantee: the probe
layout (4 probes, 20-100 mm apart, uneven; the user's ``vehicle.toml`` has it), the probes'
lag, gain, offset, footprint family, bump law and saturation
(:class:`~maglev_spd.simulation.shortstator.SensorImperfections`, unknown to the algorithm),
the rail stagger (30-120 mm, both rails laid from the same drawings), a panel set other than
the default (3-5 lengths of 3-25 m, the user's ``line.toml`` has it) laid with ±4 mm
tolerance, a motion, a top speed of 10-100 km/h, a start from rest or in motion, and in a
third of the cases one faulty probe (dead, noisy or stuck, from a random onset). Suites:

- ``random``: seeds 3000-3023, for development;
- ``holdout``: seeds 8000-8023, which no tuning uses: run it to check, never to tune.

Every case runs ``gaps`` (lsq + map with the joint map, lsq + snap without) and ``fuse`` on
the lsq + map events, told the start position and, when the train stands at the first
sample, ``initial_speed_mps=0`` (else the speed is unknown). Printed: speed error p50/p99 by
band of true speed (healthy and one-faulty cases apart), position p99 with and without the
map (all events and unflagged), silent position errors, the fused track's p99, the
false-fault rate, joint recall and wrongly named joints.

Usage: ``python bench/random_shortstator.py [--suite random|holdout] [--json F] [--n N]``
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from maglev_spd.config import (
    GapSensorConfig,
    LevitationPoint,
    LineConfig,
    ShortStatorLineConfig,
    VehicleConfig,
)
from maglev_spd.evaluation.contract_shortstator import (
    SPEED_BANDS_KMH,
    evaluate_joint_events_contract,
    evaluate_track_contract,
)
from maglev_spd.shortstator.fusion import TRACK_COLUMNS, TrainFusion, event_inputs
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.shortstator.status import position_flagged
from maglev_spd.simulation.shortstator import (
    ProbeFault,
    SensorImperfections,
    ShortStatorScenario,
    simulate_shortstator,
)

SUITES = {"random": range(3000, 3024), "holdout": range(8000, 8024)}
MOTIONS = ("constant", "accelerate", "brake", "stop-and-go", "legs")


def draw_case(seed: int) -> tuple[VehicleConfig, LineConfig, ShortStatorScenario, list]:
    """Vehicle, line, scenario and truly faulty probes ``(point, probe, onset_s)``."""
    rng = np.random.default_rng(seed)
    gaps_mm = rng.uniform(20.0, 100.0, 3)
    offsets = [0.0, *np.round(np.cumsum(gaps_mm), 1).tolist()]
    n_pairs = int(rng.integers(1, 3))  # 2 or 4 points, left and right
    points = []
    for k in range(n_pairs):
        off = round(1.75 + 6.0 * k, 2)
        points += [LevitationPoint(offset_m=off, side="left")]
        points += [LevitationPoint(offset_m=off, side="right")]
    vehicle = VehicleConfig(
        gap_sensor=GapSensorConfig(probe_offsets_mm=offsets), levitation_points=points
    )
    n_len = int(rng.integers(3, 6))
    lengths = sorted({round(float(x), 2) for x in rng.uniform(3.0, 25.0, n_len)}, reverse=True)
    line = LineConfig(shortstator=ShortStatorLineConfig(panel_lengths_m=lengths))
    motion = str(rng.choice(MOTIONS))
    kmh = float(rng.uniform(10.0, 100.0))
    legs: tuple[tuple[float, float], ...] = ()
    if motion == "legs":
        legs = ((kmh, float(rng.uniform(50.0, 200.0))), (float(rng.uniform(10.0, kmh)), 60.0))
    imp = SensorImperfections.random(rng, n_probes=4)
    faults: tuple[ProbeFault, ...] = ()
    truth_faults: list[tuple[int, int, float]] = []
    if rng.random() < 1 / 3:
        kind = str(rng.choice(["dead", "noisy", "stuck"]))
        pt = int(rng.integers(1, len(points) + 1))
        probe = int(rng.integers(1, 5))
        onset = float(rng.uniform(0.0, 5.0))
        faults = (ProbeFault(pt, probe, kind, onset),)  # type: ignore[arg-type]
        truth_faults = [(pt, probe, onset)]
    sc = ShortStatorScenario(
        motion=motion,  # type: ignore[arg-type]
        speed_kmh=kmh,
        distance_m=float(rng.uniform(150.0, 350.0)),
        accel_mps2=float(rng.uniform(0.5, 1.3)),
        decel_mps2=float(rng.uniform(0.6, 1.3)),
        legs=legs,
        stand_s=float(rng.uniform(1.0, 4.0)),
        line_length_m=1500.0,
        start_position_m=float(rng.uniform(20.0, 80.0)),
        faults=faults,
        seed=seed,
        noise_mm=float(rng.uniform(0.01, 0.05)),
        sensor=imp,
        laying_tol_mm=4.0,
        stagger_m=float(rng.uniform(0.03, 0.12)),
        panel_weights=None,
    )
    return vehicle, line, sc, truth_faults


def run_case(seed: int) -> dict[str, Any]:
    vehicle, line, sc, truth_faults = draw_case(seed)
    t0 = time.perf_counter()
    sim = simulate_shortstator(vehicle, line, sc)
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    v0 = float(c["truth_speed_mps"][0])
    start = dict(
        initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=0.0 if v0 == 0.0 else None,
    )
    out: dict[str, Any] = {
        "seed": seed,
        "case": f"{sc.motion}/{sc.speed_kmh:.0f}kmh/{sc.sensor.footprint}"  # type: ignore[union-attr]
        f"/probes{'-'.join(f'{x:g}' for x in vehicle.gap_sensor.probe_offsets_mm)}"
        f"/faults{truth_faults}",
        "faulty": bool(truth_faults),
    }
    for name, jm in (("map", sim.joints), ("snap", None)):
        ev = analyze_gaps(c["t"], chans, vehicle, line, joint_map=jm, speed="lsq", **start)
        if jm is None:
            ev = {k: v for k, v in ev.items() if k != "joint"}
        m = evaluate_joint_events_contract(ev, c, vehicle, sim.joints, truth_faults, sim.points)
        # per-event errors, pooled over the suite (not written to the JSON)
        vt = np.interp(ev["t"], c["t"], c["truth_speed_mps"])
        xt = np.interp(ev["t"], c["t"], c["truth_position_m"])
        m["_events"] = {
            "true_kmh": np.abs(vt) * 3.6,
            "speed_err_kmh": np.abs(ev["speed_mps"] - vt) * 3.6,
            "position_err_m": np.abs(ev["position_m"] - xt),
            "position_flagged": position_flagged(np.asarray(ev["status"]).astype(str)),
            "speed_flagged": ~np.char.startswith(np.asarray(ev["status"]).astype(str), "ok"),
        }
        if jm is not None:
            fus = TrainFusion(n_points=len(vehicle.levitation_points))
            tr = fus.process(c["t"], *event_inputs(ev, vehicle.gap_sensor.probe_offsets_mm))
            m["track"] = evaluate_track_contract({k: tr[k] for k in TRACK_COLUMNS}, c)
        out[name] = m
    out["seconds"] = time.perf_counter() - t0
    return out


def _cat(cases: list[dict[str, Any]], chain: str, key: str) -> np.ndarray:
    return np.concatenate([c[chain]["_events"][key] for c in cases]) if cases else np.zeros(0)


def _p(x: np.ndarray, q: float) -> float:
    x = x[np.isfinite(x)]
    return float(np.percentile(x, q)) if len(x) else float("nan")


def summary(cases: list[dict[str, Any]]) -> str:
    """Pooled over the cases' events: speed by band (healthy and one-faulty cases apart),
    position with and without the map, silent errors, false faults, names, the track."""
    lines = []
    for label, sel in (("all probes healthy", False), ("one probe faulty", True)):
        cs = [c for c in cases if c["faulty"] == sel]
        if not cs:
            continue
        true_kmh = _cat(cs, "map", "true_kmh")
        err = _cat(cs, "map", "speed_err_kmh")
        flagged = _cat(cs, "map", "speed_flagged")
        lines.append(f"-- {label}: {len(cs)} cases, lsq speed error [km/h] by true speed")
        for lo, hi in SPEED_BANDS_KMH:
            sel_b = (true_kmh >= lo) & (true_kmh < hi)
            e = err[sel_b]
            silent = int(np.sum(~flagged[sel_b] & (e > np.maximum(0.5, 0.05 * true_kmh[sel_b]))))
            lines.append(
                f"   {lo:g}-{hi:g} km/h: events {int(np.isfinite(e).sum()):5d} of {len(e):5d}"
                f"  p50 {_p(e, 50):.3f}  p99 {_p(e, 99):.3f}  silently wrong {silent}"
            )
    for chain in ("map", "snap"):
        x = _cat(cases, chain, "position_err_m")
        fl = _cat(cases, chain, "position_flagged")
        silent = sum(c[chain]["silent_position_errors"] for c in cases)
        marks = sum(c[chain]["false_fault_marks"] for c in cases)
        healthy = sum(c[chain]["healthy_crossings"] for c in cases)
        lines.append(
            f"-- lsq+{chain}: position p99 {_p(x, 99):.3f} m (unflagged {_p(x[~fl], 99):.3f} m,"
            f" {int((~fl).sum())} of {len(x)} events); silent position errors (> 0.5 m) "
            f"{silent}; false faults {marks}/{healthy} = {100 * marks / max(healthy, 1):.3f} %"
        )
    wrong = sum(c["map"]["wrong_names"] for c in cases)
    recall = [c["map"]["recall"] for c in cases]
    trk = [c["map"]["track"]["position_err_m"]["p99"] for c in cases]
    trv = [c["map"]["track"]["speed_err_kmh"]["p99"] for c in cases]
    lines.append(
        f"-- joints named wrongly {wrong}; recall median {np.nanmedian(recall):.3f}"
        f" min {np.nanmin(recall):.3f}; track per case: x p99 median {np.nanmedian(trk):.3f}"
        f" max {np.nanmax(trk):.3f} m, v p99 median {np.nanmedian(trv):.2f}"
        f" max {np.nanmax(trv):.2f} km/h"
    )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--suite", choices=sorted(SUITES), default="random")
    ap.add_argument("--n", type=int, default=None, help="only the first N seeds")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    seeds = list(SUITES[args.suite])[: args.n]
    cases = []
    for s in seeds:
        r = run_case(s)
        m = r["map"]
        print(
            f"seed {s} {r['case']}: v p99 {m['speed_err_kmh']['all']['p99']:.3f} km/h,"
            f" x p99 {m['position_err_m']['p99']:.3f} m"
            f" (unflagged {m['position_err_unflagged_m']['p99']:.3f}),"
            f" wrong {m['wrong_names']}, silent x {m['silent_position_errors']},"
            f" false faults {m['false_fault_marks']}/{m['healthy_crossings']},"
            f" recall {m['recall']:.3f} ({r['seconds']:.0f} s)",
            flush=True,
        )
        cases.append(r)
    print(summary(cases))
    if args.json is not None:
        for c in cases:
            for chain in ("map", "snap"):
                c[chain].pop("_events", None)
        args.json.write_text(json.dumps(cases, indent=1, default=float))


if __name__ == "__main__":
    main()
