"""Per-probe time offsets (first-order lag) of a gap sensor, learned online from joints.

A gap probe with a first-order lag ``τ_j`` reports every joint's bump ``τ_j`` late: its
centroid crossing time is ``t_j = t_0 + x_j/v + τ_j`` (``x_j`` its offset along the rail).
A difference of lags between probes biases the least-squares speed through the probes by
``v·Δτ/span`` (100 µs over 60 mm is 4.6 % at 100 km/h) and makes probes look out of line.
The lags are not known from the drawings, so they are learned from the joints themselves:

1. **Lag-free speed.** The time between two consecutive joints seen by the *same* probe
   does not contain its lag. With the panel length ``L`` between them (one of the line's
   panel lengths), ``v = L/T`` at the midpoint of the interval (exact for a constant
   acceleration). Which panel length it was is decided by the speed through the probes:
   ``D̂ = T·|v̂|``. That speed is biased by the lags still unlearnt, by a factor
   ``L/D̂ = 1 + c·v`` with one slope ``c`` [s/m] for the sensor. Every interval votes for
   ``c = (L/D̂ − 1)/v`` for each candidate ``L``; the true ``c`` collects a vote from
   every interval, the wrong candidates scatter. The interval is assigned the panel length
   closest to the peak's prediction when that one is unique within the tolerance.
2. **Time offsets.** Two assigned intervals either side of a passage give its speed and
   acceleration there; the time each probe needs from probe 1's place follows exactly
   (``x = v·t + a·t²/2``), and what remains of each probe's crossing time is the event
   time plus its lag. Each probe's lag (relative to the probes' mean) is the median of its
   latest ``memory_passages`` residuals: a minority of intervals given a wrong panel
   length does not move it. What is learned is the lag of the crossing *centroid* (a
   first-order lag shifts a whole bump's centroid by ``τ``; the part above the detector's
   threshold moves a little less), which is what the speed needs.

3. **Before the first lag-free speed** (or when no panel length can be told apart, e.g.
   panels of 19.13 and 18.84 m), the part of the lags off the line through all probes is
   still observable without any distance: the median residual of each probe from the line
   through every probe's crossing. It does not correct the speed (the line's slope keeps
   the lags' linear part), but a probe no longer looks out of line by its lag alone.

A fixed error of a probe's offset ``δx_j`` would look like ``δx_j/v``: it changes with the
speed, a lag does not. The model assumes lags (the sensor's physics); a geometry error
shows as an estimate that follows the speed.

4. **A commissioned sensor** (``maglev-spd calibrate`` wrote ``[gap_sensor] probe_lag_s``)
   starts from those lags: until a probe has three passages of its own (step 2), its
   calibrated lag stands in for steps 2-3, so the first passages' speeds carry no lag
   bias. The estimate is still learned online and takes over from then on (a lag that
   drifts with temperature or age is followed; a stale calibration is not kept).

5. **Joints named by the map** (``map_feed=True``): when the caller tells, after each
   passage, which map joint it was (:meth:`ProbeTimingModel.locate`, the position the map
   matcher snapped it to), the distance between two passages so named is the map's, not a
   panel length chosen by the vote: step 1 needs no vote and no panel lengths told apart,
   and step 2 learns from the third passage on. A named distance that the speed through
   the probes does not explain within the lags' bound (a stop in between, a wrong name) is
   not used; a passage not named falls back to step 1's vote.

Only differences of lags are observable here (a lag common to all probes shifts every
time alike): :meth:`ProbeTimingModel.lags_s` has mean zero over the probes.

Examples
--------
>>> import numpy as np
>>> model = ProbeTimingModel((0.0, 30.0, 70.0, 130.0), (6.0,))
>>> lag = np.array([50e-6, 200e-6, 80e-6, 120e-6])
>>> v, t = 25.0, 0.0
>>> for k in range(60):
...     tc = t + np.array([0.0, 0.03, 0.07, 0.13]) / v + lag
...     # the speed through the probes, biased by the lags not yet learnt
...     tcorr = tc - model.lags_s()
...     v_hat = 1.0 / np.polyfit([0.0, 0.03, 0.07, 0.13], tcorr, 1)[0]
...     _ = model.process(tc, np.ones(4, bool), np.array(v_hat))
...     t += 6.0 / v
>>> bool(np.abs(model.lags_s() - (lag - lag.mean())).max() < 0.1e-6), model.n_updates
(True, 31)
"""

from __future__ import annotations

import math

import numpy as np

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["ProbeTimingModel", "lag_delay_s"]

_N_BINS = 401


def lag_delay_s(time_constant_s: list[float], sample_rate_hz: float) -> tuple[float, ...]:
    """The delay of a bump's centroid [s] through each probe's sampled first-order lag of
    time constant ``time_constant_s`` (``[gap_sensor] probe_lag_s``): ``h/(exp(h/τ) − 1)``
    at the sample period ``h`` (the mean of the lag's impulse response).

    Examples
    --------
    >>> [round(d * 1e6, 1) for d in lag_delay_s([100e-6, 200e-6], 5000.0)]
    [31.3, 116.4]
    """
    h = 1.0 / sample_rate_hz
    return tuple(h / math.expm1(h / tau) for tau in time_constant_s)


class ProbeTimingModel(Stage):
    """Learn each probe's time offset (lag) from consecutive joint passages (module
    docstring).

    Parameters
    ----------
    probe_offsets_mm
        Probe positions along the rail, probe 1 first [mm].
    panel_lengths_m
        The line's panel lengths [m] (the distances between consecutive joints on a rail);
        empty: nothing is learned (every lag stays 0).
    sample_rate_hz
        Sample rate [Hz]: a crossing time's noise is taken as 0.1 sample.
    max_lag_s
        Largest lag difference between two probes considered [s] (a plausibility bound:
        before the model is warm, a residual beyond it is no lag).
    length_sd_rel
        Relative uncertainty of a panel length as laid (and of the interval's timing) [-];
        2e-3 covers ±4 mm on a 3 m panel.
    max_accel_mps2
        Largest acceleration of the train [m/s²] (step 3 learns only where it cannot
        bend the crossing times beyond their noise).
    memory_passages
        The estimate is the median of the latest this many passages' residuals [-]
        (robust to a minority of intervals given a wrong panel length).
    initial_lags_s
        Each probe's time offset (centroid delay) from a commissioning [s], or ``None``:
        the estimate until a probe has three passages of its own (module docstring,
        step 4); only the differences matter.
    map_feed
        The caller names every passage's map joint (:meth:`locate`) before the next one
        (module docstring, step 5); a passage it leaves unnamed is taken as not named.

    Inputs per passage (:meth:`process`): the raw crossing times of the probes ``(P,)``
    [s] (NaN: none), which of them are usable ``(P,)`` (a crossing and no fault mark), and
    the passage's speed through the probes ``()`` [m/s, signed; NaN: none]. Outputs
    nothing; :meth:`lags_s`, :meth:`lag_sd_s` and :meth:`correct` give the estimate.

    Examples
    --------
    >>> m = ProbeTimingModel((0.0, 80.0), (10.0,))
    >>> m.lags_s().tolist(), m.n_updates
    ([0.0, 0.0], 0)
    """

    latency_samples = 0

    def __init__(
        self,
        probe_offsets_mm: tuple[float, ...],
        panel_lengths_m: tuple[float, ...] = (),
        sample_rate_hz: float = 5000.0,
        max_lag_s: float = 3e-4,
        length_sd_rel: float = 2e-3,
        memory_passages: int = 31,
        max_accel_mps2: float = 2.0,
        initial_lags_s: tuple[float, ...] | None = None,
        map_feed: bool = False,
    ) -> None:
        x = np.asarray(probe_offsets_mm, dtype=np.float64)
        if x.ndim != 1 or len(x) < 2 or not np.all(np.diff(x) > 0):
            raise InputError(f"probe_offsets_mm={probe_offsets_mm!r}: >= 2 increasing [mm]")
        if any(not v > 0 for v in panel_lengths_m):
            raise InputError(f"panel_lengths_m={panel_lengths_m!r} must be > 0 m")
        for name, val in (
            ("sample_rate_hz", sample_rate_hz),
            ("max_lag_s", max_lag_s),
            ("length_sd_rel", length_sd_rel),
            ("memory_passages", memory_passages),
        ):
            if not val > 0:
                raise InputError(f"{name}={val!r} must be > 0")
        self.probe_offsets_mm = tuple(float(v) for v in x)
        self.panel_lengths_m = tuple(float(v) for v in panel_lengths_m)
        self.sample_rate_hz = sample_rate_hz
        self.max_lag_s = max_lag_s
        self.length_sd_rel = length_sd_rel
        self.memory_passages = int(memory_passages)
        self.max_accel_mps2 = max_accel_mps2
        if initial_lags_s is not None:
            lag0 = np.asarray(initial_lags_s, dtype=np.float64)
            if lag0.shape != x.shape or not np.all(np.isfinite(lag0)):
                raise InputError(f"initial_lags_s={initial_lags_s!r}: one finite lag per probe [s]")
            initial_lags_s = tuple(float(v) for v in lag0 - lag0.mean())
        self.initial_lags_s = initial_lags_s
        self.map_feed = bool(map_feed)
        self._x = ((x - x[0]) / 1000.0).tolist()
        self._p = len(x)
        span = self._x[-1]
        self._c_max = 4.0 * max_lag_s / span  # slope of the speed bias [s/m]
        self._c = np.linspace(-self._c_max, self._c_max, _N_BINS)
        self._sd_t = 0.1 / sample_rate_hz
        super().__init__()

    def _reset(self) -> None:
        p = self._p
        self._state = {
            # raw times of the last two passages (row 1 the latest) and their speeds
            "times": np.full((2, p), np.nan),
            "speed": np.full(2, np.nan),
            # the last interval's midpoint time [s] and lag-free speed [m/s] (NaN: none)
            "interval": np.full(2, np.nan),
            "votes": np.zeros(_N_BINS),
            # the latest passages' residual time offsets, per probe (NaN: none)
            "ring": np.full((self.memory_passages, p), np.nan),
            "ring_i": np.zeros(1, dtype=np.int64),
            # the latest full passages' residuals from a line through all probes
            "perp": np.full((self.memory_passages, p), np.nan),
            "perp_i": np.zeros(1, dtype=np.int64),
            # map feed: the voted interval of the passage awaiting its name (midpoint time,
            # lag-free speed) and 1 while it waits; the last passage's map position [m]
            "pending": np.array([math.nan, math.nan, 0.0]),
            "joint_m": np.full(1, np.nan),
        }

    @property
    def n_updates(self) -> int:
        """Passages in the estimate (the fewest over the probes)."""
        return int(np.isfinite(self._state["ring"]).sum(axis=0).min())

    def _tau(self) -> np.ndarray:
        ring = self._state["ring"]
        if np.isfinite(ring).sum(axis=0).min() < 3:
            if self.initial_lags_s is not None:
                # step 4: the commissioned lag of each probe with fewer than three
                # passages of its own, the learned one of the others
                start = np.array(self.initial_lags_s)
                for i in np.nonzero(np.isfinite(ring).sum(axis=0) >= 3)[0]:
                    start[i] = float(np.median(ring[np.isfinite(ring[:, i]), i]))
                return start
            if self._p >= 3:
                # no lag-free speed yet: the part of the lags off the line through the
                # probes (step 3), which is what makes a probe look out of line
                ring = self._state["perp"]
        have = np.isfinite(ring)
        tau = np.zeros(self._p)
        for j in range(self._p):
            if have[:, j].any():
                tau[j] = float(np.median(ring[have[:, j], j]))
        return tau

    def lags_s(self) -> np.ndarray:
        """Each probe's time offset relative to the probes' mean [s] (the median of its
        latest ``memory_passages`` residuals; 0 before any)."""
        tau = self._tau()
        return tau - tau.mean()

    def lag_sd_s(self) -> np.ndarray:
        """Standard deviation of each estimate of :meth:`lags_s` [s] (from the residuals'
        median absolute deviation; infinite with fewer than three)."""
        ring = self._state["ring"]
        out = np.full(self._p, np.inf)
        for j in range(self._p):
            r = ring[np.isfinite(ring[:, j]), j]
            if len(r) >= 3:
                mad = float(np.median(np.abs(r - np.median(r))))
                # MAD → sd (×1.4826), and the median's efficiency (×1.2533)
                out[j] = 1.4826 * 1.2533 * mad / math.sqrt(len(r))
        return out

    def lag_bound_s(self) -> float:
        """How far one passage's crossing time of any probe, corrected by :meth:`lags_s`,
        may still be off by its lag [s]: the 3-sigma prediction interval of the least sure
        probe, ``3·σ·√(1 + 1.2533²/n)`` (``σ`` the spread of its ``n`` latest residuals
        about their median, from their MAD; step 2's residuals, else step 3's), or, with
        fewer than three residuals of either kind for some probe, half ``max_lag_s``
        (nothing learned yet: a lag anywhere in the plausible range).

        A probe whose crossing is out of line by no more than this bound allows is not
        shown to be faulty: its lag may not be learned yet
        (:class:`~maglev_spd.shortstator.speed_lsq.LsqSpeedEstimator`).

        Examples
        --------
        >>> ProbeTimingModel((0.0, 80.0, 150.0), max_lag_s=3e-4).lag_bound_s()
        0.00015
        """
        for key in ("ring", "perp"):
            ring = self._state[key]
            if np.isfinite(ring).sum(axis=0).min() < 3:
                continue
            worst = 0.0
            for j in range(self._p):
                r = ring[np.isfinite(ring[:, j]), j]
                # MAD → sd (×1.4826); the median's own error (efficiency 1/1.2533²)
                sd = 1.4826 * float(np.median(np.abs(r - np.median(r))))
                worst = max(worst, 3.0 * sd * math.sqrt(1.0 + 1.2533**2 / len(r)))
            return worst
        return 0.5 * self.max_lag_s

    def correct(self, t_cross: list[float]) -> list[float]:
        """The crossing times ``t_cross`` (one per probe) without the probes' lags [s].

        Examples
        --------
        >>> ProbeTimingModel((0.0, 80.0)).correct([1.0, 2.0])
        [1.0, 2.0]
        """
        tau = self.lags_s().tolist()
        return [t - d for t, d in zip(t_cross, tau, strict=True)]

    def process(self, *arrays: np.ndarray) -> Outputs:
        """One passage: ``t_cross (P,)``, ``usable (P,)``, ``speed_mps ()``."""
        if len(arrays) != 3:
            raise InputError("expected t_cross, usable and speed_mps")
        tc = np.asarray(arrays[0], dtype=np.float64).reshape(-1).tolist()
        ok = np.asarray(arrays[1], dtype=bool).reshape(-1).tolist()
        v = float(np.asarray(arrays[2], dtype=np.float64).reshape(-1)[0])
        if len(tc) != self._p or len(ok) != self._p:
            raise InputError(f"expected {self._p} crossing times and usable flags")
        times = [t if u and math.isfinite(t) else math.nan for t, u in zip(tc, ok, strict=True)]
        if self._state["pending"][2]:
            self.locate(math.nan)  # the last passage was left unnamed
        self._observe(times, v)
        self._observe_line(times, v)
        return {}

    # ------------------------------------------------------------------ learning
    def _observe(self, tc: list[float], v: float) -> None:
        st = self._state
        tb = st["times"][1].tolist()
        vb = float(st["speed"][1])
        interval = self._interval(tb, vb, tc, v) if math.isfinite(v) else None
        if self.map_feed:
            # decided when the passage is named (locate)
            st["pending"][:] = (*(interval or (math.nan, math.nan)), 1.0)
        else:
            self._advance(tb, interval)
        st["times"][0] = st["times"][1]
        st["speed"][0] = st["speed"][1]
        st["times"][1] = tc
        st["speed"][1] = v

    def _advance(self, tb: list[float], interval: tuple[float, float] | None) -> None:
        """Step 2 for passage ``b`` (times ``tb``) once the interval after it is known."""
        st = self._state
        prev = st["interval"].tolist()
        if interval is not None and math.isfinite(prev[0]):
            self._update(tb, prev, interval)
        st["interval"][:] = interval if interval is not None else (math.nan, math.nan)

    def locate(self, joint_m: float) -> None:
        """Name the passage just processed: the map position [m] of its joint (any fixed
        reference along the line; NaN: not named). Only with ``map_feed`` (module
        docstring, step 5).

        Examples
        --------
        >>> m = ProbeTimingModel((0.0, 80.0), map_feed=True)
        >>> _ = m.process(np.array([1.0, 1.008]), np.ones(2, bool), np.array(10.0))
        >>> m.locate(12.0)
        >>> _ = m.process(np.array([2.2, 2.208]), np.ones(2, bool), np.array(10.0))
        >>> m.locate(24.0)
        >>> round(m.last_interval_mps, 9)
        10.0
        """
        st = self._state
        pending = st["pending"]
        if not pending[2]:
            return
        pending[2] = 0.0
        interval = (float(pending[0]), float(pending[1])) if math.isfinite(pending[0]) else None
        tb, tc = st["times"][0].tolist(), st["times"][1].tolist()
        vb, vc = float(st["speed"][0]), float(st["speed"][1])
        x_b = float(st["joint_m"][0])
        st["joint_m"][0] = joint_m
        if math.isfinite(joint_m) and math.isfinite(x_b):
            named = self._named_interval(tb, vb, tc, vc, abs(joint_m - x_b))
            if named is not None:
                interval = named
        self._advance(tb, interval)

    @property
    def last_interval_mps(self) -> float:
        """The lag-free speed of the last interval between two passages [m/s] (NaN: none)."""
        return float(self._state["interval"][1])

    def _median_dt(self, tb: list[float], tc: list[float]) -> tuple[float, float]:
        """Median over the probes in both passages of the time between them [s], and the
        mean of their midpoints [s] (NaN: no probe in both)."""
        both = [j for j in range(self._p) if math.isfinite(tb[j]) and math.isfinite(tc[j])]
        if not both:
            return math.nan, math.nan
        dts = sorted(tc[j] - tb[j] for j in both)
        big_t = dts[len(dts) // 2] if len(dts) % 2 else 0.5 * sum(dts[len(dts) // 2 - 1 :][:2])
        return big_t, sum(0.5 * (tb[j] + tc[j]) for j in both) / len(both)

    def _named_interval(
        self, tb: list[float], vb: float, tc: list[float], vc: float, length_m: float
    ) -> tuple[float, float] | None:
        """Step 5: the interval between passages ``b`` and ``c`` named ``length_m`` apart by
        the map, when the speeds through the probes explain that distance within the lags'
        bound (no stop in between, no wrong name); else ``None``."""
        if not length_m > 0 or not math.isfinite(vb) or vb * vc <= 0:
            return None
        big_t, t_mid = self._median_dt(tb, tc)
        if not big_t > 0:
            return None
        u_hat = 0.5 * (1.0 / abs(vb) + 1.0 / abs(vc))
        v_mean = 1.0 / u_hat
        # the speeds' lag bias is at most c_max·|v| (the vote's range), plus the laying
        if abs(length_m * u_hat / big_t - 1.0) > self._c_max * v_mean + 3 * self.length_sd_rel:
            return None
        return t_mid, math.copysign(length_m / big_t, vc)

    def _observe_line(self, tc: list[float], v: float) -> None:
        """Step 3: the residuals of a line through every probe's crossing, when all crossed
        and the train is fast enough that ``max_accel_mps2`` bends the crossing times by
        less than their noise."""
        if self._p < 3 or not all(map(math.isfinite, tc)) or not math.isfinite(v):
            return
        span = self._x[-1]
        if self.max_accel_mps2 * span * span / (2.0 * abs(v) ** 3) > self._sd_t:
            return
        x = np.array(self._x)
        t = np.array(tc) - tc[0]
        coef = np.polyfit(x, t, 1)
        st = self._state
        i = int(st["perp_i"][0])
        st["perp"][i % self.memory_passages] = t - np.polyval(coef, x)
        st["perp_i"][0] = i + 1

    def _interval(
        self, tb: list[float], vb: float, tc: list[float], vc: float
    ) -> tuple[float, float] | None:
        """The lag-free speed of the interval between the passages ``b`` and ``c`` and its
        midpoint time, when a panel length is assigned to it (step 1); else ``None``."""
        if not self.panel_lengths_m or not math.isfinite(vb) or vb * vc <= 0:
            return None
        both = [j for j in range(self._p) if math.isfinite(tb[j]) and math.isfinite(tc[j])]
        if not both:
            return None
        dts = sorted(tc[j] - tb[j] for j in both)
        big_t = dts[len(dts) // 2] if len(dts) % 2 else 0.5 * sum(dts[len(dts) // 2 - 1 :][:2])
        if not big_t > 0:
            return None
        u_hat = 0.5 * (1.0 / abs(vb) + 1.0 / abs(vc))
        d_hat = big_t / u_hat
        v_mean = math.copysign(1.0 / u_hat, vc)
        # votes for the bias slope c (module docstring): one per candidate length
        sd_c = self.length_sd_rel / abs(v_mean)
        st = self._state
        votes = st["votes"]
        votes *= 0.85
        lengths = self.panel_lengths_m
        cs = [(L / d_hat - 1.0) / v_mean for L in lengths]
        for c in cs:
            if abs(c) <= self._c_max + 3 * sd_c:
                votes += np.exp(-0.5 * ((self._c - c) / sd_c) ** 2) * (
                    (self._c[1] - self._c[0]) / (sd_c * math.sqrt(2 * math.pi))
                )
        half = max(2, math.ceil(2.0 * sd_c / (self._c[1] - self._c[0])))
        mass = np.convolve(votes, np.ones(2 * half + 1), mode="same")
        peak = int(np.argmax(mass))
        others = mass.copy()
        others[max(peak - 2 * half, 0) : peak + 2 * half + 1] = 0.0
        if mass[peak] < 2.0 or mass[peak] < 1.5 * float(others.max()):
            return None  # fewer than two recent intervals agree on one bias
        c_star = float(self._c[peak])
        tol = 3.0 * self.length_sd_rel + abs(v_mean) * (self._c[1] - self._c[0])
        miss = sorted((abs(L / d_hat - 1.0 - c_star * v_mean), L) for L in lengths)
        if miss[0][0] > tol or (len(miss) > 1 and miss[1][0] <= 2.0 * tol):
            return None
        length = miss[0][1]
        t_mid = sum(0.5 * (tb[j] + tc[j]) for j in both) / len(both)
        return t_mid, math.copysign(length / big_t, vc)

    def _update(self, tb: list[float], prev: list[float], nxt: tuple[float, float]) -> None:
        """Step 2 for passage ``b`` (times ``tb``) between the intervals ``prev`` and
        ``nxt`` (midpoint time, lag-free speed)."""
        have = [j for j in range(self._p) if math.isfinite(tb[j])]
        if len(have) < 2 or not nxt[0] > prev[0]:
            return
        acc = (nxt[1] - prev[1]) / (nxt[0] - prev[0])
        t_b = sum(tb[j] for j in have) / len(have)
        v = prev[1] + acc * (t_b - prev[0])
        if v * prev[1] <= 0 or v * nxt[1] <= 0:
            return
        x = self._x
        st = self._state
        tau = self._tau().tolist()
        # each probe's crossing time less its travel time from probe 1's place
        e = {j: tb[j] - (x[j] / v - acc * x[j] * x[j] / (2.0 * v**3)) for j in have}
        alpha = sum(e[j] - tau[j] for j in have) / len(have)
        row = [math.nan] * self._p
        for j in have:
            d = e[j] - alpha
            if abs(d) <= self.max_lag_s:
                row[j] = d
        i = int(st["ring_i"][0])
        st["ring"][i % self.memory_passages] = row
        st["ring_i"][0] = i + 1
