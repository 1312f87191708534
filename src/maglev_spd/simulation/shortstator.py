"""Seeded simulator of a short-stator line, train and four-probe levitation gap sensors.

Physics (design.md §4, paper B §1.1), per levitation point and probe ``j`` at line position
``x_j(t)`` (probe 1 leads in the forward direction):

- **Line.** Rail panels of standard lengths laid from the station (position 0) on the left
  and right rails, the right rail's joints staggered by a fraction of a panel. Each panel has
  its own surface height (uniform ±``max_step_mm``/2), so the height step at a joint is up to
  ±``max_step_mm``; joint widths are uniform in ``joint_width_mm``.
- **Probe footprint.** Over a joint of width ``w`` centred at ``J`` a probe reads high by
  ``A·½(1 + cos(π u / H))`` for ``|u| = |x_j − J| < H``, ``H = (footprint + w)/2`` with
  ``footprint = probe_diameter + 2·fringe``: the reading rises as the probe edge nears the
  joint, peaks when centred and falls after. ``A = 10 mm + 6 mm·(w − 10)/30 + 4 mm·|v|/27.8``
  (10–20 mm, larger for wider joints and higher speed, paper B §1.3.1). A height step
  shifts the level smoothly across the footprint.
- **Levitation control.** The magnet-to-rail gap ``z`` is the 8 mm set point plus a slow
  fluctuation (sum of 0.5–4 Hz sines, within about 7–10 mm) minus the controller's
  first-order (30 ms) reaction to the mean probe level: the height steps and a quarter of the
  false joint bump (the controller partly believes it). Landed: ``z`` is 14–18 mm and fixed.
- **Sensor.** First-order lag (80 µs), Gaussian noise, clipping at the range, ADC
  quantisation (``adc_bits`` over the range). Readings are stored as float32 millimetres.
- **Imperfections** (opt-in, :class:`SensorImperfections`, ``ShortStatorScenario.sensor``):
  per probe lag, gain and baseline offset; a footprint family the algorithms do not assume
  (a cylinder with a linear fringe, or a Gaussian); the bump law's coefficients and speed
  exponent; saturation below the configured range. The bump is then the footprint's
  sensitivity convolved with the joint's opening, ``A·[K(u + w/2) − K(u − w/2)] /
  [K(w/2) − K(−w/2)]`` with ``K`` the footprint's cumulative sensitivity. Rail panels can be
  laid with a tolerance (``laying_tol_mm``: each panel's length off by ``U(−tol, tol)``,
  summed along the rail) and the right rail staggered by a distance (``stagger_m``).
  Without them (the default) every draw and output is as before.
- **Faults** per probe with onset time: ``dead`` (reads 0, or the range maximum with
  ``value="max"``), ``stuck`` (holds the reading at onset), ``noisy`` (σ = 1.5 mm),
  ``drift`` (0.5 mm/s ramp), ``dropout`` (reads 0 in 2–20 ms bursts, about 5 % of the time).

Examples
--------
>>> from maglev_spd.config import VehicleConfig, LineConfig
>>> sc = ShortStatorScenario(motion="constant", speed_kmh=60, distance_m=30, points=[1, 2])
>>> sim = simulate_shortstator(VehicleConfig(), LineConfig(), sc)
>>> sorted(c for c in sim.recording.columns if c.startswith("point1_"))
['point1_gap1', 'point1_gap2', 'point1_gap3', 'point1_gap4']
>>> bool(abs(sim.recording.columns["truth_speed_mps"][0] - 60 / 3.6) < 1e-9)
True
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from scipy.signal import lfilter

from maglev_spd.config import GapSensorConfig, LineConfig, VehicleConfig, to_toml_text
from maglev_spd.errors import InputError
from maglev_spd.recording import Recording

__all__ = [
    "FAULT_KINDS",
    "FOOTPRINTS",
    "MOTIONS",
    "ProbeFault",
    "SensorImperfections",
    "ShortStatorBlocks",
    "ShortStatorScenario",
    "SimulatedRun",
    "make_line",
    "simulate_shortstator",
    "speed_law",
    "speed_profile",
]

MOTIONS = ("constant", "accelerate", "brake", "stop-and-go", "reverse", "landed", "shuttle", "legs")
FAULT_KINDS = ("dead", "stuck", "noisy", "drift", "dropout")
Motion = Literal[
    "constant", "accelerate", "brake", "stop-and-go", "reverse", "landed", "shuttle", "legs"
]


@dataclass(frozen=True)
class ProbeFault:
    """A probe fault: ``kind`` on probe ``probe`` (1..4) of point ``point`` from ``onset_s``.

    ``value`` selects what a dead probe reads: ``"zero"`` (0 mm) or ``"max"`` (saturated).
    """

    point: int
    probe: int
    kind: Literal["dead", "stuck", "noisy", "drift", "dropout"]
    onset_s: float = 0.0
    value: Literal["zero", "max"] = "zero"

    def __post_init__(self) -> None:
        if self.kind not in FAULT_KINDS:
            raise InputError(f"fault kind {self.kind!r} unknown (allowed: {FAULT_KINDS})")
        if self.point < 1 or self.probe < 1:
            raise InputError(f"fault point={self.point}, probe={self.probe}: must be >= 1")


FOOTPRINTS = ("cosine", "cylinder", "gaussian")


@dataclass(frozen=True)
class SensorImperfections:
    """What a real gap sensor does not guarantee, drawn per recording (opt-in).

    Parameters
    ----------
    lag_s
        First-order lag of each probe [s] (the default sensor: 80 µs on every probe).
    gain
        Gain of each probe [-] (the whole reading is scaled).
    offset_mm
        Baseline offset of each probe [mm] (added to the reading).
    footprint
        ``"cosine"`` (the default simulator's raised cosine over footprint + width),
        ``"cylinder"`` (uniform over ``diameter_mm``, a linear fringe of ``fringe_mm`` each
        side) or ``"gaussian"`` (full width at half maximum ``diameter_mm``).
    diameter_mm, fringe_mm
        The footprint's size [mm].
    bump_base_mm, bump_per_30mm_width, bump_at_100kmh_mm, bump_speed_exponent
        Bump law: ``A = base + per_30mm·(w − 10)/30 + at_100kmh·(|v|/27.8)^exponent`` [mm].
    saturation_mm
        The reading clips here [mm] (below the configured range's top: the sensor's linear
        range ends first; ``None``: the range's top).

    Examples
    --------
    >>> imp = SensorImperfections.random(np.random.default_rng(1), n_probes=4)
    >>> len(imp.lag_s), imp.footprint in FOOTPRINTS, all(50e-6 <= x <= 200e-6 for x in imp.lag_s)
    (4, True, True)
    """

    lag_s: tuple[float, ...]
    gain: tuple[float, ...]
    offset_mm: tuple[float, ...]
    footprint: Literal["cosine", "cylinder", "gaussian"] = "cosine"
    diameter_mm: float = 30.0
    fringe_mm: float = 5.0
    bump_base_mm: float = 10.0
    bump_per_30mm_width: float = 6.0
    bump_at_100kmh_mm: float = 4.0
    bump_speed_exponent: float = 1.0
    saturation_mm: float | None = None

    def __post_init__(self) -> None:
        n = len(self.lag_s)
        if len(self.gain) != n or len(self.offset_mm) != n:
            raise InputError("lag_s, gain and offset_mm must have one value per probe")
        if self.footprint not in FOOTPRINTS:
            raise InputError(f"footprint {self.footprint!r} unknown (allowed: {FOOTPRINTS})")
        if any(x <= 0 for x in self.lag_s) or self.diameter_mm <= 0 or self.fringe_mm < 0:
            raise InputError("lag_s and diameter_mm must be > 0, fringe_mm >= 0")

    @classmethod
    def random(cls, rng: np.random.Generator, n_probes: int = 4) -> SensorImperfections:
        """Draw a sensor: lag 50–200 µs, gain 0.9–1.1, offset ±1.5 mm per probe; a cylinder
        (25–35 mm, fringe 2–8 mm) or a Gaussian (FWHM 25–40 mm); bump 8–12 mm + 3–8 mm per
        30 mm of width + 2–6 mm at 100 km/h (speed exponent 0.5–2); saturation at 22–30 mm
        half of the time."""
        fam: Literal["cylinder", "gaussian"] = "cylinder" if rng.random() < 0.5 else "gaussian"
        return cls(
            lag_s=tuple(float(x) for x in rng.uniform(50e-6, 200e-6, n_probes)),
            gain=tuple(float(x) for x in rng.uniform(0.9, 1.1, n_probes)),
            offset_mm=tuple(float(x) for x in rng.uniform(-1.5, 1.5, n_probes)),
            footprint=fam,
            diameter_mm=float(
                rng.uniform(25.0, 35.0) if fam == "cylinder" else rng.uniform(25, 40)
            ),
            fringe_mm=float(rng.uniform(2.0, 8.0)),
            bump_base_mm=float(rng.uniform(8.0, 12.0)),
            bump_per_30mm_width=float(rng.uniform(3.0, 8.0)),
            bump_at_100kmh_mm=float(rng.uniform(2.0, 6.0)),
            bump_speed_exponent=float(rng.uniform(0.5, 2.0)),
            saturation_mm=float(rng.uniform(22.0, 30.0)) if rng.random() < 0.5 else None,
        )

    def kernel_cdf(self, u_mm: np.ndarray) -> np.ndarray:
        """The footprint's cumulative sensitivity ``K(u)`` [-] (0 far before, 1 far after)."""
        u = np.asarray(u_mm, dtype=np.float64)
        if self.footprint == "gaussian":
            sigma = self.diameter_mm / 2.3548
            return 0.5 * (1.0 + _erf(u / (sigma * np.sqrt(2.0))))
        a = 0.5 * self.diameter_mm
        f = max(self.fringe_mm, 1e-9)
        b = a + f
        area = self.diameter_mm + f
        k = np.where(
            u <= -b,
            0.0,
            np.where(
                u <= -a,
                (u + b) ** 2 / (2 * f),
                np.where(
                    u <= a,
                    0.5 * f + (u + a),
                    np.where(
                        u < b, 0.5 * f + self.diameter_mm + 0.5 * f - (b - u) ** 2 / (2 * f), area
                    ),
                ),
            ),
        )
        return k / area

    def reach_mm(self) -> float:
        """Half the footprint's extent [mm] beyond which it senses nothing (Gaussian: 4σ)."""
        if self.footprint == "gaussian":
            return 4.0 * self.diameter_mm / 2.3548
        return 0.5 * self.diameter_mm + self.fringe_mm


def _erf(x: np.ndarray) -> np.ndarray:
    from scipy.special import erf

    return np.asarray(erf(x), dtype=np.float64)


@dataclass
class ShortStatorScenario:
    """A named, seeded run.

    Parameters
    ----------
    motion
        ``constant`` (``speed_kmh`` throughout), ``accelerate`` (from rest at
        ``accel_mps2`` up to ``speed_kmh``, then constant), ``brake`` (from ``speed_kmh`` at
        ``decel_mps2`` to a stop, then 1 s standing), ``stop-and-go`` (brake to a stop, stand
        ``stand_s``, accelerate back), ``reverse`` (backwards at ``speed_kmh``), ``landed``
        (standing on the skids for ``duration_s`` or 2 s), ``shuttle`` (like ``stop-and-go``
        but the train comes back: after the stop it accelerates backwards to ``speed_kmh``),
        ``legs`` (a service run from rest: for every ``(speed_kmh, distance_m)`` of
        ``legs`` accelerate to that signed speed, cruise that distance, brake to a stop and
        stand ``stand_s``).
    speed_kmh
        Cruising speed, 1–100 [km/h].
    distance_m
        Distance the train reference point travels in the cruising phases [m]
        (``constant``/``reverse``: the whole run; ``legs``: unused).
    stand_s
        Standing time of a stop [s] (``stop-and-go``, ``shuttle``, ``legs``).
    legs
        ``legs`` motion: ``(signed cruising speed [km/h], cruising distance [m])`` per leg.
    line_length_m
        Length of the simulated line [m]; default 3 km.
    start_position_m
        Train reference position at t = 0 [m]; ``None`` = 60 m (``reverse``: start
        ``distance_m + 60`` m out so the train ends 60 m from the station).
    points
        1-based levitation points to record (default: all of the vehicle's points).
    joint_map
        Given joint table (``position_m``, ``width_mm``, ``step_mm``, ``side`` 0/1 or
        left/right) instead of a random line.
    faults
        Probe faults.
    noise_mm
        Gaussian noise of every reading [mm].
    probe_gain_spread
        Each probe's gain is ``1 + U(−s, s)`` (per point and probe) [-]; the whole reading
        (gap + bump) is scaled.
    spacing_tol_mm
        Each probe's true position differs from its nominal offset by ``N(0, σ)`` [mm] (the
        algorithms use the nominal offsets).
    missed_fraction
        Fraction of the line's joints that make no bump (closed, welded): they stay in the
        joint table (the map has them) but are marked ``visible = False``.
    spurious_per_km
        Joint-like rail features per km and side that are not joints (``SimulatedRun.spurious``:
        ``position_m``, ``side``): a 15 mm feature with a 10–14 mm bump.
    sensor
        The probes' imperfections (:class:`SensorImperfections`); ``None``: the default
        sensor (80 µs lag, the raised-cosine footprint, the default bump law).
    laying_tol_mm
        Each rail panel's length is off by ``U(−tol, tol)`` [mm], summed along the rail.
    stagger_m
        The right rail's joints lie this far [m] after the left's panel pattern start
        instead of ``stagger_fraction`` of a panel (``None``: the fraction).
    seed
        Seed of every random draw.
    """

    motion: Motion = "constant"
    speed_kmh: float = 60.0
    distance_m: float = 300.0
    accel_mps2: float = 0.8
    decel_mps2: float = 1.0
    duration_s: float | None = None
    stand_s: float = 2.0
    legs: tuple[tuple[float, float], ...] = ()
    line_length_m: float = 3000.0
    start_position_m: float | None = None
    points: list[int] | None = None
    joint_map: dict[str, np.ndarray] | None = None
    faults: tuple[ProbeFault, ...] = ()
    seed: int = 0
    noise_mm: float = 0.02
    adc_bits: int = 12
    joint_width_mm: tuple[float, float] = (10.0, 40.0)
    max_step_mm: float = 1.0
    stagger_fraction: float = 0.5
    panel_weights: list[float] | None = None
    probe_gain_spread: float = 0.0
    spacing_tol_mm: float = 0.0
    missed_fraction: float = 0.0
    spurious_per_km: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)
    sensor: SensorImperfections | None = None
    laying_tol_mm: float = 0.0
    stagger_m: float | None = None

    def __post_init__(self) -> None:
        if self.motion not in MOTIONS:
            raise InputError(f"motion {self.motion!r} unknown (allowed: {', '.join(MOTIONS)})")
        if not 1.0 <= self.speed_kmh <= 100.0:
            raise InputError(f"speed_kmh={self.speed_kmh}: allowed 1..100 km/h")
        if self.stand_s < 0:
            raise InputError(f"stand_s={self.stand_s}: must be >= 0 s")
        if self.motion == "legs":
            if not self.legs:
                raise InputError("motion 'legs' needs legs=((speed_kmh, distance_m), ...)")
            for kmh, dist in self.legs:
                if not 1.0 <= abs(kmh) <= 100.0 or dist < 0:
                    raise InputError(
                        f"leg ({kmh}, {dist}): allowed |speed_kmh| 1..100 km/h, distance_m >= 0"
                    )
        if self.distance_m <= 0 or self.line_length_m <= 0:
            raise InputError("distance_m and line_length_m must be > 0")


@dataclass
class SimulatedRun:
    """Recording plus truth: the joint table and the scenario."""

    recording: Recording
    joints: dict[str, np.ndarray]
    scenario: ShortStatorScenario
    points: list[int]
    spurious: dict[str, np.ndarray] = field(default_factory=dict)


def make_line(
    line: LineConfig,
    length_m: float,
    rng: np.random.Generator,
    *,
    width_mm: tuple[float, float] = (10.0, 40.0),
    max_step_mm: float = 1.0,
    stagger_fraction: float = 0.5,
    weights: list[float] | None = None,
    stagger_m: float | None = None,
    laying_tol_mm: float = 0.0,
    laying_rng: np.random.Generator | None = None,
) -> dict[str, np.ndarray]:
    """Random joint table of a line: ``joint``, ``position_m``, ``width_mm``, ``step_mm``,
    ``side`` (0 = left, 1 = right), sorted by position.

    With ``stagger_m`` the right rail repeats the left's panel sequence that far [m] behind
    (both rails laid from the same drawings, the right's joints ``stagger_m`` off; its
    widths and steps are its own); else it starts ``stagger_fraction`` of a panel behind with
    panels of its own. ``laying_tol_mm`` puts each panel's length off by ``U(−tol, tol)``
    [mm] (drawn from ``laying_rng``), summed along each rail.

    ``step_mm`` is the gap-reading change across the joint in the forward direction
    (positive: the next panel's surface is lower, the gap grows).
    """
    lengths = np.asarray(line.shortstator.panel_lengths_m, dtype=np.float64)
    if weights is None:
        w = np.full(len(lengths), 0.15 / max(len(lengths) - 1, 1))
        w[0] = 0.85 if len(lengths) > 1 else 1.0
    else:
        w = np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    cols: dict[str, list[float]] = {"position_m": [], "width_mm": [], "step_mm": [], "side": []}
    sequence: list[float] = []  # the left rail's panels, for a right rail of the same drawings
    for side in (0, 1):
        pos = 0.0 if side == 0 else -stagger_fraction * float(lengths[0])
        if side == 1 and stagger_m is not None:
            pos = float(stagger_m)
        height = rng.uniform(-0.5, 0.5) * max_step_mm
        k_panel = 0
        while True:
            if side == 1 and stagger_m is not None and k_panel < len(sequence):
                panel = sequence[k_panel]
            else:
                panel = float(rng.choice(lengths, p=w))
            if side == 0:
                sequence.append(panel)
            k_panel += 1
            if laying_tol_mm > 0 and laying_rng is not None:
                panel += float(laying_rng.uniform(-laying_tol_mm, laying_tol_mm)) / 1000.0
            pos += panel
            if pos >= length_m:
                break
            if pos <= 0.0:
                continue
            new_height = rng.uniform(-0.5, 0.5) * max_step_mm
            cols["position_m"].append(pos)
            cols["width_mm"].append(float(rng.uniform(*width_mm)))
            cols["step_mm"].append(new_height - height)
            cols["side"].append(side)
            height = new_height
    order = np.argsort(np.asarray(cols["position_m"]), kind="stable")
    out: dict[str, np.ndarray] = {
        k: np.asarray(v, dtype=np.float64)[order] for k, v in cols.items()
    }
    out["side"] = out["side"].astype(np.int8)
    out = {"joint": np.arange(len(order), dtype=np.int64), **out}
    return out


def speed_profile(sc: ShortStatorScenario, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Time [s] and signed speed [m/s] of the train reference point, sampled at ``fs``."""
    n, speed_at = speed_law(sc, fs)
    t = np.arange(n) / fs
    return t, speed_at(t)


def speed_law(sc: ShortStatorScenario, fs: float) -> tuple[int, Callable[[np.ndarray], np.ndarray]]:
    """Number of samples and the signed speed [m/s] as a function of time [s]: the law
    :func:`speed_profile` samples, for a run generated block by block."""
    v0 = sc.speed_kmh / 3.6
    a, d = sc.accel_mps2, sc.decel_mps2
    if sc.motion == "landed":
        dur = sc.duration_s or 2.0
        return round(dur * fs), lambda t: np.zeros(len(t))
    if sc.motion in ("constant", "reverse"):
        dur = sc.duration_s or sc.distance_m / v0
        signed = -v0 if sc.motion == "reverse" else v0
        return round(dur * fs), lambda t: np.full(len(t), signed)
    if sc.motion == "accelerate":
        t_acc = v0 / a
        cruise = max(sc.distance_m - 0.5 * a * t_acc**2, 0.0) / v0
        dur = sc.duration_s or t_acc + cruise
        return round(dur * fs), lambda t: np.minimum(a * t, v0)
    if sc.motion == "brake":
        t_brk = v0 / d
        cruise = sc.distance_m / v0
        dur = sc.duration_s or cruise + t_brk + 1.0
        return round(dur * fs), lambda t: np.clip(v0 - d * (t - cruise), 0.0, v0)
    if sc.motion == "shuttle":
        # cruise, brake, stand, accelerate backwards, cruise back: speed knots, linear between
        cruise = 0.5 * sc.distance_m / v0
        kt = np.cumsum([0.0, cruise, v0 / d, sc.stand_s, v0 / a, cruise])
        kv = np.array([v0, v0, 0.0, 0.0, -v0, -v0])
        return round((sc.duration_s or kt[-1]) * fs), lambda t: np.interp(t, kt, kv)
    if sc.motion == "legs":
        kts, kvs = [0.0], [0.0]
        for kmh, dist in sc.legs:
            vl = kmh / 3.6
            u = abs(vl)
            for dt_, vk in ((u / a, vl), (dist / u, vl), (u / d, 0.0), (sc.stand_s, 0.0)):
                kts.append(kts[-1] + dt_)
                kvs.append(vk)
        kt_arr, kv_arr = np.asarray(kts), np.asarray(kvs)
        return round((sc.duration_s or kts[-1]) * fs), lambda t: np.interp(t, kt_arr, kv_arr)
    # stop-and-go: cruise, brake, stand, accelerate, cruise
    t_brk, t_acc = v0 / d, v0 / a
    cruise = 0.5 * sc.distance_m / v0
    t1 = cruise
    t2 = t1 + t_brk
    t3 = t2 + sc.stand_s
    t4 = t3 + t_acc

    def stop_and_go(t: np.ndarray) -> np.ndarray:
        v = np.full(len(t), v0)
        v = np.where((t >= t1) & (t < t2), v0 - d * (t - t1), v)
        v = np.where((t >= t2) & (t < t3), 0.0, v)
        v = np.where((t >= t3) & (t < t4), a * (t - t3), v)
        return np.clip(v, 0.0, v0)

    return round((sc.duration_s or t4 + cruise) * fs), stop_and_go


def _side_features(
    joints: dict[str, np.ndarray], visible: np.ndarray, spurious: dict[str, np.ndarray], side: int
) -> tuple[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """One rail side's joints ``(position_m, width_mm, surface levels, visible)`` and its
    spurious features ``(position_m sorted, amp_scale)``, as :func:`_probe_bumps` takes them."""
    sel = joints["side"] == side
    jpos = np.asarray(joints["position_m"], dtype=np.float64)[sel]
    jw = np.asarray(joints["width_mm"], dtype=np.float64)[sel]
    jst = np.asarray(joints["step_mm"], dtype=np.float64)[sel]
    levels = np.concatenate([[0.0], np.cumsum(jst)])
    vis = visible[sel].astype(np.float64)
    ssel = spurious["side"] == side
    spos = spurious["position_m"][ssel]
    sorder = np.argsort(spos)
    return (jpos, jw, levels, vis), (spos[sorder], spurious["amp_scale"][ssel][sorder])


def _probe_bumps(
    x_point_m: np.ndarray,
    v: np.ndarray,
    true_offs: np.ndarray,
    joints: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    spurious: tuple[np.ndarray, np.ndarray],
    gs: GapSensorConfig,
    sc: ShortStatorScenario,
) -> tuple[np.ndarray, np.ndarray]:
    """Each probe's bumps (joints plus spurious rail features) and the rail surface level
    under it, ``(probes, samples)`` each: the whole run and its blocks share this."""
    jpos, jw, levels, vis = joints
    spos, samp = spurious
    bumps, surf = [], []
    for off in true_offs:
        xj = x_point_m - off
        b, lev = _bumps(xj, v, jpos, jw, levels, gs.footprint_mm, vis, sc.sensor)
        if len(spos):
            b = (
                b
                + _bumps(
                    xj,
                    v,
                    spos,
                    np.full(len(spos), 15.0),
                    np.zeros(len(spos) + 1),
                    gs.footprint_mm,
                    samp,
                    sc.sensor,
                )[0]
            )
        bumps.append(b)
        surf.append(lev)
    return np.array(bumps), np.array(surf)


def _bumps(
    x: np.ndarray,
    speed: np.ndarray,
    jpos: np.ndarray,
    jwidth: np.ndarray,
    jstep_level: np.ndarray,
    footprint_mm: float,
    amp_scale: np.ndarray | None = None,
    sensor: SensorImperfections | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Joint bump [mm] and surface level [mm] seen by a probe at positions ``x`` [m]
    (``sensor``: its footprint and bump law instead of the default's)."""
    n = len(x)
    bump = np.zeros(n)
    level = np.zeros(n)
    if len(jpos) == 0:
        return bump, level
    idx = np.searchsorted(jpos, x)
    # level of the panel under the probe centre: cumulative heights, smoothed across footprint
    level_panel = jstep_level  # level of panel k (k = 0..len(jpos)), len = len(jpos)+1
    for k in (idx - 1, idx):
        valid = (k >= 0) & (k < len(jpos))
        kk = np.clip(k, 0, len(jpos) - 1)
        u_mm = (x - jpos[kk]) * 1000.0
        if sensor is None or sensor.footprint == "cosine":
            half = 0.5 * (footprint_mm + jwidth[kk])
        else:
            half = sensor.reach_mm() + 0.5 * jwidth[kk]
        inside = valid & (np.abs(u_mm) < half)
        if sensor is None:
            amp = (
                10.0
                + 6.0 * (jwidth[kk] - 10.0) / 30.0
                + 4.0 * np.minimum(np.abs(speed), 27.8) / 27.8
            )
        else:
            amp = (
                sensor.bump_base_mm
                + sensor.bump_per_30mm_width * (jwidth[kk] - 10.0) / 30.0
                + sensor.bump_at_100kmh_mm
                * (np.minimum(np.abs(speed), 27.8) / 27.8) ** sensor.bump_speed_exponent
            )
        if amp_scale is not None:
            amp = amp * amp_scale[kk]
        if sensor is None or sensor.footprint == "cosine":
            shape = 0.5 * (1.0 + np.cos(np.pi * u_mm / half))
        else:
            # the footprint's sensitivity over the joint's opening, 1 when centred
            hw = 0.5 * jwidth[kk]
            shape = (sensor.kernel_cdf(u_mm + hw) - sensor.kernel_cdf(u_mm - hw)) / (
                sensor.kernel_cdf(hw) - sensor.kernel_cdf(-hw)
            )
        bump += np.where(inside, amp * shape, 0.0)
    lo = np.clip(idx - 1, 0, len(jpos) - 1)
    hi = np.clip(idx, 0, len(jpos) - 1)
    nearest = np.where(np.abs(x - jpos[lo]) <= np.abs(x - jpos[hi]), lo, hi)
    u_mm = (x - jpos[nearest]) * 1000.0
    frac = np.clip(u_mm / footprint_mm + 0.5, 0.0, 1.0)
    before = level_panel[nearest]
    after = level_panel[nearest + 1]
    level = before + (after - before) * frac
    return bump, level


#: The most samples one simulated run may have (memory: about 40 bytes per sample and probe).
MAX_SAMPLES = 20_000_000


def _prepare(
    vehicle: VehicleConfig, line: LineConfig, sc: ShortStatorScenario
) -> tuple[
    np.random.Generator,
    np.random.Generator,
    dict[str, np.ndarray],
    dict[str, np.ndarray],
    list[int],
]:
    """The run's checks, random streams (after the line's draws), joints, spurious
    bumps and recorded points."""
    rng = np.random.default_rng(sc.seed)
    gs = vehicle.gap_sensor
    n_points_all = len(vehicle.levitation_points)
    points = sc.points or list(range(1, n_points_all + 1))
    bad = [p for p in points if not 1 <= p <= n_points_all]
    if bad:
        raise InputError(f"points {bad} do not exist (vehicle has 1..{n_points_all})")
    for f in sc.faults:
        if f.point not in points or f.probe > len(gs.probe_offsets_mm):
            raise InputError(f"fault {f}: point not recorded or probe > {len(gs.probe_offsets_mm)}")
    if sc.sensor is not None and len(sc.sensor.lag_s) != len(gs.probe_offsets_mm):
        raise InputError(
            f"sensor imperfections for {len(sc.sensor.lag_s)} probes, the gap sensor has "
            f"{len(gs.probe_offsets_mm)}"
        )
    if sc.joint_map is not None:
        joints = {k: np.asarray(v) for k, v in sc.joint_map.items()}
        joints["side"] = np.asarray(joints["side"]).astype(np.int8)
    else:
        joints = make_line(
            line,
            sc.line_length_m,
            rng,
            width_mm=sc.joint_width_mm,
            max_step_mm=sc.max_step_mm,
            stagger_fraction=sc.stagger_fraction,
            weights=sc.panel_weights,
            stagger_m=sc.stagger_m,
            laying_tol_mm=sc.laying_tol_mm,
            laying_rng=np.random.default_rng([sc.seed, 3]),
        )
    # the harder-variant options draw from their own stream: seeded runs without them are
    # unchanged
    rng2 = np.random.default_rng([sc.seed, 2])
    visible = rng2.random(len(joints["position_m"])) >= sc.missed_fraction
    joints["visible"] = visible
    n_sp = rng2.poisson(sc.spurious_per_km * sc.line_length_m / 1000.0 * 2)
    spurious: dict[str, np.ndarray] = {
        "position_m": np.sort(rng2.uniform(0.0, sc.line_length_m, n_sp)),
        "side": rng2.integers(0, 2, n_sp).astype(np.int8),
        "amp_scale": rng2.uniform(10.0, 14.0, n_sp) / 11.0,
    }
    return rng, rng2, joints, spurious, points


def simulate_shortstator(
    vehicle: VehicleConfig, line: LineConfig, scenario: ShortStatorScenario
) -> SimulatedRun:
    """Simulate one run; returns the recording (gap channels + truth) and the joint table."""
    sc = scenario
    rng, rng2, joints, spurious, points = _prepare(vehicle, line, sc)
    gs = vehicle.gap_sensor
    fs = gs.sample_rate_hz
    visible = joints["visible"]
    slowest_mps = max(sc.speed_kmh / 3.6, 1e-9)
    if sc.motion != "legs" and sc.distance_m / slowest_mps * fs > MAX_SAMPLES:
        raise InputError(
            f"distance_m={sc.distance_m:g} at speed_kmh={sc.speed_kmh:g} gives about "
            f"{sc.distance_m / slowest_mps * fs:.3g} samples (at most {MAX_SAMPLES}): "
            "simulate a shorter run"
        )
    t, v = speed_profile(sc, fs)
    if len(t) < 2:
        raise InputError("scenario is shorter than two samples")
    x0 = sc.start_position_m
    if x0 is None:
        x0 = 60.0 + (sc.distance_m if sc.motion == "reverse" else 0.0)
    # trapezoidal integration: exact for piecewise-linear speed
    x = x0 + np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / fs)])
    columns: dict[str, np.ndarray] = {"t": t}
    lsb = (gs.range_max_mm - gs.range_min_mm) / 2**sc.adc_bits
    lag = 1.0 - np.exp(-1.0 / (fs * 80e-6))
    ctrl = 1.0 - np.exp(-1.0 / (fs * 0.030))
    offsets_m = np.asarray(gs.probe_offsets_mm) / 1000.0
    offsets_m = offsets_m - offsets_m[0]
    landed = sc.motion == "landed"
    for p in points:
        lp = vehicle.levitation_points[p - 1]
        side = 0 if lp.side == "left" else 1
        rail, features = _side_features(joints, visible, spurious, side)
        true_offs = offsets_m + rng2.normal(0.0, sc.spacing_tol_mm / 1000.0, len(offsets_m))
        gains = 1.0 + rng2.uniform(-sc.probe_gain_spread, sc.probe_gain_spread, len(offsets_m))
        bump_arr, surf_arr = _probe_bumps(x - lp.offset_m, v, true_offs, rail, features, gs, sc)
        if landed:
            z = np.full(len(t), rng.uniform(14.5, 17.5)) - surf_arr.mean(axis=0)
        else:
            freqs = rng.uniform(0.5, 4.0, 3)
            phases = rng.uniform(0, 2 * np.pi, 3)
            fluct = sum(np.sin(2 * np.pi * f * t + ph) for f, ph in zip(freqs, phases, strict=True))
            setpoint = 8.4 + 0.45 * fluct
            seen = surf_arr.mean(axis=0) + 0.25 * bump_arr.mean(axis=0)
            reaction, _ = lfilter([ctrl], [1.0, ctrl - 1.0], seen - seen[0], zi=[0.0])
            z = setpoint - reaction - seen[0]
        for j in range(len(offsets_m)):
            clean = gains[j] * (z + surf_arr[j] + bump_arr[j])
            lag_j = lag
            if sc.sensor is not None:
                clean = sc.sensor.gain[j] * clean + sc.sensor.offset_mm[j]
                lag_j = 1.0 - np.exp(-1.0 / (fs * sc.sensor.lag_s[j]))
            lagged, _ = lfilter([lag_j], [1.0, lag_j - 1.0], clean, zi=[(1.0 - lag_j) * clean[0]])
            reading = lagged + rng.normal(0.0, sc.noise_mm, len(t))
            for f in sc.faults:
                if f.point != p or f.probe != j + 1:
                    continue
                on = t >= f.onset_s
                if f.kind == "dead":
                    reading = np.where(on, 0.0 if f.value == "zero" else 1e9, reading)
                elif f.kind == "stuck":
                    k0 = int(np.searchsorted(t, f.onset_s))
                    k0 = min(k0, len(t) - 1)
                    reading = np.where(on, reading[k0], reading)
                elif f.kind == "noisy":
                    reading = reading + on * rng.normal(0.0, 1.5, len(t))
                elif f.kind == "drift":
                    reading = reading + on * 0.5 * (t - f.onset_s)
                elif f.kind == "dropout":
                    mask = np.zeros(len(t), dtype=bool)
                    k = int(np.searchsorted(t, f.onset_s))
                    while k < len(t):
                        k += int(rng.exponential(0.2) * fs) + 1
                        length = int(rng.uniform(0.002, 0.020) * fs) + 1
                        mask[k : k + length] = True
                        k += length
                    reading = np.where(mask, 0.0, reading)
            top = gs.range_max_mm
            if sc.sensor is not None and sc.sensor.saturation_mm is not None:
                top = min(top, sc.sensor.saturation_mm)
            reading = np.clip(reading, gs.range_min_mm, top)
            reading = gs.range_min_mm + np.round((reading - gs.range_min_mm) / lsb) * lsb
            columns[f"point{p}_gap{j + 1}"] = reading.astype(np.float32)
    columns["truth_position_m"] = x
    columns["truth_speed_mps"] = v
    rec = Recording(
        columns,
        vehicle_toml=to_toml_text(vehicle),
        line_toml=to_toml_text(line),
        kind="shortstator",
    )
    return SimulatedRun(rec, joints, sc, points, spurious)


# --------------------------------------------------------------------------- block by block

_BLOCK_SAMPLES = 100_000  # samples per block of :class:`ShortStatorBlocks`
MAX_STREAM_S = 86_400.0  # longest run :class:`ShortStatorBlocks` makes (a day's log) [s]


def _skip_normals(rng: np.random.Generator, n: int, block: int) -> None:
    """Advance ``rng`` by ``n`` standard normals, block by block."""
    for k0 in range(0, n, block):
        rng.standard_normal(min(block, n - k0))


class ShortStatorBlocks:
    """:func:`simulate_shortstator`'s run, generated block by block in bounded memory.

    The random streams are positioned once (a pass that only draws numbers), then every
    block carries the state of each stage: the travelled distance (trapezoidal sum), the
    suspension controller and probe lag filters, the stuck value of a stuck probe. The
    recording written by :meth:`write` equals ``simulate_shortstator(...).recording``
    value for value, for any block size, for runs of up to :data:`MAX_STREAM_S` (a day).
    Memory: one block, the
    joint table, and a few numbers per dropout of a ``dropout`` fault.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from maglev_spd.config import LineConfig, VehicleConfig
    >>> sc = ShortStatorScenario(distance_m=20.0, line_length_m=200.0, points=[1])
    >>> run = ShortStatorBlocks(VehicleConfig(), LineConfig(), sc, block_samples=1000)
    >>> out = pathlib.Path(tempfile.mkdtemp()) / "rec.parquet"
    >>> run.write(out) == run.n_samples
    True
    """

    def __init__(
        self,
        vehicle: VehicleConfig,
        line: LineConfig,
        scenario: ShortStatorScenario,
        block_samples: int = _BLOCK_SAMPLES,
    ) -> None:
        if block_samples < 1:
            raise InputError(f"block_samples={block_samples!r} must be >= 1")
        sc = scenario
        self.vehicle, self.line, self.scenario, self.block = vehicle, line, sc, block_samples
        rng, rng2, self.joints, self.spurious, self.points = _prepare(vehicle, line, sc)
        gs = vehicle.gap_sensor
        self.fs = gs.sample_rate_hz
        slowest_mps = max(sc.speed_kmh / 3.6, 1e-9)
        if sc.motion != "legs" and sc.distance_m / slowest_mps > MAX_STREAM_S:
            raise InputError(
                f"distance_m={sc.distance_m:g} at speed_kmh={sc.speed_kmh:g} lasts about "
                f"{sc.distance_m / slowest_mps:.3g} s (at most {MAX_STREAM_S:g} s, a day): "
                "simulate a shorter run"
            )
        self.n_samples, self.speed_at = speed_law(sc, self.fs)
        if self.n_samples < 2:
            raise InputError("scenario is shorter than two samples")
        if self.n_samples > MAX_STREAM_S * self.fs:
            raise InputError(
                f"the run lasts {self.n_samples / self.fs:.3g} s (at most {MAX_STREAM_S:g} s,"
                " a day): simulate a shorter run"
            )
        n = self.n_samples
        offsets_m = np.asarray(gs.probe_offsets_mm) / 1000.0
        self.offsets_m = offsets_m - offsets_m[0]
        # every random draw in simulate_shortstator's order; the per-sample streams as
        # copies at their first draw
        self.per_point: list[dict] = []
        for p in self.points:
            true_offs = self.offsets_m + rng2.normal(
                0.0, sc.spacing_tol_mm / 1000.0, len(self.offsets_m)
            )
            gains = 1.0 + rng2.uniform(
                -sc.probe_gain_spread, sc.probe_gain_spread, len(self.offsets_m)
            )
            info: dict = {"true_offs": true_offs, "gains": gains, "probes": []}
            if sc.motion == "landed":
                info["height"] = rng.uniform(14.5, 17.5)
            else:
                info["freqs"] = rng.uniform(0.5, 4.0, 3)
                info["phases"] = rng.uniform(0, 2 * np.pi, 3)
            for j in range(len(self.offsets_m)):
                probe: dict = {"noise": copy.deepcopy(rng), "faults": []}
                _skip_normals(rng, n, block_samples)
                for f in sc.faults:
                    if f.point != p or f.probe != j + 1:
                        continue
                    k0 = self._first_at(f.onset_s)
                    extra: dict = {"fault": f, "k0": min(k0, n - 1)}
                    if f.kind == "noisy":
                        extra["rng"] = copy.deepcopy(rng)
                        _skip_normals(rng, n, block_samples)
                    elif f.kind == "dropout":
                        spans = []
                        k = k0
                        while k < n:
                            k += int(rng.exponential(0.2) * self.fs) + 1
                            length = int(rng.uniform(0.002, 0.020) * self.fs) + 1
                            spans.append((k, k + length))
                            k += length
                        extra["spans"] = spans
                    probe["faults"].append(extra)
                info["probes"].append(probe)
            self.per_point.append(info)
        self.max_position_m = -math.inf
        for block in self._motion():
            self.max_position_m = max(self.max_position_m, float(block[3].max()))

    def _first_at(self, t_s: float) -> int:
        """``np.searchsorted(t, t_s)`` for ``t = arange(n) / fs``, without ``t``."""
        n, fs = self.n_samples, self.fs
        k = min(max(math.ceil(t_s * fs), 0), n)
        while k > 0 and (k - 1) / fs >= t_s:
            k -= 1
        while k < n and k / fs < t_s:
            k += 1
        return k

    def _motion(self) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """Per block: first sample, ``t``, speed and position (the trapezoidal sum carried
        across blocks, as :func:`simulate_shortstator` sums it)."""
        sc, fs = self.scenario, self.fs
        x0 = sc.start_position_m
        if x0 is None:
            x0 = 60.0 + (sc.distance_m if sc.motion == "reverse" else 0.0)
        v_last: np.ndarray | None = None
        dist = 0.0
        for k0 in range(0, self.n_samples, self.block):
            t = np.arange(k0, min(k0 + self.block, self.n_samples)) / fs
            v = self.speed_at(t)
            if v_last is None:
                part = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) / fs)])
            else:
                both = np.concatenate([v_last, v])
                steps = 0.5 * (both[1:] + both[:-1]) / fs
                part = np.cumsum(np.concatenate([[dist], steps]))[1:]
            dist, v_last = float(part[-1]), v[-1:]
            yield k0, t, v, x0 + part

    def write(self, path: str | Path) -> int:
        """Write the recording to ``path`` (``.parquet``/``.csv``) block by block, through
        the safe-write path; returns the number of samples."""
        from maglev_spd.recording import write_recording
        from maglev_spd.streaming import TableWriter

        if _whole_format(path):
            sim = simulate_shortstator(self.vehicle, self.line, self.scenario)
            write_recording(sim.recording, path)
            return self.n_samples
        meta = {
            b"maglev_spd.vehicle_toml": to_toml_text(self.vehicle).encode(),
            b"maglev_spd.line_toml": to_toml_text(self.line).encode(),
            b"maglev_spd.kind": b"shortstator",
        }
        state: dict = {}
        with TableWriter(path, metadata=meta) as writer:
            for k0, t, v, x in self._motion():
                writer.write(self._block(k0, t, v, x, state))
        return self.n_samples

    def _block(
        self, k0: int, t: np.ndarray, v: np.ndarray, x: np.ndarray, state: dict
    ) -> dict[str, np.ndarray]:
        sc, vehicle, gs, fs = self.scenario, self.vehicle, self.vehicle.gap_sensor, self.fs
        joints, spurious = self.joints, self.spurious
        m = len(t)
        columns: dict[str, np.ndarray] = {"t": t}
        lsb = (gs.range_max_mm - gs.range_min_mm) / 2**sc.adc_bits
        lag = 1.0 - np.exp(-1.0 / (fs * 80e-6))
        ctrl = 1.0 - np.exp(-1.0 / (fs * 0.030))
        visible = joints["visible"]
        for p, info in zip(self.points, self.per_point, strict=True):
            lp = vehicle.levitation_points[p - 1]
            side = 0 if lp.side == "left" else 1
            rail, features = _side_features(joints, visible, spurious, side)
            bump_arr, surf_arr = _probe_bumps(
                x - lp.offset_m, v, info["true_offs"], rail, features, gs, sc
            )
            if sc.motion == "landed":
                z = np.full(m, info["height"]) - surf_arr.mean(axis=0)
            else:
                fluct = sum(
                    np.sin(2 * np.pi * f * t + ph)
                    for f, ph in zip(info["freqs"], info["phases"], strict=True)
                )
                setpoint = 8.4 + 0.45 * fluct
                seen = surf_arr.mean(axis=0) + 0.25 * bump_arr.mean(axis=0)
                seen0, zi = state.get((p, "ctrl"), (seen[0], np.array([0.0])))
                reaction, zf = lfilter([ctrl], [1.0, ctrl - 1.0], seen - seen0, zi=zi)
                state[(p, "ctrl")] = (seen0, zf)
                z = setpoint - reaction - seen0
            for j, probe in enumerate(info["probes"]):
                clean = info["gains"][j] * (z + surf_arr[j] + bump_arr[j])
                lag_j = lag
                if sc.sensor is not None:
                    clean = sc.sensor.gain[j] * clean + sc.sensor.offset_mm[j]
                    lag_j = 1.0 - np.exp(-1.0 / (fs * sc.sensor.lag_s[j]))
                zi = state.get((p, j, "lag"), [(1.0 - lag_j) * clean[0]])
                lagged, state[(p, j, "lag")] = lfilter([lag_j], [1.0, lag_j - 1.0], clean, zi=zi)
                reading = lagged + probe["noise"].normal(0.0, sc.noise_mm, m)
                for extra in probe["faults"]:
                    f = extra["fault"]
                    on = t >= f.onset_s
                    if f.kind == "dead":
                        reading = np.where(on, 0.0 if f.value == "zero" else 1e9, reading)
                    elif f.kind == "stuck":
                        at = extra["k0"] - k0
                        if 0 <= at < m:
                            state[(p, j, "stuck", id(extra))] = reading[at]
                        if on.any():
                            reading = np.where(on, state[(p, j, "stuck", id(extra))], reading)
                    elif f.kind == "noisy":
                        reading = reading + on * extra["rng"].normal(0.0, 1.5, m)
                    elif f.kind == "drift":
                        reading = reading + on * 0.5 * (t - f.onset_s)
                    elif f.kind == "dropout":
                        mask = np.zeros(m, dtype=bool)
                        for a, b in extra["spans"]:
                            lo, hi = max(a, k0), min(b, k0 + m)
                            if lo < hi:
                                mask[lo - k0 : hi - k0] = True
                        reading = np.where(mask, 0.0, reading)
                top = gs.range_max_mm
                if sc.sensor is not None and sc.sensor.saturation_mm is not None:
                    top = min(top, sc.sensor.saturation_mm)
                reading = np.clip(reading, gs.range_min_mm, top)
                reading = gs.range_min_mm + np.round((reading - gs.range_min_mm) / lsb) * lsb
                columns[f"point{p}_gap{j + 1}"] = reading.astype(np.float32)
        columns["truth_position_m"] = x
        columns["truth_speed_mps"] = v
        return columns


def _whole_format(path: str | Path) -> bool:
    """Whether ``path``'s format has its own whole-recording writer (``.mf4``)."""
    from maglev_spd.io.formats import writer_for

    return writer_for(path) is not None
