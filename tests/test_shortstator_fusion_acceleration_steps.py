"""TrainFusion's reported σ covers an acceleration step no event has told of yet (braking
that begins, or an acceleration that ends, between two sparse events): the output's
covariance adds ``σ_m² g gᵀ``, ``g = [τ²/2, τ, 1]`` from the last update; its mean is
unchanged."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_spd.shortstator.fusion import TrainFusion

from signals import map_events

FS = 1000.0
EMIT_S = 0.1


def _train(v0: float, t_step: float, accel_after: float, dur: float):
    """Cruise at ``v0`` [m/s], from ``t_step`` [s] accelerate at ``accel_after`` [m/s²]
    (negative: braking, never below standstill): time, position, speed."""
    t = np.arange(round(dur * FS)) / FS
    v = np.maximum(v0 + accel_after * np.clip(t - t_step, 0.0, None), 0.0)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1])) / FS])
    return t, x, v


def _events(t, x, v, t_events):
    """Exact events (position, speed) at ``t_events``, emitted ``EMIT_S`` later."""
    te = np.asarray(t_events, dtype=np.float64)
    pts = np.arange(len(te)) % 2 + 1
    return te, te + EMIT_S, pts, np.interp(te, t, x), np.interp(te, t, v)


@pytest.fixture(scope="module")
def braking_unseen():
    # 4 m/s, events every 0.4 s until 1.8 s, braking at 1 m/s² from 2 s, and no event
    # until 5 s: nothing tells the filter that the braking began
    t, x, v = _train(4.0, 2.0, -1.0, 6.0)
    ev = _events(t, x, v, np.r_[np.arange(0.2, 1.81, 0.4), 5.0])
    t_out = np.arange(round(6.0 * 200)) / 200.0
    gap = (t_out > 2.2) & (t_out < 5.0)
    return t, x, v, ev, gap


def _errors(f, t, x, v, ev):
    tr = f.process(t, *ev)
    pe = tr["position_m"] - np.interp(tr["t"], t, x)
    ve = tr["speed_mps"] - np.interp(tr["t"], t, v)
    return tr, pe, ve


def test_sigma_covers_braking_no_event_has_told_of(braking_unseen):
    t, x, v, ev, gap = braking_unseen
    tr, pe, ve = _errors(TrainFusion(event_delay_s=0.0), t, x, v, ev)
    g = gap[: len(tr["t"])]
    assert np.max(np.abs(pe[g])) > 0.5  # the causal mean cannot know: it cruises on
    assert np.all(np.abs(pe[g]) <= 2.0 * tr["position_std_m"][g])
    assert np.all(np.abs(ve[g]) <= 2.0 * tr["speed_std_mps"][g])
    # control: without the unseen-manoeuvre term it does not
    old, pe0, ve0 = _errors(
        TrainFusion(event_delay_s=0.0, unseen_manoeuvre_accel_std_mps2=0.0), t, x, v, ev
    )
    assert np.mean(np.abs(pe0[g]) <= 2.0 * old["position_std_m"][g]) < 0.8
    assert np.mean(np.abs(ve0[g]) <= 2.0 * old["speed_std_mps"][g]) < 0.8
    # output only: the mean track is the same
    np.testing.assert_array_equal(tr["position_m"], old["position_m"])
    np.testing.assert_array_equal(tr["speed_mps"], old["speed_mps"])


def test_sigma_covers_the_end_of_an_acceleration_between_events():
    # accelerating at 1 m/s² from 1 m/s, the acceleration ends at 2 s; events every 0.4 s
    # until 1.8 s, then none until 5 s
    t, x, v = _train(1.0, 0.0, 1.0, 6.0)
    v = np.where(t > 2.0, v[int(2.0 * FS)], v)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1])) / FS])
    ev = _events(t, x, v, np.r_[np.arange(0.2, 1.81, 0.4), 5.0])
    cover = {}
    for sm in (0.5, 0.0):
        f = TrainFusion(event_delay_s=0.0, unseen_manoeuvre_accel_std_mps2=sm)
        tr, pe, ve = _errors(f, t, x, v, ev)
        g = (tr["t"] > 2.2) & (tr["t"] < 5.0)
        assert np.max(np.abs(pe[g])) > 0.5
        cover[sm] = (
            np.mean(np.abs(pe[g]) <= 2.0 * tr["position_std_m"][g]),
            np.mean(np.abs(ve[g]) <= 2.0 * tr["speed_std_mps"][g]),
        )
    assert cover[0.5] == (1.0, 1.0)
    assert max(cover[0.0]) < 0.8


def test_unseen_manoeuvre_sigma_grows_as_a_step_from_the_last_update(braking_unseen):
    t, _x, _v, ev, _gap = braking_unseen
    sm = 0.5
    a = TrainFusion(event_delay_s=0.0).process(t, *ev)
    b = TrainFusion(event_delay_s=0.0, unseen_manoeuvre_accel_std_mps2=0.0).process(t, *ev)
    k = np.flatnonzero((a["t"] > 2.5) & (a["t"] < 4.9))
    tau = a["t"][k] - ev[0][4]  # since the last update (the event at 1.8 s)
    grow_p = np.sqrt(a["position_std_m"][k] ** 2 - b["position_std_m"][k] ** 2)
    grow_v = np.sqrt(a["speed_std_mps"][k] ** 2 - b["speed_std_mps"][k] ** 2)
    np.testing.assert_allclose(grow_p, sm * tau**2 / 2, rtol=1e-6)
    np.testing.assert_allclose(grow_v, sm * tau, rtol=1e-6)


def test_smoother_after_the_last_event_allows_the_step_too(braking_unseen):
    t, x, _v, ev, _gap = braking_unseen
    # only the events before the braking: the smoother extrapolates past the last one
    keep = ev[0] < 2.1
    evs = tuple(a[keep] for a in ev)
    grid = np.arange(2.5, 5.0, 0.05)
    sds = {}
    for sm in (0.5, 0.0):
        f = TrainFusion(event_delay_s=0.0, unseen_manoeuvre_accel_std_mps2=sm, store_history=True)
        f.process(t, *evs)
        out = f.smoothed(grid)
        err = np.abs(out["position_m"] - np.interp(grid, t, x))
        sds[sm] = np.mean(err <= 2.0 * out["position_std_m"])
    assert sds[0.5] == 1.0
    assert sds[0.0] < 0.8


def _holdout_events(name: str):
    """A short-stator suite case's recording and its default chain's events (with the map,
    started at the truth)."""
    from maglev_spd.config import LineConfig, VehicleConfig
    from maglev_spd.evaluation.suite_shortstator import parse_case, simulate_case

    sim = simulate_case(parse_case(f"shortstator/{name}"))
    return sim, map_events(sim, VehicleConfig(), LineConfig())


def _fused_errors(sim, ev):
    """The fused track's position [m] and speed [m/s] errors against the truth."""
    from maglev_spd.config import VehicleConfig
    from maglev_spd.shortstator.fusion import event_inputs

    vehicle = VehicleConfig()
    c = sim.recording.columns
    tr = TrainFusion(n_points=len(vehicle.levitation_points)).process(
        c["t"], *event_inputs(ev, vehicle.gap_sensor.probe_offsets_mm)
    )
    pe = tr["position_m"] - np.interp(tr["t"], c["t"], c["truth_position_m"])
    ve = tr["speed_mps"] - np.interp(tr["t"], c["t"], c["truth_speed_mps"])
    return pe, ve


def test_an_event_without_a_speed_is_not_used():
    """The holdout's accelerate/missed-spurious/40-70/seed102 (≈ 3 s): point 1's garbled
    passage at 9.34 s has its speed withheld (a bump too long for it) and a position 0.21 m
    off (a rail feature 30 ms before was named the joint). With no speed to contradict it,
    the manoeuvre retry would take the jump for an acceleration step and run the track
    metres off. An event without a speed is not used."""
    sim, ev = _holdout_events("accelerate/missed-spurious/40-70/seed102")
    withheld = np.isnan(ev["speed_mps"]) & np.isfinite(ev["position_m"])
    assert np.any(withheld & (np.abs(ev["t"] - 9.3405) < 1e-3))
    pe, ve = _fused_errors(sim, ev)
    assert np.nanmax(np.abs(pe)) < 0.2 and np.nanmax(np.abs(ve)) < 0.5


def test_a_garbled_passage_without_speeds_leaves_the_track_alone():
    """The holdout's brake/missed-spurious/70-100/seed100 (≈ 3 s): at 92 km/h a rail feature
    0.1 m before a joint garbles points 17 and 25's passages into four events each, two of
    them with withheld speeds, positions 0.1 m off and 2–4 ms apart; right after the
    start, taken as positions, they would run the track fast and off."""
    sim, ev = _holdout_events("brake/missed-spurious/70-100/seed100")
    assert np.sum(np.isnan(ev["speed_mps"]) & (ev["t"] < 1.0)) == 4
    pe, ve = _fused_errors(sim, ev)
    assert np.nanmax(np.abs(pe)) < 0.2 and np.nanmax(np.abs(ve)) < 0.5


def test_a_speed_outlier_ms_after_the_last_update_is_no_manoeuvre():
    # 100 km/h, an event every 7 ms with noisy speeds (σ 0.016 m/s, the filter's R_v there),
    # one of them 0.07-0.09 m/s high: an acceleration step cannot move the speed that far
    # in 7 ms (a 1 m/s² step: 7 mm/s, 13 mm/s with the centroid's lever), so it is an
    # outlier and the track's acceleration stays near 0 (taken for a 2-2.5 m/s² step, it
    # would put the speed 0.24-0.29 m/s off until the next events)
    t, x, v = _train(27.78, 99.0, 0.0, 1.2)
    for seed, high in ((4, 0.07), (3, 0.09)):
        te, tem, pts, xe, ve = _events(t, x, v, np.arange(0.01, 1.19, 0.007))
        ve = ve + np.random.default_rng(seed).normal(0.0, 0.016, len(ve))
        k = len(te) // 2
        ve[k] = v[0] + high
        lever = np.full(len(te), 0.12)
        lever[k] = 0.16  # probes 2-3-4 (probe 1 dead, as in the harsh whole-train run)
        tr = TrainFusion(event_delay_s=0.0).process(t, te, tem, pts, xe, ve, None, None, lever)
        after = (tr["t"] > te[k] + EMIT_S) & (tr["t"] < te[k] + EMIT_S + 0.05)
        assert tr["used"][k] == 2  # rejected by the gate
        assert np.max(np.abs(tr["accel_mps2"][after])) < 0.3
        speed_err = tr["speed_mps"] - np.interp(tr["t"], t, v)
        assert np.max(np.abs(speed_err[after])) < 0.03


def _start_on_a_slip(points):
    """3 m/s, events every 0.4 s from ``points`` in turn; the first one 12 m off (a map
    joint a panel off), the filter starts on it: time, position, events."""
    t, x, v = _train(3.0, 99.0, 0.0, 6.0)
    ev_t, ev_te, _pts, ev_x, ev_v = _events(t, x, v, np.arange(0.2, 5.9, 0.4))
    ev_x[0] += 12.0
    pts = np.array([points[i % len(points)] for i in range(len(ev_t))])
    return t, x, (ev_t, ev_te, pts, ev_x, ev_v)


def test_rejected_events_of_two_points_that_agree_restart_the_filter():
    t, x, ev = _start_on_a_slip([1, 2])
    tr = TrainFusion(event_delay_s=0.0).process(t, *ev)
    # the 3 right events after it are rejected, agree, and the filter restarts at the
    # third (before: at the 8th, the track 12 m off for 3.2 s)
    assert list(tr["used"][:5]) == [1, 2, 2, 1, 1]
    err = np.abs(tr["position_m"] - np.interp(tr["t"], t, x))
    assert np.max(err[tr["t"] > ev[1][3] + 0.01]) < 0.01


def test_rejected_events_of_one_point_do_not_restart_the_filter():
    # one point's events may all share its own slip: another point must agree
    t, _x, ev = _start_on_a_slip([1])
    tr = TrainFusion(event_delay_s=0.0, point_gate_after=99).process(t, *ev)
    assert list(tr["used"][:9]) == [1, 2, 2, 2, 2, 2, 2, 2, 1]
