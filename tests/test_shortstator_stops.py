"""Short-stator positioning and fusion through stops, crawls and reversals: the two-line
interval model, the improved positioners on stop-and-go and shuttle runs, the fused track's
stop handling and calibration, and the RTS smoother against a brute-force batch
least-squares solution."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation.shortstator import match_events
from maglev_spd.evaluation.suite_shortstator import restart_windows
from maglev_spd.shortstator.fusion import TRACK_COLUMNS, TrainFusion, rts_smooth
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.shortstator.position_map import (
    FIRST,
    REGULAR,
    STOP,
    MapMatcher,
    SnapPositioner,
    interval_distance,
)
from maglev_spd.simulation.shortstator import (
    ShortStatorScenario,
    simulate_shortstator,
    speed_profile,
)

from signals import stop_and_go_train
from stage_contract import assert_outputs_equal, check_stage_contract, split_points

V, L = VehicleConfig(), LineConfig()
POINTS = [1, 2, 11, 12]  # both rails, two cars
GOAL_POSITION_M = 0.1  # the goal: position error p99 over a line, with stops and reverse
GOAL_TRACK_POSITION_M = 0.05  # fused track, p99


def _run(**kw):
    sc = ShortStatorScenario(points=POINTS, seed=7, line_length_m=400.0, **kw)
    sim = simulate_shortstator(V, L, sc)
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    out = {}
    for speed, position in (("pair", "panel"), ("lsq", "snap"), ("lsq", "map")):
        ev = analyze_gaps(
            c["t"],
            chans,
            V,
            L,
            initial_position_m=float(c["truth_position_m"][0]),
            initial_speed_mps=float(c["truth_speed_mps"][0]),
            speed=speed,
            position=position,
            joint_map=sim.joints if position == "map" else None,
        )
        out[position] = (ev, match_events(ev, c, sim.joints, V))
    return sim, out


@pytest.fixture(scope="module")
def stop_and_go():
    return _run(motion="stop-and-go", speed_kmh=8.0, distance_m=30.0)


@pytest.fixture(scope="module")
def shuttle():
    return _run(motion="shuttle", speed_kmh=15.0, distance_m=60.0)


@pytest.fixture(scope="module")
def stop_and_go_20():
    # braking from 20 km/h to a stop between two joints: needs the stop model
    return _run(motion="stop-and-go", speed_kmh=20.0, distance_m=60.0)


# -- the interval model ------------------------------------------------------------------


def _profile_distance(kt, kv, t1, t2):
    """Exact distance under a piecewise-linear speed profile (knots kt, kv)."""
    t = np.linspace(t1, t2, 200001)
    v = np.interp(t, kt, kv)
    return float(np.trapezoid(v, t))


@pytest.mark.parametrize(
    ("kt", "kv", "t1", "t2"),
    [
        # braking at 1 m/s² to a stop, standing 2 s, starting at 0.8 m/s²
        ([0, 3, 5, 10], [3, 0, 0, 4], 0.0, 7.5),
        # the same, coming back (a reversal at a stop)
        ([0, 3, 5, 10], [3, 0, 0, -4], 0.0, 7.5),
        # cruising, then braking from 2 s into the interval (a kink)
        ([0, 2, 10], [5, 5, -3], 0.0, 4.0),
        # accelerating, then cruising from 1.5 s
        ([0, 1.5, 10], [2, 3.5, 3.5], 0.0, 4.0),
    ],
)
def test_two_line_model_is_exact_for_one_change_with_both_slopes_known(kt, kv, t1, t2):
    def slope(t):
        return float(np.interp(t + 1e-6, kt, kv) - np.interp(t - 1e-6, kt, kv)) / 2e-6

    v1, v2 = float(np.interp(t1, kt, kv)), float(np.interp(t2, kt, kv))
    a1, a2 = slope(t1 + 1e-3), slope(t2 - 1e-3)
    iv = interval_distance(t2 - t1, v1, a1, v2, a2, accel_nominal_mps2=0.9)
    truth = _profile_distance(kt, kv, t1, t2)
    assert iv.distance_m == pytest.approx(truth, abs=1e-3)
    assert iv.lo_m - 1e-9 <= truth <= iv.hi_m + 1e-9
    # causally (no slope after the second event) the truth is within 3σ or the slow range
    c = interval_distance(t2 - t1, v1, a1, v2, accel_nominal_mps2=0.9)
    within = abs(c.distance_m - truth) <= 3 * np.sqrt(c.var_m2) + 0.3
    assert within or c.slow_lo_m - 0.3 <= truth <= c.slow_hi_m + 0.3


def test_interval_kinds_and_the_stop_position():
    assert interval_distance(1.0, 10.0, 0.0, 10.0).kind == REGULAR
    assert interval_distance(1.0, 10.0, 0.0, 10.0).distance_m == pytest.approx(10.0)
    iv = interval_distance(7.0, 3.0, -1.0, 2.0, 1.0)
    assert iv.kind == STOP and iv.distance_m == pytest.approx(6.5)
    # ranked from where it may have stood at the earliest (braking up to 1.2× the slope)
    assert iv.stop_m == pytest.approx(4.5 / 1.0, rel=0.01) or iv.stop_m <= 4.5
    assert interval_distance(3.0, 0.0, np.nan, 3.0, first=True).kind == FIRST
    # from rest, 2 m/s after 3 s: anything from a late departure at the service 1.5 m/s²
    # (4/3 m) to one at once, cruising from 4/3 s (6 − 4/3 m); the middle, σ a quarter
    d = interval_distance(3.0, 0.0, np.nan, 2.0, first=True, accel_service_mps2=1.5)
    near = 2.0**2 / (2 * 1.5)
    assert d.distance_m == pytest.approx(3.0)
    assert np.sqrt(d.var_m2) == pytest.approx((6.0 - 2 * near) / 4, rel=0.01)
    # speed unknown (NaN): from a late departure to moving at 2 m/s all along (6 m)
    d = interval_distance(3.0, np.nan, np.nan, 2.0, first=True, accel_service_mps2=1.5)
    assert d.distance_m == pytest.approx(0.5 * (near + 6.0))
    assert d.lo_m <= near and d.hi_m > 6.0


# -- positioners through stops and reversals -----------------------------------------------


def _errors(out, position):
    ev, m = out[position]
    return np.abs(ev["position_m"] - m["truth_position_m"]), ev, m


@pytest.mark.parametrize("run", ["stop_and_go", "stop_and_go_20", "shuttle"])
def test_map_matcher_through_stops_and_reversal_meets_goal(run, request):
    sim, out = request.getfixturevalue(run)
    err, ev, m = _errors(out, "map")
    assert np.all(np.isfinite(err)) and len(err) >= 14
    assert np.percentile(err, 99) <= GOAL_POSITION_M
    named = ev["joint"] >= 0
    assert np.all(ev["joint"][named] == m["joint_true"][named])  # zero wrong ids
    # an id is withheld only where the stage flags the association ambiguous (a stop
    # unseen between two joints explains an interval as well as a missed joint)
    c = sim.recording.columns
    for p in sim.points:
        s = np.flatnonzero(ev["point"] == p)
        lp = V.levitation_points[p - 1]
        side = sim.joints["side"] == (0 if lp.side == "left" else 1)
        again = MapMatcher(
            offset_m=lp.offset_m,
            initial_position_m=float(c["truth_position_m"][0]),
            initial_speed_mps=float(c["truth_speed_mps"][0]),
            joint_positions_m=tuple(sim.joints["position_m"][side]),
            joint_ids=tuple(sim.joints["joint"][side]),
        ).process(ev["t"][s], ev["speed_mps"][s])
        np.testing.assert_array_equal(again["map_joint"], ev["joint"][s])
        flagged = np.char.startswith(again["position_status"], "degraded: joint")
        np.testing.assert_array_equal(flagged, ~named[s])
    assert np.mean(named) >= 0.5  # (8 km/h stop-and-go on 12 m panels: 8 of 14 named)
    # and the events table says so: a withheld id is a degraded event, with the reason
    withheld = [str(x) for x in ev["status"][~named]]
    assert all(x.startswith(("degraded", "fault")) and "withheld" in x for x in withheld)


def test_snap_through_a_reversal_and_the_baseline_does_not(shuttle):
    _sim, out = shuttle
    err, _, _ = _errors(out, "snap")
    assert np.percentile(err, 99) <= GOAL_POSITION_M
    base, _, _ = _errors(out, "panel")
    assert base.max() > 5.0  # paper B: nearest panel for any interval, blind to reversal


def test_baseline_slips_a_panel_through_a_stop_at_a_crawl(stop_and_go):
    _sim, out = stop_and_go
    base, _, _ = _errors(out, "panel")
    assert base.max() > 5.0
    err, _, _ = _errors(out, "map")
    assert err.max() < 0.01


def test_map_matcher_heals_a_slip():
    # a line of mostly 12 m panels, started one panel off: the first events all fit the
    # wrong alignment; the first 9 or 6 m panels tell, and the matcher moves over
    rng = np.random.default_rng(2)
    lengths = rng.choice([12.0, 12.0, 12.0, 12.0, 9.0, 6.0], 60)
    jp = np.cumsum(lengths)
    t = (jp[5:] - jp[4] + 3.0) / 10.0
    v = np.full(len(t), 10.0)
    x0 = jp[4] - 3.0 + 12.0  # one panel too far
    out = MapMatcher(joint_positions_m=tuple(jp), initial_position_m=x0).process(t, v)
    truth = np.arange(5, 60)
    assert np.any(out["map_joint"][:3] != truth[:3])  # it starts slipped
    assert np.all(out["map_joint"][-30:] == truth[-30:])  # and heals
    stuck = MapMatcher(joint_positions_m=tuple(jp), initial_position_m=x0, slip_margin=99)
    assert np.any(stuck.process(t, v)["map_joint"][-30:] != truth[-30:])


def _point_stream(sim, out, point):
    ev, _ = out["map"]
    s = np.flatnonzero(ev["point"] == point)
    return ev["t"][s], ev["speed_mps"][s]


_SETTINGS = settings(
    max_examples=6, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_SETTINGS
@given(data=split_points(9, max_splits=5))
def test_contract_positioners_with_a_reversal(shuttle, data):
    sim, out = shuttle
    t, v = _point_stream(sim, out, 1)
    lp = V.levitation_points[0]
    side = sim.joints["side"] == (0 if lp.side == "left" else 1)
    x0 = float(sim.recording.columns["truth_position_m"][0])
    kw = dict(offset_m=lp.offset_m, initial_position_m=x0, initial_speed_mps=15.0 / 3.6)
    assert len(t) == 9
    check_stage_contract(lambda: SnapPositioner(**kw), [t, v], data)
    check_stage_contract(
        lambda: MapMatcher(
            joint_positions_m=tuple(sim.joints["position_m"][side]),
            joint_ids=tuple(sim.joints["joint"][side]),
            **kw,
        ),
        [t, v],
        data,
    )


def test_simulator_shuttle_and_legs_profiles():
    _, v = speed_profile(
        ShortStatorScenario(motion="shuttle", speed_kmh=36.0, distance_m=40.0), 100.0
    )
    assert v[0] == pytest.approx(10.0) and v[-1] == pytest.approx(-10.0)
    assert np.any(v == 0.0)  # it stands between
    legs = ((36.0, 20.0), (-18.0, 10.0))
    sc = ShortStatorScenario(motion="legs", legs=legs, stand_s=1.0)
    _, v = speed_profile(sc, 1000.0)
    assert v[0] == 0.0 and v.max() == pytest.approx(10.0) and v.min() == pytest.approx(-5.0)
    cruise = np.sum(np.abs(v) >= 10.0 - 1e-9) / 1000.0
    assert cruise == pytest.approx(2.0, abs=0.01)  # 20 m at 10 m/s
    with pytest.raises(Exception, match="legs"):
        ShortStatorScenario(motion="legs")


# -- the fused track through stops --------------------------------------------------------


@pytest.fixture(scope="module")
def fused_stops():
    sim, ev, ins = stop_and_go_train()
    f = TrainFusion(store_history=True)
    tr = f.process(sim.recording.columns["t"], *ins)
    return sim, ev, ins, f, tr


def test_fused_track_through_a_stop(fused_stops):
    sim, ev, _ins, f, tr = fused_stops
    c = sim.recording.columns
    ok = np.isfinite(tr["position_m"])
    tt = tr["t"][ok]
    xt = np.interp(tt, c["t"], c["truth_position_m"])
    vt = np.interp(tt, c["t"], c["truth_speed_mps"])
    rw = restart_windows(tt, c["t"], c["truth_speed_mps"], ev["t"], ev["t_emit"])
    assert 0.0 < rw.mean() < 0.1  # the restart, before any event tells of it
    pe = tr["position_m"][ok] - xt
    ve = (tr["speed_mps"][ok] - vt) * 3.6
    # causal: the goal holds for 95 % of the samples; the rest are the ends of acceleration
    # phases between two events a second apart (the model extrapolates the acceleration;
    # the simulator's acceleration stops in one sample) — docs/shortstator.md
    assert np.percentile(np.abs(pe[~rw]), 95) <= GOAL_TRACK_POSITION_M
    assert np.percentile(np.abs(ve[~rw]), 95) <= 0.5
    # it stands while the train stands (it never predicts a braking train backwards)
    stand = np.abs(vt) < 1e-9
    assert np.all(tr["speed_mps"][ok][stand] >= -1e-6)
    assert np.max(np.abs(tr["speed_mps"][ok][stand & ~rw])) < 0.05
    # the reported deviation covers the errors about as often as it says (2σ ≈ 95 %)
    cover = np.mean(np.abs(pe[~rw]) <= 2 * tr["position_std_m"][ok][~rw])
    assert 0.85 <= cover <= 1.0
    # the smoother knows of the restart from the later events
    sm = f.smoothed(tr["t"])
    se = sm["position_m"][ok] - xt
    sve = (sm["speed_mps"][ok] - vt) * 3.6
    assert np.percentile(np.abs(se), 99) <= GOAL_TRACK_POSITION_M
    assert np.percentile(np.abs(se), 99) < 0.5 * np.percentile(np.abs(pe), 99)
    assert np.percentile(np.abs(sve), 99) < 0.2 * np.percentile(np.abs(ve), 99)
    assert np.percentile(np.abs(sve[rw]), 99) < 0.5


@settings(
    max_examples=5, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(data=split_points(40, max_splits=4))
def test_contract_fusion_with_history_chunked_equals_whole(fused_stops, data):
    sim, _ev, ins, _f, _tr = fused_stops
    t = sim.recording.columns["t"]
    edges = [int(x / 40 * len(t)) for x in data]
    whole = TrainFusion(store_history=True)
    w = whole.process(t, *ins)
    f = TrainFusion(store_history=True)
    parts = []
    for lo, hi in itertools.pairwise([0, *edges, len(t)]):
        if hi == lo:
            continue
        s = (ins[1] > (t[lo - 1] if lo else -np.inf)) & (ins[1] <= t[hi - 1])
        parts.append(f.process(t[lo:hi], *[a[s] for a in ins]))
    chunked = {k: np.concatenate([p[k] for p in parts]) for k in parts[0] if k != "used"}
    for k in chunked:
        np.testing.assert_array_equal(w[k], chunked[k], err_msg=k)
    for k, v in whole.history().items():
        np.testing.assert_array_equal(v, f.history()[k], err_msg=k)
    g = np.linspace(t[0], t[-1], 50)
    assert_outputs_equal(whole.smoothed(g), f.smoothed(g))


# -- the RTS smoother against brute force ---------------------------------------------------


def _fq(dt, q):
    f = np.array([[1, dt, dt * dt / 2], [0, 1, dt], [0, 0, 1]])
    qm = q * np.array(
        [
            [dt**5 / 20, dt**4 / 8, dt**3 / 6],
            [dt**4 / 8, dt**3 / 3, dt**2 / 2],
            [dt**3 / 6, dt**2 / 2, dt],
        ]
    )
    return f, qm


def _batch_least_squares(t, z, r, x0, p0, q, extra_t=()):
    """MAP of every state (at the measurement times and at ``extra_t``) of the linear
    Gaussian model, all at once: minimise
    ‖x₀ − m₀‖²_{P₀⁻¹} + Σ‖xₖ − F xₖ₋₁‖²_{Q⁻¹} + Σ‖zₖ − H xₖ‖²_{R⁻¹}
    as one whitened linear least-squares problem ``‖W(Ax − b)‖²`` (solved by SVD; the
    covariance is ``(AᵀWᵀWA)⁻¹``)."""
    times = np.array(sorted([*t, *extra_t]))
    n = len(times)
    rows, rhs = [], []

    def add(block_cols, blocks, b, cov):
        w = np.linalg.inv(np.linalg.cholesky(cov))  # whitening: W Wᵀ = cov⁻¹
        a = np.zeros((len(b), 3 * n))
        for k, blk in zip(block_cols, blocks, strict=True):
            a[:, 3 * k : 3 * k + 3] = blk
        rows.append(w @ a)
        rhs.append(w @ b)

    add([0], [np.eye(3)], x0, p0)
    for k in range(1, n):
        f, qm = _fq(times[k] - times[k - 1], q)
        add([k - 1, k], [-f, np.eye(3)], np.zeros(3), qm)
    h = np.array([[1.0, 0, 0], [0, 1.0, 0]])
    for tk, zk in zip(t[1:], z[1:], strict=True):  # the first measurement is the prior
        add([int(np.searchsorted(times, tk))], [h], zk, r)
    a, b = np.vstack(rows), np.concatenate(rhs)
    x = np.linalg.lstsq(a, b, rcond=None)[0]
    cov = np.linalg.inv(a.T @ a)
    return times, x.reshape(n, 3), cov


def test_rts_smoother_equals_batch_least_squares():
    rng = np.random.default_rng(5)
    t = np.cumsum(rng.uniform(0.05, 0.4, 25))
    v_true = 10.0 + 0.8 * np.sin(t)
    x_true = 10.0 * t - 0.8 * np.cos(t)
    sx, sv, q = 0.02, 0.05, 0.3
    zx = x_true + rng.normal(0, sx, len(t))
    zv = v_true + rng.normal(0, sv, len(t))
    # a linear-Gaussian filter: no event delay, no lever, no gate, constant R
    f = TrainFusion(
        output_rate_hz=20.0,
        jerk_psd=q,
        sigma_position_m=sx,
        sigma_time_s=0.0,
        sigma_speed_mps=sv,
        sigma_speed_rel=0.0,
        speed_lever_m=0.0,
        event_delay_s=0.0,
        gate_chi2=1e12,
        store_history=True,
    )
    f.process(np.array([0.0, t[-1]]), t, t, np.ones(len(t), int), zx, zv)
    h = f.history()
    assert np.all(h["h_new"][1:] == 0) and len(h["h_t"]) == len(t)
    grid = np.array([t[3] + 0.01, (t[10] + t[11]) / 2])
    sm = rts_smooth(h, q, grid)
    x0, p0 = h["h_xf"][0], h["h_pf"][0]
    r = np.diag([sx * sx, sv * sv])
    times, xs, cov = _batch_least_squares(t, np.c_[zx, zv], r, x0, p0, q, extra_t=grid)
    at_steps = np.isin(times, t)
    np.testing.assert_allclose(sm["steps"], xs[at_steps], rtol=0, atol=1e-7)
    in_grid = np.searchsorted(times, grid)
    np.testing.assert_allclose(sm["position_m"], xs[in_grid, 0], atol=1e-7)
    np.testing.assert_allclose(sm["speed_mps"], xs[in_grid, 1], atol=1e-7)
    sd = np.sqrt(np.diag(cov))[0::3][in_grid]
    np.testing.assert_allclose(sm["position_std_m"], sd, rtol=1e-5)
    # and the filter alone is not that: the last state agrees, earlier ones do not
    np.testing.assert_allclose(h["h_xf"][-1], xs[at_steps][-1], atol=1e-7)
    assert np.abs(h["h_xf"][:-1, 0] - xs[at_steps][:-1, 0]).max() > 1e-4


def test_smoothing_needs_history():
    with pytest.raises(Exception, match="store_history"):
        TrainFusion().smoothed(np.zeros(3))


def test_cli_fuse_filter_and_smoother(tmp_path):
    from maglev_spd.cli import main
    from maglev_spd.recording import read_table

    rec = tmp_path / "rec.parquet"
    main(
        [
            "simulate", "shortstator", "-o", str(rec), "--motion", "shuttle",
            "--speed-kmh", "20", "--distance-m", "40", "--points", "1,2,11,12",
            "--line-length-m", "400",
        ]
    )  # fmt: skip
    tracks = {}
    # the simulator's start (with a map and no start, the map would have to find it first)
    start = ["--initial-position-m", "60"]
    for name, extra in (("filter", []), ("smooth", ["--smooth"])):
        out = tmp_path / f"{name}.parquet"
        joints = str(tmp_path / "rec.joints.parquet")
        main(["fuse", str(rec), "-o", str(out), "--joint-map", joints, *start, *extra])
        tracks[name] = read_table(out)[0]
    truth = read_table(rec)[0]
    errs = {}
    for name, tr in tracks.items():
        assert list(tr) == list(TRACK_COLUMNS)
        ok = np.isfinite(tr["position_m"])
        xt = np.interp(tr["t"][ok], truth["t"], truth["truth_position_m"])
        errs[name] = np.percentile(np.abs(tr["position_m"][ok] - xt), 99)
    np.testing.assert_array_equal(tracks["filter"]["t"], tracks["smooth"]["t"])
    assert errs["smooth"] < errs["filter"] and errs["smooth"] < GOAL_TRACK_POSITION_M
    # --unseen-manoeuvre-accel 0: the same track, a tighter std (no unseen-step allowance)
    tight = tmp_path / "tight.parquet"
    main(["fuse", str(rec), "-o", str(tight), "--joint-map", joints, *start,
          "--unseen-manoeuvre-accel", "0"])  # fmt: skip
    tt = read_table(tight)[0]
    np.testing.assert_array_equal(tt["position_m"], tracks["filter"]["position_m"])
    ok = np.isfinite(tt["position_std_m"])
    assert np.all(tt["position_std_m"][ok] <= tracks["filter"]["position_std_m"][ok])
    assert np.any(tt["position_std_m"][ok] < tracks["filter"]["position_std_m"][ok])
    with pytest.raises(SystemExit) as exc:
        main(["fuse", str(rec), "-o", str(tight), "--joint-map", joints, *start,
              "--unseen-manoeuvre-accel", "-1"])  # fmt: skip
    assert exc.value.code == 2
    # --accel-fit-noise-v2 reaches the filter: trusting the fits more changes the track
    exact = tmp_path / "exact.parquet"
    main(["fuse", str(rec), "-o", str(exact), "--joint-map", joints, *start,
          "--accel-fit-noise-v2", "0"])  # fmt: skip
    assert not np.array_equal(read_table(exact)[0]["speed_mps"], tracks["filter"]["speed_mps"])
    with pytest.raises(SystemExit) as exc:
        main(["fuse", str(rec), "-o", str(exact), "--joint-map", joints, *start,
              "--accel-fit-noise-v2", "-0.1"])  # fmt: skip
    assert exc.value.code == 2
