"""Where the fused track's error comes from in a short-stator suite's sparse runs
(2–4 points): every scored sample (50 Hz, outside restart windows, as
``suite_shortstator._score_fusion``) labelled by regime, with the share of the samples
above 0.05 m and 0.5 m, the p99 without each regime and the ±2σ coverage in it.

Run: PYTHONPATH=src python bench/fusion_regimes.py --suite standard [--cache /tmp/fus]
     [--fusion '{"unseen_manoeuvre_accel_std_mps2": 0.0}']

The ``lsq+map`` events of every case are computed once and pickled under ``--cache``
(re-fusing is then seconds).
"""

from __future__ import annotations

import argparse
import json
import os
import pickle
from collections import Counter

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation import suite_shortstator as S
from maglev_spd.shortstator.fusion import TrainFusion, event_inputs
from maglev_spd.shortstator.pipeline import analyze_gaps

V, L = VehicleConfig(), LineConfig()
OFFS = V.gap_sensor.probe_offsets_mm


def cached(suite: str, cache: str) -> list[tuple[str, dict]]:
    os.makedirs(f"{cache}/{suite}", exist_ok=True)
    out = []
    for case in S.suite_cases(suite):
        p = f"{cache}/{suite}/{case.name.replace('/', '__')}.pkl"
        if not os.path.exists(p):
            sim = S.simulate_case(case, V, L)
            c = sim.recording.columns
            chans = {pt: [c[f"point{pt}_gap{j}"] for j in range(1, 5)] for pt in sim.points}
            ev = analyze_gaps(
                c["t"],
                chans,
                V,
                L,
                initial_position_m=float(c["truth_position_m"][0]),
                initial_speed_mps=float(c["truth_speed_mps"][0]),
                speed="lsq",
                position="map",
                joint_map=sim.joints,
            )
            keep = {k: np.asarray(c[k]) for k in ("t", "truth_position_m", "truth_speed_mps")}
            with open(p, "wb") as fh:
                pickle.dump(
                    {
                        "c": keep,
                        "ev": {k: np.asarray(v) for k, v in ev.items()},
                        "points": list(sim.points),
                        "joints": {k: np.asarray(v) for k, v in sim.joints.items()},
                    },
                    fh,
                )
        with open(p, "rb") as fh:
            out.append((case.name, pickle.load(fh)))
    return out


def fuse(d, **kw):
    ev, c = d["ev"], d["c"]
    f = TrainFusion(n_points=len(V.levitation_points), store_history=True, **kw)
    tr = f.process(c["t"], *event_inputs(ev, OFFS))
    step = 4
    grid = tr["t"][::step]
    tt = c["t"]
    xt = np.interp(grid, tt, c["truth_position_m"])
    vt = np.interp(grid, tt, c["truth_speed_mps"])
    rw = S.restart_windows(grid, tt, c["truth_speed_mps"], ev["t"], ev["t_emit"])
    near = S.near_events(grid, ev["t"])
    sm = f.smoothed(grid)
    return dict(
        grid=grid,
        pe=tr["position_m"][::step] - xt,
        ve=(tr["speed_mps"][::step] - vt) * 3.6,
        ps=tr["position_std_m"][::step],
        vs=tr["speed_std_mps"][::step] * 3.6,
        rw=rw,
        at=near,
        used=tr["used"],
        spe=sm["position_m"] - xt,
        sve=(sm["speed_mps"] - vt) * 3.6,
        sps=sm["position_std_m"],
        svs=sm["speed_std_mps"] * 3.6,
    )


def regimes(d, r):
    """Per sample: regime label and time since the last used event's emission."""
    ev, c = d["ev"], d["c"]
    grid = r["grid"]
    tt = c["t"]
    vtr = c["truth_speed_mps"]
    n = len(grid)
    used = r["used"] == 1
    evt = np.asarray(ev["t"], float)
    ete = np.asarray(ev["t_emit"], float)
    everr = np.asarray(ev["position_m"], float) - np.interp(evt, tt, c["truth_position_m"])
    # per sample: last accepted event emitted by the sample time
    o = np.argsort(ete, kind="stable")
    uo = o[used[o]]
    if len(uo) == 0:
        uo = np.zeros(1, dtype=np.int64)
        evt = np.r_[np.inf]
        ete = np.r_[np.inf]
        everr = np.r_[0.0]
    ke = np.searchsorted(ete[uo], grid, side="right") - 1
    has = ke >= 0
    last_t = np.where(has, evt[uo][np.maximum(ke, 0)], np.nan)
    since = grid - last_t
    n_used = np.where(has, ke + 1, 0)
    # any accepted slipped event (|err| > 1 m) within the last 5 accepted events
    slip_u = np.abs(everr[uo]) > 1.0
    cs = np.concatenate([[0], np.cumsum(slip_u)])
    recent_slip = has & ((cs[np.maximum(ke, 0) + 1] - cs[np.maximum(ke - 4, 0)]) > 0)
    # truth acceleration
    at = np.gradient(vtr, tt)
    stand = np.abs(vtr) < 1e-9
    # prefix counts on the truth samples
    cst = np.concatenate([[0], np.cumsum(stand)])
    k_s = np.clip(np.searchsorted(tt, grid, side="right"), 0, len(tt))
    k_l = np.clip(np.searchsorted(tt, np.nan_to_num(last_t, nan=tt[0]), side="left"), 0, len(tt))
    # next event (any, by time) after the sample
    et_sorted = np.sort(evt)
    kn = np.searchsorted(et_sorted, grid, side="right")
    next_t = np.where(kn < len(et_sorted), et_sorted[np.minimum(kn, len(et_sorted) - 1)], np.inf)
    # a stop between the last used event and the next event
    k_n = np.clip(np.searchsorted(tt, np.minimum(next_t, tt[-1]), side="right"), 0, len(tt))
    stop_in_gap = has & ((cst[k_n] - cst[k_l]) > 0)
    # acceleration change since the last event: compare truth accel at the last event and now
    a_last = np.interp(np.nan_to_num(last_t, nan=0), tt, at)
    a_now = np.interp(grid, tt, at)
    # max |a - a_last| over (last_t, t]
    da = np.zeros(n)
    for i in np.flatnonzero(has):
        seg = at[k_l[i] : k_s[i]]
        if len(seg):
            da[i] = max(abs(seg.max() - a_last[i]), abs(seg.min() - a_last[i]))
    # the truth's last acceleration change (the simulator steps it) before each sample
    chg_idx = np.flatnonzero(np.abs(np.diff(at)) > 0.3) + 1
    t_chg_all = tt[chg_idx] if len(chg_idx) else np.zeros(0)
    kc = np.searchsorted(t_chg_all, grid, side="right") - 1
    t_chg = np.where(kc >= 0, t_chg_all[np.maximum(kc, 0)] if len(t_chg_all) else -1e9, -1e9)
    # used events (by time) since the last change
    ut = np.sort(evt[uo])
    n_since_chg = np.searchsorted(ut, grid, side="right") - np.searchsorted(ut, t_chg, side="left")
    n_since_chg = np.where(has, np.minimum(n_since_chg, n_used), 0)
    unseen = has & (t_chg > last_t)
    vnow = np.interp(grid, tt, vtr)
    lab = np.full(n, "other", dtype=object)
    after_end = np.isinf(next_t)
    cond = [
        (recent_slip, "event map slip (own position > 1 m off)"),
        (~has | (n_used < 3), "start of run (< 3 events used)"),
        (stop_in_gap & ~after_end, "whole stop between two events"),
        (stop_in_gap & after_end, "braking to a stop after the last event"),
        (
            unseen & (np.abs(a_now) < 0.05) & (a_last * vnow > 0.3),
            "end of acceleration between events",
        ),
        (unseen & (a_now * vnow < -0.3), "braking begins between events"),
        (unseen, "other acceleration change between events"),
        (has & (n_since_chg <= 2) & (t_chg > -1e9), "settling: <= 2 events since a change"),
        (has & (since > 2.0), "steady motion, > 2 s since the last event"),
    ]
    done = np.zeros(n, bool)
    for m, name in cond:
        sel = m & ~done
        lab[sel] = name
        done |= sel
    return dict(
        lab=lab, since=since, n_used=n_used, after_end=after_end, next_t=next_t, last_t=last_t
    )


def q(x, p):
    x = np.abs(x[np.isfinite(x)])
    return float(np.percentile(x, p)) if len(x) else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--suite", default="standard")
    ap.add_argument("--cache", default="/tmp/fus")
    ap.add_argument("--fusion", default="{}", help="TrainFusion keywords (JSON)")
    args = ap.parse_args()
    kw = json.loads(args.fusion)
    PE, VE, PS, VS, LAB, AT, CASE = [], [], [], [], [], [], []
    for name, d in cached(args.suite, args.cache):
        r = fuse(d, **kw)
        g = regimes(d, r)
        sel = np.isfinite(r["pe"]) & ~r["rw"]
        for acc, key in ((PE, "pe"), (VE, "ve"), (PS, "ps"), (VS, "vs"), (AT, "at")):
            acc.append(r[key][sel])
        LAB.append(g["lab"][sel])
        CASE += [name] * int(sel.sum())
    pe, ve, ps, vs, lab, at = map(np.concatenate, (PE, VE, PS, VS, LAB, AT))
    case = np.array(CASE)
    ape = np.abs(pe)
    n05, n5 = int((ape > 0.05).sum()), int((ape > 0.5).sum())
    print(
        f"samples {len(pe)}, position p99 {q(pe, 99):.3f} m, speed p99 at / between joints "
        f"{q(ve[at], 99):.2f} / {q(ve[~at], 99):.2f} km/h, ±2σ {np.mean(ape <= 2 * ps):.3f} / "
        f"{np.mean(np.abs(ve) <= 2 * vs):.3f}; > 0.05 m {n05}, > 0.5 m {n5}"
    )
    print(
        "| regime | samples | > 0.05 m (share) | > 0.5 m (share) | p99 without [m] "
        "| ±2σ position / speed |"
    )
    print("|---|---|---|---|---|---|")
    for name in sorted(set(lab), key=lambda x: -(ape[lab == x] > 0.05).sum()):
        m = lab == name
        a, b = int((ape[m] > 0.05).sum()), int((ape[m] > 0.5).sum())
        print(
            f"| {name} | {m.sum()} | {a} ({a / max(n05, 1):.1%}) | {b} ({b / max(n5, 1):.1%}) | "
            f"{q(pe[~m], 99):.3f} | {np.mean(ape[m] <= 2 * ps[m]):.3f} / "
            f"{np.mean(np.abs(ve[m]) <= 2 * vs[m]):.3f} |"
        )
    print("\ncases with the most samples > 0.05 m:")
    for k, v in Counter(case[ape > 0.05]).most_common(10):
        m = case == k
        print(f"  {k}: {v} (max {ape[m].max():.2f} m) {dict(Counter(lab[m & (ape > 0.05)]))}")


if __name__ == "__main__":
    main()
