"""Synthetic two-sensor signals with known answers, shared by the long-stator tests; and
the seeded short-stator train run that the fusion tests share."""

import functools

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.shortstator.simulate import ShortStatorScenario, simulate_shortstator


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
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    ev = analyze_gaps(
        c["t"],
        chans,
        v,
        ln,
        initial_position_m=float(c["truth_position_m"][0]),
        initial_speed_mps=float(c["truth_speed_mps"][0]),
        joint_map=sim.joints,
    )
    ins = (ev["t"], ev["t_emit"], ev["point"], ev["position_m"], ev["speed_mps"], ev["accel_mps2"])
    return sim, ev, ins
