"""The output of the voting kernel and its motion prediction (inlined numba steps).

When the vote chose a sensor, :func:`sensor_output` gives the output: the sensor's value,
or the fast local prediction over an EMI hit (:func:`is_spike`, :func:`is_early_spike`),
or the other sensor plus the mean disagreement over a small hit on the output sensor
(:func:`cross_over`). Then the slow acceleration-limited track (:func:`update_track`)
and the local α-β predictor with the start-up excursion (:func:`update_local`) learn from
the output, and :func:`write_output` writes the sample. The rule is described in
:mod:`maglev_spd.longstator.voting`.

Examples
--------
>>> import numpy as np
>>> from maglev_spd.longstator.voting_state import SF_SIZE, ST_SIZE
>>> st, sf = np.zeros(ST_SIZE, np.int64), np.zeros(SF_SIZE)
>>> update_track(st, sf, (1.0, 1.0), 1, True, False, 1.0, 0.0, 0, 0.3, 0.02, 0.02, 0.1)
>>> float(sf[SF_TRACK_X])   # the first agreeing sample starts the track's warm-up
1.0
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.longstator._kernels import emit
from maglev_spd.longstator.events import EventKind
from maglev_spd.longstator.voting_state import (
    CROSS_K_SIGMA,
    EARLY_HOLD_SAMPLES,
    LOCAL_ALPHA,
    LOCAL_BETA,
    LOCAL_WARMUP_SAMPLES,
    LONE_LAG_GAIN,
    SF_BEFORE_STEP,
    SF_BOTH_D,
    SF_D_VAR,
    SF_DBAR,
    SF_LOCAL_V,
    SF_LOCAL_VAR,
    SF_LOCAL_X,
    SF_LONE_LAG,
    SF_OUT_RING,
    SF_PREV_OUT,
    SF_TRACK_FIRST,
    SF_TRACK_V,
    SF_TRACK_X,
    SPIKE_HOLD,
    SPIKE_K_SIGMA,
    SPIKE_REF_SAMPLES,
    ST_ACTIVE,
    ST_ALARM,
    ST_BEFORE_STEP_AT,
    ST_BOTH_AT,
    ST_COAST_RUN,
    ST_CROSS_RUN,
    ST_EXCURSION,
    ST_HOLD_RUN,
    ST_INDEX,
    ST_LOCAL_RUN,
    ST_MASKED,
    ST_TRACK_FIRST_AT,
    ST_TRACK_UPDATES,
    STEADY_K_SIGMA,
    WARMUP_SAMPLES,
)

__all__ = [
    "cross_over",
    "is_early_spike",
    "is_spike",
    "sensor_output",
    "update_local",
    "update_track",
    "write_output",
]


@njit(cache=True, inline="always")
def is_spike(
    st: np.ndarray, r: tuple[float, float], y: float, lp: float, ref: float, spike_tol: float,
    chosen: int, active: int, agree: bool, after_emi_hold: bool, tol: float, tol_max: float,
    gate_deg: float,
) -> bool:  # pragma: no cover - compiled  # fmt: skip
    """An EMI hit smaller than ``gate_deg`` on a lone sensor or on both agreeing ones, seen
    by the fast local α-β predictor ``lp`` of the output: ``|y - lp| > spike_tol``.

    Not across a switch or a hand-over, except out of a coast (the output was the
    prediction) or, at a hand-over between two agreeing sensors, a jump larger than
    ``tol_max`` (they differ by less than ``tol``: a common-mode hit came with it), or one
    the former output sensor made too (both jumped the same way from ``lp``: a common-mode
    hit at the hand-over, which the jump of the disagreement alone cannot be). Only once
    the local predictor is warm (its own warm-up, not the track's: the track re-learns the
    speed after the sensors overruled it, and a hit in those samples must be held). Away
    from where the output was ``SPIKE_REF_SAMPLES`` ago, carried on at the track's speed
    (``ref``): a jump back towards it ends an excursion the local predictor followed (a
    ripple, or a hit it was not held on). Not chained to a hold over an EMI hit on the
    output sensor (``lp`` drifts while held), unless the jump is larger than ``tol``, more
    than ``lp`` drifts in 2 samples. At most ``SPIKE_HOLD`` samples, 2 more for a jump
    larger than ``min(gate_deg, tol)``, which no motion makes against ``lp``: a hold on
    noise just before a two-sample hit must not use up the hold."""
    return (
        (agree or st[ST_MASKED] + st[ST_MASKED + 1] == 1)
        and (
            chosen == active
            or st[ST_COAST_RUN] > 0
            or (agree and abs(y - lp) > tol_max)
            or (
                agree
                and active != 0
                and abs(r[active - 1] - lp) > spike_tol
                and (r[active - 1] - lp) * (y - lp) > 0
            )
        )
        and st[ST_LOCAL_RUN] >= LOCAL_WARMUP_SAMPLES
        and abs(y - lp) > spike_tol
        and abs(y - ref) > abs(lp - ref)
        and (not after_emi_hold or abs(y - lp) > tol)
        and (
            st[ST_HOLD_RUN] < SPIKE_HOLD
            or (st[ST_HOLD_RUN] < SPIKE_HOLD + 2 and abs(y - lp) > min(gate_deg, tol))
        )
    )


@njit(cache=True, inline="always")
def is_early_spike(
    st: np.ndarray, y: float, pred: float, chosen: int, active: int, agree: bool,
    tol_min: float,
) -> bool:  # pragma: no cover - compiled  # fmt: skip
    """While the local predictor is still warming up: the track's warm-up prediction (the
    mean slope since the first agreement, once it has ``EARLY_HOLD_SAMPLES`` agreeing
    samples) is the reference for a common-mode hit on agreeing sensors, or for the first
    stalled samples of a lone sensor entering its gap - a jump of more
    than ``2 tol_min`` from it, held at most ``SPIKE_HOLD`` samples (a hold on noise costs
    the prediction's error, well under it)."""
    return (
        (agree or st[ST_MASKED] + st[ST_MASKED + 1] == 1)
        and chosen == active
        and st[ST_LOCAL_RUN] < LOCAL_WARMUP_SAMPLES
        and EARLY_HOLD_SAMPLES <= st[ST_TRACK_UPDATES] < WARMUP_SAMPLES
        and st[ST_COAST_RUN] == 0
        and abs(y - pred) > 2.0 * tol_min
        and st[ST_HOLD_RUN] < SPIKE_HOLD
    )


@njit(cache=True, inline="always")
def cross_over(
    st: np.ndarray, sf: np.ndarray, r1: float, r2: float, y: float, lp: float, spike_tol: float,
    chosen: int, active: int, agree: bool, jerk1: float, jerk2: float, n: int,
) -> tuple[float, bool]:  # pragma: no cover - compiled  # fmt: skip
    """``(y, cross)``: a hit on the output sensor under the spike threshold, with the other
    one steady, is crossed over to the other sensor plus the mean disagreement ``d̄``.

    The disagreement ``d = r_1 - r_2`` jumps by more than ``CROSS_K_SIGMA √2 σ_d`` from a
    sample where it sat within ``STEADY_K_SIGMA σ_d`` of ``d̄`` (on the second sample:
    ``d`` is still more than ``CROSS_K_SIGMA σ_d`` from ``d̄``); the output sensor is the
    one that jumped - farther from the local prediction ``lp`` and the larger change of its
    own step (both must say so: the local predictor may lag a braking, a sensor's step is
    noisy); and the other sensor plus ``d̄`` is within ``spike_tol/2`` of ``lp``. The output
    is then the other sensor plus ``d̄`` (the output sensor's bias kept) for at most
    ``SPIKE_HOLD`` samples. A stall of the other sensor (the one that can be entering a
    gap) moves ``d`` gradually: ``d`` has left ``d̄`` before it jumps, and it is the other
    sensor's step that changes - the cross-over is not taken."""
    cross = False
    if (
        agree
        and chosen == active
        and st[ST_LOCAL_RUN] >= LOCAL_WARMUP_SAMPLES
        and st[ST_TRACK_UPDATES] >= WARMUP_SAMPLES
        and st[ST_BOTH_AT] == n - 1
        and st[ST_CROSS_RUN] < SPIKE_HOLD
    ):
        dbar = sf[SF_DBAR]
        o = r2 + dbar if chosen == 1 else r1 - dbar
        if st[ST_CROSS_RUN] == 0:
            jump = abs((r1 - r2) - sf[SF_BOTH_D]) > CROSS_K_SIGMA * np.sqrt(
                2.0 * sf[SF_D_VAR]
            ) and abs(sf[SF_BOTH_D] - dbar) < STEADY_K_SIGMA * np.sqrt(sf[SF_D_VAR])
        else:
            jump = abs((r1 - r2) - dbar) > CROSS_K_SIGMA * np.sqrt(sf[SF_D_VAR])
        out_jumped = abs(y - lp) > abs(o - lp) and (jerk1 > jerk2 if chosen == 1 else jerk2 > jerk1)
        cross = jump and abs(o - lp) < 0.5 * spike_tol and out_jumped
        if cross:
            y = o
    st[ST_CROSS_RUN] = st[ST_CROSS_RUN] + 1 if cross else 0
    return y, cross


@njit(cache=True, inline="always")
def sensor_output(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], chosen: int, active: int,
    agree: bool, emi_hold: bool, after_emi_hold: bool, pred: float, tol: float, tol_min: float,
    tol_max: float, gate_deg: float, jerk1: float, jerk2: float, n: int,
) -> tuple[float, bool, bool]:  # pragma: no cover - compiled  # fmt: skip
    """``(y, held, snap)``: the output when a sensor is chosen - its value, or held.

    An EMI hit smaller than ``gate_deg`` on a lone sensor, or on both agreeing ones, is
    tested against a fast local α-β predictor of the output ``lp = x_loc + v_loc`` (the
    slow track may lag a real deceleration by a few degrees; this one follows within a few
    samples): a jump of more than ``spike_tol = max(SPIKE_K_SIGMA σ_loc, tol_min/2)`` (a
    hold costs little, the local prediction is good over 2 samples) is held on ``lp``
    (:func:`is_spike`); so is a hold over an EMI hit on the output sensor (``emi_hold``).
    Before the local predictor is warm, :func:`is_early_spike` holds on the prediction.
    Otherwise :func:`cross_over` may take the other sensor; a jump the output takes (the
    end of an excursion, a switch) restarts the local predictor from it (``snap``), or its
    slow re-convergence would look like hits in the next samples."""
    y = r[chosen - 1]
    lp = sf[SF_LOCAL_X] + sf[SF_LOCAL_V]
    ref = sf[SF_OUT_RING + n % SPIKE_REF_SAMPLES] + SPIKE_REF_SAMPLES * sf[SF_TRACK_V]
    spike_tol = max(SPIKE_K_SIGMA * np.sqrt(sf[SF_LOCAL_VAR]), 0.5 * tol_min)
    if emi_hold:
        return lp, True, False
    if is_spike(
        st, r, y, lp, ref, spike_tol, chosen, active, agree, after_emi_hold, tol, tol_max, gate_deg
    ):
        st[ST_HOLD_RUN] += 1
        return lp, True, False
    if is_early_spike(st, y, pred, chosen, active, agree, tol_min):
        st[ST_HOLD_RUN] += 1
        return pred, True, False
    st[ST_HOLD_RUN] = 0
    y, cross = cross_over(
        st, sf, r[0], r[1], y, lp, spike_tol, chosen, active, agree, jerk1, jerk2, n
    )
    snap = abs(y - lp) > spike_tol and not cross
    return y, False, snap


@njit(cache=True, inline="always")
def update_track(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], chosen: int, agree: bool,
    held: bool, y: float, pred: float, n: int, alpha: float, alpha_lone: float, beta: float,
    dv_max: float,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """The slow track: constant velocity, acceleration-limited.

    ``x = r̂ + g (m - r̂)``, ``v += clip(β (m - r̂), ±dv_max)``, fed with gain ``alpha`` the
    sensor that cannot be entering a gap while the two agree (not their mean: it carries
    half the other one's stall, under ``tol``, into the track), ``alpha_lone`` a lone
    sensor (so a slowly stalling lone sensor drifts away from it; the lone sensor's mean
    lead over the track is learnt, gain ``LONE_LAG_GAIN``), and nothing while they
    disagree, the output coasts, or a held EMI hit (in its warm-up the track would take
    the hit as its position and slope). For its first ``WARMUP_SAMPLES`` agreeing samples
    the velocity is the mean slope since the first one, before the acceleration limit
    applies (a sensor's phase ripples within a period, so a fast tracker would end its
    warm-up on a ripple)."""
    lone = False
    if held:
        gain = 0.0
        meas = pred
    elif agree:
        gain = alpha
        meas = r[chosen - 1]
    elif chosen != 0 and (st[ST_MASKED] + st[ST_MASKED + 1]) == 1:
        gain = alpha_lone
        meas = y
        lone = True
    else:
        gain = 0.0
        meas = pred
    resid = meas - pred
    sf[SF_TRACK_X] = pred + gain * resid
    if lone:
        sf[SF_LONE_LAG] += LONE_LAG_GAIN * (resid - sf[SF_LONE_LAG])
    elif agree:
        sf[SF_LONE_LAG] = 0.0
    if gain > 0.0:
        if agree and st[ST_TRACK_UPDATES] < WARMUP_SAMPLES:
            if st[ST_TRACK_UPDATES] == 0:
                sf[SF_TRACK_FIRST] = meas
                st[ST_TRACK_FIRST_AT] = n
            st[ST_TRACK_UPDATES] += 1
            if n > st[ST_TRACK_FIRST_AT]:
                sf[SF_TRACK_V] = (meas - sf[SF_TRACK_FIRST]) / (n - st[ST_TRACK_FIRST_AT])
            sf[SF_TRACK_X] = meas
        else:
            sf[SF_TRACK_V] += min(max(beta * resid, -dv_max), dv_max)


@njit(cache=True, inline="always")
def update_local(
    st: np.ndarray, sf: np.ndarray, y: float, snap: bool, had_consensus: bool, alarm: bool,
    n: int, step_max: float, tol_min: float, sig_a: float,
) -> bool:  # pragma: no cover - compiled  # fmt: skip
    """The local α-β predictor of the output, and the start-up excursion; returns whether
    this sample is part of an excursion.

    ``e = y - (x_loc + v_loc)``, ``x_loc += v_loc + LOCAL_ALPHA e`` (or ``y`` on a
    snap), ``v_loc += LOCAL_BETA e``. Start-up, before the local predictor knows the
    speed: an output step between consecutive samples larger than ``step_max`` (the
    travel at the speed limit plus ``2 tol_min``) from a trusted output (the first
    consensus may well be far from an untrusted start) is an EMI hit on both sensors
    (they agreed on it): the alarm is raised until the output has moved plausibly for
    the local warm-up again - or until it comes back, at most ``SPIKE_HOLD + 1`` samples
    later, within a plausible travel of where it was before the first implausible step:
    that excursion was the hit (an EMI hit lasts 1-2 samples), the local predictor
    restarts from its two ends and the alarm ends. σ_loc² (gain ``sig_a``) learns from
    trusted outputs only - not while held, before the first consensus, nor from a start-up
    hit's excursion and its end (the local predictor restarts there): a hit it learnt
    would hide the next one."""
    lres = y - (sf[SF_LOCAL_X] + sf[SF_LOCAL_V])
    sf[SF_LOCAL_X] = y if snap else sf[SF_LOCAL_X] + sf[SF_LOCAL_V] + LOCAL_ALPHA * lres
    sf[SF_LOCAL_V] += LOCAL_BETA * lres
    excursion = (
        st[ST_LOCAL_RUN] < LOCAL_WARMUP_SAMPLES
        and had_consensus
        and abs(y - sf[SF_PREV_OUT]) > step_max
    )
    if excursion:
        k_back = n - st[ST_BEFORE_STEP_AT]
        back = (
            st[ST_EXCURSION] == 1
            and k_back <= SPIKE_HOLD + 1
            and abs(y - sf[SF_BEFORE_STEP]) <= k_back * (step_max - 2.0 * tol_min) + 2.0 * tol_min
        )
        if back:
            st[ST_EXCURSION] = 0
            sf[SF_LOCAL_X] = y
            sf[SF_LOCAL_V] = (y - sf[SF_BEFORE_STEP]) / k_back
        elif st[ST_EXCURSION] == 0:
            sf[SF_BEFORE_STEP] = sf[SF_PREV_OUT]  # the last output before the excursion
            st[ST_BEFORE_STEP_AT] = n - 1
            st[ST_EXCURSION] = 1
        st[ST_LOCAL_RUN] = 0
    elif st[ST_LOCAL_RUN] < LOCAL_WARMUP_SAMPLES:
        st[ST_LOCAL_RUN] += 1
        if st[ST_LOCAL_RUN] == LOCAL_WARMUP_SAMPLES:
            st[ST_EXCURSION] = 0
    if st[ST_HOLD_RUN] == 0 and not alarm and not excursion:
        sf[SF_LOCAL_VAR] += sig_a * (lres * lres - sf[SF_LOCAL_VAR])
    return excursion


@njit(cache=True, inline="always")
def write_output(
    st: np.ndarray, sf: np.ndarray, s: int, n: int, y: float, r1: float, r2: float,
    both_healthy: bool, active: int, shown: int, alarm: bool, out_r: np.ndarray,
    out_active: np.ndarray, out_alarm: np.ndarray, out_dev1: np.ndarray, out_dev2: np.ndarray,
    out_masked: np.ndarray, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Keep the output history (the previous output, the ring of the last
    ``SPIKE_REF_SAMPLES``, the disagreement while both were healthy), emit
    ``alarm-on``/``alarm-off`` where the alarm changes, and write sample ``s``'s
    outputs: ``y``, the shown sensor, the alarm, each sensor's deviation ``|r_i - y|``,
    the masks."""
    sf[SF_PREV_OUT] = y
    sf[SF_OUT_RING + n % SPIKE_REF_SAMPLES] = y
    if both_healthy:
        sf[SF_BOTH_D] = r1 - r2
        st[ST_BOTH_AT] = n
    if alarm and st[ST_ALARM] == 0:
        emit(ev, n_ev, n, EventKind.ALARM_ON, 0, 0)
    elif not alarm and st[ST_ALARM] == 1:
        emit(ev, n_ev, n, EventKind.ALARM_OFF, active, 0)
    st[ST_ALARM] = 1 if alarm else 0
    st[ST_ACTIVE] = active
    out_r[s] = y
    out_active[s] = shown
    out_alarm[s] = alarm
    out_dev1[s] = abs(r1 - y)
    out_dev2[s] = abs(r2 - y)
    out_masked[s, 0] = st[ST_MASKED] == 1
    out_masked[s, 1] = st[ST_MASKED + 1] == 1
    st[ST_INDEX] = n + 1
