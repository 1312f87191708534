"""TrainFusion through stops and restarts: the reported σ covers a restart no event has told
of yet (the acceleration is released after ``stand_release_s``), and the events' own
acceleration fit places the stop."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_spd.errors import InputError
from maglev_spd.evaluation.suite_shortstator import restart_windows
from maglev_spd.shortstator.fusion import TrainFusion

from signals import stop_and_go_train

FS = 1000.0
#: emission latency of the synthetic events [s]
EMIT_S = 0.1


def _truth(v0=3.0, t_brake=1.0, decel=1.0, stand_s=2.0, accel=0.8, dur=12.0, v_top=np.inf):
    """Cruise at ``v0``, brake to a stop, stand, accelerate (up to ``v_top``, then cruise):
    time, position, speed, accel."""
    t = np.arange(round(dur * FS)) / FS
    t_stop = t_brake + v0 / decel
    t_go = t_stop + stand_s
    a = np.where((t >= t_brake) & (t < t_stop), -decel, 0.0)
    a = np.where(t >= t_go, accel, a)
    a = np.where((t >= t_go) & (t >= t_go + v_top / accel), 0.0, a)
    v = np.concatenate([[v0], v0 + np.cumsum(a[:-1]) / FS])
    v = np.where((t >= t_stop) & (t < t_go), 0.0, v)
    x = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1])) / FS])
    return t, x, v, a


def _events(t, x, v, a, crossings_m, *, seed=0, sigma_v=0.008, sigma_a=0.01, with_accel=True):
    """A joint event wherever the train reaches one of ``crossings_m`` (the train reference
    positions at which some point crosses a joint), with the speed (and below 3.5 m/s the
    acceleration fit) measured with noise."""
    rng = np.random.default_rng(seed)
    te = np.interp(crossings_m, x[np.r_[True, np.diff(x) > 0]], t[np.r_[True, np.diff(x) > 0]])
    ve = np.interp(te, t, v) + rng.normal(0.0, sigma_v, len(te))
    ae = np.interp(te, t, a) + rng.normal(0.0, sigma_a, len(te))
    ae = np.where(with_accel & (np.abs(ve) < 3.5), ae, np.nan)
    pts = np.arange(len(te)) % 4 + 1
    return te, te + EMIT_S, pts, np.asarray(crossings_m, float), ve, ae


def _run(f, t, ev):
    return f.process(t, *ev)


@pytest.fixture(scope="module")
def restart_case():
    t, x, v, a = _truth()
    x_stop = x[np.flatnonzero(v == 0.0)[0]]
    # crossings every 0.6 m, none from 0.3 m before the stop to 2.5 m after it: the
    # restart (0.8 m/s²) goes unseen for 2.5 s
    cross = np.arange(0.3, x[-1], 0.6)
    cross = cross[(cross < x_stop - 0.3) | (cross > x_stop + 2.5)]
    return t, x, v, a, _events(t, x, v, a, cross)


def _restart_window(t, x, v, ev, tr):
    rw = restart_windows(tr["t"], t, v, ev[0], ev[1])
    err = tr["position_m"] - np.interp(tr["t"], t, x)
    return rw, err


def test_sigma_covers_an_unseen_restart(restart_case):
    t, x, v, _a, ev = restart_case
    tr = _run(TrainFusion(event_delay_s=0.0), t, ev)
    rw, err = _restart_window(t, x, v, ev, tr)
    assert rw.sum() > 200  # over a second of restart before the next event is emitted
    assert np.max(np.abs(err[rw])) > 1.0  # the causal track cannot know: it stands
    # ... but it says so: |error| ≤ 2σ at every sample of the restart window
    assert np.all(np.abs(err[rw]) <= 2.0 * tr["position_std_m"][rw])
    assert np.all(
        np.abs(tr["speed_mps"][rw] - np.interp(tr["t"][rw], t, v)) <= 2.0 * tr["speed_std_mps"][rw]
    )
    # the track's mean stands (the restart's direction and time are unknown)
    assert np.ptp(tr["position_m"][rw]) < 1e-9
    assert np.all(tr["speed_mps"][rw] == 0.0)
    # control: without the release (the previous behaviour) σ stays at the stop's
    old = _run(
        TrainFusion(event_delay_s=0.0, stand_release_s=np.inf, unseen_manoeuvre_accel_std_mps2=0.0),
        t,
        ev,
    )
    assert np.mean(np.abs(err[rw]) <= 2.0 * old["position_std_m"][rw]) < 0.5


def test_release_waits_for_the_dwell(restart_case):
    t, _x, v, _a, ev = restart_case
    # (the unseen-manoeuvre σ off: it grows from the last update, not from the release)
    f = TrainFusion(event_delay_s=0.0, stand_release_s=1.0, unseen_manoeuvre_accel_std_mps2=0.0)
    tr = _run(f, t, ev)
    t_stop = t[np.flatnonzero(v == 0.0)[0]]
    sd = tr["position_std_m"]
    first = (tr["t"] > t_stop + 0.1) & (tr["t"] < t_stop + 0.95)
    later = (tr["t"] > t_stop + 1.2) & (tr["t"] < t_stop + 1.9)
    assert np.ptp(sd[first]) < 1e-9 and np.all(tr["speed_std_mps"][first] == 0.0)
    assert np.all(np.diff(sd[later]) > 0) and sd[later][-1] > sd[first][-1] + 0.05
    # σ_p grows as the released acceleration's σ·τ²/2 (τ from the release)
    k = np.flatnonzero(later)[-1]
    tau = tr["t"][k] - (t_stop + 1.0)
    grow = np.sqrt(sd[k] ** 2 - sd[first][-1] ** 2)
    assert grow == pytest.approx(0.5 * 1.0 * tau**2, rel=0.1)


def test_event_acceleration_places_the_stop():
    # cruise at 2.5 m/s, brake at 1 m/s² from t = 1 s: crossings sparse (one per 1.1 m),
    # the last 0.3 s into the braking, then nothing until well after the stop
    t, x, v, a = _truth(v0=2.5, stand_s=8.0, dur=10.0)
    x_stop = x[np.flatnonzero(v == 0.0)[0]]
    cross = np.arange(0.2, x_stop - 2.0, 1.1)
    cross = np.r_[cross[cross < x[1300]], x[1150], x[1300]]
    stand = (t > t[np.flatnonzero(v == 0.0)[0]] + 0.5) & (t < 9.0)
    errs = {}
    for with_accel, k_a in ((True, 0.0), (False, 0.0), (True, None)):
        e = []
        for seed in range(5):
            ev = _events(t, x, v, a, cross, seed=seed, with_accel=with_accel)
            # these fits are exact but for their noise: probes exactly at their offsets
            # (k_a = 0); None: the default k_a, which allows for misplaced probes
            kw = {} if k_a is None else {"sigma_event_accel_v2_per_m": k_a}
            tr = _run(TrainFusion(event_delay_s=0.0, output_rate_hz=100.0, **kw), t, ev)
            g = np.isin(np.round(tr["t"] * FS), np.round(t[stand] * FS))
            err = np.abs(tr["position_m"][g] - x_stop)
            if k_a is None:
                # the fits trusted less: a stop placed worse, but within the σ it reports
                assert np.all(err <= 2.0 * tr["position_std_m"][g])
            e.append(np.max(err))
        errs[with_accel, k_a] = max(e)
    # the stop 2 m after the last event, within ~σ_a·d/|a| + speed noise (5 seeds' worst)
    assert errs[True, 0.0] < 0.1
    assert errs[False, 0.0] > 3.0 * errs[True, 0.0]  # the speeds alone place it much worse
    assert errs[True, 0.0] < errs[True, None] < errs[False, 0.0]


def test_acceleration_fits_of_misplaced_probes_do_not_steer_the_speed():
    # braking from 4.5 m/s at 1 m/s², an event every 1.2 m; each point's acceleration fit
    # carries its probes' fixed placement error, b·v² (0.016 m/s² per 0.1 mm at 1 m/s)
    t, x, v, a = _truth(v0=4.5, t_brake=1.0, decel=1.0, stand_s=1.0, dur=5.0)
    cross = np.arange(0.2, x[v > 0.3][-1], 1.2)
    worst: dict[object, list[float]] = {0.0: [], None: []}
    for seed in range(5):
        te, tem, pts, xe, ve, ae = _events(t, x, v, a, cross, seed=seed)
        ae = ae + np.array([0.0, 0.016, 0.016, -0.008, 0.024])[pts] * ve**2
        for k_a in worst:
            kw = {} if k_a is None else {"sigma_event_accel_v2_per_m": k_a}
            f = TrainFusion(event_delay_s=0.0, output_rate_hz=100.0, **kw)
            tr = _run(f, t, (te, tem, pts, xe, ve, ae))
            # after the braking's onset (its own manoeuvre), while the train still moves
            ok = (tr["t"] > 2.2) & (tr["t"] < te[-1])
            k = np.round(tr["t"][ok] * FS).astype(int)
            worst[k_a].append(float(np.max(np.abs(tr["speed_mps"][ok] - v[k]))))
    # taken at their noise alone the fits steer the speed 0.14 m/s off between events
    assert np.mean(worst[0.0]) > 0.1
    assert np.mean(worst[None]) < 0.5 * np.mean(worst[0.0])
    assert np.mean(worst[None]) < 0.07


def _crawl_restart(v_top, x_first):
    """A crawl at 2.2 m/s, a stop and a restart at 0.8 m/s² up to ``v_top``: crossings every
    0.6 m before the stop, one ``x_first`` [m] after it, the next 5 m after it (1–2 s
    later), then every 0.6 m — and the samples from the first to the next one's emission."""
    t, x, v, a = _truth(v0=2.2, stand_s=2.0, dur=14.0, v_top=v_top)
    x_stop = x[np.flatnonzero(v == 0.0)[0]]
    cross = np.r_[np.arange(0.3, x_stop - 0.3, 0.6), x_stop + x_first, x_stop + 5.0]
    cross = np.r_[cross, np.arange(x_stop + 5.6, x[-1], 0.6)]
    ev = _events(t, x, v, a, cross)
    k = len(cross[cross < x_stop]) + 1
    return t, x, v, ev, (ev[1][k - 1], ev[1][k])


def test_speed_up_is_not_extrapolated_past_the_last_cruising_speed():
    # the restart's acceleration ends at the speed cruised before the stop, 1 s before the
    # next event: the output holds that speed instead of carrying the acceleration on
    t, x, v, ev, (t0, t1) = _crawl_restart(v_top=2.2, x_first=0.9)
    gap = {}
    for cruise in (0.1, 0.0):
        tr = _run(TrainFusion(event_delay_s=0.0, cruise_accel_mps2=cruise), t, ev)
        w = (tr["t"] > t0) & (tr["t"] < t1)
        err = tr["position_m"][w] - np.interp(tr["t"][w], t, x)
        gap[cruise] = np.max(np.abs(err))
        verr = tr["speed_mps"][w] - np.interp(tr["t"][w], t, v)
        assert np.all(np.abs(err) <= 2.0 * tr["position_std_m"][w])
        assert np.all(np.abs(verr) <= 2.0 * tr["speed_std_mps"][w])
    assert gap[0.1] < 0.02  # the speed-up ends where the crawl's speed was
    assert gap[0.0] > 0.3  # off: the acceleration carried on for 1 s (0.5·0.8·1² m)


def test_sigma_covers_a_speed_up_beyond_the_last_cruising_speed():
    # the train speeds up past its old crawl speed (to 4.4 m/s): the output's mean stops
    # accelerating at 2.2 m/s, but its σ covers the acceleration that carries on
    t, x, v, ev, (t0, t1) = _crawl_restart(v_top=4.4, x_first=2.4)
    tr = _run(TrainFusion(event_delay_s=0.0, cruise_accel_mps2=0.1), t, ev)
    w = (tr["t"] > t0) & (tr["t"] < t1)
    err = tr["position_m"][w] - np.interp(tr["t"][w], t, x)
    verr = tr["speed_mps"][w] - np.interp(tr["t"][w], t, v)
    assert np.max(np.abs(err)) > 0.2  # the mean does not know
    assert np.all(np.abs(err) <= 2.0 * tr["position_std_m"][w])
    assert np.all(np.abs(verr) <= 2.0 * tr["speed_std_mps"][w])


def _cruise_with_gap(slip_m=12.0):
    """3 m/s, crossings every 0.6 m but none for 10 s (the prediction's σ grows to metres),
    then one event a panel off (``slip_m``), then every 0.6 m again: time, position,
    events, the slipped event's index."""
    t = np.arange(round(20 * FS)) / FS
    v = np.full(len(t), 3.0)
    x, a = 3.0 * t, np.zeros(len(t))
    cross = np.r_[np.arange(0.3, 10.0, 0.6), 40.0, np.arange(40.6, 58.0, 0.6)]
    ev = list(_events(t, x, v, a, cross, with_accel=False))
    k = int(np.flatnonzero(cross == 40.0)[0])
    ev[3] = ev[3].copy()
    ev[3][k] += slip_m
    return t, x, tuple(ev), k


def test_flagged_event_the_prediction_cannot_check_is_not_taken_at_millimetres():
    t, x, ev, k = _cruise_with_gap()
    flag = np.zeros(len(ev[0]), dtype=bool)
    flag[k] = True
    res = {}
    for name, fl in (("flagged", flag), ("unflagged", None)):
        tr = TrainFusion(event_delay_s=0.0).process(t, *ev, fl)
        w = (tr["t"] > ev[1][k]) & (tr["t"] < ev[1][k + 1])
        err = tr["position_m"][w] - np.interp(tr["t"][w], t, x)
        res[name] = (np.mean((err / tr["position_std_m"][w]) ** 2), tr["position_std_m"][w][0])
    # unflagged, the slip is taken at σ ≈ 2 mm: NEES ≈ 1e7
    assert res["unflagged"][1] < 0.005 and res["unflagged"][0] > 1e6
    # flagged it counts with flagged_position_std_m (0.3 m) more noise
    assert res["flagged"][1] == pytest.approx(0.3, abs=0.02)
    assert res["flagged"][0] < res["unflagged"][0] / 1000


def test_flagged_events_the_prediction_checks_count_in_full():
    # dense events, every other one flagged (not the first ones, nor the first after the
    # gap: nothing checks those): the prediction (σ ≪ 1 m) checks each flagged one, so the
    # track is the unflagged one exactly
    t, _x, ev, k = _cruise_with_gap(slip_m=0.0)
    flag = np.arange(len(ev[0])) % 2 == 1
    flag[:5] = False
    flag[k] = False
    a = TrainFusion(event_delay_s=0.0).process(t, *ev, flag)
    b = TrainFusion(event_delay_s=0.0).process(t, *ev)
    assert flag.sum() >= 20
    np.testing.assert_array_equal(a["position_m"], b["position_m"])
    np.testing.assert_array_equal(a["position_std_m"], b["position_std_m"])


@pytest.fixture(scope="module")
def sim_stops():
    sim, _ev, ins = stop_and_go_train()
    return sim.recording.columns, ins


def test_coverage_on_a_seeded_stop_and_go(sim_stops):
    c, ins = sim_stops
    tr = TrainFusion().process(c["t"], *ins)
    ok = np.isfinite(tr["position_m"])
    tt = tr["t"][ok]
    pe = tr["position_m"][ok] - np.interp(tt, c["t"], c["truth_position_m"])
    ps = tr["position_std_m"][ok]
    rw = restart_windows(tt, c["t"], c["truth_speed_mps"], ins[0], ins[1])
    assert rw.any()
    # outside the restart windows about as often as 2σ says (heavy tails: the model's
    # white jerk stands for acceleration steps), inside them always
    cover = np.mean(np.abs(pe[~rw]) <= 2 * ps[~rw])
    assert 0.93 <= cover <= 1.0
    assert np.all(np.abs(pe[rw]) <= 2 * ps[rw])
    old = TrainFusion(stand_release_s=np.inf, unseen_manoeuvre_accel_std_mps2=0.0).process(
        c["t"], *ins
    )
    assert np.mean(np.abs(pe[rw]) <= 2 * old["position_std_m"][ok][rw]) < 0.5


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        ({"stand_release_s": -1.0}, "stand_release_s"),
        ({"departure_accel_std_mps2": -0.1}, "departure_accel_std_mps2"),
        ({"sigma_event_accel_mps2": 0.0}, "sigma_event_accel_mps2"),
        ({"cruise_accel_mps2": -0.1}, "cruise_accel_mps2"),
        ({"flagged_position_std_m": -1.0}, "flagged_position_std_m"),
        ({"flagged_check_std_m": -1.0}, "flagged_check_std_m"),
        ({"unseen_manoeuvre_accel_std_mps2": -0.1}, "unseen_manoeuvre_accel_std_mps2"),
    ],
)
def test_parameters_validated(kw, match):
    with pytest.raises(InputError, match=match):
        TrainFusion(**kw)
