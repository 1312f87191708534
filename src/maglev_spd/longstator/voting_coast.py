"""Coasting, re-admission and count correction of the voting kernel (inlined numba steps).

With no sensor chosen the output coasts on the prediction (:func:`coast_output`); masked
sensors are re-synchronised by whole periods and re-admitted against the output
(:func:`readmit_against_output`) or, while coasting, against the prediction
(:func:`readmit_in_coast`); two masked sensors that agree with each other may overrule a
drifted prediction, their counts corrected when they are whole periods off it
(:func:`pair_overrules`). The rule is described in :mod:`maglev_spd.longstator.voting`.

Examples
--------
>>> import numpy as np
>>> from maglev_spd.longstator.voting_state import ST_COAST_RUN, SF_SIZE, ST_SIZE
>>> st, sf = np.zeros(ST_SIZE, np.int64), np.zeros(SF_SIZE)
>>> ev, n_ev = np.zeros((4, 4), np.int64), np.zeros(1, np.int64)
>>> coast_output(st, sf, 100.0, 1, 10, 0, ev, n_ev), int(st[ST_COAST_RUN]), int(n_ev[0])
((100.0, 1), 1, 1)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.longstator._kernels import emit
from maglev_spd.longstator.events import EventKind
from maglev_spd.longstator.voting_gap import edge_distance, record_gap_zone
from maglev_spd.longstator.voting_state import (
    COAST_V_STD_DEG,
    EMI_MASK_SAMPLES,
    LOCAL_WARMUP_SAMPLES,
    READMIT_SPAN_DEG,
    READMIT_TRAVEL_DEG,
    SF_LOCAL_V,
    SF_LOCAL_X,
    SF_LONE_LAG,
    SF_RUN_FROM,
    ST_AGREE_RUN,
    ST_COAST_RUN,
    ST_CONSENSUS,
    ST_CORRECTION,
    ST_LOCAL_RUN,
    ST_MASKED,
    ST_MASKED_AT,
    ST_PAIR_RUN,
    ST_READMIT_AT,
    ST_TRACK_UPDATES,
)

__all__ = [
    "coast_output",
    "pair_overrules",
    "readmit_against_output",
    "readmit_in_coast",
    "readmit_sensor",
]


@njit(cache=True, inline="always")
def coast_output(
    st: np.ndarray, sf: np.ndarray, pred: float, active: int, max_coast: int, n: int,
    ev: np.ndarray, n_ev: np.ndarray,
) -> tuple[float, int]:  # pragma: no cover - compiled  # fmt: skip
    """``(y, active)`` when no sensor is chosen: the output coasts on the prediction plus
    the lag the track had behind a lone sensor (0 after two agreeing ones). Agreement with
    the prediction counts from the coast's start (a sensor masked entering a gap agreed
    with the output until now, but its stall may only be starting). Past ``max_coast``
    samples there is no active sensor (``alarm``)."""
    y = pred + sf[SF_LONE_LAG]
    if st[ST_COAST_RUN] == 0:
        emit(ev, n_ev, n, EventKind.COAST, 0, 0)
        st[ST_AGREE_RUN] = 0
        st[ST_AGREE_RUN + 1] = 0
        st[ST_PAIR_RUN] = 0
    st[ST_COAST_RUN] += 1
    if st[ST_COAST_RUN] > max_coast:
        active = 0
    return y, active


@njit(cache=True, inline="always")
def readmit_sensor(
    st: np.ndarray, sf: np.ndarray, i: int, delta: int, gap: bool, pred: float, spac: float,
    n: int, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Re-admit sensor ``i`` (0-based), its count corrected by ``delta`` periods; ``gap``:
    it comes back from a gap zone (:func:`record_gap_zone`)."""
    if gap:
        record_gap_zone(sf, i, pred, spac)
    if delta != 0:
        st[ST_CORRECTION + i] += delta
        emit(ev, n_ev, n, EventKind.COUNT_CORRECTION, i + 1, delta)
    st[ST_MASKED + i] = 0
    st[ST_READMIT_AT + i] = n
    emit(ev, n_ev, n, EventKind.READMITTED, i + 1, 0)


@njit(cache=True, inline="always")
def readmit_against_output(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], u: tuple[float, float],
    counts: tuple[int, int], y: float, pred: float, tol: float, n: int, readmit: int,
    confirm: int, spac: float, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Re-synchronise and re-admit masked sensors against the output ``y``.

    A masked sensor agrees when ``|y - r_i - 60 Δ| < tol`` with ``Δ = round((y - r_i)/60)``
    the whole periods of its count to correct; or - for a short (EMI) mask, with no count
    to correct, once the local predictor is warm - when it is within ``tol`` of the
    prediction and closer to it than the output (``near_pred``: the lone output sensor may
    be starting to stall at a gap). It is re-admitted after ``readmit`` agreeing samples
    (``confirm`` when ``near_pred``, for a short mask with no count to correct before
    the first consensus: the alarm is up until then although both agree, or when the
    agreement spans ``READMIT_SPAN_DEG`` of travel, at speed); after a gap zone
    or with a count to correct the agreement must also span ``READMIT_TRAVEL_DEG`` of
    travel (a sensor standing still in a gap may agree by chance, modulo 60°, for any
    number of samples). No count correction while the sensor's converter carries a spike
    correction of its own (its value is not its raw reading): the spike ends when its
    phase leaves the edge window, and a count corrected by it would be a period off then."""
    for i in range(2):
        if st[ST_MASKED + i] == 1:
            diff = y - r[i]
            delta = int(np.round(diff / 60.0))
            e_pred = abs(pred - r[i])
            near_pred = (
                delta == 0
                and st[ST_LOCAL_RUN] >= LOCAL_WARMUP_SAMPLES
                and n - st[ST_MASKED_AT + i] <= readmit + EMI_MASK_SAMPLES
                and e_pred < min(tol, abs(pred - y))
            )
            if abs(diff - 60.0 * delta) < tol or near_pred:
                if st[ST_AGREE_RUN + i] == 0:
                    sf[SF_RUN_FROM + i] = pred  # where this agreement run began
                st[ST_AGREE_RUN + i] += 1
                short = delta == 0 and n - st[ST_MASKED_AT + i] <= readmit + EMI_MASK_SAMPLES
                moved = short or abs(pred - sf[SF_RUN_FROM + i]) >= READMIT_TRAVEL_DEG
                quick = (
                    near_pred
                    or (short and st[ST_CONSENSUS] == 0)
                    or abs(pred - sf[SF_RUN_FROM + i]) >= READMIT_SPAN_DEG
                )
                carried = np.floor(u[i] / 60.0) != counts[i]
                if (
                    st[ST_AGREE_RUN + i] >= (confirm if quick else readmit)
                    and moved
                    and not (delta != 0 and carried)
                ):
                    gap = delta != 0 or n - st[ST_MASKED_AT + i] > readmit + EMI_MASK_SAMPLES
                    readmit_sensor(st, sf, i, delta, gap, pred, spac, n, ev, n_ev)
            else:
                st[ST_AGREE_RUN + i] = 0


@njit(cache=True, inline="always")
def readmit_in_coast(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], u: tuple[float, float],
    counts: tuple[int, int], pred: float, tol: float, n: int, readmit: int, confirm: int,
    max_coast: int, dv_max: float, spac: float, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Re-admit masked sensors against the prediction while coasting.

    A sensor masked for an EMI hit is compared with the prediction plus the track's lag
    behind the lone sensor before the coast (the lone track follows slowly, so it lags an
    acceleration): it comes back to where it was relative to the track, no more, after
    ``confirm`` samples, unless it is whole periods off the prediction (a count lost at a
    gap, which at speed passes within those samples: re-synchronised as below once the
    agreement spans ``READMIT_SPAN_DEG``). A sensor back from a gap zone may have lost a
    count there: it is
    re-synchronised to the prediction by whole periods, after ``readmit`` samples (it may
    be standing in the gap, agreeing by chance modulo 60°; ``confirm`` if the agreement
    spans ``READMIT_SPAN_DEG`` of travel), over ``READMIT_TRAVEL_DEG`` of
    travel with a count to correct, and not while its converter carries a spike correction.
    The prediction is a reference while the coast is short (``max_coast``), or for as long
    as it cannot have drifted by half the tolerance at the acceleration limit,
    ``dv_max k²/2 + COAST_V_STD_DEG k < tol/2`` after ``k`` samples (at speed a coast over
    both sensors' zones lasts longer than ``max_coast`` samples but only a few mm)."""
    for i in range(2):
        if st[ST_MASKED + i] == 1:
            short = n - st[ST_MASKED_AT + i] <= readmit + EMI_MASK_SAMPLES
            # whole periods off the prediction is a count lost at a gap, not an EMI hit
            # (which leaves the count as it was) - once it holds over a period of travel
            # (at speed a gap zone passes well within an EMI mask's samples)
            lost = short and np.round((pred - r[i]) / 60.0) != 0
            if lost:
                short = False
            lag = sf[SF_LONE_LAG] if short else 0.0
            diff = pred + lag - r[i]
            delta = 0 if short else int(np.round(diff / 60.0))
            k_c = float(st[ST_COAST_RUN])
            drift_c = 0.5 * dv_max * k_c * k_c + COAST_V_STD_DEG * k_c
            reference = st[ST_COAST_RUN] <= max_coast or drift_c < 0.5 * tol
            if reference and abs(diff - 60.0 * delta) < tol:
                if st[ST_AGREE_RUN + i] == 0:
                    sf[SF_RUN_FROM + i] = pred  # where this agreement run began
                st[ST_AGREE_RUN + i] += 1
                resync_ok = delta == 0 or (
                    abs(pred - sf[SF_RUN_FROM + i]) >= READMIT_TRAVEL_DEG
                    and np.floor(u[i] / 60.0) == counts[i]
                )
                spanned = abs(pred - sf[SF_RUN_FROM + i]) >= READMIT_SPAN_DEG
                need = confirm if short or spanned else readmit
                if st[ST_AGREE_RUN + i] >= need and resync_ok and (spanned or not lost):
                    readmit_sensor(st, sf, i, delta, not short, pred, spac, n, ev, n_ev)
            else:
                st[ST_AGREE_RUN + i] = 0


@njit(cache=True, inline="always")
def pair_overrules(
    st: np.ndarray, sf: np.ndarray, r1: float, r2: float, u1: float, u2: float, pred: float,
    y: float, active: int, tol: float, n: int, readmit: int, confirm: int, max_coast: int,
    dv_max: float, edge_window: float, spac: float, gate_deg: float, ev: np.ndarray,
    n_ev: np.ndarray,
) -> tuple[float, float, float, float, int]:  # pragma: no cover - compiled  # fmt: skip
    """``(r1, r2, pred, y, active)``: two masked sensors that agree with each other, and
    not with the prediction, overrule it while coasting (it drifted).

    Only where the pair disagrees with the prediction (``|(r_1 + r_2)/2 - r̂| >= tol``, or
    a long coast): in a short coast a pair that agrees with the prediction comes back
    against it, and the samples of a common-mode hit (both thrown alike) must not count
    towards the pair's run. After ``confirm`` samples (``readmit`` after a long coast,
    when the alarm is up until then) both are re-admitted as they are, the track learns
    the speed again and the local predictor restarts from them (event
    ``readmit-unreferenced``) - unless:

    - the pair is a whole number of periods off a prediction that cannot have drifted that
      far, ``drift = tol + dv_max k²/2 + COAST_V_STD_DEG k < 20°`` after ``k`` samples
      (within ``drift`` plus what ``gate_deg`` allows beyond ``tol``):
      both carry a count error (one lost at a gap by a sensor that was never re-admitted,
      the other masked before it could be, then the other's at the same gap: zones never
      overlap, so two counts are never lost at once) and their counts are corrected to the
      prediction - but near the phase edge (``edge_window``) it may instead be a count
      spike on both, which passes: no overrule until it does;
    - in a short coast the pair is farther off the prediction than it can have drifted
      (and not by whole periods): a common-mode hit that lasts, the coast goes on (and
      raises the alarm if it lasts ``max_coast`` samples)."""
    pair_off = st[ST_COAST_RUN] > max_coast or abs(0.5 * (r1 + r2) - pred) >= tol
    if not (abs(r1 - r2) < tol and pair_off):
        st[ST_PAIR_RUN] = 0
        return r1, r2, pred, y, active
    st[ST_PAIR_RUN] += 1
    need = confirm if st[ST_COAST_RUN] <= max_coast else readmit
    k_per = np.round((pred - r1) / 60.0)
    drift = (
        tol
        + 0.5 * dv_max * st[ST_COAST_RUN] * st[ST_COAST_RUN]
        + COAST_V_STD_DEG * st[ST_COAST_RUN]
    )
    # whole periods off within the gate: a sensor's own error against the smooth
    # prediction (its phase ripple within a period, common to both, at speed ±1°) is not
    # in their disagreement's tolerance
    whole = (
        k_per != 0
        and abs(pred - r1 - 60.0 * k_per) < drift + max(gate_deg - tol, 0.0)
        and drift < 20.0
    )
    at_edge = min(edge_distance(u1), edge_distance(u2)) < edge_window
    jumped = st[ST_COAST_RUN] <= max_coast and not whole and abs(0.5 * (r1 + r2) - pred) >= drift
    if (
        st[ST_PAIR_RUN] >= need
        and st[ST_MASKED] == 1
        and st[ST_MASKED + 1] == 1
        and not (whole and at_edge)
        and not jumped
    ):
        if whole:
            for i in range(2):
                st[ST_CORRECTION + i] += int(k_per)
                emit(ev, n_ev, n, EventKind.COUNT_CORRECTION, i + 1, int(k_per))
            r1 += 60.0 * k_per
            r2 += 60.0 * k_per
        for i in range(2):
            if st[ST_MASKED + i] == 1 and n - st[ST_MASKED_AT + i] > readmit + EMI_MASK_SAMPLES:
                record_gap_zone(sf, i, pred, spac)
        st[ST_MASKED] = 0
        st[ST_MASKED + 1] = 0
        st[ST_COAST_RUN] = 0
        st[ST_TRACK_UPDATES] = 0  # learn the speed again before trusting the prediction
        active = 1
        y = r1
        pred = r1
        sf[SF_LOCAL_X] = r1 - sf[SF_LOCAL_V]  # the local predictor restarts from them too
        emit(ev, n_ev, n, EventKind.READMIT_UNREFERENCED, 0, 0)
    return r1, r2, pred, y, active
