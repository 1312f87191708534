"""Commissioning estimates of a long-stator sensor pair from one recording.

What a real pair does not guarantee, estimated from its own signals (no truth):

- **Sample period** [s]: the median of the recording's ``t`` steps, with the spread of
  the steps as its uncertainty.
- **Pair offset** ``δ`` [deg]: sensor 2 plus ``60 S`` plus ``δ`` reads sensor 1 on
  healthy track, from the voting switcher's online estimate
  (:class:`~maglev_spd.longstator.pair_offset.PairOffsetEstimator`) over the whole
  recording; its uncertainty is the RMS residual over the square root of the number of
  independent windows that fed it.
- **Count edge** of each sensor: where its count steps, the phase it reads is the count
  edge's offset ``m`` from the phase wrap plus the travel during the count register's lag
  ``L``: ``φ_k = m + v_k (L + u)`` (forward; mirrored in reverse), fitted over all its
  count steps by :func:`~maglev_spd.longstator.count_edge.fit_count_edge` (the same maths
  the voting switcher applies online). ``L`` is told apart from ``m`` only where the
  speed varies: at a nearly constant speed the estimate says the lag is not separable
  (no value, uncertainty ∞) and gives ``m`` only as far as a lag of 0-3 samples leaves
  it; where the phase at a count step may have wrapped (at speed) neither is estimated.

A recording with fewer than :data:`MIN_COUNT_STEPS` count steps per sensor, or whose pair
never agreed steadily, is refused (:class:`~maglev_spd.errors.RecordingError`): there is
nothing to estimate from, and a guess would be worse than the defaults.

Examples
--------
>>> import numpy as np
>>> k = np.arange(6000)
>>> true = 60.0 * 400 + 0.6 * k + 0.0001 * k**2            # accelerating
>>> cols = {"t": 5e-4 * k, "s1_phase": np.mod(true, 60.0), "s1_count": (true // 60).astype(int),
...         "s2_phase": np.mod(true - 182.5, 60.0),
...         "s2_count": ((true - 182.5) // 60).astype(int)}
>>> cal = calibrate_longstator(cols)
>>> round(cal.pair_offset_deg, 1), round(cal.sample_period_s, 6)
(2.5, 0.0005)
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from maglev_spd.config import LongStatorSensorConfig
from maglev_spd.errors import RecordingError
from maglev_spd.longstator.count_edge import (
    MIN_COUNT_STEPS,
    CountEdgeEstimate,
    count_edge_steps,
    edge_band_deg,
    fit_count_edge,
)
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.longstator.voting import VotingSwitcher

__all__ = [
    "MIN_COUNT_STEPS",
    "CountEdgeEstimate",
    "PairCalibration",
    "calibrate_longstator",
    "count_edge_bound_deg",
]


@dataclass(frozen=True)
class PairCalibration:
    """Everything :func:`calibrate_longstator` estimated, with uncertainties and evidence."""

    sample_period_s: float
    sample_period_std_s: float
    samples: int
    pair_offset_deg: float
    pair_offset_std_deg: float
    edges: tuple[CountEdgeEstimate, CountEdgeEstimate]


def _count_edge(phase: np.ndarray, count: np.ndarray, modulus: int) -> CountEdgeEstimate:
    """Fit ``φ_k = m + v_k L`` over the count steps of one sensor
    (:func:`~maglev_spd.longstator.count_edge.fit_count_edge`)."""
    conv = PhaseConverter(count_modulus=modulus, edge_rule="hold").process(phase, count)
    past, step, d2 = count_edge_steps(phase, conv["count_unwrapped"])
    est = fit_count_edge(past, step, d2)
    if est is None:
        raise RecordingError(
            f"only {len(past)} count steps (need {MIN_COUNT_STEPS}): the recording is too "
            "short or too still to calibrate from"
        )
    return est


def calibrate_longstator(
    columns: Mapping[str, np.ndarray], sensors: LongStatorSensorConfig | None = None
) -> PairCalibration:
    """Estimate the sample period, the pair offset and both count edges (module docstring).

    Parameters
    ----------
    columns
        Recording columns ``t``, ``s{1,2}_phase`` [deg], ``s{1,2}_count``.
    sensors
        The configured geometry (``sensor_spacing_periods``, ``count_modulus``, τ); the
        defaults when None.

    Raises
    ------
    RecordingError
        Too few samples or count steps, or a pair that never agreed steadily.
    """
    sensors = sensors or LongStatorSensorConfig()
    t = np.asarray(columns["t"], np.float64)
    if len(t) < 100:
        raise RecordingError(f"only {len(t)} samples (need 100) to calibrate from")
    dt = np.diff(t)
    period = float(np.median(dt))
    mad = float(np.median(np.abs(dt - period)))
    sw = VotingSwitcher(
        sensor_spacing_periods=sensors.sensor_spacing_periods,
        count_modulus=sensors.count_modulus,
        tooth_slot_period_mm=sensors.tooth_slot_period_mm,
        sample_period_s=period,
    )
    arrays = [np.asarray(columns[c]) for c in ("s1_phase", "s1_count", "s2_phase", "s2_count")]
    sw.process(*arrays)
    offset = sw.pair_offset_estimate_deg
    if not np.isfinite(offset):
        raise RecordingError("the two sensors never agreed steadily: no pair offset to estimate")
    windows = max(len(t) // 32, 1)
    edges = tuple(
        _count_edge(
            np.asarray(columns[f"s{i}_phase"], np.float64),
            np.asarray(columns[f"s{i}_count"], np.int64),
            sensors.count_modulus,
        )
        for i in (1, 2)
    )
    return PairCalibration(
        sample_period_s=period,
        sample_period_std_s=1.4826 * mad,
        samples=len(t),
        pair_offset_deg=float(offset),
        pair_offset_std_deg=float(sw.pair_offset_std_deg / np.sqrt(windows)),
        edges=(edges[0], edges[1]),
    )


def count_edge_bound_deg(
    edges: tuple[CountEdgeEstimate, CountEdgeEstimate], window_deg: float
) -> float | None:
    """How far from its phase wrap either sensor's count edge may lie [deg]: the farther
    fitted edge offset plus 3 standard deviations, within [0.5°, ``window_deg`` - 0.5°];
    None when a fit cannot tell the edge (its offset is uncertain by 0.5° or more - a lag
    that is not separable leaves it uncertain by its travel -, not estimated, or off the
    physical range, :data:`~maglev_spd.longstator.count_edge.EDGE_RANGE_DEG`).

    Examples
    --------
    >>> e = CountEdgeEstimate(1.2, 0.1, 2.0, 0.05, 300)
    >>> round(count_edge_bound_deg((e, e), 12.0), 2)
    1.5
    """
    worst = 0.0
    for e in edges:
        band = edge_band_deg(e)
        if not np.isfinite(band):
            return None
        worst = max(worst, band)
    return float(min(max(worst, 0.5), window_deg - 0.5))


def calibrated_vehicle_toml(
    cal: PairCalibration, base_toml: str, sensors: LongStatorSensorConfig
) -> str:
    """``base_toml`` (a complete vehicle.toml) with the estimated keys set and commented.

    The ``[longstator]`` table's ``sample_period_s`` and ``pair_offset_deg`` are replaced,
    and ``[switching.voting] count_edge_misalignment_deg`` by :func:`count_edge_bound_deg`
    where the count edges tell it (the start-up rule's bound; an accelerating recording);
    each estimated key, and the count edges, get a comment with the value, its uncertainty
    and the evidence.
    """
    lines = base_toml.splitlines()
    window = float(tomllib.loads(base_toml).get("switching", {}).get("spike_edge_window_deg", 12.0))
    bound = count_edge_bound_deg(cal.edges, window)
    out: list[str] = []
    in_ls = in_voting = False
    for line in lines:
        stripped = line.strip()
        if stripped.startswith("["):
            in_ls = stripped == "[longstator]"
            in_voting = stripped == "[switching.voting]"
        key = stripped.split("=", 1)[0].strip() if "=" in stripped else ""
        if in_ls and key in ("sample_period_s", "pair_offset_deg"):
            continue
        if in_voting and key == "count_edge_misalignment_deg" and bound is not None:
            fits = ", ".join(
                f"{e.edge_offset_deg:+.2f} +- {e.edge_offset_std_deg:.2f}" for e in cal.edges
            )
            out += [
                "# estimated: the farther count edge from its phase wrap, plus 3 sigma "
                f"({fits} deg)",
                f"count_edge_misalignment_deg = {bound:.3f}",
            ]
            continue
        out.append(line)
        if stripped == "[longstator]":
            mm = cal.pair_offset_deg * sensors.tooth_slot_period_mm / 60.0
            out += [
                f"# estimated: median of {cal.samples - 1} time steps, spread "
                f"{cal.sample_period_std_s:.2g} s",
                f"sample_period_s = {cal.sample_period_s:.9g}",
                f"# estimated: {cal.pair_offset_deg:+.3f} +- {cal.pair_offset_std_deg:.3f} deg "
                f"({mm:+.2f} mm), from {cal.samples} samples of the two sensors' disagreement",
                f"pair_offset_deg = {cal.pair_offset_deg:.4f}",
            ]
            for i, e in enumerate(cal.edges, start=1):
                out.append(
                    f"# sensor {i} count edge (also learnt online by the voting): " + e.describe()
                )
    return "\n".join(out) + "\n"
