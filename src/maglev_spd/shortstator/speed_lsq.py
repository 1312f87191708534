"""Least-squares speed over all healthy probes with residual-based probe rejection.

Beyond paper B (design.md §5): instead of ``V = L/t`` on one probe pair chosen by the fault
rules, fit the crossing times of every probe not marked faulty against the probe positions,

    t_j = α + β·x_j              (constant speed, V = 1/β)
    x_j = b0 + b1·τ_j + b2·τ_j²  (constant acceleration, exact; τ = t − t_1, solved for
                                  x = 0: V = b1 + 2·b2·τ_0, a = 2·b2)

(``x_j`` the probe's offset from probe 1 along the rail, exact; ``t_j`` the sub-sample
centroid crossing time of :class:`~maglev_spd.shortstator.joints.CrossingDetector`). The fit
is in time because the times carry the noise. ``α`` is when probe 1 was over the joint (the
event time, as for the baseline), so the speed refers to the same instant.

Residual test, in millimetres along the rail (``r_j = (t_j − t̂_j)·|V|``): the tolerance is
``max(residual_floor_mm, residual_k · σ)``, ``σ`` a running RMS of the accepted fits'
residuals (so it follows the actual timing noise). With four or more probes:

1. the line fits all (every studentized residual within tolerance) → constant speed;
2. else, if a constant-acceleration fit does (and ``|a| ≤ max_accel_mps2``) → speed and
   acceleration (the residuals "call for" acceleration: at 5 km/h braking at 1 m/s² the
   crossing times bend by ≈ 4 mm over the sensor);
3. else the probe whose removal leaves the most consistent line (smallest residual sum
   of squares of the others, i.e. the largest externally studentized residual) is
   rejected as inconsistent, by itself, without a fault mark, and the fit is repeated.
   A probe out of line by no more than the lags not yet learned allow (with the noise) is
   *set aside* instead: the same fit, but no evidence of a fault
   (:meth:`LsqSpeedEstimator._rejection_code`); with no consistent fit left, the line
   through every probe within that bound gives a speed stating its bound
   (``degraded: speed within ±… km/h (lags not yet learned, ±… µs)``).

With three probes left, one inconsistent probe cannot be identified (one degree of freedom):
the exact quadratic is used when its acceleration is plausible (status says "unchecked"),
else the passage alarms. Two probes give ``V = L/t`` on that pair, whichever they are (the
paper alarms for {1, 3}; the least-squares stage does not need probes 2 and 4 to be spares).

The fault marks of step 3 are used by default (``use_fault_marks=True``); with ``False`` only
the residual test rejects probes (to compare the two).

Bump-length plausibility: a joint's bump spans the footprint plus the joint's width along
the rail (80 mm for a 40 mm joint under the 40 mm footprint), so an accepted fit whose
speed, times a probe's bump duration, makes that bump longer than ``max_bump_mm`` did not
time a joint crossing on that probe: the probe is rejected ("bump too long",
the longest first) and the fit repeated; with fewer than two probes left the speed is
withheld (status ``fault: …; speed withheld``). The case: a drifting probe marked faulty
changed the healthy probes' median by 5 mm, which lifted two healthy probes' excess above
the threshold for 0.56 s; the centroids of these level steps, 5.6 ms apart, gave −51 km/h
at 20 km/h, as probes 1–2 (paper B's pair rule reports it too; its chain is unchanged).

A passage split by a stop: when a train stops with a point's probes straddling a joint,
probe 1 crosses before the stop (its passage alarms: the others never follow) and the
others after the restart. Their exact quadratic reaches probe 1's place (the event time)
only on the far side of the standstill, at a speed of the wrong sign (−0.64 m/s while the
train stood, in a seeded whole-train stop). A quadratic whose speed at probe 1 has the
other sign than the line through the probes is therefore no passage at constant
acceleration: the speed is withheld (``fault: …; speed withheld (probes 2-3-4 crossed
1.1 s after probe 1's extrapolated crossing, on the far side of a standstill)``).

Examples
--------
>>> import numpy as np
>>> est = LsqSpeedEstimator()
>>> v = 10.0
>>> tc = 1.0 + np.array([0.0, 0.08, 0.16, 0.24]) / v
>>> tc[1] += 0.001  # probe 2 is 10 mm late (no lag does that), not marked faulty
>>> ev = est.process(np.array([1, 2, 3, 4]), tc, np.full(4, 12.0), np.full(4, 0.06),
...     np.full(4, 0.006), np.zeros(4, int), np.zeros(4, int), tc + 0.004,
...     np.zeros(0), np.zeros(0, int), np.zeros(0, int), np.zeros(0))
>>> round(float(ev["speed_mps"][0]), 6), str(ev["probes"][0]), str(ev["status"][0])
(10.0, '1-3-4', 'degraded: probe 2 inconsistent; probes 1-3-4')
"""

from __future__ import annotations

import functools
import itertools
import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np

from maglev_spd.errors import InputError
from maglev_spd.shortstator.probe_model import ProbeTimingModel
from maglev_spd.shortstator.speed import (
    BUMP_TOO_LONG,
    SET_ASIDE,
    Group,
    PairSpeedEstimator,
    fault_words,
    np_sum,
)
from maglev_spd.stage import Stage

__all__ = ["LsqSpeedEstimator", "fit_crossings"]


def fit_crossings(
    x: np.ndarray, t: np.ndarray, order: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least-squares ``t = Σ c_k x^k`` (k ≤ order); returns coefficients, residuals [s] and
    leverages (diagonal of the hat matrix).

    Examples
    --------
    >>> c, r, h = fit_crossings(np.array([0.0, 1.0, 2.0]), np.array([1.0, 2.0, 3.0]), 1)
    >>> np.round(c, 9).tolist(), bool(np.allclose(r, 0)), np.round(h, 3).tolist()
    ([1.0, 1.0], True, [0.833, 0.333, 0.833])
    """
    a = np.vander(x, order + 1, increasing=True)
    q, rr = np.linalg.qr(a)
    coef = np.linalg.solve(rr, q.T @ t)
    res = t - a @ coef
    lev = np.sum(q * q, axis=1)
    return coef, res, lev


def _accel_fit(x: np.ndarray, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Constant acceleration, exact: ``x = b0 + b1·τ + b2·τ²`` (τ = t − t_0) by least squares;
    returns ((t at x = 0, speed there, acceleration), residuals [m], leverages)."""
    tau = t - t[0]
    b, res, lev = fit_crossings(tau, x, 2)
    # τ0: the root of x(τ) = 0 near τ = 0 (probe 1 over the joint), by Newton from the line
    t0 = -b[0] / b[1] if b[1] != 0 else np.nan
    for _ in range(3):
        t0 -= (b[0] + b[1] * t0 + b[2] * t0 * t0) / (b[1] + 2 * b[2] * t0)
    return np.array([t[0] + t0, b[1] + 2 * b[2] * t0, 2 * b[2]]), res, lev


#: One subset of probes' line design ``[1, x_j]``: its QR factors (as ``np.linalg.qr``
#: returns them) and leverages, which depend only on the probe positions.
LineDesign = tuple[np.ndarray, np.ndarray, np.ndarray, list[float]]


@functools.cache
def _line_designs(x: tuple[float, ...]) -> dict[tuple[int, ...], LineDesign]:
    """The QR factors of ``t = α + β·x`` for every subset of >= 2 probes, once per probe
    geometry (a train has dozens of levitation points with the same probes, and the QR of
    a 4×2 matrix costs ~30 µs through numpy: per passage it was most of the fit)."""
    designs: dict[tuple[int, ...], LineDesign] = {}
    xa = np.asarray(x, dtype=np.float64)
    for k in range(2, len(x) + 1):
        for sub in itertools.combinations(range(len(x)), k):
            a = np.vander(xa[list(sub)], 2, increasing=True)
            q, rr = np.linalg.qr(a)
            lev = np.sum(q * q, axis=1)
            for arr in (a, q, rr):
                arr.setflags(write=False)
            designs[sub] = (a, q, rr, lev.tolist())
    return designs


def _line_fit(design: LineDesign, t: list[float]) -> tuple[float, float, list[float]]:
    """:func:`fit_crossings` (order 1) with the design's QR factors precomputed: the same
    numpy operations on the same arrays, so the same bits; returns ``α``, ``β`` and the
    residuals [s] (the leverages are the design's)."""
    a, q, rr, _ = design
    tt = np.array(t)
    coef = np.linalg.solve(rr, q.T @ tt)
    res = tt - a @ coef
    alpha, beta = coef.tolist()
    return alpha, beta, res.tolist()


class LsqSpeedEstimator(PairSpeedEstimator):
    """Speed (and acceleration) by least squares over all healthy probes; rejects an
    inconsistent probe by its residual. Same inputs and outputs as
    :class:`~maglev_spd.shortstator.speed.PairSpeedEstimator` (``probes`` lists every probe
    used, e.g. ``"1-2-3-4"``; ``accel_mps2`` is set when the acceleration fit was used).

    Parameters
    ----------
    probe_offsets_mm, footprint_mm, sample_rate_hz, off_mm, max_group_s, t0_s
        As for :class:`~maglev_spd.shortstator.speed.PairSpeedEstimator`.
    residual_floor_mm
        Smallest residual tolerance along the rail [mm]; a probe 0.5 mm out of line biases
        a four-probe speed by 0.15 %.
    residual_k
        Tolerance in running residual RMS [-].
    max_accel_mps2
        Largest plausible acceleration of the train [m/s²]; a curvature implying more is an
        outlier, not acceleration.
    use_fault_marks
        Exclude probes marked faulty by step 3 (``False``: only the residual test rejects).
    max_bump_mm
        Longest plausible bump along the rail, ``|V|`` at the probe's crossing times its
        bump's duration [mm]; a longer one is no joint crossing (module docstring). 120 mm
        is 1.5× the longest joint bump (40 mm footprint + 40 mm joint); of 62 399 accepted
        fits in the standard, holdout and fresh-seed suites the longest with a right speed
        is 88 mm, the shortest with a wrong one 136 mm (a rail feature 0.1 m before a joint
        interleaves the probes' crossings: 272 km/h at 92 km/h).
    panel_lengths_m
        The line's panel lengths [m], from which each probe's lag is learned
        (:class:`~maglev_spd.shortstator.probe_model.ProbeTimingModel`).
    initial_lags_s
        Each probe's commissioned time offset [s] (``None``: none), the lag model's start.
    map_feed
        Each passage is named on the line's joint map as it is estimated
        (:meth:`set_joint_feed`), and the lag model learns from the map's distances
        (:class:`~maglev_spd.shortstator.probe_model.ProbeTimingModel`, step 5).

    Examples
    --------
    >>> LsqSpeedEstimator(residual_floor_mm=0.3).residual_floor_mm
    0.3

    References: beyond Tang et al. 2025 (paper B) §1.2.2 steps 4–5, which use one pair.
    """

    _used_word = "probes"

    def __init__(
        self,
        probe_offsets_mm: tuple[float, ...] = (0.0, 80.0, 160.0, 240.0),
        footprint_mm: float = 40.0,
        sample_rate_hz: float = 5000.0,
        off_mm: float = 1.5,
        max_group_s: float = 3.0,
        t0_s: float | None = None,
        residual_floor_mm: float = 0.5,
        residual_k: float = 5.0,
        max_accel_mps2: float = 2.0,
        use_fault_marks: bool = True,
        max_bump_mm: float = 120.0,
        panel_lengths_m: tuple[float, ...] = (),
        initial_lags_s: tuple[float, ...] | None = None,
        map_feed: bool = False,
    ) -> None:
        for name, val in (
            ("residual_floor_mm", residual_floor_mm),
            ("residual_k", residual_k),
            ("max_accel_mps2", max_accel_mps2),
            ("max_bump_mm", max_bump_mm),
        ):
            if not val > 0:
                raise InputError(f"{name}={val!r} must be > 0")
        self.residual_floor_mm = residual_floor_mm
        self.residual_k = residual_k
        self.max_accel_mps2 = max_accel_mps2
        self.use_fault_marks = use_fault_marks
        self.max_bump_mm = max_bump_mm
        self.panel_lengths_m = tuple(panel_lengths_m)
        self.timing = ProbeTimingModel(
            tuple(probe_offsets_mm),
            self.panel_lengths_m,
            sample_rate_hz,
            max_accel_mps2=max_accel_mps2,
            initial_lags_s=initial_lags_s,
            map_feed=map_feed,
        )
        self.map_feed = bool(map_feed)
        self._joint_feed: Callable[[float, float], float] | None = None
        super().__init__(probe_offsets_mm, footprint_mm, sample_rate_hz, off_mm, max_group_s, t0_s)
        self._designs = _line_designs(tuple(self._xl))
        #: why the passage being estimated has no speed, in words ("" = it has one)
        self._withheld = ""
        #: the caveat on its speed ("" = none)
        self._lag_note = ""

    def _substages(self) -> dict[str, Stage]:
        return {"timing": self.timing}

    def set_joint_feed(self, feed: Callable[[float, float], float] | None) -> None:
        """With ``map_feed``: ``feed(t_event, speed_mps)`` is called for every passage as it
        is estimated, in the order of the outputs, and returns the map position [m] of the
        passage's joint (NaN: not named); the lag model learns from it before the next
        passage (a map matcher run event by event gives the same positions as over a
        block, so the outputs do not depend on the blocks).

        Examples
        --------
        >>> est = LsqSpeedEstimator(map_feed=True)
        >>> est.set_joint_feed(lambda t, v: float("nan"))
        """
        if feed is not None and not self.map_feed:
            raise InputError("set_joint_feed needs map_feed=True")
        self._joint_feed = feed

    def _extra_state(self) -> dict[str, np.ndarray]:
        # running mean square of accepted studentized residuals [mm²]
        return {"res_ms": np.full(1, (self.residual_floor_mm / self.residual_k) ** 2)}

    def _tol_mm(self) -> float:
        return max(
            self.residual_floor_mm, self.residual_k * math.sqrt(float(self._state["res_ms"][0]))
        )

    def _estimate(
        self, g: Group, have: list[int], reason: dict[int, int], direction: int
    ) -> tuple[float, float, list[int], str, str | None, float]:
        raw = [row[0] for row in g]
        usable = [
            math.isfinite(t) and reason.get(j, 0) in (0, 7, SET_ASIDE) for j, t in enumerate(raw)
        ]
        # the crossing times without the probes' learned lags (module docstring)
        g = [[t, *row[1:]] for t, row in zip(self.timing.correct(raw), g, strict=True)]
        out = self._estimate_corrected(g, have, reason, direction)
        timed = math.isfinite(out[0])
        if timed:
            self.timing.process(np.array(raw), np.array(usable), np.array(out[0]))
        if self._joint_feed is not None:
            joint_m = self._joint_feed(out[1], out[0])
            if timed:
                self.timing.locate(joint_m)
        return out

    def _estimate_corrected(
        self, g: Group, have: list[int], reason: dict[int, int], direction: int
    ) -> tuple[float, float, list[int], str, str | None, float]:
        t_first = min(g[j][0] for j in have)
        if not self.use_fault_marks:
            for j in have:
                reason.pop(j, None)
        used = [j for j in have if j not in reason]
        tol = self._tol_mm()
        self._withheld = ""
        self._lag_note = ""
        while direction != 0 and len(used) >= 2:
            fit = self._fit(g, used, reason, tol)
            if fit is None:
                break
            longest, bump_mm = self._longest_implausible_bump(g, fit)
            if longest < 0:
                return self._result(fit)
            # that probe's "crossing" is no joint's (module docstring): without it, again
            reason[longest] = BUMP_TOO_LONG
            used = [j for j in fit.used if j != longest]
            label = "-".join(str(j + 1) for j in sorted(fit.used))
            self._withheld = (
                f"probes {label}: bump {bump_mm / 1000.0:.1f} m at {fit.speed * 3.6:.0f} km/h"
            )
        return math.nan, t_first, [], "", None, math.nan

    def _fit(self, g: Group, used: list[int], reason: dict[int, int], tol: float) -> _Fit | None:
        """The residual-tested fit over ``used`` (module docstring, steps 1–3; ``used`` and
        ``reason`` lose and gain the probes rejected as inconsistent), or ``None`` (alarm)."""
        # decisions in plain floats (numpy scalars cost ~1 µs an operation), in the order of
        # operations of the numpy expressions they replace (the same bits)
        nan = math.nan
        rule = "ok"
        self._lag_note = ""
        first = list(used)  # the probes before any is rejected (the lags' fallback)
        while True:
            tt = [g[j][0] for j in used]
            design = self._designs[tuple(used)]
            alpha, beta, r1 = _line_fit(design, tt)
            if beta == 0:
                return None
            speed = 1.0 / beta
            n = len(used)
            status = "degraded" if reason else rule
            if n == 2:
                return _Fit(alpha, speed, used, status, nan, None)
            if _max_studentized(r1, design[3], abs(speed)) <= tol:
                return _Fit(alpha, speed, used, status, nan, [r * speed for r in r1])
            if n >= 4:
                x = self._x[used]
                ca, ra, ha = _accel_fit(x, np.array(tt))
                ta, va, aa = ca.tolist()
                if (
                    math.isfinite(va)
                    and _max_studentized(ra.tolist(), ha.tolist(), 1.0) <= tol
                    and abs(aa) <= self.max_accel_mps2
                ):
                    return _Fit(ta, va, used, status, aa, ra.tolist())
                # the probe whose removal leaves the most consistent line (smallest
                # residual sum of squares of the others: the externally studentized choice)
                rss = []
                for i in range(n):
                    rest = used[:i] + used[i + 1 :]
                    ri = _line_fit(self._designs[tuple(rest)], tt[:i] + tt[i + 1 :])[2]
                    rss.append(np_sum([r * r for r in ri]))
                worst = min(range(n), key=rss.__getitem__)  # the first smallest, as argmin
                reason[used[worst]] = self._rejection_code(tt, used, worst, tol)
                used.pop(worst)
                continue
            # three probes, not on a line: the exact quadratic if its acceleration is plausible
            ca, _, _ = _accel_fit(self._x[used], np.array(tt))
            ta, va, aa = ca.tolist()
            if math.isfinite(va) and abs(aa) <= self.max_accel_mps2:
                if va * speed > 0.0:
                    return _Fit(ta, va, used, "degraded (acceleration unchecked)", aa, None)
                # the quadratic reaches probe 1 only through a standstill: these probes
                # crossed after the train stood (probe 1 before it, in another passage),
                # and no constant acceleration spans the stop
                label = "-".join(str(j + 1) for j in sorted(used))
                self._withheld = (
                    f"probes {label} crossed {min(tt) - ta:.1f} s after probe 1's "
                    f"extrapolated crossing, on the far side of a standstill"
                )
                return None
            lagged = self._lag_bound_fit(g, first, reason)
            if lagged is not None:
                return lagged
            for j in used:
                reason.setdefault(j, 7)
            return None

    def _lag_bound_fit(self, g: Group, used: list[int], reason: dict[int, int]) -> _Fit | None:
        """The line through every probe of ``used`` when no consistent fit is left, if its
        residuals are within what the timing noise and the lags not yet learned allow
        (else ``None``: the passage alarms).

        With each probe's crossing off its lag estimate by up to ``B``
        (:meth:`~maglev_spd.shortstator.probe_model.ProbeTimingModel.lag_bound_s`), the
        residual of probe ``j`` is ``Σ_i (I − H)_ji δ_i``, at most ``B·Σ_i |(I − H)_ji|``
        (``H`` the line's hat matrix); the noise adds ``tol·√(1 − h_j)`` (in quadrature).
        The line through all probes is then the speed least biased by the lags (the
        widest lever): ``β`` moves by at most ``B·Σ|x_i − x̄|/Sxx``, the speed by ``v²``
        times that, which the status states (``degraded: speed within ±… km/h (lags not
        yet learned)``). The probes left out on the way are used again: none is shown to
        be faulty."""
        if len(used) < 3:
            return None
        tt = [g[j][0] for j in used]
        design = self._designs[tuple(used)]
        alpha, beta, r1 = _line_fit(design, tt)
        if beta == 0:
            return None
        speed = 1.0 / beta
        bound_s = self.timing.lag_bound_s()
        tol_s = self._tol_mm() / (abs(speed) * 1000.0)
        x = [self._xl[j] for j in used]
        n = len(x)
        xm = sum(x) / n
        sxx = sum((v - xm) * (v - xm) for v in x)
        for j, (rj, hj) in enumerate(zip(r1, design[3], strict=True)):
            ih = [(1.0 if i == j else 0.0) - (1.0 / n + (x[j] - xm) * (v - xm) / sxx)
                  for i, v in enumerate(x)]  # fmt: skip
            room = math.hypot(tol_s * math.sqrt(max(1.0 - hj, 0.0)), bound_s * sum(map(abs, ih)))
            if not abs(rj) <= room:
                return None
        for j in used:
            if reason.get(j) in (7, SET_ASIDE):
                del reason[j]
        dv = speed * speed * bound_s * sum(abs(v - xm) for v in x) / sxx
        self._lag_note = (
            f"speed within ±{dv * 3.6:.2f} km/h (lags not yet learned, ±{bound_s * 1e6:.0f} µs)"
        )
        status = "degraded" if reason else "ok"
        return _Fit(alpha, speed, list(used), status, math.nan, [r * speed for r in r1])

    def _speed_note(self) -> str:
        return self._lag_note

    def _rejection_code(self, tt: list[float], used: list[int], worst: int, tol: float) -> int:
        """Why probe ``used[worst]`` is left out of the fit (its crossing time ``tt[worst]``):
        ``SET_ASIDE`` when its offset from the line through the others is no more than the
        timing noise and the lags not yet learned allow, else 7 (inconsistent).

        The line through the others predicts its crossing as ``Σ w_i t_i`` (``w_i`` the
        prediction weights at its place, ``Σ w_i = 1``). A crossing off its lag estimate by
        up to ``B`` (:meth:`~maglev_spd.shortstator.probe_model.ProbeTimingModel.lag_bound_s`)
        on every probe moves the offset by up to ``B·(1 + Σ|w_i|)``, the timing noise by
        ``tol·√(1 + Σ w_i²)`` along the rail: within both (in quadrature), the probe is not
        shown to be faulty. Only the words change: the probe is left out of the fit either
        way, the speed is the same."""
        rest = used[:worst] + used[worst + 1 :]
        alpha, beta, _ = _line_fit(self._designs[tuple(rest)], tt[:worst] + tt[worst + 1 :])
        if beta == 0:
            return 7
        x = self._xl
        xw = x[used[worst]]
        xr = [x[j] for j in rest]
        xm = sum(xr) / len(xr)
        sxx = sum((v - xm) * (v - xm) for v in xr)
        w = [1.0 / len(xr) + (xw - xm) * (v - xm) / sxx for v in xr]
        speed = abs(1.0 / beta)
        off_mm = abs(tt[worst] - (alpha + beta * xw)) * speed * 1000.0
        noise_mm = tol * math.sqrt(1.0 + sum(v * v for v in w))
        lag_mm = speed * self.timing.lag_bound_s() * (1.0 + sum(abs(v) for v in w)) * 1000.0
        return SET_ASIDE if off_mm <= math.hypot(noise_mm, lag_mm) else 7

    def _longest_implausible_bump(self, g: Group, fit: _Fit) -> tuple[int, float]:
        """The probe of ``fit`` whose bump, ``|V|`` at its crossing (with the fit's
        acceleration, when fitted) times its duration, is the longest along the rail, and
        that length [mm], if it is above ``max_bump_mm``; else (−1, ``max_bump_mm``)."""
        longest, length_mm = -1, self.max_bump_mm
        for j in fit.used:
            v = fit.speed
            if math.isfinite(fit.accel_mps2):
                v += fit.accel_mps2 * (g[j][0] - fit.t_event)
            bump_mm = abs(v) * g[j][4] * 1000.0
            if bump_mm > length_mm:
                longest, length_mm = j, bump_mm
        return longest, length_mm

    def _result(self, fit: _Fit) -> tuple[float, float, list[int], str, str | None, float]:
        """The estimate of an accepted fit: ``t_event`` when probe 1 was over the joint
        (x = 0), the speed there; its residuals [m] feed the running residual RMS."""
        res_m = fit.res_m
        if res_m is not None and len(res_m) > 2:
            # running RMS of the accepted residuals (dof-corrected) [mm²], weight 1/20
            ms = np_sum([(r * 1000.0) * (r * 1000.0) for r in res_m]) / (len(res_m) - 2)
            res_ms = self._state["res_ms"]
            res_ms[0] = float(res_ms[0]) + 0.05 * (ms - float(res_ms[0]))
        used = sorted(fit.used)
        label = "-".join(str(j + 1) for j in used)
        return fit.speed, fit.t_event, used, label, fit.rule, fit.accel_mps2

    def _alarm_status(self, reason: dict[int, int], direction: int) -> str:
        """A passage whose speed is withheld (a bump too long for it, or a fit through a
        standstill) says why, probe by probe; other alarms as the baseline."""
        if self._withheld:
            return f"fault: {fault_words(reason)}; speed withheld ({self._withheld})"
        return super()._alarm_status(reason, direction)


class _Fit(NamedTuple):
    """A fit accepted by the residual test, before the bump-length check."""

    t_event: float  # when probe 1 was over the joint [s]
    speed: float  # speed then [m/s]
    used: list[int]  # probes fitted (0-based, physical)
    rule: str  # status word: ok / degraded / degraded (acceleration unchecked)
    accel_mps2: float  # fitted acceleration (NaN: constant speed)
    res_m: list[float] | None  # residuals along the rail [m] (None: none to judge)


def _max_studentized(res: list[float], lev: list[float], scale: float) -> float:
    """Largest studentized residual along the rail [mm], ``|r|·scale·1000 / √(1 − h)``
    (``scale`` = |V| for residuals in seconds, 1 in metres; ``1 − h`` floored at 1e-12: an
    exactly fitted point has ``h = 1``); NaN if any is NaN, as ``np.max``."""
    stud = [
        abs(r) * scale * 1000.0 / math.sqrt(max(1.0 - h, 1e-12))
        for r, h in zip(res, lev, strict=True)
    ]
    return math.nan if any(map(math.isnan, stud)) else max(stud)
