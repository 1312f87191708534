"""Processing cost of the short-stator chain per sample per probe: paper B's baseline stages
and the improved ones, in the same run, and their ratio to paper B written in plain
numpy / scipy (``bench/paperb_numpy.py``, checked against the truth); the real-time factor
of the whole default train
(all 30 levitation points × 4 probes at 5 kHz, measured directly, one core; by the wall
clock and by the thread's CPU time, which a shared machine disturbs less) and its cost
stage by stage (compiled kernel, speed, position, constructors); and the peak memory of
streaming 1000-sample blocks with the events consumed block by block, for three recording
lengths (it must stay flat).

Run: PYTHONPATH=src python bench/bench_shortstator.py [--json FILE]   (about 1 min)
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import time
import tracemalloc
from collections.abc import Callable
from typing import Any

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.shortstator.fusion import TrainFusion
from maglev_spd.shortstator.kernel import run_fused
from maglev_spd.shortstator.pipeline import GapPointPipeline, analyze_gaps
from maglev_spd.simulation.shortstator import (
    ShortStatorScenario,
    SimulatedRun,
    simulate_shortstator,
)
from paperb_numpy import paper_b_numpy  # bench/, beside this script

VARIANTS = {
    "baseline pair+panel": ("pair", "panel", False),
    "lsq+snap": ("lsq", "snap", False),
    "baseline pair+panel, map": ("pair", "panel", True),
    "lsq+map": ("lsq", "map", True),
}


def _best(fn: Callable[[], object], repeat: int = 3) -> float:
    return _best_wall_cpu(fn, repeat)[0]


def _best_wall_cpu(fn: Callable[[], object], repeat: int = 3) -> tuple[float, float]:
    """Least wall-clock and least CPU time of this thread [s] over ``repeat`` calls. On a
    shared machine the wall clock includes the time other processes held the core; the
    thread's CPU time does not (it still includes their cache and memory contention)."""
    wall = cpu = np.inf
    for _ in range(repeat):
        c0, t0 = time.thread_time(), time.perf_counter()
        fn()
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.thread_time() - c0)
    return wall, cpu


def _train_recording(v: VehicleConfig, ln: LineConfig, seconds: float) -> SimulatedRun:
    """All levitation points of the default train, ``seconds`` of recording at 60 km/h."""
    kmh = 60.0
    return simulate_shortstator(
        v,
        ln,
        ShortStatorScenario(
            speed_kmh=kmh,
            distance_m=kmh / 3.6 * seconds,
            points=list(range(1, len(v.levitation_points) + 1)),
        ),
    )


def _whole_train(
    v: VehicleConfig, ln: LineConfig, sim: SimulatedRun, repeat: int = 5
) -> dict[str, object]:
    """Every chain over the whole train's recording ``sim`` (best of ``repeat``: the
    machine may be shared, and the minimum is the cost without interruptions)."""
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    duration = float(c["t"][-1] - c["t"][0])
    values = len(c["t"]) * 4 * len(chans)
    res: dict[str, object] = {
        "points": len(chans),
        "duration_s": duration,
        "samples": len(c["t"]),
        # how busy the machine was: the wall-clock figures are only as good as this
        "load_average_1min": os.getloadavg()[0],
    }
    # paper B as a user would write it in numpy / scipy (bench/paperb_numpy.py): the
    # reference of the ratios; checked against the truth so that it is a working one
    gaps = {p: np.vstack(chans[p]) for p in chans}
    offsets = np.asarray(v.gap_sensor.probe_offsets_mm)
    panels = tuple(ln.shortstator.panel_lengths_m)

    def reference() -> dict[int, dict[str, np.ndarray]]:
        return {
            p: paper_b_numpy(c["t"], gaps[p], offsets, panels, 60.0, v.gap_sensor.sample_rate_hz)
            for p in chans
        }

    ref = reference()
    ref_err = np.concatenate(
        [r["speed_mps"] - np.interp(r["t"], c["t"], c["truth_speed_mps"]) for r in ref.values()]
    )
    ours = analyze_gaps(c["t"], chans, v, ln, initial_position_m=60.0, speed="pair")
    n_ref = sum(len(r["t"]) for r in ref.values())
    if n_ref != len(ours["t"]) or np.percentile(np.abs(ref_err), 99) * 3.6 > 0.5:
        raise RuntimeError(
            f"the numpy reference is not a working paper B here: {n_ref} events (the "
            f"chain's {len(ours['t'])}), speed error p99 "
            f"{np.percentile(np.abs(ref_err), 99) * 3.6:.3f} km/h"
        )
    timings: dict[str, Callable[[], object]] = {"paper B, plain numpy/scipy (reference)": reference}
    for name, (sp, pos, with_map) in VARIANTS.items():

        def run(sp: str = sp, pos: str = pos, with_map: bool = with_map) -> object:
            return analyze_gaps(
                c["t"],
                chans,
                v,
                ln,
                initial_position_m=60.0,
                speed=sp,
                position=pos,
                joint_map=sim.joints if with_map else None,
            )

        timings[name] = run
    # interleaved rounds: a burst of load on a shared machine hits every side of a ratio;
    # two calls each, the second warm (the other's allocations evict caches and pages)
    best = {name: (np.inf, np.inf) for name in timings}
    for _ in range(repeat):
        for name, fn in timings.items():
            wall, cpu = _best_wall_cpu(fn, repeat=2)
            best[name] = (min(best[name][0], wall), min(best[name][1], cpu))
    ref_wall, ref_cpu = best["paper B, plain numpy/scipy (reference)"]
    for name, (sec, cpu) in best.items():
        res[name] = {
            "seconds": sec,
            "real_time_factor": duration / sec,
            "ns_per_sample_per_probe": sec / values * 1e9,
            "cpu_seconds": cpu,
            "real_time_factor_cpu": duration / cpu,
            "speedup_vs_numpy_paper_b": ref_wall / sec,
            "speedup_vs_numpy_paper_b_cpu": ref_cpu / cpu,
        }
    res["paper B, plain numpy/scipy (reference)"].update(
        {
            "events": n_ref,
            "speed_err_p99_kmh": float(np.percentile(np.abs(ref_err), 99) * 3.6),
        }
    )

    # as a live system feeds it: 20 ms blocks (100 samples)
    def live() -> object:
        return analyze_gaps(c["t"], chans, v, ln, initial_position_m=60.0, block_size=100)

    sec = _best(live, repeat=1)
    res["lsq+snap, 20 ms blocks"] = {
        "seconds": sec,
        "real_time_factor": duration / sec,
        "ns_per_sample_per_probe": sec / values * 1e9,
    }
    return res


def _stages_whole_train(
    v: VehicleConfig, ln: LineConfig, sim: SimulatedRun, repeat: int = 5
) -> dict[str, dict[str, float]]:
    """The whole train's cost stage by stage, each stage fed the previous one's outputs
    for all points (as :func:`analyze_gaps` runs them, one block per point): steps 1–3
    in the compiled kernel, the speed stages on its crossings, the position stages on the
    lsq speed events, and building the 30 pipelines of each chain. Best of ``repeat``."""
    c = sim.recording.columns
    t = c["t"]
    pl = tuple(ln.shortstator.panel_lengths_m)
    values = len(t) * 4 * len(sim.points)
    gaps = {p: np.vstack([c[f"point{p}_gap{j}"] for j in range(1, 5)]) for p in sim.points}
    sides = np.asarray(sim.joints["side"])

    def pipe(p: int, sp: str = "lsq", pos: str = "snap") -> GapPointPipeline:
        lp = v.levitation_points[p - 1]
        jpos = jids = None
        if pos == "map":
            sel = sides == (0 if lp.side == "left" else 1)
            jpos = tuple(np.asarray(sim.joints["position_m"], dtype=float)[sel])
            jids = tuple(np.asarray(sim.joints["joint"], dtype=int)[sel])
        return GapPointPipeline(
            v, pl, lp.offset_m, 60.0, None, float(t[0]), jpos, jids, speed=sp, position=pos
        )

    def timed(make: Callable[[int], Any], work: Callable[..., object]) -> float:
        best = np.inf
        for _ in range(repeat):
            stages = {p: make(p) for p in sim.points}  # built outside the timed part
            t0 = time.perf_counter()
            for p, st in stages.items():
                work(p, st)
            best = min(best, time.perf_counter() - t0)
        return best

    res: dict[str, float] = {}
    crossings: dict[int, dict[str, np.ndarray]] = {}
    for p in sim.points:
        pp = pipe(p)
        crossings[p] = run_fused(pp._filter, pp._faults, pp._crossings, t, gaps[p])
    res["kernel (filter, faults, crossings)"] = timed(
        pipe, lambda p, pp: run_fused(pp._filter, pp._faults, pp._crossings, t, gaps[p])
    )
    events: dict[int, dict[str, np.ndarray]] = {}
    for sp in ("pair", "lsq"):

        def speed(p: int, pp: GapPointPipeline, keep: bool = sp == "lsq") -> object:
            out = pp._speed.process(*crossings[p].values())
            fl = pp._speed.flush()
            if keep:  # the lsq events are the position stages' input
                events[p] = {k: np.concatenate([out[k], fl[k]]) for k in out}
            return out

        res[f"speed {sp}"] = timed(functools.partial(pipe, sp=sp), speed)
    for pos in ("panel", "snap", "map"):
        res[f"position {pos}"] = timed(
            functools.partial(pipe, sp="lsq", pos=pos),
            lambda p, pp: pp._position.process(events[p]["t"], events[p]["speed_mps"]),
        )
    for sp, pos in (("pair", "panel"), ("lsq", "snap"), ("lsq", "map")):

        def build(p: int, sp: str = sp, pos: str = pos) -> Callable[[], GapPointPipeline]:
            return functools.partial(pipe, p, sp, pos)

        # the timed work is calling the constructors
        res[f"constructors {sp}+{pos}"] = timed(build, lambda p, make: make())
    return {
        name: {"seconds": sec, "ns_per_sample_per_probe": sec / values * 1e9}
        for name, sec in res.items()
    }


def _memory(v: VehicleConfig, ln: LineConfig) -> dict[str, object]:
    """Peak traced allocation while streaming 1000-sample blocks (0.2 s) through the
    pipelines of 4 points and consuming each block's events as a live user does (counted
    and dropped: a display shows them, a logger writes them out), for three recording
    lengths; the recording itself is excluded (allocated before tracing). It must be flat:
    every stage's state is bounded. For comparison, :func:`analyze_gaps` in the same blocks
    returns the whole events table, which grows with the run (≈ 850 bytes per event).
    tracemalloc sees numba's allocations too (the kernel's event buffers)."""
    res: dict[str, object] = {}
    block = 1000
    # warm-up: numba's dispatch and CPython's free lists (up to 2000 tuples of each size,
    # which tracemalloc counts as allocated) fill once per process, not per run
    sim = simulate_shortstator(
        v, ln, ShortStatorScenario(speed_kmh=60.0, distance_m=20.0, points=[1])
    )
    c = sim.recording.columns
    pipe = GapPointPipeline(v, initial_position_m=60.0)
    for i in range(0, len(c["t"]), 2):
        pipe.process(c["t"][i : i + 2], *[c[f"point1_gap{j}"][i : i + 2] for j in range(1, 5)])
    for seconds in (4.0, 16.0, 64.0):
        sim = simulate_shortstator(
            v,
            ln,
            ShortStatorScenario(
                speed_kmh=60.0, distance_m=60.0 / 3.6 * seconds, points=[1, 2, 3, 4]
            ),
        )
        c = sim.recording.columns
        t = c["t"]
        chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
        tracemalloc.start()
        pipes = {
            p: GapPointPipeline(
                v,
                tuple(ln.shortstator.panel_lengths_m),
                v.levitation_points[p - 1].offset_m,
                60.0,
                None,
                float(t[0]),
            )
            for p in chans
        }
        n_events = 0
        for i in range(0, len(t), block):
            for p, pipe in pipes.items():
                ev = pipe.process(t[i : i + block], *[g[i : i + block] for g in chans[p]])
                n_events += len(ev["t"])  # consumed: nothing is kept
        n_events += sum(len(pipe.flush()["t"]) for pipe in pipes.values())
        _, peak = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        tracemalloc.start()
        ev_all = analyze_gaps(t, chans, v, ln, initial_position_m=60.0, block_size=block)
        _, peak_batch = tracemalloc.get_traced_memory()
        tracemalloc.stop()
        res[f"{seconds:g} s"] = {
            "samples": len(t),
            "events": n_events,
            "peak_traced_bytes": peak,
            "analyze_gaps_peak_traced_bytes": peak_batch,
            "analyze_gaps_events": len(ev_all["t"]),
            "input_bytes": len(t) * 8 * 17,
        }
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    v, ln = VehicleConfig(), LineConfig()
    sim = simulate_shortstator(
        v, ln, ShortStatorScenario(speed_kmh=60, distance_m=100.0, points=[1, 2, 3, 4])
    )
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    n = len(c["t"])
    values = n * 4 * len(chans)
    duration = float(c["t"][-1] - c["t"][0])
    n_points = len(v.levitation_points)
    out: dict[str, object] = {
        "samples": n,
        "points_run": len(chans),
        "sample_rate_hz": v.gap_sensor.sample_rate_hz,
        "train_points": n_points,
    }
    analyze_gaps(c["t"][:2000], {1: [g[:2000] for g in chans[1]]}, v, ln)  # warm up (JIT)
    stages: dict[str, dict[str, float]] = {}
    ev = None
    for name, (sp, pos, with_map) in VARIANTS.items():

        def run(sp: str = sp, pos: str = pos, with_map: bool = with_map) -> object:
            return analyze_gaps(
                c["t"],
                chans,
                v,
                ln,
                initial_position_m=60.0,
                speed=sp,
                position=pos,
                joint_map=sim.joints if with_map else None,
            )

        sec = _best(run)
        stages[name] = {
            "ns_per_sample_per_probe": sec / values * 1e9,
            "real_time_factor_default_train": duration / (sec * n_points / len(chans)),
        }
        if name == "lsq+map":
            ev = run()
    assert ev is not None
    fus = TrainFusion()
    fus.process(
        c["t"][:10],
        ev["t"][:3],
        ev["t_emit"][:3],
        ev["point"][:3],
        ev["position_m"][:3],
        ev["speed_mps"][:3],
    )  # warm up (JIT)

    def fuse() -> object:
        return TrainFusion().process(
            c["t"], ev["t"], ev["t_emit"], ev["point"], ev["position_m"], ev["speed_mps"]
        )

    sec = _best(fuse)
    stages["fusion (TrainFusion, 200 Hz)"] = {
        "ns_per_sample_per_probe": sec / values * 1e9,
        "ns_per_event": sec / len(ev["t"]) * 1e9,
        "events": len(ev["t"]),
    }
    out["stages"] = stages
    train = _train_recording(v, ln, seconds=4.0)
    out["whole_train"] = _whole_train(v, ln, train)
    out["whole_train_stages"] = _stages_whole_train(v, ln, train)
    out["memory_blocks"] = _memory(v, ln)
    # the baseline's headline numbers under their earlier names
    base = stages["baseline pair+panel"]
    out["ns_per_sample_per_probe"] = base["ns_per_sample_per_probe"]
    out["real_time_factor_default_train"] = base["real_time_factor_default_train"]
    print(json.dumps(out, indent=2))
    whole = out["whole_train"]
    assert isinstance(whole, dict)
    ref = whole["paper B, plain numpy/scipy (reference)"]
    print(
        f"whole train, one block per point: against paper B in plain numpy/scipy "
        f"({ref['events']} events, speed error p99 {ref['speed_err_p99_kmh']:.3f} km/h, "
        f"{ref['real_time_factor']:.1f}x real time) this project's chains are "
        + ", ".join(f"{name} {whole[name]['speedup_vs_numpy_paper_b']:.1f}x" for name in VARIANTS)
        + " faster (same run, wall clock)"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)


if __name__ == "__main__":
    main()
