"""Per-probe lag learned online (shortstator.probe_model) and used by the lsq speed."""

import numpy as np
import pytest

from maglev_spd.config import LineConfig, ShortStatorLineConfig, VehicleConfig
from maglev_spd.errors import InputError
from maglev_spd.shortstator.pipeline import analyze_gaps, point_pipeline
from maglev_spd.shortstator.probe_model import ProbeTimingModel, lag_delay_s
from maglev_spd.simulation.shortstator import (
    SensorImperfections,
    ShortStatorScenario,
    simulate_shortstator,
)

X_MM = (0.0, 30.0, 70.0, 130.0)
LAG_S = np.array([50e-6, 200e-6, 80e-6, 120e-6])


def _passages(model, lengths, v0=25.0, accel=0.0, n=60, seed=0):
    """Feed ``n`` passages over panels drawn from ``lengths`` at constant acceleration."""
    rng = np.random.default_rng(seed)
    x = np.array(X_MM) / 1000.0
    t, v = 0.0, v0
    for _ in range(n):
        tc = t + x / v - accel * x**2 / (2 * v**3) + LAG_S + rng.normal(0, 2e-6, 4)
        tcorr = tc - model.lags_s()
        v_hat = 1.0 / np.polyfit(x, tcorr, 1)[0]
        model.process(tc, np.ones(4, bool), np.array(v_hat))
        length = float(rng.choice(lengths))
        dt = (-v + np.sqrt(v * v + 2 * accel * length)) / accel if accel else length / v
        t, v = t + dt, v + accel * dt


@pytest.mark.parametrize("accel", [0.0, 1.0, -1.0])
def test_lags_are_learned_from_panel_lengths(accel):
    model = ProbeTimingModel(X_MM, (12.0, 7.5, 3.2))
    v0, n = {0.0: (25.0, 60), 1.0: (10.0, 60), -1.0: (28.0, 30)}[accel]
    _passages(model, (12.0, 7.5, 3.2), v0=v0, accel=accel, n=n)
    err = model.lags_s() - (LAG_S - LAG_S.mean())
    assert np.abs(err).max() < 5e-6
    assert model.n_updates >= 20
    assert np.all(model.lag_sd_s() < 5e-6)


def test_without_panel_lengths_only_the_part_off_the_line_is_learned():
    model = ProbeTimingModel(X_MM)
    _passages(model, (12.0,))
    x = np.array(X_MM) / 1000.0
    want = LAG_S - np.polyval(np.polyfit(x, LAG_S, 1), x)
    assert np.abs(model.lags_s() - want).max() < 5e-6
    # the linear part (which biases the speed) stays unknown: none is learned
    true_slope = np.polyfit(x, LAG_S, 1)[0]
    assert abs(np.polyfit(x, model.lags_s(), 1)[0]) < 0.05 * abs(true_slope)


def test_bad_parameters_are_refused():
    with pytest.raises(InputError):
        ProbeTimingModel((0.0, 0.0))
    with pytest.raises(InputError):
        ProbeTimingModel(X_MM, (-1.0,))
    with pytest.raises(InputError):
        ProbeTimingModel(X_MM).process(np.zeros(3), np.ones(3, bool), np.array(1.0))


def _case(seed=5):
    vehicle = VehicleConfig.model_validate({"gap_sensor": {"probe_offsets_mm": list(X_MM)}})
    line = LineConfig(shortstator=ShortStatorLineConfig(panel_lengths_m=[9.0, 6.2, 3.1]))
    imp = SensorImperfections(
        lag_s=tuple(LAG_S),
        gain=(1.0, 1.05, 0.95, 1.0),
        offset_mm=(0.0, 1.2, -1.4, 0.5),
        footprint="cylinder",
    )
    sc = ShortStatorScenario(
        motion="constant",
        speed_kmh=90.0,
        distance_m=200.0,
        points=[1],
        sensor=imp,
        seed=seed,
        panel_weights=None,
    )
    return vehicle, line, simulate_shortstator(vehicle, line, sc)


def test_a_lagged_sensor_gives_right_speeds_and_no_inconsistent_probe():
    vehicle, line, sim = _case()
    c = sim.recording.columns
    chans = {1: [c[f"point1_gap{j}"] for j in range(1, 5)]}
    ev = analyze_gaps(c["t"], chans, vehicle, line, joint_map=sim.joints)
    vt = np.interp(ev["t"], c["t"], c["truth_speed_mps"])
    err_kmh = np.abs(ev["speed_mps"] - vt) * 3.6
    late = ev["t"] > ev["t"][0] + 2.0  # after the model's first passages
    assert np.nanmedian(err_kmh[late]) < 0.1 and np.nanmax(err_kmh[late]) < 0.5
    assert not any("inconsistent" in s or "no crossing" in s for s in ev["status"][late])


def test_chunked_equals_whole_with_a_lagged_sensor():
    vehicle, line, sim = _case(seed=6)
    c = sim.recording.columns
    gaps = [c[f"point1_gap{j}"] for j in range(1, 5)]

    def run(block):
        pipe = point_pipeline(
            vehicle,
            line,
            1,
            initial_position_m=float(c["truth_position_m"][0]),
            initial_speed_mps=None,
            t0_s=float(c["t"][0]),
            joint_map=sim.joints,
        )
        parts = [
            pipe.process(c["t"][i : i + block], *[g[i : i + block] for g in gaps])
            for i in range(0, len(c["t"]), block)
        ]
        parts.append(pipe.flush())
        return np.concatenate([p["speed_mps"] for p in parts]), pipe.probe_lags_s

    v1, lag1 = run(len(c["t"]))
    v2, lag2 = run(1237)
    np.testing.assert_array_equal(v1, v2)
    np.testing.assert_array_equal(lag1, lag2)
    assert np.abs(lag1 - (LAG_S - LAG_S.mean())).max() < 40e-6


def test_commissioned_lags_are_the_start_and_are_still_learned():
    wrong = LAG_S[::-1].copy()  # a stale commissioning: the online estimate takes over
    model = ProbeTimingModel(X_MM, (12.0, 7.5, 3.2), initial_lags_s=tuple(wrong))
    np.testing.assert_allclose(model.lags_s(), wrong - wrong.mean())
    _passages(model, (12.0, 7.5, 3.2))
    assert np.abs(model.lags_s() - (LAG_S - LAG_S.mean())).max() < 5e-6
    with pytest.raises(InputError):
        ProbeTimingModel(X_MM, initial_lags_s=(1e-4, 2e-4))


def test_a_commissioned_vehicle_starts_without_the_lag_bias():
    vehicle, line, sim = _case()
    c = sim.recording.columns
    chans = {1: [c[f"point1_gap{j}"] for j in range(1, 5)]}
    errs = []
    for lag_s in (None, list(LAG_S)):  # the simulator's lags are time constants, as in toml
        v = vehicle.model_copy(deep=True)
        v.gap_sensor.probe_lag_s = lag_s
        pipe = point_pipeline(v, line, 1, initial_position_m=0.0, initial_speed_mps=None, t0_s=0.0)
        delay = np.array(lag_delay_s(lag_s, 5000.0)) if lag_s else np.zeros(4)
        np.testing.assert_allclose(pipe.probe_lags_s, delay - delay.mean())
        ev = analyze_gaps(c["t"], chans, v, line, joint_map=sim.joints)
        vt = np.interp(ev["t"], c["t"], c["truth_speed_mps"])
        errs.append(np.abs(ev["speed_mps"] - vt)[:3] * 3.6)
    # the first passage, before any lag is learned: 0.66 km/h biased without, 0.07 with
    assert errs[0][0] > 0.4
    assert errs[1].max() < 0.3 and errs[1][0] < 0.2


def test_the_driver_reports_each_points_learned_lags():
    from maglev_spd.shortstator.driver import GapsDriver

    vehicle, line, sim = _case(seed=6)
    c = sim.recording.columns
    gaps = [c[f"point1_gap{j}"] for j in range(1, 5)]
    kw = dict(initial_position_m=float(c["truth_position_m"][0]), joint_map=sim.joints)
    driver = GapsDriver(vehicle, line, [1], **kw)
    driver.feed(c["t"], {1: gaps})
    driver.finish()
    pipe = point_pipeline(vehicle, line, 1, initial_speed_mps=None, t0_s=float(c["t"][0]), **kw)
    pipe.process(c["t"], *gaps)
    pipe.flush()
    assert list(driver.probe_lags_s) == [1]
    np.testing.assert_array_equal(driver.probe_lags_s[1], pipe.probe_lags_s)
    assert np.abs(driver.probe_lags_s[1] - (LAG_S - LAG_S.mean())).max() < 40e-6


def test_gaps_summary_prints_the_learned_lags(tmp_path, capsys, monkeypatch):
    from maglev_spd.cli import main
    from maglev_spd.cli import shortstator as cli_shortstator

    monkeypatch.setattr(cli_shortstator.console, "width", 200)  # no wrapped cells
    rec = tmp_path / "rec.parquet"
    main(["simulate", "shortstator", "-o", str(rec), "--distance-m", "60", "--points", "1"])
    capsys.readouterr()
    main(["gaps", str(rec), "-o", str(tmp_path / "ev.parquet")])
    out = capsys.readouterr().out
    assert "lags" in out and "µs" in out  # the header (rich may wrap it)
    rows = [line.split("\u2502") for line in out.splitlines() if line.count("\u2502") == 9]
    row = next(cells for cells in rows if cells[1].strip() == "1")
    lags = [float(w) for w in row[-2].split()]
    assert len(lags) == 4 and abs(sum(lags)) <= 2  # relative to the probes' mean


def _named_passages(model, lengths, n=30, scale=1.0, name=True, seed=1):
    """As :func:`_passages` at constant speed, each passage named on the map (its joint's
    position, the distances times ``scale``) when ``name``."""
    rng = np.random.default_rng(seed)
    x = np.array(X_MM) / 1000.0
    t, v, joint_m = 0.0, 25.0, 100.0
    for _ in range(n):
        tc = t + x / v + LAG_S + rng.normal(0, 2e-6, 4)
        v_hat = 1.0 / np.polyfit(x, tc - model.lags_s(), 1)[0]
        model.process(tc, np.ones(4, bool), np.array(v_hat))
        if name:
            model.locate(joint_m)
        length = float(rng.choice(lengths))
        t, joint_m = t + length / v, joint_m + scale * length


def test_map_named_passages_teach_the_lags_where_the_vote_cannot():
    close = (19.13, 19.03)  # too close for the vote to tell apart
    voted = ProbeTimingModel(X_MM, close)
    _named_passages(voted, close, name=False)
    assert voted.n_updates == 0
    named = ProbeTimingModel(X_MM, close, map_feed=True)
    _named_passages(named, close)
    assert named.n_updates >= 20
    assert np.abs(named.lags_s() - (LAG_S - LAG_S.mean())).max() < 5e-6
    # from the third passage on: three passages of its own after five
    early = ProbeTimingModel(X_MM, close, map_feed=True)
    _named_passages(early, close, n=5)
    assert early.n_updates == 3


def test_a_named_distance_the_speeds_do_not_explain_is_not_used():
    model = ProbeTimingModel(X_MM, (), map_feed=True)
    _named_passages(model, (12.0, 7.5), scale=1.5)  # wrong names: 50 % off
    assert model.n_updates == 0


def test_unnamed_passages_learn_as_without_the_map():
    a = ProbeTimingModel(X_MM, (12.0, 7.5, 3.2))
    b = ProbeTimingModel(X_MM, (12.0, 7.5, 3.2), map_feed=True)
    _named_passages(a, (12.0, 7.5, 3.2), name=False)
    _named_passages(b, (12.0, 7.5, 3.2), name=False)
    # (the same votes; step 2 runs at the next passage, after this one's step 3)
    np.testing.assert_allclose(a.lags_s(), b.lags_s(), rtol=0, atol=0.5e-6)
    assert a.n_updates - 1 <= b.n_updates <= a.n_updates
    assert b.n_updates > 0
