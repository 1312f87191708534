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

from maglev_spd.config import LongStatorSensorConfig, SwitchingConfig
from maglev_spd.errors import InputError
from maglev_spd.dsp.nlms import NlmsPredictor, _nlms_kernel
from maglev_spd.dsp.swt import CausalSWT, _swt_kernel
from maglev_spd.longstator.detectors import (
    FullDetector,
    GapDetector,
    PredictionDetector,
    SimplifiedDetector,
    make_detector,
)
from maglev_spd.longstator.preprocess import PhaseConverter, _convert_kernel
from maglev_spd.stage import Outputs, Stage

__all__ = ["ALGORITHMS", "EVENT_KINDS", "PaperSwitcher", "switcher_from_config"]

HEALTHY, DISTORTED, RECOVERING = 0, 1, 2
EVENT_KINDS = {
    1: "switch",
    2: "count-correction",
    3: "alarm-on",
    4: "alarm-off",
    5: "disagreement",
    6: "distortion",
    7: "readmitted",
    8: "readmit-unreferenced",
    9: "masked",
    10: "coast",
}


@njit(cache=True)
def _emit(ev: np.ndarray, n_ev: np.ndarray, index: int, kind: int, sensor: int, value: int) -> None:
    i = n_ev[0]
    if i < ev.shape[0]:
        ev[i, 0] = index
        ev[i, 1] = kind
        ev[i, 2] = sensor
        ev[i, 3] = value
        n_ev[0] = i + 1


@njit(cache=True)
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
                    _emit(ev, n_ev, n, 6, i + 1, 0)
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
                _emit(ev, n_ev, n, 1, other, active)
                active = other
            else:
                active = 0
        if active == 0:
            for i in range(2):
                if st[4 + i] == HEALTHY:
                    _emit(ev, n_ev, n, 1, i + 1, 0)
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
                                _emit(ev, n_ev, n, 2, i + 1, delta)
                            st[4 + i] = HEALTHY
                            _emit(ev, n_ev, n, 7, i + 1, 0)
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
                            _emit(ev, n_ev, n, 5, i + 1, delta)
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
                        _emit(ev, n_ev, n, 8, 0, 0)
                else:
                    st[13] = 0
            out_r[s] = st_out[0]
        alarm = active == 0 or guard_alarm
        if alarm and st[2] == 0:
            _emit(ev, n_ev, n, 3, active, 0)
        elif not alarm and st[2] == 1:
            _emit(ev, n_ev, n, 4, active, 0)
        st[2] = 1 if alarm else 0
        out_active[s] = active
        out_alarm[s] = alarm
        st[3] = n + 1


# detector codes of the fused kernel
_PREDICTION, _FULL, _SIMPLIFIED = 0, 1, 2
_DETECTOR_CODES = {PredictionDetector: _PREDICTION, FullDetector: _FULL, SimplifiedDetector: _SIMPLIFIED}
_INT64_MIN = np.iinfo(np.int64).min
_TWO_63 = 2.0**63


@njit(cache=True)
def _paper_block_kernel(
    phase1: np.ndarray,
    count1: np.ndarray,
    phase2: np.ndarray,
    count2: np.ndarray,
    detector: int,
    modulus: int,
    spike_tol: float,
    spike_window: float,
    h: np.ndarray,
    g: np.ndarray,
    delays: np.ndarray,
    support: np.ndarray,
    offsets: np.ndarray,
    product_threshold: float,
    mu: float,
    eps: float,
    threshold: float,
    spacing: int,
    recovery: int,
    tol: float,
    conv_int: np.ndarray,
    conv_float: np.ndarray,
    swt_count: np.ndarray,
    swt_hist: np.ndarray,
    nlms_w: np.ndarray,
    nlms_hist: np.ndarray,
    nlms_filled: np.ndarray,
    st: np.ndarray,
    st_out: np.ndarray,
    out_f: np.ndarray,
    out_count: np.ndarray,
    out_active: np.ndarray,
    out_b: np.ndarray,
    ev: np.ndarray,
) -> int:
    """One block of paper A's whole chain for both sensors in one compiled call.

    There is no second copy of any algorithm here: for each sensor ``i`` this runs the
    stages' own kernels on row ``i`` of the stacked state, in the order of the composed
    stages — :func:`_convert_kernel` (``p_ha = 60 n + p_h``, Eq. 1, and spike removal),
    then the detector's statistic: ``|e(k)|`` of :func:`_nlms_kernel` on ``p_ha``
    (prediction, Eqs. 2–6), ``|e(k)|`` of :func:`_nlms_kernel` on the thresholded
    reconstruction of :func:`_swt_kernel` (full, Eqs. 11, 14) or the product
    ``P^{J-1}`` of :func:`_swt_kernel` (simplified, Eqs. 12, 15); ``flag = statistic >
    threshold`` (NaN during warm-up compares False) — and finally :func:`_switch_kernel` on
    both sensors and ``count = floor(r / 60)``, ``phase = r - 60 count`` of its output.
    One Python-to-numba transition per block instead of six: in 20 ms blocks (40 samples)
    the per-call overhead, not the arithmetic, is what costs.

    ``swt_hist[i]`` stacks the SWT ring buffers in the order of ``CausalSWT.HISTORY_KEYS``.
    Outputs: ``out_f`` rows ``r``, ``phase``, ``statistic1``, ``statistic2``; ``out_b`` rows
    ``alarm``, ``flag1``, ``flag2``; events into ``ev[: 4 n + 8]`` (the capacity the
    composed path gave :func:`_switch_kernel`). Returns the number of events.

    Numba's cache does not see edits of the kernels called here (they live in other
    files): after changing one of them, clear ``NUMBA_CACHE_DIR`` (the fused-vs-composed
    test fails loudly on a stale cache).
    """
    n = phase1.shape[0]
    levels = delays.shape[0]
    m_swt = n if detector != _PREDICTION else 0
    m_nlms = n if detector != _SIMPLIFIED else 0
    pha = np.empty((2, n))
    cnt = np.empty(n, np.int64)
    spike = np.empty(n, np.bool_)
    out_d = np.empty((levels, m_swt))
    out_a = np.empty(m_swt)
    out_p = np.empty((max(levels - 1, 0), m_swt))
    out_r = np.empty(m_swt)
    pred = np.empty(m_nlms)
    err = np.empty(m_nlms)
    for i in range(2):
        x = pha[i]
        _convert_kernel(
            phase1 if i == 0 else phase2,
            count1 if i == 0 else count2,
            modulus,
            spike_tol,
            spike_window,
            conv_int[i],
            conv_float[i],
            x,
            cnt,
            spike,
        )
        stat = out_f[2 + i]
        if detector != _PREDICTION:
            hist = swt_hist[i]
            _swt_kernel(
                x,
                h,
                g,
                delays,
                support,
                offsets,
                product_threshold,
                swt_count[i],
                hist[0],
                hist[1],
                hist[2],
                hist[3],
                hist[4],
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
            _nlms_kernel(y, mu, eps, nlms_w[i], nlms_hist[i], nlms_filled[i], pred, err)
            for s in range(n):
                stat[s] = abs(err[s])
        flag = out_b[1 + i]
        for s in range(n):
            flag[s] = stat[s] > threshold
    n_ev = np.empty(1, np.int64)  # (np.zeros would cost half a second of first compile)
    n_ev[0] = 0
    _switch_kernel(
        pha[0],
        pha[1],
        out_b[1],
        out_b[2],
        spacing,
        modulus,
        recovery,
        tol,
        st,
        st_out,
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


# shared, read-only empty arrays: the event outputs of a block without events, and the SWT
# constants of the prediction detector (same types as CausalSWT's, so one compiled kernel)
_NO_EVENTS = np.zeros(0, np.int64)
_NO_EVENTS_I8 = np.zeros(0, np.int8)
_NO_SWT = (np.zeros(0), np.zeros(0), *(np.zeros(0, np.int64) for _ in range(3)))
for _a in (_NO_EVENTS, _NO_EVENTS_I8, *_NO_SWT):
    _a.setflags(write=False)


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

    The result is exactly that of two :class:`PhaseConverter` and two detectors (one per
    sensor) feeding :func:`_switch_kernel`, but a block runs as one compiled call
    (:func:`_paper_block_kernel`) on this stage's own state: the converter's, SWT's and
    NLMS predictor's state arrays stacked over the two sensors (``conv_*``, ``swt_*``,
    ``nlms_*``; unused ones are empty) and the switch's ``st``, ``st_out``. The component
    stages are built only to validate the parameters and to give the initial state.
    Per-sample outputs of one block are rows of two arrays (views).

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
        recovery_samples: int = 40,
        agreement_tolerance_deg: float = 10.0,
        spike_tolerance_deg: float = 12.0,
        spike_edge_window_deg: float = 12.0,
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
        swt_consts = self._swt.kernel_constants() if self._swt else _NO_SWT
        self._consts = (
            _DETECTOR_CODES[type(self._det)],
            self._conv.count_modulus,
            self._conv.spike_tolerance_deg,
            self._conv.spike_edge_window_deg,
            *swt_consts,
            self._swt.threshold if self._swt else 0.0,
            self._nlms.mu if self._nlms else 1.0,
            self._nlms.eps if self._nlms else 0.0,
            self._det.threshold,
            self.sensor_spacing_periods,
            self.recovery_samples,
            self.agreement_tolerance_deg,
        )
        self._ev = np.empty((4 * 64 + 8, 4), np.int64)  # event scratch, grown as needed
        self.latency_samples = self._det.latency_samples
        super().__init__()

    def _reset(self) -> None:
        for part in (self._conv, self._det):
            part.reset()

        def pair(a: np.ndarray) -> np.ndarray:  # one copy of a component's state per sensor
            return np.stack([a, a])

        conv = self._conv._state
        state = {
            "st": np.zeros(14, np.int64),
            "st_out": np.zeros(1),
            "conv_int": pair(conv["int"]),
            "conv_float": pair(conv["float"]),
        }
        if self._swt is not None:
            swt = self._swt._state
            state["swt_count"] = pair(swt["count"])
            state["swt_hist"] = pair(np.stack([swt[k] for k in CausalSWT.HISTORY_KEYS]))
        else:
            state["swt_count"] = np.zeros((2, 1), np.int64)
            state["swt_hist"] = np.zeros((2, len(CausalSWT.HISTORY_KEYS), 0, 0))
        if self._nlms is not None:
            nlms = self._nlms._state
            state.update({f"nlms_{k}": pair(v) for k, v in nlms.items()})
        else:
            state.update(
                nlms_w=np.zeros((2, 0)),
                nlms_hist=np.zeros((2, 0)),
                nlms_filled=np.zeros((2, 1), np.int64),
            )
        self._state = state

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(s1_phase, s1_count, s2_phase, s2_count)``."""
        if len(arrays) != 4:
            raise InputError("process takes s1_phase, s1_count, s2_phase, s2_count")
        # no copy when the block already is contiguous float64 / int64 (the usual case)
        p1 = np.ascontiguousarray(arrays[0], dtype=np.float64)
        c1 = np.ascontiguousarray(arrays[1], dtype=np.int64)
        p2 = np.ascontiguousarray(arrays[2], dtype=np.float64)
        c2 = np.ascontiguousarray(arrays[3], dtype=np.int64)
        shape = p1.shape
        if len(shape) != 1 or c1.shape != shape or p2.shape != shape or c2.shape != shape:
            raise InputError(
                "s1_phase, s1_count, s2_phase, s2_count must be 1-D arrays of one length, "
                f"got shapes {', '.join(str(np.shape(a)) for a in arrays)}"
            )
        n = shape[0]
        if self._ev.shape[0] < 4 * n + 8:
            self._ev = np.empty((4 * n + 8, 4), np.int64)
        out_f = np.empty((4, n))
        count = np.empty(n, np.int64)
        active = np.empty(n, np.int8)
        out_b = np.empty((3, n), np.bool_)
        st = self._state
        n_ev = _paper_block_kernel(
            p1,
            c1,
            p2,
            c2,
            *self._consts,
            st["conv_int"],
            st["conv_float"],
            st["swt_count"],
            st["swt_hist"],
            st["nlms_w"],
            st["nlms_hist"],
            st["nlms_filled"],
            st["st"],
            st["st_out"],
            out_f,
            count,
            active,
            out_b,
            self._ev,
        )
        if n_ev:
            ev = self._ev[:n_ev]
            events = (ev[:, 0].copy(), ev[:, 1].astype(np.int8), ev[:, 2].astype(np.int8))
            value = ev[:, 3].copy()
        else:
            events = (_NO_EVENTS, _NO_EVENTS_I8, _NO_EVENTS_I8)
            value = _NO_EVENTS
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
            "event_index": events[0],
            "event_kind": events[1],
            "event_sensor": events[2],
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
    ``voting`` is :class:`~maglev_spd.longstator.voting.VotingSwitcher`.
    """
    name = algorithm or switching.algorithm
    if name not in ALGORITHMS:
        raise InputError(f"algorithm={name!r} is unknown; choose one of {', '.join(ALGORITHMS)}")
    if name == "voting":
        from maglev_spd.longstator.voting import VotingSwitcher

        return VotingSwitcher(
            sensor_spacing_periods=sensors.sensor_spacing_periods,
            count_modulus=sensors.count_modulus,
            gate_deg=switching.voting_gate_deg,
            readmit_samples=switching.voting_readmit_samples,
            max_coast_samples=switching.voting_max_coast_samples,
            spike_tolerance_deg=switching.spike_tolerance_deg,
            spike_edge_window_deg=switching.spike_edge_window_deg,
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
