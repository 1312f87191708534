"""Seeded simulator of the two long-stator positioning sensors (design.md §4, paper A §1–2).

The simulator models the sensor at the coil level and lets the gap behaviour *emerge*:

1. **Motion.** A scenario (:data:`SCENARIOS`) gives a piecewise-constant-acceleration travel
   profile; sensor 1's reference point is at ``x(t)``, sensor 2 at ``x(t) - 3τ``.
2. **Stator.** Iron fraction ``ι(v)`` is 1 along a stator section and 0 over a large joint gap,
   with a cosine fringe of half-width equal to the suspension gap ``g`` at each gap edge. The
   tooth-slot permeance along the iron is ``1 + m(g)·sin(2πv/τ) + m₃·sin(6πv/τ)``.
3. **Coils.** Each channel (``s`` ∝ sin, ``c`` ∝ cos) is ``coil_count`` differential coil pairs at
   pitch τ; a pair is a ``+`` coil at ``u`` and a ``−`` coil at ``u + τ/2`` (the ``c`` pairs are
   shifted by τ/4). A coil reads ``b_air + b(g)·⟨ι·permeance⟩_w``, the average over its window of
   width ``w``. Over iron the pair cancels the DC term; a pair straddling a gap edge does not,
   and pairs over the gap lose their modulation — so fading amplitude, a gradual stall of
   the phase and the lost tooth-slot count all follow from the geometry. End faces
   (``distortion``): the solid end plates and end-winding loops at each gap edge, a 2–6 mm
   strip on the gap side, shield a coil whose window touches them, so its reading drops
   sharply by 2–3 × b(g0) and the phase jumps by ~10–24° within two samples (the size is set
   by the tooth-slot phase at which the first coil meets the face; one coil moves only one
   channel, so 20° is not reached at every gap).
4. **Electronics.** Amplitude demodulation with a first-order lag, electronic offsets, additive
   noise, EMI impulses, 12-bit ADC; then the sensor's own nominal calibration (gain and zero
   offset for the nominal suspension gap), ``phase = 60·atan2(s, c)/2π mod 60`` and a
   quadrature (×4) edge counter on two hysteresis comparators whose period count steps at the
   ``s`` comparator's edge — slightly off the phase wrap, which gives the ~60° spikes of
   paper A §2 in ``60·n + phase``.

Truth columns give the ideal phase and the unwrapped count of sensor 1, the speed, EMI hits,
and per sensor ``truth_s{i}_valid``, which says where that sensor is *actually* affected by a
gap. It comes from a second, noise-free pass of the same sensor (same sensor model, motion and
suspension gap; no channel noise, no EMI, no ADC quantisation): a sample is invalid where

* that noise-free phase differs from the ideal phase by more than 2°, or
* its count differs from the settled count of the surrounding healthy stretch (a count lost
  at a gap persists, so after the gap the new count is the settled one), ignoring samples
  within 4° of a period edge, where count and phase edges are misaligned by design, or
* any part of the sensor's footprint is over the gap itself,

and the invalid runs are then widened by 10 mm of travel on both sides.

Sensor families (:meth:`SensorModel.random`): the default ``compact`` sensor (one differential
pair per channel, footprint 77–90 mm) with the default 129 mm gap leaves about 19 mm or more
of travel between sensor 1 leaving its affected zone and sensor 2 entering it (paper A
Fig. 12: the sensors are distorted one after another), and loses 1 count per crossing
(forward; gains 1 in reverse), occasionally 2. The ``long`` family (2–3 pairs, 176–297 mm)
is the hard case: both sensors' zones overlap at every gap.

References
----------
He, Long, Xue, "Switching Algorithm for Maglev Train Double-Modular Redundant Positioning
Sensors", Sensors 12 (2012), §1–2 (signals, count loss at large joint gaps, Eq. 1) and §6.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from scipy.signal import lfilter

from maglev_spd.config import LineConfig, VehicleConfig, to_toml_text
from maglev_spd.errors import InputError
from maglev_spd.recording import Recording

__all__ = [
    "DISTORTIONS",
    "NOISE_LEVELS",
    "SCENARIOS",
    "SENSOR_FAMILIES",
    "NoiseLevel",
    "PairImperfections",
    "SensorModel",
    "simulate_longstator",
    "write_longstator",
]

SCENARIOS: tuple[str, ...] = (
    "constant",
    "accelerate",
    "brake-to-stop",
    "stop-in-gap",
    "reverse",
    "stop-and-go",
)
NOISE_LEVELS: tuple[str, ...] = ("low", "nominal", "high")
DISTORTIONS: tuple[str, ...] = ("gradual", "abrupt", "mixed")

# Stator and magnetic circuit (relative units: b(g0) = 1 for the iron term of one coil).
_NOMINAL_GAP_MM = 10.0  # suspension gap the sensor is calibrated at [mm]
_GAP_RANGE_MM = (8.0, 12.0)  # suspension gap stays within this band [mm]
_MAX_MODULATION = 0.95  # tooth-slot modulation depth is capped here at small gaps [-]
# Modulation depth ranges drawn per coil-pair count. With several pairs, deeper modulation lets
# the pairs still over iron keep counting while a gap is under the sensor; these ranges give
# the single lost count per crossing that paper A §2 reports (shallower: 2, deeper: 0). A
# single pair has no neighbour to keep counting: its loss follows from the gap length alone.
_DEPTH_RANGE: dict[int, tuple[float, float]] = {1: (0.6, 0.85), 2: (0.75, 0.85), 3: (0.42, 0.50)}
SENSOR_FAMILIES: tuple[str, ...] = ("compact", "long")
# Coil window of the random sensor families, as a fraction of τ.
_COMPACT_WIDTH = (0.15, 0.30)
_LONG_WIDTH = (0.3, 0.7)
_THIRD_HARMONIC = 0.04  # 3rd harmonic of the tooth-slot permeance [-]
_AIR_LEVEL = 0.35  # coil reading with no iron in front, relative to b(g0) [-]
_FRINGE_PER_GAP = 1.0  # fringe half-width at a gap edge per mm of suspension gap [-]
_INFLUENCE_MARGIN_MM = _GAP_RANGE_MM[1] * _FRINGE_PER_GAP + 3.0  # zone beyond a gap edge [mm]
_ADC_BITS = 12
_ADC_FULL_SCALE = 2.5  # ADC range ±2.5 × nominal channel amplitude [-]
_QUAD_NODES = 8  # Gauss-Legendre nodes per coil window
_VALID_PHASE_TOL_DEG = 2.0  # truth_valid: noise-free phase error tolerance [deg]
_VALID_EDGE_GUARD_DEG = 4.0  # truth_valid: count ignored this close to a period edge [deg]
_VALID_DILATION_MM = 10.0  # truth_valid: affected zone widened by this much travel [mm]
# End faces of a large joint gap (end plates of the laminated packs, the joint steel): the
# solid, non-laminated steel carries eddy currents at the carrier frequency and shields a
# coil whose window reaches it, so that coil's reading drops sharply by ``E`` (relative to
# b(g0)). Each face is a strip of ``L`` mm on the gap side of the gap edge (the end plate and
# the end-winding cable loops stand out of the pack into the gap).
_END_FACE_DROP = (2.0, 3.0)  # "abrupt" end-face drop E per face, uniform [-]
_END_FACE_LENGTH_MM = (2.0, 6.0)  # end-face strip length L per face, uniform [mm]
_MIXED_ABRUPT_P = 0.5  # "mixed": probability that a gap has abrupt end faces [-]
_TAIL_S = 0.4  # run continues this long after the last sensor leaves the gap zone [s]
_MAX_SAMPLES = 2_000_000


@dataclass(frozen=True)
class NoiseLevel:
    """Disturbance intensities of one :data:`NOISE_LEVELS` entry.

    Parameters
    ----------
    channel_noise
        Standard deviation of additive white noise on each demodulated channel, relative to
        the nominal channel amplitude [-].
    emi_rate_hz
        Mean rate of EMI impulses (Poisson) over both sensors [1/s].
    vibration_mm
        Amplitude scale of the suspension-gap vibration [mm].
    """

    channel_noise: float
    emi_rate_hz: float
    vibration_mm: float


_NOISE: dict[str, NoiseLevel] = {
    "low": NoiseLevel(channel_noise=0.003, emi_rate_hz=0.2, vibration_mm=0.1),
    "nominal": NoiseLevel(channel_noise=0.008, emi_rate_hz=1.0, vibration_mm=0.2),
    "high": NoiseLevel(channel_noise=0.02, emi_rate_hz=4.0, vibration_mm=0.4),
}


def _pair(value: Any, name: str) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise InputError(
            f"SensorModel.{name} must be a pair (sensor 1, sensor 2), got {value!r}"
        ) from None
    return a, b


@dataclass(frozen=True)
class SensorModel:
    """Per-run variations of the two positioning sensors (paper A §1).

    Geometry is shared by both sensors; the electrical imperfections are pairs
    ``(sensor 1, sensor 2)`` so that the two sensors differ slightly.

    Parameters
    ----------
    coil_count
        Differential coil pairs per channel, at pitch τ along the stator [-].
    modulation_depth
        Tooth-slot modulation depth ``m`` of a coil's inductance at the nominal suspension
        gap; it scales as ``sqrt(g0/g)`` with the gap ``g`` [-].
    footprint_mm
        Sensor length along the stator, from the first coil window's start to the last coil
        window's end [mm]; the coil window width is ``footprint - ((coil_count-1) + 3/4)·τ``
        and must lie in ``[0.1τ, τ]``.
    gain_mismatch
        Relative gain of the ``s`` channel over the ``c`` channel minus 1 [-].
    offset_s, offset_c
        Electronic offsets of the demodulated channels, relative to nominal amplitude [-].
    pair_mismatch
        Gain imbalance of the ``−`` coil of each differential pair (leaks DC) [-].
    quadrature_error_deg
        Displacement of the ``c`` coils from a quarter period, in degrees of the 360° coil
        cycle [deg].
    demod_lag_s
        Time constant of the first-order amplitude-demodulator low-pass [s].
    hysteresis
        Half-width of the edge comparators' hysteresis band, relative to nominal amplitude [-].
    edge_offset
        Offset of the ``s`` comparator (count edge) from zero, relative to nominal amplitude:
        shifts the count edge away from the phase wrap [-].

    Examples
    --------
    >>> m = SensorModel.random(np.random.default_rng(1))
    >>> m.coil_count == 1 and 75.0 <= m.footprint_mm <= 91.0
    True
    >>> SensorModel.random(np.random.default_rng(1), family="long").coil_count in (2, 3)
    True
    >>> SensorModel.ideal().gain_mismatch
    (0.0, 0.0)
    """

    coil_count: int = 2
    modulation_depth: float = 0.8
    footprint_mm: float = 193.5
    gain_mismatch: tuple[float, float] = (0.0, 0.0)
    offset_s: tuple[float, float] = (0.0, 0.0)
    offset_c: tuple[float, float] = (0.0, 0.0)
    pair_mismatch: tuple[float, float] = (0.0, 0.0)
    quadrature_error_deg: tuple[float, float] = (0.0, 0.0)
    demod_lag_s: tuple[float, float] = (1e-4, 1e-4)
    hysteresis: tuple[float, float] = (0.06, 0.06)
    edge_offset: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        if not isinstance(self.coil_count, int | np.integer) or not 1 <= self.coil_count <= 8:
            raise InputError(
                f"SensorModel.coil_count must be an integer in 1..8, got {self.coil_count!r}"
            )
        if not 0.05 <= float(self.modulation_depth) <= _MAX_MODULATION:
            raise InputError(
                f"SensorModel.modulation_depth must be in [0.05, {_MAX_MODULATION}],"
                f" got {self.modulation_depth!r}"
            )
        if not 20.0 <= float(self.footprint_mm) <= 1000.0:
            raise InputError(
                f"SensorModel.footprint_mm must be in [20, 1000] mm, got {self.footprint_mm!r}"
            )
        limits = {
            "gain_mismatch": (-0.3, 0.3),
            "offset_s": (-0.3, 0.3),
            "offset_c": (-0.3, 0.3),
            "pair_mismatch": (-0.2, 0.2),
            "quadrature_error_deg": (-20.0, 20.0),
            "demod_lag_s": (0.0, 0.01),
            "hysteresis": (0.0, 0.5),
            "edge_offset": (-0.5, 0.5),
        }
        for name, (lo, hi) in limits.items():
            value = _pair(getattr(self, name), name)
            for v in value:
                if not lo <= v <= hi:
                    raise InputError(
                        f"SensorModel.{name} = {value!r}: each value must be in [{lo}, {hi}]"
                    )
            object.__setattr__(self, name, value)

    def coil_width_mm(self, tooth_slot_period_mm: float) -> float:
        """Width of one coil window [mm] for a tooth-slot period τ [mm]."""
        return float(self.footprint_mm) - (self.coil_count - 0.25) * tooth_slot_period_mm

    @classmethod
    def ideal(cls, tooth_slot_period_mm: float = 86.0, coil_count: int = 2) -> SensorModel:
        """A sensor without mismatch (coil windows τ/2 wide, 0.1 ms lag, 6 % hysteresis)."""
        depth = _DEPTH_RANGE[min(max(int(coil_count), 1), 3)][0]
        return cls(
            coil_count=coil_count,
            modulation_depth=depth,
            footprint_mm=(coil_count + 0.25) * tooth_slot_period_mm,
        )

    @classmethod
    def random(
        cls, rng: np.random.Generator, tooth_slot_period_mm: float = 86.0, family: str = "compact"
    ) -> SensorModel:
        """Draw a plausible sensor pair.

        ``family="compact"`` (default) is the minimal quadrature sensor: one differential
        coil pair per channel, coil window 0.15–0.30 τ (footprint 3τ/4 + window = 77–90 mm
        at τ = 86 mm), modulation depth 0.6–0.85. Its distortion zone (the gap, plus the
        footprint, plus the fringe) is shorter than the 3τ sensor spacing minus the default
        gap, so at a large joint gap the two sensors are distorted one after another and
        never both at once — paper A Fig. 12, the condition for switching.

        ``family="long"`` is the hard case: 2–3 coil pairs per channel, modulation depth
        0.75–0.85 (2 pairs) or 0.42–0.50 (3 pairs), coil window 0.3–0.7 τ (footprint
        176–297 mm). Gap plus footprint exceeds the sensor spacing, so both sensors' zones
        overlap and for part of every crossing no healthy sensor exists.

        Both families: gain mismatch ±3 %, offsets ±3 %, pair imbalance ±2 %, quadrature
        error ±3°, demodulator lag 30–200 µs, hysteresis 3–12 %, count-edge offset ±6 % of
        the nominal amplitude; sensor 2 differs from sensor 1 by a few per cent of each.
        """
        if family not in SENSOR_FAMILIES:
            raise InputError(
                f"family={family!r} is not known (expected one of: {', '.join(SENSOR_FAMILIES)})"
            )
        tau = tooth_slot_period_mm
        if family == "compact":
            coil_count = 1
            width = rng.uniform(*_COMPACT_WIDTH) * tau
        else:
            coil_count = int(rng.integers(2, 4))
            width = rng.uniform(*_LONG_WIDTH) * tau
        depth = rng.uniform(*_DEPTH_RANGE[coil_count])

        def two(lo: float, hi: float, spread: float) -> tuple[float, float]:
            base = rng.uniform(lo, hi)
            a, b = base + spread * rng.standard_normal(2)
            return float(np.clip(a, lo, hi)), float(np.clip(b, lo, hi))

        return cls(
            coil_count=coil_count,
            modulation_depth=float(depth),
            footprint_mm=float((coil_count - 0.25) * tau + width),
            gain_mismatch=two(-0.03, 0.03, 0.005),
            offset_s=two(-0.03, 0.03, 0.005),
            offset_c=two(-0.03, 0.03, 0.005),
            pair_mismatch=two(-0.02, 0.02, 0.003),
            quadrature_error_deg=two(-3.0, 3.0, 0.5),
            demod_lag_s=two(3e-5, 2e-4, 1e-5),
            hysteresis=two(0.03, 0.12, 0.005),
            edge_offset=two(-0.06, 0.06, 0.01),
        )


@dataclass(frozen=True)
class PairImperfections:
    """What a real sensor pair does not guarantee, and the switcher must learn.

    Parameters
    ----------
    pair_offset_mm
        Mounting error of sensor 2 along the stator: it sits this much farther behind
        sensor 1 than ``sensor_spacing_periods`` τ [mm] (1° of phase = τ/60 = 1.43 mm).
    phase_zero_deg
        Each sensor's phase-zero calibration error: added to its reported phase, so its
        phase wrap sits this far from its count edge [deg].
    register_lag_samples
        Samples by which each sensor's count register lags its phase register [samples].
    start_time_s
        ``t`` of the first sample [s] (a recording cut from a longer log).
    count_edge_deg
        Where each sensor's count edge sits off its reported phase wrap, before the
        comparators' hysteresis [deg]: the edge counter's comparators see the channels
        rotated by this angle against the phase computation (their own alignment,
        calibrated apart from the phase zero). None: the comparators are aligned with the
        uncalibrated phase, so the count edge sits ``phase_zero_deg`` off the reported wrap.

    Examples
    --------
    >>> p = PairImperfections.random(np.random.default_rng(2))
    >>> abs(p.pair_offset_mm) <= 20.0 and all(0 <= k <= 3 for k in p.register_lag_samples)
    True
    >>> all(abs(e) <= 6.0 for e in p.count_edge_deg)
    True
    """

    pair_offset_mm: float = 0.0
    phase_zero_deg: tuple[float, float] = (0.0, 0.0)
    register_lag_samples: tuple[int, int] = (0, 0)
    start_time_s: float = 0.0
    count_edge_deg: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        if not -30.0 <= self.pair_offset_mm <= 30.0:
            raise InputError(f"pair_offset_mm={self.pair_offset_mm}: must be in [-30, 30] mm")
        if any(not -10.0 <= z <= 10.0 for z in self.phase_zero_deg):
            raise InputError(f"phase_zero_deg={self.phase_zero_deg}: each in [-10, 10] deg")
        if any(not 0 <= k <= 10 for k in self.register_lag_samples):
            raise InputError(
                f"register_lag_samples={self.register_lag_samples}: each in 0..10 samples"
            )
        if not (math.isfinite(self.start_time_s) and self.start_time_s >= 0.0):
            raise InputError(f"start_time_s={self.start_time_s}: must be finite and >= 0 s")
        if self.count_edge_deg is not None and any(
            not -15.0 <= e <= 15.0 for e in self.count_edge_deg
        ):
            raise InputError(f"count_edge_deg={self.count_edge_deg}: each in [-15, 15] deg")

    def comparator_rotation_rad(self, sensor: int) -> float:
        """The angle [rad of the 360° coil cycle] by which sensor ``sensor`` (0-based)'s
        edge comparators see their channels rotated, so that its count edge sits
        ``count_edge_deg`` off the reported phase wrap (the reported phase is the coil
        angle / 6 plus ``phase_zero_deg``); 0 when ``count_edge_deg`` is None."""
        if self.count_edge_deg is None:
            return 0.0
        return math.radians(6.0 * (self.count_edge_deg[sensor] - self.phase_zero_deg[sensor]))

    @classmethod
    def random(cls, rng: np.random.Generator) -> PairImperfections:
        """Draw a pair: offset ±20 mm, phase zeros ±3°, register lags 0–3 samples, start
        time 0–10,000 s, count edges ±6° off the reported phase wrap; each sensor's drawn
        on its own.

        The count edges come from a child generator (``rng.spawn``), which leaves ``rng``'s
        own stream where it was: what a caller draws from ``rng`` afterwards does not
        depend on them."""
        edge_rng = rng.spawn(1)[0]
        return cls(
            pair_offset_mm=float(rng.uniform(-20.0, 20.0)),
            phase_zero_deg=(float(rng.uniform(-3.0, 3.0)), float(rng.uniform(-3.0, 3.0))),
            register_lag_samples=(int(rng.integers(0, 4)), int(rng.integers(0, 4))),
            start_time_s=float(np.round(rng.uniform(0.0, 1e4), 3)),
            count_edge_deg=(
                float(edge_rng.uniform(-6.0, 6.0)),
                float(edge_rng.uniform(-6.0, 6.0)),
            ),
        )


# --------------------------------------------------------------------------- motion


@dataclass
class _Plan:
    """Travel profile: ``x(t) = x0_m + direction·d(t)``, d from constant-acceleration segments."""

    x0_m: float
    direction: int
    v0_mps: float
    segments: list[tuple[float, float]]  # (duration_s, accel_mps2); last one may be inf
    duration_s: float
    info: dict[str, float] = field(default_factory=dict)

    def _starts(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        t0, d0, v0, acc = [0.0], [0.0], [self.v0_mps], []
        for dur, a in self.segments:
            acc.append(a)
            if math.isinf(dur):
                break
            v_end = max(0.0, v0[-1] + a * dur)
            d0.append(d0[-1] + v0[-1] * dur + 0.5 * a * dur * dur)
            t0.append(t0[-1] + dur)
            v0.append(v_end)
        n = len(acc)
        return np.array(t0[:n]), np.array(d0[:n]), np.array(v0[:n]), np.array(acc)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position of sensor 1 [m] and signed speed [m/s] at times ``t`` [s]."""
        t0, d0, v0, acc = self._starts()
        k = np.clip(np.searchsorted(t0, t, side="right") - 1, 0, len(t0) - 1)
        dt = t - t0[k]
        speed = np.maximum(v0[k] + acc[k] * dt, 0.0)
        dist = d0[k] + v0[k] * dt + 0.5 * acc[k] * dt * dt
        return self.x0_m + self.direction * dist, self.direction * speed

    def time_to_travel(self, distance_m: float) -> float:
        """First time [s] at which the travelled distance reaches ``distance_m``."""
        t0, d0, v0, acc = self._starts()
        for i in range(len(t0)):
            rem = distance_m - d0[i]
            end = t0[i + 1] if i + 1 < len(t0) else math.inf
            v, a = v0[i], acc[i]
            if a == 0.0:
                dt = rem / v if v > 0 else math.inf
            else:
                disc = v * v + 2.0 * a * rem
                dt = (-v + math.sqrt(disc)) / a if disc >= 0 else math.inf
            if dt <= end - t0[i]:
                return float(t0[i] + max(dt, 0.0))
        return math.inf


@dataclass(frozen=True)
class _Geometry:
    """Coil layout of one sensor relative to its reference point [m]."""

    tau_m: float
    spacing_m: float
    width_m: float
    s_plus: np.ndarray
    s_minus: np.ndarray
    c_plus: np.ndarray
    c_minus: np.ndarray

    @property
    def front_m(self) -> float:
        return float(self.c_minus.max() + self.width_m / 2)

    @property
    def back_m(self) -> float:
        return float(self.s_plus.min() - self.width_m / 2)

    def invalid_x1(
        self, gap_start_m: float, gap_length_m: float, sensor: int
    ) -> tuple[float, float]:
        """Interval of sensor-1 positions [m] in which ``sensor`` overlaps the gap zone."""
        margin = _INFLUENCE_MARGIN_MM * 1e-3
        shift = 0.0 if sensor == 1 else self.spacing_m
        lo = gap_start_m - margin - self.front_m + shift
        hi = gap_start_m + gap_length_m + margin - self.back_m + shift
        return lo, hi


def _geometry(
    sensor: SensorModel, tau_m: float, spacing_m: float, quad_err_rad: float
) -> _Geometry:
    width_m = sensor.coil_width_mm(tau_m * 1e3) * 1e-3
    base = np.arange(sensor.coil_count) * tau_m
    shift_c = tau_m / 4 + quad_err_rad / (2 * np.pi) * tau_m
    return _Geometry(
        tau_m=tau_m,
        spacing_m=spacing_m,
        width_m=width_m,
        s_plus=base,
        s_minus=base + tau_m / 2,
        c_plus=base + shift_c,
        c_minus=base + shift_c + tau_m / 2,
    )


def _anchor_gaps(line: LineConfig) -> list[float]:
    """Gap starts [m] the scenarios are placed at (grid anchors when the line has none)."""
    ls = line.longstator
    grid = [ls.first_gap_m + k * ls.gap_spacing_m for k in range(4)]
    if ls.gap_positions_m:
        explicit = sorted(ls.gap_positions_m)
        return explicit + [explicit[-1] + k * ls.gap_spacing_m for k in range(1, 4)]
    return grid


def _plan(
    scenario: str,
    rng: np.random.Generator,
    speed_kmh: float | None,
    geo: _Geometry,
    line: LineConfig,
) -> _Plan:
    """Travel profile of a scenario, placed around one (or two) gaps."""
    anchors = _anchor_gaps(line)
    k = int(rng.integers(1, 3)) if len(anchors) > 2 else 0
    gap_m = anchors[k]
    next_gap_m = anchors[k + 1]
    gap_len_m = line.longstator.gap_length_mm * 1e-3
    s1_lo, s1_hi = geo.invalid_x1(gap_m, gap_len_m, 1)
    s2_lo, s2_hi = geo.invalid_x1(gap_m, gap_len_m, 2)
    x_in, x_out = s1_lo, s2_hi  # sensor 1 first touched ... sensor 2 clear (forward)

    def speed(lo_kmh: float, hi_kmh: float) -> float:
        return (speed_kmh if speed_kmh is not None else rng.uniform(lo_kmh, hi_kmh)) / 3.6

    info = {"gap_m": gap_m}
    if scenario == "constant":
        v = speed(3.0, 20.0)
        x0 = x_in - v * rng.uniform(0.25, 0.5)
        plan = _Plan(x0, 1, v, [(math.inf, 0.0)], 0.0, info)
        end = plan.time_to_travel(x_out - x0)
    elif scenario == "accelerate":
        v_hi = speed(20.0, 20.0)
        v_lo = min(rng.uniform(0.5, 2.0) / 3.6, 0.5 * v_hi)
        a = rng.uniform(0.5, 1.0)
        x0 = x_in - rng.uniform(0.1, 0.4)
        plan = _Plan(x0, 1, v_lo, [((v_hi - v_lo) / a, a), (math.inf, 0.0)], 0.0, info)
        _, s2_hi_next = geo.invalid_x1(next_gap_m, gap_len_m, 2)
        info["next_gap_m"] = next_gap_m
        end = plan.time_to_travel(s2_hi_next - x0)
    elif scenario == "brake-to-stop":
        v = speed(8.0, 20.0)
        a = rng.uniform(0.6, 1.2)
        x_stop = x_out + rng.uniform(0.1, 0.8)
        lead_s = 0.3
        x0 = x_stop - v * v / (2 * a) - v * lead_s
        plan = _Plan(x0, 1, v, [(lead_s, 0.0), (v / a, -a), (math.inf, 0.0)], 0.0, info)
        end = lead_s + v / a + rng.uniform(0.3, 0.8) - _TAIL_S
    elif scenario in ("stop-in-gap", "stop-and-go"):
        v = speed(3.0, 10.0) if scenario == "stop-in-gap" else speed(3.0, 12.0)
        a = rng.uniform(0.5, 1.0)
        if scenario == "stop-in-gap":
            which = int(rng.integers(1, 3))
            # Stop where only sensor `which` overlaps the zone when possible.
            lo, hi = (s1_lo, min(s1_hi, s2_lo)) if which == 1 else (max(s2_lo, s1_hi), s2_hi)
            if hi - lo < 0.02:
                lo, hi = (s1_lo, s1_hi) if which == 1 else (s2_lo, s2_hi)
            x_stop = lo + (hi - lo) * rng.uniform(0.25, 0.75)
            info["stopped_sensor"] = which
        else:
            x_stop = x_in - rng.uniform(0.2, 1.0)
        dwell = rng.uniform(0.5, 2.0) if scenario == "stop-in-gap" else rng.uniform(0.5, 1.5)
        lead_s = 0.3
        x0 = x_stop - v * v / (2 * a) - v * lead_s
        segs = [(lead_s, 0.0), (v / a, -a), (dwell, 0.0), (v / a, a), (math.inf, 0.0)]
        plan = _Plan(x0, 1, v, segs, 0.0, info)
        info["stop_m"] = x_stop
        info["stop_start_s"] = lead_s + v / a
        info["stop_end_s"] = lead_s + v / a + dwell
        end = plan.time_to_travel(x_out - x0)
    elif scenario == "reverse":
        v = speed(3.0, 20.0)
        x0 = s2_hi + v * rng.uniform(0.25, 0.5)
        plan = _Plan(x0, -1, v, [(math.inf, 0.0)], 0.0, info)
        end = plan.time_to_travel(x0 - s1_lo)
    else:  # pragma: no cover - validated by the caller
        raise InputError(f"unknown scenario {scenario!r}")
    plan.duration_s = float(end + _TAIL_S)
    return plan


# --------------------------------------------------------------------------- physics


def _iron_fraction(
    v_m: np.ndarray, fringe_m: np.ndarray, gaps_m: list[float], gap_len_m: float
) -> np.ndarray:
    """Iron under position ``v_m``: 1 on a stator section, 0 over a gap, cosine fringe."""
    iron = np.ones_like(v_m)
    for g0 in gaps_m:
        g1 = g0 + gap_len_m
        near = (v_m > g0 - fringe_m) & (v_m < g1 + fringe_m)
        if not near.any():
            continue
        f = np.broadcast_to(fringe_m, v_m.shape)[near]
        vv = v_m[near]
        r_in = np.clip((vv - g0 + f) / (2 * f), 0.0, 1.0)
        r_out = np.clip((vv - g1 + f) / (2 * f), 0.0, 1.0)
        # smoothstep into and out of the gap; their product is the missing iron
        missing = (0.5 - 0.5 * np.cos(np.pi * r_in)) * (0.5 + 0.5 * np.cos(np.pi * r_out))
        iron[near] -= missing
    return iron


def _coil_reading(
    ref_m: np.ndarray,
    offsets_m: np.ndarray,
    width_m: float,
    tau_m: float,
    depth: float,
    gap_mm: np.ndarray,
    gaps_m: list[float],
    gap_len_m: float,
    faces: Sequence[tuple[float, float, float]] = (),
) -> np.ndarray:
    """Sum over coils at ``ref + offsets`` of ``b_air + b(g)·⟨ι·(1 + m sin + m₃ sin 3)⟩_w``.

    ``b(g) = g0/g`` (reluctance of the air gap) and ``m(g) = depth·sqrt(g0/g)``. Over a whole
    stator section the window average is analytic (sinc attenuation); where a coil window
    reaches a gap's fringe it is integrated numerically (Gauss-Legendre). A coil whose window
    touches an end-face strip ``(lo, hi, drop)`` of ``faces`` reads ``drop`` less.
    """
    ratio = _NOMINAL_GAP_MM / gap_mm
    m = np.minimum(depth * np.sqrt(ratio), _MAX_MODULATION)[:, None]
    centre = ref_m[:, None] + offsets_m[None, :]
    arg = 2 * np.pi * centre / tau_m
    x1, x3 = np.pi * width_m / tau_m, 3 * np.pi * width_m / tau_m
    window = (
        1.0
        + m * (math.sin(x1) / x1) * np.sin(arg)
        + (_THIRD_HARMONIC * (math.sin(x3) / x3) * np.sin(3 * arg))
    )
    fringe_max = _GAP_RANGE_MM[1] * 1e-3 * _FRINGE_PER_GAP
    near = np.zeros(centre.shape, dtype=bool)
    for g0 in gaps_m:
        near |= (centre > g0 - fringe_max - width_m / 2) & (
            centre < g0 + gap_len_m + fringe_max + width_m / 2
        )
    if near.any():
        rows, cols = np.nonzero(near)
        nodes, weights = np.polynomial.legendre.leggauss(_QUAD_NODES)
        pos = centre[rows, cols][:, None] + 0.5 * width_m * nodes[None, :]
        fringe = (gap_mm[rows] * 1e-3 * _FRINGE_PER_GAP)[:, None]
        iron = _iron_fraction(pos, fringe, gaps_m, gap_len_m)
        a = 2 * np.pi * pos / tau_m
        perm = 1.0 + m[rows] * np.sin(a) + _THIRD_HARMONIC * np.sin(3 * a)
        window[rows, cols] = (iron * perm) @ (0.5 * weights)
    reading = _AIR_LEVEL * offsets_m.size + (ratio[:, None] * window).sum(axis=1)
    for lo, hi, drop in faces:
        # sharp: the shielding sets in as soon as the window edge reaches the face strip
        touch = (centre + width_m / 2 > lo) & (centre - width_m / 2 < hi)
        reading -= drop * touch.sum(axis=1)
    return reading


def _end_faces(
    gaps_m: list[float], gap_len_m: float, distortion: str, rng: np.random.Generator
) -> list[tuple[float, float, float]]:
    """End-face strips ``(lo_m, hi_m, drop)`` of every gap for a :data:`DISTORTIONS` mode.

    Every gap draws the same numbers in every mode (so the modes differ only in which gaps
    get their end faces); ``gradual`` has none, ``abrupt`` all, ``mixed`` each gap with
    probability :data:`_MIXED_ABRUPT_P`.
    """
    faces = []
    for g0 in gaps_m:
        drops = rng.uniform(*_END_FACE_DROP, size=2)
        lengths = rng.uniform(*_END_FACE_LENGTH_MM, size=2) * 1e-3
        coin = rng.uniform()
        if distortion == "gradual" or (distortion == "mixed" and coin >= _MIXED_ABRUPT_P):
            continue
        g1 = g0 + gap_len_m
        faces.append((g0, g0 + lengths[0], float(drops[0])))
        faces.append((g1 - lengths[1], g1, float(drops[1])))
    return faces


def _nominal_amplitude(sensor: SensorModel, width_m: float, tau_m: float) -> float:
    """Channel amplitude over iron at the nominal gap (the sensor's calibration)."""
    x = np.pi * width_m / tau_m
    return 2.0 * sensor.modulation_depth * (math.sin(x) / x) * sensor.coil_count


def _demodulate(raw: np.ndarray, lag_s: float, dt_s: float) -> np.ndarray:
    """First-order low-pass, exact for a piecewise-linear input (first-order hold)."""
    if lag_s <= 0.0:
        return raw.copy()
    alpha = math.exp(-dt_s / lag_s)
    k = lag_s / dt_s * (1.0 - alpha)
    b = np.array([1.0 - k, k - alpha])
    a = np.array([1.0, -alpha])
    y, _ = lfilter(b, a, raw, zi=np.array([k * raw[0]]))
    return np.asarray(y)


@njit(cache=True)
def _quadrature_count(
    s: np.ndarray, c: np.ndarray, hyst: float, offset_s: float, a0: int, b0: int, n0: int
) -> np.ndarray:  # pragma: no cover - numba
    """Tooth-slot counter: ×4 quadrature decoder on two hysteresis comparators.

    States q = 0..3 for (A, B) = (1,1), (1,0), (0,0), (0,1) follow each other in the forward
    direction; the period count steps on q3 → q0 (+1) and q0 → q3 (−1), i.e. at the ``s``
    comparator's edge while ``c`` is high. A diagonal (illegal) transition is not accepted.
    """
    q_of = np.array([2, 3, 1, 0])  # index 2*A + B -> q
    state = np.array([a0, b0, q_of[2 * a0 + b0], n0], dtype=np.int64)
    return _quadrature_count_from(s, c, hyst, offset_s, state)


@njit(cache=True)
def _quadrature_count_from(
    s: np.ndarray, c: np.ndarray, hyst: float, offset_s: float, state: np.ndarray
) -> np.ndarray:  # pragma: no cover - numba
    """:func:`_quadrature_count` from an explicit ``state = [A, B, q, n]``, updated in place
    (a block of a longer run continues where the previous block stopped)."""
    n_samples = s.shape[0]
    out = np.empty(n_samples, dtype=np.int64)
    a = state[0]
    b = state[1]
    q_of = np.array([2, 3, 1, 0])  # index 2*A + B -> q
    q = state[2]
    n = state[3]
    for k in range(n_samples):
        if a == 0 and s[k] > offset_s + hyst:
            a = 1
        elif a == 1 and s[k] < offset_s - hyst:
            a = 0
        if b == 0 and c[k] > hyst:
            b = 1
        elif b == 1 and c[k] < -hyst:
            b = 0
        q_new = q_of[2 * a + b]
        step = (q_new - q) % 4
        if step == 1:
            if q == 3:
                n += 1
            q = q_new
        elif step == 3:
            if q == 0:
                n -= 1
            q = q_new
        out[k] = n
    state[0] = a
    state[1] = b
    state[2] = q
    state[3] = n
    return out


def _dilate(mask: np.ndarray, travel_m: np.ndarray, reach_m: float) -> np.ndarray:
    """Extend every run of True by ``reach_m`` of travel on both sides."""
    out = mask.copy()
    bad = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(bad))
    for first, stop in zip(edges[::2], edges[1::2], strict=True):
        lo = np.searchsorted(travel_m, travel_m[first] - reach_m, side="left")
        hi = np.searchsorted(travel_m, travel_m[stop - 1] + reach_m, side="right")
        out[lo:hi] = True
    return out


def _affected(
    phase0: np.ndarray,
    count0: np.ndarray,
    truth_phase: np.ndarray,
    truth_count: np.ndarray,
    geometric: np.ndarray,
    travel_m: np.ndarray,
) -> np.ndarray:
    """Samples where the noise-free sensor is affected (see the module docstring)."""
    err = np.mod(phase0 - truth_phase + 30.0, 60.0) - 30.0
    bad = np.abs(err) > _VALID_PHASE_TOL_DEG
    # Count error away from the count/phase edge-misalignment windows.
    edge_ok = (truth_phase > _VALID_EDGE_GUARD_DEG) & (truth_phase < 60.0 - _VALID_EDGE_GUARD_DEG)
    count_err = count0 - truth_count
    # A lost count persists after the gap; "wrong" means different from the settled count
    # of the stretch of otherwise healthy samples around it.
    healthy = ~_dilate(bad | geometric, travel_m, _VALID_DILATION_MM * 1e-3)
    runs = np.concatenate([[False], healthy, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(runs))
    for first, stop in zip(edges[::2], edges[1::2], strict=True):
        sel = edge_ok[first:stop]
        if not sel.any():
            continue
        values, counts = np.unique(count_err[first:stop][sel], return_counts=True)
        settled = values[np.argmax(counts)]
        bad[first:stop] |= sel & (count_err[first:stop] != settled)
    return _dilate(bad | geometric, travel_m, _VALID_DILATION_MM * 1e-3)


@dataclass(frozen=True)
class _GapWander:
    """Common suspension gap [mm]: mean, slow control wander, three vibration tones."""

    mean_mm: float
    slow: tuple[float, float, float]  # amplitude [mm], frequency [Hz], phase [rad]
    tones: tuple[tuple[float, float, float], ...]  # amplitude scale, frequency, phase
    vibration_mm: float

    @classmethod
    def draw(cls, rng: np.random.Generator, level: NoiseLevel) -> _GapWander:
        mean = rng.uniform(9.0, 11.0)
        slow = (rng.uniform(0.3, 0.8), rng.uniform(0.2, 1.0), rng.uniform(0, 2 * np.pi))
        tones = tuple(
            (rng.uniform(0.3, 1.0), rng.uniform(5.0, 40.0), rng.uniform(0, 2 * np.pi))
            for _ in range(3)
        )
        return cls(mean, slow, tones, level.vibration_mm)

    def evaluate(self, t: np.ndarray) -> np.ndarray:
        amp, freq, ph = self.slow
        slow = amp * np.sin(2 * np.pi * freq * t + ph)
        vib = np.zeros_like(t)
        for a, f, p in self.tones:
            vib += self.vibration_mm * a * np.sin(2 * np.pi * f * t + p)
        return np.clip(self.mean_mm + slow + vib, *_GAP_RANGE_MM)


def _suspension_gap_mm(
    t: np.ndarray,
    rng: np.random.Generator,
    level: NoiseLevel,
) -> np.ndarray:
    """Common suspension gap [mm]: mean, slow control wander, vibration, clipped to 8–12 mm."""
    return _GapWander.draw(rng, level).evaluate(t)


def _rotate(s: np.ndarray, c: np.ndarray, angle_rad: float) -> tuple[np.ndarray, np.ndarray]:
    """The channels ``s ∝ sin θ``, ``c ∝ cos θ`` as comparators rotated by ``angle_rad``
    see them: ``sin(θ - a)``, ``cos(θ - a)`` (copies; unchanged for ``a = 0``)."""
    if angle_rad == 0.0:
        return s.copy(), c.copy()
    ca, sa = math.cos(angle_rad), math.sin(angle_rad)
    return s * ca - c * sa, c * ca + s * sa


def _counter_start(
    ref0_m: float, tau_m: float, angle_rad: float, start: int
) -> tuple[int, int, int]:
    """``(A, B, n)``: the comparators' states and the period count of a counter rotated by
    ``angle_rad`` that has been counting since long before ``ref0_m`` (its count steps
    where the rotated ``s`` comparator rises)."""
    theta0 = 2 * np.pi * ref0_m / tau_m - angle_rad
    a0, b0 = int(math.sin(theta0) > 0), int(math.cos(theta0) > 0)
    return a0, b0, start + math.floor(theta0 / (2 * np.pi))


def _wrap_phase(phase_deg: np.ndarray) -> np.ndarray:
    phase = np.mod(phase_deg, 60.0)
    phase[phase >= 60.0] = 0.0
    return phase


def _check_args(
    scenario: str,
    noise: str,
    duration_s: float | None,
    speed_kmh: float | None,
    max_duration_s: float = 600.0,
) -> None:
    if scenario not in SCENARIOS:
        raise InputError(
            f"scenario={scenario!r} is not known (expected one of: {', '.join(SCENARIOS)})"
        )
    if noise not in NOISE_LEVELS:
        raise InputError(
            f"noise={noise!r} is not known (expected one of: {', '.join(NOISE_LEVELS)})"
        )
    if duration_s is not None and not (
        math.isfinite(duration_s) and 0.0 < duration_s <= max_duration_s
    ):
        raise InputError(f"duration_s={duration_s!r} must be in (0, {max_duration_s:g}] s")
    if speed_kmh is not None and not (math.isfinite(speed_kmh) and 0.0 < speed_kmh <= 360.0):
        raise InputError(f"speed_kmh={speed_kmh!r} must be in (0, 360] km/h")


def simulate_longstator(
    scenario: str = "constant",
    *,
    seed: int = 0,
    noise: str = "nominal",
    duration_s: float | None = None,
    speed_kmh: float | None = None,
    vehicle: VehicleConfig | None = None,
    line: LineConfig | None = None,
    sensor: SensorModel | None = None,
    sensor_family: str = "compact",
    distortion: str = "mixed",
    imperfections: PairImperfections | None = None,
) -> Recording:
    """Simulate both long-stator positioning sensors through large joint gaps.

    Parameters
    ----------
    scenario
        One of :data:`SCENARIOS`: ``constant`` (3–20 km/h), ``accelerate`` (~1 → 20 km/h,
        two gaps), ``brake-to-stop`` (8–20 km/h to standstill just past a gap),
        ``stop-in-gap`` (stops 0.5–2 s with one sensor in a gap's zone, then continues),
        ``reverse`` (backwards at 3–20 km/h, sensor 2 meets the gap first) and
        ``stop-and-go`` (stops 0.5–1.5 s before a gap, restarts and crosses it).
    seed
        Seed of every random choice (profile, sensor, suspension gap, noise, EMI).
    noise
        One of :data:`NOISE_LEVELS`; scales channel noise, EMI rate and gap vibration.
    duration_s
        Run length [s]; by default until both sensors have cleared the gap zone(s) plus
        0.4 s (about 0.8–13 s depending on scenario and speed).
    speed_kmh
        Cruise speed [km/h] (the initial speed for ``brake-to-stop``, the final one for
        ``accelerate``, the magnitude for ``reverse``); drawn from the ranges above if None.
    vehicle, line
        Configuration (defaults when None); embedded in the recording as TOML.
    sensor
        Sensor variations; drawn with :meth:`SensorModel.random` from ``seed`` if None.
    sensor_family
        Family :meth:`SensorModel.random` draws from when ``sensor`` is None: ``"compact"``
        (the two sensors' zones never overlap) or ``"long"`` (the hard case: they overlap).
    distortion
        One of :data:`DISTORTIONS`: ``"gradual"`` (no end-face effect: the phase stalls
        smoothly), ``"abrupt"`` (end faces at every gap edge: every crossing starts with a
        phase jump) or ``"mixed"`` (each gap abrupt with probability 0.5).
    imperfections
        The pair's mounting offset, phase-zero calibrations, register lags and start time
        (:class:`PairImperfections`); None: an exact pair starting at ``t = 0``. With a
        mounting offset or phase zeros, ``truth_count``/``truth_phase_deg`` stay sensor 1's
        ideal reading; score such runs from ``truth_position_m`` (the contract's truth).

    Returns
    -------
    Recording
        ``kind="longstator"`` with ``t`` [s], ``s{i}_phase`` [deg, 0–60), ``s{i}_count``
        (wrapped at ``count_modulus``) and truth columns ``truth_position_m`` (sensor 1),
        ``truth_speed_mps``, ``truth_s{i}_valid``, ``truth_count`` (unwrapped count of sensor 1
        without any loss), ``truth_phase_deg`` and ``truth_s{i}_emi`` (an EMI impulse hits
        that sensor's channels); ``60·truth_count + truth_phase_deg`` is the correct unwrapped
        phase of sensor 1, and sensor 2's correct count is ``truth_count - 3``.

    Raises
    ------
    InputError
        Unknown scenario, noise level or distortion, out-of-range duration or speed, or a
        sensor model whose coil window does not fit the tooth-slot period.

    References
    ----------
    He, Long, Xue, Sensors 12 (2012), §2 (count loss and Eq. 1 spikes) and §6 (sensor layout).

    Examples
    --------
    >>> rec = simulate_longstator("constant", seed=3, speed_kmh=10.0)
    >>> rec.kind, bool((rec.columns["s1_phase"] < 60).all())
    ('longstator', True)
    >>> int((rec.columns["s1_count"] - rec.columns["s2_count"])[0]) % 65536
    3
    >>> bool(rec.columns["truth_s1_valid"].all())  # the run crosses a gap
    False
    """
    _check_args(scenario, noise, duration_s, speed_kmh)
    if distortion not in DISTORTIONS:
        raise InputError(
            f"distortion={distortion!r} is not known (expected one of: {', '.join(DISTORTIONS)})"
        )
    vehicle = vehicle if vehicle is not None else VehicleConfig()
    line = line if line is not None else LineConfig()
    ls = vehicle.longstator
    tau_m = ls.tooth_slot_period_mm * 1e-3
    dt_s = ls.sample_period_s
    level = _NOISE[noise]

    root = np.random.default_rng(seed)
    rng_sensor, rng_plan, rng_gap, rng_noise, rng_emi, rng_count, rng_face = root.spawn(7)
    if sensor is None:
        sensor = SensorModel.random(rng_sensor, ls.tooth_slot_period_mm, family=sensor_family)
    width_mm = sensor.coil_width_mm(ls.tooth_slot_period_mm)
    if not 0.1 * ls.tooth_slot_period_mm <= width_mm <= ls.tooth_slot_period_mm:
        raise InputError(
            f"SensorModel.footprint_mm={sensor.footprint_mm} leaves a coil window of "
            f"{width_mm:.1f} mm for {sensor.coil_count} coil pairs at τ = "
            f"{ls.tooth_slot_period_mm} mm (allowed: 0.1τ..τ, i.e. footprint "
            f"{(sensor.coil_count - 0.15) * ls.tooth_slot_period_mm:.1f}.."
            f"{(sensor.coil_count + 0.75) * ls.tooth_slot_period_mm:.1f} mm)"
        )
    spacing_m = ls.sensor_spacing_periods * tau_m
    geos = [
        _geometry(sensor, tau_m, spacing_m, math.radians(sensor.quadrature_error_deg[i]))
        for i in range(2)
    ]

    plan = _plan(scenario, rng_plan, speed_kmh, geos[0], line)
    total_s = duration_s if duration_s is not None else plan.duration_s
    n_samples = math.floor(total_s / dt_s) + 1
    if n_samples > _MAX_SAMPLES:
        raise InputError(
            f"duration_s={total_s:.3g} s gives {n_samples} samples (at most {_MAX_SAMPLES})"
        )
    t = np.arange(n_samples) * dt_s
    x1, v = plan.evaluate(t)
    imp = imperfections if imperfections is not None else PairImperfections()
    refs = [x1, x1 - spacing_m - imp.pair_offset_mm * 1e-3]

    gap_len_m = line.longstator.gap_length_mm * 1e-3
    reach = max(g.front_m for g in geos) + 0.5
    gaps_m = line.longstator.gap_starts_m(
        float(min(refs[1].min(), x1.min())) - reach, float(x1.max()) + reach
    )
    gap_common = _suspension_gap_mm(t, rng_gap, level)
    faces = _end_faces(gaps_m, gap_len_m, distortion, rng_face)

    # One random firmware start value shared by both counters.
    start = int(rng_count.integers(0, ls.count_modulus))
    ratio1 = x1 / tau_m
    truth_count = np.floor(ratio1).astype(np.int64)
    truth_phase = 60.0 * (ratio1 - truth_count)
    over = truth_phase >= 60.0
    truth_phase[over] -= 60.0
    truth_count[over] += 1
    truth_count += start

    columns: dict[str, np.ndarray] = {"t": t}
    lsb = 2 * _ADC_FULL_SCALE / 2**_ADC_BITS
    n_emi = rng_emi.poisson(level.emi_rate_hz * total_s)
    emi_at = rng_emi.integers(0, n_samples, size=n_emi)
    emi_len = rng_emi.integers(1, 3, size=n_emi)
    emi_who = rng_emi.choice(np.array([1, 2, 3]), size=n_emi, p=[0.4, 0.4, 0.2])  # 3 = both
    emi_size = rng_emi.uniform(0.4, 2.0, size=n_emi)
    emi_angle = rng_emi.uniform(0.0, 2 * np.pi, size=n_emi)
    travel_m = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(x1)))])
    # The firmware counter counts the comparators' edges continuously, not at the sample
    # instants: above ~0.1 periods per sample its input is simulated on a finer grid
    # (``over`` sub-samples per sample, at most 0.05 periods apart), so the count does not
    # alias; at the suites' speeds ``over`` is 1 and the count is the sampled one.
    periods_per_sample = float(np.max(np.abs(v))) * dt_s / tau_m if n_samples else 0.0
    over = 1 if periods_per_sample <= 0.1 else math.ceil(periods_per_sample / 0.05)
    if over > 1:
        t_fine = np.arange((n_samples - 1) * over + 1) * (dt_s / over)
        x_fine = plan.evaluate(t_fine)[0]
        refs_fine = [x_fine, x_fine - spacing_m - imp.pair_offset_mm * 1e-3]
    for i, (ref, geo) in enumerate(zip(refs, geos, strict=True)):
        gap_mm = np.clip(
            gap_common
            + (i - 0.5) * 0.1
            + 0.2 * level.vibration_mm * rng_gap.standard_normal(n_samples),
            *_GAP_RANGE_MM,
        )
        amp = _nominal_amplitude(sensor, geo.width_m, tau_m)
        beta = sensor.pair_mismatch[i]
        gain = sensor.gain_mismatch[i]
        clean = []
        for plus, minus, g, off in (
            (geo.s_plus, geo.s_minus, 1 + gain / 2, sensor.offset_s[i]),
            (geo.c_plus, geo.c_minus, 1 - gain / 2, sensor.offset_c[i]),
        ):
            read_p = _coil_reading(
                ref,
                plus,
                geo.width_m,
                tau_m,
                sensor.modulation_depth,
                gap_mm,
                gaps_m,
                gap_len_m,
                faces,
            )
            read_m = _coil_reading(
                ref,
                minus,
                geo.width_m,
                tau_m,
                sensor.modulation_depth,
                gap_mm,
                gaps_m,
                gap_len_m,
                faces,
            )
            raw = g * (read_p - (1.0 - beta) * read_m) / amp
            clean.append(_demodulate(raw, sensor.demod_lag_s[i], dt_s) + off)
        s_ch, c_ch = (y + level.channel_noise * rng_noise.standard_normal(n_samples) for y in clean)
        # The edge comparators work on the analog demodulated signal behind their own input
        # filter; an EMI glitch at the sampling instant only reaches the sampled (ADC) path.
        rot = imp.comparator_rotation_rad(i)
        s_cmp, c_cmp = _rotate(s_ch, c_ch, rot)
        emi = np.zeros(n_samples, dtype=bool)
        for k0, ln, who, size, ang in zip(
            emi_at, emi_len, emi_who, emi_size, emi_angle, strict=True
        ):
            if who in (i + 1, 3):
                s_ch[k0 : k0 + ln] += size * math.sin(ang)
                c_ch[k0 : k0 + ln] += size * math.cos(ang)
                emi[k0 : k0 + ln] = True
        columns[f"truth_s{i + 1}_emi"] = emi
        # 12-bit ADC over ±2.5 × nominal amplitude, then the sensor's own computation.
        s_q = np.clip(np.round(s_ch / lsb), -(2 ** (_ADC_BITS - 1)), 2 ** (_ADC_BITS - 1) - 1)
        c_q = np.clip(np.round(c_ch / lsb), -(2 ** (_ADC_BITS - 1)), 2 ** (_ADC_BITS - 1) - 1)
        s_n, c_n = s_q * lsb, c_q * lsb
        phase = _wrap_phase(np.degrees(np.arctan2(s_n, c_n)) / 6.0 + imp.phase_zero_deg[i])

        theta0 = 2 * np.pi * ref[0] / tau_m
        n0 = start + math.floor(ref[0] / tau_m)
        a0, b0 = int(math.sin(theta0) > 0), int(math.cos(theta0) > 0)
        a0r, b0r, n0r = _counter_start(float(ref[0]), tau_m, rot, start)
        hyst, edge = sensor.hysteresis[i], sensor.edge_offset[i]
        if over > 1:
            # the comparator path on the fine grid: the same coil physics, demodulator
            # lag and (white) channel noise, then the count at the sample instants
            gap_fine = np.interp(t_fine, t, gap_mm)
            fine = []
            for plus, minus, g, off in (
                (geo.s_plus, geo.s_minus, 1 + gain / 2, sensor.offset_s[i]),
                (geo.c_plus, geo.c_minus, 1 - gain / 2, sensor.offset_c[i]),
            ):
                args = (geo.width_m, tau_m, sensor.modulation_depth, gap_fine, gaps_m)
                rp = _coil_reading(refs_fine[i], plus, *args, gap_len_m, faces)
                rm = _coil_reading(refs_fine[i], minus, *args, gap_len_m, faces)
                y = _demodulate(
                    g * (rp - (1.0 - beta) * rm) / amp, sensor.demod_lag_s[i], dt_s / over
                )
                fine.append(y + off)
            noisy = [y + level.channel_noise * rng_noise.standard_normal(len(y)) for y in fine]
            s_f, c_f = _rotate(noisy[0], noisy[1], rot)
            count = _quadrature_count(s_f, c_f, hyst, edge, a0r, b0r, n0r)[::over]
        else:
            count = _quadrature_count(s_cmp, c_cmp, hyst, edge, a0r, b0r, n0r)
        lag = imp.register_lag_samples[i]
        if lag:
            count = np.r_[np.full(lag, count[0]), count[:-lag]]
        columns[f"s{i + 1}_phase"] = phase
        columns[f"s{i + 1}_count"] = np.mod(count, ls.count_modulus).astype(np.int64)

        # Truth validity from the noise-free twin of the same sensor (module docstring).
        s0, c0 = clean
        phase0 = _wrap_phase(np.degrees(np.arctan2(s0, c0)) / 6.0)
        if over > 1:
            count0 = _quadrature_count(fine[0], fine[1], hyst, edge, a0, b0, n0)[::over]
        else:
            count0 = _quadrature_count(s0, c0, hyst, edge, a0, b0, n0)
        geometric = np.zeros(n_samples, dtype=bool)
        for g0 in gaps_m:
            geometric |= (ref + geo.front_m > g0) & (ref + geo.back_m < g0 + gap_len_m)
        own_phase, own_count = truth_phase, truth_count - i * ls.sensor_spacing_periods
        if i == 1 and imp.pair_offset_mm != 0.0:  # sensor 2's own ideal reading
            ratio2 = ref / tau_m
            own_count = np.floor(ratio2).astype(np.int64)
            own_phase = 60.0 * (ratio2 - own_count)
            own_count = own_count + start
        columns[f"truth_s{i + 1}_valid"] = ~_affected(
            phase0, count0, own_phase, own_count, geometric, travel_m
        )

    columns["t"] = t + imp.start_time_s
    columns["truth_position_m"] = x1
    columns["truth_speed_mps"] = v
    columns["truth_count"] = truth_count
    columns["truth_phase_deg"] = truth_phase
    return Recording(
        {name: columns[name] for name in _COLUMN_ORDER},
        vehicle_toml=to_toml_text(vehicle),
        line_toml=to_toml_text(line),
        kind="longstator",
    )


# --------------------------------------------------------------------------- block by block

#: the recording's columns in their order (whole and block-by-block simulation alike)
_COLUMN_ORDER: tuple[str, ...] = (
    "t",
    "s1_phase",
    "s1_count",
    "s2_phase",
    "s2_count",
    "truth_position_m",
    "truth_speed_mps",
    "truth_s1_valid",
    "truth_s2_valid",
    "truth_count",
    "truth_phase_deg",
    "truth_s1_emi",
    "truth_s2_emi",
)
_BLOCK_SAMPLES = 100_000  # samples per block of :func:`write_longstator`
MAX_STREAM_S = 86_400.0  # longest recording :func:`write_longstator` makes (a day's log) [s]


def _skip_normals(rng: np.random.Generator, n: int, block: int) -> np.random.Generator:
    """A copy of ``rng`` advanced by ``n`` standard normals (drawn block by block)."""
    rng = copy.deepcopy(rng)
    for k0 in range(0, n, block):
        rng.standard_normal(min(block, n - k0))
    return rng


def _merge(intervals: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Sorted, merged closed intervals ``[lo, hi]`` as two arrays."""
    lo_out: list[float] = []
    hi_out: list[float] = []
    for lo, hi in sorted(intervals):
        if lo_out and lo <= hi_out[-1]:
            hi_out[-1] = max(hi_out[-1], hi)
        else:
            lo_out.append(lo)
            hi_out.append(hi)
    return np.array(lo_out), np.array(hi_out)


def _inside(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """``x`` within any closed interval ``[lo[j], hi[j]]`` (sorted, disjoint)."""
    if lo.size == 0:
        return np.zeros(x.shape, dtype=bool)
    j = np.searchsorted(lo, x, side="right") - 1
    return (j >= 0) & (x <= hi[np.maximum(j, 0)])


def _run_intervals(
    mask: np.ndarray, travel_m: np.ndarray, reach_m: float
) -> list[tuple[float, float]]:
    """Travel intervals ``[T_first - reach, T_last + reach]`` of the runs of True in ``mask``.

    With travel non-decreasing, a sample is in :func:`_dilate`'s output exactly when its
    travel lies in one of these intervals; a run cut into pieces gives the same union at
    the samples, so blocks may cut runs anywhere.
    """
    bad = np.concatenate([[False], mask, [False]]).astype(np.int8)
    edges = np.flatnonzero(np.diff(bad))
    return [
        (float(travel_m[first] - reach_m), float(travel_m[stop - 1] + reach_m))
        for first, stop in zip(edges[::2], edges[1::2], strict=True)
    ]


@dataclass
class _Run:
    """Everything a run is drawn from, and the random streams' starting states."""

    n_samples: int
    dt_s: float
    tau_m: float
    spacing_m: float
    plan: _Plan
    sensor: SensorModel
    geos: list[_Geometry]
    imp: PairImperfections
    level: NoiseLevel
    wander: _GapWander
    gaps_m: list[float]
    gap_len_m: float
    faces: list[tuple[float, float, float]]
    start: int
    emi: tuple[np.ndarray, ...]
    rng_gap: list[np.random.Generator]  # per sensor, at its first draw
    rng_noise: list[tuple[np.random.Generator, np.random.Generator]]  # per sensor (s, c)
    modulus: int
    periods_offset: int
    over: int


class _Blocks:
    """One pass over a run, block by block, with the explicit state of every stage: the
    random streams, the demodulator filters, the edge counters, the register lags and the
    travelled distance."""

    def __init__(self, run: _Run) -> None:
        self.run = run
        self.gap_rng = [copy.deepcopy(g) for g in run.rng_gap]
        self.noise_rng = [tuple(copy.deepcopy(g) for g in pair) for pair in run.rng_noise]
        self.demod: dict[tuple[int, int], np.ndarray | None] = {}
        self.counters: dict[tuple[int, str], np.ndarray] = {}
        self.lag_tail: list[np.ndarray | None] = [None, None]
        self.x_last: float | None = None
        self.travel_last = 0.0

    def _demodulate(self, key: tuple[int, int], raw: np.ndarray, lag_s: float) -> np.ndarray:
        if lag_s <= 0.0:
            return raw.copy()
        dt_s = self.run.dt_s
        alpha = math.exp(-dt_s / lag_s)
        k = lag_s / dt_s * (1.0 - alpha)
        zi = self.demod.get(key)
        if zi is None:
            zi = np.array([k * raw[0]])
        y, zf = lfilter(np.array([1.0 - k, k - alpha]), np.array([1.0, -alpha]), raw, zi=zi)
        self.demod[key] = zf
        return np.asarray(y)

    def _count(
        self, key: tuple[int, str], s: np.ndarray, c: np.ndarray, i: int, ref0: float
    ) -> np.ndarray:
        run = self.run
        if key not in self.counters:
            # the recording's counter sees its channels rotated (count_edge_deg), the
            # noise-free twin's does not
            rot = run.imp.comparator_rotation_rad(i) if key[1] == "noisy" else 0.0
            a0, b0, n0 = _counter_start(ref0, run.tau_m, rot, run.start)
            q0 = (2, 3, 1, 0)[2 * a0 + b0]
            self.counters[key] = np.array([a0, b0, q0, n0], dtype=np.int64)
        sensor = run.sensor
        return _quadrature_count_from(
            s, c, sensor.hysteresis[i], sensor.edge_offset[i], self.counters[key]
        )

    def block(self, k0: int, k1: int, noisy: bool) -> dict[str, np.ndarray]:
        """Samples ``k0 .. k1-1``: the recording's columns (``noisy``) or, for the truth
        validity, each sensor's noise-free twin reading (``phase0_i``, ``count0_i``), its
        own ideal reading and its geometric overlap with a gap."""
        run = self.run
        sensor = run.sensor
        level = run.level
        tau_m = run.tau_m
        m = k1 - k0
        t = np.arange(k0, k1) * run.dt_s
        x1, v = run.plan.evaluate(t)
        refs = [x1, x1 - run.spacing_m - run.imp.pair_offset_mm * 1e-3]
        prev = x1[:1] if self.x_last is None else np.array([self.x_last])
        steps = np.abs(np.diff(np.concatenate([prev, x1])))
        travel = np.cumsum(np.concatenate([[self.travel_last], steps]))[1:]
        if self.x_last is None:
            travel[0] = 0.0
        self.x_last, self.travel_last = float(x1[-1]), float(travel[-1])
        ratio1 = x1 / tau_m
        truth_count = np.floor(ratio1).astype(np.int64)
        truth_phase = 60.0 * (ratio1 - truth_count)
        over = truth_phase >= 60.0
        truth_phase[over] -= 60.0
        truth_count[over] += 1
        truth_count += run.start
        out: dict[str, np.ndarray] = {"t": t, "travel": travel}
        gap_common = run.wander.evaluate(t)
        lsb = 2 * _ADC_FULL_SCALE / 2**_ADC_BITS
        for i, (ref, geo) in enumerate(zip(refs, run.geos, strict=True)):
            gap_mm = np.clip(
                gap_common
                + (i - 0.5) * 0.1
                + 0.2 * level.vibration_mm * self.gap_rng[i].standard_normal(m),
                *_GAP_RANGE_MM,
            )
            amp = _nominal_amplitude(sensor, geo.width_m, tau_m)
            beta = sensor.pair_mismatch[i]
            gain = sensor.gain_mismatch[i]
            clean = []
            for j, (plus, minus, g, off) in enumerate(
                (
                    (geo.s_plus, geo.s_minus, 1 + gain / 2, sensor.offset_s[i]),
                    (geo.c_plus, geo.c_minus, 1 - gain / 2, sensor.offset_c[i]),
                )
            ):
                args = (geo.width_m, tau_m, sensor.modulation_depth, gap_mm, run.gaps_m)
                read_p = _coil_reading(ref, plus, *args, run.gap_len_m, run.faces)
                read_m = _coil_reading(ref, minus, *args, run.gap_len_m, run.faces)
                raw = g * (read_p - (1.0 - beta) * read_m) / amp
                clean.append(self._demodulate((i, j), raw, sensor.demod_lag_s[i]) + off)
            if noisy:
                rs, rc = self.noise_rng[i]
                s_ch = clean[0] + level.channel_noise * rs.standard_normal(m)
                c_ch = clean[1] + level.channel_noise * rc.standard_normal(m)
                s_cmp, c_cmp = _rotate(s_ch, c_ch, run.imp.comparator_rotation_rad(i))
                emi = np.zeros(m, dtype=bool)
                for e0, ln, who, size, ang in zip(*run.emi, strict=True):
                    lo, hi = max(int(e0), k0), min(int(e0) + int(ln), k1)
                    if who in (i + 1, 3) and lo < hi:
                        s_ch[lo - k0 : hi - k0] += size * math.sin(ang)
                        c_ch[lo - k0 : hi - k0] += size * math.cos(ang)
                        emi[lo - k0 : hi - k0] = True
                out[f"truth_s{i + 1}_emi"] = emi
                top = 2 ** (_ADC_BITS - 1)
                s_n = np.clip(np.round(s_ch / lsb), -top, top - 1) * lsb
                c_n = np.clip(np.round(c_ch / lsb), -top, top - 1) * lsb
                out[f"s{i + 1}_phase"] = _wrap_phase(
                    np.degrees(np.arctan2(s_n, c_n)) / 6.0 + run.imp.phase_zero_deg[i]
                )
                count = self._count((i, "noisy"), s_cmp, c_cmp, i, float(ref[0]))
                lag = run.imp.register_lag_samples[i]
                if lag:
                    tail = self.lag_tail[i]
                    head = np.full(lag, count[0]) if tail is None else tail
                    both = np.concatenate([head, count])
                    count, self.lag_tail[i] = both[:m], both[m:]
                out[f"s{i + 1}_count"] = np.mod(count, run.modulus).astype(np.int64)
                continue
            s0, c0 = clean
            out[f"phase0_{i}"] = _wrap_phase(np.degrees(np.arctan2(s0, c0)) / 6.0)
            out[f"count0_{i}"] = self._count((i, "twin"), s0, c0, i, float(ref[0]))
            geometric = np.zeros(m, dtype=bool)
            for g0 in run.gaps_m:
                geometric |= (ref + geo.front_m > g0) & (ref + geo.back_m < g0 + run.gap_len_m)
            out[f"geometric_{i}"] = geometric
            own_phase, own_count = truth_phase, truth_count - i * run.periods_offset
            if i == 1 and run.imp.pair_offset_mm != 0.0:
                ratio2 = ref / tau_m
                own_count = np.floor(ratio2).astype(np.int64)
                own_phase = 60.0 * (ratio2 - own_count)
                own_count = own_count + run.start
            out[f"own_phase_{i}"] = own_phase
            out[f"own_count_{i}"] = own_count
        out["t"] = t + run.imp.start_time_s
        out["truth_position_m"] = x1
        out["truth_speed_mps"] = v
        out["truth_count"] = truth_count
        out["truth_phase_deg"] = truth_phase
        return out


def _validity_intervals(run: _Run, block: int) -> list[tuple[np.ndarray, np.ndarray]]:
    """Per sensor, the travel intervals in which ``truth_s{i}_valid`` is False.

    The same rule as :func:`_affected`, in two passes over the noise-free twin: the first
    finds the directly affected samples (phase error, geometric overlap), the second the
    settled count of every healthy stretch between them and the samples that differ from
    it. Only intervals and per-stretch count histograms are kept, never a column.
    """
    reach = _VALID_DILATION_MM * 1e-3
    direct: list[list[tuple[float, float]]] = [[], []]
    blocks = _Blocks(run)
    for k0 in range(0, run.n_samples, block):
        b = blocks.block(k0, min(k0 + block, run.n_samples), noisy=False)
        for i in range(2):
            err = np.mod(b[f"phase0_{i}"] - b[f"own_phase_{i}"] + 30.0, 60.0) - 30.0
            raw = (np.abs(err) > _VALID_PHASE_TOL_DEG) | b[f"geometric_{i}"]
            direct[i] += _run_intervals(raw, b["travel"], reach)
    merged = [_merge(d) for d in direct]
    hist: list[list[dict[int, int]]] = [[], []]
    values_at: list[list[dict[int, list[tuple[float, float]]]]] = [[], []]
    open_run = [False, False]
    blocks = _Blocks(run)
    for k0 in range(0, run.n_samples, block):
        b = blocks.block(k0, min(k0 + block, run.n_samples), noisy=False)
        travel = b["travel"]
        for i in range(2):
            healthy = ~_inside(travel, *merged[i])
            own_phase = b[f"own_phase_{i}"]
            edge_ok = (own_phase > _VALID_EDGE_GUARD_DEG) & (
                own_phase < 60.0 - _VALID_EDGE_GUARD_DEG
            )
            count_err = b[f"count0_{i}"] - b[f"own_count_{i}"]
            runs = np.concatenate([[False], healthy, [False]]).astype(np.int8)
            edges = np.flatnonzero(np.diff(runs))
            for first, stop in zip(edges[::2], edges[1::2], strict=True):
                if not (first == 0 and open_run[i]):
                    hist[i].append({})
                    values_at[i].append({})
                sel = edge_ok[first:stop]
                err = count_err[first:stop]
                for value in np.unique(err[sel]):
                    mask = sel & (err == value)
                    key = int(value)
                    hist[i][-1][key] = hist[i][-1].get(key, 0) + int(mask.sum())
                    values_at[i][-1].setdefault(key, []).extend(
                        _run_intervals(mask, travel[first:stop], reach)
                    )
            open_run[i] = bool(healthy[-1])
    out = []
    for i in range(2):
        intervals = list(direct[i])
        for counts, where in zip(hist[i], values_at[i], strict=True):
            if not counts:
                continue
            most = max(counts.values())
            settled = min(v for v, c in counts.items() if c == most)
            for value, spans in where.items():
                if value != settled:
                    intervals += spans
        out.append(_merge(intervals))
    return out


def write_longstator(
    path: str | Path,
    scenario: str = "constant",
    *,
    seed: int = 0,
    noise: str = "nominal",
    duration_s: float | None = None,
    speed_kmh: float | None = None,
    vehicle: VehicleConfig | None = None,
    line: LineConfig | None = None,
    sensor: SensorModel | None = None,
    sensor_family: str = "compact",
    distortion: str = "mixed",
    imperfections: PairImperfections | None = None,
    block_samples: int = _BLOCK_SAMPLES,
) -> tuple[int, float]:
    """Write :func:`simulate_longstator`'s recording of any duration in bounded memory.

    The run is generated in blocks of ``block_samples`` with explicit state (the random
    streams, the motion, the demodulator filters, the edge counters, the register lags) and
    written block by block through :class:`~maglev_spd.streaming.TableWriter`; the output
    equals ``write_recording(simulate_longstator(...), path)`` value for value, for any
    block size. The truth validity takes two extra noise-free passes (about 3× the time
    of one pass); memory holds one block, the EMI impulse list (a few numbers per impulse)
    and the validity intervals. Above ~0.1 tooth-slot periods per sample (where the
    counter is simulated on a finer grid) and for ``.mf4`` the recording is made whole,
    within :func:`simulate_longstator`'s sample limit.

    Parameters
    ----------
    path
        Recording to write (``.parquet``, ``.csv``; ``.mf4`` whole).
    scenario, seed, noise, duration_s, speed_kmh, vehicle, line
        As :func:`simulate_longstator`; ``duration_s`` up to :data:`MAX_STREAM_S` (a day).
    sensor, sensor_family, distortion, imperfections
        As :func:`simulate_longstator`.
    block_samples
        Samples per block [-].

    Returns
    -------
    tuple of (int, float)
        Samples written and the recording's duration [s].

    Examples
    --------
    >>> import tempfile, pathlib
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "rec.parquet"
    >>> write_longstator(out, seed=3, speed_kmh=10.0, block_samples=500)[0] > 500
    True
    """
    from maglev_spd.io.formats import writer_for
    from maglev_spd.recording import write_recording
    from maglev_spd.streaming import TableWriter

    _check_args(scenario, noise, duration_s, speed_kmh, max_duration_s=MAX_STREAM_S)
    if distortion not in DISTORTIONS:
        raise InputError(
            f"distortion={distortion!r} is not known (expected one of: {', '.join(DISTORTIONS)})"
        )
    if block_samples < 1:
        raise InputError(f"block_samples={block_samples!r} must be >= 1")
    kwargs: dict[str, Any] = dict(
        seed=seed,
        noise=noise,
        duration_s=duration_s,
        speed_kmh=speed_kmh,
        vehicle=vehicle,
        line=line,
        sensor=sensor,
        sensor_family=sensor_family,
        distortion=distortion,
        imperfections=imperfections,
    )
    vehicle = vehicle if vehicle is not None else VehicleConfig()
    line = line if line is not None else LineConfig()
    run = _setup_run(scenario, kwargs, vehicle, line, block_samples)
    if run is None or writer_for(path) is not None:
        if duration_s is not None and duration_s > 600.0:
            raise InputError(
                f"duration_s={duration_s:g} s: at this speed (above ~0.1 tooth-slot periods"
                " per sample) or for .mf4 the recording is made whole, at most 600 s"
            )
        rec = simulate_longstator(scenario, **kwargs)
        write_recording(rec, path)
        return len(rec), float(rec.t[-1] - rec.t[0])
    invalid = _validity_intervals(run, block_samples)
    meta = {
        b"maglev_spd.vehicle_toml": to_toml_text(vehicle).encode(),
        b"maglev_spd.line_toml": to_toml_text(line).encode(),
        b"maglev_spd.kind": b"longstator",
    }
    blocks = _Blocks(run)
    with TableWriter(path, metadata=meta) as writer:
        for k0 in range(0, run.n_samples, block_samples):
            b = blocks.block(k0, min(k0 + block_samples, run.n_samples), noisy=True)
            for i in range(2):
                b[f"truth_s{i + 1}_valid"] = ~_inside(b["travel"], *invalid[i])
            writer.write({name: b[name] for name in _COLUMN_ORDER})
    return run.n_samples, (run.n_samples - 1) * run.dt_s


def _setup_run(
    scenario: str,
    kwargs: dict[str, Any],
    vehicle: VehicleConfig,
    line: LineConfig,
    block: int,
) -> _Run | None:
    """The run :func:`simulate_longstator` would draw, as starting states (None: the
    counter needs the fine grid, so the run is made whole)."""
    ls = vehicle.longstator
    tau_m = ls.tooth_slot_period_mm * 1e-3
    dt_s = ls.sample_period_s
    level = _NOISE[kwargs["noise"]]
    root = np.random.default_rng(kwargs["seed"])
    rng_sensor, rng_plan, rng_gap, rng_noise, rng_emi, rng_count, rng_face = root.spawn(7)
    sensor = kwargs["sensor"]
    if sensor is None:
        sensor = SensorModel.random(
            rng_sensor, ls.tooth_slot_period_mm, family=kwargs["sensor_family"]
        )
    width_mm = sensor.coil_width_mm(ls.tooth_slot_period_mm)
    if not 0.1 * ls.tooth_slot_period_mm <= width_mm <= ls.tooth_slot_period_mm:
        return None  # simulate_longstator raises the error
    spacing_m = ls.sensor_spacing_periods * tau_m
    geos = [
        _geometry(sensor, tau_m, spacing_m, math.radians(sensor.quadrature_error_deg[i]))
        for i in range(2)
    ]
    plan = _plan(scenario, rng_plan, kwargs["speed_kmh"], geos[0], line)
    total_s = kwargs["duration_s"] if kwargs["duration_s"] is not None else plan.duration_s
    n_samples = math.floor(total_s / dt_s) + 1
    imp = kwargs["imperfections"] or PairImperfections()
    lo, hi, v_max = math.inf, -math.inf, 0.0
    for k0 in range(0, n_samples, block):
        x1, v = plan.evaluate(np.arange(k0, min(k0 + block, n_samples)) * dt_s)
        x2 = x1 - spacing_m - imp.pair_offset_mm * 1e-3
        lo = min(lo, float(min(x2.min(), x1.min())))
        hi, v_max = max(hi, float(x1.max())), max(v_max, float(np.max(np.abs(v))))
    if v_max * dt_s / tau_m > 0.1:
        return None
    gap_len_m = line.longstator.gap_length_mm * 1e-3
    reach = max(g.front_m for g in geos) + 0.5
    gaps_m = line.longstator.gap_starts_m(lo - reach, hi + reach)
    wander = _GapWander.draw(rng_gap, level)
    faces = _end_faces(gaps_m, gap_len_m, kwargs["distortion"], rng_face)
    start = int(rng_count.integers(0, ls.count_modulus))
    n_emi = rng_emi.poisson(level.emi_rate_hz * total_s)
    emi = (
        rng_emi.integers(0, n_samples, size=n_emi),
        rng_emi.integers(1, 3, size=n_emi),
        rng_emi.choice(np.array([1, 2, 3]), size=n_emi, p=[0.4, 0.4, 0.2]),
        rng_emi.uniform(0.4, 2.0, size=n_emi),
        rng_emi.uniform(0.0, 2 * np.pi, size=n_emi),
    )
    gap2 = _skip_normals(rng_gap, n_samples, block)
    s1c = _skip_normals(rng_noise, n_samples, block)
    s2s = _skip_normals(s1c, n_samples, block)
    s2c = _skip_normals(s2s, n_samples, block)
    return _Run(
        n_samples=n_samples,
        dt_s=dt_s,
        tau_m=tau_m,
        spacing_m=spacing_m,
        plan=plan,
        sensor=sensor,
        geos=geos,
        imp=imp,
        level=level,
        wander=wander,
        gaps_m=gaps_m,
        gap_len_m=gap_len_m,
        faces=faces,
        start=start,
        emi=emi,
        rng_gap=[copy.deepcopy(rng_gap), gap2],
        rng_noise=[(copy.deepcopy(rng_noise), s1c), (s2s, s2c)],
        modulus=ls.count_modulus,
        periods_offset=ls.sensor_spacing_periods,
        over=1,
    )
