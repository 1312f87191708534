"""The simulator's opt-in sensor and line imperfections: drawn per recording, applied, and
absent by default."""

import numpy as np
import pytest

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import InputError
from maglev_spd.simulation.shortstator import (
    SensorImperfections,
    ShortStatorScenario,
    simulate_shortstator,
)

V, L = VehicleConfig(), LineConfig()


def _sim(**kw):
    sc = ShortStatorScenario(motion="constant", speed_kmh=36.0, distance_m=40.0, points=[1], **kw)
    return simulate_shortstator(V, L, sc)


def _imp(**kw):
    base = dict(lag_s=(80e-6,) * 4, gain=(1.0,) * 4, offset_mm=(0.0,) * 4)
    return SensorImperfections(**{**base, **kw})


def test_random_draws_stay_in_their_ranges():
    for seed in range(20):
        imp = SensorImperfections.random(np.random.default_rng(seed))
        assert all(50e-6 <= x <= 200e-6 for x in imp.lag_s)
        assert all(0.9 <= g <= 1.1 for g in imp.gain)
        assert all(abs(o) <= 1.5 for o in imp.offset_mm)
        assert imp.footprint in ("cylinder", "gaussian")
        assert imp.saturation_mm is None or 22.0 <= imp.saturation_mm <= 30.0


def test_offset_and_gain_move_the_baseline():
    plain = _sim(seed=1)
    moved = _sim(seed=1, sensor=_imp(gain=(1.0, 1.1, 1.0, 1.0), offset_mm=(1.0, 0, 0, 0)))
    c0, c1 = plain.recording.columns, moved.recording.columns
    d1 = np.median(c1["point1_gap1"] - c0["point1_gap1"])
    r2 = np.median(c1["point1_gap2"] / c0["point1_gap2"])
    assert d1 == pytest.approx(1.0, abs=0.05) and r2 == pytest.approx(1.1, abs=0.01)


@pytest.mark.parametrize("family", ["cylinder", "gaussian"])
def test_a_footprint_family_gives_a_bump_of_its_law(family):
    sim = _sim(seed=2, noise_mm=0.0, sensor=_imp(footprint=family, bump_base_mm=12.0))
    c = sim.recording.columns
    g = c["point1_gap1"].astype(float)
    base = np.median(g)
    # a 10 mm joint at 10 m/s: the law's 12 + 0·width + 4·(10/27.8) mm above the gap
    assert 10.0 < g.max() - base < 20.0


def test_saturation_clips_below_the_range():
    sim = _sim(seed=3, sensor=_imp(saturation_mm=18.0, bump_base_mm=14.0))
    assert sim.recording.columns["point1_gap1"].max() == pytest.approx(18.0, abs=0.01)


def test_stagger_and_laying_tolerance_shape_the_line():
    sim = _sim(seed=4, stagger_m=0.05, laying_tol_mm=4.0)
    j = sim.joints
    left = j["position_m"][j["side"] == 0]
    right = j["position_m"][j["side"] == 1]
    n = min(len(left), len(right)) - 1
    off = right[:n] - left[:n]
    # the right rail repeats the left's panels 50 mm behind, each rail's laying its own
    assert np.all(np.abs(off - 0.05) < 0.004 * np.sqrt(np.arange(1, n + 1)) * 3 + 1e-9)
    panels = np.diff(left)
    standard = np.asarray(L.shortstator.panel_lengths_m)
    miss = np.min(np.abs(panels[:, None] - standard[None, :]), axis=1)
    assert np.all(miss <= 0.004 + 1e-9) and miss.max() > 0.0005


def test_imperfections_must_fit_the_probes():
    with pytest.raises(InputError, match="for 3 probes, the gap sensor has 4"):
        _sim(sensor=SensorImperfections(lag_s=(1e-4,) * 3, gain=(1.0,) * 3, offset_mm=(0.0,) * 3))
