"""Online estimate of the fractional phase offset of a positioning-sensor pair.

Two sensors mounted ``S`` tooth-slot periods apart read phases that differ by ``60 S``
only nominally: the mounting tolerance (a few mm; 1° of phase is τ/60 = 1.43 mm) and each
sensor's own phase-zero calibration add a fraction of a period, up to ±15°, which drifts
slowly with the suspension gap and temperature. Voting compares the two sensors and hands
the output over between them, so it needs this offset ``δ``:

    r_2 = p_ha,2 + 60 (c_2 + S) + δ

The estimator works on the pair's disagreement modulo one period,
``d(k) = wrap(p_ha,1(k) - p_ha,2(k))`` in [-30°, 30°), so lost counts do not enter it:

1. **Acquisition.** Until ``δ`` is known (no ``initial_offset_deg``), the last
   ``window_samples`` values of ``d`` are watched; when their spread is below
   ``stable_spread_deg`` (two healthy sensors: their noise; a sensor entering a gap at
   speed moves its phase against the other one's), ``δ`` is their circular mean.
2. **Tracking.** ``δ ← δ + g · wrap(d(k - W) - δ)``, using the sample
   ``W = window_samples`` back only when every one of the last ``W`` disagreements is
   within the gate ``clip(4 σ, gate_min_deg, gate_max_deg)`` of ``δ`` (``σ`` the RMS of
   the accepted residuals): the onset of a distortion is left out retroactively. The gain
   is per travel, ``g = min(|Δu| / min(T, track_travel_deg), track_gain_max)`` with
   ``|Δu|`` the smaller of the two sensors' moves over that sample and ``T`` the travel
   accepted since the acquisition: a travel-weighted mean at first, then a moving average
   over ``track_travel_deg`` of travel. The offset is learnt along the track, so a sensor
   standing still over a gap, slightly off, does not pull it, and a slow drift (the
   suspension gap, temperature) is followed.
3. **Re-acquisition.** If the disagreement is steady (spread below ``stable_spread_deg``)
   at a value farther than the gate from ``δ`` over ``reacquire_travel_deg`` of travel of
   both sensors (more than any gap zone: a sensor over a gap does not move like a healthy
   one for that long) and ``reacquire_samples``, that value becomes ``δ`` (an acquisition
   at standstill next to a gap, or a sudden mechanical change, is corrected this way).

Limits: a pair standing still at the recording's start over a gap reads a steady wrong
disagreement; it is taken until the train has travelled ``reacquire_travel_deg``. The
offset is observable only as a fraction of a period: whole periods are the voting's count
corrections.

Examples
--------
>>> import numpy as np
>>> k = np.arange(3000)
>>> u1 = 1.5 * k + 1000.0
>>> u2 = u1 - 180.0 - 4.2 + np.random.default_rng(0).normal(0, 0.3, 3000)
>>> est = PairOffsetEstimator().process(u1, u2)
>>> bool(abs(est["pair_offset_deg"][-1] - 4.2) < 0.1)
True
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["PAIR_OFFSET_EVENTS", "PairOffsetEstimator"]

#: event codes of the estimator (value: the new estimate in millidegrees)
PAIR_OFFSET_EVENTS = {1: "pair-offset-acquired", 2: "pair-offset-reacquired"}

# state slots
(
    _S_EST,
    _S_KNOWN,
    _S_VAR,
    _S_POS,
    _S_FILL,
    _S_RUN,
    _S_CAND,
    _S_U1,
    _S_U2,
    _S_P1,
    _S_P2,
    _S_TACC,
) = range(12)
_S_SIZE = 12


@njit(cache=True, inline="always")
def _wrap(x: float) -> float:  # pragma: no cover - compiled
    """Wrap a phase difference into [-30, 30) degrees."""
    return x - 60.0 * np.floor((x + 30.0) / 60.0)


@njit(cache=True, inline="always")
def _emit_offset(
    ev: np.ndarray, n_ev: np.ndarray, index: int, kind: int, offset_deg: float
) -> None:  # pragma: no cover - compiled
    """Append event ``(index, kind, offset [millidegrees])`` if ``ev`` has room."""
    i = n_ev[0]
    if i < ev.shape[0]:
        ev[i, 0] = index
        ev[i, 1] = kind
        ev[i, 2] = int(np.round(1000.0 * offset_deg))
        n_ev[0] = i + 1


@njit(cache=True, inline="always")
def _ring_travel(ring: np.ndarray, w: int) -> float:  # pragma: no cover - compiled
    """The travel [deg] over the window's samples."""
    total = 0.0
    for j in range(w):
        total += ring[w + j]
    return total


@njit(cache=True)
def _pair_offset_kernel(
    u1: np.ndarray,
    u2: np.ndarray,
    spacing: int,
    pars: np.ndarray,
    st: np.ndarray,
    ring: np.ndarray,
    out: np.ndarray,
    out_known: np.ndarray,
    ev: np.ndarray,
    n_ev: np.ndarray,
    start: int,
) -> None:  # pragma: no cover - compiled
    """Per-sample acquisition, tracking and re-acquisition (module docstring)."""
    spread_max, travel_const, gain_max, gate_min, gate_max, reacq_n, reacq_travel = (
        pars[0],
        pars[1],
        pars[2],
        pars[3],
        pars[4],
        pars[5],
        pars[6],
    )
    w = ring.shape[0] // 2  # ring: disagreements, then each sample's travel
    for s in range(u1.shape[0]):
        d = _wrap(u1[s] - u2[s] - 60.0 * spacing)
        pos = int(st[_S_POS])
        oldest = ring[pos]
        oldest_move = ring[w + pos]
        move = min(abs(u1[s] - st[_S_P1]), abs(u2[s] - st[_S_P2])) if st[_S_FILL] > 0 else 0.0
        st[_S_P1] = u1[s]
        st[_S_P2] = u2[s]
        ring[pos] = d
        ring[w + pos] = move
        st[_S_POS] = (pos + 1) % w
        if st[_S_FILL] < w:
            st[_S_FILL] += 1
        full = st[_S_FILL] >= w
        # spread and circular mean of the window, relative to the newest value
        lo = 0.0
        hi = 0.0
        acc = 0.0
        for j in range(int(st[_S_FILL])):
            r = _wrap(ring[j] - d)
            lo = min(lo, r)
            hi = max(hi, r)
            acc += r
        mean = _wrap(d + acc / st[_S_FILL])
        steady = full and hi - lo < spread_max
        if st[_S_KNOWN] == 0:
            if steady:
                st[_S_EST] = mean
                st[_S_KNOWN] = 1
                st[_S_TACC] = _ring_travel(ring, w)  # the window's mean weighs as its travel
                st[_S_VAR] = (0.25 * gate_min) ** 2
                _emit_offset(ev, n_ev, start + s, 1, mean)
        else:
            est = st[_S_EST]
            gate = min(max(4.0 * np.sqrt(st[_S_VAR]), gate_min), gate_max)
            worst = 0.0
            for j in range(w):
                worst = max(worst, abs(_wrap(ring[j] - est)))
            if full and worst < gate:
                e = _wrap(oldest - est)
                st[_S_TACC] += oldest_move
                gain = min(oldest_move / max(min(st[_S_TACC], travel_const), 1e-9), gain_max)
                st[_S_EST] = _wrap(est + gain * e)
                st[_S_VAR] += gain * (e * e - st[_S_VAR])
                st[_S_RUN] = 0.0
            elif steady and abs(_wrap(mean - est)) > gate:
                # a steady disagreement away from the estimate: re-acquire after enough
                # travel of both sensors at one steady value
                if st[_S_RUN] == 0.0 or abs(_wrap(mean - st[_S_CAND])) > 0.5 * spread_max:
                    st[_S_RUN] = 1.0
                    st[_S_CAND] = mean
                    st[_S_U1] = u1[s]
                    st[_S_U2] = u2[s]
                else:
                    st[_S_RUN] += 1.0
                travel = min(abs(u1[s] - st[_S_U1]), abs(u2[s] - st[_S_U2]))
                if st[_S_RUN] >= reacq_n and travel >= reacq_travel:
                    st[_S_EST] = mean
                    st[_S_TACC] = _ring_travel(ring, w)
                    st[_S_RUN] = 0.0
                    _emit_offset(ev, n_ev, start + s, 2, mean)
            elif not steady:
                st[_S_RUN] = 0.0
        out[s] = st[_S_EST]
        out_known[s] = st[_S_KNOWN] != 0.0


class PairOffsetEstimator(Stage):
    """Fractional phase offset ``δ`` of sensor 2 against sensor 1 [deg], learnt online.

    Parameters
    ----------
    sensor_spacing_periods
        The configured whole number of tooth-slot periods between the sensors.
    initial_offset_deg
        A known starting value of ``δ`` [deg] (e.g. from ``maglev-spd calibrate``); None:
        acquired from the data.
    window_samples
        Samples of disagreement judged together for acquisition and tracking [samples].
    stable_spread_deg
        Largest spread of a window of disagreements that counts as steady [deg].
    track_travel_deg
        Travel over which the tracking averages [deg]: its gain per sample is the sample's
        travel over this (1800° = 30 periods, 2.6 m at τ = 86 mm).
    track_gain_max
        Largest tracking gain per sample [-] (at high speed).
    gate_min_deg, gate_max_deg
        Bounds of the tracking gate ``4 σ`` [deg].
    reacquire_samples, reacquire_travel_deg
        A steady disagreement away from ``δ`` becomes ``δ`` after this many samples and
        this much travel of both sensors [samples, deg].

    Notes
    -----
    ``process(p_ha1, p_ha2)`` takes the two converted phases [deg] and returns
    ``pair_offset_deg`` per sample (0 until acquired, or ``initial_offset_deg``),
    ``pair_offset_known`` (False until acquired) and the
    events ``event_index``, ``event_kind`` (:data:`PAIR_OFFSET_EVENTS`) and
    ``event_value`` (the new estimate [millidegrees]). Latency 0 samples.
    """

    latency_samples = 0

    def __init__(
        self,
        sensor_spacing_periods: int = 3,
        initial_offset_deg: float | None = None,
        window_samples: int = 32,
        stable_spread_deg: float = 4.0,
        track_travel_deg: float = 1800.0,
        track_gain_max: float = 0.02,
        gate_min_deg: float = 1.0,
        gate_max_deg: float = 3.0,
        reacquire_samples: int = 400,
        reacquire_travel_deg: float = 360.0,
    ) -> None:
        if initial_offset_deg is not None and not -30.0 <= initial_offset_deg < 30.0:
            raise InputError(f"initial_offset_deg={initial_offset_deg}: must be in [-30, 30) [deg]")
        if window_samples < 2:
            raise InputError(f"window_samples={window_samples}: must be >= 2")
        if track_travel_deg <= 0.0:
            raise InputError(f"track_travel_deg={track_travel_deg}: must be > 0 [deg]")
        if not 0.0 < track_gain_max < 1.0:
            raise InputError(f"track_gain_max={track_gain_max}: must be in (0, 1)")
        if not 0.0 < gate_min_deg <= gate_max_deg:
            raise InputError(f"need 0 < gate_min_deg={gate_min_deg} <= gate_max_deg={gate_max_deg}")
        if stable_spread_deg <= 0.0:
            raise InputError(f"stable_spread_deg={stable_spread_deg}: must be > 0 [deg]")
        self.sensor_spacing_periods = int(sensor_spacing_periods)
        self.initial_offset_deg = None if initial_offset_deg is None else float(initial_offset_deg)
        self.window_samples = int(window_samples)
        self.stable_spread_deg = float(stable_spread_deg)
        self.track_travel_deg = float(track_travel_deg)
        self.track_gain_max = float(track_gain_max)
        self.gate_min_deg = float(gate_min_deg)
        self.gate_max_deg = float(gate_max_deg)
        self.reacquire_samples = int(reacquire_samples)
        self.reacquire_travel_deg = float(reacquire_travel_deg)
        self._pars = np.array(
            [
                stable_spread_deg,
                track_travel_deg,
                track_gain_max,
                gate_min_deg,
                gate_max_deg,
                float(reacquire_samples),
                reacquire_travel_deg,
            ]
        )
        self._pars.setflags(write=False)
        super().__init__()

    def _reset(self) -> None:
        st = np.zeros(_S_SIZE)
        if self.initial_offset_deg is not None:
            st[_S_EST] = self.initial_offset_deg
            st[_S_KNOWN] = 1.0
            st[_S_VAR] = (0.25 * self.gate_min_deg) ** 2
            st[_S_TACC] = self.track_travel_deg  # a given value weighs as a full average
        self._state = {
            "st": st,
            "ring": np.zeros(2 * self.window_samples),
            "samples": np.zeros(1, np.int64),
        }

    @property
    def offset_deg(self) -> float:
        """The current estimate of ``δ`` [deg] (NaN until acquired)."""
        st = self._state["st"]
        return float(st[_S_EST]) if st[_S_KNOWN] else float("nan")

    @property
    def offset_std_deg(self) -> float:
        """RMS residual of the disagreement about ``δ`` [deg] (NaN until acquired)."""
        st = self._state["st"]
        return float(np.sqrt(st[_S_VAR])) if st[_S_KNOWN] else float("nan")

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(p_ha1, p_ha2)`` [deg]."""
        if len(arrays) != 2 or len(arrays[0]) != len(arrays[1]):
            raise InputError("process takes p_ha1 and p_ha2 of one length")
        u1 = np.asarray(arrays[0], np.float64)
        u2 = np.asarray(arrays[1], np.float64)
        n = len(u1)
        out = np.empty(n)
        known = np.empty(n, np.bool_)
        ev = np.empty((2 * n + 2, 3), np.int64)
        n_ev = np.zeros(1, np.int64)
        samples = self._state["samples"]
        _pair_offset_kernel(
            u1,
            u2,
            self.sensor_spacing_periods,
            self._pars,
            self._state["st"],
            self._state["ring"],
            out,
            known,
            ev,
            n_ev,
            int(samples[0]),
        )
        samples[0] += n
        ev = ev[: n_ev[0]]
        return {
            "pair_offset_deg": out,
            "pair_offset_known": known,
            "event_index": ev[:, 0].copy(),
            "event_kind": ev[:, 1].astype(np.int8),
            "event_value": ev[:, 2].copy(),
        }
