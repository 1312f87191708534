"""Light-weight offline extraction of each probe's joint bumps, for commissioning.

:mod:`maglev_spd.shortstator.calibration` needs, per probe, the calibration of its reading
against the others and, per bump, the moments of the whole bump (centroid, variance, third
central moment), including the lag's exponential tail. The streaming crossing detector
(:class:`~maglev_spd.shortstator.joints.CrossingDetector`) times bumps from their part above
a threshold, which drops the tail, so the calibration extracts its own (offline, one
recording at a time):

1. **Relative gain and baseline.** Between bumps every probe of a point reads the same
   magnet gap ``z``: ``s_j = a_j r + c_j`` with ``r`` the median of the probes. A fit over
   the samples where no probe is in a bump gives ``a_j`` and ``c_j``; with ``ā``, ``c̄`` their
   means over the healthy probes, probe ``j`` reads ``g_j s̄ + b_j`` with ``g_j = a_j / ā``
   and ``b_j = c_j − g_j c̄`` (``s̄`` the probes' mean reading). Only this relative gauge is
   identifiable: the absolute gap needs a reference gap. Uncertainties are the spread of
   the estimates over eight blocks of the recording over √8.
2. **Excess.** Each probe's calibrated reading less the mean of the healthy probes that
   are not in a bump (linearly interpolated where all are): the bump alone, free of the
   gap's fluctuation and the controller's reaction, even where close probes are over one
   joint at once.
3. **Bumps.** Runs of excess above :data:`DETECT_MM` whose peak reaches :data:`PEAK_MM`,
   widened until the excess falls below 2 % of the peak (the lag's tail), the level before
   and after (a panel height step) removed as a ramp along the bump's cumulative area.

Examples
--------
>>> fs = 5000.0
>>> t = np.arange(5000) / fs
>>> z = 8.0 + 0.5 * np.sin(2 * np.pi * 1.3 * t)
>>> bump = lambda tc: 12.0 * np.exp(-0.5 * ((t - tc) / 0.002) ** 2)
>>> s = np.array([1.05 * (z + bump(0.3 + 0.01 * j)) + 0.2 * j for j in range(4)])
>>> cal = relative_calibration(s, np.ones(4, bool))
>>> np.round(cal.gain, 3).tolist(), np.round(cal.baseline_mm, 3).tolist()
([1.0, 1.0, 1.0, 1.0], [-0.3, -0.1, 0.1, 0.3])
>>> b = extract_bumps(t, s, cal)
>>> [round(float(x), 4) for x in b[1].t_s]
[0.31]
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "DETECT_MM",
    "PEAK_MM",
    "ProbeBumps",
    "RelativeCalibration",
    "excess_mm",
    "extract_bumps",
    "relative_calibration",
]

#: a bump starts where the excess exceeds this [mm]
DETECT_MM = 3.0
#: and counts when its peak reaches this [mm] (bumps are 10-20 mm high)
PEAK_MM = 5.0
#: the bump's window extends while the excess exceeds this fraction of its peak
TAIL_FRACTION = 0.02
_BLOCKS = 8


@dataclass(frozen=True)
class RelativeCalibration:
    """Per-probe ``s_j = a_j r + c_j`` and its relative gauge ``g_j``, ``b_j`` [mm]."""

    a: np.ndarray
    c_mm: np.ndarray
    gain: np.ndarray
    gain_std: np.ndarray
    baseline_mm: np.ndarray
    baseline_std_mm: np.ndarray
    healthy: np.ndarray
    quiet_samples: int


@dataclass(frozen=True)
class ProbeBumps:
    """One probe's bumps: centroid [s], variance [s²], third central moment [s³], area
    [mm·s], peak [mm], samples in the window, saturated (the raw reading flat at its top),
    the window's first and end sample, and the bump's profile there (level removed) [mm]."""

    t_s: np.ndarray
    var_s2: np.ndarray
    k3_s3: np.ndarray
    area_mm_s: np.ndarray
    peak_mm: np.ndarray
    samples: np.ndarray
    saturated: np.ndarray
    windows: list[tuple[int, int]]
    profiles_mm: list[np.ndarray]


def _fit_line(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    a = np.column_stack([x, np.ones(len(x))])
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    return float(coef[0]), float(coef[1])


def _in_bump(excess: np.ndarray, healthy: np.ndarray, dilate: int) -> np.ndarray:
    """Per probe, samples within ``dilate`` of an excess above :data:`DETECT_MM`."""
    hot = excess > DETECT_MM
    hot[~healthy] = False
    if dilate > 0:
        kernel = np.ones(2 * dilate + 1)
        hot = np.array([np.convolve(h, kernel, mode="same") > 0 for h in hot])
    return hot


def relative_calibration(
    s: np.ndarray, healthy: np.ndarray, dilate: int = 20
) -> RelativeCalibration:
    """Fit ``s_j = a_j r + c_j`` over the samples where no healthy probe is in a bump.

    Parameters
    ----------
    s
        Readings, probes × samples [mm].
    healthy
        Probes to use (a dead probe's fit is NaN).
    dilate
        Samples kept away from a bump on each side.
    """
    n_probes, n = s.shape
    a = np.full(n_probes, np.nan)
    c = np.full(n_probes, np.nan)
    r = np.median(s[healthy], axis=0)
    quiet = np.ones(n, bool)
    for _ in range(2):
        ex = np.full_like(s, 0.0)
        for j in np.flatnonzero(healthy):
            if np.isfinite(a[j]):
                ex[j] = s[j] - (a[j] * r + c[j])
            else:
                ex[j] = s[j] - r - np.median(s[j] - r)
        hot = _in_bump(ex, healthy, dilate)
        quiet = np.asarray(~hot.any(axis=0))
        if quiet.sum() < 100:
            quiet = np.ones(n, bool)
        for j in np.flatnonzero(healthy):
            a[j], c[j] = _fit_line(r[quiet], s[j][quiet])
    idx = np.flatnonzero(quiet)
    blocks = [b for b in np.array_split(idx, _BLOCKS) if len(b) > 50]
    gains, bases = [], []
    for part in [idx, *blocks]:
        ab = np.array(
            [
                _fit_line(r[part], s[j][part]) if healthy[j] else (np.nan, np.nan)
                for j in range(n_probes)
            ]
        )
        g = ab[:, 0] / np.nanmean(ab[healthy, 0])
        gains.append(g)
        bases.append(ab[:, 1] - g * np.nanmean(ab[healthy, 1]))
    spread = max(len(blocks), 2)
    gain_std = np.full(n_probes, np.nan)
    base_std = np.full(n_probes, np.nan)
    if len(gains) > 2:
        gain_std[healthy] = np.std(np.array(gains[1:])[:, healthy], axis=0) / np.sqrt(spread)
        base_std[healthy] = np.std(np.array(bases[1:])[:, healthy], axis=0) / np.sqrt(spread)
    return RelativeCalibration(
        a=a,
        c_mm=c,
        gain=gains[0],
        gain_std=gain_std,
        baseline_mm=bases[0],
        baseline_std_mm=base_std,
        healthy=healthy.copy(),
        quiet_samples=int(quiet.sum()),
    )


def excess_mm(s: np.ndarray, cal: RelativeCalibration, dilate: int = 20) -> np.ndarray:
    """Each probe's calibrated reading less the mean of the healthy probes out of a bump
    (module docstring, step 2); NaN for probes not healthy."""
    healthy = cal.healthy
    y = np.full_like(s, np.nan, dtype=np.float64)
    for j in np.flatnonzero(healthy):
        y[j] = (s[j] - cal.c_mm[j]) / cal.a[j]
    ref = np.median(y[healthy], axis=0)
    for _ in range(2):
        hot = _in_bump(y - ref, healthy, dilate)
        cold = (~hot) & healthy[:, None]
        count = cold.sum(axis=0)
        total = np.where(cold, np.nan_to_num(y), 0.0).sum(axis=0)
        ok = count > 0
        k = np.arange(s.shape[1])
        if ok.any():
            ref = np.interp(k, k[ok], total[ok] / count[ok])
    return y - ref


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def extract_bumps(
    t: np.ndarray,
    s: np.ndarray,
    cal: RelativeCalibration,
    top_mm: float | None = None,
) -> dict[int, ProbeBumps]:
    """Every healthy probe's bumps (0-based probe index -> :class:`ProbeBumps`).

    ``top_mm``: the reading's upper clip (a bump whose raw reading reaches it is flagged
    saturated); default: each probe's own maximum.
    """
    ex = excess_mm(s, cal)
    n = s.shape[1]
    out: dict[int, ProbeBumps] = {}
    for j in np.flatnonzero(cal.healthy):
        e = ex[j]
        top = float(np.max(s[j])) if top_mm is None else min(top_mm, float(np.max(s[j])))
        lsb = max(float(np.median(np.diff(np.unique(s[j][: min(n, 20000)])))), 1e-6)
        runs = [(a, b) for a, b in _runs(e > DETECT_MM) if b - a >= 2 and e[a:b].max() >= PEAK_MM]
        cols: dict[str, list[float]] = {
            k: [] for k in ("t", "var", "k3", "area", "peak", "samples", "sat")
        }
        windows: list[tuple[int, int]] = []
        profiles: list[np.ndarray] = []
        prev_end = 0
        for i, (a, b) in enumerate(runs):
            peak = float(e[a:b].max())
            floor = TAIL_FRACTION * peak
            nxt = runs[i + 1][0] if i + 1 < len(runs) else n
            # walk out while the excess still falls (a panel's height step leaves a level
            # that would otherwise hold the window open), at most 0.6 core lengths
            cap = max(int(0.6 * (b - a)), 4)
            lo = a
            while lo > max(prev_end, a - cap) and floor < e[lo - 1] < e[lo]:
                lo -= 1
            hi = b
            while hi < min(nxt, b + cap) and floor < e[hi] < e[hi - 1]:
                hi += 1
            margin = 2
            lo, hi = max(lo - margin, prev_end), min(hi + margin, nxt)
            prev_end = hi
            if lo < 3 or hi > n - 3:
                continue
            before = float(np.median(e[max(lo - 5, 0) : lo]))
            after = float(np.median(e[hi : hi + 5]))
            seg = e[lo:hi] - before
            for _ in range(2):
                cum = np.cumsum(np.clip(seg, 0.0, None))
                frac = cum / cum[-1] if cum[-1] > 0 else np.linspace(0, 1, len(seg))
                seg = e[lo:hi] - before - (after - before) * frac
            area = float(seg.sum())
            if area <= 0:
                continue
            tt = t[lo:hi]
            tc = float((tt * seg).sum() / area)
            du = tt - tc
            raw = s[j][lo:hi]
            cols["t"].append(tc)
            cols["var"].append(float((du**2 * seg).sum() / area))
            cols["k3"].append(float((du**3 * seg).sum() / area))
            cols["area"].append(area * float(np.median(np.diff(tt))))
            cols["peak"].append(peak)
            cols["samples"].append(hi - lo)
            cols["sat"].append(float((raw >= top - 1.5 * lsb).sum() >= 3))
            windows.append((lo, hi))
            profiles.append(seg.astype(np.float32))
        out[int(j)] = ProbeBumps(
            t_s=np.asarray(cols["t"]),
            var_s2=np.asarray(cols["var"]),
            k3_s3=np.asarray(cols["k3"]),
            area_mm_s=np.asarray(cols["area"]),
            peak_mm=np.asarray(cols["peak"]),
            samples=np.asarray(cols["samples"], dtype=np.int64),
            saturated=np.asarray(cols["sat"], dtype=bool),
            windows=windows,
            profiles_mm=profiles,
        )
    return out
