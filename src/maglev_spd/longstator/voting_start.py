"""Start-up steps of the voting kernel (inlined numba steps).

Before the two sensors have agreed once nothing is trusted: the pair's offset may be
unknown (:func:`offset_unknown`), the converters' starts may be open at a phase edge
(:func:`open_start`), a phase-edge spike on one sensor must be told apart
(:func:`edge_spike_at_start`, :func:`edge_spike_consensus`), and a sensor masked for an
EMI hit may come back before the first consensus (:func:`readmit_before_consensus`). Also
the per-sample preliminaries every sample runs: the step limits (:func:`step_limits`),
the sensors referred to sensor 1 (:func:`refer`), a fresh start's state
(:func:`first_sample`) and each sensor's plausibility (:func:`plausibility`). The rule is
described in :mod:`maglev_spd.longstator.voting`.

Examples
--------
>>> import numpy as np
>>> from maglev_spd.longstator.voting_state import ST_CORRECTION, ST_SIZE
>>> st = np.zeros(ST_SIZE, np.int64)
>>> st[ST_CORRECTION + 1] = 2
>>> refer(st, 10.0, 20.0, 0.5, 3)   # r_2 = 20 + 0.5 + 60 (2 + 3)
(10.0, 320.5)
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.longstator._kernels import emit
from maglev_spd.longstator.events import EventKind
from maglev_spd.longstator.voting_gap import edge_distance, mark_masked
from maglev_spd.longstator.voting_state import (
    EMI_MASK_SAMPLES,
    SF_D_VAR,
    SF_GAP_FROM,
    SF_GAP_TO,
    SF_LOCAL_V,
    SF_LOCAL_VAR,
    SF_LOCAL_X,
    SF_MASKED_X,
    SF_ONSET,
    SF_OUT_RING,
    SF_PLAUSIBLE,
    SF_PREV_OUT,
    SF_STEP,
    SF_TRACK_V,
    SF_TRACK_X,
    SPIKE_REF_SAMPLES,
    ST_ACTIVE,
    ST_AGREE_AT,
    ST_AGREE_RUN,
    ST_ALARM,
    ST_AMBIGUOUS,
    ST_CONSENSUS,
    ST_CORRECTION,
    ST_INDEX,
    ST_MASKED,
    ST_MASKED_AT,
    ST_PLAUSIBLE_AT,
    ST_READMIT_AT,
    ST_RIGHT_SENSOR,
    ST_START_OPEN,
    ST_STARTED,
    ST_TRACK_UPDATES,
    ST_WARM_ONCE,
    WARMUP_SAMPLES,
)

__all__ = [
    "edge_spike_at_start",
    "edge_spike_consensus",
    "first_sample",
    "offset_unknown",
    "open_start",
    "plausibility",
    "readmit_before_consensus",
    "refer",
    "step_limits",
]


@njit(cache=True, inline="always")
def step_limits(
    st: np.ndarray, step_max_now: float, step_cap: float, tol_min: float
) -> tuple[float, float]:  # pragma: no cover - compiled
    """The largest plausible step of a sensor in one sample [deg], and its travel part
    ``step_max - 2 tol_min``: until the track has first learnt the speed, at the
    converters' measured speed (so a common-mode hit larger than the train's own travel is
    caught); after that at the largest speed of use (the local predictor and the track
    then judge the steps)."""
    if st[ST_TRACK_UPDATES] >= WARMUP_SAMPLES:
        st[ST_WARM_ONCE] = 1
    step_max = step_max_now if st[ST_WARM_ONCE] == 0 else step_cap
    return step_max, step_max - 2.0 * tol_min


@njit(cache=True, inline="always")
def refer(
    st: np.ndarray, u1: float, u2: float, off2: float, spacing: int
) -> tuple[float, float]:  # pragma: no cover - compiled
    """The two sensors referred to sensor 1: ``r_1 = u_1 + 60 c_1`` and
    ``r_2 = u_2 + δ + 60 (c_2 + S)``, with the count corrections ``c_i``, the pair's
    fractional offset ``δ`` and the spacing ``S`` [deg]."""
    r1 = u1 + 60.0 * st[ST_CORRECTION]
    r2 = u2 + off2 + 60.0 * (st[ST_CORRECTION + 1] + spacing)
    return r1, r2


@njit(cache=True, inline="always")
def offset_unknown(
    st: np.ndarray, s: int, n: int, u1: float, u2: float, off2: float, spacing: int,
    out_r: np.ndarray, out_active: np.ndarray, out_alarm: np.ndarray, out_dev1: np.ndarray,
    out_dev2: np.ndarray, out_masked: np.ndarray, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """The pair's offset is not known yet: the two sensors cannot be compared, so nothing
    is trusted (``alarm``, no active sensor, sensor 1 shown) and nothing is decided (the
    vote starts afresh once the offset is known)."""
    if st[ST_ALARM] == 0:
        emit(ev, n_ev, n, EventKind.ALARM_ON, 0, 0)
        st[ST_ALARM] = 1
    out_r[s] = u1
    out_active[s] = 0
    out_alarm[s] = True
    out_dev1[s] = 0.0
    out_dev2[s] = abs(u2 + off2 + 60.0 * spacing - u1)
    out_masked[s, 0] = False
    out_masked[s, 1] = False
    st[ST_INDEX] = n + 1


@njit(cache=True, inline="always")
def open_start(
    st: np.ndarray, sf: np.ndarray, n: int, u1: float, u2: float, off2: float, open1: int,
    open2: int, spacing: int, band1: float, band2: float, phase0: np.ndarray, travel: float,
    tol_min: float,
) -> bool:  # pragma: no cover - compiled  # fmt: skip
    """Whether the start is still open (nothing trusted); starts afresh when it told that
    all before was a period off.

    Both converters' starts open and one crossed the edge with no count step
    (:class:`PhaseConverter`'s ``start_open`` 3): each may read a whole period off, the
    same way (their phases match) - where that one's first sample (``phase0``, the
    recording's first phases) lay within its count edge's reach of the wrap (``band1``,
    ``band2``: each sensor's own, learnt or the configured prior): a count leads its wrap
    by no more, so farther from the wrap its first count cannot have led it, and the
    crossing without a step is its register's lag, which the converter's continuity
    reads right. So too, before the first consensus, while one converter is undecided so
    and its sensor reads a whole period off the other one, whose start has closed: the
    undecided one's other reading would agree, and which of the two is right only its
    converter tells (after a consensus the edge rule, :func:`edge_spike_at_start`, has
    told). So too while
    both starts are open and both phases have stayed within their count edge's reach of
    the wrap since the first sample (the latch ``ST_AMBIGUOUS``): a first sample just
    below 60 whose counts have both led their wraps reads 60° high on both, just above 0
    with both lagging 60° low. Once a phase has been farther than that from the edge, its
    count has told (one that had led steps back there). If a converter then jumps a whole
    period from its last plausible value (the first counts had led their wraps, or lagged
    and stepped), all that came before was a period off: the state is cleared (keeping
    the alarm and the index) and the switcher starts afresh at this sample; otherwise it
    goes on, warm."""
    undecided1 = open1 == 3 and edge_distance(phase0[0]) < band1
    undecided2 = open2 == 3 and edge_distance(phase0[1]) < band2
    start_open = open1 >= 2 and open2 >= 2 and (undecided1 or undecided2)
    if not start_open and (undecided1 or undecided2) and st[ST_CONSENSUS] == 0:
        r1, r2 = refer(st, u1, u2, off2, spacing)
        start_open = abs(abs(r1 - r2) - 60.0) <= travel + 2 * tol_min
    if st[ST_STARTED] == 0 and st[ST_START_OPEN] == 0:  # the recording's first sample
        st[ST_AMBIGUOUS] = 1
    near = open1 >= 2 and open2 >= 2 and edge_distance(u1) < band1 and edge_distance(u2) < band2
    if not near:
        st[ST_AMBIGUOUS] = 0
    if start_open or st[ST_AMBIGUOUS] == 1:
        st[ST_START_OPEN] = 1
    elif st[ST_START_OPEN] == 1:
        st[ST_START_OPEN] = 0
        r1, r2 = refer(st, u1, u2, off2, spacing)
        d1 = abs(r1 - sf[SF_PLAUSIBLE])
        d2 = abs(r2 - sf[SF_PLAUSIBLE + 1])
        b1 = abs(d1 - 60.0) <= (n - st[ST_PLAUSIBLE_AT]) * travel + 2 * tol_min
        b2 = abs(d2 - 60.0) <= (n - st[ST_PLAUSIBLE_AT + 1]) * travel + 2 * tol_min
        if b1 or b2:
            alarm_on = st[ST_ALARM]
            st[:] = 0
            sf[:] = 0.0
            st[ST_ALARM] = alarm_on
            st[ST_INDEX] = n
    return start_open


@njit(cache=True, inline="always")
def first_sample(
    st: np.ndarray, sf: np.ndarray, u1: float, u2: float, spacing: int, modulus: int,
    tol_min: float, k_sigma: float,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """The first sample (of a fresh start): sensor 2's counter-wrap correction puts
    ``r_1 - r_2`` within half a counter turn; the track, the local predictor and the output
    history start at sensor 1 (so the first prediction ``x + v`` is its first value); the
    variances start at the tolerance floor's; no gap zone, mask or re-admission yet."""
    d = u1 - u2 - 60.0 * spacing
    st[ST_CORRECTION + 1] = int(np.round(d / (60.0 * modulus))) * modulus
    st[ST_STARTED] = 1
    st[ST_ACTIVE] = 1
    sf[SF_TRACK_X] = u1
    sf[SF_ONSET] = u1
    sf[SF_LOCAL_X] = u1
    sf[SF_PREV_OUT] = u1
    sf[SF_OUT_RING : SF_OUT_RING + SPIKE_REF_SAMPLES] = u1
    sf[SF_LOCAL_V] = 0.0
    sf[SF_LOCAL_VAR] = (tol_min / k_sigma) ** 2
    st[ST_AGREE_AT] = -2
    st[ST_READMIT_AT : ST_READMIT_AT + 2] = -(1 << 40)
    sf[SF_TRACK_V] = 0.0
    sf[SF_D_VAR] = (0.5 * tol_min / k_sigma) ** 2
    # a gap zone from +inf to -inf: none recorded yet
    sf[SF_GAP_FROM : SF_GAP_FROM + 2] = np.inf
    sf[SF_MASKED_X : SF_MASKED_X + 2] = np.inf
    sf[SF_GAP_TO : SF_GAP_TO + 2] = -np.inf


@njit(cache=True, inline="always")
def plausibility(
    st: np.ndarray, sf: np.ndarray, r1: float, r2: float, n: int, first: bool, travel: float,
    tol_min: float,
) -> tuple[bool, bool, float, float]:  # pragma: no cover - compiled  # fmt: skip
    """``(plausible1, plausible2, jerk1, jerk2)``: whether each sensor is within the travel
    at the speed limit (plus ``2 tol_min`` for the noise) of its last plausible value, over
    the samples in between, ``|r_i - r_i(k_i)| <= (n - k_i) travel + 2 tol_min`` (then it
    becomes the last plausible value); and each sensor's change of step (its second
    difference) since the last sample (NaN when a step is not known)."""
    step1 = r1 - sf[SF_PLAUSIBLE] if st[ST_PLAUSIBLE_AT] == n - 1 else np.nan
    step2 = r2 - sf[SF_PLAUSIBLE + 1] if st[ST_PLAUSIBLE_AT + 1] == n - 1 else np.nan
    jerk1 = abs(step1 - sf[SF_STEP])
    jerk2 = abs(step2 - sf[SF_STEP + 1])
    sf[SF_STEP] = step1
    sf[SF_STEP + 1] = step2
    plausible1 = (
        first or abs(r1 - sf[SF_PLAUSIBLE]) <= (n - st[ST_PLAUSIBLE_AT]) * travel + 2 * tol_min
    )
    plausible2 = (
        first
        or abs(r2 - sf[SF_PLAUSIBLE + 1]) <= (n - st[ST_PLAUSIBLE_AT + 1]) * travel + 2 * tol_min
    )
    if plausible1:
        sf[SF_PLAUSIBLE] = r1
        st[ST_PLAUSIBLE_AT] = n
    if plausible2:
        sf[SF_PLAUSIBLE + 1] = r2
        st[ST_PLAUSIBLE_AT + 1] = n
    return plausible1, plausible2, jerk1, jerk2


@njit(cache=True)
def edge_spike_at_start(
    u1: float,
    u2: float,
    n1: int,
    n2: int,
    spacing: int,
    st: np.ndarray,
    window: float,
    tol: float,
    off2: float,
) -> bool:
    """Two raw readings ``60 n + p_h`` (count ``n`` unwrapped, phase from ``u mod 60``) a
    whole period apart, both phases in the same edge window: a count can lead its phase
    wrap only just below 60 (reading one period high) and lag it only just above 0 (one
    period low), so the higher reading is the spike in the upper window and the lower one
    in the lower window. Writes the right sensor's 0-based index to ``ST_RIGHT_SENSOR``."""
    p1 = u1 - 60.0 * np.floor(u1 / 60.0)
    p2 = u2 - 60.0 * np.floor(u2 / 60.0)
    upper = p1 > 60.0 - window and p2 > 60.0 - window
    lower = p1 < window and p2 < window
    if not (upper or lower):
        return False
    d = (60.0 * (n1 + st[ST_CORRECTION]) + p1) - (
        60.0 * (n2 + st[ST_CORRECTION + 1] + spacing) + p2 + off2
    )
    if abs(abs(d) - 60.0) >= tol:
        return False
    if (
        abs(
            (u1 + 60.0 * st[ST_CORRECTION]) - (u2 + off2 + 60.0 * (st[ST_CORRECTION + 1] + spacing))
        )
        < tol
    ):
        return False  # the spiking one's converter has removed its spike: they agree
    one_is_higher = d > 0.0
    # upper window: the higher one leads (wrong); lower window: the lower one lags (wrong)
    good = 1 if one_is_higher == upper else 0
    # ... and the right one's converted value must be its raw reading (its converter may
    # carry a spike of its own start by continuity)
    if np.floor((u2 if good else u1) / 60.0) != (n2 if good else n1):
        return False
    st[ST_RIGHT_SENSOR] = good
    return True


@njit(cache=True, inline="always")
def edge_spike_consensus(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], n: int, readmit: int,
    ev: np.ndarray, n_ev: np.ndarray,
) -> float:  # pragma: no cover - compiled  # fmt: skip
    """A phase-edge spike on one sensor before the first consensus, which the edge window
    tells apart (:func:`edge_spike_at_start` found the right sensor): the right one is
    the first consensus - the track, the local predictor and the output history start
    from it, the spiking one is masked (the right one re-admitted if it was masked).
    Returns the new prediction (the right sensor's value)."""
    good = st[ST_RIGHT_SENSOR]
    y0 = r[good]
    for i in range(2):
        if (i == good) == (st[ST_MASKED + i] == 1):
            st[ST_MASKED + i] = 1 - st[ST_MASKED + i]
            st[ST_AGREE_RUN + i] = 0
            if st[ST_MASKED + i] == 1:
                mark_masked(sf, st, i, n, y0, readmit + EMI_MASK_SAMPLES)
            else:
                st[ST_READMIT_AT + i] = n
            kind = EventKind.MASKED if st[ST_MASKED + i] == 1 else EventKind.READMITTED
            emit(ev, n_ev, n, kind, i + 1, 0)
    sf[SF_TRACK_X] = y0
    sf[SF_TRACK_V] = 0.0
    sf[SF_ONSET] = y0
    sf[SF_LOCAL_X] = y0
    sf[SF_LOCAL_V] = 0.0
    sf[SF_PREV_OUT] = y0
    sf[SF_OUT_RING : SF_OUT_RING + SPIKE_REF_SAMPLES] = y0
    sf[SF_PLAUSIBLE + good] = y0
    st[ST_PLAUSIBLE_AT + good] = n
    st[ST_CONSENSUS] = 1
    return y0


@njit(cache=True, inline="always")
def readmit_before_consensus(
    st: np.ndarray, r1: float, r2: float, n: int, tol: float, plausible1: bool,
    plausible2: bool, readmit: int, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Before the first consensus, a sensor masked for an EMI hit (a short mask) that
    agrees with the other one now (``|r_1 - r_2| < tol``), where at least one of them moved
    plausibly from its last plausible value, is re-admitted before the vote: the first
    consensus is then as well founded as one at the very first sample, and an agreement a
    common-mode hit makes (both sensors jump together) is not one."""
    i = 0 if st[ST_MASKED] == 1 else 1
    short = n - st[ST_MASKED_AT + i] <= readmit + EMI_MASK_SAMPLES
    if short and abs(r1 - r2) < tol and (plausible1 or plausible2):
        st[ST_MASKED + i] = 0
        st[ST_AGREE_RUN + i] = 0
        st[ST_READMIT_AT + i] = n
        emit(ev, n_ev, n, EventKind.READMITTED, i + 1, 0)
