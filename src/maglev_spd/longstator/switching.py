"""Dual-sensor switching with count correction — paper A §6 (Fig. 11), for any detector.

Each sensor's converted phase ``p_ha`` is *referred to sensor 1*: ``r_1 = p_ha,1 + 60 c_1``
and ``r_2 = p_ha,2 + 60 (c_2 + S)`` with ``S`` the calibrated spacing (3 tooth-slot periods)
and ``c_i`` the count corrections found so far. The output is the active sensor's ``r``.

State machine (per sensor: ``healthy`` → ``distorted`` → ``recovering`` → ``healthy``):

1. A detector flag puts a sensor in ``distorted``. If it was the active sensor, the output
   switches to the other sensor when that one is healthy; otherwise there is no trusted
   sensor: ``active = 0``, ``alarm`` is raised and the last trusted output is held.
2. A distorted sensor whose detector stayed quiet for ``recovery_samples`` is
   ``recovering``: it is compared with the active sensor; once its phase agrees (residual
   after rounding the difference to whole periods below ``agreement_tolerance_deg``) for
   ``recovery_samples`` in a row, its count is corrected by that whole number of periods
   (the count lost at the gap) and it is ``healthy`` again — ready for the next switch.
3. Guard (ours, not in the paper): while both are healthy they must agree; a disagreement
   lasting ``recovery_samples`` sends the inactive sensor back to ``recovering`` (so a
   missed detection on the inactive sensor is corrected before it is ever used) and raises
   ``alarm`` while it lasts. With no active sensor, two recovering sensors that agree with
   each other are re-admitted together (event ``readmit-unreferenced``), the alarm staying
   up until then.

Both directions of travel work unchanged (in reverse, sensor 2 meets a gap first).

References
----------
Paper A (He et al., Sensors 2012), §6, Fig. 11.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from maglev_spd.config import LongStatorSensorConfig, SwitchingConfig, switching_default
from maglev_spd.dsp._kernels import nlms_kernel, swt_kernel
from maglev_spd.dsp.nlms import NlmsPredictor
from maglev_spd.dsp.swt import CausalSWT
from maglev_spd.errors import InputError
from maglev_spd.longstator._kernels import convert_kernel, emit
from maglev_spd.longstator.detectors import (
    FullDetector,
    GapDetector,
    PredictionDetector,
    SimplifiedDetector,
    make_detector,
)
from maglev_spd.longstator.events import EVENT_CODES, EVENT_KINDS, EventKind
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.stage import Outputs, Stage

__all__ = ["ALGORITHMS", "EVENT_CODES", "EVENT_KINDS", "PaperSwitcher", "switcher_from_config"]

HEALTHY, DISTORTED, RECOVERING = 0, 1, 2


@njit(cache=True, error_model="numpy", inline="always")
def _switch_kernel(
    u1: np.ndarray,
    u2: np.ndarray,
    f1: np.ndarray,
    f2: np.ndarray,
    spacing: int,
    modulus: int,
    recovery: int,
    tol: float,
    st: np.ndarray,
    st_out: np.ndarray,
    out_r: np.ndarray,
    out_active: np.ndarray,
    out_alarm: np.ndarray,
    ev: np.ndarray,
    n_ev: np.ndarray,
) -> None:
    """``st`` (int64): [0] started, [1] active, [2] alarm, [3] sample index,
    [4:6] status, [6:8] corrections, [8:10] quiet runs, [10:12] agreement runs,
    [12] disagreement run, [13] joint-agreement run. ``st_out[0]``: last trusted output."""
    for s in range(u1.shape[0]):
        n = st[3]
        if st[0] == 0:
            # wrap calibration: choose c_2 so that r_1 - r_2 lies within half a counter turn
            d = u1[s] - u2[s] - 60.0 * spacing
            st[7] = int(np.round(d / (60.0 * modulus))) * modulus
            st[0] = 1
            st[1] = 1
        # referred phases r_1, r_2 (scalars: an array here would be a heap allocation per sample)
        r0 = u1[s] + 60.0 * st[6]
        r1 = u2[s] + 60.0 * (st[7] + spacing)
        flags = (f1[s], f2[s])
        for i in range(2):
            if flags[i]:
                if st[4 + i] != DISTORTED:
                    emit(ev, n_ev, n, EventKind.DISTORTION, i + 1, 0)
                st[4 + i] = DISTORTED
                st[8 + i] = 0
                st[10 + i] = 0
            else:
                st[8 + i] += 1
                if st[4 + i] == DISTORTED and st[8 + i] >= recovery:
                    st[4 + i] = RECOVERING
                    st[10 + i] = 0
        active = st[1]
        if active != 0 and st[4 + active - 1] != HEALTHY:
            other = 3 - active
            if st[4 + other - 1] == HEALTHY:
                emit(ev, n_ev, n, EventKind.SWITCH, other, active)
                active = other
            else:
                active = 0
        if active == 0:
            for i in range(2):
                if st[4 + i] == HEALTHY:
                    emit(ev, n_ev, n, EventKind.SWITCH, i + 1, 0)
                    active = i + 1
                    break
        st[1] = active
        guard_alarm = False
        if active != 0:
            ra = r0 if active == 1 else r1
            for i in range(2):
                if i + 1 == active:
                    continue
                diff = ra - (r0 if i == 0 else r1)
                delta = int(np.round(diff / 60.0))
                resid = abs(diff - 60.0 * delta)
                if st[4 + i] == RECOVERING:
                    if resid < tol:
                        st[10 + i] += 1
                        if st[10 + i] >= recovery:
                            if delta != 0:
                                st[6 + i] += delta
                                emit(ev, n_ev, n, EventKind.COUNT_CORRECTION, i + 1, delta)
                            st[4 + i] = HEALTHY
                            emit(ev, n_ev, n, EventKind.READMITTED, i + 1, 0)
                    else:
                        st[10 + i] = 0
                elif st[4 + i] == HEALTHY:
                    if abs(diff) >= tol:
                        st[12] += 1
                        guard_alarm = True
                        if st[12] >= recovery:
                            st[4 + i] = RECOVERING
                            st[10 + i] = 0
                            st[12] = 0
                            emit(ev, n_ev, n, EventKind.DISAGREEMENT, i + 1, delta)
                    else:
                        st[12] = 0
            out_r[s] = ra
            st_out[0] = ra
        else:
            # no trusted sensor: hold the last trusted value; re-admit two recovering
            # sensors together once they agree with each other
            if st[4] == RECOVERING and st[5] == RECOVERING:
                if abs(r0 - r1) < tol:
                    st[13] += 1
                    if st[13] >= recovery:
                        st[4] = HEALTHY
                        st[5] = HEALTHY
                        st[13] = 0
                        emit(ev, n_ev, n, EventKind.READMIT_UNREFERENCED, 0, 0)
                else:
                    st[13] = 0
            out_r[s] = st_out[0]
        alarm = active == 0 or guard_alarm
        if alarm and st[2] == 0:
            emit(ev, n_ev, n, EventKind.ALARM_ON, active, 0)
        elif not alarm and st[2] == 1:
            emit(ev, n_ev, n, EventKind.ALARM_OFF, active, 0)
        st[2] = 1 if alarm else 0
        out_active[s] = active
        out_alarm[s] = alarm
        st[3] = n + 1


# detector codes of the fused kernel
_PREDICTION, _FULL, _SIMPLIFIED = 0, 1, 2
_DETECTOR_CODES = {
    PredictionDetector: _PREDICTION,
    FullDetector: _FULL,
    SimplifiedDetector: _SIMPLIFIED,
}
_INT64_MIN = np.iinfo(np.int64).min
_TWO_63 = 2.0**63
_N_ST = 14  # int64 state of _switch_kernel
# converter [started, last raw count, unwrapped count, outlier run], SWT count, NLMS filled
_N_SENSOR_INT = 6


@njit(cache=True, error_model="numpy", inline="always")  # see _paper_block_kernel
def _sensor_state(
    sf: np.ndarray, si: np.ndarray, i: int, order: int, j1: int, size: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Views of sensor ``i``'s stage states in the packed state of :class:`PaperSwitcher`.

    ``sf`` (float64) is ``[st_out (1) | sensor 0 | sensor 1]``, each sensor
    ``[converter float (2) | NLMS w (m) | NLMS history (m) | SWT buffers (5, J + 1, size)]``;
    ``si`` (int64) is ``[switch st (14) | sensor 0 | sensor 1]``, each sensor
    ``[converter int (4) | SWT count (1) | NLMS filled (1)]`` — the arrays that
    :class:`PhaseConverter`, :class:`CausalSWT` (``HISTORY_KEYS`` order) and
    :class:`NlmsPredictor` keep in their ``_state``. ``m = 0`` without NLMS and
    ``size = 0`` without SWT. Returns ``(conv_int, conv_float, swt_count, swt_buffers,
    nlms_w, nlms_hist, nlms_filled)``. The one definition of the layout: Python calls
    ``_sensor_state.py_func`` to fill the initial state.
    """
    nf = 2 + 2 * order + 5 * j1 * size
    f = sf[1 + i * nf : 1 + (i + 1) * nf]
    k = si[_N_ST + _N_SENSOR_INT * i : _N_ST + _N_SENSOR_INT * (i + 1)]
    buffers = f[2 + 2 * order :].reshape((5, j1, size))
    return k[0:4], f[0:2], k[4:5], buffers, f[2 : 2 + order], f[2 + order : 2 + 2 * order], k[5:6]


# layout of the constants of _paper_block_kernel: named scalars first, then the SWT's
# constant arrays (CausalSWT.kernel_constants; empty without SWT)
_IC_NAMES = ("detector", "modulus", "swt_size", "order", "spacing", "recovery", "levels", "taps")
_FC_NAMES = ("spike_tol", "spike_window", "product_threshold", "mu", "eps", "threshold", "tol")
_N_IC, _N_FC = len(_IC_NAMES), len(_FC_NAMES)


@njit(cache=True, error_model="numpy")
def _paper_block_kernel(
    phase1: np.ndarray,
    count1: np.ndarray,
    phase2: np.ndarray,
    count2: np.ndarray,
    iconst: np.ndarray,
    fconst: np.ndarray,
    sf: np.ndarray,
    si: np.ndarray,
    out_f: np.ndarray,
    out_count: np.ndarray,
    out_active: np.ndarray,
    out_b: np.ndarray,
    ev: np.ndarray,
) -> int:
    """One block of paper A's whole chain for both sensors in one compiled call.

    There is no second copy of any algorithm here: for each sensor this runs the stages'
    own kernels on that sensor's views of the packed state (:func:`_sensor_state`), in the
    order of the composed stages — :func:`convert_kernel` (``p_ha = 60 n + p_h``, Eq. 1,
    and spike removal), then the detector's statistic: ``|e(k)|`` of :func:`nlms_kernel`
    on ``p_ha`` (prediction, Eqs. 2–6), ``|e(k)|`` of :func:`nlms_kernel` on the
    thresholded reconstruction of :func:`swt_kernel` (full, Eqs. 11, 14) or the product
    ``P^{J-1}`` of :func:`swt_kernel` computing only the products, without the
    reconstruction, masks and coefficient outputs it never reads (simplified, Eqs. 12,
    15); ``flag = statistic > threshold`` (NaN during warm-up compares False) — and
    finally :func:`_switch_kernel` on both sensors and ``count = floor(r / 60)``,
    ``phase = r - 60 count`` of its output.

    In 20 ms blocks (40 samples) the per-call overhead, not the arithmetic, is what costs:
    so one Python-to-numba transition per block instead of six, and few arguments (an
    array costs about 0.1 µs to pass, a scalar almost as much), hence the constants packed
    in two read-only arrays: ``iconst`` = the ``_IC_NAMES`` then ``D_j``, the supports and
    ``k' - k`` of the SWT; ``fconst`` = the ``_FC_NAMES`` then the filters ``h``, ``g``.
    The stage kernels, :func:`emit` and :func:`_sensor_state` are inlined here (numba
    ``inline="always"``; the fresh compile takes no longer): a compiled call that takes
    arrays, or returns views, costs an atomic reference-count increment and decrement per
    array. They and this kernel use numpy's error model, under which a division by zero
    is not checked (and has no exception path that keeps those counts alive): every
    divisor here is a constant or the counter modulus, which :class:`PhaseConverter`
    checks to be at least 4. :func:`nlms_kernel` keeps Python's model (``eps`` may be 0).

    Outputs: rows ``r``, ``phase``, ``statistic1``, ``statistic2`` of ``out_f``; rows
    ``alarm``, ``flag1``, ``flag2`` of ``out_b``; events into ``ev[: 4 n + 8]`` (the
    capacity the composed stages gave :func:`_switch_kernel`; ``ev`` has at least one more
    row, for their number). Returns the number of events.

    Numba's cache does not see edits of the kernels called here (they live in other
    files): after changing one of them, clear ``NUMBA_CACHE_DIR`` (the fused-vs-composed
    test fails loudly on a stale cache).
    """
    detector, modulus, swt_size, order = iconst[0], iconst[1], iconst[2], iconst[3]
    spacing, recovery, levels, taps = iconst[4], iconst[5], iconst[6], iconst[7]
    spike_tol, spike_window, product_threshold = fconst[0], fconst[1], fconst[2]
    mu, eps, threshold, tol = fconst[3], fconst[4], fconst[5], fconst[6]
    delays = iconst[_N_IC : _N_IC + levels]
    support = iconst[_N_IC + levels : _N_IC + 2 * levels]
    offsets = iconst[_N_IC + 2 * levels :]
    h = fconst[_N_FC : _N_FC + taps]
    g = fconst[_N_FC + taps :]
    n = phase1.shape[0]
    j1 = levels + 1
    # scratch, one allocation: rows p_ha (2 sensors), a^J, reconstruction, prediction,
    # error, d^1..d^J, P^1..P^{J-1}. The converter's unwrapped count and spike flags are
    # not used here: they go to out_count and out_b[0] (alarm), which are written last
    work = np.empty((6 + levels + max(levels - 1, 0), n))
    out_a = work[2]
    out_r = work[3]
    pred = work[4]
    err = work[5]
    out_d = work[6 : 6 + levels]
    out_p = work[6 + levels :]
    for i in range(2):
        conv_int, conv_float, swt_count, buffers, nlms_w, nlms_hist, nlms_filled = _sensor_state(
            sf, si, i, order, j1, swt_size
        )
        x = work[i]
        convert_kernel(
            phase1 if i == 0 else phase2,
            count1 if i == 0 else count2,
            modulus,
            spike_tol,
            spike_window,
            conv_int,
            conv_float,
            x,
            out_count,
            out_b[0],
            out_b[0],
            False,
            False,
            x,  # (velocity output: unused by the hold rule)
        )
        stat = out_f[2 + i]
        if detector != _PREDICTION:
            swt_kernel(
                x,
                h,
                g,
                delays,
                support,
                offsets,
                product_threshold,
                detector == _FULL,  # the simplified detector needs the products only
                swt_count,
                buffers[0],
                buffers[1],
                buffers[2],
                buffers[3],
                buffers[4],
                out_d,
                out_a,
                out_p,
                out_r,
            )
        if detector == _SIMPLIFIED:
            prod = out_p[levels - 2]
            for s in range(n):  # a loop: slice assignment would add seconds of compile time
                stat[s] = prod[s]
        else:
            y = out_r if detector == _FULL else x
            nlms_kernel(y, mu, eps, nlms_w, nlms_hist, nlms_filled, pred, err)
            for s in range(n):
                stat[s] = abs(err[s])
        flag = out_b[1 + i]
        for s in range(n):
            flag[s] = stat[s] > threshold
    n_ev = ev[4 * n + 8, :1]  # the row after the events' capacity holds their number
    n_ev[0] = 0
    _switch_kernel(
        work[0],
        work[1],
        out_b[1],
        out_b[2],
        spacing,
        modulus,
        recovery,
        tol,
        si[:_N_ST],
        sf[:1],
        out_f[0],
        out_active,
        out_b[0],
        ev[: 4 * n + 8],
        n_ev,
    )
    r = out_f[0]
    phase = out_f[1]
    for s in range(n):
        c = np.floor(r[s] / 60.0)
        # numpy's float -> int64 cast gives INT64_MIN for NaN, inf and out-of-range values
        # (x86); say so explicitly instead of relying on LLVM's undefined conversion
        k = np.int64(c) if -_TWO_63 <= c < _TWO_63 else _INT64_MIN
        out_count[s] = k
        phase[s] = r[s] - 60.0 * k
    return n_ev[0]


def _readonly(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


_F8, _I8, _I1, _B1 = (np.dtype(t) for t in (np.float64, np.int64, np.int8, np.bool_))
_contiguous, _empty = np.ascontiguousarray, np.empty  # module globals: one lookup, not two
_KEEP_SCRATCH_SAMPLES = 4096  # the event scratch of larger blocks is not kept (32 B/sample)
# shared, read-only empty event outputs of a block without events
_NO_EVENTS = _readonly(np.zeros(0, np.int64))
_NO_EVENTS_I8 = _readonly(np.zeros(0, np.int8))


class PaperSwitcher(Stage):
    """Switch between two redundant positioning sensors (paper A §6) with any detector.

    Parameters
    ----------
    detector
        ``"prediction"``, ``"full"`` or ``"simplified"`` (paper A §3, §4, §5).
    detector_params
        Keyword arguments of the detector (thresholds, wavelet, ...); see
        :mod:`maglev_spd.longstator.detectors`.
    sensor_spacing_periods
        Calibrated offset S between the sensors [tooth-slot periods] (3 = 258 mm).
    count_modulus
        Firmware counter modulus [counts].
    recovery_samples
        Quiet samples before a distorted sensor is compared again, and agreeing samples
        before it is re-admitted [samples].
    agreement_tolerance_deg
        Two referred phases agree when they differ by less than this [deg].
    spike_tolerance_deg, spike_edge_window_deg
        Edge-spike removal (paper A §2), see :class:`PhaseConverter`.

    Notes
    -----
    ``process(s1_phase, s1_count, s2_phase, s2_count)`` returns per sample
    ``phase_unwrapped_deg`` (referred to sensor 1, in its firmware count frame), ``count``,
    ``phase_deg``, ``active`` (1, 2 or 0), ``alarm``, the detectors' ``statistic1/2`` and
    ``flag1/2``; and the events ``event_index``, ``event_kind`` (see ``EVENT_KINDS``),
    ``event_sensor``, ``event_value``. The switching delay is the detector's latency.

    The result is exactly that of a :class:`PhaseConverter` and a detector per sensor
    feeding :func:`_switch_kernel`, but a block is one compiled call
    (:func:`_paper_block_kernel`) on this stage's own state: ``float`` and ``int``, the
    converters', SWTs', NLMS predictors' and the switch's state arrays packed as
    :func:`_sensor_state` describes. The component stages are built once, to validate
    the parameters and to give the constants and the initial state. The per-sample
    outputs of a block are rows of two arrays (views).

    Examples
    --------
    >>> import numpy as np
    >>> k = np.arange(400)
    >>> true = 2.0 * k + 6000.0                        # converted phase of sensor 1 [deg]
    >>> p1, n1 = np.mod(true, 60.0), (true // 60).astype(int)
    >>> p2, n2 = p1.copy(), n1 - 3                     # sensor 2, 3 periods behind, healthy
    >>> n1[200:] -= 1                                  # sensor 1 loses a count at a gap
    >>> out = PaperSwitcher("simplified").process(p1, n1, p2, n2)
    >>> np.flatnonzero(out["phase_unwrapped_deg"] != true).tolist()  # 2-sample delay (Eq. 15)
    [200, 201]
    >>> [EVENT_KINDS[int(e)] for e in out["event_kind"]]
    ['alarm-on', 'distortion', 'switch', 'alarm-off', 'count-correction', 'readmitted']
    """

    def __init__(
        self,
        detector: str = "simplified",
        detector_params: dict[str, Any] | None = None,
        sensor_spacing_periods: int = 3,
        count_modulus: int = 65536,
        recovery_samples: int = switching_default("recovery_samples"),
        agreement_tolerance_deg: float = switching_default("agreement_tolerance_deg"),
        spike_tolerance_deg: float = switching_default("spike_tolerance_deg"),
        spike_edge_window_deg: float = switching_default("spike_edge_window_deg"),
    ) -> None:
        if recovery_samples < 1:
            raise InputError(f"recovery_samples={recovery_samples!r} must be >= 1")
        self.detector = detector
        self.detector_params = dict(detector_params or {})
        self.sensor_spacing_periods = int(sensor_spacing_periods)
        self.count_modulus = int(count_modulus)
        self.recovery_samples = int(recovery_samples)
        self.agreement_tolerance_deg = float(agreement_tolerance_deg)
        self.spike_tolerance_deg = float(spike_tolerance_deg)
        self.spike_edge_window_deg = float(spike_edge_window_deg)
        # the component stages: parameter validation, constants and initial state
        self._conv = PhaseConverter(count_modulus, spike_tolerance_deg, spike_edge_window_deg)
        self._det: GapDetector = make_detector(detector, **self.detector_params)
        self._swt: CausalSWT | None = getattr(self._det, "_swt", None)
        self._nlms: NlmsPredictor | None = getattr(self._det, "_predictor", None)
        order = self._nlms.order if self._nlms else 0
        if self._swt is not None:
            h, g, delays, support, offsets = self._swt.kernel_constants()
            levels, size = self._swt.levels, self._swt._size
        else:
            h = g = np.zeros(0)
            delays = support = offsets = np.zeros(0, np.int64)
            levels, size = 0, 0
        self._dims = (order, levels + 1, size)
        ints = {
            "detector": _DETECTOR_CODES[type(self._det)],
            "modulus": self._conv.count_modulus,
            "swt_size": size,
            "order": order,
            "spacing": self.sensor_spacing_periods,
            "recovery": self.recovery_samples,
            "levels": levels,
            "taps": len(h),
        }
        floats = {
            "spike_tol": self._conv.spike_tolerance_deg,
            "spike_window": self._conv.spike_edge_window_deg,
            "product_threshold": self._swt.threshold if self._swt else 0.0,
            "mu": self._nlms.mu if self._nlms else 1.0,
            "eps": self._nlms.eps if self._nlms else 0.0,
            "threshold": self._det.threshold,
            "tol": self.agreement_tolerance_deg,
        }
        # read-only, like CausalSWT's own constants: one compiled swt_kernel serves both
        self._iconst = _readonly(
            np.r_[np.array([ints[k] for k in _IC_NAMES], np.int64), delays, support, offsets]
        )
        self._fconst = _readonly(np.r_[np.array([floats[k] for k in _FC_NAMES]), h, g])
        self._ev = np.empty((4 * 64 + 9, 4), np.int64)  # event scratch of _switch_kernel
        self.latency_samples = self._det.latency_samples
        super().__init__()

    def _reset(self) -> None:
        order, j1, size = self._dims
        sf = np.zeros(1 + 2 * (2 + 2 * order + 5 * j1 * size))
        si = np.zeros(_N_ST + 2 * _N_SENSOR_INT, np.int64)
        for part in (self._conv, self._det):
            part.reset()
        for i in range(2):
            conv_i, conv_f, swt_count, buffers, w, hist, filled = _sensor_state.py_func(
                sf, si, i, order, j1, size
            )
            conv_i[:] = self._conv._state["int"]
            conv_f[:] = self._conv._state["float"]
            if self._swt is not None:
                swt = self._swt._state
                swt_count[:] = swt["count"]
                for b, key in enumerate(CausalSWT.HISTORY_KEYS):
                    buffers[b] = swt[key]
            if self._nlms is not None:
                nlms = self._nlms._state
                w[:], hist[:], filled[:] = nlms["w"], nlms["hist"], nlms["filled"]
        self._state = {"float": sf, "int": si}

    def restore(self, snapshot: dict[str, np.ndarray]) -> None:
        """Continue from a state taken with :meth:`snapshot` of a switcher configured alike
        (the kernel does not bounds-check the packed state, so its shape is checked here)."""
        want = {k: (v.shape, v.dtype) for k, v in self._state.items()}
        got = {k: (np.shape(v), np.asarray(v).dtype) for k, v in snapshot.items()}
        if got != want:
            raise InputError(f"snapshot does not fit this switcher: expected {want}, got {got}")
        super().restore(snapshot)

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(s1_phase, s1_count, s2_phase, s2_count)``."""
        if len(arrays) != 4:
            raise InputError("process takes s1_phase, s1_count, s2_phase, s2_count")
        # no copy when a block already is contiguous float64 / int64 (the usual case); dtype
        # objects, not np.float64: converting the type to a dtype costs more than the check.
        # In 20 ms blocks this method costs as much as the kernel: every line here is measured
        p1 = _contiguous(arrays[0], _F8)
        c1 = _contiguous(arrays[1], _I8)
        p2 = _contiguous(arrays[2], _F8)
        c2 = _contiguous(arrays[3], _I8)
        if not (
            p1.flags.writeable and c1.flags.writeable and p2.flags.writeable and c2.flags.writeable
        ):
            # read-only blocks (Parquet columns) are another numba type: copy them rather
            # than compile and cache a second variant of the whole kernel
            p1, c1, p2, c2 = p1.copy(), c1.copy(), p2.copy(), c2.copy()
        n = len(p1)
        if not (
            p1.ndim == c1.ndim == p2.ndim == c2.ndim == 1
            and len(c1) == n
            and len(p2) == n
            and len(c2) == n
        ):
            raise InputError(
                "s1_phase, s1_count, s2_phase, s2_count must be 1-D arrays of one length, "
                f"got shapes {', '.join(str(np.shape(a)) for a in arrays)}"
            )
        ev = self._ev
        if len(ev) < 4 * n + 9:
            ev = _empty((4 * n + 9, 4), _I8)
            if n <= _KEEP_SCRATCH_SAMPLES:  # keep it for the next block; not a batch's
                self._ev = ev
        out_f = _empty((4, n), _F8)
        count = _empty(n, _I8)
        active = _empty(n, _I1)
        out_b = _empty((3, n), _B1)
        st = self._state
        n_ev = _paper_block_kernel(
            p1,
            c1,
            p2,
            c2,
            self._iconst,
            self._fconst,
            st["float"],
            st["int"],
            out_f,
            count,
            active,
            out_b,
            ev,
        )
        if n_ev:
            ev = ev[:n_ev]
            index, kind, sensor = (
                ev[:, 0].copy(),
                ev[:, 1].astype(np.int8),
                ev[:, 2].astype(np.int8),
            )
            value = ev[:, 3].copy()
        else:
            index, kind, sensor, value = _NO_EVENTS, _NO_EVENTS_I8, _NO_EVENTS_I8, _NO_EVENTS
        return {
            "phase_unwrapped_deg": out_f[0],
            "count": count,
            "phase_deg": out_f[1],
            "active": active,
            "alarm": out_b[0],
            "statistic1": out_f[2],
            "statistic2": out_f[3],
            "flag1": out_b[1],
            "flag2": out_b[2],
            "event_index": index,
            "event_kind": kind,
            "event_sensor": sensor,
            "event_value": value,
        }


ALGORITHMS = ("prediction", "full", "simplified", "voting")


def switcher_from_config(
    sensors: LongStatorSensorConfig,
    switching: SwitchingConfig,
    algorithm: str | None = None,
) -> Stage:
    """Build a switcher from validated configuration (``algorithm`` overrides the config's).

    ``prediction``, ``full`` and ``simplified`` are paper A's switcher with that detector;
    ``voting`` is :class:`~maglev_spd.longstator.voting.VotingSwitcher`, every key of
    ``switching.voting`` one of its parameters of the same name.
    """
    name = algorithm or switching.algorithm
    if name not in ALGORITHMS:
        raise InputError(f"algorithm={name!r} is unknown; choose one of {', '.join(ALGORITHMS)}")
    if name == "voting":
        from maglev_spd.longstator.voting import VotingSwitcher

        return VotingSwitcher(
            sensor_spacing_periods=sensors.sensor_spacing_periods,
            count_modulus=sensors.count_modulus,
            tooth_slot_period_mm=sensors.tooth_slot_period_mm,
            sample_period_s=sensors.sample_period_s,
            spike_tolerance_deg=switching.spike_tolerance_deg,
            spike_edge_window_deg=switching.spike_edge_window_deg,
            pair_offset_deg=sensors.pair_offset_deg,
            **dict(switching.voting),
        )
    if name == "simplified":
        params: dict[str, Any] = {
            "threshold": switching.product_threshold,
            "wavelet": switching.wavelet,
            "levels": switching.levels,
            "c": switching.product_offset_c,
        }
    elif name == "full":
        params = {
            "threshold": switching.prediction_threshold_deg,
            "wavelet": switching.wavelet,
            "levels": switching.levels,
            "c": switching.product_offset_c,
            "product_threshold": switching.product_threshold,
            "order": switching.nlms_order,
            "eps": switching.nlms_eps,
        }
    else:
        params = {
            "threshold": switching.prediction_threshold_deg,
            "order": switching.nlms_order,
            "eps": switching.nlms_eps,
        }
    return PaperSwitcher(
        detector=name,
        detector_params=params,
        sensor_spacing_periods=sensors.sensor_spacing_periods,
        count_modulus=sensors.count_modulus,
        recovery_samples=switching.recovery_samples,
        agreement_tolerance_deg=switching.agreement_tolerance_deg,
        spike_tolerance_deg=switching.spike_tolerance_deg,
        spike_edge_window_deg=switching.spike_edge_window_deg,
    )
