"""Baseline (paper B) vs improved short-stator stages on the same seeded suites.

Run: PYTHONPATH=src python bench/compare_shortstator.py [--json FILE] [--quick]

Suites: speed (nominal 5/30/60/100 km/h, the baseline's; harder: 5x noise + 5 % probe
gains + 0.1 mm spacing tolerance; every single dead/noisy probe; reverse; stop-and-go);
position over a whole line (15 km at 100 km/h with 2 % missed and 2 % spurious joints;
3 km reverse); train-level fusion (10 points, stop-and-go and constant, with the map).
"""

from __future__ import annotations

import argparse
import json
import time
from typing import Any

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation.shortstator import match_events
from maglev_spd.shortstator.fusion import TrainFusion
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.shortstator.simulate import ProbeFault, ShortStatorScenario, simulate_shortstator

V, L = VehicleConfig(), LineConfig()
BANDS_KMH = ((0.0, 10.0), (10.0, 40.0), (40.0, 70.0), (70.0, 101.0))
VARIANTS_SPEED = {"baseline": ("pair", "panel"), "improved": ("lsq", "snap")}


def _sim(**kw: Any) -> Any:
    return simulate_shortstator(V, L, ShortStatorScenario(**kw))


def _events(
    sim: Any, speed: str, position: str, *, with_map: bool = False, known_start: bool = True
) -> dict[str, np.ndarray]:
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    x0 = float(c["truth_position_m"][0]) if known_start else None
    return analyze_gaps(
        c["t"],
        chans,
        V,
        L,
        initial_position_m=x0,
        speed=speed,
        position=position,
        joint_map=sim.joints if with_map else None,
    )


def _pct(x: np.ndarray, q: float) -> float:
    x = np.abs(x[np.isfinite(x)])
    return float(np.percentile(x, q)) if len(x) else float("nan")


def speed_table(sims: dict[str, list[Any]]) -> dict[str, Any]:
    """Speed error p50/p99 [km/h] per suite, variant and speed band."""
    res: dict[str, Any] = {}
    for suite, runs in sims.items():
        for name, (sp, pos) in VARIANTS_SPEED.items():
            err, vt, alarms, n = [], [], 0, 0
            for sim in runs:
                ev = _events(sim, sp, pos)
                m = match_events(ev, sim.recording.columns, sim.joints, V)
                err.append((ev["speed_mps"] - m["truth_speed_mps"]) * 3.6)
                vt.append(np.abs(m["truth_speed_mps"]) * 3.6)
                alarms += int(np.sum(np.char.startswith(ev["status"].astype(str), "fault")))
                n += len(ev["t"])
            e, v = np.concatenate(err), np.concatenate(vt)
            row: dict[str, Any] = {"events": n, "alarms": alarms}
            for lo, hi in BANDS_KMH:
                s = (v >= lo) & (v < hi)
                if s.any():
                    row[f"{lo:g}-{hi:g}"] = {
                        "n": int(s.sum()),
                        "p50": _pct(e[s], 50),
                        "p99": _pct(e[s], 99),
                    }
            res[f"{suite}/{name}"] = row
            print(json.dumps({f"{suite}/{name}": row}), flush=True)
    return res


def position_row(
    sim: Any, speed: str, position: str, with_map: bool, known: bool
) -> dict[str, Any]:
    ev = _events(sim, speed, position, with_map=with_map, known_start=known)
    c = sim.recording.columns
    m = match_events(ev, c, sim.joints, V)
    err = ev["position_m"] - m["truth_position_m"]
    fin = np.isfinite(err)
    last = {}
    for p in sim.points:
        s = np.flatnonzero((ev["point"] == p) & fin)
        last[p] = float(err[s[-1]]) if len(s) else float("nan")
    row: dict[str, Any] = {
        "events": len(ev["t"]),
        "unpositioned": int((~fin).sum()),
        "p99_m": _pct(err, 99),
        "max_m": _pct(err, 100),
        "final_m": max(last.values(), key=abs),
    }
    if with_map:
        jt, jid = m["joint_true"], ev["joint"]
        # a wrong id: a joint given another joint's id, or a non-joint given an id
        row["joint_index_errors"] = int(np.sum((jid >= 0) & (jid != jt)))
        # a joint event left without an id (duplicates of a garbled passage, before lock)
        row["unassociated"] = int(np.sum((jid < 0) & (jt >= 0)))
        row["spurious_events"] = int(np.sum(jt < 0))
    return row


def fusion_row(sim: Any) -> dict[str, Any]:
    ev = _events(sim, "lsq", "map", with_map=True)
    c = sim.recording.columns
    t0 = time.perf_counter()
    tr = TrainFusion(output_rate_hz=200.0).process(
        c["t"], ev["t"], ev["t_emit"], ev["point"], ev["position_m"], ev["speed_mps"]
    )
    cost = time.perf_counter() - t0
    ok = np.isfinite(tr["position_m"])
    tt = tr["t"][ok]
    xt = np.interp(tt, c["t"], c["truth_position_m"])
    vt = np.interp(tt, c["t"], c["truth_speed_mps"])
    m = match_events(ev, c, sim.joints, V)
    ej = (ev["speed_mps"] - m["truth_speed_mps"]) * 3.6
    return {
        "track_samples": int(ok.sum()),
        "events": len(ev["t"]),
        "rejected": int(np.sum(tr["used"] >= 2)),
        "position_p99_m": _pct(tr["position_m"][ok] - xt, 99),
        "speed_track_p50_kmh": _pct((tr["speed_mps"][ok] - vt) * 3.6, 50),
        "speed_track_p99_kmh": _pct((tr["speed_mps"][ok] - vt) * 3.6, 99),
        "speed_joints_p50_kmh": _pct(ej, 50),
        "speed_joints_p99_kmh": _pct(ej, 99),
        "std_covers_p99": float(
            np.mean(np.abs(tr["position_m"][ok] - xt) <= 3 * tr["position_std_m"][ok])
        ),
        "fusion_ns_per_event": cost / max(len(ev["t"]), 1) * 1e9,
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="shorter runs (a smoke test)")
    args = ap.parse_args()
    q = args.quick
    pts = [1, 2, 11, 30]
    hard = {"noise_mm": 0.1, "probe_gain_spread": 0.05, "spacing_tol_mm": 0.1}
    dist = (
        (lambda kmh: 30.0 if kmh == 5 else 60.0)
        if q
        else (lambda kmh: 100.0 if kmh == 5 else 400.0)
    )
    sims: dict[str, list[Any]] = {
        "nominal": [
            _sim(speed_kmh=k, distance_m=dist(k), points=pts, seed=k) for k in (5, 30, 60, 100)
        ],
        "hard": [
            _sim(speed_kmh=k, distance_m=dist(k), points=pts, seed=k, **hard)
            for k in (5, 30, 60, 100)
        ],
        "single_fault": [
            _sim(
                speed_kmh=k,
                distance_m=60.0 if q else 150.0,
                points=[1],
                seed=10 * j + k,
                faults=(ProbeFault(1, j, kind, 0.0),),
            )
            for k in (30, 100)
            for j in (1, 2, 3, 4)
            for kind in ("dead", "noisy")
        ],
        "reverse_stops": [
            _sim(motion="reverse", speed_kmh=40.0, distance_m=150.0, points=pts, seed=3),
            _sim(motion="stop-and-go", speed_kmh=60.0, distance_m=200.0, points=pts, seed=4),
        ],
    }
    results: dict[str, Any] = {"speed": speed_table(sims)}
    long_km = 2.0 if q else 15.0
    runs = {
        "line_100kmh_missed_spurious": _sim(
            speed_kmh=100.0,
            distance_m=long_km * 1000,
            line_length_m=long_km * 1000 + 300,
            points=[1, 2],
            seed=21,
            missed_fraction=0.02,
            spurious_per_km=1.7,
        ),
        "reverse_3km_missed_spurious": _sim(
            motion="reverse",
            speed_kmh=60.0,
            distance_m=1000.0 if q else 3000.0,
            line_length_m=3300.0,
            points=[1, 2],
            seed=22,
            missed_fraction=0.02,
            spurious_per_km=1.7,
        ),
    }
    pos: dict[str, Any] = {}
    for name, sim in runs.items():
        for label, sp, ps, mp, known in (
            ("baseline panel", "pair", "panel", False, True),
            ("baseline panel+map (nearest)", "pair", "panel", True, True),
            ("lsq+snap", "lsq", "snap", False, True),
            ("lsq+map", "lsq", "map", True, True),
            ("lsq+map, start unknown", "lsq", "map", True, False),
        ):
            row = position_row(sim, sp, ps, mp, known)
            pos[f"{name}/{label}"] = row
            print(json.dumps({f"{name}/{label}": row}), flush=True)
    results["position"] = pos
    fpts = [1, 2, 5, 6, 11, 12, 19, 20, 29, 30]
    fus: dict[str, Any] = {}
    for name, kw in (
        ("stop-and-go 60", {"motion": "stop-and-go", "speed_kmh": 60.0}),
        ("constant 100", {"speed_kmh": 100.0}),
        (
            "constant 100, point 5 dead 1-2-3",
            {"speed_kmh": 100.0, "faults": tuple(ProbeFault(5, j, "dead", 0.0) for j in (1, 2, 3))},
        ),
    ):
        sim = _sim(distance_m=300.0 if q else 1000.0, points=fpts, seed=31, **kw)
        fus[name] = fusion_row(sim)
        print(json.dumps({f"fusion/{name}": fus[name]}), flush=True)
    results["fusion"] = fus
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


if __name__ == "__main__":
    main()
