"""TrainFusion's speed-lever measurement model ``z_v = v + ℓ·a/v``: the line fit's speed
refers to the probes' centroid, ``ℓ`` behind probe 1 (the event time), which crosses after
probe 1 going forwards and before it going backwards."""

from __future__ import annotations

import numpy as np

from maglev_spd.config import VehicleConfig
from maglev_spd.shortstator.fusion import TrainFusion, speed_levers

FS = 1000.0
LEVER_M = 0.12  # the default probes' centroid (0, 80, 160, 240 mm)


def _speeding_up(direction: float, seed: int = 3, lever_m: float = LEVER_M):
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
    ve = np.interp(te + direction * lever_m / np.interp(te, t, v), t, v)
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
        # (with ℓ·a/|v| instead, a backwards speed-up's centroid speed reads 2ℓa/v too slow)
        assert np.percentile(np.abs(tr["accel_mps2"][ok] - acc), 50) < 0.05
        assert np.percentile(np.abs(tr["speed_mps"][ok] - np.interp(tt, t, v)), 50) < 0.005
        assert np.percentile(np.abs(tr["position_m"][ok] - np.interp(tt, t, x)), 99) < 0.01


def test_speed_levers_are_the_centroids_of_the_probes_used():
    offs = VehicleConfig().gap_sensor.probe_offsets_mm
    lv = speed_levers(np.array(["1-2-3-4", "1-2", "3-4", "2-3-4", "", "5", "x"]), offs)
    np.testing.assert_allclose(lv[:4], [0.12, 0.04, 0.2, 0.16], atol=1e-12)
    assert np.isnan(lv[4:]).all()


def test_each_events_lever_from_the_probes_it_used():
    # probes 1 and 2 faulty: the speed is fitted on probes 3-4, whose centroid is 0.2 m
    # behind probe 1, not the four probes' 0.12 m
    t, _x, _v, ev = _speeding_up(1.0, lever_m=0.2)
    lv = speed_levers(np.full(len(ev[0]), "3-4"), VehicleConfig().gap_sensor.probe_offsets_mm)
    errs = []
    for levers in (lv, None):
        tr = TrainFusion(event_delay_s=0.0, speed_lever_m=LEVER_M).process(t, *ev, None, levers)
        ok = np.isfinite(tr["speed_mps"]) & (tr["t"] > 0.5)
        acc = 0.8 * (tr["t"][ok] < 4.375)
        errs.append(np.percentile(np.abs(tr["accel_mps2"][ok] - acc), 50))
    assert errs[0] < 0.01  # each event's own lever: no bias
    assert errs[1] > 0.03  # one lever for all (0.12 m): the 3-4 events' speeds read biased
