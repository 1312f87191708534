"""Short-stator stages beyond paper B: least-squares speed, snapping/map matching, fusion."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation.shortstator import match_events
from maglev_spd.shortstator.fusion import TrainFusion, event_inputs
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.shortstator.position_map import MapMatcher, SnapPositioner
from maglev_spd.shortstator.speed_lsq import LsqSpeedEstimator
from maglev_spd.simulation.shortstator import (
    ProbeFault,
    ShortStatorScenario,
    make_line,
    simulate_shortstator,
)

from stage_contract import assert_outputs_equal, check_stage_contract, split_points

V, L = VehicleConfig(), LineConfig()
GOAL_SPEED_KMH = 0.2  # the goal: p99 speed error, healthy or one faulty probe


def _events(sim, **kw):
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    kw.setdefault("initial_position_m", float(c["truth_position_m"][0]))
    ev = analyze_gaps(c["t"], chans, V, L, **kw)
    return ev, match_events(ev, c, sim.joints, V)


def _crossings(tc, speed_mps=20.0):
    n = len(tc)
    z = np.zeros(n, dtype=np.int64)
    dur = 0.05 / speed_mps  # a 20 mm joint under the 40 mm footprint, ≈ 0.8·(40 + 20) mm
    return [
        np.arange(1, n + 1),
        tc,
        np.full(n, 15.0),
        np.full(n, 0.05),
        np.full(n, dur),
        z,
        z,
        tc + 0.002,
        np.zeros(0),
        np.zeros(0, int),
        np.zeros(0, int),
        np.zeros(0),
    ]


def test_lsq_rejects_an_unmarked_inconsistent_probe_and_fits_acceleration():
    v, a = 1.5, -1.0  # 5.4 km/h braking at 1 m/s²: crossing times bend
    x = np.array([0.0, 0.08, 0.16, 0.24])
    tau = (-v + np.sqrt(v * v + 2 * a * x)) / a  # x = v·τ + ½aτ²
    ev = LsqSpeedEstimator().process(*_crossings(1.0 + tau, v))
    assert abs(ev["speed_mps"][0] - v) < 1e-3 and abs(ev["accel_mps2"][0] - a) < 0.05
    assert ev["status"][0] == "ok"
    # the pair baseline reports the mean speed over probes 1-3 instead
    from maglev_spd.shortstator.speed import PairSpeedEstimator

    base = PairSpeedEstimator().process(*_crossings(1.0 + tau, v))
    assert abs(base["speed_mps"][0] - v) > 0.02
    for bad in range(4):  # any single probe 20 mm out of line (no lag does that), not marked
        tc = 1.0 + x / 20.0
        tc[bad] += 0.02 / 20.0
        ev = LsqSpeedEstimator().process(*_crossings(tc))
        assert abs(ev["speed_mps"][0] - 20.0) < 1e-9
        assert f"probe {bad + 1} inconsistent" in ev["status"][0]


@pytest.mark.parametrize("probe", [1, 2, 3, 4])
def test_lsq_single_fault_meets_goal_at_100kmh(probe):
    sim = simulate_shortstator(
        V,
        L,
        ShortStatorScenario(
            speed_kmh=100.0,
            distance_m=60.0,
            points=[1],
            seed=probe,
            faults=(ProbeFault(1, probe, "dead", 0.0),),
        ),
    )
    ev, m = _events(sim, speed="lsq")
    err = np.abs(ev["speed_mps"] - m["truth_speed_mps"]) * 3.6
    assert np.all(np.isfinite(err)) and err.max() < GOAL_SPEED_KMH
    assert all(str(probe) not in p for p in ev["probes"])


def _event_stream(reverse: bool, seed: int = 3):
    rng = np.random.default_rng(seed)
    jm = make_line(L, 4000.0, rng)
    left = jm["position_m"][jm["side"] == 0]
    ids = jm["joint"][jm["side"] == 0]
    keep = rng.random(len(left)) >= 0.02  # 2 % missed
    pos, truth = list(left[keep]), list(ids[keep])
    spur = rng.uniform(left[0], left[-1], int(0.02 * len(left)))  # 2 % spurious
    pos += list(spur)
    truth += [-1] * len(spur)
    order = np.argsort(pos)
    x = np.asarray(pos)[order]
    truth = np.asarray(truth)[order]
    sel = (x > 100.0) & (x < 3900.0)
    x, truth = x[sel], truth[sel]
    v = 20.0
    if reverse:
        x, truth, v = x[::-1], truth[::-1], -20.0
    x0 = x[0] - v * 0.5
    t = (x - x0) / v
    return left, ids, x, truth, t, np.full(len(t), v) * (1 + rng.normal(0, 2e-4, len(t))), x0


@pytest.mark.parametrize("reverse", [False, True])
@pytest.mark.parametrize("known", [True, False])
def test_map_matcher_survives_missed_and_spurious(reverse, known):
    left, ids, x, truth, t, v, x0 = _event_stream(reverse)
    mm = MapMatcher(
        joint_positions_m=tuple(left),
        joint_ids=tuple(ids),
        initial_position_m=x0 if known else None,
    )
    out = mm.process(t, v)
    fin = np.isfinite(out["position_m"])
    assert np.all(out["map_joint"][fin] == truth[fin])  # zero joint-index errors
    assert np.abs(out["position_m"][fin] - x[fin]).max() < 0.1
    assert fin[40:].all() and (fin.all() if known else True)  # locks within 40 events


def test_snap_recognises_missed_and_spurious_joints():
    _left, _ids, x, _truth, t, v, x0 = _event_stream(False)
    out = SnapPositioner(initial_position_m=x0).process(t, v)
    assert np.abs(out["position_m"] - x).max() < 0.5
    assert abs(out["position_m"][-1] - x[-1]) < 0.1


_SETTINGS = settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_SETTINGS
@given(data=split_points(150))
def test_contract_position_stages(data):
    left, ids, _x, _truth, t, v, x0 = _event_stream(False)
    t, v = t[:150], v[:150]
    check_stage_contract(lambda: SnapPositioner(initial_position_m=x0), [t, v], data)
    check_stage_contract(
        lambda: MapMatcher(
            joint_positions_m=tuple(left), joint_ids=tuple(ids), initial_position_m=None
        ),
        [t, v],
        data,
    )


@pytest.fixture(scope="module")
def fused_run():
    pts = [1, 2, 11, 12, 29, 30]
    sim = simulate_shortstator(
        V, L, ShortStatorScenario(speed_kmh=100.0, distance_m=120.0, points=pts, seed=5)
    )
    ev, _ = _events(sim, joint_map=sim.joints)
    return sim, ev


@settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(cuts=st.lists(st.floats(0.0, 1.0), max_size=6))
def test_contract_fusion_chunked_equals_whole(fused_run, cuts):
    sim, ev = fused_run
    t = sim.recording.columns["t"]
    # with the optional per-event inputs: acceleration, flags and speed levers
    ins = event_inputs(ev, V.gap_sensor.probe_offsets_mm, flags=True)
    assert all(a is not None for a in ins)
    whole = TrainFusion().process(t, *ins)
    idx = sorted(int(c * len(t)) for c in cuts)
    f = TrainFusion()
    parts = []
    for lo, hi in itertools.pairwise([0, *idx, len(t)]):
        if hi == lo:
            continue
        s = (ev["t_emit"] > (t[lo - 1] if lo else -np.inf)) & (ev["t_emit"] <= t[hi - 1])
        parts.append(f.process(t[lo:hi], *[a[s] for a in ins]))
    chunked = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    for k in ("t", "position_m", "speed_mps", "accel_mps2", "position_std_m"):
        np.testing.assert_array_equal(whole[k], chunked[k], err_msg=k)
    f.reset()
    assert_outputs_equal(whole, f.process(t, *ins))
    assert repr(f.clone()) == repr(f)


def test_fusion_track_accuracy(fused_run):
    sim, ev = fused_run
    c = sim.recording.columns
    tr = TrainFusion(output_rate_hz=200.0).process(
        c["t"], ev["t"], ev["t_emit"], ev["point"], ev["position_m"], ev["speed_mps"]
    )
    ok = np.isfinite(tr["position_m"])
    assert ok[len(ok) // 4 :].all() and np.allclose(np.diff(tr["t"]), 0.005)
    xe = tr["position_m"][ok] - np.interp(tr["t"][ok], c["t"], c["truth_position_m"])
    ve = (tr["speed_mps"][ok] - np.interp(tr["t"][ok], c["t"], c["truth_speed_mps"])) * 3.6
    assert np.percentile(np.abs(xe), 99) < 0.05
    assert np.percentile(np.abs(ve), 99) < GOAL_SPEED_KMH
    # a point whose events are all 1 m off is gated out, the track stays right
    bad = ev["position_m"] + np.where(ev["point"] == 11, 1.0, 0.0)
    tr2 = TrainFusion().process(c["t"], ev["t"], ev["t_emit"], ev["point"], bad, ev["speed_mps"])
    xe2 = tr2["position_m"][ok] - np.interp(tr2["t"][ok], c["t"], c["truth_position_m"])
    assert np.percentile(np.abs(xe2[len(xe2) // 4 :]), 99) < 0.05
    assert np.all(tr2["used"][(ev["point"] == 11)][3:] >= 2)


def test_width_at_a_start_from_rest_uses_each_probes_own_speed():
    # accelerating from rest, probe 4 crosses the first joints at up to twice probe 1's
    # speed; with one speed for all probes (the acceleration fit's, at probe 1) the width
    # was off by up to 21.6 mm at 1–3 km/h in this suite case; each probe's own speed
    # from the fit puts it within the footprint model's few millimetres, as paper B's pair
    from maglev_spd.evaluation.suite_shortstator import parse_case, run_case

    case = parse_case("shortstator/accelerate/gains/70-100/seed0")
    r = run_case(case, ("pair+panel", "lsq+snap"))
    err = {}
    for name, m in r.items():
        slow = (m["ev_kmh"] < 5.0) & np.isfinite(m["ev_width_err_mm"])
        err[name] = np.abs(m["ev_width_err_mm"][slow])
    assert len(err["lsq+snap"]) >= 2
    assert err["lsq+snap"].max() < 4.0
    assert err["lsq+snap"].max() < 2.0 * err["pair+panel"].max() + 1.0


def test_a_passage_split_by_a_stop_has_its_speed_withheld():
    """stop-and-go 20 km/h, seed 33: point 25's probe 1 crossed a joint just before the
    train stopped; probes 2-4 crossed it after the restart. Their exact quadratic reaches
    probe 1 only on the far side of the standstill, at -0.64 m/s while the train stood
    (reported ``degraded``). The speed is withheld instead, and says why."""
    sc = ShortStatorScenario(
        motion="stop-and-go",
        speed_kmh=20.0,
        distance_m=200.0,
        seed=33,
        points=[25],
        line_length_m=2000.0,
    )
    sim = simulate_shortstator(V, L, sc)
    ev, _ = _events(sim, speed="lsq", position="map", joint_map=sim.joints)
    c = sim.recording.columns
    v_true = np.interp(ev["t"], c["t"], c["truth_speed_mps"])
    has = np.isfinite(ev["speed_mps"])
    assert np.max(np.abs(ev["speed_mps"][has] - v_true[has])) < 0.3
    split = [i for i, s in enumerate(ev["status"]) if "on the far side of a standstill" in str(s)]
    assert len(split) == 1
    assert str(ev["status"][split[0]]).startswith("fault: probe 1 no crossing; speed withheld")
    assert not has[split[0]]
