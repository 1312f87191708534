"""What limits the fused track between joint events: the filter's state, or the motion the
events have not yet told of?

Run: PYTHONPATH=src python bench/fusion_oracle.py [--only "stop-and-go 8,accelerate to 60"]
[--json FILE]

For each 10-point fusion run of ``bench/compare_shortstator.py --only fusion`` (same seeded
recordings and ``lsq+map`` events, the events' acceleration and speed levers) the track is
computed block by block, one block per 200 Hz output sample, and after every block the
filter's state (the last update, at ``t0``) is read with ``snapshot()``. Two predictions of
the sample at ``t`` from that state:

* ``filter``: the track as output (constant acceleration from ``t0``, stopping);
* ``oracle input``: the same state extrapolated with the *true* motion since ``t0``,
  ``x0 + v0·s + (X(t) − X(t0) − V(t0)·s)``, ``s = t − t0`` — a causal predictor that knew
  the train's future acceleration (its control input) but nothing more about its state.

Scored like ``compare_shortstator.fusion_row``: position p99 outside the restart windows.
The longest gaps between events below 3 m/s are listed for the runs asked for, with the
state's speed and acceleration at their start: the evidence that two gaps no causal input
tells apart end differently.
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

from compare_shortstator import FUSION_RUNS, V, _events, _pct, fusion_sim
from maglev_spd.evaluation.suite_shortstator import restart_windows
from maglev_spd.shortstator.fusion import TrainFusion, event_inputs


def oracle_row(sim: Any, n_gaps: int = 0) -> dict[str, Any]:
    """Filter and oracle-input position p99 of one run (see the module docstring)."""
    ev = _events(sim, "lsq", "map", with_map=True)
    c = sim.recording.columns
    t = np.asarray(c["t"], dtype=np.float64)
    xt_all = np.asarray(c["truth_position_m"])
    vt_all = np.asarray(c["truth_speed_mps"])
    f = TrainFusion(output_rate_hz=200.0, n_points=len(V.levitation_points))
    ins = event_inputs(ev, V.gap_sensor.probe_offsets_mm)
    whole = f.process(t, *ins)
    f.reset()
    # one block per output sample: it ends at the sample (t·200 an integer)
    ends = np.flatnonzero(np.abs(t * 200.0 - np.round(t * 200.0)) < 1e-6)
    ends = np.r_[ends[ends > 0], len(t) - 1]
    tg, xf, x0s, v0s, t0s = [], [], [], [], []
    lo = 0
    te = np.asarray(ev["t_emit"])
    for hi in np.unique(ends) + 1:
        s = (te > (t[lo - 1] if lo else -np.inf)) & (te <= t[hi - 1])
        part = f.process(t[lo:hi], *[a[s] if a is not None else None for a in ins])
        snap = f.snapshot()
        for k in range(len(part["t"])):
            tg.append(part["t"][k])
            xf.append(part["position_m"][k])
            x0s.append(snap["x"][0])
            v0s.append(snap["x"][1])
            t0s.append(snap["misc"][0])
        lo = hi
    g = np.array(tg)
    xfa = np.array(xf)
    # chunked == whole: the block-by-block track is the track
    np.testing.assert_array_equal(xfa, whole["position_m"])
    x0, v0, t0 = np.array(x0s), np.array(v0s), np.array(t0s)
    ok = np.isfinite(xfa)
    xg = np.interp(g, t, xt_all)
    sgap = g - t0
    x_or = x0 + v0 * sgap + (xg - np.interp(t0, t, xt_all) - np.interp(t0, t, vt_all) * sgap)
    rw = restart_windows(g[ok], t, vt_all, ev["t"], ev["t_emit"])
    o = ~rw
    out: dict[str, Any] = {
        "filter_position_p99_m": _pct((xfa - xg)[ok][o], 99),
        "oracle_input_position_p99_m": _pct((x_or - xg)[ok][o], 99),
    }
    if n_gaps:
        # the longest stretches without an update while the state is below 3 m/s
        starts = np.flatnonzero(np.diff(t0[ok]) > 0) + 1
        gaps = []
        for a, b in zip(np.r_[0, starts], np.r_[starts, ok.sum()], strict=True):
            i = np.flatnonzero(ok)[a]
            if 0 < abs(v0[i]) < 3.0:
                j = np.flatnonzero(ok)[b - 1]
                err = (xfa - xg)[j]
                gaps.append((g[j] - t0[i], t0[i], v0[i], f_accel(whole, g[i]), g[j], err))
        gaps.sort(reverse=True)
        out["longest_gaps"] = [
            {
                "update_t_s": round(float(t0_), 3),
                "speed_mps": round(float(v_), 3),
                "accel_mps2": round(float(a_), 3),
                "next_update_s": round(float(tn), 3),
                "gap_s": round(float(d), 3),
                "true_accel_at_next_mps2": round(
                    float(np.interp(tn, t, np.gradient(vt_all, t))), 3
                ),
                "position_error_before_next_m": round(float(e), 3),
            }
            for d, t0_, v_, a_, tn, e in gaps[:n_gaps]
        ]
    return out


def f_accel(track: dict[str, np.ndarray], tg: float) -> float:
    """The track's acceleration at output time ``tg``."""
    return float(np.interp(tg, track["t"], track["accel_mps2"]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--only", default="", help="comma-separated run names (default all)")
    ap.add_argument("--gaps", type=int, default=3, help="longest low-speed gaps to list")
    ap.add_argument("--json", default=None)
    args = ap.parse_args()
    names = [n for n, _ in FUSION_RUNS]
    if args.only:
        names = [n for n in names if n in set(args.only.split(","))]
    res = {}
    for name in names:
        res[name] = oracle_row(fusion_sim(name), args.gaps)
        print(json.dumps({name: res[name]}), flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()
