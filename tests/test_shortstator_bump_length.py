"""The least-squares speed stage withholds a speed whose probe timing no joint can give.

A joint's bump spans the footprint plus the joint's width along the rail (≤ 80 mm), so a
fitted speed that makes a probe's bump metres long did not time a joint crossing on that
probe. The seeded case (fresh seed 200 of the holdout grid): a drifting probe 3 of point 2
is marked faulty at 10.767 s; the healthy probes' median drops by 5 mm, which lifts probes
1 and 2 (probe 1 drifting too, below the mark) above the bump threshold for 0.56 s; their
centroids, 5.6 ms apart, gave −51 km/h at 20 km/h as an ``lsq`` speed, flagged only
``degraded``. Paper B's pair chain is unchanged (it reports the same speed).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import InputError
from maglev_spd.shortstator.speed import PairSpeedEstimator
from maglev_spd.shortstator.speed_lsq import LsqSpeedEstimator

V, L = VehicleConfig(), LineConfig()
X_M = np.array([0.0, 0.08, 0.16, 0.24])
#: the seeded case's two crossings of point 2 at t ≈ 11.07 s (probe, t_cross [s],
#: duration [s]), probe 3 marked faulty (fault mask bit 2), probe 4 without one
LEVEL_STEP_CROSSINGS = ((1, 11.07464, 0.5602), (2, 11.06901, 0.5884))


def _crossings(probes, t_cross, duration_s, mask=0):
    n = len(probes)
    z = np.zeros(n, dtype=np.int64)
    t = np.asarray(t_cross, dtype=np.float64)
    return [
        np.asarray(probes),
        t,
        np.full(n, 12.0),
        np.full(n, 1.5),
        np.asarray(duration_s, dtype=np.float64),
        z,
        np.full(n, mask, dtype=np.int64),
        t + np.asarray(duration_s) / 2,
        np.zeros(0),
        np.zeros(0, int),
        np.zeros(0, int),
        np.zeros(0),
    ]


def _level_step(est):
    probes, tc, dur = zip(*LEVEL_STEP_CROSSINGS, strict=True)
    ev = est.process(*_crossings(probes, tc, dur, mask=0b0100))
    return {k: np.concatenate([ev[k], v]) for k, v in est.flush().items()}


def test_a_speed_from_level_steps_is_withheld():
    ev = _level_step(LsqSpeedEstimator())
    assert len(ev["t"]) == 1
    assert math.isnan(ev["speed_mps"][0]) and math.isnan(ev["width_mm"][0])
    status = str(ev["status"][0])
    assert status.startswith("fault: ") and "speed withheld" in status
    assert "probe 2 bump too long" in status and "probe 3 marked faulty" in status
    # the fit it withheld, in numbers: probes 1-2 at -51 km/h, bumps 8.4 m long
    assert "probes 1-2: bump 8.4 m at -51 km/h" in status


def test_the_pair_baseline_is_unchanged_on_it():
    ev = _level_step(PairSpeedEstimator())
    assert ev["speed_mps"][0] * 3.6 == pytest.approx(-51.1, abs=0.1)
    assert str(ev["status"][0]).startswith("degraded: ")


@pytest.mark.parametrize("kmh", [2.0, 20.0, 100.0])
def test_real_bumps_keep_their_speed(kmh):
    v = kmh / 3.6
    dur = 0.07 / v  # a 30 mm joint under the 40 mm footprint: a 70 mm bump
    ev = LsqSpeedEstimator().process(*_crossings([1, 2, 3, 4], 1.0 + X_M / v, np.full(4, dur)))
    assert ev["speed_mps"][0] == pytest.approx(v, rel=1e-9) and ev["status"][0] == "ok"


def test_one_long_bump_is_rejected_and_the_others_fit():
    v = 10.0
    tc = 1.0 + X_M[:3] / v
    dur = np.array([0.007, 0.007, 0.007])
    dur[1] = 0.3  # probe 2's bump lasts 0.3 s (3 m at 10 m/s), its centroid in line
    ev = LsqSpeedEstimator().process(*_crossings([1, 2, 3], tc, dur, mask=0b1000))
    assert ev["speed_mps"][0] == pytest.approx(v, rel=1e-9)
    assert ev["status"][0] == "degraded: probe 2 bump too long; probe 4 marked faulty; probes 1-3"


def test_the_bump_limit_decides():
    v = 10.0
    dur = np.full(4, 0.03)  # 300 mm bumps at 10 m/s
    args = _crossings([1, 2, 3, 4], 1.0 + X_M / v, dur)
    assert math.isnan(LsqSpeedEstimator().process(*args)["speed_mps"][0])
    kept = LsqSpeedEstimator(max_bump_mm=400.0).process(*args)
    assert kept["speed_mps"][0] == pytest.approx(v, rel=1e-9)
    with pytest.raises(InputError, match="max_bump_mm"):
        LsqSpeedEstimator(max_bump_mm=0.0)


def test_the_seeded_case_times_the_drifting_probes_joint_right():
    """The recording itself (point 2 only; ≈ 2 s; probes 1 and 3 drift from 0.56 s and
    0.14 s). The level step no longer makes bumps: with two probes raised at once the
    crossing detector's reference is the quiet probes' (``joints.py``). The drift rule
    judges each probe from its own offset, so probe 3 is marked before the joint at
    11.31 s and probes 1, 2 and 4 time it right; both positioners place it within 0.5 m."""
    from maglev_spd.evaluation.suite_shortstator import parse_case, simulate_case
    from maglev_spd.shortstator.pipeline import analyze_gaps

    sim = simulate_case(parse_case("shortstator/accelerate/fault2/10-40/seed200"), V, L)
    c = sim.recording.columns
    chans = {2: [c[f"point2_gap{j}"] for j in range(1, 5)]}
    for position in ("snap", "map"):
        ev = analyze_gaps(
            c["t"],
            chans,
            V,
            L,
            initial_position_m=float(c["truth_position_m"][0]),
            initial_speed_mps=float(c["truth_speed_mps"][0]),
            position=position,
            joint_map=sim.joints if position == "map" else None,
        )
        truth_v = np.interp(ev["t"], c["t"], c["truth_speed_mps"])
        truth_x = np.interp(ev["t"], c["t"], c["truth_position_m"])
        speed_err_kmh = np.abs(ev["speed_mps"] - truth_v) * 3.6
        assert np.nanmax(speed_err_kmh) < 1.0, position
        (k,) = np.flatnonzero((np.abs(ev["t"] - 11.3) < 0.05) & (ev["n_crossings"] > 0))
        assert speed_err_kmh[k] < 0.1 and "probe 3 drifting" in ev["status"][k], position
        assert abs(ev["position_m"][k] - truth_x[k]) < 0.5, position


def test_a_speed_from_a_joint_and_a_rail_feature_interleaved_is_withheld():
    # the holdout's brake/missed-spurious/70-100/seed100, point 17, at 92 km/h: a rail
    # feature 0.1 m before the joint, so probe 2 crosses the feature between probe 1's
    # feature and joint; the passage of probe 1's joint and probe 3's feature (probes 2
    # and 4 in other passages) gave 272 km/h: 2.0 ms bumps 151 mm long at that speed
    est = LsqSpeedEstimator()
    ev = est.process(*_crossings([1, 3], [0.37721, 0.37932], [0.0020, 0.0016]))
    ev = {k: np.concatenate([ev[k], v]) for k, v in est.flush().items()}
    assert len(ev["t"]) == 1 and math.isnan(ev["speed_mps"][0])
    assert "probe 1 bump too long" in str(ev["status"][0])
    assert "probes 1-3: bump 0.2 m at 273 km/h" in str(ev["status"][0])
