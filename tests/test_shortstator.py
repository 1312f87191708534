"""Short-stator: streaming contract, fault rules, reverse travel, bad input, accuracy."""

from __future__ import annotations

import functools
import itertools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.dsp.shortstator_filters import ProbeFilter
from maglev_spd.errors import InputError, RecordingError
from maglev_spd.evaluation.shortstator import evaluate_gaps
from maglev_spd.recording import Recording
from maglev_spd.shortstator.faults import ProbeFaultMonitor
from maglev_spd.shortstator.joints import CrossingDetector
from maglev_spd.shortstator.kernel import run_fused
from maglev_spd.shortstator.pipeline import GapPointPipeline, analyze_gaps
from maglev_spd.shortstator.position import PanelPositioner
from maglev_spd.shortstator.speed import PairSpeedEstimator, choose_pair
from maglev_spd.simulation.shortstator import ProbeFault, ShortStatorScenario, simulate_shortstator

from stage_contract import check_stage_contract, split_points

V, L = VehicleConfig(), LineConfig()
SPEED_TOL_KMH = 0.5  # a healthy pair at 5 kHz is far better; this catches a wrong pair/group


def _sim(**kw: object):
    kw.setdefault("points", [1])
    kw.setdefault("distance_m", 40.0)
    return simulate_shortstator(V, L, ShortStatorScenario(**kw))  # type: ignore[arg-type]


def _run(sim, **kw: object):
    """Paper B's baseline stages unless ``speed``/``position`` say otherwise."""
    kw.setdefault("speed", "pair")
    kw.setdefault("position", "panel")
    c = sim.recording.columns
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    ev = analyze_gaps(c["t"], chans, V, L, initial_position_m=float(c["truth_position_m"][0]), **kw)  # type: ignore[arg-type]
    return ev, evaluate_gaps(ev, c, sim.joints, V)


@pytest.fixture(scope="module")
def short_run():
    sim = _sim(speed_kmh=60.0, distance_m=15.0, faults=(ProbeFault(1, 2, "dropout", 0.5),))
    c = sim.recording.columns
    gaps = [c[f"point1_gap{j}"].astype(np.float64) for j in range(1, 5)]
    return c["t"], gaps


_SETTINGS = settings(
    max_examples=8, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@_SETTINGS
@given(data=split_points(4500))
def test_contract_filter_and_faults(short_run, data):
    _t, gaps = short_run
    check_stage_contract(lambda: ProbeFilter(4), gaps, data)
    check_stage_contract(lambda: ProbeFaultMonitor(4), gaps, data)


@_SETTINGS
@given(data=split_points(4500))
def test_contract_crossings_and_pipeline(short_run, data):
    t, gaps = short_run
    f = ProbeFilter(4).process(*gaps)
    codes = ProbeFaultMonitor(4).process(*gaps)
    ins = [t, *[f[f"s{j}"] for j in range(1, 5)], *[codes[f"fault{j}"] for j in range(1, 5)]]
    check_stage_contract(lambda: CrossingDetector(4), ins, data)
    for speed in ("pair", "lsq"):
        check_stage_contract(
            functools.partial(
                GapPointPipeline, V, offset_m=1.0, initial_position_m=60.0, speed=speed
            ),
            [t, *gaps],
            data,
        )


@_SETTINGS
@given(data=split_points(40))
def test_contract_speed_and_position(short_run, data):
    t, gaps = short_run
    f = ProbeFilter(4).process(*gaps)
    codes = ProbeFaultMonitor(4).process(*gaps)
    cr = CrossingDetector(4).process(
        t, *[f[f"s{j}"] for j in range(1, 5)], *[codes[f"fault{j}"] for j in range(1, 5)]
    )
    # the estimator takes two event streams of different lengths: split each at its share
    n = len(cr["t_emit"])
    assert n >= 8
    ins = list(cr.values())
    cut = [min(s, n) for s in data]

    def run(stage, cuts):
        parts = []
        edges = [0, *cuts, n]
        for lo, hi in itertools.pairwise(edges):
            t_hi = cr["t_emit"][hi - 1] if hi > 0 else -1.0
            t_lo = cr["t_emit"][lo - 1] if lo > 0 else -1.0
            sel_c = slice(lo, hi)
            ks = (
                (cr["step_t"] > t_lo) & (cr["step_t"] <= t_hi)
                if hi > lo
                else np.zeros(len(cr["step_t"]), bool)
            )
            block = [a[sel_c] for a in ins[:8]] + [a[ks] for a in ins[8:]]
            parts.append(stage.process(*block))
        return {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}

    whole = run(PairSpeedEstimator(), [])
    chunked = run(PairSpeedEstimator(), cut)
    for k in whole:
        np.testing.assert_array_equal(whole[k], chunked[k], err_msg=k)
    m = len(whole["t"])
    check_stage_contract(
        lambda: PanelPositioner(offset_m=1.0, initial_position_m=60.0),
        [whole["t"], whole["speed_mps"]],
        [min(s, m) for s in data],
    )


def test_no_fault_accuracy_and_recall():
    ev, m = _run(_sim(speed_kmh=60.0, distance_m=60.0, points=[1, 2]))
    assert m["recall"] == 1.0 and m["precision"] == 1.0
    assert m["speed_err_kmh"]["max"] < 0.1
    assert m["position_err_m"]["max"] < 0.05
    assert m["width_err_mm"]["max"] < 3.0 and m["step_err_mm"]["max"] < 0.2
    assert set(ev["probes"]) == {"1-3"} and set(ev["status"]) == {"ok"}


@pytest.mark.parametrize("kmh", [5.0, 100.0])
def test_accuracy_low_and_high_speed(kmh):
    _, m = _run(_sim(speed_kmh=kmh, distance_m=30.0 if kmh < 10 else 60.0, seed=7))
    assert m["recall"] == 1.0 and m["precision"] == 1.0
    assert m["speed_err_pct"]["max"] < 0.5


def test_reverse_travel_reverses_probe_order():
    ev, m = _run(_sim(motion="reverse", speed_kmh=40.0, distance_m=50.0))
    assert m["recall"] == 1.0
    assert np.all(ev["speed_mps"] < 0) and np.all(ev["direction"] == -1)
    assert m["speed_err_kmh"]["max"] < 0.1
    # probe 4 leads in reverse: logical 1-3 is physical 2-4
    assert set(ev["probes"]) == {"2-4"}
    # probe 4 (logical 1) dead in reverse -> logical 3-4 = physical 1-2
    ev2, m2 = _run(
        _sim(
            motion="reverse",
            speed_kmh=40.0,
            distance_m=50.0,
            faults=(ProbeFault(1, 4, "dead", 0.0),),
        )
    )
    assert set(ev2["probes"]) == {"1-2"} and m2["speed_err_kmh"]["max"] < SPEED_TOL_KMH


SINGLE = {1: "3-4", 2: "3-4", 3: "1-2", 4: "1-2"}


@pytest.mark.parametrize("kind", ["dead", "stuck", "noisy", "dropout"])
@pytest.mark.parametrize("probe", [1, 2, 3, 4])
def test_single_probe_faults(kind, probe):
    sim = _sim(
        speed_kmh=60.0, distance_m=40.0, seed=probe, faults=(ProbeFault(1, probe, kind, 0.0),)
    )
    ev, m = _run(sim)
    assert m["recall"] == 1.0 and m["precision"] == 1.0
    good = np.isfinite(ev["speed_mps"])
    assert good.all()
    assert m["speed_err_kmh"]["max"] < SPEED_TOL_KMH
    # every event after the fault is marked uses the documented pair (dropouts may be
    # unmarked between bursts, then probes 1-3 are fine)
    used = set(ev["probes"])
    assert SINGLE[probe] in used
    assert used <= {SINGLE[probe], "1-3"}
    if kind in ("dead", "stuck", "noisy"):
        assert used == {SINGLE[probe]}


DOUBLE = {(1, 2): "3-4", (3, 4): "1-2", (1, 3): None, (1, 4): "2-3", (2, 3): "1-4", (2, 4): "1-3"}


@pytest.mark.parametrize(("pair", "expect"), list(DOUBLE.items()))
def test_double_probe_faults(pair, expect):
    faults = tuple(ProbeFault(1, p, "dead", 0.0) for p in pair)
    ev, m = _run(_sim(speed_kmh=60.0, distance_m=40.0, faults=faults))
    assert m["recall"] == 1.0
    if expect is None:
        assert np.all(np.isnan(ev["speed_mps"]))
        assert all(s.startswith("fault") and "alarm" in s for s in ev["status"])
    else:
        assert set(ev["probes"]) == {expect}
        assert m["speed_err_kmh"]["max"] < SPEED_TOL_KMH


def test_three_faulty_alarm():
    faults = tuple(ProbeFault(1, p, "stuck", 0.0) for p in (1, 2, 4))
    ev, _ = _run(_sim(speed_kmh=60.0, distance_m=30.0, faults=faults))
    assert len(ev["t"]) > 0 and np.all(np.isnan(ev["speed_mps"]))
    assert all("alarm" in s for s in ev["status"])


def test_choose_pair_rules():
    assert choose_pair(set()) == ((1, 3), "ok")
    assert choose_pair({1, 2, 3})[0] is None and choose_pair({1, 3})[0] is None
    assert choose_pair({4})[0] == (1, 2) and choose_pair({1})[0] == (3, 4)


def test_nan_and_landed_do_not_crash():
    sim = _sim(speed_kmh=30.0, distance_m=20.0)
    c = sim.recording.columns
    g2 = c["point1_gap2"].astype(np.float64)
    g2[::7] = np.nan
    ev = analyze_gaps(
        c["t"],
        {1: [c["point1_gap1"], g2, c["point1_gap3"], c["point1_gap4"]]},
        V,
        L,
        initial_position_m=60.0,
        speed="pair",
    )
    vt = np.interp(ev["t"], c["t"], c["truth_speed_mps"])
    assert len(ev["t"]) > 0
    assert np.all(np.abs(ev["speed_mps"] - vt) < SPEED_TOL_KMH / 3.6)
    assert all("probe 2" in s for s in ev["status"])
    ev, _ = _run(_sim(motion="landed", points=[1, 2]))
    assert len(ev["t"]) == 0


def test_stop_and_go_no_silent_wrong_speed():
    _ev, m = _run(_sim(motion="stop-and-go", speed_kmh=20.0, distance_m=40.0))
    assert m["precision"] == 1.0 and m["recall"] >= 0.9
    assert m["speed_err_kmh"]["max"] < SPEED_TOL_KMH


def test_bad_input_errors(tmp_path):
    from maglev_spd.cli import main
    from maglev_spd.recording import write_recording
    from maglev_spd.shortstator.run import gap_channels

    t = np.arange(100) / 5000.0
    rec = Recording(
        {"t": t, **{f"point1_gap{j}": np.full(100, 8.0) for j in (1, 2, 4)}}, path="r.parquet"
    )
    with pytest.raises(RecordingError, match="point1_gap3"):
        gap_channels(rec, V)
    with pytest.raises(RecordingError, match="no gap channels"):
        gap_channels(Recording({"t": t}), V)
    with pytest.raises(InputError, match="point 1"):
        analyze_gaps(t, {1: [np.zeros(100)] * 3}, V, L)
    with pytest.raises(InputError, match="point1_gap2"):
        analyze_gaps(t, {1: [np.zeros(100), np.zeros(99), np.zeros(100), np.zeros(100)]}, V, L)
    pipe = GapPointPipeline(V)
    with pytest.raises(InputError, match="probe 3: shape"):
        pipe.process(t, np.zeros(100), np.zeros(100), np.zeros((100, 1)), np.zeros(100))
    with pytest.raises(InputError, match="probe 2: shape"):
        pipe.process(t, np.zeros(100), np.zeros(99), np.zeros(100), np.zeros(100))
    with pytest.raises(InputError, match="must be numbers"):
        pipe.process(t, np.zeros(100), np.full(100, "x"), np.zeros(100), np.zeros(100))
    with pytest.raises(InputError, match="probe 1: shape"):
        pipe.process(t.reshape(10, 10), *[np.zeros((10, 10))] * 4)
    path = tmp_path / "r.parquet"
    write_recording(rec, path)
    with pytest.raises(SystemExit) as exc:
        main(["gaps", str(path), "-o", str(tmp_path / "e.parquet")])
    assert exc.value.code == 2


def test_cli_roundtrip(tmp_path):
    from maglev_spd.cli import main

    rec = tmp_path / "rec.parquet"
    ev = tmp_path / "ev.csv"
    for argv in (
        [
            "simulate",
            "shortstator",
            "-o",
            str(rec),
            "--points",
            "1,2",
            "--distance-m",
            "30",
            "--fault",
            "1:3:dead:0.1",
        ],
        ["gaps", str(rec), "-o", str(ev)],
        ["evaluate-gaps", str(rec), str(ev), "-o", str(tmp_path / "m.json")],
        ["report-gaps", str(rec), str(ev), "-o", str(tmp_path / "fig")],
    ):
        main(argv)
    assert (tmp_path / "rec.joints.parquet").exists()
    assert (tmp_path / "fig" / "fig5_speed.png").exists()
    header = ev.read_text().splitlines()[0]
    want = "t,point,joint,speed_mps,position_m,width_mm,step_mm,probes,status"
    assert header.replace('"', "") == want


def _crossings(probes, times, dur=0.003):
    n = len(probes)
    z = np.zeros(n, dtype=np.int64)
    tc = np.asarray(times, dtype=float)
    return [
        np.asarray(probes),
        tc,
        np.full(n, 15.0),
        np.full(n, 0.05),
        np.full(n, dur),
        z,
        z,
        tc + dur / 2,
        np.zeros(0),
        np.zeros(0, int),
        np.zeros(0, int),
        np.zeros(0),
    ]


def test_passage_cut_by_stream_start_or_end_is_dropped():
    # probe 4 alone, 2.6 ms after the first sample: probes 1-3 crossed before t0 (the
    # default 60 km/h run's "logical probes 2, 3, 4 faulty" alarm at t = 0.003 s, point 9)
    v = 60 / 3.6
    tc = 0.0026 + (np.array([0.0, 0.08, 0.16, 0.24]) - 0.24) / v
    est = PairSpeedEstimator(t0_s=0.0)
    ev = est.process(*_crossings([4], tc[3:]))
    nxt = 0.72 + np.array([0.0, 0.08, 0.16, 0.24]) / v
    ev2 = est.process(*_crossings([1, 2, 3, 4], nxt))
    assert len(ev["t"]) == 0 and list(ev2["status"]) == ["ok"]
    # the same lone crossing long after the start is a fault, not a cut passage
    late = PairSpeedEstimator(t0_s=-10.0)
    late.process(*_crossings([4], tc[3:]))
    ev3 = late.process(*_crossings([1, 2, 3, 4], nxt))
    assert len(ev3["t"]) == 2 and "alarm" in str(ev3["status"][0])
    # end: probes 1-2 of the last joint, then the recording ends
    est.process(*_crossings([1, 2], 1.44 + np.array([0.0, 0.08]) / v))
    assert len(est.flush()["t"]) == 0


def test_default_run_has_no_startup_alarm():
    # point 9 of the default line starts with probe 4 entering a joint (the others passed it)
    ev, m = _run(_sim(speed_kmh=60.0, distance_m=20.0, points=[9, 10]))
    assert all(s == "ok" for s in ev["status"]), set(ev["status"])
    assert m["recall"] == 1.0 and m["precision"] == 1.0


def test_numba_filter_matches_scipy_lfilter_with_zi():
    from scipy.signal import butter, lfilter, lfilter_zi

    from maglev_spd.dsp.shortstator_filters import hold_invalid

    rng = np.random.default_rng(4)
    x = 8.0 + rng.normal(0.0, 2.0, (4, 3000))
    x[:, rng.integers(0, 3000, 40)] = np.nan
    x[x < 0.05] = 0.0
    f = ProbeFilter(4)
    cuts = [0, 1, 700, 701, 2500, 3000]
    parts = [f.process(*x[:, lo:hi]) for lo, hi in itertools.pairwise(cuts)]
    b, a = butter(2, 1000.0 / 2500.0)
    for j in range(4):
        s = np.concatenate([p[f"s{j + 1}"] for p in parts])
        valid = np.isfinite(x[j]) & (x[j] > 0.05) & (x[j] < 29.95)
        held = hold_invalid(x[j], valid, x[j][np.flatnonzero(valid)[0]])
        ref, _ = lfilter(b, a, held, zi=lfilter_zi(b, a) * held[0])
        np.testing.assert_allclose(s, ref, rtol=0, atol=1e-12)
    # a broken reference (no steady-state start) is detected
    bad, _ = lfilter(b, a, held, zi=np.zeros(2))
    assert np.abs(s - bad).max() > 1e-3


@pytest.mark.parametrize("order", [1, 2, 4])
def test_fused_kernel_filters_as_the_filter_stage_at_every_order(order):
    # the kernel runs the default order 2 with its state in locals and any other order
    # generically: both give the filter stage's state and the crossing detector's events
    # from the filter stage's output, across blocks (a block boundary inside the chunk)
    sim = _sim(speed_kmh=60.0, distance_m=30.0, points=[1], seed=4)
    c = sim.recording.columns
    x = np.vstack([c[f"point1_gap{j}"] for j in range(1, 5)])
    x[1, ::41] = np.nan
    t = c["t"]
    fused = ProbeFilter(4, order=order), ProbeFaultMonitor(4), CrossingDetector(4)
    alone = ProbeFilter(4, order=order), ProbeFaultMonitor(4), CrossingDetector(4)
    got, want = [], []
    for lo in range(0, len(t), 1000):
        sl = slice(lo, lo + 1000)
        got.append(run_fused(*fused, t[sl], x[:, sl])["t_cross"])
        f = alone[0].process(*x[:, sl])
        codes = alone[1].process(*x[:, sl])
        s = [f[f"s{j}"] for j in range(1, 5)]
        want.append(alone[2].process(t[sl], *s, *[codes[f"fault{j}"] for j in range(1, 5)]))
    want_t = np.concatenate([w["t_cross"] for w in want])
    assert len(want_t) >= 4
    np.testing.assert_array_equal(np.concatenate(got), want_t)
    for k, v in alone[0].snapshot().items():
        np.testing.assert_array_equal(fused[0].snapshot()[k], v, err_msg=k)


_FAULT_SETS = {
    "dropout+noisy": (ProbeFault(1, 2, "dropout", 0.3), ProbeFault(1, 4, "noisy", 0.6)),
    "dead+stuck+drift": (
        ProbeFault(1, 1, "dead", 0.5, "max"),
        ProbeFault(1, 3, "stuck", 0.2),
        ProbeFault(1, 4, "drift", 0.1),
    ),
}


@pytest.mark.parametrize("faults", _FAULT_SETS)
@pytest.mark.parametrize("speed", ["pair", "lsq"])
def test_fused_kernel_equals_separate_stages(speed, faults):
    # seeded run with faults and NaNs: the fused pass (default; the four-probe kernel with
    # its state in locals) gives exactly the events and the sub-stage states of filter →
    # fault monitor → crossing detector run one by one (the general kernel, state in arrays)
    sim = _sim(speed_kmh=60.0, distance_m=40.0, points=[1], seed=3, faults=_FAULT_SETS[faults])
    c = sim.recording.columns
    gaps = [c[f"point1_gap{j}"].astype(np.float64) for j in range(1, 5)]
    gaps[0][::53] = np.nan
    t = c["t"]
    outs = []
    for fused in (True, False):
        pipe = GapPointPipeline(V, offset_m=1.0, initial_position_m=60.0, speed=speed, fused=fused)
        parts = [
            pipe.process(t[i : i + 777], *[g[i : i + 777] for g in gaps])
            for i in range(0, len(t), 777)
        ]
        parts.append(pipe.flush())
        outs.append(({k: np.concatenate([p[k] for p in parts]) for k in parts[0]}, pipe.snapshot()))
    (ev_f, st_f), (ev_s, st_s) = outs
    assert len(ev_f["t"]) >= 3 and any(s != "ok" for s in ev_f["status"])
    for k in ev_s:
        np.testing.assert_array_equal(ev_f[k], ev_s[k], err_msg=k)
    assert st_f.keys() == st_s.keys()
    for k in st_s:
        np.testing.assert_array_equal(st_f[k], st_s[k], err_msg=k)
