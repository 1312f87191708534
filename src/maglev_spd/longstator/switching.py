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
from maglev_spd.longstator.detectors import GapDetector, make_detector
from maglev_spd.longstator.preprocess import PhaseConverter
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
    11: "handover",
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
        r = np.empty(2)
        r[0] = u1[s] + 60.0 * st[6]
        r[1] = u2[s] + 60.0 * (st[7] + spacing)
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
            ra = r[active - 1]
            for i in range(2):
                if i + 1 == active:
                    continue
                diff = ra - r[i]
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
                if abs(r[0] - r[1]) < tol:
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
        self._conv = [
            PhaseConverter(count_modulus, spike_tolerance_deg, spike_edge_window_deg)
            for _ in range(2)
        ]
        self._det: list[GapDetector] = [
            make_detector(detector, **self.detector_params) for _ in range(2)
        ]
        self.latency_samples = self._det[0].latency_samples
        super().__init__()

    def _substages(self) -> dict[str, Stage]:
        return {
            "conv0": self._conv[0],
            "conv1": self._conv[1],
            "det0": self._det[0],
            "det1": self._det[1],
        }

    def _reset(self) -> None:
        self._state = {"st": np.zeros(14, np.int64), "st_out": np.zeros(1)}

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(s1_phase, s1_count, s2_phase, s2_count)``."""
        if len(arrays) != 4:
            raise InputError("process takes s1_phase, s1_count, s2_phase, s2_count")
        lengths = {len(a) for a in arrays}
        if len(lengths) != 1:
            raise InputError(f"all four arrays must have one length, got {sorted(lengths)}")
        c1 = self._conv[0].process(arrays[0], arrays[1])
        c2 = self._conv[1].process(arrays[2], arrays[3])
        d1 = self._det[0].process(c1["p_ha"])
        d2 = self._det[1].process(c2["p_ha"])
        n = len(arrays[0])
        out_r = np.empty(n)
        active = np.empty(n, np.int8)
        alarm = np.empty(n, np.bool_)
        ev = np.empty((4 * n + 8, 4), np.int64)
        n_ev = np.zeros(1, np.int64)
        _switch_kernel(
            c1["p_ha"],
            c2["p_ha"],
            d1["flag"],
            d2["flag"],
            self.sensor_spacing_periods,
            self.count_modulus,
            self.recovery_samples,
            self.agreement_tolerance_deg,
            self._state["st"],
            self._state["st_out"],
            out_r,
            active,
            alarm,
            ev,
            n_ev,
        )
        ev = ev[: n_ev[0]]
        count = np.floor(out_r / 60.0).astype(np.int64)
        phase = out_r - 60.0 * count
        return {
            "phase_unwrapped_deg": out_r,
            "count": count,
            "phase_deg": phase,
            "active": active,
            "alarm": alarm,
            "statistic1": d1["statistic"],
            "statistic2": d2["statistic"],
            "flag1": d1["flag"],
            "flag2": d2["flag"],
            "event_index": ev[:, 0].copy(),
            "event_kind": ev[:, 1].astype(np.int8),
            "event_sensor": ev[:, 2].astype(np.int8),
            "event_value": ev[:, 3].copy(),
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
