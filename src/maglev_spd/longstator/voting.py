"""Zero-delay masking of a distorted positioning sensor by voting (beyond paper A).

Three estimates of the phase referred to sensor 1 exist at every sample: sensor 1
(``r_1``), sensor 2 plus the calibrated offset (``r_2``), and a motion-model prediction
``r̂ = y(k-1) + v(k-1)`` from the output's own recent motion (an α-β tracker, β small). The
output is the *active* sensor's value while it is consistent, so its error is that of a
healthy sensor (no averaging delay, no filter lag):

- A healthy sensor is consistent when it agrees with the other healthy sensor within the
  tolerance ``tol`` or, when the two disagree, it is the one within ``gate_deg`` of the
  prediction. ``tol`` adapts to the measured disagreement noise of the two healthy sensors:
  ``tol = clip(k_sigma · σ_d, tol_min_deg, tol_max_deg)``.
- An inconsistent sensor is *masked* at once — on the first distorted sample, with no
  detection delay — and the output moves to the other sensor.
- A masked sensor is re-admitted only after its count is re-synchronised (the whole number
  of periods by which it differs from the output) and it has agreed within ``tol`` for
  ``readmit_samples`` in a row.
- When neither sensor is consistent the output coasts on the prediction (event ``coast``)
  and both are masked; a sensor that agrees with the prediction for ``confirm_samples``
  ends the coast. ``alarm`` is raised only when the coast lasts longer than
  ``max_coast_samples`` — so a one-sample EMI burst on both sensors gives no alarm, a real
  double failure does; after such a long coast the prediction is no longer trusted as a
  reference, and the two sensors are re-admitted together only once they agree with each
  other for ``readmit_samples`` (the alarm stays up until then).

Standstill, reversal and stopping in a gap's influence zone need no special case: the
prediction follows the output, and a sensor standing in a gap stays masked until it agrees.

Examples
--------
>>> import numpy as np
>>> k = np.arange(400)
>>> true = 2.0 * k + 6000.0
>>> p1, n1 = np.mod(true, 60.0), (true // 60).astype(int)
>>> p2, n2 = p1.copy(), n1 - 3
>>> n1[200:] -= 1                                   # sensor 1 loses a count
>>> out = VotingSwitcher().process(p1, n1, p2, n2)
>>> bool(np.all(out["phase_unwrapped_deg"] == true))   # masked from the first sample
True
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.errors import InputError
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.longstator.switching import _emit
from maglev_spd.stage import Outputs, Stage

__all__ = ["VotingSwitcher"]


@njit(cache=True)
def _vote_kernel(  # noqa: C901, PLR0912, PLR0913, PLR0915
    u1: np.ndarray,
    u2: np.ndarray,
    spacing: int,
    modulus: int,
    readmit: int,
    confirm: int,
    max_coast: int,
    gate: float,
    k_sigma: float,
    tol_min: float,
    tol_max: float,
    beta: float,
    sigma_alpha: float,
    st: np.ndarray,
    sf: np.ndarray,
    out_r: np.ndarray,
    out_active: np.ndarray,
    out_alarm: np.ndarray,
    out_dev1: np.ndarray,
    out_dev2: np.ndarray,
    out_masked: np.ndarray,
    ev: np.ndarray,
    n_ev: np.ndarray,
) -> None:
    """``st`` (int64): [0] started, [1] active, [2] alarm, [3] index, [4:6] masked,
    [6:8] corrections, [8:10] agreement runs, [10] coast run, [11] mutual agreement run.
    ``sf`` (float64): [0] last output, [1] velocity [deg/sample], [2] disagreement variance."""
    for s in range(u1.shape[0]):
        n = st[3]
        if st[0] == 0:
            d = u1[s] - u2[s] - 60.0 * spacing
            st[7] = int(np.round(d / (60.0 * modulus))) * modulus
            st[0] = 1
            st[1] = 1
            sf[0] = u1[s]
            sf[1] = 0.0
            sf[2] = (0.5 * tol_min / k_sigma) ** 2
        r1 = u1[s] + 60.0 * st[6]
        r2 = u2[s] + 60.0 * (st[7] + spacing)
        r = (r1, r2)
        pred = sf[0] + sf[1]
        tol = min(max(k_sigma * np.sqrt(sf[2]), tol_min), tol_max)
        ok1 = st[4] == 0
        ok2 = st[5] == 0
        active = st[1]
        chosen = 0
        if ok1 and ok2:
            if abs(r1 - r2) < tol:
                chosen = active if active != 0 else 1
                dd = r1 - r2
                sf[2] += sigma_alpha * (dd * dd - sf[2])
            else:
                e1 = abs(r1 - pred)
                e2 = abs(r2 - pred)
                if min(e1, e2) < gate:
                    chosen = 1 if e1 <= e2 else 2
        elif ok1 or ok2:
            i = 0 if ok1 else 1
            if abs(r[i] - pred) < gate:
                chosen = i + 1
        # mask every healthy sensor inconsistent with the chosen one, or with the
        # prediction when none is chosen
        for i in range(2):
            if st[4 + i] != 0:
                continue
            if chosen != 0:
                bad = i + 1 != chosen and abs(r[i] - r[chosen - 1]) >= tol
            else:
                bad = abs(r[i] - pred) >= gate
            if bad:
                st[4 + i] = 1
                st[8 + i] = 0
                _emit(ev, n_ev, n, 9, i + 1, 0)
        if chosen != 0:
            y = r[chosen - 1]
            if chosen != active:
                _emit(ev, n_ev, n, 1, chosen, active)
            active = chosen
            st[10] = 0
        else:
            y = pred
            if st[10] == 0:
                _emit(ev, n_ev, n, 10, 0, 0)
            st[10] += 1
            if st[10] > max_coast:
                active = 0
        # re-synchronise and re-admit masked sensors: against the output (readmit samples),
        # against the prediction during a short coast (confirm samples), or - after a long
        # coast, when the prediction is no longer a reference - both together once they
        # agree with each other (no count correction, the alarm stays up until then)
        if st[10] <= max_coast:
            need = readmit if chosen != 0 else confirm
            for i in range(2):
                if st[4 + i] == 1:
                    diff = y - r[i]
                    delta = int(np.round(diff / 60.0))
                    if abs(diff - 60.0 * delta) < tol:
                        st[8 + i] += 1
                        if st[8 + i] >= need:
                            if delta != 0:
                                st[6 + i] += delta
                                _emit(ev, n_ev, n, 2, i + 1, delta)
                            st[4 + i] = 0
                            _emit(ev, n_ev, n, 7, i + 1, 0)
                    else:
                        st[8 + i] = 0
        elif st[4] == 1 and st[5] == 1:
            if abs(r1 - r2) < tol:
                st[11] += 1
                if st[11] >= readmit:
                    st[4] = 0
                    st[5] = 0
                    st[11] = 0
                    st[10] = 0
                    active = 1
                    y = r1
                    sf[1] = 0.0
                    _emit(ev, n_ev, n, 8, 0, 0)
            else:
                st[11] = 0
        sf[1] += beta * (y - pred)
        sf[0] = y
        alarm = active == 0
        if alarm and st[2] == 0:
            _emit(ev, n_ev, n, 3, 0, 0)
        elif not alarm and st[2] == 1:
            _emit(ev, n_ev, n, 4, active, 0)
        st[2] = 1 if alarm else 0
        st[1] = active
        out_r[s] = y
        out_active[s] = active
        out_alarm[s] = alarm
        out_dev1[s] = abs(r1 - y)
        out_dev2[s] = abs(r2 - y)
        out_masked[s, 0] = st[4] == 1
        out_masked[s, 1] = st[5] == 1
        st[3] = n + 1


class VotingSwitcher(Stage):
    """Two sensors plus a motion prediction vote; a distorted sensor is masked at once.

    Parameters
    ----------
    sensor_spacing_periods
        Calibrated offset between the sensors [tooth-slot periods].
    count_modulus
        Firmware counter modulus [counts].
    gate_deg
        A sensor matches the prediction when within this [deg].
    k_sigma, tol_min_deg, tol_max_deg
        Agreement tolerance ``clip(k_sigma σ_d, tol_min, tol_max)`` from the running RMS
        disagreement σ_d of the two healthy sensors [-, deg, deg].
    readmit_samples
        Agreeing samples before a masked sensor is re-admitted [samples].
    confirm_samples
        During a short coast, samples a masked sensor must agree with the prediction to
        end the coast [samples].
    max_coast_samples
        Samples of coasting on the prediction before ``alarm`` [samples].
    tracker_beta
        Gain of the velocity update of the α-β tracker [-].
    spike_tolerance_deg, spike_edge_window_deg
        Edge-spike removal of the converter (paper A §2).

    Notes
    -----
    ``process(s1_phase, s1_count, s2_phase, s2_count)`` returns the same keys as
    :class:`~maglev_spd.longstator.switching.PaperSwitcher`; ``statistic1/2`` are the
    sensors' deviations from the output [deg] and ``flag1/2`` whether each is masked.
    Latency 0 samples.
    """

    latency_samples = 0

    def __init__(
        self,
        sensor_spacing_periods: int = 3,
        count_modulus: int = 65536,
        gate_deg: float = 6.0,
        k_sigma: float = 6.0,
        tol_min_deg: float = 1.5,
        tol_max_deg: float = 5.0,
        readmit_samples: int = 40,
        confirm_samples: int = 3,
        max_coast_samples: int = 10,
        tracker_beta: float = 0.05,
        spike_tolerance_deg: float = 12.0,
        spike_edge_window_deg: float = 12.0,
    ) -> None:
        if not 0 < tol_min_deg <= tol_max_deg:
            raise InputError(f"need 0 < tol_min_deg={tol_min_deg} <= tol_max_deg={tol_max_deg}")
        if gate_deg <= 0 or readmit_samples < 1 or max_coast_samples < 0:
            raise InputError("gate_deg > 0, readmit_samples >= 1, max_coast_samples >= 0")
        self.sensor_spacing_periods = int(sensor_spacing_periods)
        self.count_modulus = int(count_modulus)
        self.gate_deg = float(gate_deg)
        self.k_sigma = float(k_sigma)
        self.tol_min_deg = float(tol_min_deg)
        self.tol_max_deg = float(tol_max_deg)
        self.readmit_samples = int(readmit_samples)
        self.confirm_samples = int(confirm_samples)
        self.max_coast_samples = int(max_coast_samples)
        self.tracker_beta = float(tracker_beta)
        self.spike_tolerance_deg = float(spike_tolerance_deg)
        self.spike_edge_window_deg = float(spike_edge_window_deg)
        self._conv = [
            PhaseConverter(count_modulus, spike_tolerance_deg, spike_edge_window_deg)
            for _ in range(2)
        ]
        super().__init__()

    def _reset(self) -> None:
        for c in self._conv:
            c.reset()
        self._state = {"st": np.zeros(12, np.int64), "sf": np.zeros(3)}

    def snapshot(self) -> dict[str, np.ndarray]:
        snap = {k: v.copy() for k, v in self._state.items()}
        for i, c in enumerate(self._conv):
            snap.update({f"conv{i}.{k}": v for k, v in c.snapshot().items()})
        return snap

    def restore(self, snapshot: dict[str, np.ndarray]) -> None:
        self._state = {k: snapshot[k].copy() for k in ("st", "sf")}
        for i, c in enumerate(self._conv):
            pre = f"conv{i}."
            c.restore({k[len(pre) :]: v for k, v in snapshot.items() if k.startswith(pre)})

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(s1_phase, s1_count, s2_phase, s2_count)``."""
        if len(arrays) != 4:
            raise InputError("process takes s1_phase, s1_count, s2_phase, s2_count")
        if len({len(a) for a in arrays}) != 1:
            raise InputError("all four arrays must have one length")
        c1 = self._conv[0].process(arrays[0], arrays[1])
        c2 = self._conv[1].process(arrays[2], arrays[3])
        n = len(arrays[0])
        out_r = np.empty(n)
        active = np.empty(n, np.int8)
        alarm = np.empty(n, np.bool_)
        dev1 = np.empty(n)
        dev2 = np.empty(n)
        masked = np.empty((n, 2), np.bool_)
        ev = np.empty((4 * n + 8, 4), np.int64)
        n_ev = np.zeros(1, np.int64)
        _vote_kernel(
            c1["p_ha"],
            c2["p_ha"],
            self.sensor_spacing_periods,
            self.count_modulus,
            self.readmit_samples,
            self.confirm_samples,
            self.max_coast_samples,
            self.gate_deg,
            self.k_sigma,
            self.tol_min_deg,
            self.tol_max_deg,
            self.tracker_beta,
            0.01,
            self._state["st"],
            self._state["sf"],
            out_r,
            active,
            alarm,
            dev1,
            dev2,
            masked,
            ev,
            n_ev,
        )
        ev = ev[: n_ev[0]]
        count = np.floor(out_r / 60.0).astype(np.int64)
        return {
            "phase_unwrapped_deg": out_r,
            "count": count,
            "phase_deg": out_r - 60.0 * count,
            "active": active,
            "alarm": alarm,
            "statistic1": dev1,
            "statistic2": dev2,
            "flag1": masked[:, 0].copy(),
            "flag2": masked[:, 1].copy(),
            "event_index": ev[:, 0].copy(),
            "event_kind": ev[:, 1].astype(np.int8),
            "event_sensor": ev[:, 2].astype(np.int8),
            "event_value": ev[:, 3].copy(),
        }
