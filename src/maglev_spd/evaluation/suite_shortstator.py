"""Seeded Monte-Carlo suites for the short-stator chains (design.md §6).

A case is one seeded recording: a motion (``constant``, ``accelerate``, ``brake``,
``stop-and-go``, ``reverse``, ``landed``) × a condition (healthy probes, one or two faulty
probes, 5× noise, probe gain spread, probe spacing tolerance, missed and spurious joints) × a
cruising-speed band, on a short random line with 2–4 levitation points. Every chain that
competes for the job runs on the same recording:

- ``pair+panel``: paper B's baseline (probe-pair V = L/t, nearest standard panel length);
- ``lsq+snap``: least squares over all healthy probes, panel snapping aware of missed and
  spurious joints;
- ``lsq+map``: least squares, matched to the line's joint map.

The ``lsq+map`` chain's events are also fused into the train track
(:class:`~maglev_spd.shortstator.fusion.TrainFusion`, causal filter and offline RTS
smoother), scored at 50 Hz against the truth: position and speed error at joints and
between them, and the fraction of samples within two reported standard deviations;
*restart windows* (the train moves again after standing and no event about it has been
emitted yet) are scored apart — no causal estimate can know of the restart there.

Each chain is scored against the truth with
:func:`~maglev_spd.evaluation.shortstator.match_events`; the per-event errors are kept so
that any grouping (motion, condition, speed band at the joint) is aggregated from the events
themselves. A *crossing* is one levitation point crossing one (visible) joint: probe 1 and
the last probe both passed it.

Examples
--------
>>> case = parse_case("shortstator/constant/healthy/40-70/seed0")
>>> case.name
'shortstator/constant/healthy/40-70/seed0'
>>> res = run_case(case)
>>> m = aggregate([(case, res)])
>>> m["lsq+snap"]["recall"], m["lsq+snap"]["alarms"]
(1.0, 0)
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Iterable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from typing import Any

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import ConfigError
from maglev_spd.evaluation.shortstator import match_events
from maglev_spd.evaluation.workers import worker_ignores_interrupts
from maglev_spd.shortstator.status import (  # noqa: F401 - re-exported for the tests
    POSITION_FLAG_WORDS,
    position_flagged,
)

__all__ = [
    "ALGORITHMS",
    "CONDITIONS",
    "FUSED_CHAIN",
    "MOTIONS",
    "SPEED_BANDS_KMH",
    "SUITES",
    "Case",
    "aggregate",
    "by_group",
    "case_metrics",
    "parse_case",
    "restart_windows",
    "run_case",
    "run_suite",
    "scenario_of",
    "simulate_case",
    "suite_cases",
]

#: chain name -> (speed stage, position stage); ``map`` is given the line's joint map
ALGORITHMS: dict[str, tuple[str, str]] = {
    "pair+panel": ("pair", "panel"),
    "lsq+snap": ("lsq", "snap"),
    "lsq+map": ("lsq", "map"),
}
#: (``shuttle`` last so that the seeds of the other motions' cases are unchanged)
MOTIONS = ("constant", "accelerate", "brake", "stop-and-go", "reverse", "landed", "shuttle")
#: condition -> what differs from the healthy simulator defaults
CONDITIONS: dict[str, str] = {
    "healthy": "defaults (noise 0.02 mm)",
    "fault1": "one probe of one point faulty (dead/stuck/noisy/drift/dropout, onset 0-2 s)",
    "fault2": "two probes of one point faulty (kinds and onsets drawn independently)",
    "noise": "reading noise 0.1 mm (5x)",
    "gains": "probe gains 1 +- U(0.05)",
    "spacing": "probe positions N(0, 0.2 mm) off nominal",
    "missed-spurious": "5 % of joints without a bump, 4 joint-like features per km and side",
}
#: cruising-speed bands [km/h]; speeds of a case are drawn uniformly in its band (>= 3 km/h);
#: ``stand`` is the landed train's
SPEED_BANDS_KMH: dict[str, tuple[float, float]] = {
    "0-10": (0.0, 10.0),
    "10-40": (10.0, 40.0),
    "40-70": (40.0, 70.0),
    "70-100": (70.0, 100.0),
}
_LANDED_CONDITIONS = ("healthy", "fault1", "fault2")
_QUICK = (
    ("constant", "healthy", "70-100"),
    ("accelerate", "healthy", "10-40"),
    ("brake", "healthy", "40-70"),
    ("stop-and-go", "healthy", "10-40"),
    ("reverse", "healthy", "40-70"),
    ("landed", "healthy", "stand"),
    ("constant", "fault1", "40-70"),
    ("constant", "fault2", "70-100"),
    ("constant", "noise", "10-40"),
    ("reverse", "gains", "70-100"),
    ("constant", "spacing", "40-70"),
    ("constant", "missed-spurious", "70-100"),
)
#: name -> seeds of the whole grid (``quick``: a fixed 12-case subset, seed 0);
#: ``holdout``'s seeds are in no other suite (a check that the tuning generalises)
SUITES = {"quick": range(0), "standard": range(1), "full": range(3), "holdout": range(100, 103)}


@dataclass(frozen=True)
class Case:
    """One seeded recording of a short-stator suite; every draw follows from the name."""

    motion: str
    condition: str
    band: str
    seed: int

    @property
    def name(self) -> str:
        return f"shortstator/{self.motion}/{self.condition}/{self.band}/seed{self.seed}"

    @property
    def has_probe_faults(self) -> bool:
        return self.condition.startswith("fault")


def _grid() -> list[tuple[str, str, str]]:
    cells = [
        (m, c, b) for m in MOTIONS if m != "landed" for c in CONDITIONS for b in SPEED_BANDS_KMH
    ]
    return cells + [("landed", c, "stand") for c in _LANDED_CONDITIONS]


def suite_cases(name: str, seeds: range | None = None) -> list[Case]:
    """The cases of a named suite: ``quick`` a 12-case subset; ``standard`` every motion ×
    condition × speed band once (171 cases); ``full`` the grid with 3 seeds (513 cases);
    ``holdout`` the grid with 3 seeds no other suite uses (513 cases). ``seeds`` replaces
    the suite's own seeds (the quick subset's too)."""
    if name not in SUITES:
        raise ConfigError(f"suite {name!r} unknown; choose one of {', '.join(SUITES)}")
    if name == "quick":
        return [Case(m, c, b, seed) for seed in seeds or range(1) for m, c, b in _QUICK]
    use = SUITES[name] if seeds is None else seeds
    return [Case(m, c, b, seed) for seed in use for m, c, b in _grid()]


def parse_case(name: str) -> Case:
    """The case of a name as reports list it: ``shortstator/motion/condition/band/seedN``."""
    parts = name.split("/")
    ok = (
        len(parts) == 5
        and parts[0] == "shortstator"
        and parts[4].startswith("seed")
        and parts[4][4:].isdigit()
    )
    if not ok:
        raise ConfigError(
            f"case {name!r}: expected shortstator/motion/condition/band/seedN, "
            "e.g. shortstator/reverse/fault1/40-70/seed0"
        )
    _, motion, condition, band, seed = parts
    if motion not in MOTIONS:
        raise ConfigError(
            f"case {name!r}: motion {motion!r} unknown; choose one of {', '.join(MOTIONS)}"
        )
    if condition not in CONDITIONS:
        raise ConfigError(
            f"case {name!r}: condition {condition!r} unknown; choose one of {', '.join(CONDITIONS)}"
        )
    bands = ("stand",) if motion == "landed" else tuple(SPEED_BANDS_KMH)
    if band not in bands:
        raise ConfigError(
            f"case {name!r}: band {band!r} not allowed for {motion}; choose one "
            f"of {', '.join(bands)}"
        )
    return Case(motion, condition, band, int(seed[4:]))


def scenario_of(case: Case, vehicle: VehicleConfig | None = None) -> Any:
    """The :class:`~maglev_spd.simulation.shortstator.ShortStatorScenario` of a case.

    Drawn from a generator seeded by the case's seed and the indices of its motion,
    condition and band, so a name always regenerates the same recording.
    """
    from maglev_spd.simulation.shortstator import (
        FAULT_KINDS,
        ProbeFault,
        ShortStatorScenario,
        speed_profile,
    )

    vehicle = vehicle or VehicleConfig()
    bands = [*SPEED_BANDS_KMH, "stand"]
    rng = np.random.default_rng(
        [
            case.seed,
            MOTIONS.index(case.motion),
            list(CONDITIONS).index(case.condition),
            bands.index(case.band),
            5,
        ]
    )
    n_all = len(vehicle.levitation_points)
    n_probes = len(vehicle.gap_sensor.probe_offsets_mm)
    points = sorted(
        int(p) + 1
        for p in rng.choice(n_all, size=min(int(rng.integers(2, 5)), n_all), replace=False)
    )
    lo, hi = SPEED_BANDS_KMH.get(case.band, (3.0, 10.0))
    kmh = float(rng.uniform(max(lo, 3.0), hi))
    v = kmh / 3.6
    # about 6 s of cruising, 30-150 m: short lines, many joints at speed, few slow samples
    cruise_m = float(np.clip(6.0 * v, 30.0, 150.0))
    accel = float(rng.uniform(0.6, 1.2))
    decel = float(rng.uniform(0.6, 1.2))
    distance = cruise_m
    if case.motion == "accelerate":
        distance = cruise_m + v * v / (2 * accel)
    # stop-and-go: half of ``distance`` before the stop, half after
    kw: dict[str, Any] = {}
    if case.condition == "noise":
        kw["noise_mm"] = 0.1
    elif case.condition == "gains":
        kw["probe_gain_spread"] = 0.05
    elif case.condition == "spacing":
        kw["spacing_tol_mm"] = 0.2
    elif case.condition == "missed-spurious":
        kw["missed_fraction"] = 0.05
        kw["spurious_per_km"] = 4.0
    elif case.has_probe_faults:
        point = int(rng.choice(points))
        probes = (
            rng.choice(n_probes, size=1 if case.condition == "fault1" else 2, replace=False) + 1
        )
        kw["faults"] = tuple(
            ProbeFault(
                point,
                int(j),
                str(rng.choice(FAULT_KINDS)),  # type: ignore[arg-type]
                float(rng.uniform(0.0, 2.0)),
                "max" if rng.random() < 0.25 else "zero",
            )
            for j in sorted(probes)
        )
    sc = ShortStatorScenario(
        motion=case.motion,  # type: ignore[arg-type]
        speed_kmh=kmh,
        distance_m=distance,
        accel_mps2=accel,
        decel_mps2=decel,
        points=points,
        seed=int(rng.integers(2**31)),
        **kw,
    )
    # a line just long enough for the run (+ the train behind the reference, + margin)
    _, vt = speed_profile(sc, vehicle.gap_sensor.sample_rate_hz)
    travel = float(np.sum(np.abs(vt))) / vehicle.gap_sensor.sample_rate_hz
    sc.line_length_m = 60.0 + travel + 40.0
    return sc


def simulate_case(
    case: Case, vehicle: VehicleConfig | None = None, line: LineConfig | None = None
) -> Any:
    """The :class:`~maglev_spd.simulation.shortstator.SimulatedRun` of one case (the same one
    the suite scored)."""
    from maglev_spd.simulation.shortstator import simulate_shortstator

    vehicle = vehicle or VehicleConfig()
    return simulate_shortstator(vehicle, line or LineConfig(), scenario_of(case, vehicle))


def _segments(v: np.ndarray) -> np.ndarray:
    """Index of the monotone segment of motion of every sample: a new segment starts where
    the direction of travel changes (standing continues the current one)."""
    sgn = np.sign(v)
    moving = np.flatnonzero(sgn != 0)
    if len(moving) < 2:
        return np.zeros(len(v), dtype=np.int64)
    flips = moving[1:][sgn[moving[1:]] != sgn[moving[:-1]]]
    seg = np.zeros(len(v), dtype=np.int64)
    for k in flips:
        seg[k:] += 1
    return seg


def _expected(sim: Any, vehicle: VehicleConfig) -> tuple[list[tuple[int, int, int]], np.ndarray]:
    """Crossings (point, joint, segment) of visible joints that probe 1 and the last probe
    both passed within one monotone segment of motion (a shuttle crosses a joint twice), and
    |true speed| [km/h] when probe 1 was over each."""
    c = sim.recording.columns
    xt = np.asarray(c["truth_position_m"], dtype=np.float64)
    vt = np.abs(np.asarray(c["truth_speed_mps"], dtype=np.float64)) * 3.6
    segs = _segments(np.asarray(c["truth_speed_mps"], dtype=np.float64))
    offs = vehicle.gap_sensor.probe_offsets_mm
    margin = (offs[-1] - offs[0]) / 1000.0 + 0.05
    j = sim.joints
    visible = np.asarray(j.get("visible", np.ones(len(j["joint"]), bool)), dtype=bool)
    pairs: list[tuple[int, int, int]] = []
    speeds: list[float] = []
    for s in range(int(segs[-1]) + 1):
        ks = np.flatnonzero(segs == s)
        for p in sim.points:
            lp = vehicle.levitation_points[p - 1]
            side = 0 if lp.side == "left" else 1
            x1 = xt[ks] - lp.offset_m
            forward = x1[-1] >= x1[0]
            key = x1 if forward else -x1  # monotone within a segment
            sel = np.flatnonzero(
                (np.asarray(j["side"]) == side)
                & visible
                & (j["position_m"] > x1.min() + margin)
                & (j["position_m"] < x1.max() - margin)
            )
            k = np.searchsorted(key, j["position_m"][sel] if forward else -j["position_m"][sel])
            k = ks[np.clip(k, 0, len(x1) - 1)]
            pairs += [(p, int(jid), s) for jid in j["joint"][sel]]
            speeds += list(vt[k])
    return pairs, np.asarray(speeds, dtype=np.float64)


#: a position error above this [m] is a slip (a wrong joint), not integration error
SLIP_M = 1.0


def _score(
    ev: dict[str, np.ndarray],
    sim: Any,
    vehicle: VehicleConfig,
    uses_map: bool,
    expected: list[tuple[int, int, int]],
    expected_kmh: np.ndarray,
) -> dict[str, Any]:
    """Per-event errors and per-crossing hits of one chain on one recording."""
    c = sim.recording.columns
    m = match_events(ev, c, sim.joints, vehicle)
    n = len(ev["t"])
    jt = m["joint_true"]
    exp_set = set(expected)
    first = np.zeros(n, dtype=bool)
    seen: set[tuple[int, int, int]] = set()
    segs = _segments(np.asarray(c["truth_speed_mps"], dtype=np.float64))
    ev_seg = segs[np.clip(np.searchsorted(c["t"], ev["t"]), 0, len(segs) - 1)] if n else segs[:0]
    for i in range(n):
        pj = (int(ev["point"][i]), int(jt[i]), int(ev_seg[i]))
        if jt[i] >= 0 and pj in exp_set and pj not in seen:
            first[i] = True
            seen.add(pj)
    pos_err = np.asarray(ev["position_m"], dtype=np.float64) - m["truth_position_m"]
    if uses_map:
        ident = np.asarray(ev["joint"], dtype=np.int64)
    else:  # the joint the estimated position names: nearest of the side within 0.5 m
        ident = np.full(n, -1, dtype=np.int64)
        jpos = np.asarray(sim.joints["position_m"], dtype=np.float64)
        jside = np.asarray(sim.joints["side"]).astype(int)
        for i in range(n):
            lp = vehicle.levitation_points[int(ev["point"][i]) - 1]
            x1 = ev["position_m"][i] - lp.offset_m
            sel = np.flatnonzero(jside == (0 if lp.side == "left" else 1))
            if len(sel) and np.isfinite(x1):
                k = sel[np.argmin(np.abs(jpos[sel] - x1))]
                if abs(jpos[k] - x1) <= 0.5:
                    ident[i] = sim.joints["joint"][k]
    final = 0.0
    for p in sim.points:
        s = np.flatnonzero((ev["point"] == p) & np.isfinite(pos_err))
        if len(s) and abs(pos_err[s[-1]]) > abs(final):
            final = float(pos_err[s[-1]])
    status = np.asarray(ev["status"]).astype(str)
    return {
        "ev_kmh": np.abs(m["truth_speed_mps"]) * 3.6,
        "ev_speed_err_kmh": (np.asarray(ev["speed_mps"], dtype=np.float64) - m["truth_speed_mps"])
        * 3.6,
        "ev_position_err_m": pos_err,
        "ev_width_err_mm": np.asarray(ev["width_mm"], dtype=np.float64) - m["truth_width_mm"],
        "ev_step_err_mm": np.asarray(ev["step_mm"], dtype=np.float64) - m["truth_step_mm"],
        "ev_alarm": np.char.startswith(status, "fault"),
        "ev_position_flagged": position_flagged(status),
        "ev_first_match": first,
        # a joint named wrongly or not at all, or a non-joint (spurious) named a joint
        "ev_index_error": ident != jt,
        "ev_unassociated": (ident < 0) & (jt >= 0),
        # named, and named wrongly (a joint for another, or a non-joint named a joint): the
        # silent failure; an id withheld (ambiguous, flagged degraded) is not one
        "ev_wrong_id": (ident >= 0) & (ident != jt),
        "exp_kmh": expected_kmh,
        "exp_hit": np.array([pj in seen for pj in expected], dtype=bool),
        "final_position_err_m": final if n else float("nan"),
    }


def run_case(
    case: Case,
    algorithms: Iterable[str] = tuple(ALGORITHMS),
    vehicle: VehicleConfig | None = None,
    line: LineConfig | None = None,
) -> dict[str, dict[str, Any]]:
    """Simulate one case and score every chain on it (plus the seconds each took)."""
    from maglev_spd.shortstator.pipeline import analyze_gaps

    vehicle, line = vehicle or VehicleConfig(), line or LineConfig()
    t0 = time.perf_counter()
    sim = simulate_case(case, vehicle, line)
    c = sim.recording.columns
    chans = {
        p: [c[f"point{p}_gap{j}"] for j in range(1, len(vehicle.gap_sensor.probe_offsets_mm) + 1)]
        for p in sim.points
    }
    expected, expected_kmh = _expected(sim, vehicle)
    sim_s = time.perf_counter() - t0
    out: dict[str, dict[str, Any]] = {}
    for name in algorithms:
        if name not in ALGORITHMS:
            raise ConfigError(f"algorithm {name!r} unknown; choose one of {', '.join(ALGORITHMS)}")
        speed, position = ALGORITHMS[name]
        t1 = time.perf_counter()
        ev = analyze_gaps(
            c["t"],
            chans,
            vehicle,
            line,
            initial_position_m=float(c["truth_position_m"][0]),
            initial_speed_mps=float(c["truth_speed_mps"][0]),
            speed=speed,
            position=position,
            joint_map=sim.joints if position == "map" else None,
        )
        run_s = time.perf_counter() - t1
        out[name] = {
            **_score(ev, sim, vehicle, position == "map", expected, expected_kmh),
            "seconds": run_s,
            "simulate_seconds": sim_s,
            "samples": len(c["t"]),
            "points": len(sim.points),
        }
        if name == FUSED_CHAIN:
            out[name].update(_score_fusion(ev, c, vehicle))
    return out


#: the chain whose events the suite also fuses into a train track (filter and smoother)
FUSED_CHAIN = "lsq+map"
#: the fused track is scored at this rate [Hz] (every 4th sample of its 200 Hz grid)
_FUSION_SCORE_HZ = 50.0
#: a track sample is "at a joint" when an event is this close in time [s]
_AT_JOINT_S = 0.0101


def restart_windows(
    t: np.ndarray,
    truth_t: np.ndarray,
    truth_speed: np.ndarray,
    ev_t: np.ndarray,
    ev_t_emit: np.ndarray,
) -> np.ndarray:
    """Samples ``t`` at which the train moves again after standing but no event about its
    motion since has been emitted: nothing can tell a causal filter the train restarted."""
    stand = np.abs(truth_speed) < 1e-9
    last = np.maximum.accumulate(np.where(stand, np.arange(len(stand)), -1))
    t_stood = np.where(last >= 0, truth_t[np.maximum(last, 0)], -1e9)
    k = np.clip(np.searchsorted(truth_t, t, side="right") - 1, 0, len(truth_t) - 1)
    t_stood_g = t_stood[k]
    moving = ~stand[k]
    if len(ev_t) == 0:
        return moving & (t_stood_g > -1e9)
    oe = np.argsort(ev_t_emit, kind="stable")
    known = np.maximum.accumulate(np.asarray(ev_t)[oe])
    i = np.searchsorted(np.asarray(ev_t_emit)[oe], t, side="right") - 1
    t_known = np.where(i >= 0, known[np.maximum(i, 0)], -1e9)
    return moving & (t_stood_g > t_known)


def near_events(t: np.ndarray, ev_t: np.ndarray, within_s: float = _AT_JOINT_S) -> np.ndarray:
    """Samples ``t`` [s] within ``within_s`` [s] of an event time ``ev_t`` (the fused
    track's "at joints"; the rest is "between joints").

    Examples
    --------
    >>> near_events(np.array([0.0, 0.5, 1.005]), np.array([1.0, 0.001]))
    array([ True, False,  True])
    """
    et = np.sort(np.asarray(ev_t, dtype=np.float64))
    if len(et) == 0:
        return np.zeros(len(t), dtype=bool)
    k = np.searchsorted(et, t)
    before = et[np.clip(k - 1, 0, len(et) - 1)]
    after = et[np.clip(k, 0, len(et) - 1)]
    return np.minimum(np.abs(t - before), np.abs(after - t)) <= within_s


def _score_fusion(
    ev: dict[str, np.ndarray],
    c: dict[str, np.ndarray],
    vehicle: VehicleConfig,
    use_flags: bool = False,
) -> dict[str, Any]:
    """Fused track (filter and RTS smoother) of one recording's events against the truth;
    with ``use_flags`` the events' degraded/fault status is passed to the fusion."""
    from maglev_spd.shortstator.fusion import event_inputs, fusion_from_config

    f = fusion_from_config(vehicle, store_history=True)
    ins = event_inputs(ev, vehicle.gap_sensor.probe_offsets_mm, flags=use_flags)
    tr = f.process(c["t"], *ins)
    step = max(round(f.output_rate_hz / _FUSION_SCORE_HZ), 1)
    grid = tr["t"][::step]
    sm = f.smoothed(grid)
    tt = np.asarray(c["t"], dtype=np.float64)
    xt = np.interp(grid, tt, c["truth_position_m"])
    vt = np.interp(grid, tt, c["truth_speed_mps"])
    near = near_events(grid, ev["t"])
    rw = restart_windows(grid, tt, np.asarray(c["truth_speed_mps"]), ev["t"], ev["t_emit"])
    f32 = np.float32
    return {
        "fu_kmh": (np.abs(vt) * 3.6).astype(f32),
        "fu_pos_err_m": (tr["position_m"][::step] - xt).astype(f32),
        "fu_speed_err_kmh": ((tr["speed_mps"][::step] - vt) * 3.6).astype(f32),
        "fu_pos_std_m": tr["position_std_m"][::step].astype(f32),
        "fu_speed_std_kmh": (tr["speed_std_mps"][::step] * 3.6).astype(f32),
        "fu_sm_pos_err_m": (sm["position_m"] - xt).astype(f32),
        "fu_sm_speed_err_kmh": ((sm["speed_mps"] - vt) * 3.6).astype(f32),
        "fu_sm_pos_std_m": sm["position_std_m"].astype(f32),
        "fu_sm_speed_std_kmh": (sm["speed_std_mps"] * 3.6).astype(f32),
        "fu_at_joint": near,
        "fu_restart": rw,
    }


def run_suite(
    cases: list[Case],
    *,
    workers: int | None = None,
    progress: Callable[[int], None] | None = None,
    vehicle: VehicleConfig | None = None,
    line: LineConfig | None = None,
) -> list[tuple[Case, dict[str, dict[str, Any]]]]:
    """Run all cases (in parallel on the machine's cores); results in case order."""
    workers = workers or min(len(cases), os.cpu_count() or 1)
    algs = tuple(ALGORITHMS)
    if workers <= 1:
        results = []
        for i, c in enumerate(cases):
            results.append((c, run_case(c, algs, vehicle, line)))
            if progress:
                progress(i + 1)
        return results
    done: dict[int, dict[str, dict[str, Any]]] = {}
    pool = ProcessPoolExecutor(max_workers=workers, initializer=worker_ignores_interrupts)
    try:
        futures = {pool.submit(run_case, c, algs, vehicle, line): i for i, c in enumerate(cases)}
        for f in as_completed(futures):
            done[futures[f]] = f.result()
            if progress:
                progress(len(done))
    except BaseException:
        # Ctrl-C (or an error): drop the queued cases instead of running them all first
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return [(c, done[i]) for i, c in enumerate(cases)]


def _q(x: np.ndarray, q: float) -> float:
    x = np.abs(x[np.isfinite(x)])
    return float(np.percentile(x, q)) if len(x) else float("nan")


def case_metrics(
    recs: list[dict[str, Any]], band: tuple[float, float] | None = None
) -> dict[str, Any]:
    """Metrics of one chain over scored recordings; with ``band``, only the events and
    crossings whose true speed [km/h] is in ``[lo, hi)`` (final errors: every recording)."""

    def cat(key: str) -> np.ndarray:
        return np.concatenate([r[key] for r in recs]) if recs else np.zeros(0)

    ev_kmh, exp_kmh = cat("ev_kmh"), cat("exp_kmh")
    if band is None:
        es, xs = np.ones(len(ev_kmh), bool), np.ones(len(exp_kmh), bool)
    else:
        lo, hi = band
        top = hi if hi < max(b[1] for b in SPEED_BANDS_KMH.values()) else np.inf
        es, xs = (ev_kmh >= lo) & (ev_kmh < top), (exp_kmh >= lo) & (exp_kmh < top)
    n_ev, n_exp = int(es.sum()), int(xs.sum())
    speed = cat("ev_speed_err_kmh")[es]
    pos = cat("ev_position_err_m")[es]
    finals = np.array([r["final_position_err_m"] for r in recs], dtype=np.float64)
    return {
        "crossings": n_exp,
        "events": n_ev,
        "recall": float(cat("exp_hit")[xs].sum() / n_exp) if n_exp else float("nan"),
        "precision": float(cat("ev_first_match")[es].sum() / n_ev) if n_ev else float("nan"),
        "speed_err_p50_kmh": _q(speed, 50),
        "speed_err_p99_kmh": _q(speed, 99),
        "speed_err_max_kmh": _q(speed, 100),
        "position_err_p99_m": _q(pos, 99),
        "position_err_max_m": _q(pos, 100),
        "final_err_p99_m": _q(finals, 99),
        "final_err_max_m": _q(finals, 100),
        "index_errors": int(cat("ev_index_error")[es].sum()),
        "unassociated": int(cat("ev_unassociated")[es].sum()),
        "wrong_ids": int(cat("ev_wrong_id")[es].sum()),
        # the silent failure of a position: off by more than SLIP_M and not flagged
        "position_flagged": int(cat("ev_position_flagged")[es].sum()),
        "unflagged_slips": int(
            (
                (np.abs(np.nan_to_num(pos, nan=0.0)) > SLIP_M)
                & ~cat("ev_position_flagged")[es].astype(bool)
            ).sum()
        ),
        "width_err_p50_mm": _q(cat("ev_width_err_mm")[es], 50),
        "width_err_p99_mm": _q(cat("ev_width_err_mm")[es], 99),
        "step_err_p50_mm": _q(cat("ev_step_err_mm")[es], 50),
        "step_err_p99_mm": _q(cat("ev_step_err_mm")[es], 99),
        "alarms": int(cat("ev_alarm")[es].sum()),
        **_fusion_metrics([r for r in recs if "fu_kmh" in r], band),
    }


def _fusion_metrics(
    recs: list[dict[str, Any]], band: tuple[float, float] | None
) -> dict[str, float]:
    """Fused-track metrics (NaN for chains that are not fused): position and speed error
    percentiles outside restart windows, at joints and between them, the smoother's, the
    fraction of samples within 2σ (coverage), and the restart windows' share and speed
    error."""
    keys = (
        "fusion_pos_err_p99_m",
        "fusion_speed_err_p50_kmh",
        "fusion_speed_err_p99_kmh",
        "fusion_speed_err_joints_p50_kmh",
        "fusion_speed_err_joints_p99_kmh",
        "fusion_speed_err_between_p50_kmh",
        "fusion_speed_err_between_p99_kmh",
        "fusion_pos_cover_2sd",
        "fusion_speed_cover_2sd",
        "smoother_pos_err_p99_m",
        "smoother_speed_err_p50_kmh",
        "smoother_speed_err_p99_kmh",
        "smoother_pos_cover_2sd",
        "smoother_speed_cover_2sd",
        "restart_share",
        "restart_speed_err_p99_kmh",
    )
    if not recs:
        return dict.fromkeys(keys, float("nan"))

    def cat(key: str) -> np.ndarray:
        return np.concatenate([np.asarray(r[key]) for r in recs])

    kmh = cat("fu_kmh")
    sel = np.isfinite(cat("fu_pos_err_m"))
    if band is not None:
        lo, hi = band
        top = hi if hi < max(b[1] for b in SPEED_BANDS_KMH.values()) else np.inf
        sel &= (kmh >= lo) & (kmh < top)
    rw = cat("fu_restart") & sel
    ok = sel & ~rw
    at = cat("fu_at_joint")
    pe, ve = cat("fu_pos_err_m"), cat("fu_speed_err_kmh")
    ps, vs = cat("fu_pos_std_m"), cat("fu_speed_std_kmh")
    spe, sve = cat("fu_sm_pos_err_m"), cat("fu_sm_speed_err_kmh")
    sps, svs = cat("fu_sm_pos_std_m"), cat("fu_sm_speed_std_kmh")
    sm_ok = sel & np.isfinite(spe)

    def cover(e: np.ndarray, sd: np.ndarray, m: np.ndarray) -> float:
        return float(np.mean(np.abs(e[m]) <= 2 * sd[m])) if m.any() else float("nan")

    vals = (
        _q(pe[ok], 99),
        _q(ve[ok], 50),
        _q(ve[ok], 99),
        _q(ve[ok & at], 50),
        _q(ve[ok & at], 99),
        _q(ve[ok & ~at], 50),
        _q(ve[ok & ~at], 99),
        cover(pe, ps, ok),
        cover(ve, vs, ok),
        _q(spe[sm_ok], 99),
        _q(sve[sm_ok], 50),
        _q(sve[sm_ok], 99),
        cover(spe, sps, sm_ok),
        cover(sve, svs, sm_ok),
        float(rw.sum() / sel.sum()) if sel.any() else float("nan"),
        _q(ve[rw], 99),
    )
    return dict(zip(keys, vals, strict=True))


def aggregate(
    results: list[tuple[Case, dict[str, dict[str, Any]]]], band: tuple[float, float] | None = None
) -> dict[str, dict[str, Any]]:
    """Per chain: :func:`case_metrics` over all results, plus alarms on healthy probes,
    cases, compute seconds and the worst case (largest speed error)."""
    table: dict[str, dict[str, Any]] = {}
    if not results:
        return table
    for alg in results[0][1]:
        recs = [r[alg] for _, r in results]
        m = case_metrics(recs, band)
        healthy = [r[alg] for c, r in results if not c.has_probe_faults]
        m["alarms_healthy_probes"] = int(case_metrics(healthy, band)["alarms"]) if healthy else 0
        m["cases"] = len(recs)
        m["seconds"] = float(sum(r["seconds"] for r in recs))
        worst = max(
            results, key=lambda cr: np.nan_to_num(_q(cr[1][alg]["ev_speed_err_kmh"], 100), nan=-1.0)
        )
        m["worst_case"] = worst[0].name
        table[alg] = m
    return table


def by_group(
    results: list[tuple[Case, dict[str, dict[str, Any]]]], key: str
) -> dict[str, dict[str, dict[str, Any]]]:
    """:func:`aggregate` per ``"motion"``, ``"condition"`` or true-speed ``"band"`` (events
    and crossings binned by the true speed at the joint)."""
    if key == "band":
        return {
            f"{lo:g}-{hi:g} km/h": aggregate(results, (lo, hi))
            for lo, hi in SPEED_BANDS_KMH.values()
        }
    order = MOTIONS if key == "motion" else tuple(CONDITIONS)
    groups: dict[str, list[tuple[Case, dict[str, dict[str, Any]]]]] = {}
    for case, res in results:
        groups.setdefault(str(getattr(case, key)), []).append((case, res))
    return {g: aggregate(groups[g]) for g in order if g in groups}
