"""The probes' bump footprint, fitted to the bumps of one recording.

A probe over a joint of width ``w`` reads the footprint's sensitivity integrated over the
joint's opening: ``A·[K(u + w/2) − K(u − w/2)] / [K(w/2) − K(−w/2)]`` with ``u`` the
probe's distance from the joint [mm] and ``K`` the footprint's cumulative sensitivity.
Two families are fitted to every usable bump (unsaturated, a speed known, at least
:data:`MIN_SAMPLES` samples), its time axis turned into distance with the crossing's
speed and the probe's first-order lag applied to the model:

- ``cylinder``: uniform over the diameter ``D``, falling linearly over a fringe ``f`` on
  each side (:func:`cylinder_cdf`);
- ``gaussian``: a Gaussian of full width at half maximum ``F`` (:func:`gaussian_cdf`).

The family with the smaller median residual wins. A cylinder's ``D`` and the joint's
``w`` enter the bump nearly symmetrically (a box of ``D`` convolved with a box of ``w``),
so one bump cannot tell them apart; the footprint is the one value common to every bump:
the ``x`` that minimises ``Σ min(|x − D_b|, |x − w_b|)`` over the bumps. The fringe and a
Gaussian's ``F`` are the medians over the bumps.

Examples
--------
>>> u = np.array([-100.0, 0.0, 100.0])
>>> cylinder_cdf(u, 30.0, 5.0).round(6).tolist(), gaussian_cdf(u, 30.0).round(6).tolist()
([0.0, 0.5, 1.0], [0.0, 0.5, 1.0])
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.optimize import least_squares
from scipy.signal import lfilter
from scipy.special import erf

__all__ = ["MIN_SAMPLES", "FootprintEstimate", "cylinder_cdf", "fit_footprint", "gaussian_cdf"]

#: a bump must span at least this many samples to be fitted
MIN_SAMPLES = 12
#: at most this many bumps are fitted per point (spread over the recording)
MAX_BUMPS = 16


def cylinder_cdf(u_mm: np.ndarray, diameter_mm: float, fringe_mm: float) -> np.ndarray:
    """Cumulative sensitivity of a cylinder of ``diameter_mm`` with a linear fringe [-]."""
    u = np.asarray(u_mm, dtype=np.float64)
    a = 0.5 * diameter_mm
    f = max(fringe_mm, 1e-6)
    b = a + f
    area = diameter_mm + f
    k = np.where(
        u <= -b,
        0.0,
        np.where(
            u <= -a,
            (u + b) ** 2 / (2 * f),
            np.where(
                u <= a, 0.5 * f + (u + a), np.where(u < b, area - (b - u) ** 2 / (2 * f), area)
            ),
        ),
    )
    return np.asarray(k / area, dtype=np.float64)


def gaussian_cdf(u_mm: np.ndarray, fwhm_mm: float) -> np.ndarray:
    """Cumulative sensitivity of a Gaussian footprint of full width at half maximum [-]."""
    sigma = fwhm_mm / 2.3548
    return np.asarray(0.5 * (1.0 + erf(np.asarray(u_mm) / (sigma * np.sqrt(2.0)))), np.float64)


@dataclass(frozen=True)
class FootprintEstimate:
    """The fitted footprint: family, its size [mm], and the evidence."""

    model: str
    diameter_mm: float
    fringe_mm: float
    fwhm_mm: float
    residual_cylinder: float
    residual_gaussian: float
    bumps: int

    @property
    def effective_width_mm(self) -> float:
        """Width over which the probe senses a joint [mm]: ``D + 2 f`` (cylinder), the
        width down to 5 % sensitivity, ``2.08 F`` (Gaussian)."""
        if self.model == "gaussian":
            return 2.08 * self.fwhm_mm
        return self.diameter_mm + 2.0 * self.fringe_mm


def _shape(u: np.ndarray, w: float, k: Callable[..., np.ndarray], *par: float) -> np.ndarray:
    hw = 0.5 * w
    norm = float(k(np.array([hw]), *par)[0] - k(np.array([-hw]), *par)[0])
    return np.asarray((k(u + hw, *par) - k(u - hw, *par)) / max(norm, 1e-9))


def _fit_one(
    t_s: np.ndarray, y: np.ndarray, v_mps: float, alpha: float, family: str
) -> tuple[np.ndarray, float]:
    """Fit one bump; parameters and the RMS residual relative to its peak."""
    peak = float(y.max())
    t0 = float((t_s * np.clip(y, 0, None)).sum() / max(np.clip(y, 0, None).sum(), 1e-12))
    speed_mm_s = abs(v_mps) * 1000.0

    def model(p: np.ndarray) -> np.ndarray:
        u = (t_s - p[1]) * speed_mm_s
        if family == "cylinder":
            m = p[0] * _shape(u, p[2], cylinder_cdf, p[3], p[4])
        else:
            m = p[0] * _shape(u, p[2], gaussian_cdf, p[3])
        if alpha < 1.0:
            m, _ = lfilter([alpha], [1.0, alpha - 1.0], m, zi=[0.0])
        return np.asarray(m)

    dur_mm = (t_s[-1] - t_s[0]) * speed_mm_s
    best: tuple[np.ndarray, float] | None = None
    starts = [(0.3, 0.5)] if family == "cylinder" else [(0.3, 0.3)]
    # (joint width, footprint) as fractions of the window's length
    for fw, fd in starts:
        if family == "cylinder":
            p0 = [peak, t0, fw * dur_mm, fd * dur_mm, 0.05 * dur_mm]
            lo, hi = [0.0, t_s[0], 1.0, 2.0, 0.0], [5 * peak, t_s[-1], 150.0, 150.0, 60.0]
        else:
            p0 = [peak, t0, fw * dur_mm, fd * dur_mm]
            lo, hi = [0.0, t_s[0], 1.0, 2.0], [5 * peak, t_s[-1], 150.0, 150.0]
        p0 = list(np.clip(p0, np.array(lo) + 1e-9, np.array(hi) - 1e-9))
        try:
            r = least_squares(lambda p: model(p) - y, p0, bounds=(lo, hi), max_nfev=150)
        except ValueError:
            continue
        rms = float(np.sqrt(np.mean(r.fun**2))) / max(peak, 1e-9)
        if best is None or rms < best[1]:
            best = (r.x, rms)
    if best is None:
        return np.full(5, np.nan), float("inf")
    return best


def fit_footprint(
    bumps: list[tuple[np.ndarray, np.ndarray, float, float]],
) -> FootprintEstimate | None:
    """Fit both families to the bumps ``(t_s, profile_mm, speed_mps, alpha)`` (``alpha`` the
    probe's first-order lag coefficient, 1 for none); None when fewer than five bumps."""
    use = [b for b in bumps if len(b[0]) >= MIN_SAMPLES and abs(b[2]) > 0]
    if len(use) < 5:
        return None
    if len(use) > MAX_BUMPS:
        pick = np.linspace(0, len(use) - 1, MAX_BUMPS).round().astype(int)
        use = [use[i] for i in pick]
    cyl, gau = [], []
    for t_s, y, v, alpha in use:
        cyl.append(_fit_one(t_s, y, v, alpha, "cylinder"))
        gau.append(_fit_one(t_s, y, v, alpha, "gaussian"))
    rc = float(np.median([r for _, r in cyl]))
    rg = float(np.median([r for _, r in gau]))
    dw = np.array([(p[3], p[2]) for p, r in cyl if np.isfinite(r)])
    grid = np.arange(2.0, 100.0, 0.25)
    cost = np.minimum(
        np.abs(grid[:, None] - dw[None, :, 0]), np.abs(grid[:, None] - dw[None, :, 1])
    )
    diameter = float(grid[np.argmin(cost.sum(axis=1))])
    fringe = float(np.median([p[4] for p, r in cyl if np.isfinite(r)]))
    fwhm = float(np.median([p[3] for p, r in gau if np.isfinite(r)]))
    return FootprintEstimate(
        model="cylinder" if rc <= rg else "gaussian",
        diameter_mm=diameter,
        fringe_mm=fringe,
        fwhm_mm=fwhm,
        residual_cylinder=rc,
        residual_gaussian=rg,
        bumps=len(use),
    )
