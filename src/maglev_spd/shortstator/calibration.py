"""Commissioning estimates of a gap sensor's probes from one short-stator recording.

What a real gap sensor does not guarantee, estimated per levitation point from its own
readings (no truth), from the bumps of :func:`~maglev_spd.shortstator.bumps.extract_bumps`:

- **Gain and baseline** of each probe, relative to the probes' mean reading
  (:func:`~maglev_spd.shortstator.bumps.relative_calibration`): probe ``j`` reads
  ``g_j s̄ + b_j``. The absolute gap scale needs a reference gap and is not estimated.
- **Joint crossings.** The bumps of one joint on the point's probes, each probe's bump
  nearest to the first healthy probe's (the reference) within a tenth of the time to its
  neighbouring joints. The direction of travel is the sign of the last probe's delay.
- **Speed at each crossing**, free of any probe lag: the time between two consecutive
  joints on the reference probe is one rail panel, its length the configured panel length
  (``line.toml``) nearest to a guess, taken only where that length is the only one within
  :data:`FIRST_PASS_TOL` of it; the guess is the drawing's probe span over the crossing's
  span time, then again with the offsets and lag differences fitted from those speeds
  (within :data:`SECOND_PASS_TOL`), keeping the pass that times more crossings. The
  mean speed over an interval is the speed at its middle; a crossing's speed is
  interpolated between the intervals on either side (exact under constant acceleration).
- **Offset and lag difference** of each probe ``j`` from the reference: its crossing
  delays are ``Δt_jk = D_j / v_k + Δδ_j`` (``D_j`` the offset along the track, ``Δδ_j``
  the difference of the probes' effective delays, ``v_k`` the mean speed between the two
  crossings, the speed at their middle), a weighted least-squares line in ``1 / v_k``
  (three refits without the crossings beyond 3.5 robust σ). ``D_j`` and ``Δδ_j`` are
  told apart only where the speed varies: when the inverse speeds spread by
  less than :data:`MIN_INVERSE_SPEED_SPREAD` or the fit's ``Δδ`` uncertainty exceeds
  :data:`SEPARABLE_STD_S`, the recording does not separate them, and the offset
  is the *effective* offset ``mean(v_k Δt_jk)`` at the recording's speeds (the comment says
  so).
- **Effective delay** ``δ_j`` (the mean of the probe's response [s]) from the bump's shape:
  a first-order lag adds its own third cumulant to a symmetric bump's. For the sampled
  first-order lag ``y_k = y_{k-1} + α (x_k − y_{k-1})``, ``q = 1 − α = exp(−h / τ)``, the
  third cumulant is ``q (1 + q) / (1 − q)³`` and the mean delay ``q / (1 − q)`` samples.
  The median third moment of the short, unsaturated bumps gives ``q``, hence ``δ`` and ``τ``;
  where the timing separates the probes' delay differences, they replace the shape's and
  only their common part comes from the shape. The shape's estimate is weak (a joint's
  own asymmetry is of the same size as the lag's): its uncertainty says how weak.

The bump footprint is :mod:`maglev_spd.shortstator.footprint_fit`'s.

Examples
--------
>>> delay_from_k3(1.339)  # the third cumulant of a 175 µs lag at 5 kHz [samples³]
0.47
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from maglev_spd.config import GapSensorConfig
from maglev_spd.errors import RecordingError
from maglev_spd.shortstator.bumps import ProbeBumps, RelativeCalibration

__all__ = [
    "MIN_CROSSINGS",
    "SEPARABLE_STD_S",
    "Crossings",
    "PointTiming",
    "ProbeTiming",
    "delay_from_k3",
    "group_crossings",
    "point_timing",
]

#: a point needs at least this many crossings with a speed to be calibrated
MIN_CROSSINGS = 6
#: the lag difference is identified where the fit's std is below this [s] (the lags'
#: differences span up to 150 µs)
SEPARABLE_STD_S = 20e-6
#: and the inverse speeds of the crossings spread by at least this fraction of their mean
MIN_INVERSE_SPEED_SPREAD = 0.05
#: a panel's length is the configured one alone within this fraction of its guess: from
#: the drawing's probe span (which the lags and the drawing's errors bias by a few %)
FIRST_PASS_TOL = 0.025
#: then from the first fit's offsets and lags
SECOND_PASS_TOL = 0.012
#: crossings slower than this carry no timing (bumps as slow as the gap's fluctuation) [m/s]
MIN_SPEED_MPS = 1.0
#: a bump counts towards the shape's lag when it lasts at most this many samples (std)
SHAPE_MAX_SD_SAMPLES = 8.0


def delay_from_k3(k3_samples3: float) -> float:
    """Mean delay [samples] of the sampled first-order lag whose third cumulant is
    ``k3_samples3`` (module docstring); 0 for a non-positive cumulant."""
    if not np.isfinite(k3_samples3) or k3_samples3 <= 0:
        return 0.0
    lo, hi = 0.0, 1.0 - 1e-9
    for _ in range(80):
        q = 0.5 * (lo + hi)
        if q * (1 + q) / (1 - q) ** 3 < k3_samples3:
            lo = q
        else:
            hi = q
    q = 0.5 * (lo + hi)
    return round(q / (1 - q), 2)


@dataclass(frozen=True)
class Crossings:
    """Joint crossings of one point: probe times [s] (crossings × probes, NaN where a probe
    has no bump), the index into each probe's bumps (-1: none), direction (+1/-1)."""

    t_s: np.ndarray
    bump_index: np.ndarray
    direction: np.ndarray


def group_crossings(
    bumps: dict[int, ProbeBumps], n_probes: int, offsets_mm: list[float]
) -> Crossings:
    """The bumps of each joint on the point's probes (module docstring)."""
    ref = min(bumps)
    tr = bumps[ref].t_s
    n = len(tr)
    times = np.full((n, n_probes), np.nan)
    index = np.full((n, n_probes), -1, dtype=np.int64)
    times[:, ref], index[:, ref] = tr, np.arange(n)
    span = max(abs(offsets_mm[-1] - offsets_mm[0]), 1.0)
    for k in range(n):
        gap_prev = tr[k] - tr[k - 1] if k > 0 else np.inf
        gap_next = tr[k + 1] - tr[k] if k + 1 < n else np.inf
        window = 0.1 * min(gap_prev, gap_next)
        if not np.isfinite(window):
            continue
        for j, b in bumps.items():
            if j == ref or len(b.t_s) == 0:
                continue
            reach = window * max(abs(offsets_mm[j] - offsets_mm[ref]) / span, 0.2) * 1.5
            near = np.flatnonzero(np.abs(b.t_s - tr[k]) <= min(reach, window))
            if len(near) == 1:
                times[k, j], index[k, j] = b.t_s[near[0]], near[0]
    last = max(bumps)
    direction = np.sign(times[:, last] - times[:, ref])
    direction = np.where(np.isfinite(direction), direction, 0.0)
    return Crossings(t_s=times, bump_index=index, direction=direction.astype(np.int64))


def crossing_speeds(
    cr: Crossings, guess_mps: np.ndarray, panel_lengths_m: list[float], ref: int, tol: float
) -> tuple[np.ndarray, np.ndarray]:
    """Signed speed [m/s] and acceleration [m/s²] at each crossing of the reference probe,
    from its panel times, each panel the configured length alone within ``tol`` (relative)
    of the guessed speeds times the panel's time (module docstring); NaN where it cannot
    be told."""
    t = cr.t_s[:, ref]
    n = len(t)
    guess = guess_mps
    lengths = np.asarray(sorted(panel_lengths_m))
    v_int = np.full(max(n - 1, 0), np.nan)
    for k in range(n - 1):
        d = cr.direction[k]
        if d == 0 or d != cr.direction[k + 1]:
            continue
        g = np.nanmean(np.abs(guess[k : k + 2]))
        if not np.isfinite(g):
            continue
        panel_t = t[k + 1] - t[k]
        approx = g * panel_t
        cand = lengths[np.abs(lengths - approx) <= tol * approx]
        if len(cand) == 1:
            v_int[k] = d * cand[0] / panel_t
    mid = 0.5 * (t[1:] + t[:-1])
    v = np.full(n, np.nan)
    acc = np.full(n, np.nan)
    for k in range(1, n - 1):
        a, b = v_int[k - 1], v_int[k]
        if np.isfinite(a) and np.isfinite(b):
            acc[k] = (b - a) / (mid[k] - mid[k - 1])
            v[k] = a + acc[k] * (t[k] - mid[k - 1])
    return v, acc


@dataclass(frozen=True)
class ProbeTiming:
    """One probe's offset [mm] and effective delay [s] (NaN: not estimated)."""

    offset_mm: float
    offset_std_mm: float
    delay_s: float
    delay_std_s: float
    delay_from: str
    lag_s: float
    crossings: int
    delay_difference_s: float = float("nan")
    delay_difference_std_s: float = float("nan")


@dataclass(frozen=True)
class PointTiming:
    """Every probe's timing estimate for one point, and the evidence."""

    probes: tuple[ProbeTiming, ...]
    reference_probe: int
    crossings: int
    separable: bool
    inverse_speed_spread: float
    speed_range_mps: tuple[float, float]
    crossing_table: Crossings
    crossing_speed_mps: np.ndarray


def _shape_delay(b: ProbeBumps, h: float) -> tuple[float, float, int]:
    """Effective delay [s] and its std from the bumps' median third moment."""
    sd = np.sqrt(b.var_s2) / h
    use = (~b.saturated) & (sd <= SHAPE_MAX_SD_SAMPLES)
    k3 = b.k3_s3[use] / h**3
    if len(k3) < 5:
        return float("nan"), float("nan"), len(k3)
    med = float(np.median(k3))
    std = 1.2533 * 1.4826 * float(np.median(np.abs(k3 - med))) / np.sqrt(len(k3))
    d = delay_from_k3(med) * h
    d_hi = delay_from_k3(med + std) * h
    d_lo = delay_from_k3(med - std) * h
    return d, max(0.5 * (d_hi - d_lo), 1e-7), len(k3)


def _lag_from_delay(delay_s: float, h: float) -> float:
    """``τ`` [s] of the sampled first-order lag whose mean delay is ``delay_s``."""
    if not np.isfinite(delay_s) or delay_s <= 0:
        return float("nan")
    return float(h / np.log1p(h / delay_s))


def _fit(x: np.ndarray, y: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Weighted line ``y = D x + c`` with robust refits; coefficients, covariance, used."""
    keep = np.isfinite(x) & np.isfinite(y)
    a = np.column_stack([x, np.ones(len(x))])
    coef = np.zeros(2)
    for _ in range(4):
        sw = np.sqrt(w[keep])
        coef, *_ = np.linalg.lstsq(a[keep] * sw[:, None], y[keep] * sw, rcond=None)
        r = (y - a @ coef) * np.sqrt(w)
        mad = float(np.median(np.abs(r[keep] - np.median(r[keep]))))
        new = np.isfinite(x) & np.isfinite(y) & (np.abs(r) <= 3.5 * 1.4826 * max(mad, 1e-12))
        if new.sum() < 4:
            break
        keep = new
    sw = np.sqrt(w[keep])
    ak = a[keep] * sw[:, None]
    r = y[keep] * sw - ak @ coef
    dof = max(int(keep.sum()) - 2, 1)
    cov = float(r @ r) / dof * np.linalg.pinv(ak.T @ ak)
    return coef, cov, int(keep.sum())


def _pass(
    cr: Crossings,
    guess: np.ndarray,
    panel_lengths_m: list[float],
    ref: int,
    healthy: list[int],
    tol: float,
) -> tuple[np.ndarray, np.ndarray, dict[int, tuple[np.ndarray, np.ndarray, int]]]:
    """Speeds from ``guess``, and every probe's fit ``Δt = D / v + Δδ`` against them."""
    v, acc = crossing_speeds(cr, guess, panel_lengths_m, ref, tol)
    good = np.isfinite(v) & (np.abs(v) >= MIN_SPEED_MPS)
    fits: dict[int, tuple[np.ndarray, np.ndarray, int]] = {}
    if good.sum() < 4:
        return v, good, fits
    w = v[good] ** 2 / np.median(v[good] ** 2)
    for j in healthy:
        if j != ref:
            dt = cr.t_s[good, j] - cr.t_s[good, ref]
            # the mean speed between the two probes' crossings: the speed at their middle
            v_mid = v[good] + acc[good] * 0.5 * np.nan_to_num(dt)
            fits[j] = _fit(1.0 / v_mid, dt, w)
    return v, good, fits


def point_timing(
    bumps: dict[int, ProbeBumps],
    cal: RelativeCalibration,
    sensor: GapSensorConfig,
    panel_lengths_m: list[float],
) -> PointTiming:
    """Offsets and delays of one point's probes (module docstring).

    Raises
    ------
    RecordingError
        Fewer than :data:`MIN_CROSSINGS` crossings with a speed.
    """
    h = 1.0 / sensor.sample_rate_hz
    offsets = list(sensor.probe_offsets_mm)
    n_probes = len(offsets)
    healthy = [j for j in range(n_probes) if cal.healthy[j] and j in bumps]
    if len(healthy) < 2:
        raise RecordingError("fewer than two healthy probes: nothing to time a joint with")
    ref, last = healthy[0], healthy[-1]
    cr = group_crossings({j: bumps[j] for j in healthy}, n_probes, offsets)
    dt_last = cr.t_s[:, last] - cr.t_s[:, ref]
    span_m = (offsets[last] - offsets[ref]) / 1000.0
    # first pass: the speed guessed from the drawing's span; second: from the first fit
    guess = np.abs(span_m / np.where(dt_last != 0, dt_last, np.nan))
    v, good, fits = _pass(cr, guess, panel_lengths_m, ref, healthy, FIRST_PASS_TOL)
    if last in fits:
        coef = fits[last][0]
        guess2 = np.abs(coef[0] / np.where(dt_last != coef[1], dt_last - coef[1], np.nan))
        v2, good2, fits2 = _pass(cr, guess2, panel_lengths_m, ref, healthy, SECOND_PASS_TOL)
        if good2.sum() >= good.sum():
            v, good, fits = v2, good2, fits2
    if good.sum() < MIN_CROSSINGS:
        raise RecordingError(
            f"only {int(good.sum())} joint crossings with a speed (need {MIN_CROSSINGS}): "
            "the recording is too short or too still to calibrate from"
        )
    x = 1.0 / v[good]
    spread = float(np.std(x) / np.mean(np.abs(x)))
    shape = {j: _shape_delay(bumps[j], h) for j in healthy}
    separable = (
        bool(fits)
        and spread >= MIN_INVERSE_SPEED_SPREAD
        and all(np.sqrt(max(cov[1, 1], 0.0)) < SEPARABLE_STD_S for _, cov, _ in fits.values())
    )
    # delays: the shape's common part, the timing's differences where separable
    delay: dict[int, tuple[float, float, str]] = {}
    if separable:
        diffs = {ref: (0.0, 0.0)} | {
            j: (float(c[1]), float(np.sqrt(max(cov[1, 1], 0.0)))) for j, (c, cov, _) in fits.items()
        }
        num = den = 0.0
        for j in healthy:
            d_s, s_s, _ = shape[j]
            if np.isfinite(d_s):
                wt = 1.0 / (s_s**2 + diffs[j][1] ** 2)
                num += wt * (d_s - diffs[j][0])
                den += wt
        base, base_std = (num / den, 1.0 / np.sqrt(den)) if den > 0 else (np.nan, np.nan)
        for j in healthy:
            delay[j] = (
                base + diffs[j][0],
                float(np.hypot(base_std, diffs[j][1])),
                "timing differences + bump shape",
            )
    else:
        for j in healthy:
            delay[j] = (shape[j][0], shape[j][1], "bump shape only")
    probes: list[ProbeTiming] = []
    for j in range(n_probes):
        if j not in healthy:
            nan = float("nan")
            probes.append(ProbeTiming(nan, nan, nan, nan, "not estimated", nan, 0))
            continue
        dd, dd_std = (0.0, 0.0) if j == ref else (float("nan"), float("nan"))
        if j in fits:
            dd = float(fits[j][0][1])
            dd_std = float(np.sqrt(max(fits[j][1][1, 1], 0.0)))
        d, d_std, src = delay[j]
        if j == ref:
            off, off_std, used = float(offsets[ref]), 0.0, int(good.sum())
        elif separable:
            coef, cov, used = fits[j]
            off = offsets[ref] + 1000.0 * float(coef[0])
            off_std = 1000.0 * float(np.sqrt(max(cov[0, 0], 0.0)))
        else:
            y = cr.t_s[good, j] - cr.t_s[good, ref]
            eff = v[good] * y * 1000.0
            keep = np.isfinite(eff)
            med = float(np.median(eff[keep]))
            mad = float(np.median(np.abs(eff[keep] - med)))
            keep &= np.abs(eff - med) <= 3.5 * 1.4826 * max(mad, 1e-9)
            used = int(keep.sum())
            off = offsets[ref] + float(np.mean(eff[keep]))
            off_std = float(np.std(eff[keep]) / np.sqrt(max(used, 1)))
        probes.append(
            ProbeTiming(
                offset_mm=float(off),
                offset_std_mm=float(off_std),
                delay_s=float(d),
                delay_std_s=float(d_std),
                delay_from=src,
                lag_s=_lag_from_delay(d, h),
                crossings=int(used),
                delay_difference_s=dd,
                delay_difference_std_s=dd_std,
            )
        )
    sp = np.abs(v[good])
    return PointTiming(
        probes=tuple(probes),
        reference_probe=ref + 1,
        crossings=int(good.sum()),
        separable=separable,
        inverse_speed_spread=spread,
        speed_range_mps=(float(sp.min()), float(sp.max())),
        crossing_table=cr,
        crossing_speed_mps=v,
    )
