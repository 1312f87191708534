"""Where the lsq speed error of the randomised short-stator suites comes from.

Each case of :mod:`random_shortstator` is run twice through lsq + map:

- as the product runs (the lags learned online by
  :class:`~maglev_spd.shortstator.probe_model.ProbeTimingModel`);
- with the probes' true centroid delays (the simulator's lags through
  :func:`~maglev_spd.shortstator.probe_model.lag_delay_s`) in place of the learned ones.

Per event, ``lag part = |v − v_true_lags|`` is the error the lag estimate adds and
``rest = |v_true_lags − v_true|`` the error left with the lags known (timing noise, bump
shape, acceleration). Events are split by whether the timing model had learned every
usable probe's lag (three passages of its own) when the passage was estimated, and cases
by whether the model ever assigned a panel length to an interval (panel sets whose lengths
it cannot tell apart never do). Printed: p50/p99 by band of true speed for each part and
split, and how many of the worst 1 % of events fall in each split.

Usage: ``python bench/speed_breakdown_shortstator.py [--suite random] [--n N] [--seeds ...]``
"""

from __future__ import annotations

import argparse
from typing import Any

import numpy as np

from maglev_spd.evaluation.contract_shortstator import SPEED_BANDS_KMH
from maglev_spd.shortstator import probe_model, speed_lsq
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.shortstator import simulate_shortstator
from random_shortstator import SUITES, draw_case

_ORACLE: dict[str, Any] = {"lags": None}
_LEARNED: dict[float, int] = {}
_ASSIGNED: dict[str, int] = {"n": 0}

_lags_s = probe_model.ProbeTimingModel.lags_s
_estimate = speed_lsq.LsqSpeedEstimator._estimate
_interval = probe_model.ProbeTimingModel._interval


def _oracle_lags(self: probe_model.ProbeTimingModel) -> np.ndarray:
    lags = _ORACLE["lags"]
    return _lags_s(self) if lags is None else lags.copy()


def _recording_estimate(self: Any, g: Any, have: Any, reason: Any, direction: Any) -> Any:
    n = self.timing.n_updates
    out = _estimate(self, g, have, reason, direction)
    _LEARNED[round(float(out[1]), 7)] = n
    return out


def _counting_interval(self: Any, *a: Any) -> Any:
    out = _interval(self, *a)
    if out is not None:
        _ASSIGNED["n"] += 1
    return out


probe_model.ProbeTimingModel.lags_s = _oracle_lags  # type: ignore[method-assign]
speed_lsq.LsqSpeedEstimator._estimate = _recording_estimate  # type: ignore[method-assign]
probe_model.ProbeTimingModel._interval = _counting_interval  # type: ignore[method-assign]


def run_case(seed: int) -> dict[str, Any]:
    vehicle, line, sc, truth_faults = draw_case(seed)
    sim = simulate_shortstator(vehicle, line, sc)
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    v0 = float(c["truth_speed_mps"][0])
    start = dict(
        initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=0.0 if v0 == 0.0 else None,
    )
    fs = vehicle.gap_sensor.sample_rate_hz
    delay = np.array(probe_model.lag_delay_s(list(sc.sensor.lag_s), fs))  # type: ignore[union-attr]
    runs = {}
    for mode, lags in (("product", None), ("true lags", delay - delay.mean())):
        _ORACLE["lags"] = lags
        _LEARNED.clear()
        _ASSIGNED["n"] = 0
        ev = analyze_gaps(c["t"], chans, vehicle, line, joint_map=sim.joints, speed="lsq", **start)
        learned = np.array([_LEARNED.get(round(float(t), 7), -1) for t in ev["t"]])
        runs[mode] = (ev, learned, _ASSIGNED["n"])
    _ORACLE["lags"] = None
    ev, learned, assigned = runs["product"]
    ev2 = runs["true lags"][0]
    vt = np.interp(ev["t"], c["t"], c["truth_speed_mps"])
    same = len(ev2["t"]) == len(ev["t"]) and np.allclose(ev2["t"], ev["t"], atol=1e-3)
    v2 = np.asarray(ev2["speed_mps"]) if same else np.full(len(ev["t"]), np.nan)
    return {
        "seed": seed,
        "faulty": bool(truth_faults),
        "true_kmh": np.abs(vt) * 3.6,
        "err": np.abs(ev["speed_mps"] - vt) * 3.6,
        "lag_part": np.abs(ev["speed_mps"] - v2) * 3.6,
        "rest": np.abs(v2 - vt) * 3.6,
        "learned": learned >= 3,
        "assigned": assigned,
        "span_mm": vehicle.gap_sensor.probe_offsets_mm[-1],
        "lengths": line.shortstator.panel_lengths_m,
    }


def _p(x: np.ndarray, q: float) -> str:
    x = x[np.isfinite(x)]
    return f"{np.percentile(x, q):.3f}" if len(x) else "  -  "


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", choices=sorted(SUITES), default="random")
    ap.add_argument("--n", type=int, default=None)
    ap.add_argument("--seeds", type=int, nargs="*", default=None)
    args = ap.parse_args()
    seeds = args.seeds or list(SUITES[args.suite])[: args.n]
    cases = []
    for s in seeds:
        r = run_case(s)
        cases.append(r)
        top = float(np.nanmax(r["err"])) if len(r["err"]) else float("nan")
        print(
            f"seed {s} span {r['span_mm']:.0f} mm lengths {r['lengths']} faulty {r['faulty']}:"
            f" p99 {_p(r['err'], 99)} (true lags {_p(r['rest'], 99)}), max {top:.3f} km/h;"
            f" intervals assigned {r['assigned']}; events before lags learned "
            f"{int((~r['learned']).sum())}/{len(r['learned'])}",
            flush=True,
        )
    for label, sel in (("healthy", False), ("one faulty", True)):
        cs = [c for c in cases if c["faulty"] == sel]
        if not cs:
            continue
        cat = {
            k: np.concatenate([c[k] for c in cs])
            for k in ("true_kmh", "err", "lag_part", "rest", "learned")
        }
        never = np.concatenate([np.full(len(c["err"]), c["assigned"] == 0) for c in cs])
        print(f"-- {label}: {len(cs)} cases")
        for lo, hi in SPEED_BANDS_KMH:
            b = (cat["true_kmh"] >= lo) & (cat["true_kmh"] < hi)
            e, lp, r, ln = cat["err"][b], cat["lag_part"][b], cat["rest"][b], cat["learned"][b]
            nv = never[b]
            thr = np.nanpercentile(e, 99) if np.isfinite(e).any() else np.nan
            worst = e >= thr
            print(
                f"   {lo:g}-{hi:g} km/h ({len(e)} events): product p50/p99 {_p(e, 50)}/{_p(e, 99)};"
                f" true lags p50/p99 {_p(r, 50)}/{_p(r, 99)}; lag part p99 {_p(lp, 99)}"
                f" (lags learned {_p(lp[ln], 99)}, not yet {_p(lp[~ln], 99)}, "
                f"never-assigned cases {_p(lp[nv], 99)}); worst 1 %: {int(worst.sum())} events,"
                f" {int((worst & ~ln).sum())} before lags learned, {int((worst & nv).sum())} in"
                f" never-assigned cases, {int((worst & (lp > r)).sum())} with lag part > rest"
            )


if __name__ == "__main__":
    main()
