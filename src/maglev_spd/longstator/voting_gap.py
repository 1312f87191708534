"""Gap zones and the vote of the voting kernel (inlined numba steps).

Where a sensor was masked at a gap and re-admitted is recorded as its gap zone
(:func:`record_gap_zone`, :func:`mark_masked`); with it and the direction of travel,
:func:`lead_sensor` tells which sensor can be entering a gap now. :func:`choose_sensor`
is the vote between the two sensors and the prediction (:func:`disagreement_vote` when
they disagree, :func:`learn_disagreement` when they agree), and
:func:`mask_inconsistent` masks the sensors the vote rejects. The rule is described in
:mod:`maglev_spd.longstator.voting`; the state layout in
:mod:`maglev_spd.longstator.voting_state`.

Examples
--------
>>> edge_distance(119.0), edge_distance(61.5)
(1.0, 1.5)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.longstator._kernels import emit
from maglev_spd.longstator.events import EventKind
from maglev_spd.longstator.voting_state import (
    DBAR_GAIN,
    EARLY_HOLD_SAMPLES,
    EMI_MASK_SAMPLES,
    LOCAL_WARMUP_SAMPLES,
    ONSET_FRACTION,
    ONSET_SAMPLES,
    ONSET_SMOOTH_GAIN,
    SAME_GAP_DEG,
    SAME_GAP_NEAR_DEG,
    SF_AGREE_D,
    SF_D_SMOOTH,
    SF_D_VAR,
    SF_DBAR,
    SF_GAP_FROM,
    SF_GAP_TO,
    SF_LOCAL_V,
    SF_LOCAL_X,
    SF_LONE_LAG,
    SF_MASK_FROM,
    SF_MASKED_X,
    SF_ONSET,
    SF_TRACK_V,
    SPIKE_HOLD,
    ST_AGREE_AT,
    ST_AGREE_RUN,
    ST_BOTH_AT,
    ST_CLOSE_RUN,
    ST_DIRECTION,
    ST_EMI_HOLD_RUN,
    ST_LOCAL_RUN,
    ST_MASKED,
    ST_MASKED_AT,
    ST_READMIT_AT,
    ST_TRACK_UPDATES,
    STANDSTILL_DEG,
)

__all__ = [
    "choose_sensor",
    "disagreement_vote",
    "edge_distance",
    "lead_sensor",
    "learn_disagreement",
    "mark_masked",
    "mask_inconsistent",
    "meets_masked_gap",
    "record_gap_zone",
]


@njit(cache=True)
def edge_distance(value: float) -> float:  # pragma: no cover - compiled
    """Distance [deg] of a converted value's phase from the nearest period edge."""
    phase = value - 60.0 * np.floor(value / 60.0)
    return min(phase, 60.0 - phase)


@njit(cache=True)
def record_gap_zone(sf: np.ndarray, i: int, pred: float, spac: float) -> None:
    """Sensor ``i`` (0-based) comes back after a lost count or a long mask: that was a gap
    zone, from the last close agreement before the mask cluster (``SF_ONSET``) or else the
    cluster's first mask, to here (``SF_GAP_FROM + i`` to ``SF_GAP_TO + i``); a second
    mask in the same zone widens the record. Whichever way the sensor comes back (against
    the output, the prediction, or the other sensor)."""
    first = sf[SF_MASK_FROM + i]  # the first mask of this cluster (see mark_masked)
    onset = sf[SF_ONSET] if abs(sf[SF_ONSET] - first) < spac else first
    a = min(sf[SF_MASKED_X + i], onset, pred, first)
    b = max(sf[SF_MASKED_X + i], onset, pred, first)
    if a < sf[SF_GAP_TO + i] + SAME_GAP_DEG and sf[SF_GAP_FROM + i] - SAME_GAP_DEG < b:
        a = min(a, sf[SF_GAP_FROM + i])
        b = max(b, sf[SF_GAP_TO + i])
    sf[SF_GAP_FROM + i] = a
    sf[SF_GAP_TO + i] = b


@njit(cache=True)
def mark_masked(sf: np.ndarray, st: np.ndarray, i: int, n: int, place: float, within: int) -> None:
    """Sensor ``i`` (0-based) is masked at sample ``n``, track position ``place``. A mask
    within ``within`` samples of the sensor's last re-admission continues the cluster of
    masks that re-admission ended (``SF_MASK_FROM + i`` keeps where the cluster
    began): a gradual stall may pass back through zero and be re-admitted for a few
    samples before it grows; the zone then began at the cluster's first mask, not at this
    one, and the trailing sensor's window must open from there (from this mask it would
    open too late: the trailing sensor's stall would reach the output)."""
    if n - st[ST_READMIT_AT + i] > within:
        sf[SF_MASK_FROM + i] = place
    sf[SF_MASKED_X + i] = place
    st[ST_MASKED_AT + i] = n


@njit(cache=True, inline="always")
def lead_sensor(
    st: np.ndarray, sf: np.ndarray, pred: float, spac: float
) -> int:  # pragma: no cover - compiled
    """The sensor (1, 2) that can be entering a gap now.

    The direction of travel is the sign of the track velocity, kept through a standstill
    (``|v| <= STANDSTILL_DEG``). The leading sensor in that direction can be entering a
    gap (the trailing one enters only after the leading one has left: the zones do not
    overlap) - except where the gap that masked one sensor reaches the other one, ``spac``
    (``S·60°``) further on: ``r_2`` is referred to sensor 1, so sensor 2 meets a gap at
    ``r = (where sensor 1 met it) + S·60°``, in either direction. That window opens
    ``SAME_GAP_NEAR_DEG`` before the recorded zone on the side the train approaches from
    (the other sensor's zone may end only ~13° before: keep clear of it) and closes
    ``SAME_GAP_DEG`` after it."""
    if sf[SF_TRACK_V] > STANDSTILL_DEG:
        st[ST_DIRECTION] = 1
    elif sf[SF_TRACK_V] < -STANDSTILL_DEG:
        st[ST_DIRECTION] = -1
    lead = 1 if st[ST_DIRECTION] >= 0 else 2
    m_lo, m_hi = (SAME_GAP_NEAR_DEG, SAME_GAP_DEG)
    if st[ST_DIRECTION] < 0:
        m_lo, m_hi = m_hi, m_lo
    if sf[SF_GAP_FROM] + spac - m_lo < pred < sf[SF_GAP_TO] + spac + m_hi:
        lead = 2  # sensor 1 met a gap one spacing back: sensor 2 meets it now
    elif sf[SF_GAP_FROM + 1] - spac - m_lo < pred < sf[SF_GAP_TO + 1] - spac + m_hi:
        lead = 1  # sensor 2 met a gap one spacing ahead: sensor 1 meets it now
    return lead


@njit(cache=True, inline="always")
def learn_disagreement(
    st: np.ndarray, sf: np.ndarray, r1: float, r2: float, n: int, sig_a: float
) -> None:  # pragma: no cover - compiled
    """Two agreeing sensors: learn the disagreement ``d = r_1 - r_2``. σ_d² from successive
    differences of ``d`` (white noise: ``Var(Δd) = 2 σ_d²``, an EMA of gain ``sig_a`` of
    ``Δd²/2``), so a slow stall or a static offset under ``tol`` does not widen ``tol``
    (an EMA of ``d²`` learns them); the slow mean ``d̄`` (gain ``DBAR_GAIN``)."""
    dd = r1 - r2
    if st[ST_AGREE_AT] == n - 1:
        dd1 = dd - sf[SF_AGREE_D]
        sf[SF_D_VAR] += sig_a * (0.5 * dd1 * dd1 - sf[SF_D_VAR])
    sf[SF_AGREE_D] = dd
    st[ST_AGREE_AT] = n
    if st[ST_TRACK_UPDATES] == 0:
        sf[SF_DBAR] = dd
    else:
        sf[SF_DBAR] += DBAR_GAIN * (dd - sf[SF_DBAR])


@njit(cache=True, inline="always")
def disagreement_vote(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], pred: float, tol: float,
    gate: float, lead: int, active: int,
) -> tuple[int, bool]:  # pragma: no cover - compiled  # fmt: skip
    """Two healthy sensors that disagree by ``tol`` or more: ``(chosen, emi_hold)``.

    Only the sensor that can be entering a gap (``lead``) is masked, unless the other one
    is clearly the inconsistent one (an EMI hit): off the prediction by more than ``tol``
    and twice as far as the lead one. An EMI hit on the output sensor (the trailing one,
    while the local predictor is warm and not already held ``SPIKE_HOLD`` samples) is not
    handed over to the lead one, whose stall may be starting under ``tol``: the output is
    held on the local prediction instead (``emi_hold``; an EMI hit lasts 1-2 samples) and
    nothing is masked. The output sensor counts as hit also when it is farther from the
    local prediction (which follows it) than the other sensor is, though within ``tol`` of
    the slow track. A chosen sensor must be within ``gate`` of the prediction (0: none)."""
    e_lead = abs(r[lead - 1] - pred)
    e_trail = abs(r[2 - lead] - pred)
    lp = sf[SF_LOCAL_X] + sf[SF_LOCAL_V]
    hit_out = (
        active == 3 - lead
        and st[ST_LOCAL_RUN] >= LOCAL_WARMUP_SAMPLES
        and st[ST_EMI_HOLD_RUN] < SPIKE_HOLD
    )
    jumped = abs(r[2 - lead] - lp) > abs(r[lead - 1] - lp)
    if hit_out and jumped:
        return active, True
    if e_trail > tol and e_trail > 2.0 * e_lead:
        if hit_out:
            return active, True
        return (lead if e_lead < gate else 0), False
    return (3 - lead if e_trail < gate else 0), False


@njit(cache=True, inline="always")
def choose_sensor(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], ok1: bool, ok2: bool, pred: float,
    tol: float, gate: float, tol_min: float, lead: int, active: int, n: int, sig_a: float,
    gate_deg: float, spac: float,
) -> tuple[int, bool, bool]:  # pragma: no cover - compiled  # fmt: skip
    """``(chosen, agree, emi_hold)``: the sensor the output takes (0: none, coast).

    Both healthy: the place where they last agreed within ``ONSET_FRACTION tol_min`` (their
    disagreement smoothed over a few samples, so the noise does not break the run) for
    ``ONSET_SAMPLES`` (not ``tol``: σ_d learns a slow stall, and a stall may stay under
    ``tol_min`` for long or pass through zero) is where a gap zone starts. A hold over an
    EMI hit on the output sensor lasts ``SPIKE_HOLD`` samples (the hit's second sample may
    be smaller and pass as healthy). Two that agree (``|r_1 - r_2| < tol``, their mean
    within ``gate`` of the prediction) give the sensor that cannot be entering a gap, so a
    stall that has not yet grown past the tolerance never reaches the output; both jumping
    together off the prediction (common-mode EMI) is a coast. Else
    :func:`disagreement_vote`. A lone healthy sensor is chosen within ``gate`` of the
    prediction - or, while the track is no reference yet, within ``gate_deg`` of the local
    predictor once that is warm - and, once the track is a reference, where it is at the
    place where the other one's mask began, one spacing on (:func:`meets_masked_gap`),
    within ``tol`` of the prediction plus its own mean lead over the track
    (``SF_LONE_LAG``)."""
    r1, r2 = r
    chosen = 0
    agree = False
    emi_hold = False
    if ok1 and ok2:
        d_s = sf[SF_D_SMOOTH]
        d_s = d_s + ONSET_SMOOTH_GAIN * (r1 - r2 - d_s) if st[ST_BOTH_AT] == n - 1 else r1 - r2
        sf[SF_D_SMOOTH] = d_s
        st[ST_CLOSE_RUN] = st[ST_CLOSE_RUN] + 1 if abs(d_s) < ONSET_FRACTION * tol_min else 0
        if st[ST_CLOSE_RUN] >= ONSET_SAMPLES:
            sf[SF_ONSET] = pred
        if 0 < st[ST_EMI_HOLD_RUN] < SPIKE_HOLD:
            chosen = active
            emi_hold = True
        elif abs(r1 - r2) < tol:
            if abs(0.5 * (r1 + r2) - pred) < gate:
                agree = True
                chosen = 3 - lead
                learn_disagreement(st, sf, r1, r2, n, sig_a)
        else:
            chosen, emi_hold = disagreement_vote(st, sf, r, pred, tol, gate, lead, active)
    elif ok1 or ok2:
        i = 0 if ok1 else 1
        ref, lone_gate = pred, gate
        if not np.isfinite(gate) and st[ST_LOCAL_RUN] >= LOCAL_WARMUP_SAMPLES:
            # the track is no reference yet, the local predictor is: a lone sensor far off
            # it (one crossing its gap soon after the start, at speed) is not followed
            ref = sf[SF_LOCAL_X] + sf[SF_LOCAL_V]
            lone_gate = gate_deg
        elif not np.isfinite(gate) and st[ST_TRACK_UPDATES] >= EARLY_HOLD_SAMPLES:
            # neither is warm, but the track's warm-up prediction (the mean slope over
            # EARLY_HOLD_SAMPLES or more agreeing samples) is: a lone sensor off it by more
            # than the gate is crossing its gap (at speed, within a few samples of the first
            # agreement), not moving as a train can
            lone_gate = gate_deg
        if abs(r[i] - ref) < lone_gate:
            chosen = i + 1
        if chosen != 0 and np.isfinite(gate) and meets_masked_gap(st, sf, 1 - i, pred, spac):
            # ... against the prediction plus the lone sensor's mean lead over the slow
            # track (which lags an accelerating train)
            if abs(r[i] - pred - sf[SF_LONE_LAG]) >= tol:
                chosen = 0
    return chosen, agree, emi_hold


@njit(cache=True, inline="always")
def meets_masked_gap(
    st: np.ndarray, sf: np.ndarray, j: int, pred: float, spac: float
) -> bool:  # pragma: no cover - compiled
    """Whether the lone sensor is, while sensor ``j`` (0-based) is still masked, at the
    place where ``j``'s mask began, one spacing on in the direction of travel (from
    ``SAME_GAP_NEAR_DEG`` before it to ``SAME_GAP_DEG`` after: where a stall begins):
    sensor 2 meets sensor 1's gap at ``r + S·60°`` going forward, sensor 1 meets sensor
    2's at ``r - S·60°`` in reverse.

    At low speed the masked sensor has left its gap zone and been re-admitted before the
    other one gets there; when the train covers the spacing in fewer samples than that
    takes (``S·60° / |v|`` < the zone's samples plus ``readmit_samples``: at 100 m/s,
    500 µs and 3τ, 5 samples), the lone sensor enters the same gap with no other sensor
    to check it, only the prediction. A stall grows from zero, and the gate, sized for
    the prediction's uncertainty over a coast, lets its first degrees pass; the
    tolerance the two sensors are held to while they agree does not."""
    if st[ST_MASKED + j] == 0:
        return False
    direction = 1 if j == 0 else -1
    if st[ST_DIRECTION] != direction:
        return False
    target = sf[SF_MASK_FROM + j] + direction * spac
    return -SAME_GAP_NEAR_DEG < direction * (pred - target) < SAME_GAP_DEG


@njit(cache=True, inline="always")
def mask_inconsistent(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], chosen: int, emi_hold: bool,
    pred: float, tol: float, gate: float, n: int, readmit: int, ev: np.ndarray,
    n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Mask, at once, every healthy sensor inconsistent with the chosen one
    (``|r_i - r_chosen| >= tol``), or with the prediction when none is chosen
    (``|r_i - r̂| >= gate``); nothing during a hold over an EMI hit. Where it was masked is
    recorded (a gap if it lasts or loses a count)."""
    st[ST_EMI_HOLD_RUN] = st[ST_EMI_HOLD_RUN] + 1 if emi_hold else 0
    for i in range(2):
        if st[ST_MASKED + i] != 0 or emi_hold:
            continue
        if chosen != 0:
            bad = i + 1 != chosen and abs(r[i] - r[chosen - 1]) >= tol
        else:
            bad = abs(r[i] - pred) >= gate
        if bad:
            st[ST_MASKED + i] = 1
            st[ST_AGREE_RUN + i] = 0
            mark_masked(sf, st, i, n, pred, readmit + EMI_MASK_SAMPLES)
            emit(ev, n_ev, n, EventKind.MASKED, i + 1, 0)
