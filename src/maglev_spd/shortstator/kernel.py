"""The one compiled per-sample kernel of paper B steps 1–4 for one levitation point.

:func:`point_kernel` runs, sample by sample over a block, any contiguous selection of

1. filter — hold invalid readings, Butterworth low-pass in direct form II transposed
   (the rounding of :func:`scipy.signal.lfilter`; :class:`~maglev_spd.dsp.shortstator_filters.
   ProbeFilter` is the stage),
2. faults — fault codes from the raw readings
   (:class:`~maglev_spd.shortstator.faults.ProbeFaultMonitor`),
3. crossings — crossing times and height steps
   (:class:`~maglev_spd.shortstator.joints.CrossingDetector`),

on the stages' own state arrays. The stages call it for their own step (flags
:data:`FAULTS` or :data:`CROSSINGS`, writing the per-sample outputs); the pipeline calls it
for all three at once (:data:`FUSED`), keeping only the events — no per-sample arrays, one
pass over the data. The code is written out inline (no helper calls in the sample loop:
a numba call with array arguments costs ~100 ns in reference counting, more than the work).
The filter runs probe by probe over chunks of 64 samples into a scratch array, the other
steps sample by sample.

Examples
--------
>>> import numpy as np
>>> from maglev_spd.dsp.shortstator_filters import ProbeFilter
>>> from maglev_spd.shortstator.faults import ProbeFaultMonitor
>>> from maglev_spd.shortstator.joints import CrossingDetector
>>> stages = ProbeFilter(4), ProbeFaultMonitor(4), CrossingDetector(4)
>>> t = np.arange(1000) / 5000.0
>>> out = run_fused(*stages, t, np.full((4, 1000), 8.0))
>>> len(out["t_cross"]), len(out["step_mm"])
(0, 0)
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from maglev_spd.dsp.shortstator_filters import filter_start

__all__ = [
    "CROSSINGS",
    "FAULTS",
    "FILTER",
    "FUSED",
    "N_CROSS_FIELDS",
    "N_STEP_FIELDS",
    "point_kernel",
    "run_fused",
]

FILTER, FAULTS, CROSSINGS = 1, 2, 4
FUSED = FILTER | FAULTS | CROSSINGS
#: ``flags`` bit: write the fault codes to ``code_out``.
WRITE_CODES = 8
N_CROSS_FIELDS = 8  # probe, t_cross, peak_mm, area_mm_s, duration_s, code, fault_mask, t_emit
N_STEP_FIELDS = 4  # step_t, step_a, step_b, step_mm
_CHUNK = 64  # samples between checks of the event buffers' room


@njit(cache=True)
def grow_rows(a: np.ndarray, need: int) -> np.ndarray:  # pragma: no cover
    """``a`` with at least ``need`` rows (doubling; the first rows kept)."""
    if need <= a.shape[0]:
        return a
    b = np.empty((max(need, 2 * a.shape[0]), a.shape[1]))
    b[: a.shape[0]] = a
    return b


@njit(cache=True)
def median4(a: float, b: float, c: float, d: float) -> float:  # pragma: no cover
    """Median of four finite numbers without branches: the middle two of the sorted four
    are ``max(min(a, b), min(c, d))`` and ``min(max(a, b), max(c, d))`` (their sum is the
    sorted ``buf[1] + buf[2]`` exactly; an insertion sort mispredicts on noisy readings)."""
    lo1 = a if a < b else b
    hi1 = b if a < b else a
    lo2 = c if c < d else d
    hi2 = d if c < d else c
    return 0.5 * ((lo1 if lo1 > lo2 else lo2) + (hi1 if hi1 < hi2 else hi2))


@njit(cache=True)
def point_kernel(
    flags: int,
    t: np.ndarray,
    x: np.ndarray,
    s_in: np.ndarray,
    code_in: np.ndarray,
    fpar: np.ndarray,
    fb: np.ndarray,
    fa: np.ndarray,
    zi0: np.ndarray,
    zi: np.ndarray,
    last: np.ndarray,
    prev_s: np.ndarray,
    started: np.ndarray,
    qpar: np.ndarray,
    qst: np.ndarray,
    cpar: np.ndarray,
    pairs: np.ndarray,
    pst: np.ndarray,
    pair_st: np.ndarray,
    code_out: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """One block of one levitation point through the steps selected by ``flags``.

    ``x`` (P, N) raw readings (steps 1, 2); ``s_in`` (P, N) filtered readings and ``code_in``
    (P, N) fault codes when the crossing step runs without step 1 / step 2; ``t`` (N,)
    sample times (step 3). Parameters / state in place: ``fpar`` = (valid low, valid high,
    fs), ``fb, fa, zi0`` / ``zi, last, prev_s, started`` (filter); ``qpar`` / ``qst``
    (faults, see ``ProbeFaultMonitor``); ``cpar, pairs`` / ``pst, pair_st`` (crossings).
    ``code_out`` (P, N) receives the codes with :data:`WRITE_CODES`. Returns crossing rows
    and step rows (empty without :data:`CROSSINGS`).
    """
    do_filter = (flags & FILTER) != 0
    do_faults = (flags & FAULTS) != 0
    do_cross = (flags & CROSSINGS) != 0
    write_codes = (flags & WRITE_CODES) != 0
    if do_filter or do_faults:
        n_p, n = x.shape
    else:
        n_p, n = s_in.shape
    n_q = pairs.shape[0]
    ev = np.empty((16 + n_p, N_CROSS_FIELDS))
    sv = np.empty((16 + n_q, N_STEP_FIELDS))
    ne = 0
    ns = 0
    s = np.empty(n_p)
    code = np.zeros(n_p, dtype=np.int8)
    vals = np.empty(n_p)
    buf = np.empty(n_p)
    m_f = zi.shape[1]
    lo, hi, dead_n, stuck_n, hold_n, a_noise, noisy_mm, noisy_ratio, a_drift, drift_mm = (
        qpar[0],
        qpar[1],
        qpar[2],
        qpar[3],
        qpar[4],
        qpar[5],
        qpar[6],
        qpar[7],
        qpar[8],
        qpar[9],
    )
    on, off, min_n, max_dur, a_step, dt, a_off = (
        cpar[0],
        cpar[1],
        cpar[2],
        cpar[3],
        cpar[4],
        cpar[5],
        cpar[6],
    )
    if do_filter:
        filter_start(x, fpar, last)
    s_c = np.empty((n_p, _CHUNK))  # the chunk's filtered readings
    for k0 in range(0, n, _CHUNK):
        k1 = min(n, k0 + _CHUNK)
        if do_cross:
            # room for all the chunk's events (at most one per probe / pair and sample):
            # growing inside the sample loop makes numba count references at every sample
            ev = grow_rows(ev, ne + (k1 - k0) * n_p)
            sv = grow_rows(sv, ns + (k1 - k0) * n_q)
        # ---------------------------------------------------------------- 1. filter
        # probe by probe over the chunk, the filter state in locals: through the state
        # array every store forces a reload, and the loop over the order costs more than
        # the arithmetic (the whole kernel 28 → 26 ns per reading, bench/bench_shortstator.py
        # conditions). Not so the other steps: their recursions are short chains that run
        # in parallel only across probes (probe by probe, the fault step and the height
        # steps were measured slower)
        for j in range(n_p):
            if do_filter:
                h = last[j]
                if m_f == 2:  # the default order
                    b0, b1, b2, a1, a2 = fb[0], fb[1], fb[2], fa[1], fa[2]
                    z0 = zi[j, 0]
                    z1 = zi[j, 1]
                    for k in range(k0, k1):
                        v = x[j, k]
                        if np.isfinite(v) and v > fpar[0] and v < fpar[1]:
                            h = v  # invalid readings hold the last valid one
                        if k == 0 and not started[0]:
                            z0 = zi0[0] * h  # steady state: lfilter_zi · x0
                            z1 = zi0[1] * h
                        # direct form II transposed, lfilter's order of operations
                        y = b0 * h + z0
                        z0 = z1 + h * b1 - y * a1
                        z1 = h * b2 - y * a2
                        s_c[j, k - k0] = y
                    zi[j, 0] = z0
                    zi[j, 1] = z1
                else:
                    for k in range(k0, k1):
                        v = x[j, k]
                        if np.isfinite(v) and v > fpar[0] and v < fpar[1]:
                            h = v
                        if k == 0 and not started[0]:
                            for i in range(m_f):
                                zi[j, i] = zi0[i] * h
                        y = fb[0] * h + zi[j, 0]
                        for i in range(m_f - 1):
                            zi[j, i] = zi[j, i + 1] + h * fb[i + 1] - y * fa[i + 1]
                        zi[j, m_f - 1] = h * fb[m_f] - y * fa[m_f]
                        s_c[j, k - k0] = y
                last[j] = h
            elif do_cross:
                for k in range(k0, k1):
                    s_c[j, k - k0] = s_in[j, k]
        for k in range(k0, k1):
            if do_filter or do_cross:
                for j in range(n_p):
                    s[j] = s_c[j, k - k0]
            # ---------------------------------------------------------------- 2. faults
            if do_faults:
                # median of the probes' valid readings (common levitation gap)
                m = 0
                for j in range(n_p):
                    v = x[j, k]
                    if np.isfinite(v) and lo < v < hi:
                        vals[m] = v
                        m += 1
                if m == 4:
                    med = median4(vals[0], vals[1], vals[2], vals[3])
                else:
                    for i in range(m):  # insertion sort into buf
                        w = vals[i]
                        r = i
                        while r > 0 and buf[r - 1] > w:
                            buf[r] = buf[r - 1]
                            r -= 1
                        buf[r] = w
                    med = np.nan
                    if m > 0:
                        med = buf[m // 2] if m % 2 == 1 else 0.5 * (buf[m // 2 - 1] + buf[m // 2])
                for j in range(n_p):
                    v = x[j, k]
                    low = not (np.isfinite(v) and v > lo)
                    high = np.isfinite(v) and v >= hi
                    # qst[j]: 0 invalid run, 1 age since dropout, 2 equal run, 3 last raw,
                    # 4 age since dead, 10 age since stuck, 5 x[k-1], 6 x[k-2], 7 ew|d2|,
                    # 8 ew drift, 9 n seen
                    if low or high:
                        qst[j, 0] += 1
                    else:
                        qst[j, 0] = 0
                    if low:
                        qst[j, 1] = 0
                    else:
                        qst[j, 1] += 1
                    # equal readings in a row (branch-free: equal readings are common
                    # with ADC quantization, and a mispredicted branch costs more)
                    qst[j, 2] = (qst[j, 2] + 1.0) * (np.isfinite(v) and v == qst[j, 3])
                    qst[j, 3] = v
                    if qst[j, 0] > dead_n:
                        qst[j, 4] = 0
                    else:
                        qst[j, 4] += 1
                    if qst[j, 2] > stuck_n:
                        qst[j, 10] = 0
                    else:
                        qst[j, 10] += 1
                    if np.isfinite(v) and not low and not high:
                        if qst[j, 9] >= 2:
                            d2 = abs(v - 2.0 * qst[j, 5] + qst[j, 6])
                            qst[j, 7] += a_noise * (d2 - qst[j, 7])
                        qst[j, 6] = qst[j, 5]
                        qst[j, 5] = v
                        qst[j, 9] += 1
                        if np.isfinite(med):
                            dv = min(max(v - med, -5.0), 5.0)
                            qst[j, 8] += a_drift * (dv - qst[j, 8])
                    # noisy: above noisy_mm and above noisy_ratio × the median of the other
                    # probes' noise levels (probes < j already updated at this sample, probes
                    # > j not yet); the median is needed only above noisy_mm
                    lev = qst[j, 7]
                    noisy = False
                    if lev > noisy_mm:
                        q = 0
                        for i in range(n_p):
                            if i != j:
                                w = qst[i, 7]
                                r = q
                                while r > 0 and buf[r - 1] > w:
                                    buf[r] = buf[r - 1]
                                    r -= 1
                                buf[r] = w
                                q += 1
                        ref = 0.0
                        if q > 0:
                            ref = (
                                buf[q // 2] if q % 2 == 1 else 0.5 * (buf[q // 2 - 1] + buf[q // 2])
                            )
                        noisy = lev > noisy_ratio * ref
                    c = 0
                    if qst[j, 4] < hold_n:
                        c = 1
                    elif qst[j, 10] < hold_n:
                        c = 2
                    elif noisy:
                        c = 3
                    elif abs(qst[j, 8]) > drift_mm:
                        c = 4
                    elif qst[j, 1] < hold_n:
                        c = 5
                    code[j] = c
                    if write_codes:
                        code_out[j, k] = c
            elif do_cross:
                for j in range(n_p):
                    code[j] = code_in[j, k]
            if not do_cross:
                continue
            # ---------------------------------------------------------------- 3. crossings
            tk = t[k]
            m = 0
            mask = 0
            for j in range(n_p):
                if code[j] == 0:
                    vals[m] = s[j]
                    m += 1
                else:
                    mask |= 1 << j
            ref = np.nan
            if m == 2:
                # with two healthy probes the lower one is the gap (the other may be bumping)
                ref = min(vals[0], vals[1])
            elif m == 4 and np.isfinite(vals[0] + vals[1] + vals[2] + vals[3]):
                ref = median4(vals[0], vals[1], vals[2], vals[3])
            elif m >= 3:
                for i in range(m):
                    w = vals[i]
                    r = i
                    while r > 0 and buf[r - 1] > w:
                        buf[r] = buf[r - 1]
                        r -= 1
                    buf[r] = w
                ref = buf[m // 2] if m % 2 == 1 else 0.5 * (buf[m // 2 - 1] + buf[m // 2])
            for j in range(n_p):
                # pst[j]: 0 phase, 1 t0, 2 sum w, 3 sum w·(t−t0), 4 peak, 5 area, 6 n,
                #         7 max code, 8 baseline, 9 baseline ready, 10 probe offset
                c = code[j]
                sj = s[j]
                if c == 1 or c == 2:
                    pst[j, 0] = 0.0
                    continue
                if pst[j, 9] == 0.0:
                    pst[j, 8] = sj
                    pst[j, 9] = 1.0
                if np.isfinite(ref):
                    e = sj - ref - pst[j, 10]
                else:
                    e = sj - pst[j, 8]
                ph = pst[j, 0]
                if ph == 0.0:
                    pst[j, 8] += a_step * (sj - pst[j, 8])
                    if np.isfinite(ref):
                        # slow offset of this probe from the others (calibration, drift)
                        pst[j, 10] += a_off * (sj - ref - pst[j, 10])
                    if e > off:
                        pst[j, 0] = 1.0
                        pst[j, 1] = tk
                        pst[j, 2] = e - off
                        pst[j, 3] = 0.0
                        pst[j, 4] = e
                        pst[j, 5] = e * dt
                        pst[j, 6] = 1.0
                        pst[j, 7] = c
                elif ph == 1.0:
                    if e > off:
                        w = e - off
                        pst[j, 2] += w
                        pst[j, 3] += w * (tk - pst[j, 1])
                        pst[j, 4] = max(pst[j, 4], e)
                        pst[j, 5] += e * dt
                        pst[j, 6] += 1.0
                        pst[j, 7] = max(pst[j, 7], c)
                        if tk - pst[j, 1] > max_dur:
                            pst[j, 0] = 2.0
                    else:
                        if pst[j, 4] >= on and pst[j, 6] >= min_n:
                            # centroid of (excess − off) over the bump: the crossing time
                            ev[ne, 0] = j + 1
                            ev[ne, 1] = pst[j, 1] + pst[j, 3] / pst[j, 2]
                            ev[ne, 2] = pst[j, 4]
                            ev[ne, 3] = pst[j, 5]
                            ev[ne, 4] = pst[j, 6] * dt
                            ev[ne, 5] = pst[j, 7]
                            ev[ne, 6] = mask
                            ev[ne, 7] = tk
                            ne += 1
                        pst[j, 0] = 0.0
                else:
                    if e <= off:
                        pst[j, 0] = 0.0
            # height steps on every probe pair
            for qq in range(n_q):
                # unsigned: indexing needs no negative-index fix-up
                pa = np.uint64(pairs[qq, 0])
                pb = np.uint64(pairs[qq, 1])
                # pair_st[qq]: 0 phase, 1 ew diff, 2 pre, 3 post sum, 4 post n, 5 leader, 6 ew n
                if code[pa] != 0 or code[pb] != 0:
                    pair_st[qq, 0] = 3.0
                    pair_st[qq, 6] = 0.0
                    continue
                busy_a = pst[pa, 0] != 0.0
                busy_b = pst[pb, 0] != 0.0
                diff = s[pa] - s[pb]
                ph = pair_st[qq, 0]
                if ph == 0.0:
                    if not busy_a and not busy_b:
                        if pair_st[qq, 6] == 0.0:
                            pair_st[qq, 1] = diff
                        else:
                            pair_st[qq, 1] += a_step * (diff - pair_st[qq, 1])
                        pair_st[qq, 6] += 1.0
                    elif busy_a and busy_b:
                        pair_st[qq, 0] = 3.0
                    elif pair_st[qq, 6] >= 3.0:
                        pair_st[qq, 0] = 1.0
                        pair_st[qq, 2] = pair_st[qq, 1]
                        pair_st[qq, 5] = pa if busy_a else pb
                    else:
                        pair_st[qq, 0] = 3.0
                elif ph == 1.0:
                    lead_busy = busy_a if pair_st[qq, 5] == pa else busy_b
                    other_busy = busy_b if pair_st[qq, 5] == pa else busy_a
                    if other_busy:
                        pair_st[qq, 0] = 3.0
                    elif not lead_busy:
                        pair_st[qq, 0] = 2.0
                        pair_st[qq, 3] = diff
                        pair_st[qq, 4] = 1.0
                elif ph == 2.0:
                    lead_busy = busy_a if pair_st[qq, 5] == pa else busy_b
                    other_busy = busy_b if pair_st[qq, 5] == pa else busy_a
                    if other_busy:
                        if pair_st[qq, 4] >= 2.0:
                            sv[ns, 0] = tk
                            sv[ns, 1] = pa + 1
                            sv[ns, 2] = pb + 1
                            sv[ns, 3] = pair_st[qq, 3] / pair_st[qq, 4] - pair_st[qq, 2]
                            ns += 1
                        pair_st[qq, 0] = 3.0
                    elif lead_busy:
                        pair_st[qq, 0] = 3.0
                    else:
                        pair_st[qq, 3] += diff
                        pair_st[qq, 4] += 1.0
                else:
                    if not busy_a and not busy_b:
                        pair_st[qq, 0] = 0.0
                        pair_st[qq, 1] = diff
                        pair_st[qq, 6] = 1.0
    if do_filter and n > 0:
        for j in range(n_p):
            prev_s[j] = s_c[j, (n - 1) % _CHUNK]
        started[0] = True
    return ev[:ne], sv[:ns]


_NO_F2 = np.zeros((0, 0))
_NO_I2 = np.zeros((0, 0), dtype=np.int8)
_NO_F1 = np.zeros(0)
_NO_B1 = np.zeros(0, dtype=np.bool_)
_NO_PAIRS = np.zeros((0, 2), dtype=np.int64)


def _filter_args(filt: Any) -> tuple[np.ndarray, ...]:
    if filt is None:
        return (_NO_F1, _NO_F1, _NO_F1, _NO_F1, np.zeros((0, 1)), _NO_F1, _NO_F1, _NO_B1)
    st = filt._state
    return (
        filt._par,
        filt._kb,
        filt._ka,
        filt._zi0,
        st["zi"],
        st["last"],
        st["prev_s"],
        st["started"],
    )


def run_kernel(
    flags: int,
    filt: Any,
    faults: Any,
    crossings: Any,
    t: np.ndarray,
    x: np.ndarray,
    s_in: np.ndarray = _NO_F2,
    code_in: np.ndarray = _NO_I2,
    code_out: np.ndarray = _NO_I2,
) -> tuple[np.ndarray, np.ndarray]:
    """Call :func:`point_kernel` with the parameters and state arrays of the given stages
    (``None`` for a stage whose step is not selected)."""
    q = (
        (faults._par, faults._state["st"])
        if faults is not None
        else (np.zeros(10), np.zeros((0, 12)))
    )
    c = (
        (crossings._par, crossings._pairs, crossings._state["probes"], crossings._state["pairs"])
        if crossings is not None
        else (np.zeros(7), _NO_PAIRS, np.zeros((0, 11)), np.zeros((0, 7)))
    )
    return point_kernel(  # type: ignore[call-arg]
        flags, t, x, s_in, code_in, *_filter_args(filt), *q, *c, code_out
    )


def run_fused(
    filt: Any, faults: Any, crossings: Any, t: np.ndarray, x: np.ndarray
) -> dict[str, np.ndarray]:
    """Steps 1–3 of one block at once: the stages' states advance exactly as if each had
    processed it; returns the :class:`~maglev_spd.shortstator.joints.CrossingDetector`
    outputs. ``x``: (P, N) float64 raw readings, ``t``: (N,) float64."""
    from maglev_spd.shortstator.joints import events_to_outputs

    ev, sv = run_kernel(FUSED, filt, faults, crossings, t, x)
    return events_to_outputs(ev, sv)
