"""``maglev-spd calibrate`` for gap sensors: every point's probes estimated and written into
a complete vehicle.toml with the value, uncertainty and evidence of each estimate.

Per levitation point (:func:`calibrate_shortstator`): the probes' health (a probe that
reads a constant (in all the recording, or in a tenth of it while the others move), or
whose sample-to-sample noise is more than :data:`NOISY_FACTOR` times the others' in any
tenth of the recording, is left out and keeps the drawing's values),
their relative gain and baseline and their bumps (:mod:`~maglev_spd.shortstator.bumps`),
offsets and effective delays (:mod:`~maglev_spd.shortstator.calibration`), and the bump
footprint (:mod:`~maglev_spd.shortstator.footprint_fit`). ``vehicle.toml`` has one gap
sensor for all points: its keys get the inverse-variance mean over the points (the per
point values are in the comments). Keys written to ``[gap_sensor]``:
``probe_offsets_mm`` (a probe's drawn offset is kept where the estimate agrees with it
within :data:`KEEP_DRAWING_MM` or three standard deviations), ``probe_diameter_mm``
and ``probe_fringe_mm`` (a Gaussian footprint: the diameter is its full width at half
maximum and the fringe reaches 5 % sensitivity, ``0.54 F``), ``footprint_model``,
``probe_gain``, ``probe_baseline_mm`` and, where every probe's lag is resolved,
``probe_lag_s``.

Examples
--------
>>> from maglev_spd.config import VehicleConfig, LineConfig
>>> from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator
>>> sim = simulate_shortstator(VehicleConfig(), LineConfig(), ShortStatorScenario(
...     motion="brake", speed_kmh=60, distance_m=150, points=[1]))
>>> cal = calibrate_shortstator(sim.recording.columns, VehicleConfig(), LineConfig())
>>> [round(p.offset_mm) for p in cal.points[0].timing.probes]
[0, 80, 160, 240]
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np
import tomli_w

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import RecordingError
from maglev_spd.recording import Recording, shortstator_channels
from maglev_spd.shortstator.bumps import RelativeCalibration, extract_bumps, relative_calibration
from maglev_spd.shortstator.calibration import PointTiming, point_timing
from maglev_spd.shortstator.footprint_fit import FootprintEstimate, fit_footprint

__all__ = [
    "KEEP_DRAWING_MM",
    "NOISY_FACTOR",
    "GapSensorCalibration",
    "PointCalibration",
    "calibrate_shortstator",
    "calibrated_gap_sensor_toml",
]

#: a probe noisier than this many times the point's other probes is left out
NOISY_FACTOR = 5.0
#: an estimated offset within this of the drawing's (or 3 σ) keeps the drawing's [mm]: the
#: estimates' error against the truth reaches 0.7 mm on the randomised suite
#: (bench/calibrate_shortstator.py), and a drawing that is right is better than an estimate
KEEP_DRAWING_MM = 0.5


@dataclass(frozen=True)
class PointCalibration:
    """One levitation point's estimates; ``note`` says why a probe was left out."""

    point: int
    relative: RelativeCalibration
    timing: PointTiming
    footprint: FootprintEstimate | None
    notes: tuple[str, ...]


@dataclass(frozen=True)
class GapSensorCalibration:
    """Every point's estimates, and the recording's length [s]."""

    points: tuple[PointCalibration, ...]
    duration_s: float
    refused: tuple[str, ...]


def _health(s: np.ndarray) -> tuple[np.ndarray, list[str]]:
    n_probes = s.shape[0]
    healthy = np.ones(n_probes, bool)
    notes: list[str] = []
    for j in range(n_probes):
        if float(np.std(s[j])) < 1e-3:
            healthy[j] = False
            notes.append(f"probe {j + 1} reads a constant: left out")
    blocks = np.array_split(np.arange(s.shape[1]), 10)
    spread = np.array([[float(np.std(s[j][b])) for b in blocks] for j in range(n_probes)])
    for j in range(n_probes):
        if not healthy[j]:
            continue
        moving = np.median(np.delete(spread, j, axis=0), axis=0)
        still = (spread[j] < 1e-3) & (moving > 0.05)
        if still.any():
            healthy[j] = False
            notes.append(f"probe {j + 1} reads a constant in part of the recording: left out")
    noise = np.array(
        [[1.4826 * np.median(np.abs(np.diff(s[j][b]))) for b in blocks] for j in range(n_probes)]
    )
    for j in range(n_probes):
        others = [k for k in range(n_probes) if healthy[k] and k != j]
        if not healthy[j]:
            continue
        if not others:
            continue
        ref = np.median(noise[others], axis=0)
        worst = int(np.argmax(noise[j] / np.maximum(ref, 1e-6)))
        if noise[j][worst] > NOISY_FACTOR * max(ref[worst], 1e-3):
            healthy[j] = False
            notes.append(f"probe {j + 1} noisy ({noise[j][worst]:.2f} mm per sample): left out")
    return healthy, notes


def calibrate_shortstator(
    columns: Mapping[str, np.ndarray], vehicle: VehicleConfig, line: LineConfig
) -> GapSensorCalibration:
    """Estimate every recorded point's probes (module docstring).

    Raises
    ------
    RecordingError
        No point could be calibrated: every point's reason is in the message.
    """
    t = np.asarray(columns["t"], np.float64)
    sensor = vehicle.gap_sensor
    n_probes = len(sensor.probe_offsets_mm)
    chans = shortstator_channels(Recording(dict(columns)))
    if not chans:
        raise RecordingError("no point{p}_gap{j} columns: not a short-stator recording")
    points: list[PointCalibration] = []
    refused: list[str] = []
    h = 1.0 / sensor.sample_rate_hz
    for p in sorted(chans):
        if len(chans[p]) != n_probes:
            raise RecordingError(
                f"point {p} has {len(chans[p])} gap channels, the vehicle's gap sensor has "
                f"{n_probes} probes"
            )
        s = np.array([np.asarray(columns[c], np.float64) for c in chans[p]])
        healthy, notes = _health(s)
        if healthy.sum() < 2:
            refused.append(f"point {p}: fewer than two healthy probes")
            continue
        rel = relative_calibration(s, healthy)
        bumps = extract_bumps(t, s, rel, sensor.range_max_mm)
        try:
            timing = point_timing(bumps, rel, sensor, line.shortstator.panel_lengths_m)
        except RecordingError as exc:
            refused.append(f"point {p}: {exc}")
            continue
        shapes = []
        cr, v = timing.crossing_table, timing.crossing_speed_mps
        for k in np.flatnonzero(np.isfinite(v)):
            for j, b in bumps.items():
                i = int(cr.bump_index[k, j])
                if i < 0 or b.saturated[i]:
                    continue
                lo, hi = b.windows[i]
                d = timing.probes[j].delay_s
                lag = timing.probes[j].lag_s
                alpha = 1.0 - float(np.exp(-h / lag)) if np.isfinite(d) and d > 0 else 1.0
                alpha = alpha if np.isfinite(alpha) else 1.0
                shapes.append((t[lo:hi], b.profiles_mm[i].astype(np.float64), float(v[k]), alpha))
        points.append(PointCalibration(p, rel, timing, fit_footprint(shapes), tuple(notes)))
    if not points:
        raise RecordingError("; ".join(refused))
    return GapSensorCalibration(tuple(points), float(t[-1] - t[0]), tuple(refused))


def _mean(values: list[tuple[float, float]]) -> tuple[float, float]:
    """Inverse-variance mean and its std of ``(value, std)`` pairs (finite ones)."""
    ok = [(x, max(s, 1e-12)) for x, s in values if np.isfinite(x) and np.isfinite(s)]
    if not ok:
        return float("nan"), float("nan")
    w = np.array([1.0 / s**2 for _, s in ok])
    x = np.array([x for x, _ in ok])
    mean = float((w * x).sum() / w.sum())
    spread = float(np.std(x)) if len(x) > 1 else 0.0
    return mean, float(max(1.0 / np.sqrt(w.sum()), spread / np.sqrt(len(x))))


def _rounded(xs: list[float], digits: int) -> list[float]:
    return [round(float(x), digits) for x in xs]


def calibrated_gap_sensor_toml(cal: GapSensorCalibration, vehicle: VehicleConfig) -> str:
    """``vehicle`` as a complete vehicle.toml with the estimated ``[gap_sensor]`` keys set
    and commented (module docstring); a key not estimated keeps its value."""
    sensor = vehicle.gap_sensor
    n = len(sensor.probe_offsets_mm)
    keys: dict[str, object] = {}
    comments: list[str] = [
        f"# estimated by maglev-spd calibrate from {cal.duration_s:.1f} s of "
        f"{len(cal.points)} point(s): {', '.join(str(p.point) for p in cal.points)}"
    ]
    comments += [f"# not calibrated: {r}" for r in cal.refused]
    for pc in cal.points:
        tm = pc.timing
        what = (
            "offsets and lag differences separated (the speed varied)"
            if tm.separable
            else "lag and offset NOT separable (the speed hardly varied): the offsets are "
            "effective offsets at these speeds, the lags come from the bump shape alone"
        )
        comments.append(
            f"# point {pc.point}: {tm.crossings} joint crossings at "
            f"{tm.speed_range_mps[0] * 3.6:.0f}-{tm.speed_range_mps[1] * 3.6:.0f} km/h, "
            f"1/v spread {tm.inverse_speed_spread:.0%}; {what}"
        )
        comments += [f"#   {note}" for note in pc.notes]
        for j, pr in enumerate(tm.probes):
            if not np.isfinite(pr.offset_mm):
                comments.append(f"#   probe {j + 1}: not estimated")
                continue
            offset = (
                f"offset {pr.offset_mm:.2f} mm (the reference: the drawing's)"
                if j + 1 == tm.reference_probe
                else f"offset {pr.offset_mm:.2f} +- {pr.offset_std_mm:.2f} mm"
            )
            delay = (
                f"delay {pr.delay_s * 1e6:.0f} +- {pr.delay_std_s * 1e6:.0f} us ({pr.delay_from})"
                if np.isfinite(pr.delay_s)
                else "delay not resolved"
            )
            lag = f"lag {pr.lag_s * 1e6:.0f} us" if np.isfinite(pr.lag_s) else "lag not resolved"
            comments.append(
                f"#   probe {j + 1}: {offset}, {delay}, {lag}, gain {pc.relative.gain[j]:.4f} +- "
                f"{pc.relative.gain_std[j]:.4f}, baseline {pc.relative.baseline_mm[j]:+.3f} +- "
                f"{pc.relative.baseline_std_mm[j]:.3f} mm"
            )
        fp = pc.footprint
        if fp is not None:
            comments.append(
                f"#   footprint: {fp.model} (median residual cylinder {fp.residual_cylinder:.3f}, "
                f"gaussian {fp.residual_gaussian:.3f} of the peak, {fp.bumps} bumps); cylinder "
                f"D {fp.diameter_mm:.1f} mm fringe {fp.fringe_mm:.1f} mm, gaussian FWHM "
                f"{fp.fwhm_mm:.1f} mm"
            )
    per_probe = [
        [pc.timing.probes[j] for pc in cal.points if np.isfinite(pc.timing.probes[j].offset_mm)]
        for j in range(n)
    ]
    offsets = list(sensor.probe_offsets_mm)
    for j, (ps, drawn) in enumerate(zip(per_probe, sensor.probe_offsets_mm, strict=True)):
        if not ps:
            continue
        est, std = _mean([(p.offset_mm, p.offset_std_mm or 0.01) for p in ps])
        keep = max(3.0 * std, KEEP_DRAWING_MM)
        if np.isfinite(est) and abs(est - drawn) > keep:
            offsets[j] = est
        else:
            comments.append(
                f"# probe {j + 1}: offset {est:.2f} mm agrees with the drawing's {drawn:g} mm "
                f"within {keep:.2f} mm: the drawing is kept"
            )
    if all(np.isfinite(offsets)) and all(b > a for a, b in itertools.pairwise(offsets)):
        keys["probe_offsets_mm"] = _rounded(offsets, 2)
    # one gauge: the points whose every probe is healthy (else the most healthy probes)
    most = max(int(pc.relative.healthy.sum()) for pc in cal.points)
    gauge = [pc for pc in cal.points if int(pc.relative.healthy.sum()) == most]
    gains, bases = [], []
    for j in range(n):
        g = _mean([(pc.relative.gain[j], pc.relative.gain_std[j]) for pc in gauge])
        b = _mean([(pc.relative.baseline_mm[j], pc.relative.baseline_std_mm[j]) for pc in gauge])
        gains.append(g[0] if np.isfinite(g[0]) else 1.0)
        bases.append(b[0] if np.isfinite(b[0]) else 0.0)
    keys["probe_gain"] = _rounded(gains, 4)
    keys["probe_baseline_mm"] = _rounded(bases, 3)
    lags = [
        _mean([(p.lag_s, max(p.delay_std_s, 1e-7)) for p in ps])[0] if ps else float("nan")
        for ps in per_probe
    ]
    if all(np.isfinite(lags)):
        keys["probe_lag_s"] = _rounded(lags, 7)
    else:
        comments.append("# probe_lag_s not written: a probe's lag is below what the data resolves")
    fps = [pc.footprint for pc in cal.points if pc.footprint is not None]
    if fps:
        votes = [f.model for f in fps]
        model = max(set(votes), key=votes.count)
        same = [f for f in fps if f.model == model]
        keys["footprint_model"] = model
        if model == "cylinder":
            keys["probe_diameter_mm"] = round(float(np.median([f.diameter_mm for f in same])), 1)
            keys["probe_fringe_mm"] = round(float(np.median([f.fringe_mm for f in same])), 1)
        else:
            fwhm = float(np.median([f.fwhm_mm for f in same]))
            keys["probe_diameter_mm"] = round(fwhm, 1)
            keys["probe_fringe_mm"] = round(0.54 * fwhm, 1)
    data = vehicle.model_dump(mode="json", exclude_none=True)
    data["gap_sensor"].update(keys)
    text = tomli_w.dumps(data)
    out: list[str] = []
    for line in text.splitlines():
        out.append(line)
        if line.strip() == "[gap_sensor]":
            out += comments
    return "\n".join(out) + "\n"
