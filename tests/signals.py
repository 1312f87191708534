"""Synthetic two-sensor signals with known answers, shared by the long-stator tests; the
exact joint crossings of motion profiles over a line of panels, shared by the positioner
tests; and the seeded short-stator train run that the fusion tests share."""

import functools

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator


def split(true: np.ndarray, modulus: int = 65536) -> tuple[np.ndarray, np.ndarray]:
    count = np.floor(true / 60.0).astype(np.int64)
    return true - 60.0 * count, np.mod(count, modulus)


def two_sensors(
    n: int = 1200,
    slope: float = 1.5,
    loss_at: tuple[int, int] = (300, 700),
    start: float = 60.0 * 65530,
):
    """Sensor 1 loses a count at loss_at[0], sensor 2 at loss_at[1] (3 periods behind)."""
    true = start + slope * np.arange(n)
    p1, n1 = split(true)
    p2, n2 = split(true - 180.0)
    n1 = n1.copy()
    n2 = n2.copy()
    step = -1 if slope > 0 else 1
    n1[loss_at[0] :] += step
    n2[loss_at[1] :] += step
    return true, np.mod(n1, 65536), p1, np.mod(n2, 65536), p2


#: 12 m panels with one 9 m and one 6 m closure panel: the two patterns of the 16.6 km
#: service run (``bench/compare_shortstator.py --only line``) that gave wrong joint ids
PANEL_LENGTHS_M = [12.0] * 14 + [9.0] + [12.0] * 6 + [6.0] + [12.0] * 5
JOINTS_M = tuple(float(x) for x in np.cumsum(PANEL_LENGTHS_M))


def profile_crossings(phases, x0, v0, missed, step_s=1e-3, positions_m=JOINTS_M):
    """Events (t, v, true index into ``positions_m``, default :data:`JOINTS_M`) of a
    profile ``[(duration_s, accel_mps2), ...]`` starting at ``x0`` [m] with ``v0`` [m/s];
    indices in ``missed`` give none."""
    t, x, v = [0.0], [x0], [v0]
    for dur, a in phases:
        n = max(round(dur / step_s), 1)
        h = dur / n
        for _ in range(n):
            x.append(x[-1] + v[-1] * h + 0.5 * a * h * h)
            v.append(v[-1] + a * h)
            t.append(t[-1] + h)
    ts, xs, vs = np.array(t), np.array(x), np.array(v)
    ev = []
    for k, jp in enumerate(positions_m):
        d = xs - jp
        for i in np.flatnonzero(np.sign(d[:-1]) * np.sign(d[1:]) < 0):
            f = d[i] / (d[i] - d[i + 1])
            if k not in missed:
                ev.append((ts[i] + f * step_s, vs[i] + f * (vs[i + 1] - vs[i]), k))
    ev.sort()
    return tuple(np.array([e[i] for e in ev]) for i in range(3))


def unseen_stop_stream():
    """Crawling at 2.3 m/s; joint 2 (36 m) missed; braking at 1 m/s² to a stop 7 m past it,
    3 s standing, away at 0.8 m/s²: 12 m (an unseen stop) or 24 m (a missed joint) to the
    next event fit equally; only the 9 m panel (joint 14) tells. ``(t, v, joint, v0)``."""
    v0 = 2.323
    brake_at = 36.0 + 6.96 - v0**2 / 2
    phases = [(brake_at / v0, 0.0), (v0, -1.0), (3.0, 0.0), (15.0, 0.8), (20.0, 0.0)]
    return (*profile_crossings(phases, 0.0, v0, missed={2}), v0)


def reversal_after_missed_stream():
    """Crawling at 3.7 m/s; joint 3 (48 m) missed; braking from 0.17 s before joint 4, a
    stop just past it, back at 0.8 m/s²: the trapezoid misses 60 m by 0.5 m, and a dip
    unseen between 36 m and 48 m would explain the event as the missed joint.
    ``(t, v, joint, v0)``."""
    v0 = 3.665
    phases = [(60.0 / v0 - 0.17, 0.0), (v0, -1.0), (3.0, 0.0), (v0 / 0.8, -0.8), (40.0, 0.0)]
    return (*profile_crossings(phases, 0.0, v0, missed={3}), v0)


def map_events(sim, vehicle, line):
    """The default chain's joint events of a simulated run, with its joint map, started at
    the truth's first position and speed."""
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    return analyze_gaps(
        c["t"],
        chans,
        vehicle,
        line,
        initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=float(c["truth_speed_mps"][0]),
        joint_map=sim.joints,
    )


@functools.cache
def stop_and_go_train():
    """10 levitation points, stop-and-go at 20 km/h over 80 m (seed 31), through the
    default chain with the joint map: ``(sim, events, fusion inputs)`` — simulated once per
    test process."""
    v, ln = VehicleConfig(), LineConfig()
    pts = [1, 2, 5, 6, 11, 12, 19, 20, 29, 30]
    sc = ShortStatorScenario(
        motion="stop-and-go", speed_kmh=20.0, distance_m=80.0, points=pts, seed=31
    )
    sim = simulate_shortstator(v, ln, sc)
    ev = map_events(sim, v, ln)
    ins = (ev["t"], ev["t_emit"], ev["point"], ev["position_m"], ev["speed_mps"], ev["accel_mps2"])
    return sim, ev, ins
