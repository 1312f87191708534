"""TrainFusion's speed-lever measurement model ``z_v = v + ℓ·a/v``: the line fit's speed
refers to the probes' centroid, ``ℓ`` behind probe 1 (the event time), which crosses after
probe 1 going forwards and before it going backwards."""

from __future__ import annotations

import numpy as np

from maglev_spd.shortstator.fusion import TrainFusion

FS = 1000.0
LEVER_M = 0.12  # the default probes' centroid (0, 80, 160, 240 mm)


def _speeding_up(direction: float, seed: int = 3):
    """From 3.5 to 7 m/s at 0.8 m/s² (``direction`` −1: backwards), events every 0.35–0.6 m
    whose speed is the centroid's, ``v(t + ℓ/v)``, and no acceleration fit (above 3.5 m/s
    the pipeline gives none)."""
    rng = np.random.default_rng(seed)
    t = np.arange(round(6.0 * FS)) / FS
    v = np.minimum(3.5 + 0.8 * t, 7.0)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1])) / FS])
    cross = np.cumsum(rng.uniform(0.35, 0.6, 200))
    cross = cross[cross < x[-1] - 1.0]
    te = np.interp(cross, x, t)
    # the centroid crosses LEVER_M/|v| after probe 1 going forwards, before it backwards
    ve = np.interp(te + direction * LEVER_M / np.interp(te, t, v), t, v)
    ev = (
        te,
        te + 0.05,
        np.arange(len(te)) % 4 + 1,
        direction * cross,
        direction * ve,
        np.full(len(te), np.nan),
    )
    return t, direction * x, direction * v, ev


def _track(direction: float):
    t, x, v, ev = _speeding_up(direction)
    tr = TrainFusion(event_delay_s=0.0, speed_lever_m=LEVER_M).process(t, *ev)
    return t, x, v, tr


def test_backwards_speed_up_is_tracked_as_well_as_forwards():
    for direction in (1.0, -1.0):
        t, x, v, tr = _track(direction)
        ok = np.isfinite(tr["speed_mps"]) & (tr["t"] > 0.5)
        tt = tr["t"][ok]
        acc = direction * 0.8 * (tt < 4.375)
        # the lever-corrected speed leaves no bias: 0.8 m/s² acceleration, cm-level track
        # (the former |v| rule read a backwards speed-up's centroid speed as 2ℓa/v too slow)
        assert np.percentile(np.abs(tr["accel_mps2"][ok] - acc), 50) < 0.05
        assert np.percentile(np.abs(tr["speed_mps"][ok] - np.interp(tt, t, v)), 50) < 0.005
        assert np.percentile(np.abs(tr["position_m"][ok] - np.interp(tt, t, x)), 99) < 0.01
