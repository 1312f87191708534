"""Train-level fusion of every levitation point's joint events (paper B's future work), and
its offline Rauch–Tung–Striebel smoother.

Every levitation point crosses every joint of its rail side at its own time, at a known
offset on the train; each joint event (from
:class:`~maglev_spd.shortstator.pipeline.GapPointPipeline`) already refers its position to
the train reference point. :class:`TrainFusion` fuses all of them into one constant-
acceleration Kalman filter, state ``x = [position, speed, acceleration]``:

    x_k = F x_{k−1} + w,   F = [[1, Δ, Δ²/2], [0, 1, Δ], [0, 0, 1]],
    Q = q·[[Δ⁵/20, Δ⁴/8, Δ³/6], [Δ⁴/8, Δ³/3, Δ²/2], [Δ³/6, Δ²/2, Δ]]   (white jerk, density q)

Measurements of an event at its time ``t``: the position ``z_p = p(t − τ) ≈ p − τ·v`` (the
event time lags the crossing by the probe filter's group delay ``τ = event_delay_s``), with
``R_p = σ_x² + (|v|·σ_t)² + σ_e²`` (``σ_e`` the positioner's own σ of a position it
flagged, the events' ``position_std_m``: a first joint dead-reckoned from the start, an
ambiguous alignment), and the speed ``z_v = v`` with
``z_v = v + ℓ·a/v`` with ``R_v = σ_v² + (ρ_v·|v|)² + (0.3·ℓ·a/v)²`` (the line fit's
speed refers to the probes' centroid, ``ℓ`` behind probe 1, which crosses ``ℓ/|v|`` after
probe 1 going forwards and before it going backwards: ``v`` signed — at low speed under
acceleration a bias of several cm/s; an event whose own acceleration fit gave the speed at
probe 1 has ``ℓ = 0``); that fit's acceleration (given at low speed, where the probes
cross far apart in time) is a third measurement ``z_a = a``,
``R_a = σ_a,ev² + (k_a·v²)²`` — it places a stop: ``v²/2a`` from the last event. The
``v²`` term is the probes' placement: a probe ``δ`` off its nominal offset bends the
crossing times like an acceleration would, by ``2·δ·√M₂₂·v²`` (``M = (BᵀB)⁻¹``,
``B = [1, x_j, x_j²]`` over the probe offsets: 0.016 m/s² per 0.1 mm at 1 m/s for four
probes 80 mm apart, 0.25 m/s² at 4 m/s). That error is the same for every passage of a
point, so a filter that took the fits at the 0.008 m/s² their noise alone gives followed
them: in the whole-train harsh runs (0.1 mm tolerance) the speed between joints was
3.5× its error at the joints. An event
without a speed is not used: its time is its first crossing's, not probe 1's (there is no
line to extrapolate along), so its position is up to the sensor's length off, and a speed
withheld as implausible (:class:`~maglev_spd.shortstator.speed_lsq.LsqSpeedEstimator`)
means its crossings are not a joint's. Nor is a speed only bounded by the probes' lags not
yet learned (:func:`fusable_speeds`): a bias the same for every such passage, of up to
the bound its status states. Taken as a position alone, such events — a garbled
passage's duplicates 0.1–0.2 m off, milliseconds apart — ran the track 7–9 km/h fast and
up to 26 m off in two holdout runs (``brake/missed-spurious/70-100/seed100``,
``accelerate/missed-spurious/40-70/seed102``). An event whose normalised
innovation ``yᵀS⁻¹y`` exceeds ``gate_chi2`` is rejected; a point rejected
``point_gate_after`` times in a row is gated out for ``point_hold_s`` (an inconsistent point:
wrong map joint, bad probes). The filter has diverged (or started on a bad event) when
eight events in a row are rejected, or when the last three, from two or more points, agree
with each other — one constant-acceleration motion through their positions and speeds,
within 0.1 m — and it restarts from the last one. The second rule is for a flagged event a
panel off that the filter took, unchecked, after a long gap: every right event after it
was rejected (a 3-point run 12 m off for 6 s; one point's events alone may share that
point's own slip, and do not count).

**Stops.** Between joints nothing is measured, and a braking train's predicted speed crosses
zero. The filter never predicts through zero: when the prediction from the last update
reaches standstill at ``t_s`` before the next event, it applies a *zero-velocity update*
(pseudo-measurement ``v = 0, a = 0`` at ``t_s``), and the track stands there. The next event
(``z_p, z_v`` at ``t_e``) says when the train started again: at constant acceleration from
rest at the stop position ``p_s``, ``t_e − t_r = 2(z_p − p_s)/z_v`` — in either direction, so
a reversal at a stop is the same case. The filter applies a second zero-velocity update at
``t_r`` (standing until then) and releases the acceleration there (adds ``σ_a0²`` to its
variance: the restart's rate is unknown), predicts to ``t_e`` and updates. Causally
nothing tells of a restart before that event is emitted, so the output track's *mean*
stands at the stop — but its covariance says the train may have left:
``stand_release_s`` after the predicted stop the acceleration is released with standard
deviation ``departure_accel_std_mps2`` and the output is predicted on from rest, so
``σ_p² = P_pp + (σ_dep·τ²/2)² + q·τ⁵/20`` and ``σ_v ≈ σ_dep·τ`` grow with the time τ since
the release (a departure at up to ``2σ_dep`` in either direction stays within 2σ). This
is output only: the filter's state waits for the next event as above. Likewise an
acceleration step no event has told of yet (braking that begins, an acceleration that ends,
between two events a second or more apart) widens the output's covariance by
``σ_m² g gᵀ``, ``g = [τ²/2, τ, 1]`` from the last update
(``unseen_manoeuvre_accel_std_mps2``). The smoother (:func:`rts_smooth`) reconstructs
the restart. All of this keeps the model linear and Gaussian: a stop is two
pseudo-measurements and one process-noise impulse, so the same stored predictions serve the
smoother.

**Speed-ups.** The constant-acceleration prediction carries a restart's acceleration on
until the next event, however long; a crawl's events come 1.5 s apart, and the train may
reach its speed in between. An update whose acceleration estimate is within
``±cruise_accel_mps2`` records the speed the train cruises at; the *output* extrapolates a
later speed-up below that speed (a restart, or after a slow-down) only until it reaches
it, then at constant speed, and adds ``d dᵀ`` to its covariance (``d`` the difference from
the constant-acceleration mean) so that an acceleration carrying on beyond stays within
σ. Output only, like the stand release: the filter, its gating and the smoother are
unchanged (the smoother's extrapolation after its last step does not cap). It is off by
default because it is a prior on the target speed, and without one nothing causal tells
the end of a speed-up between two events: a crawl's restart and a long acceleration from
rest can look alike at their last event and end differently. Neither this cap nor an
acceleration that decays between events (Singer's mean ``a·e^{−s/τ}``; with no
measurement in the gap also a CV/CA IMM's mean) serves both; ``bench/fusion_oracle.py``
measures what an oracle of the future acceleration would gain.

Events are taken in order of *emission* (``t_emit``, when the pipeline produced them) and
applied at their own time ``t`` (predicting forward) — or, when an event is older than the
filter's state, shifted to the state's time along the current speed and acceleration. The
track is output on a fixed grid ``k / output_rate_hz`` up to the last sample of each block,
predicted from the latest state (through a predicted stop): its latency is zero samples
beyond the events' own detection latency, i.e. less than one processing block. Because
only events emitted by the grid time are used, any split of the input into blocks gives the
same track.

With ``store_history=True`` the stage keeps every filter step (time, predicted and updated
mean and covariance, whether the step starts a new segment); :meth:`TrainFusion.smoothed`
runs :func:`rts_smooth` over them — the smoother uses the filter's own stored predictions
(filterpy's ``batch_filter``/``rts_smoother`` pattern), so the model is written once.

The filter is hand-written over state arrays in numba kernels (3 states; filterpy is not a
dependency, and jitted kernels over explicit arrays make the stage snapshottable and fast at
100+ Hz for a whole train).

Examples
--------
>>> import numpy as np
>>> f = TrainFusion(output_rate_hz=100.0, event_delay_s=0.0)
>>> te = np.arange(1, 40) * 0.05            # events every 50 ms at 20 m/s
>>> out = f.process(np.array([0.0, 2.0]), te, te + 0.004, np.ones(39, int), 20.0 * te,
...                 np.full(39, 20.0))
>>> len(out["t"]), round(float(out["speed_mps"][-1]), 3), round(float(out["position_m"][-1]), 2)
(201, 20.0, 40.0)

References
----------
Rauch, Tung, Striebel, "Maximum likelihood estimates of linear dynamic systems", AIAA J.
3(8), 1965 (the smoother); Bar-Shalom, Li, Kirubarajan, *Estimation with Applications to
Tracking and Navigation*, 2001, §6.2 (white-jerk model) and §5.4 (NEES).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numba import njit

from maglev_spd.config import FusionConfig, VehicleConfig, fusion_default
from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = [
    "HISTORY_KEYS",
    "TRACK_COLUMNS",
    "TrainFusion",
    "event_inputs",
    "flagged_events",
    "fusable_speeds",
    "fusion_from_config",
    "rts_smooth",
    "speed_levers",
]

TRACK_COLUMNS = ("t", "position_m", "speed_mps", "accel_mps2", "position_std_m", "speed_std_mps")
#: per filter step: time [s], predicted and updated mean (3) and covariance (3×3), and how
#: the step follows the previous one (0 constant acceleration, 1 a new segment:
#: initialisation or restart, 2 standing from a stop until a restart)
HISTORY_KEYS = ("h_t", "h_xp", "h_pp", "h_xf", "h_pf", "h_new")

# par: indices of the parameter vector
(
    _Q,
    _SX,
    _ST,
    _SV,
    _RV,
    _GATE,
    _PGATE,
    _PHOLD,
    _SA0,
    _DELAY,
    _LEVER,
    _AMAX,
    _SJ,
    _SAE,
    _DWELL,
    _SDEP,
    _CRUISE,
    _SFLAG,
    _SCHECK,
    _SMAN,
    _SAEV,
) = range(21)
# misc: 0 time of the state, 1 initialised, 2 updates, 3 consecutive rejections (all points),
# 4 the speed [m/s] at the last update that found the train cruising (0: none yet),
# 5.. the last _AGREE_N rejected events (time, position, speed, point; oldest first)
_REJ = 5
_AGREE_N = 3
_NMISC = _REJ + 4 * _AGREE_N
#: rejected events agree when each lies this close [m] to the trapezoid through the
#: oldest one's position and the two speeds (exact at constant acceleration)
_AGREE_TOL_M = 0.1
#: variance of a zero-velocity pseudo-measurement [(m/s)²]
_ZUPT_VAR = 1e-8
# step modes (history ``h_new``): transition from the previous step
_CA, _NEW, _STAND = 0.0, 1.0, 2.0


@njit(cache=True)
def _fq(dt: float, q: float) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """Transition and white-jerk process noise over ``dt``."""
    f = np.eye(3)
    f[0, 1] = dt
    f[0, 2] = 0.5 * dt * dt
    f[1, 2] = dt
    d2 = dt * dt
    d3 = d2 * dt
    qm = q * np.array(
        [
            [d3 * d2 / 20.0, d2 * d2 / 8.0, d3 / 6.0],
            [d2 * d2 / 8.0, d3 / 3.0, d2 / 2.0],
            [d3 / 6.0, d2 / 2.0, dt],
        ]
    )
    return f, qm


@njit(cache=True)
def _rejected_agree(misc: np.ndarray, amax: float) -> bool:  # pragma: no cover
    """The last ``_AGREE_N`` rejected events (``misc[_REJ:]``), from at least two points,
    agree with each other: one motion at constant acceleration (≤ ``amax``) through all of
    them. The filter that rejects them has diverged - e.g. it took a flagged event a panel
    off after a long gap, and every later event was a panel from it."""
    t1 = misc[_REJ]
    p1 = misc[_REJ + 1]
    v1 = misc[_REJ + 2]
    two_points = False
    for k in range(1, _AGREE_N):
        b = _REJ + 4 * k
        tk, pk, vk = misc[b], misc[b + 1], misc[b + 2]
        if not (np.isfinite(tk) and np.isfinite(pk) and np.isfinite(vk)):
            return False
        if abs(vk - v1) > amax * abs(tk - t1):
            return False
        if abs(pk - p1 - 0.5 * (v1 + vk) * (tk - t1)) > _AGREE_TOL_M:
            return False
        if misc[b + 3] != misc[_REJ + 3]:
            two_points = True
    return two_points and np.isfinite(t1) and np.isfinite(p1) and np.isfinite(v1)


@njit(cache=True)
def _predict(x: np.ndarray, p: np.ndarray, dt: float, q: float) -> None:  # pragma: no cover
    f, qm = _fq(dt, q)
    x[:] = f @ x
    p[:, :] = f @ p @ f.T + qm


@njit(cache=True)
def _update(
    x: np.ndarray, p: np.ndarray, h: np.ndarray, z: np.ndarray, r: np.ndarray
) -> None:  # pragma: no cover
    s = h @ p @ h.T + r
    k = p @ h.T @ np.linalg.inv(s)
    x[:] = x + k @ (z - h @ x)
    ikh = np.eye(3) - k @ h
    # P = (I − KH) P (I − KH)ᵀ + K R Kᵀ — Joseph form, stays symmetric positive
    p[:, :] = ikh @ p @ ikh.T + k @ r @ k.T


@njit(cache=True)
def _zupt(x: np.ndarray, p: np.ndarray) -> None:  # pragma: no cover
    """Zero-velocity update: pseudo-measurement ``v = 0``."""
    h = np.zeros((1, 3))
    h[0, 1] = 1.0
    _update(x, p, h, np.zeros(1), np.eye(1) * _ZUPT_VAR)


@njit(cache=True)
def _stand(x: np.ndarray, p: np.ndarray, accel_var: float) -> None:  # pragma: no cover
    """Standing: ``x ← diag(1, 0, 0) x`` (speed and acceleration zero), then the
    acceleration of a restart released with variance ``accel_var``."""
    x[1] = 0.0
    x[2] = 0.0
    p[1, :] = 0.0
    p[:, 1] = 0.0
    p[2, :] = 0.0
    p[:, 2] = 0.0
    p[2, 2] = accel_var


@njit(cache=True)
def _stop_time(x: np.ndarray, dt: float) -> float:  # pragma: no cover
    """Time after the state at which the predicted speed reaches zero (∞: not within ``dt``)."""
    if x[1] * x[2] < 0.0:
        ts = -x[1] / x[2]
        if ts < dt:
            return ts
    return np.inf


@njit(cache=True)
def _predict_stopping(
    x: np.ndarray, p: np.ndarray, dt: float, q: float, dwell: float, sdep: float
) -> None:  # pragma: no cover
    """Predict ``dt`` ahead, but a braking train stops, it does not reverse by itself: once
    the predicted speed reaches zero it stands there. ``dwell`` [s] after the stop it may
    start again, either way, at an unknown time and rate: the acceleration is released
    with variance ``sdep²`` and the prediction goes on from rest (the mean stands, the
    covariance grows as ``σ_p² ≈ P_pp + (sdep·τ²/2)²``, τ the time since the release)."""
    ts = _stop_time(x, dt)
    if ts < np.inf:
        _predict(x, p, ts, q)
        _zupt(x, p)
        _stand(x, p, 0.0)
        if dt - ts > dwell:
            p[2, 2] = sdep * sdep
            _predict(x, p, dt - ts - dwell, q)
    else:
        _predict(x, p, dt, q)


@njit(cache=True)
def _add_unseen_manoeuvre(p: np.ndarray, dt: float, sman: float) -> None:  # pragma: no cover
    """Covariance of an acceleration step no event has told of yet: ``P += σ_m² g gᵀ``,
    ``g = [τ²/2, τ, 1]`` (a step of std ``sman`` right after the state's time, τ = ``dt``
    before the output; the mean is unchanged)."""
    if sman > 0.0 and dt > 0.0:
        g = np.array([0.5 * dt * dt, dt, 1.0])
        p[:, :] = p + sman * sman * np.outer(g, g)


@njit(cache=True)
def _predict_output(
    x: np.ndarray,
    p: np.ndarray,
    dt: float,
    q: float,
    dwell: float,
    sdep: float,
    v_cruise: float,
) -> None:  # pragma: no cover
    """The output's prediction ``dt`` ahead: as :func:`_predict_stopping`, but a train
    speeding up again towards the speed it last cruised at (``v_cruise`` [m/s], after a
    stop or a slow-down) is extrapolated at its acceleration only until it reaches that
    speed, then at constant speed — the events do not support extrapolating a speed-up
    beyond it. The covariance is the constant-acceleration one plus ``d dᵀ``, ``d`` the
    difference of the two means, so that an acceleration carrying on stays within σ."""
    if x[1] * x[2] > 0.0 and abs(x[1]) < v_cruise:
        tc = (v_cruise - abs(x[1])) / abs(x[2])
        if tc < dt:
            xm = x.copy()
            _predict(x, p, dt, q)
            xm[0] += xm[1] * tc + 0.5 * xm[2] * tc * tc
            xm[1] += xm[2] * tc
            xm[2] = 0.0
            xm[0] += xm[1] * (dt - tc)
            d = x - xm
            p[:, :] = p + np.outer(d, d)
            x[:] = xm
            return
    _predict_stopping(x, p, dt, q, dwell, sdep)


@njit(cache=True)
def _record(
    hist_t: np.ndarray,
    hist_x: np.ndarray,
    hist_p: np.ndarray,
    n: np.ndarray,
    t: float,
    xp: np.ndarray,
    pp: np.ndarray,
    xf: np.ndarray,
    pf: np.ndarray,
    new: float,
) -> None:  # pragma: no cover
    i = n[0]
    if i < len(hist_t):
        hist_t[i, 0] = t
        hist_t[i, 1] = new
        hist_x[i, 0:3] = xp
        hist_x[i, 3:6] = xf
        hist_p[i, 0] = pp
        hist_p[i, 1] = pf
    n[0] = i + 1


@njit(cache=True)
def _fusion_kernel(
    grid: np.ndarray,
    ev_t: np.ndarray,
    ev_te: np.ndarray,
    ev_pt: np.ndarray,
    ev_pos: np.ndarray,
    ev_v: np.ndarray,
    ev_a: np.ndarray,
    ev_flag: np.ndarray,
    ev_lev: np.ndarray,
    ev_psd: np.ndarray,
    par: np.ndarray,
    x: np.ndarray,
    p: np.ndarray,
    misc: np.ndarray,
    pts: np.ndarray,
    hist_t: np.ndarray,
    hist_x: np.ndarray,
    hist_p: np.ndarray,
    n_hist: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    q = par[_Q]
    sx, st_, sv, rv = par[_SX], par[_ST], par[_SV], par[_RV]
    gate, pgate, phold, sa0 = par[_GATE], par[_PGATE], par[_PHOLD], par[_SA0]
    delay, lever, amax, sj = par[_DELAY], par[_LEVER], par[_AMAX], par[_SJ]
    sae, dwell, sdep = par[_SAE], par[_DWELL], par[_SDEP]
    cruise, sflag, scheck, sman = par[_CRUISE], par[_SFLAG], par[_SCHECK], par[_SMAN]
    saev = par[_SAEV]
    ng = len(grid)
    ne = len(ev_t)
    out = np.full((ng, 5), np.nan)
    used = np.zeros(ne, dtype=np.int8)  # 1 accepted, 2 rejected by the gate, 3 point gated
    xp = np.zeros(3)
    pp = np.zeros((3, 3))
    e = 0
    for gi in range(ng + 1):
        tg = grid[gi] if gi < ng else np.inf
        while e < ne and ev_te[e] <= tg:
            tm = ev_t[e]
            zp = ev_pos[e]
            zv = ev_v[e]
            za = ev_a[e]
            flagged = ev_flag[e] != 0.0
            lever_e = ev_lev[e] if np.isfinite(ev_lev[e]) else lever
            # the positioner's own σ of a position it flagged (dead-reckoned, ambiguous)
            psd = ev_psd[e] if np.isfinite(ev_psd[e]) else 0.0
            pt = ev_pt[e]
            e += 1
            if not np.isfinite(tm) or not np.isfinite(zv):
                # no speed: not used (module docstring, "An event without a speed")
                continue
            if tm < pts[pt, 1]:
                used[e - 1] = 3
                continue
            vabs = abs(zv) if np.isfinite(zv) else abs(x[1])
            r_p = sx * sx + (vabs * st_) ** 2 + psd * psd
            r_v = sv * sv + (rv * vabs) ** 2
            # an acceleration fit's curvature error grows as v² (module docstring)
            r_a = sae * sae + (saev * vabs * vabs) ** 2
            if misc[1] == 0.0:
                if not np.isfinite(zp):
                    continue
                x[0] = zp + delay * (zv if np.isfinite(zv) else 0.0)
                x[1] = zv if np.isfinite(zv) else 0.0
                x[2] = za if np.isfinite(za) else 0.0
                p[:, :] = 0.0
                p[0, 0] = r_p + (sflag * sflag if flagged else 0.0)
                p[1, 1] = r_v if np.isfinite(zv) else 100.0
                p[2, 2] = r_a if np.isfinite(za) else sa0 * sa0
                misc[0] = tm
                misc[1] = 1.0
                misc[2] = 1.0
                used[e - 1] = 1
                _record(hist_t, hist_x, hist_p, n_hist, tm, x, p, x, p, _NEW)
                continue
            # the trial state: through a stop (and a restart) when the prediction stands
            xs = x.copy()
            ps = p.copy()
            t0 = misc[0]
            steps = 0  # 2: the event adds a stop and a restart step before its own
            stop_t = np.inf
            rest_t = np.inf
            if tm >= t0:
                ts = _stop_time(xs, tm - t0)
                if ts < np.inf and np.isfinite(zp) and np.isfinite(zv) and zv != 0.0:
                    # the prediction stands before the event: stop, stand, and (from the
                    # event) a restart from rest at the stop position at constant accel
                    _predict(xs, ps, ts, q)
                    _zupt(xs, ps)
                    run = 2.0 * (zp + delay * zv - xs[0]) / zv
                    if 0.0 < run <= tm - t0 - ts and abs(zv) / run <= amax:
                        stop_t = t0 + ts
                        rest_t = tm - run
                        steps = 2
                        _stand(xs, ps, sa0 * sa0)
                        _predict(xs, ps, tm - rest_t, q)
                    else:
                        # no restart from that stop explains the event: it did not stop
                        xs[:] = x
                        ps[:, :] = p
                        _predict(xs, ps, tm - t0, q)
                else:
                    _predict(xs, ps, tm - t0, q)
                xp[:] = xs
                pp[:, :] = ps
                t_new = tm
                dz = 0.0
            else:
                # older than the state: move the measurement to the state's time
                xp[:] = xs
                pp[:, :] = ps
                t_new = t0
                dz = t0 - tm
                if np.isfinite(zp):
                    zp += x[1] * dz + 0.5 * x[2] * dz * dz
                if np.isfinite(zv):
                    zv += x[2] * dz
                r_p += (np.sqrt(p[1, 1]) * dz) ** 2
                r_v += (np.sqrt(p[2, 2]) * dz) ** 2
                r_a += q * dz
            # the line fit's speed refers to the probes' centroid, ℓ behind probe 1 (the
            # event time): it crosses ℓ/|v| after probe 1 going forward and before it going
            # backwards, so z_v = v(t + ℓ/v) = v + ℓ·a/v, v signed (not when the event's
            # own acceleration fit gave the speed at probe 1)
            lev = 0.0
            if not np.isfinite(ev_a[e - 1]):
                lev = lever_e / max(vabs, 0.5)
                if np.isfinite(zv) and zv < 0.0:
                    lev = -lev
            r_v += (0.3 * lev * xs[2]) ** 2
            rows = np.zeros(3, dtype=np.int64)
            m = 0
            if np.isfinite(zp):
                rows[m] = 0
                m += 1
            if np.isfinite(zv):
                rows[m] = 1
                m += 1
                if np.isfinite(za):
                    # the event's own acceleration fit (low speed: probes far apart in time)
                    rows[m] = 2
                    m += 1
            h = np.zeros((m, 3))
            z = np.zeros(m)
            r = np.zeros((m, m))
            for i in range(m):
                if rows[i] == 0:
                    h[i, 0] = 1.0
                    h[i, 1] = -delay
                    z[i] = zp
                    r[i, i] = r_p
                    if flagged and ps[0, 0] > scheck * scheck:
                        # a flagged position the prediction cannot check (a withheld map
                        # joint may be a panel off): not at its own few millimetres
                        r[i, i] += sflag * sflag
                elif rows[i] == 1:
                    h[i, 1] = 1.0
                    h[i, 2] = lev
                    z[i] = zv
                    r[i, i] = r_v
                else:
                    h[i, 2] = 1.0
                    z[i] = za
                    r[i, i] = r_a
            y = z - h @ xs
            s = h @ ps @ h.T + r
            d2 = y @ np.linalg.inv(s) @ y
            tau = min(t_new - t0, 2.0)
            # a step of σ_j moves the speed measured by σ_j·(τ + lever) (the lever: the
            # line fit's speed is the centroid's, ℓ/|v| later): where that is below the
            # innovation's own σ, no plausible step explains the event - it is an outlier
            # (at 100 km/h 7 ms after the last update, the retry took a speed 0.07 m/s off
            # for a 2.2 m/s² step: 0.38 km/h off until the next event). An event with its
            # own acceleration fit measures the step itself. (Every event here has a speed:
            # its row follows the position's, if any.)
            iv = 1 if np.isfinite(zp) else 0
            if (
                d2 > gate
                and t_new > t0
                and (np.isfinite(za) or sj * (tau + abs(lev)) >= np.sqrt(s[iv, iv]))
            ):
                # a manoeuvre? the acceleration may have stepped since the last update
                # (start of braking, end of acceleration): P += σ_j² g gᵀ, g = [τ²/2, τ, 1]
                g = np.array([0.5 * tau * tau, tau, 1.0])
                pj = ps + sj * sj * np.outer(g, g)
                sjm = h @ pj @ h.T + r
                d2j = y @ np.linalg.inv(sjm) @ y
                if d2j <= gate:
                    ps[:, :] = pj
                    pp[:, :] = pj
                    d2 = d2j
            if d2 > gate:
                used[e - 1] = 2
                misc[3] += 1.0
                for k in range(_REJ, _NMISC - 4):
                    misc[k] = misc[k + 4]
                misc[_NMISC - 4] = tm
                misc[_NMISC - 3] = ev_pos[e - 1]
                misc[_NMISC - 2] = ev_v[e - 1]
                misc[_NMISC - 1] = pt
                agree = misc[3] >= _AGREE_N and _rejected_agree(misc, amax)
                if (misc[3] >= 8.0 or agree) and np.isfinite(ev_pos[e - 1]):
                    # every point disagrees with the filter, or the last rejected events of
                    # two or more points agree among themselves: it has diverged (or started
                    # on a bad event); restart from this one
                    zv0 = ev_v[e - 1]
                    x[0] = ev_pos[e - 1] + delay * (zv0 if np.isfinite(zv0) else 0.0)
                    x[1] = zv0 if np.isfinite(zv0) else x[1]
                    x[2] = 0.0
                    p[:, :] = 0.0
                    p[0, 0] = r_p
                    p[1, 1] = r_v
                    p[2, 2] = sa0 * sa0
                    misc[0] = tm
                    misc[3] = 0.0
                    used[e - 1] = 1
                    _record(hist_t, hist_x, hist_p, n_hist, tm, x, p, x, p, _NEW)
                    continue
                pts[pt, 0] += 1.0
                if pts[pt, 0] >= pgate:
                    pts[pt, 1] = tm + phold
                    pts[pt, 0] = 0.0
                continue
            pts[pt, 0] = 0.0
            misc[3] = 0.0
            # accepted: commit the stop and restart steps, then this update
            if steps == 2:
                xa = x.copy()
                pa = p.copy()
                _predict(xa, pa, stop_t - t0, q)
                xb = xa.copy()
                pb = pa.copy()
                _zupt(xa, pa)
                _record(hist_t, hist_x, hist_p, n_hist, stop_t, xb, pb, xa, pa, _CA)
                _stand(xa, pa, sa0 * sa0)
                _record(hist_t, hist_x, hist_p, n_hist, rest_t, xa, pa, xa, pa, _STAND)
            _update(xs, ps, h, z, r)
            x[:] = xs
            p[:, :] = ps
            misc[0] = t_new
            misc[2] += 1.0
            if abs(x[2]) < cruise:
                misc[4] = abs(x[1])
            used[e - 1] = 1
            _record(hist_t, hist_x, hist_p, n_hist, t_new, xp, pp, x, p, _CA)
        if gi < ng and misc[1] == 1.0:
            xx = x.copy()
            pp2 = p.copy()
            dt = tg - misc[0]
            if dt > 0:
                _predict_output(xx, pp2, dt, q, dwell, sdep, misc[4])
                _add_unseen_manoeuvre(pp2, dt, sman)
            out[gi, 0] = xx[0]
            out[gi, 1] = xx[1]
            out[gi, 2] = xx[2]
            out[gi, 3] = np.sqrt(pp2[0, 0])
            out[gi, 4] = np.sqrt(pp2[1, 1])
    return out, used


@njit(cache=True)
def _step_f(dt: float, q: float, mode: float) -> np.ndarray:  # pragma: no cover
    """Transition into a step of ``mode`` from the previous one, ``dt`` before it."""
    if mode == _STAND:
        f = np.zeros((3, 3))
        f[0, 0] = 1.0
        return f
    f, _ = _fq(dt, q)
    return f


@njit(cache=True)
def _rts_kernel(
    t: np.ndarray,
    new: np.ndarray,
    xp: np.ndarray,
    pp: np.ndarray,
    xf: np.ndarray,
    pf: np.ndarray,
    q: float,
    grid: np.ndarray,
    dwell: float,
    sdep: float,
    sman: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
    n = len(t)
    xs = xf.copy()
    ps = pf.copy()
    # backward pass: x̂ₖ = x̂ₖ|ₖ + Cₖ (x̂ₖ₊₁ − x̂ₖ₊₁|ₖ),  Cₖ = Pₖ|ₖ Fᵀ Pₖ₊₁|ₖ⁻¹,
    #                Pₖ = Pₖ|ₖ + Cₖ (Pₖ₊₁ − Pₖ₊₁|ₖ) Cₖᵀ   (the filter's stored predictions)
    for k in range(n - 2, -1, -1):
        if new[k + 1] == _NEW:
            continue  # the next step starts a new segment: nothing links them
        f = _step_f(t[k + 1] - t[k], q, new[k + 1])
        c = pf[k] @ f.T @ np.linalg.pinv(pp[k + 1])
        xs[k] = xf[k] + c @ (xs[k + 1] - xp[k + 1])
        ps[k] = pf[k] + c @ (ps[k + 1] - pp[k + 1]) @ c.T
    # grid samples between steps k and k+1: a predict-only step inserted there
    ng = len(grid)
    gx = np.full((ng, 3), np.nan)
    gs = np.full((ng, 2), np.nan)
    k = 0
    for gi in range(ng):
        tg = grid[gi]
        while k + 1 < n and t[k + 1] <= tg:
            k += 1
        if n == 0 or tg < t[0]:
            continue
        if k + 1 < n and new[k + 1] == _STAND:
            # standing between a stop and a restart
            gx[gi] = np.array([xs[k + 1][0], 0.0, 0.0])
            gs[gi, 0] = np.sqrt(max(ps[k + 1][0, 0], 0.0))
            gs[gi, 1] = 0.0
            continue
        f1, q1 = _fq(tg - t[k], q)
        xg = f1 @ xf[k]
        pg = f1 @ pf[k] @ f1.T + q1
        if k + 1 < n and new[k + 1] == _CA:
            f2, _ = _fq(t[k + 1] - tg, q)
            c = pg @ f2.T @ np.linalg.pinv(pp[k + 1])
            xg = xg + c @ (xs[k + 1] - xp[k + 1])
            pg = pg + c @ (ps[k + 1] - pp[k + 1]) @ c.T
        elif k + 1 >= n:
            # after the last step: the smoothed last state predicted on (and stopping)
            xg = xs[k].copy()
            pg = ps[k].copy()
            _predict_stopping(xg, pg, tg - t[k], q, dwell, sdep)
            _add_unseen_manoeuvre(pg, tg - t[k], sman)
        gx[gi] = xg
        gs[gi, 0] = np.sqrt(max(pg[0, 0], 0.0))
        gs[gi, 1] = np.sqrt(max(pg[1, 1], 0.0))
    return xs, gx, gs


def rts_smooth(
    history: dict[str, np.ndarray],
    q: float,
    grid: np.ndarray,
    *,
    stand_release_s: float = np.inf,
    departure_accel_std_mps2: float = 0.0,
    unseen_manoeuvre_accel_std_mps2: float = 0.0,
) -> Outputs:
    """Rauch–Tung–Striebel smoothing of stored filter steps, evaluated on ``grid``.

    Parameters
    ----------
    history
        The filter's steps (:data:`HISTORY_KEYS`: times [s], predicted and updated means
        ``(n, 3)`` and covariances ``(n, 3, 3)``, segment starts), as
        :meth:`TrainFusion.history` returns them.
    q
        The white-jerk density the filter used [m²/s⁵] (the same transition and noise).
    grid
        Output times [s], increasing.
    stand_release_s, departure_accel_std_mps2
        After the last step, a predicted stop releases the acceleration this long after it
        [s] with this standard deviation [m/s²], as the filter does
        (:class:`TrainFusion` passes its own; the defaults here never release).
    unseen_manoeuvre_accel_std_mps2
        After the last step, the covariance also allows an acceleration step of this
        standard deviation [m/s²] since it, as the filter's output does (0: none).

    Returns
    -------
    dict
        :data:`TRACK_COLUMNS` on ``grid`` (NaN before the first step) and ``steps``: the
        smoothed mean at every stored step ``(n, 3)``. A grid time between two steps is a
        predict-only step of the same model, smoothed with the same recursion; a segment
        boundary (restart) is not smoothed across.

    Examples
    --------
    >>> f = TrainFusion(output_rate_hz=10.0, event_delay_s=0.0, store_history=True)
    >>> te = np.arange(1, 20) * 0.1
    >>> _ = f.process(np.array([0.0, 2.0]), te, te, np.ones(19, int), 5.0 * te, np.full(19, 5.0))
    >>> sm = f.smoothed(np.array([0.55, 1.05]))
    >>> np.round(sm["position_m"], 3).tolist(), np.round(sm["speed_mps"], 3).tolist()
    ([2.75, 5.25], [5.0, 5.0])
    """
    t = np.ascontiguousarray(history["h_t"], dtype=np.float64)
    grid = np.ascontiguousarray(grid, dtype=np.float64)
    xs, gx, gs = _rts_kernel(
        t,
        np.ascontiguousarray(history["h_new"], dtype=np.float64),
        np.ascontiguousarray(history["h_xp"], dtype=np.float64),
        np.ascontiguousarray(history["h_pp"], dtype=np.float64),
        np.ascontiguousarray(history["h_xf"], dtype=np.float64),
        np.ascontiguousarray(history["h_pf"], dtype=np.float64),
        float(q),
        grid,
        float(stand_release_s),
        float(departure_accel_std_mps2),
        float(unseen_manoeuvre_accel_std_mps2),
    )
    return {
        "t": grid,
        "position_m": gx[:, 0],
        "speed_mps": gx[:, 1],
        "accel_mps2": gx[:, 2],
        "position_std_m": gs[:, 0],
        "speed_std_mps": gs[:, 1],
        "steps": xs,
    }


class TrainFusion(Stage):
    """Fuse all levitation points' joint events into one track at a fixed rate.

    Every parameter but ``n_points`` and ``store_history`` is a key of ``vehicle.toml``'s
    ``[fusion]`` (:class:`~maglev_spd.config.FusionConfig`), whose default is the one here;
    :func:`fusion_from_config` builds the configured fusion.

    Parameters
    ----------
    output_rate_hz
        Rate of the output track [Hz] (≥ 100 Hz per design).
    n_points
        Largest levitation point number (size of the per-point gating state) [-].
    jerk_psd
        Spectral density ``q`` of the white jerk of the constant-acceleration model
        [m²/s⁵]. The trains' acceleration changes in steps of about 1 m/s² (start of
        braking, end of acceleration): ``q`` is chosen so that the track's standard
        deviation covers 95 % of its errors (docs/shortstator.md).
    sigma_position_m, sigma_time_s
        Position noise of a joint event: map error and the event-time jitter (times
        ``|v|``) [m], [s].
    sigma_speed_mps, sigma_speed_rel
        Speed noise of a joint event: ``√(σ_v² + (ρ_v·|v|)²)`` [m/s], [-].
    speed_lever_m
        Distance behind probe 1 the least-squares line-fit speed refers to [m], for the
        events without their own (``ev_speed_lever_m``): the centroid of the probes the
        speed was fitted on (``bench/compare_shortstator.py`` regresses the events' speed
        error on ``a/v`` against the simulator's truth: the lever comes out at the fitted
        probes' centroid). The default is used only by callers that pass no per-event
        levers; :func:`speed_levers` gives each event its own.
    event_delay_s
        How much the event times lag the crossings [s]: the probe filter's group delay
        (2nd-order Butterworth at 1 kHz: √2/(2π·1 kHz) = 0.225 ms).
    gate_chi2
        Normalised-innovation gate (2 degrees of freedom; 16 ≈ 99.97 %) [-].
    point_gate_after, point_hold_s
        A point rejected this many times in a row is ignored for ``point_hold_s`` [s].
    restart_accel_std_mps2
        Standard deviation of the acceleration when a stopped train starts again (and at
        initialisation) [m/s²].
    accel_max_mps2
        Largest acceleration of a restart that is accepted as one [m/s²].
    sigma_event_accel_mps2
        Noise of an event's own acceleration fit (``ev_accel_mps2``) [m/s²], with the
        probes exactly at their configured offsets.
    sigma_event_accel_v2_per_m
        Growth of that noise with the speed squared, ``k_a`` [1/m]: ``σ = √(σ_a,ev² +
        (k_a·v²)²)``, for probes that are not exactly where the configuration says
        (module docstring): a probe-offset error ``δ`` biases the fit by about
        ``v²·δ/L²`` over a layout of length ``L``. A fixed pattern, taken as independent
        noise, needs a wider σ than its own size. 0 turns it off.
    stand_release_s
        Dwell after a predicted stop after which the output allows a restart [s]; 0 (the
        default) from the stop on, ``np.inf`` never (the track then reports the stop's
        σ until the next event, however far the train has gone). Set it to the line's
        shortest possible dwell to keep σ small at stops.
    departure_accel_std_mps2
        Standard deviation of the acceleration of a departure the events have not yet
        told of [m/s²]: 1 m/s² (2σ = 2 m/s², above a maglev's usual 0.8–1.5 m/s²
        departures; the simulator's is 0.8 m/s²).
    cruise_accel_mps2
        An update whose acceleration estimate is within ± this [m/s²] finds the train
        cruising and records its speed. A later speed-up below that speed (the restart
        after a stop, or after a slow-down) is extrapolated in the output only up to it,
        then at constant speed: the end of an acceleration phase between two events
        (a crawl's events 1.5 s apart) no longer carries the acceleration on. The output's
        σ still covers an acceleration that carries on. 0 (the default) turns this off: it
        is a prior that a train speeds up again to the speed it last cruised at, which
        helps a line whose trains do and hurts one whose trains run legs at other
        speeds. Set it (0.1 m/s²) for a line whose trains do.
    flagged_position_std_m, flagged_check_std_m
        An event the per-point stages flagged (``ev_flagged``: status ``degraded`` or
        ``fault``) whose position the prediction cannot check — predicted position σ above
        ``flagged_check_std_m`` [m], e.g. after a stop, at the start, or after a long gap —
        is taken with ``flagged_position_std_m`` [m] added to its position noise (in
        quadrature): a withheld map joint may be a panel off (12 m in the suite, at σ mm).
        Below ``flagged_check_std_m`` the χ² gate rejects a slip of a panel (≥ 6σ) and the
        event counts in full. A larger ``flagged_position_std_m`` loses the flagged
        events' mostly right positions where few points see joints; a smaller one lets a
        slipped event pull the track.
    unseen_manoeuvre_accel_std_mps2
        The output's covariance allows an acceleration step of this standard deviation
        [m/s²] since the last update, which no event has told of yet (braking that
        begins, or an acceleration that ends, between two events): ``P += σ_m² g gᵀ``,
        ``g = [τ²/2, τ, 1]``, τ since the last update (the manoeuvre retry's form). Output
        only: the mean, the filter and its gating are unchanged; the smoother adds it
        after its last step. It keeps the ±2σ band honest where braking begins or an
        acceleration ends between sparse events (2–4 points); the price is a larger σ
        everywhere between events. 0 turns it off.
    manoeuvre_accel_std_mps2
        An event outside the gate is tried again with the acceleration allowed to have
        stepped by this much (std) since the last update [m/s²]; if it then fits, it is a
        manoeuvre (braking starts, acceleration ends) and the filter takes it. Not where
        such a step moves the measured speed by less than the innovation's own σ
        (``σ_j·(τ + ℓ/|v|) < √S_vv``, e.g. 7 ms after the last update at 100 km/h) and
        the event has no acceleration fit of its own: there no manoeuvre explains it,
        and a retry would take a wrong speed for a large step.
    store_history
        Keep every filter step for :meth:`smoothed` (offline use; memory grows with the
        events).

    Inputs: ``t`` (the block's sample times, the clock) [s], and the block's joint events
    ``ev_t`` [s], ``ev_t_emit`` [s], ``ev_point``, ``ev_position_m`` (train reference) [m],
    ``ev_speed_mps`` [m/s] (NaN allowed) and optionally ``ev_accel_mps2`` (the events'
    ``accel_mps2``: where finite the speed is at probe 1, not at the centroid) and
    ``ev_flagged`` (bool, :func:`flagged_events` of the events' ``status``; default none
    flagged) and ``ev_speed_lever_m`` (each
    event's speed lever [m], :func:`speed_levers` of the events' ``probes``; NaN or
    absent: ``speed_lever_m``). Outputs the
    track :data:`TRACK_COLUMNS` on the grid (NaN before the first event) and, per event,
    ``used`` (1 accepted, 2 rejected by the gate, 3 point gated out, 0 not usable).
    Latency 0 samples.

    Examples
    --------
    >>> TrainFusion(output_rate_hz=200.0).latency_samples
    0
    """

    latency_samples = 0

    def __init__(
        self,
        output_rate_hz: float = fusion_default("output_rate_hz"),
        n_points: int = 64,
        jerk_psd: float = fusion_default("jerk_psd"),
        sigma_position_m: float = fusion_default("sigma_position_m"),
        sigma_time_s: float = fusion_default("sigma_time_s"),
        sigma_speed_mps: float = fusion_default("sigma_speed_mps"),
        sigma_speed_rel: float = fusion_default("sigma_speed_rel"),
        speed_lever_m: float = fusion_default("speed_lever_m"),
        event_delay_s: float = fusion_default("event_delay_s"),
        gate_chi2: float = fusion_default("gate_chi2"),
        point_gate_after: int = fusion_default("point_gate_after"),
        point_hold_s: float = fusion_default("point_hold_s"),
        restart_accel_std_mps2: float = fusion_default("restart_accel_std_mps2"),
        accel_max_mps2: float = fusion_default("accel_max_mps2"),
        manoeuvre_accel_std_mps2: float = fusion_default("manoeuvre_accel_std_mps2"),
        sigma_event_accel_mps2: float = fusion_default("sigma_event_accel_mps2"),
        sigma_event_accel_v2_per_m: float = fusion_default("sigma_event_accel_v2_per_m"),
        stand_release_s: float = fusion_default("stand_release_s"),
        departure_accel_std_mps2: float = fusion_default("departure_accel_std_mps2"),
        cruise_accel_mps2: float = fusion_default("cruise_accel_mps2"),
        flagged_position_std_m: float = fusion_default("flagged_position_std_m"),
        flagged_check_std_m: float = fusion_default("flagged_check_std_m"),
        unseen_manoeuvre_accel_std_mps2: float = fusion_default("unseen_manoeuvre_accel_std_mps2"),
        store_history: bool = False,
    ) -> None:
        if not output_rate_hz > 0:
            raise InputError(f"{output_rate_hz=} must be > 0 Hz")
        if n_points < 1:
            raise InputError(f"{n_points=} must be >= 1")
        for name, val in (
            ("jerk_psd", jerk_psd),
            ("sigma_position_m", sigma_position_m),
            ("sigma_speed_mps", sigma_speed_mps),
            ("restart_accel_std_mps2", restart_accel_std_mps2),
            ("accel_max_mps2", accel_max_mps2),
            ("manoeuvre_accel_std_mps2", manoeuvre_accel_std_mps2),
            ("sigma_event_accel_mps2", sigma_event_accel_mps2),
        ):
            if not val > 0:
                raise InputError(f"{name}={val} must be > 0")
        self.output_rate_hz = output_rate_hz
        self.n_points = n_points
        self.jerk_psd = jerk_psd
        self.sigma_position_m = sigma_position_m
        self.sigma_time_s = sigma_time_s
        self.sigma_speed_mps = sigma_speed_mps
        self.sigma_speed_rel = sigma_speed_rel
        self.speed_lever_m = speed_lever_m
        self.event_delay_s = event_delay_s
        self.gate_chi2 = gate_chi2
        self.point_gate_after = point_gate_after
        self.point_hold_s = point_hold_s
        self.restart_accel_std_mps2 = restart_accel_std_mps2
        self.accel_max_mps2 = accel_max_mps2
        self.manoeuvre_accel_std_mps2 = manoeuvre_accel_std_mps2
        if not stand_release_s >= 0:
            raise InputError(f"{stand_release_s=} must be >= 0 s (np.inf: never)")
        if not departure_accel_std_mps2 >= 0:
            raise InputError(f"{departure_accel_std_mps2=} must be >= 0 m/s²")
        if not cruise_accel_mps2 >= 0:
            raise InputError(f"{cruise_accel_mps2=} must be >= 0 m/s² (0: off)")
        self.cruise_accel_mps2 = cruise_accel_mps2
        for name, val in (
            ("flagged_position_std_m", flagged_position_std_m),
            ("flagged_check_std_m", flagged_check_std_m),
        ):
            if not val >= 0:
                raise InputError(f"{name}={val} must be >= 0 m")
        self.flagged_position_std_m = flagged_position_std_m
        self.flagged_check_std_m = flagged_check_std_m
        if not unseen_manoeuvre_accel_std_mps2 >= 0:
            raise InputError(f"{unseen_manoeuvre_accel_std_mps2=} must be >= 0 m/s² (0: off)")
        self.unseen_manoeuvre_accel_std_mps2 = unseen_manoeuvre_accel_std_mps2
        self.sigma_event_accel_mps2 = sigma_event_accel_mps2
        if not sigma_event_accel_v2_per_m >= 0:
            raise InputError(f"{sigma_event_accel_v2_per_m=} must be >= 0 1/m (0: off)")
        self.sigma_event_accel_v2_per_m = sigma_event_accel_v2_per_m
        self.stand_release_s = stand_release_s
        self.departure_accel_std_mps2 = departure_accel_std_mps2
        self.store_history = store_history
        self._par = np.array(
            [
                jerk_psd,
                sigma_position_m,
                sigma_time_s,
                sigma_speed_mps,
                sigma_speed_rel,
                gate_chi2,
                float(point_gate_after),
                point_hold_s,
                restart_accel_std_mps2,
                event_delay_s,
                speed_lever_m,
                accel_max_mps2,
                manoeuvre_accel_std_mps2,
                sigma_event_accel_mps2,
                stand_release_s,
                departure_accel_std_mps2,
                cruise_accel_mps2,
                flagged_position_std_m,
                flagged_check_std_m,
                unseen_manoeuvre_accel_std_mps2,
                sigma_event_accel_v2_per_m,
            ]
        )
        self._par.setflags(write=False)
        super().__init__()

    def _reset(self) -> None:
        self._state = {
            "x": np.zeros(3),
            "p": np.zeros((3, 3)),
            "misc": np.zeros(_NMISC),
            "pts": np.zeros((self.n_points + 1, 2)),
            "next_k": np.full(1, np.nan),  # next grid index (NaN: from t[0])
            "h_t": np.zeros(0),
            "h_new": np.zeros(0),
            "h_xp": np.zeros((0, 3)),
            "h_pp": np.zeros((0, 3, 3)),
            "h_xf": np.zeros((0, 3)),
            "h_pf": np.zeros((0, 3, 3)),
        }

    def process(  # type: ignore[override]
        self,
        t: np.ndarray,
        ev_t: np.ndarray,
        ev_t_emit: np.ndarray,
        ev_point: np.ndarray,
        ev_position_m: np.ndarray,
        ev_speed_mps: np.ndarray,
        ev_accel_mps2: np.ndarray | None = None,
        ev_flagged: np.ndarray | None = None,
        ev_speed_lever_m: np.ndarray | None = None,
        ev_position_std_m: np.ndarray | None = None,
    ) -> Outputs:
        """Fuse one block's events; track samples up to the block's last sample time.

        ``ev_position_std_m`` [m] is the positioner's standard deviation of each event's
        position (the events' ``position_std_m``: 0 for a trusted one, larger for one
        dead-reckoned or ambiguous; NaN or ``None``: 0); it adds to the position noise."""
        t = np.asarray(t, dtype=np.float64)
        if ev_accel_mps2 is None:
            ev_accel_mps2 = np.full(len(ev_t), np.nan)
        if ev_speed_lever_m is None:
            ev_speed_lever_m = np.full(len(ev_t), np.nan)
        if ev_flagged is None:
            ev_flagged = np.zeros(len(ev_t), dtype=bool)
        if ev_position_std_m is None:
            ev_position_std_m = np.zeros(len(ev_t))
        evs = [
            np.asarray(a, dtype=np.float64)
            for a in (
                ev_t,
                ev_t_emit,
                ev_position_m,
                ev_speed_mps,
                ev_accel_mps2,
                ev_flagged,
                ev_speed_lever_m,
                ev_position_std_m,
            )
        ]
        pt = np.asarray(ev_point, dtype=np.int64)
        if any(len(a) != len(pt) for a in evs):
            raise InputError("event arrays differ in length")
        if len(pt) and (pt.min() < 0 or pt.max() > self.n_points):
            raise InputError(f"event point {int(pt.max())} outside 0..{self.n_points}")
        st = self._state
        rate = self.output_rate_hz
        if len(t) and not np.isfinite(st["next_k"][0]):
            st["next_k"][0] = np.ceil(t[0] * rate - 1e-9)
        if len(t):
            k1 = np.floor(t[-1] * rate + 1e-9)
            k0 = st["next_k"][0]
            grid = np.arange(k0, k1 + 1) / rate if k1 >= k0 else np.zeros(0)
            st["next_k"][0] = max(k0, k1 + 1)
        else:
            grid = np.zeros(0)
        order = np.lexsort((pt, evs[0], evs[1]))  # by t_emit, then t, then point
        cap = 3 * len(pt) + 1 if self.store_history else 0
        hist_t = np.zeros((cap, 2))
        hist_x = np.zeros((cap, 6))
        hist_p = np.zeros((cap, 2, 3, 3))
        n_hist = np.zeros(1, dtype=np.int64)
        out, used = _fusion_kernel(
            grid,
            evs[0][order],
            evs[1][order],
            pt[order],
            evs[2][order],
            evs[3][order],
            evs[4][order],
            evs[5][order],
            evs[6][order],
            evs[7][order],
            self._par,
            st["x"],
            st["p"],
            st["misc"],
            st["pts"],
            hist_t,
            hist_x,
            hist_p,
            n_hist,
        )
        if self.store_history:
            n = int(min(n_hist[0], cap))
            st["h_t"] = np.concatenate([st["h_t"], hist_t[:n, 0]])
            st["h_new"] = np.concatenate([st["h_new"], hist_t[:n, 1]])
            st["h_xp"] = np.concatenate([st["h_xp"], hist_x[:n, 0:3]])
            st["h_xf"] = np.concatenate([st["h_xf"], hist_x[:n, 3:6]])
            st["h_pp"] = np.concatenate([st["h_pp"], hist_p[:n, 0]])
            st["h_pf"] = np.concatenate([st["h_pf"], hist_p[:n, 1]])
        used_in = np.zeros(len(pt), dtype=np.int8)
        used_in[order] = used
        return {
            "t": grid,
            "position_m": out[:, 0],
            "speed_mps": out[:, 1],
            "accel_mps2": out[:, 2],
            "position_std_m": out[:, 3],
            "speed_std_mps": out[:, 4],
            "used": used_in,
        }

    def history(self) -> dict[str, np.ndarray]:
        """The stored filter steps (:data:`HISTORY_KEYS`; empty without ``store_history``)."""
        return {k: self._state[k].copy() for k in HISTORY_KEYS}

    def smoothed(self, grid: np.ndarray) -> Outputs:
        """The Rauch–Tung–Striebel smoothed track on ``grid`` [s] over everything processed
        so far (offline; needs ``store_history=True``). See :func:`rts_smooth`."""
        if not self.store_history:
            raise InputError("TrainFusion(store_history=True) is needed to smooth")
        return rts_smooth(
            self.history(),
            self.jerk_psd,
            grid,
            stand_release_s=self.stand_release_s,
            departure_accel_std_mps2=self.departure_accel_std_mps2,
            unseen_manoeuvre_accel_std_mps2=self.unseen_manoeuvre_accel_std_mps2,
        )


def fusion_from_config(
    vehicle: VehicleConfig, *, store_history: bool = False, **overrides: Any
) -> TrainFusion:
    """The :class:`TrainFusion` of a vehicle configuration: its ``[fusion]`` values, one
    gating state per levitation point; ``overrides`` (keys of ``[fusion]``, e.g. a command
    line's options) replace single values. What ``maglev-spd fuse`` and the evaluation
    suite run.

    Examples
    --------
    >>> f = fusion_from_config(VehicleConfig(), output_rate_hz=100.0)
    >>> f.output_rate_hz, f.n_points, f.jerk_psd == VehicleConfig().fusion.jerk_psd
    (100.0, 30, True)
    """
    unknown = sorted(set(overrides) - set(FusionConfig.model_fields))
    if unknown:
        raise InputError(
            f"unknown [fusion] keys {unknown} (allowed: {sorted(FusionConfig.model_fields)})"
        )
    params = {**vehicle.fusion.model_dump(), **overrides}
    return TrainFusion(
        n_points=len(vehicle.levitation_points), store_history=store_history, **params
    )


def speed_levers(probes: np.ndarray, probe_offsets_mm: Sequence[float]) -> np.ndarray:
    """The speed lever ``ℓ`` [m] of each joint event: how far behind probe 1 the centroid
    of the probes its speed was fitted on lies (the events' ``probes``, e.g. ``"1-2-3-4"``
    or ``"3-4"``) — the ``ev_speed_lever_m`` input of :meth:`TrainFusion.process`; NaN
    where ``probes`` names none (the constructor's ``speed_lever_m`` is used there).

    Examples
    --------
    >>> speed_levers(np.array(["1-2-3-4", "1-2", "3-4", ""]), [0.0, 80.0, 160.0, 240.0])
    array([0.12, 0.04, 0.2 ,  nan])
    """
    off = np.asarray(probe_offsets_mm, dtype=np.float64) / 1000.0
    out = np.full(len(probes), np.nan)
    cache: dict[str, float] = {}
    for i, word in enumerate(np.asarray(probes).astype(str)):
        if word not in cache:
            try:
                used = [int(j) for j in word.split("-") if j.strip()]
            except ValueError:
                used = []
            ok = bool(used) and all(1 <= j <= len(off) for j in used)
            cache[word] = float(np.mean(off[np.array(used) - 1]) - off[0]) if ok else np.nan
        out[i] = cache[word]
    return out


#: words of a joint event's ``status`` whose speed carries a bias bounded, not measured:
#: the least-squares line through probes whose lags are not learned yet
#: (:class:`~maglev_spd.shortstator.speed_lsq.LsqSpeedEstimator`)
UNLEARNED_LAG_WORDS = "lags not yet learned"


def fusable_speeds(speed_mps: np.ndarray, status: np.ndarray) -> np.ndarray:
    """The events' speeds as the fusion takes them: NaN (the event is not used) where the
    ``status`` says the speed is only bounded by the probes' lags not yet learned
    (:data:`UNLEARNED_LAG_WORDS`). Its error is a bias of up to the stated bound, the same
    for every such passage of a point, not the noise the fusion's ``σ_v`` describes;
    before such a rule existed these passages had no speed at all.

    Examples
    --------
    >>> fusable_speeds(np.array([10.0, 10.2]), np.array(["ok",
    ...     "degraded: speed within ±0.90 km/h (lags not yet learned, ±150 µs)"])).tolist()
    [10.0, nan]
    """
    v = np.asarray(speed_mps, dtype=np.float64)
    bounded = np.char.find(np.asarray(status).astype(str), UNLEARNED_LAG_WORDS) >= 0
    return np.where(bounded, np.nan, v) if bounded.any() else v


def flagged_events(status: np.ndarray) -> np.ndarray:
    """Which joint events the per-point stages flagged: ``status`` (design.md §2) starting
    with ``degraded`` or ``fault`` — the ``ev_flagged`` input of :meth:`TrainFusion.process`.

    Examples
    --------
    >>> flagged_events(np.array(["ok", "degraded: joint ambiguous", "fault: probes 1 and 3"]))
    array([False,  True,  True])
    """
    st = np.asarray(status).astype(str)
    return np.char.startswith(st, "degraded") | np.char.startswith(st, "fault")


def event_inputs(
    ev: Mapping[str, np.ndarray],
    probe_offsets_mm: Sequence[float],
    *,
    flags: bool = False,
    levers: bool = True,
) -> tuple[
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray,
    np.ndarray | None,
    np.ndarray | None,
    np.ndarray | None,
    np.ndarray | None,
]:
    """The inputs of :meth:`TrainFusion.process` after ``t``, in its order, from a joint
    events table (:func:`~maglev_spd.shortstator.pipeline.analyze_gaps`): times, emission
    times, points, positions, speeds, accelerations (``None`` if the table has none), the
    flags of :func:`flagged_events` (with ``flags``), the speed levers of
    :func:`speed_levers` (with ``levers``, where the table has ``probes``) and the
    positions' standard deviations (``position_std_m``; ``None`` if the table has none).

    Examples
    --------
    >>> ev = {"t": np.array([1.0]), "t_emit": np.array([1.01]), "point": np.array([1]),
    ...       "position_m": np.array([12.0]), "speed_mps": np.array([10.0]),
    ...       "probes": np.array(["1-2-3-4"])}
    >>> ins = event_inputs(ev, (0.0, 80.0, 160.0, 240.0))
    >>> len(ins), ins[5] is None, ins[6] is None, ins[7].tolist(), ins[8] is None
    (9, True, True, [0.12], True)
    """
    return (
        ev["t"],
        ev["t_emit"],
        ev["point"],
        ev["position_m"],
        fusable_speeds(ev["speed_mps"], ev["status"]) if "status" in ev else ev["speed_mps"],
        ev.get("accel_mps2"),
        flagged_events(ev["status"]) if flags else None,
        speed_levers(ev["probes"], probe_offsets_mm) if levers and "probes" in ev else None,
        ev.get("position_std_m"),
    )
