"""Score short-stator joint events against the simulator's truth.

An event of point ``p`` at time ``t`` is matched to the joint of the point's rail side
nearest to where probe 1 truly was at ``t`` (``truth_position_m(t) − offset_m``), within
``match_tol_m``. Expected joints are those probe 1 *and* the last probe of the point fully
passed during the recording. Joint recall = matched expected (point, joint) pairs /
expected; precision = events matched to a distinct expected joint / events.

Examples
--------
>>> import numpy as np
>>> from maglev_spd.config import VehicleConfig, LineConfig
>>> from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator
>>> from maglev_spd.shortstator.pipeline import analyze_gaps
>>> v, l = VehicleConfig(), LineConfig()
>>> sim = simulate_shortstator(v, l, ShortStatorScenario(speed_kmh=36, distance_m=40,
...                                                       points=[1]))
>>> c = sim.recording.columns
>>> ev = analyze_gaps(c["t"], {1: [c[f"point1_gap{j}"] for j in range(1, 5)]}, v, l,
...                   initial_position_m=60.0)
>>> m = evaluate_gaps(ev, c, sim.joints, v)
>>> m["recall"], m["precision"]
(1.0, 1.0)
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from maglev_spd.config import VehicleConfig

__all__ = ["evaluate_gaps", "expected_joints", "match_events"]


def match_events(
    events: Mapping[str, np.ndarray],
    columns: Mapping[str, np.ndarray],
    joints: Mapping[str, np.ndarray],
    vehicle: VehicleConfig,
    match_tol_m: float = 0.5,
) -> dict[str, np.ndarray]:
    """Per event: matched joint index (−1 if none) and the truth at the event time."""
    t = np.asarray(columns["t"], dtype=np.float64)
    xt = np.asarray(columns["truth_position_m"], dtype=np.float64)
    vt = np.asarray(columns["truth_speed_mps"], dtype=np.float64)
    et = np.asarray(events["t"], dtype=np.float64)
    n = len(et)
    matched = np.full(n, -1, dtype=np.int64)
    tv = np.interp(et, t, vt) if n else np.zeros(0)
    tx = np.interp(et, t, xt) if n else np.zeros(0)
    width = np.full(n, np.nan)
    step = np.full(n, np.nan)
    jpos_all = np.asarray(joints["position_m"], dtype=np.float64)
    jside = np.asarray(joints["side"]).astype(int)
    jid = np.asarray(joints["joint"], dtype=np.int64)
    for i in range(n):
        lp = vehicle.levitation_points[int(events["point"][i]) - 1]
        side = 0 if lp.side == "left" else 1
        sel = np.flatnonzero(jside == side)
        if len(sel) == 0 or not np.isfinite(et[i]):
            continue
        x1 = tx[i] - lp.offset_m
        k = sel[np.argmin(np.abs(jpos_all[sel] - x1))]
        if abs(jpos_all[k] - x1) <= match_tol_m:
            matched[i] = jid[k]
            width[i] = joints["width_mm"][k]
            step[i] = joints["step_mm"][k]
    return {
        "joint_true": matched,
        "truth_speed_mps": tv,
        "truth_position_m": tx,
        "truth_width_mm": width,
        "truth_step_mm": step,
    }


def expected_joints(
    columns: Mapping[str, np.ndarray],
    joints: Mapping[str, np.ndarray],
    vehicle: VehicleConfig,
    points: list[int],
) -> set[tuple[int, int]]:
    """The (point, joint id) pairs the points truly crossed: their probe 1, at
    ``truth_position_m − offset_m``, and their last probe both passed the joint of their
    side (either direction), with a margin of ``span + 50 mm`` at both ends of the travel."""
    xt = np.asarray(columns["truth_position_m"], dtype=np.float64)
    span = vehicle.gap_sensor.probe_offsets_mm[-1] - vehicle.gap_sensor.probe_offsets_mm[0]
    out = set()
    for p in points:
        lp = vehicle.levitation_points[p - 1]
        side = 0 if lp.side == "left" else 1
        x1 = xt - lp.offset_m
        lo, hi = x1.min(), x1.max()
        margin = span / 1000.0 + 0.05
        for jp, s, jid in zip(joints["position_m"], joints["side"], joints["joint"], strict=True):
            # probe 1 and the last probe both passed the joint (either direction)
            if int(s) == side and lo + margin < jp < hi - margin:
                out.add((p, int(jid)))
    return out


def _stats(err: np.ndarray) -> dict[str, float]:
    e = np.abs(err[np.isfinite(err)])
    if len(e) == 0:
        return {"median": float("nan"), "p99": float("nan"), "max": float("nan"), "n": 0}
    return {
        "median": float(np.median(e)),
        "p99": float(np.percentile(e, 99)),
        "max": float(e.max()),
        "n": len(e),
    }


def evaluate_gaps(
    events: Mapping[str, np.ndarray],
    columns: Mapping[str, np.ndarray],
    joints: Mapping[str, np.ndarray],
    vehicle: VehicleConfig,
    points: list[int] | None = None,
    match_tol_m: float = 0.5,
) -> dict[str, Any]:
    """Headline metrics of joint events against truth (see module docstring).

    Returns recall, precision, speed error (km/h and % of |true speed|, median/p99/max over
    events with a speed), position error [m] (median/p99/max, final), width and step error
    [mm], and counts of ok / degraded / fault events.
    """
    if points is None:
        points = sorted({int(p) for p in events["point"]}) if len(events["point"]) else []
    m = match_events(events, columns, joints, vehicle, match_tol_m)
    exp = expected_joints(columns, joints, vehicle, points)
    pairs = {
        (int(p), int(j)) for p, j in zip(events["point"], m["joint_true"], strict=True) if j >= 0
    }
    hit = exp & pairs
    n_ev = len(events["t"])
    distinct = len({pj for pj in pairs if pj in exp})
    speed = np.asarray(events["speed_mps"], dtype=np.float64)
    err_kmh = (speed - m["truth_speed_mps"]) * 3.6
    moving = np.abs(m["truth_speed_mps"]) > 0.05
    err_pct = np.where(
        moving,
        100.0
        * (speed - m["truth_speed_mps"])
        / np.where(moving, np.abs(m["truth_speed_mps"]), 1.0),
        np.nan,
    )
    pos_err = np.asarray(events["position_m"], dtype=np.float64) - m["truth_position_m"]
    status = np.asarray(events["status"]).astype(str)
    ok = np.char.startswith(status, "ok")
    fault = np.char.startswith(status, "fault")
    final = float(pos_err[np.argmax(events["t"])]) if n_ev else float("nan")
    return {
        "events": n_ev,
        "expected_joints": len(exp),
        "recall": len(hit) / len(exp) if exp else float("nan"),
        "precision": distinct / n_ev if n_ev else float("nan"),
        "speed_err_kmh": _stats(err_kmh),
        "speed_err_pct": _stats(err_pct),
        "position_err_m": {**_stats(pos_err), "final": final},
        "width_err_mm": _stats(np.asarray(events["width_mm"], dtype=float) - m["truth_width_mm"]),
        "step_err_mm": _stats(np.asarray(events["step_mm"], dtype=float) - m["truth_step_mm"]),
        "status_ok": int(ok.sum()),
        "status_degraded": int(n_ev - ok.sum() - fault.sum()),
        "status_fault": int(fault.sum()),
    }
