"""Baseline (paper B) vs improved short-stator stages on the same seeded suites.

Run: PYTHONPATH=src python bench/compare_shortstator.py [--json FILE] [--quick]

Run only some parts: --only speed,position,line,fusion,train

Suites: speed (nominal 5/30/60/100 km/h, the baseline's; harder: 5x noise + 5 % probe
gains + 0.1 mm spacing tolerance; every single dead/noisy probe; reverse; stop-and-go);
position over a whole line (15 km at 100 km/h with 2 % missed and 2 % spurious joints;
3 km reverse); a 15 km service run with stops, crawling and reversals (`line`: seeded legs,
2 % missed and 2 % spurious joints, 4 points); train-level fusion (10 points: constant,
brake, accelerate from rest, stop-and-go at 8/20/60 km/h, shuttle; filter and smoother,
coverage of the reported standard deviations, inside the restart windows too); the whole
train (`train`: all 30 points, the same runs, nominal and harsh, seeds 31-33).
"""

from __future__ import annotations

import argparse
import itertools
import json
import time
from typing import Any

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation.shortstator import match_events
from maglev_spd.evaluation.suite_shortstator import (
    near_events,
    position_flagged,
    restart_windows,
)
from maglev_spd.shortstator.fusion import TrainFusion, event_inputs
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.shortstator import ProbeFault, ShortStatorScenario, simulate_shortstator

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
        initial_speed_mps=float(c["truth_speed_mps"][0]) if known_start else None,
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
    # the silent failure: a position off by more than a metre (a slip) without a caveat
    flagged = position_flagged(ev["status"])
    row["position_flagged"] = int(flagged.sum())
    row["unflagged_over_1m"] = int(np.sum(fin & (np.abs(np.nan_to_num(err)) > 1.0) & ~flagged))
    jt = m["joint_true"]
    if not with_map:
        # the joint the estimated position names: nearest of the side within 0.5 m
        jid = np.full(len(err), -1, dtype=np.int64)
        for i in range(len(err)):
            lp = V.levitation_points[int(ev["point"][i]) - 1]
            sel = np.flatnonzero(np.asarray(sim.joints["side"]) == (0 if lp.side == "left" else 1))
            x1 = ev["position_m"][i] - lp.offset_m
            if np.isfinite(x1):
                k = sel[np.argmin(np.abs(sim.joints["position_m"][sel] - x1))]
                if abs(sim.joints["position_m"][k] - x1) <= 0.5:
                    jid[i] = sim.joints["joint"][k]
        row["joint_index_errors"] = int(np.sum((jid >= 0) & (jid != jt)))
        row["unassociated"] = int(np.sum((jid < 0) & (jt >= 0)))
    else:
        jid = ev["joint"]
        # a wrong id: a joint given another joint's id, or a non-joint given an id
        row["joint_index_errors"] = int(np.sum((jid >= 0) & (jid != jt)))
        # a joint event left without an id (duplicates of a garbled passage, before lock)
        row["unassociated"] = int(np.sum((jid < 0) & (jt >= 0)))
        row["spurious_events"] = int(np.sum(jt < 0))
    return row


def fusion_row(
    sim: Any,
    ev: dict[str, np.ndarray] | None = None,
    flags: bool = False,
    cruise_accel_mps2: float = 0.0,
    levers: bool = True,
) -> dict[str, Any]:
    """Fused track of the ``lsq`` + ``map`` events: filter and RTS smoother against truth
    (200 Hz), restart windows apart, coverage of ±2σ; with ``flags`` the events' degraded /
    fault status is passed to the fusion; ``cruise_accel_mps2`` as ``TrainFusion``'s; with
    ``levers`` each event's speed lever from the probes it used (``speed_levers``), else
    ``TrainFusion``'s one ``speed_lever_m``."""
    ev = ev if ev is not None else _events(sim, "lsq", "map", with_map=True)
    c = sim.recording.columns
    t0 = time.perf_counter()
    f = TrainFusion(
        output_rate_hz=200.0,
        n_points=len(V.levitation_points),
        store_history=True,
        cruise_accel_mps2=cruise_accel_mps2,
    )
    tr = f.process(
        c["t"], *event_inputs(ev, V.gap_sensor.probe_offsets_mm, flags=flags, levers=levers)
    )
    cost = time.perf_counter() - t0
    t1 = time.perf_counter()
    sm = f.smoothed(tr["t"])
    cost_sm = time.perf_counter() - t1
    ok = np.isfinite(tr["position_m"])
    tt = tr["t"][ok]
    xt = np.interp(tt, c["t"], c["truth_position_m"])
    vt = np.interp(tt, c["t"], c["truth_speed_mps"])
    rw = restart_windows(tt, c["t"], c["truth_speed_mps"], ev["t"], ev["t_emit"])
    near = near_events(tt, ev["t"])
    m = match_events(ev, c, sim.joints, V)
    ej = (ev["speed_mps"] - m["truth_speed_mps"]) * 3.6
    pe = tr["position_m"][ok] - xt
    ve = (tr["speed_mps"][ok] - vt) * 3.6
    ps, vs = tr["position_std_m"][ok], tr["speed_std_mps"][ok] * 3.6
    spe = sm["position_m"][ok] - xt
    sve = (sm["speed_mps"][ok] - vt) * 3.6
    sps, svs = sm["position_std_m"][ok], sm["speed_std_mps"][ok] * 3.6
    o = ~rw
    return {
        "track_samples": int(ok.sum()),
        "events": len(ev["t"]),
        "rejected": int(np.sum(tr["used"] >= 2)),
        "restart_share": float(rw.mean()),
        "position_p99_m": _pct(pe[o], 99),
        # every scored sample, the restart windows included
        "position_p99_all_m": _pct(pe, 99),
        "speed_joints_p50_kmh": _pct(ve[o & near], 50),
        "speed_joints_p99_kmh": _pct(ve[o & near], 99),
        "speed_between_p50_kmh": _pct(ve[o & ~near], 50),
        "speed_between_p99_kmh": _pct(ve[o & ~near], 99),
        "event_speed_p50_kmh": _pct(ej, 50),
        "event_speed_p99_kmh": _pct(ej, 99),
        "position_within_2sd": float(np.mean(np.abs(pe[o]) <= 2 * ps[o])),
        "speed_within_2sd": float(np.mean(np.abs(ve[o]) <= 2 * vs[o])),
        # normalised estimation error squared, per component (1 if calibrated), where the
        # filter reports a deviation (a standing track reports σ_v = 0)
        "position_nees": float(np.mean((pe[o & (ps > 0)] / ps[o & (ps > 0)]) ** 2)),
        "speed_nees": float(np.mean((ve[o & (vs > 0)] / vs[o & (vs > 0)]) ** 2)),
        "restart_position_p99_m": _pct(pe[rw], 99),
        "restart_speed_p99_kmh": _pct(ve[rw], 99),
        # inside the restart windows the causal track cannot know: its σ must say so
        "restart_position_within_2sd": float(np.mean(np.abs(pe[rw]) <= 2 * ps[rw]))
        if rw.any()
        else float("nan"),
        "restart_speed_within_2sd": float(np.mean(np.abs(ve[rw]) <= 2 * vs[rw]))
        if rw.any()
        else float("nan"),
        "smoother_position_p99_m": _pct(spe, 99),
        "smoother_speed_p50_kmh": _pct(sve, 50),
        "smoother_speed_p99_kmh": _pct(sve, 99),
        "smoother_position_within_2sd": float(np.mean(np.abs(spe) <= 2 * sps)),
        "smoother_speed_within_2sd": float(np.mean(np.abs(sve) <= 2 * svs)),
        "fusion_us_per_event": cost / max(len(ev["t"]), 1) * 1e6,
        "smoother_us_per_event": cost_sm / max(len(ev["t"]), 1) * 1e6,
    }


def service_legs(seed: int, km: float, crawl: bool = True) -> tuple[tuple[float, float], ...]:
    """Seeded legs of a service run of at least ``km`` net forward: cruises of 300–1500 m at
    30–100 km/h, one leg in four (``crawl``) at a crawl (5–15 km/h, 20–60 m), one in five
    followed by a shunt back (10–20 km/h, 20–60 m); a stop after every leg."""
    rng = np.random.default_rng([seed, 41])
    legs: list[tuple[float, float]] = []
    net = 0.0
    while net < km * 1000:
        if rng.random() < 0.25 and crawl:
            legs.append((float(rng.uniform(5, 15)), float(rng.uniform(20, 60))))
        else:
            legs.append((float(rng.uniform(30, 100)), float(rng.uniform(300, 1500))))
        net += legs[-1][1] + (legs[-1][0] / 3.6) ** 2 * 1.0  # + accelerating and braking
        if rng.random() < 0.2:
            back = float(rng.uniform(20, 60))
            legs.append((-float(rng.uniform(10, 20)), back))
            net -= back
    return tuple(legs)


def line_runs(q: bool, cruise_accel_mps2: float = 0.0, levers: bool = True) -> dict[str, Any]:
    """Position over a 15 km service run with stops, crawls and shunts back; and the same
    without the crawls."""
    return {
        "service": line_run(q, True, cruise_accel_mps2, levers),
        "service, no crawls": line_run(q, False, cruise_accel_mps2, levers),
    }


def line_run(
    q: bool, crawl: bool, cruise_accel_mps2: float = 0.0, levers: bool = True
) -> dict[str, Any]:
    """One service run (see :func:`service_legs`)."""
    km = 2.0 if q else 15.0
    legs = service_legs(51, km, crawl)
    sim = _sim(
        motion="legs",
        legs=legs,
        speed_kmh=60.0,
        accel_mps2=0.8,
        decel_mps2=1.0,
        stand_s=3.0,
        line_length_m=km * 1000 + 2500.0,
        points=[1, 2, 29, 30],
        seed=51,
        missed_fraction=0.02,
        spurious_per_km=1.7,
    )
    c = sim.recording.columns
    x = np.asarray(c["truth_position_m"])
    v = np.asarray(c["truth_speed_mps"])
    info = {
        "legs": len(legs),
        "stops": len(legs),
        "reversals": int(sum(1 for a, b in itertools.pairwise(legs) if a[0] * b[0] < 0)),
        "crawl_legs": int(sum(1 for kmh, _ in legs if abs(kmh) <= 15)),
        "net_km": float((x[-1] - x[0]) / 1000),
        "travelled_km": float(np.sum(np.abs(v)) / V.gap_sensor.sample_rate_hz / 1000),
        "duration_s": float(c["t"][-1]),
    }
    tag = "line" if crawl else "line, no crawls"
    print(json.dumps({tag: info}), flush=True)
    out: dict[str, Any] = {"run": info}
    for label, sp, ps, mp, known in (
        ("baseline panel", "pair", "panel", False, True),
        ("baseline panel+map (nearest)", "pair", "panel", True, True),
        ("lsq+snap", "lsq", "snap", False, True),
        ("lsq+map", "lsq", "map", True, True),
        ("lsq+map, start unknown", "lsq", "map", True, False),
    ):
        row = position_row(sim, sp, ps, mp, known)
        out[label] = row
        print(json.dumps({f"{tag}/{label}": row}), flush=True)
    ev = _events(sim, "lsq", "map", with_map=True)
    out["fusion"] = fusion_row(sim, ev, cruise_accel_mps2=cruise_accel_mps2, levers=levers)
    print(json.dumps({f"{tag}/fusion": out["fusion"]}), flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default=None)
    ap.add_argument("--quick", action="store_true", help="shorter runs (a smoke test)")
    ap.add_argument("--only", default="speed,position,line,fusion,train", help="parts to run")
    ap.add_argument(
        "--fusion-flags",
        action="store_true",
        help="fusion: pass the events' degraded/fault status to TrainFusion (ev_flagged)",
    )
    ap.add_argument(
        "--fusion-cruise-accel",
        type=float,
        default=0.0,
        help="fusion: TrainFusion(cruise_accel_mps2=...) [m/s²] (0: off, the default)",
    )
    ap.add_argument(
        "--fusion-one-lever",
        action="store_true",
        help="fusion: TrainFusion's one speed_lever_m for every event, not each event's "
        "from the probes it used (speed_levers)",
    )
    args = ap.parse_args()
    levers = not args.fusion_one_lever
    q = args.quick
    parts = set(args.only.split(","))
    results: dict[str, Any] = {}
    if "line" in parts:
        results["line"] = line_runs(q, args.fusion_cruise_accel, levers)
    if "fusion" in parts:
        results["fusion"] = fusion_runs(q, args.fusion_flags, args.fusion_cruise_accel, levers)
    if "train" in parts:
        results["train"] = train_runs(q, levers)
    if "speed" in parts or "position" in parts:
        results.update(speed_and_position(q, parts))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(results, fh, indent=1)


#: the 10 levitation points of the fusion runs (both sides, every car)
FUSION_POINTS = [1, 2, 5, 6, 11, 12, 19, 20, 29, 30]
#: the fusion runs: name, scenario keywords
FUSION_RUNS: tuple[tuple[str, dict[str, Any]], ...] = (
    ("constant 100", {"speed_kmh": 100.0, "distance_m": 1000.0}),
    (
        "constant 100, point 5 dead 1-2-3",
        {
            "speed_kmh": 100.0,
            "distance_m": 1000.0,
            "faults": tuple(ProbeFault(5, j, "dead", 0.0) for j in (1, 2, 3)),
        },
    ),
    ("brake from 80", {"motion": "brake", "speed_kmh": 80.0, "distance_m": 300.0}),
    ("accelerate to 60", {"motion": "accelerate", "speed_kmh": 60.0, "distance_m": 400.0}),
    ("stop-and-go 60", {"motion": "stop-and-go", "speed_kmh": 60.0, "distance_m": 1000.0}),
    ("stop-and-go 20", {"motion": "stop-and-go", "speed_kmh": 20.0, "distance_m": 200.0}),
    ("stop-and-go 8", {"motion": "stop-and-go", "speed_kmh": 8.0, "distance_m": 60.0}),
    ("shuttle 30", {"motion": "shuttle", "speed_kmh": 30.0, "distance_m": 300.0}),
)


def fusion_sim(name: str, q: bool = False) -> Any:
    """The seeded recording of the fusion run ``name`` (:data:`FUSION_RUNS`)."""
    kw = dict(FUSION_RUNS)[name]
    kw = {**kw, "distance_m": kw["distance_m"] * (0.3 if q else 1.0)}
    return _sim(points=FUSION_POINTS, seed=31, line_length_m=2000.0, **kw)


#: the harsh variant of a whole-train fusion run: 2 % missed joints, 2 spurious features
#: per km and side, 5× the noise, 5 % probe gains, 0.1 mm spacing tolerance, a noisy probe,
#: a dead probe, and point 22 dropping out (all four probes dead from 2 s)
HARSH: dict[str, Any] = {
    "missed_fraction": 0.02,
    "spurious_per_km": 2.0,
    "noise_mm": 0.1,
    "probe_gain_spread": 0.05,
    "spacing_tol_mm": 0.1,
    "faults": (
        ProbeFault(7, 2, "noisy"),
        ProbeFault(14, 1, "dead"),
        *(ProbeFault(22, j, "dead", 2.0) for j in range(1, 5)),
    ),
}
#: the seeds of the whole-train fusion runs
TRAIN_SEEDS = (31, 32, 33)


def train_runs(q: bool, levers: bool = True) -> dict[str, Any]:
    """Train-level fusion of every levitation point (all 30), each fusion run nominal and
    harsh (:data:`HARSH`), seeds :data:`TRAIN_SEEDS` (``q``: the first seed only)."""
    out: dict[str, Any] = {}
    all_points = list(range(1, len(V.levitation_points) + 1))
    for name, kw in FUSION_RUNS:
        for variant in ("nominal", "harsh"):
            for seed in TRAIN_SEEDS[:1] if q else TRAIN_SEEDS:
                run = {**kw, "distance_m": kw["distance_m"] * (0.3 if q else 1.0)}
                if variant == "harsh":
                    run = {**run, **HARSH, "faults": tuple(kw.get("faults", ())) + HARSH["faults"]}
                sim = _sim(points=all_points, seed=seed, line_length_m=2000.0, **run)
                key = f"{name}/{variant}/seed{seed}"
                out[key] = fusion_row(sim, levers=levers)
                print(json.dumps({f"train/{key}": out[key]}), flush=True)
    return out


def fusion_runs(
    q: bool, flags: bool = False, cruise_accel_mps2: float = 0.0, levers: bool = True
) -> dict[str, Any]:
    """Train-level fusion, 10 points (both sides, every car), seeded."""
    fus: dict[str, Any] = {}
    for name, _ in FUSION_RUNS:
        sim = fusion_sim(name, q)
        fus[name] = fusion_row(sim, flags=flags, cruise_accel_mps2=cruise_accel_mps2, levers=levers)
        print(json.dumps({f"fusion/{name}": fus[name]}), flush=True)
    return fus


def speed_and_position(q: bool, parts: set[str]) -> dict[str, Any]:
    pts = [1, 2, 11, 30]
    hard = {"noise_mm": 0.1, "probe_gain_spread": 0.05, "spacing_tol_mm": 0.1}
    dist = (
        (lambda kmh: 30.0 if kmh == 5 else 60.0)
        if q
        else (lambda kmh: 100.0 if kmh == 5 else 400.0)
    )
    sims: dict[str, list[Any]] = (
        {}
        if "speed" not in parts
        else {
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
    )
    results: dict[str, Any] = {}
    if "speed" in parts:
        results["speed"] = speed_table(sims)
    if "position" not in parts:
        return results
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
    return results


if __name__ == "__main__":
    main()
