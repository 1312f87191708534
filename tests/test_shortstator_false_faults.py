"""A healthy probe is not named faulty: out of line by no more than the lags not yet
learned allow, it is set aside (the speed unchanged); with no consistent fit left, the line
through every probe within that bound gives a speed that says its bound, which the fusion
does not take; a probe beyond the bound is still inconsistent. A height step between panels
is a track feature (``step_mm``), not a fault of the probes that see it."""

import numpy as np
import pytest

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation.contract_shortstator import named_probes
from maglev_spd.shortstator.fusion import event_inputs, fusable_speeds
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.shortstator.probe_model import ProbeTimingModel
from maglev_spd.shortstator.speed_lsq import LsqSpeedEstimator
from maglev_spd.simulation.shortstator import ShortStatorScenario, make_line, simulate_shortstator

V, L = VehicleConfig(), LineConfig()
X_M = np.array([0.0, 0.08, 0.16, 0.24])


def _crossings(tc):
    n = len(tc)
    z = np.zeros(n, int)
    head = [np.arange(1, n + 1), tc, np.full(n, 12.0), np.full(n, 0.06), np.full(n, 0.004)]
    return [*head, z, z, tc + 0.002, np.zeros(0), np.zeros(0, int), np.zeros(0, int), np.zeros(0)]


@pytest.mark.parametrize("bad", [0, 1, 2, 3])
def test_a_probe_out_of_line_within_the_unlearned_lags_is_set_aside(bad):
    # 2 mm at 20 m/s is 100 µs: a lag not learned yet (up to half max_lag_s) may do that
    tc = 1.0 + X_M / 20.0
    tc[bad] += 0.002 / 20.0
    ev = LsqSpeedEstimator().process(*_crossings(tc))
    assert abs(ev["speed_mps"][0] - 20.0) < 1e-9  # left out of the fit all the same
    assert f"probe {bad + 1} set aside" in ev["status"][0]
    assert not named_probes(str(ev["status"][0]), 1, 4)
    # 20 mm (1 ms) is no lag: inconsistent
    tc = 1.0 + X_M / 20.0
    tc[bad] += 0.02 / 20.0
    ev = LsqSpeedEstimator().process(*_crossings(tc))
    assert abs(ev["speed_mps"][0] - 20.0) < 1e-9
    assert named_probes(str(ev["status"][0]), 1, 4) == {bad + 1}


def test_no_consistent_fit_left_gives_the_speed_with_its_lag_bound():
    # three probes (probe 4 dead), each off the line by a lag of up to 60 µs: the exact
    # quadratic's acceleration is implausible, the line is within the lags' bound
    x = X_M[:3]
    tc = 1.0 + x / 25.0 + np.array([0.0, 60e-6, -20e-6])
    rows = _crossings(tc)
    rows[6] = np.full(3, 0b1000)  # probe 4 marked faulty: the passage closes on probe 3
    ev = LsqSpeedEstimator().process(*rows)
    st = str(ev["status"][0])
    assert "speed within ±" in st and "lags not yet learned" in st, st
    assert not named_probes(st, 1, 4) - {4}
    v_line = 1.0 / np.polyfit(x, tc, 1)[0]
    assert abs(ev["speed_mps"][0] - v_line) < 1e-9
    # the bound holds the speed's error: v²·B·Σ|x − x̄|/Sxx at B = 150 µs
    bound_kmh = float(st.split("±")[1].split(" ")[0])
    assert abs(v_line - 25.0) * 3.6 < bound_kmh
    # the fusion does not take it: its error is a bias up to the bound, not noise
    assert np.isnan(fusable_speeds(ev["speed_mps"], ev["status"])[0])
    ins = event_inputs({**ev, "point": np.array([1]), "position_m": np.array([1.0])},
                       (0.0, 80.0, 160.0, 240.0))  # fmt: skip
    assert np.isnan(ins[4][0])
    # once the lags are learned (a tight bound), the same passage alarms
    est = LsqSpeedEstimator()
    est.timing.lag_bound_s = lambda: 1e-6  # type: ignore[method-assign]
    ev = est.process(*rows)
    assert str(ev["status"][0]).startswith("fault") and np.isnan(ev["speed_mps"][0])


def test_the_lag_bound_narrows_as_the_lags_are_learned():
    model = ProbeTimingModel((0.0, 80.0, 160.0, 240.0), (12.0,), max_lag_s=3e-4)
    assert model.lag_bound_s() == 1.5e-4
    lag = np.array([40e-6, 110e-6, 10e-6, 70e-6])
    rng = np.random.default_rng(1)
    t = 0.0
    for _ in range(12):
        tc = t + X_M / 20.0 + lag + rng.normal(0.0, 2e-6, 4)
        model.process(tc, np.ones(4, bool), np.array(20.0))
        t += 12.0 / 20.0
    assert 0 < model.lag_bound_s() < 2e-5


def _stepped_run(step_mm, kmh, seed=3):
    jm = {
        k: np.asarray(v).copy() for k, v in make_line(L, 3000.0, np.random.default_rng(1)).items()
    }
    i = np.arange(len(jm["step_mm"]))
    jm["step_mm"][:] = 0.0
    jm["step_mm"][i % 4 == 1] = step_mm  # every left joint: up, then down again
    jm["step_mm"][i % 4 == 3] = -step_mm
    sc = ShortStatorScenario(speed_kmh=kmh, distance_m=60.0, joint_map=jm, seed=seed, points=[1])
    sim = simulate_shortstator(V, L, sc)
    c = sim.recording.columns
    ev = analyze_gaps(c["t"], {1: [c[f"point1_gap{j}"] for j in range(1, 5)]}, V, L,
                      joint_map=sim.joints, initial_position_m=float(c["truth_position_m"][0]),
                      initial_speed_mps=float(c["truth_speed_mps"][0]))  # fmt: skip
    return ev, c


@pytest.mark.parametrize("kmh", [20.0, 60.0, 100.0])
def test_a_height_step_is_a_track_feature_not_a_probe_fault(kmh):
    ev, c = _stepped_run(3.0, kmh)
    st = ev["status"].astype(str)
    assert len(st) >= 3
    # no alarm: every joint timed (a step up once made all four probes "faulty")
    assert not any(s.startswith("fault") for s in st), st
    assert np.all(np.isfinite(ev["speed_mps"]))
    # at most the trailing probe left out, on a step down (joints module docstring)
    named = [named_probes(s, int(d), 4) for s, d in zip(st, ev["direction"], strict=True)]
    assert all(n <= {4} for n in named), st
    # nothing silently wrong: a speed off by more than max(0.5 km/h, 5 %) is flagged
    err_kmh = np.abs(ev["speed_mps"] - np.interp(ev["t"], c["t"], c["truth_speed_mps"])) * 3.6
    assert not np.any((err_kmh > max(0.5, 0.05 * kmh)) & np.char.startswith(st, "ok"))
    # the step reported, up and down (3 mm, alternating)
    steps = ev["step_mm"][np.isfinite(ev["step_mm"])]
    assert len(steps) >= len(st) - 1
    assert np.median(np.abs(np.abs(steps) - 3.0)) < 0.5
    assert (steps > 0).any() and (steps < 0).any()


def test_a_step_up_leaves_every_probe_in_line():
    # steps up only (panels rising 3 mm a joint): every probe's bump ends on its new panel
    jm = {
        k: np.asarray(v).copy() for k, v in make_line(L, 3000.0, np.random.default_rng(1)).items()
    }
    jm["step_mm"][:] = 3.0
    sc = ShortStatorScenario(speed_kmh=60.0, distance_m=60.0, joint_map=jm, seed=3, points=[1])
    sim = simulate_shortstator(V, L, sc)
    c = sim.recording.columns
    ev = analyze_gaps(c["t"], {1: [c[f"point1_gap{j}"] for j in range(1, 5)]}, V, L,
                      joint_map=sim.joints, initial_position_m=float(c["truth_position_m"][0]),
                      initial_speed_mps=float(c["truth_speed_mps"][0]))  # fmt: skip
    st = ev["status"].astype(str)
    late = ev["t"] > c["t"][0] + 1.0  # once the probes' offsets are tracked (offset_tau_s)
    assert late.sum() >= 2
    assert not any(named_probes(s, 1, 4) for s in st[late]), st
    err_kmh = np.abs(ev["speed_mps"] - np.interp(ev["t"], c["t"], c["truth_speed_mps"])) * 3.6
    assert np.all(err_kmh[late] < 0.5)
