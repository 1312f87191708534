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
pass over the data. The rules of each step are written once, as per-sample functions of
one probe (or probe pair) on its state as a tuple of floats, taking no arrays: a numba
call with array arguments costs ~100 ns in reference counting, more than the work, while
these LLVM inlines (inlining them in numba's IR instead doubled the compile time, to
~55 s, for no measurable gain). The general kernel loads and stores that state in the
state arrays; the pipeline's call (all three steps, four probes, the default filter
order) runs :func:`_point_kernel4`, which keeps the whole state in locals and the four
probes side by side: 23–48 % less time per reading than the general kernel with the
state in arrays (30 points × 4 s at 60 km/h, thread CPU time, best of 15 interleaved
rounds, three runs on this shared host).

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
def median_sorted(vals: np.ndarray, buf: np.ndarray, m: int) -> float:  # pragma: no cover
    """Median of ``vals[:m]`` by an insertion sort into ``buf`` (NaN for ``m == 0``)."""
    for i in range(m):
        w = vals[i]
        r = i
        while r > 0 and buf[r - 1] > w:
            buf[r] = buf[r - 1]
            r -= 1
        buf[r] = w
    if m == 0:
        return np.nan
    return buf[m // 2] if m % 2 == 1 else 0.5 * (buf[m // 2 - 1] + buf[m // 2])


# Per-sample steps of one probe (step 1 at order 2, step 2, step 3) and of one probe pair
# (height step), on their state as tuples in the columns' order of the state arrays: the
# general kernel keeps the state in the arrays and the four-probe kernel in locals, with
# one copy of the rules.
_F19 = tuple[
    float, float, float, float, float, float, float, float, float, float,
    float, float, float, float, float, float, float, float, float,
]  # fmt: skip
_F12 = tuple[float, float, float, float, float, float, float, float, float, float, float, float]
_F7 = tuple[float, float, float, float, float, float, float]
_F10 = tuple[float, float, float, float, float, float, float, float, float, float]
_F9 = tuple[float, float, float, float, float, float, float, float, float]


@njit(cache=True, inline="always")
def _params(
    fpar: np.ndarray,
    fb: np.ndarray,
    fa: np.ndarray,
    zi0: np.ndarray,
    qpar: np.ndarray,
    cpar: np.ndarray,
) -> tuple[_F9, _F10, _F7]:  # pragma: no cover
    """The parameter arrays as tuples of floats (the per-sample helpers take no arrays:
    an array argument costs reference counting at every call, inlined or not); the
    filter's only at order 2 (zeros for the others, which loop over the arrays)."""
    fc = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if len(fb) == 3 and len(fpar) >= 2:
        fc = (fpar[0], fpar[1], fb[0], fb[1], fb[2], fa[1], fa[2], zi0[0], zi0[1])
    qp = (
        qpar[0], qpar[1], qpar[2], qpar[3], qpar[4], qpar[5], qpar[6], qpar[7], qpar[8], qpar[9]
    )  # fmt: skip
    cp = (cpar[0], cpar[1], cpar[2], cpar[3], cpar[4], cpar[5], cpar[6])
    return fc, qp, cp


@njit(cache=True, inline="always")
def _row19(a: np.ndarray, j: int) -> _F19:  # pragma: no cover
    return (
        a[j, 0], a[j, 1], a[j, 2], a[j, 3], a[j, 4], a[j, 5], a[j, 6], a[j, 7], a[j, 8],
        a[j, 9], a[j, 10], a[j, 11], a[j, 12], a[j, 13], a[j, 14], a[j, 15], a[j, 16],
        a[j, 17], a[j, 18],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _row12(a: np.ndarray, j: int) -> _F12:  # pragma: no cover
    return (
        a[j, 0], a[j, 1], a[j, 2], a[j, 3], a[j, 4], a[j, 5],
        a[j, 6], a[j, 7], a[j, 8], a[j, 9], a[j, 10], a[j, 11],
    )  # fmt: skip


@njit(cache=True, inline="always")
def _put12(a: np.ndarray, j: int, s: _F12) -> None:  # pragma: no cover
    a[j, 0], a[j, 1], a[j, 2], a[j, 3], a[j, 4], a[j, 5] = s[0], s[1], s[2], s[3], s[4], s[5]
    a[j, 6], a[j, 7], a[j, 8], a[j, 9], a[j, 10], a[j, 11] = s[6], s[7], s[8], s[9], s[10], s[11]


@njit(cache=True, inline="always")
def _put19(a: np.ndarray, j: int, s: _F19) -> None:  # pragma: no cover
    a[j, 0], a[j, 1], a[j, 2], a[j, 3], a[j, 4], a[j, 5] = s[0], s[1], s[2], s[3], s[4], s[5]
    a[j, 6], a[j, 7], a[j, 8], a[j, 9], a[j, 10], a[j, 11] = s[6], s[7], s[8], s[9], s[10], s[11]
    a[j, 12], a[j, 13], a[j, 14], a[j, 15] = s[12], s[13], s[14], s[15]
    a[j, 16], a[j, 17], a[j, 18] = s[16], s[17], s[18]


@njit(cache=True, inline="always")
def _row7(a: np.ndarray, j: int) -> _F7:  # pragma: no cover
    return (a[j, 0], a[j, 1], a[j, 2], a[j, 3], a[j, 4], a[j, 5], a[j, 6])


@njit(cache=True, inline="always")
def _put7(a: np.ndarray, j: int, s: _F7) -> None:  # pragma: no cover
    a[j, 0], a[j, 1], a[j, 2], a[j, 3], a[j, 4], a[j, 5], a[j, 6] = s


@njit(cache=True)
def _filter2(
    v: float,
    h: float,
    z0: float,
    z1: float,
    init: bool,
    fc: _F9,
) -> tuple[float, float, float, float]:  # pragma: no cover
    """Step 1 at order 2 for one reading: hold an invalid one, then direct form II
    transposed in lfilter's order of operations (``init``: start at the steady state of
    the held reading, ``lfilter_zi · x0``). Returns ``y, h, z0, z1``. ``fc``: valid low,
    valid high, b0, b1, b2, a1, a2 and the two steady-state factors (:func:`_filter_coefs`)."""
    lo, hi, b0, b1, b2, a1, a2, zi00, zi01 = fc
    if np.isfinite(v) and v > lo and v < hi:
        h = v  # invalid readings hold the last valid one
    if init:
        z0 = zi00 * h
        z1 = zi01 * h
    y = b0 * h + z0
    return y, h, z1 + h * b1 - y * a1, h * b2 - y * a2


@njit(cache=True)
def _fault_state(v: float, med: float, qp: _F10, s: _F12) -> _F12:  # pragma: no cover
    """Step 2's running state of one probe after the raw reading ``v``; ``med`` is the
    median of the probes' valid readings at that sample. ``s`` (``qst[j]``): 0 invalid
    run, 1 age since dropout, 2 equal run, 3 last raw, 4 age since dead, 5 x[k-1],
    6 x[k-2], 7 ew|d2| (noise level), 8 ew drift, 9 n seen, 10 age since stuck, 11 the
    probe's own offset from the others (its calibration: the drift one time constant
    after its first valid reading; NaN before), from which a drift is judged."""
    n_inv, age_drop, n_eq, raw, age_dead, x1, x2, lev, drift, n_seen, age_stuck, own = s
    lo, hi, dead_n, stuck_n, _, a_noise, _, _, a_drift, _ = qp
    v = float(v)  # the readings may be float32 (the stages' own calls)
    fin = np.isfinite(v)
    low = not (fin and v > lo)
    high = fin and v >= hi
    n_inv = n_inv + 1.0 if low or high else 0.0
    age_drop = 0.0 if low else age_drop + 1.0
    # equal readings in a row (branch-free: equal readings are common with ADC
    # quantization, and a mispredicted branch costs more)
    n_eq = (n_eq + 1.0) * (fin and v == raw)
    age_dead = 0.0 if n_inv > dead_n else age_dead + 1.0
    age_stuck = 0.0 if n_eq > stuck_n else age_stuck + 1.0
    if fin and not low and not high:
        if n_seen >= 2:
            d2 = abs(v - 2.0 * x1 + x2)
            lev += a_noise * (d2 - lev)
        x2 = x1
        x1 = v
        n_seen += 1.0
        if np.isfinite(med):
            dv = min(max(v - med, -5.0), 5.0)
            drift += a_drift * (dv - drift)
        if not np.isfinite(own) and n_seen * a_drift >= 1.0:
            own = drift
    return n_inv, age_drop, n_eq, v, age_dead, x1, x2, lev, drift, n_seen, age_stuck, own


@njit(cache=True)
def _fault_code(s: _F12, qp: _F10, noisy: bool) -> int:  # pragma: no cover
    """The fault code of a probe in state ``s`` (module :mod:`~maglev_spd.shortstator.
    faults` table); ``noisy``: its noise level is above the threshold and the others'."""
    hold_n = qp[4]
    if s[4] < hold_n:
        return 1
    if s[10] < hold_n:
        return 2
    if noisy:
        return 3
    if np.isfinite(s[11]) and abs(s[8] - s[11]) > qp[9]:
        return 4
    if s[1] < hold_n:
        return 5
    return 0


@njit(cache=True)
def _crossing_state(
    c: int, uj: float, ref: float, tk: float, cp: _F7, s: _F19
) -> tuple[_F19, bool]:  # pragma: no cover
    """Step 3 for one probe: its bump state after the filtered reading ``uj`` (less the
    probe's panel level ``s[17]``; fault code ``c``, ``ref`` the healthy probes' median of
    the same, or NaN) at ``tk``; whether a crossing ends here (its fields are then in the
    returned state). ``s`` (``pst[j]``): 0 phase, 1 t0, 2 sum w, 3 sum w·(t−t0), 4 peak,
    5 area, 6 n, 7 max code, 8 baseline, 9 baseline ready, 10 probe offset, 11 rise (time
    from the bump's start to its first sample at ``on_mm``; −1 none), 12 last time at
    ``on_mm``, 13–16 sums 2, 3, 5, 6 of the bump's symmetric part (``s[16] = 0``: none),
    17 the panel level under the probe, 18 samples its offset was tracked; ``cp`` the
    parameters (``CrossingDetector._par``).

    A height step between panels (``joints`` module docstring): a bump that has fallen
    from ``on_mm`` but stays above ``off_mm`` twice its rise time (plus three samples, for
    the lag's tail) after it was last at ``on_mm`` ends on a new level: the crossing is
    the centroid of its symmetric part (up to its rise time plus two samples after the
    last ``on_mm`` sample), and the level is the probe's new panel level (once its offset
    has been tracked for ``offset_tau_s``: before, a level cannot be told from it); the
    median of the readings less their levels stays the common gap while the others cross. A
    step down is not taken up (a transient after a bump cannot be told from it here): up
    to twice ``off_mm`` it moves no bump with four probes; a larger one starts the
    trailing probes' bumps early, which the speed stage may read as a probe out of line."""
    ph, t0, sw, swt, peak, area, nn, cmax, base, ready, offs = s[:11]
    rise, t_on, sw_s, swt_s, area_s, nn_s, level, tracked = s[11:]
    on, off, min_n, max_dur, a_step, dt, a_off = cp
    emit = False
    if c == 1 or c == 2:
        ph = 0.0
    else:
        if ready == 0.0:
            base = uj
            ready = 1.0
            if np.isfinite(ref) and abs(uj - ref) > off:
                # a probe calibrated more than off_mm from the others would start in a
                # "bump" that never ends (its offset is tracked only between bumps): its
                # offset starts at its first reading's
                offs = uj - ref
        e = uj - ref - offs if np.isfinite(ref) else uj - base
        if ph == 0.0:
            base += a_step * (uj - base)
            if np.isfinite(ref):
                # slow offset of this probe from the others (calibration, drift)
                offs += a_off * (uj - ref - offs)
                tracked += 1.0
            if e > off:
                ph, t0, sw, swt, peak, area, nn, cmax = 1.0, tk, e - off, 0.0, e, e * dt, 1.0, c
                rise, t_on, nn_s = -1.0, tk, 0.0
                if e >= on:
                    rise = 0.0
        elif ph == 1.0:
            if e > off:
                if e < on and rise >= 0.0 and nn_s == 0.0 and tk - t_on > rise + 2.0 * dt:
                    # past the bump's symmetric part: its sums so far
                    sw_s, swt_s, area_s, nn_s = sw, swt, area, nn
                w = e - off
                sw += w
                swt += w * (tk - t0)
                peak = max(peak, e)
                area += e * dt
                nn += 1.0
                cmax = max(cmax, c)
                if e >= on:
                    if rise < 0.0:
                        rise = tk - t0
                    t_on = tk
                    nn_s = 0.0
                settled = tracked * a_off >= 1.0  # its offset from the others is known
                if nn_s > 0.0 and c == 0 and settled and tk - t_on > 2.0 * rise + 3.0 * dt:
                    # a new level, not the bump's tail: a step up to the next panel
                    emit = peak >= on and nn_s >= min_n
                    sw, swt, area, nn = sw_s, swt_s, area_s, nn_s
                    level += e
                    ph = 0.0
                elif tk - t0 > max_dur:
                    ph = 2.0
            else:
                emit = peak >= on and nn >= min_n
                ph = 0.0
        elif e <= off:
            ph = 0.0
    return (
        ph, t0, sw, swt, peak, area, nn, float(cmax), base, ready, offs,
        rise, t_on, sw_s, swt_s, area_s, nn_s, level, tracked,
    ), emit  # fmt: skip


@njit(cache=True)
def _pair_state(
    faulty: bool,
    busy_a: bool,
    busy_b: bool,
    diff: float,
    pa: float,
    pb: float,
    a_step: float,
    s: _F7,
) -> tuple[_F7, bool]:  # pragma: no cover
    """The height-step state of the probe pair ``pa, pb`` after one sample: ``faulty``,
    either probe has a fault code; ``busy_*``, it is in a bump; ``diff`` the difference of
    their filtered readings. Whether a step is measured here (``s[3] / s[4] − s[2]``).
    ``s`` (``pair_st[q]``): 0 phase, 1 ew diff, 2 pre, 3 post sum, 4 post n, 5 leader,
    6 ew n."""
    ph, ewd, pre, post_sum, post_n, leader, ew_n = s
    emit = False
    if faulty:
        ph = 3.0
        ew_n = 0.0
    elif ph == 0.0:
        if not busy_a and not busy_b:
            ewd = diff if ew_n == 0.0 else ewd + a_step * (diff - ewd)
            ew_n += 1.0
        elif busy_a and busy_b:
            ph = 3.0
        elif ew_n >= 3.0:
            ph = 1.0
            pre = ewd
            leader = pa if busy_a else pb
        else:
            ph = 3.0
    elif ph == 1.0 or ph == 2.0:
        lead_busy = busy_a if leader == pa else busy_b
        other_busy = busy_b if leader == pa else busy_a
        if ph == 1.0:
            if other_busy:
                ph = 3.0
            elif not lead_busy:
                ph = 2.0
                post_sum = diff
                post_n = 1.0
        elif other_busy:
            emit = post_n >= 2.0
            ph = 3.0
        elif lead_busy:
            ph = 3.0
        else:
            post_sum += diff
            post_n += 1.0
    elif not busy_a and not busy_b:
        ph = 0.0
        ewd = diff
        ew_n = 1.0
    return (ph, ewd, pre, post_sum, post_n, leader, ew_n), emit


@njit(cache=True, inline="always")
def _healthy_ref(
    s: np.ndarray, code: np.ndarray, vals: np.ndarray, buf: np.ndarray, n_p: int
) -> tuple[float, int]:  # pragma: no cover
    """Step 3's reference at one sample, from the filtered readings ``s`` of the probes
    without a fault code: with two, the lower (the other may be bumping); with three or
    more, the median; else NaN. And the bit mask of the probes with a fault code."""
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
        ref = min(vals[0], vals[1])
    elif m == 4 and np.isfinite(vals[0] + vals[1] + vals[2] + vals[3]):
        ref = median4(vals[0], vals[1], vals[2], vals[3])
    elif m >= 3:
        ref = median_sorted(vals, buf, m)
    return ref, mask


@njit(cache=True, inline="always")
def _overlap_ref(
    s: np.ndarray,
    code: np.ndarray,
    pst: np.ndarray,
    near: np.ndarray,
    vals: np.ndarray,
    buf: np.ndarray,
    n_p: int,
    ref: float,
) -> float:  # pragma: no cover
    """Step 3's reference where probes are close enough to be over one joint at once.

    ``near[j]`` is the bit mask of the probes within a bump's reach of probe ``j`` (itself
    included; :class:`~maglev_spd.shortstator.joints.CrossingDetector`). While a healthy
    probe is in a bump (``pst[j, 0] != 0`` after the last sample) its near probes may be
    rising into, or falling out of, the same joint's bump below ``off_mm``, or be in it:
    the median of all healthy probes then takes up a raised reading and lifts the
    reference, which cuts the overlapping parts of the bumps and moves their centroids
    apart. When the probes so excluded are two or
    more, the common gap is the median of the other healthy probes' offset-corrected
    readings ``s_i − o_i`` (``o_i`` = ``pst[i, 10]``, each probe's tracked offset from the
    common gap, so any subset estimates the same level); NaN if none is left. Otherwise
    (one probe in a bump and no probe near it: the median of all then holds quiet probes
    only) ``ref``, :func:`_healthy_ref`'s, is returned unchanged."""
    busy = 0
    for j in range(n_p):
        if code[j] == 0 and pst[j, 0] != 0.0:
            busy |= near[j]
    n_busy = 0
    for j in range(n_p):
        n_busy += (busy >> j) & 1
    if n_busy < 2:
        return ref
    m = 0
    for j in range(n_p):
        if code[j] == 0 and not (busy >> j) & 1:
            vals[m] = s[j] - pst[j, 10]
            m += 1
    return median_sorted(vals, buf, m)


@njit(cache=True, inline="always")
def _emit_crossing(
    ev: np.ndarray, ne: int, j: int, s: _F19, mask: int, tk: float, dt: float
) -> None:  # pragma: no cover
    """Row ``ne`` of the crossing events: probe ``j`` (0-based), its bump ``s`` just ended
    at ``tk``; the crossing time is the centroid of (excess − off) over the bump."""
    ev[ne, 0] = j + 1
    ev[ne, 1] = s[1] + s[3] / s[2]
    ev[ne, 2] = s[4]
    ev[ne, 3] = s[5]
    ev[ne, 4] = s[6] * dt
    ev[ne, 5] = s[7]
    ev[ne, 6] = mask
    ev[ne, 7] = tk


@njit(cache=True, inline="always")
def _emit_step(
    sv: np.ndarray, ns: int, pa: int, pb: int, s: _F7, tk: float
) -> None:  # pragma: no cover
    """Row ``ns`` of the height steps: pair ``pa, pb`` (0-based), state ``s`` at ``tk``."""
    sv[ns, 0] = tk
    sv[ns, 1] = pa + 1
    sv[ns, 2] = pb + 1
    sv[ns, 3] = s[3] / s[4] - s[2]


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
    near: np.ndarray,
    pst: np.ndarray,
    pair_st: np.ndarray,
    code_out: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """One block of one levitation point through the steps selected by ``flags``.

    ``x`` (P, N) raw readings (steps 1, 2); ``s_in`` (P, N) filtered readings and ``code_in``
    (P, N) fault codes when the crossing step runs without step 1 / step 2; ``t`` (N,)
    sample times (step 3). Parameters / state in place: ``fpar`` = (valid low, valid high,
    fs), ``fb, fa, zi0`` / ``zi, last, prev_s, started`` (filter); ``qpar`` / ``qst``
    (faults, see ``ProbeFaultMonitor``); ``cpar, pairs, near`` / ``pst, pair_st``
    (crossings).
    ``code_out`` (P, N) receives the codes with :data:`WRITE_CODES`. Returns crossing rows
    and step rows (empty without :data:`CROSSINGS`). All three steps of a four-probe
    point at the default order (the pipeline's call) run in :func:`_point_kernel4`.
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
    m_f = zi.shape[1]
    if do_filter:
        filter_start(x, fpar, last)
    if (flags & ~WRITE_CODES) == FUSED and n_p == 4 and m_f == 2 and _all_pairs4(pairs):
        return _point_kernel4(
            t,
            x,
            fpar,
            fb,
            fa,
            zi0,
            zi,
            last,
            prev_s,
            started,
            qpar,
            qst,
            cpar,
            near,
            pst,
            pair_st,
            code_out,
            write_codes,
        )
    ev = np.empty((16 + n_p, N_CROSS_FIELDS))
    sv = np.empty((16 + n_q, N_STEP_FIELDS))
    ne = 0
    ns = 0
    s = np.empty(n_p)
    u = np.empty(n_p)
    code = np.zeros(n_p, dtype=np.int8)
    vals = np.empty(n_p)
    buf = np.empty(n_p)
    fc, qp, cp = _params(fpar, fb, fa, zi0, qpar, cpar)
    lo, hi, noisy_mm, noisy_ratio = qp[0], qp[1], qp[6], qp[7]
    a_step, dt = cp[4], cp[5]
    s_c = np.empty((n_p, _CHUNK))  # the chunk's filtered readings
    for k0 in range(0, n, _CHUNK):
        k1 = min(n, k0 + _CHUNK)
        if do_cross:
            # room for all the chunk's events (at most one per probe / pair and sample):
            # growing inside the sample loop makes numba count references at every sample
            ev = grow_rows(ev, ne + (k1 - k0) * n_p)
            sv = grow_rows(sv, ns + (k1 - k0) * n_q)
        # ---------------------------------------------------------------- 1. filter
        # probe by probe over the chunk, the filter state in locals (through the state
        # array every store forces a reload)
        for j in range(n_p):
            if do_filter:
                h = last[j]
                if m_f == 2:  # the default order
                    z0 = zi[j, 0]
                    z1 = zi[j, 1]
                    for k in range(k0, k1):
                        init = k == 0 and not started[0]
                        y, h, z0, z1 = _filter2(x[j, k], h, z0, z1, init, fc)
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
                    med = median_sorted(vals, buf, m)
                for j in range(n_p):
                    fst = _fault_state(x[j, k], med, qp, _row12(qst, j))
                    _put12(qst, j, fst)
                    # noisy: above noisy_mm and above noisy_ratio × the quietest other
                    # probe's noise level (probes < j already updated at this sample,
                    # probes > j not yet): the probes share one gap and one electronics,
                    # so a healthy one is as quiet as the quietest, and a majority of noisy
                    # probes is noisy too (against their median it would not be)
                    noisy = False
                    if fst[7] > noisy_mm:
                        ref = np.inf if n_p > 1 else 0.0
                        for i in range(n_p):
                            if i != j:
                                ref = min(ref, qst[i, 7])
                        noisy = fst[7] > noisy_ratio * ref
                    c = _fault_code(fst, qp, noisy)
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
            for j in range(n_p):
                u[j] = s[j] - pst[j, 17]  # less the panel level under the probe
            ref, mask = _healthy_ref(u, code, vals, buf, n_p)
            ref = _overlap_ref(u, code, pst, near, vals, buf, n_p, ref)
            for j in range(n_p):
                st, emit = _crossing_state(code[j], u[j], ref, tk, cp, _row19(pst, j))
                _put19(pst, j, st)
                if emit:
                    _emit_crossing(ev, ne, j, st, mask, tk, dt)
                    ne += 1
            # height steps on every probe pair
            for qq in range(n_q):
                pa, pb = pairs[qq, 0], pairs[qq, 1]
                ps, emit = _pair_state(
                    code[pa] != 0 or code[pb] != 0,
                    pst[pa, 0] != 0.0,
                    pst[pb, 0] != 0.0,
                    s[pa] - s[pb],
                    float(pa),
                    float(pb),
                    a_step,
                    _row7(pair_st, qq),
                )
                _put7(pair_st, qq, ps)
                if emit:
                    _emit_step(sv, ns, pa, pb, ps, tk)
                    ns += 1
    if do_filter and n > 0:
        for j in range(n_p):
            prev_s[j] = s_c[j, (n - 1) % _CHUNK]
        started[0] = True
    return ev[:ne], sv[:ns]


@njit(cache=True)
def _all_pairs4(pairs: np.ndarray) -> bool:  # pragma: no cover
    """Whether ``pairs`` are the six pairs of four probes in ``itertools.combinations``
    order (:class:`~maglev_spd.shortstator.joints.CrossingDetector`'s)."""
    if pairs.shape[0] != 6:
        return False
    q = 0
    for a in range(4):
        for b in range(a + 1, 4):
            if pairs[q, 0] != a or pairs[q, 1] != b:
                return False
            q += 1
    return True


@njit(cache=True)
def _point_kernel4(
    t: np.ndarray,
    x: np.ndarray,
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
    near: np.ndarray,
    pst: np.ndarray,
    pair_st: np.ndarray,
    code_out: np.ndarray,
    write_codes: bool,
) -> tuple[np.ndarray, np.ndarray]:  # pragma: no cover
    """:func:`point_kernel`'s three steps for four probes at filter order 2, the same
    rules on the same state, written out probe by probe and pair by pair with the whole
    state in locals: through the state arrays every store forces the other fields to be
    reloaded (numba cannot tell the arrays apart), and one probe at a time leaves the
    recursions' latency unhidden; four probes side by side, the core overlaps them.
    Bit-identical to the general kernel (``test_fused_kernel_equals_separate_stages``)."""
    n = x.shape[1]
    pst_loc = np.zeros((4, 19))  # phases and offsets for _overlap_ref
    ev = np.empty((16 + 4, N_CROSS_FIELDS))
    sv = np.empty((16 + 6, N_STEP_FIELDS))
    ne = 0
    ns = 0
    s = np.empty(4)
    code = np.zeros(4, dtype=np.int8)
    vals = np.empty(4)
    buf = np.empty(4)
    fc, qp, cp = _params(fpar, fb, fa, zi0, qpar, cpar)
    lo, hi, noisy_mm, noisy_ratio = qp[0], qp[1], qp[6], qp[7]
    a_step, dt = cp[4], cp[5]
    h0, h1, h2, h3 = last[0], last[1], last[2], last[3]
    z00, z01, z10, z11 = zi[0, 0], zi[0, 1], zi[1, 0], zi[1, 1]
    z20, z21, z30, z31 = zi[2, 0], zi[2, 1], zi[3, 0], zi[3, 1]
    f0, f1, f2, f3 = _row12(qst, 0), _row12(qst, 1), _row12(qst, 2), _row12(qst, 3)
    p0, p1, p2, p3 = _row19(pst, 0), _row19(pst, 1), _row19(pst, 2), _row19(pst, 3)
    q01, q02, q03 = _row7(pair_st, 0), _row7(pair_st, 1), _row7(pair_st, 2)
    q12, q13, q23 = _row7(pair_st, 3), _row7(pair_st, 4), _row7(pair_st, 5)
    y0 = y1 = y2 = y3 = np.nan
    fresh = not started[0]
    for k0 in range(0, n, _CHUNK):
        k1 = min(n, k0 + _CHUNK)
        ev = grow_rows(ev, ne + (k1 - k0) * 4)
        sv = grow_rows(sv, ns + (k1 - k0) * 6)
        for k in range(k0, k1):
            v0, v1, v2, v3 = x[0, k], x[1, k], x[2, k], x[3, k]
            # 1. filter
            init = fresh and k == 0
            y0, h0, z00, z01 = _filter2(v0, h0, z00, z01, init, fc)
            y1, h1, z10, z11 = _filter2(v1, h1, z10, z11, init, fc)
            y2, h2, z20, z21 = _filter2(v2, h2, z20, z21, init, fc)
            y3, h3, z30, z31 = _filter2(v3, h3, z30, z31, init, fc)
            # 2. faults: the median of the valid readings, then the probes in turn (the
            # noisy test sees the probes before at this sample, the ones after at the last)
            ok0 = np.isfinite(v0) and lo < v0 < hi
            ok1 = np.isfinite(v1) and lo < v1 < hi
            ok2 = np.isfinite(v2) and lo < v2 < hi
            ok3 = np.isfinite(v3) and lo < v3 < hi
            if ok0 and ok1 and ok2 and ok3:
                med = median4(v0, v1, v2, v3)
            else:
                m = 0
                for v, ok in ((v0, ok0), (v1, ok1), (v2, ok2), (v3, ok3)):
                    if ok:
                        vals[m] = v
                        m += 1
                med = median_sorted(vals, buf, m)
            f0 = _fault_state(v0, med, qp, f0)
            n0 = f0[7] > noisy_mm and f0[7] > noisy_ratio * min(f1[7], f2[7], f3[7])
            c0 = _fault_code(f0, qp, n0)
            f1 = _fault_state(v1, med, qp, f1)
            n1 = f1[7] > noisy_mm and f1[7] > noisy_ratio * min(f0[7], f2[7], f3[7])
            c1 = _fault_code(f1, qp, n1)
            f2 = _fault_state(v2, med, qp, f2)
            n2 = f2[7] > noisy_mm and f2[7] > noisy_ratio * min(f0[7], f1[7], f3[7])
            c2 = _fault_code(f2, qp, n2)
            f3 = _fault_state(v3, med, qp, f3)
            n3 = f3[7] > noisy_mm and f3[7] > noisy_ratio * min(f0[7], f1[7], f2[7])
            c3 = _fault_code(f3, qp, n3)
            if write_codes:
                code_out[0, k], code_out[1, k], code_out[2, k], code_out[3, k] = c0, c1, c2, c3
            # 3. crossings, on the readings less the panel levels under the probes
            tk = t[k]
            u0, u1, u2, u3 = y0 - p0[17], y1 - p1[17], y2 - p2[17], y3 - p3[17]
            if c0 == 0 and c1 == 0 and c2 == 0 and c3 == 0 and np.isfinite(u0 + u1 + u2 + u3):
                ref = median4(u0, u1, u2, u3)
                mask = 0
            else:
                s[0], s[1], s[2], s[3] = u0, u1, u2, u3
                code[0], code[1], code[2], code[3] = c0, c1, c2, c3
                ref, mask = _healthy_ref(s, code, vals, buf, 4)
            if p0[0] != 0.0 or p1[0] != 0.0 or p2[0] != 0.0 or p3[0] != 0.0:
                # a bump: the reference of close probes (_overlap_ref), through arrays
                s[0], s[1], s[2], s[3] = u0, u1, u2, u3
                code[0], code[1], code[2], code[3] = c0, c1, c2, c3
                for j, pj in enumerate((p0, p1, p2, p3)):
                    pst_loc[j, 0] = pj[0]
                    pst_loc[j, 10] = pj[10]
                ref = _overlap_ref(s, code, pst_loc, near, vals, buf, 4, ref)
            p0, e0 = _crossing_state(c0, u0, ref, tk, cp, p0)
            if e0:
                _emit_crossing(ev, ne, 0, p0, mask, tk, dt)
                ne += 1
            p1, e1 = _crossing_state(c1, u1, ref, tk, cp, p1)
            if e1:
                _emit_crossing(ev, ne, 1, p1, mask, tk, dt)
                ne += 1
            p2, e2 = _crossing_state(c2, u2, ref, tk, cp, p2)
            if e2:
                _emit_crossing(ev, ne, 2, p2, mask, tk, dt)
                ne += 1
            p3, e3 = _crossing_state(c3, u3, ref, tk, cp, p3)
            if e3:
                _emit_crossing(ev, ne, 3, p3, mask, tk, dt)
                ne += 1
            # height steps, pairs in CrossingDetector's order
            b0, b1, b2, b3 = p0[0] != 0.0, p1[0] != 0.0, p2[0] != 0.0, p3[0] != 0.0
            bad0, bad1, bad2, bad3 = c0 != 0, c1 != 0, c2 != 0, c3 != 0
            q01, e = _pair_state(bad0 or bad1, b0, b1, y0 - y1, 0.0, 1.0, a_step, q01)
            if e:
                _emit_step(sv, ns, 0, 1, q01, tk)
                ns += 1
            q02, e = _pair_state(bad0 or bad2, b0, b2, y0 - y2, 0.0, 2.0, a_step, q02)
            if e:
                _emit_step(sv, ns, 0, 2, q02, tk)
                ns += 1
            q03, e = _pair_state(bad0 or bad3, b0, b3, y0 - y3, 0.0, 3.0, a_step, q03)
            if e:
                _emit_step(sv, ns, 0, 3, q03, tk)
                ns += 1
            q12, e = _pair_state(bad1 or bad2, b1, b2, y1 - y2, 1.0, 2.0, a_step, q12)
            if e:
                _emit_step(sv, ns, 1, 2, q12, tk)
                ns += 1
            q13, e = _pair_state(bad1 or bad3, b1, b3, y1 - y3, 1.0, 3.0, a_step, q13)
            if e:
                _emit_step(sv, ns, 1, 3, q13, tk)
                ns += 1
            q23, e = _pair_state(bad2 or bad3, b2, b3, y2 - y3, 2.0, 3.0, a_step, q23)
            if e:
                _emit_step(sv, ns, 2, 3, q23, tk)
                ns += 1
    last[0], last[1], last[2], last[3] = h0, h1, h2, h3
    zi[0, 0], zi[0, 1], zi[1, 0], zi[1, 1] = z00, z01, z10, z11
    zi[2, 0], zi[2, 1], zi[3, 0], zi[3, 1] = z20, z21, z30, z31
    for j, f in enumerate((f0, f1, f2, f3)):
        _put12(qst, j, f)
    for j, p in enumerate((p0, p1, p2, p3)):
        _put19(pst, j, p)
    for j, q in enumerate((q01, q02, q03, q12, q13, q23)):
        _put7(pair_st, j, q)
    if n > 0:
        prev_s[0], prev_s[1], prev_s[2], prev_s[3] = y0, y1, y2, y3
        started[0] = True
    return ev[:ne], sv[:ns]


_NO_F2 = np.zeros((0, 0))
_NO_I2 = np.zeros((0, 0), dtype=np.int8)
_NO_F1 = np.zeros(0)
_NO_B1 = np.zeros(0, dtype=np.bool_)
_NO_PAIRS = np.zeros((0, 2), dtype=np.int64)
_NO_NEAR = np.zeros(0, dtype=np.int64)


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
        (
            crossings._par,
            crossings._pairs,
            crossings._near,
            crossings._state["probes"],
            crossings._state["pairs"],
        )
        if crossings is not None
        else (np.zeros(7), _NO_PAIRS, _NO_NEAR, np.zeros((0, 19)), np.zeros((0, 7)))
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
