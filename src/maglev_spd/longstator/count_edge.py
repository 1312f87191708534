"""Each sensor's count edge, estimated from its own signals: where it lies off the phase
wrap, and how many samples the count register lags the phase register.

A quadrature counter steps where its comparators switch, which is not exactly where the
sensor's own atan2 phase wraps: the edge sits ``m`` degrees past the wrap (the comparators'
alignment, up to ±6°, plus their hysteresis), and the count register may be read ``L``
samples late (0-3). Where the count steps, the phase read at that sample is the edge's
offset plus the travel since the edge was crossed, the register's lag plus the part
``u`` of a sample between the crossing and the next sample (``u`` in [0, 1), ½ on
average):

    φ_k = m + v_k (L + u)      (forward; mirrored, ``60 - φ``, in reverse)

with ``v_k`` the phase's step per sample there. A least-squares fit over the count steps
gives ``m`` [deg] and ``L`` [samples] (the fitted slope less ½). Its regressor is the
phase step *before* the count step's sample, ``φ_{k-1} - φ_{k-2}``: the step into
sample ``k`` shares ``φ_k``'s noise, which alone makes a slope of ½ (a lag of 0) with a
small uncertainty at a constant speed. Count steps inside a gap's distortion read a phase
that says nothing about the edge: two refits leave out the steps more than 3.5 robust σ
off the line.

What the data cannot tell, the estimate says (:attr:`CountEdgeEstimate.lag_separable`):

- **Constant speed.** ``L`` is told apart from ``m`` only by the spread of the true speeds
  over the count steps. The regressor's own noise (2 phase samples' worth, measured from
  the second differences of the phase, ``Var(Δ²φ) = 3 Var(Δφ)`` for white phase noise)
  is taken out of that spread, and the slope corrected for it (errors in variables); where
  the true spread is less than that noise the two are one number: the lag is not
  estimated (NaN, uncertainty ∞) and the offset only bounded, ``m`` in
  ``φ̄ - v̄ (L + ½)`` over ``L`` in 0..:data:`MAX_LAG_SAMPLES` (its midpoint, with the
  uniform spread of that interval as its uncertainty). Where it is told, its uncertainty
  is no smaller than a jackknife over runs of successive count steps gives: steps that
  err together (inside a gap's distortion the phase slows and shifts at once) would
  otherwise carry the slope with a small least-squares uncertainty.
- **Speed.** The phase at a count step is known modulo a period: where
  ``EDGE_RANGE_DEG + |v| (MAX_LAG_SAMPLES + 1)`` reaches 30°, a step's phase may have
  wrapped into the other half-period, and the line no longer holds. Such steps are left
  out; with too few others left, neither ``m`` nor ``L`` is estimated.

:func:`count_edge_steps` and :func:`fit_count_edge` are the maths;
:class:`CountEdgeEstimator` applies them online (the last :data:`BUFFER_STEPS` count steps,
streamed, refitted every :data:`REFIT_STEPS` of them), and
:func:`~maglev_spd.longstator.calibration.calibrate_longstator` over a whole recording.

Examples
--------
>>> import numpy as np
>>> k = np.arange(8000)
>>> true = 60.0 * 400 + 0.3 * k + 0.0002 * k**2            # accelerating
>>> lagged = np.r_[np.full(2, true[0]), true[:-2]]          # the count 2 samples late
>>> est = CountEdgeEstimator()
>>> _ = est.process(np.mod(true, 60.0), (lagged // 60).astype(int))
>>> e = est.estimate
>>> e.lag_separable, round(e.register_lag_samples), abs(e.edge_offset_deg) < 0.5
(True, 2, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from maglev_spd.stage import Outputs, Stage

__all__ = [
    "BUFFER_STEPS",
    "EDGE_RANGE_DEG",
    "JACKKNIFE_GROUPS",
    "MAX_LAG_SAMPLES",
    "MIN_COUNT_STEPS",
    "REFIT_STEPS",
    "SPEED_WINDOW_SAMPLES",
    "CountEdgeEstimate",
    "CountEdgeEstimator",
    "count_edge_steps",
    "edge_band_deg",
    "fit_count_edge",
]

#: a sensor needs at least this many count steps for its count edge to be estimated
MIN_COUNT_STEPS = 20
#: the online estimator fits the last this many count steps
BUFFER_STEPS = 512
#: ... and refits them every this many count steps (the per-sample band it reports)
REFIT_STEPS = 32
#: the speed at a count step is the mean over this many samples before it
SPEED_WINDOW_SAMPLES = 8
#: the largest register lag a sensor may have [samples]
MAX_LAG_SAMPLES = 3
#: the physical range of a count edge's offset from its phase wrap [deg]: an estimate
#: beyond it is not one, and a count step's phase beyond it plus the lag's travel may
#: have wrapped
EDGE_RANGE_DEG = 15.0
#: runs of successive count steps the lag's jackknife uncertainty leaves out in turn
JACKKNIFE_GROUPS = 8
# the columns of a stored count step
_PAST, _STEP, _D2 = range(3)


@dataclass(frozen=True)
class CountEdgeEstimate:
    """One sensor's count edge: offset from the phase wrap and register lag.

    ``lag_separable`` says whether the count steps told the lag apart from the offset
    (module docstring); where not, ``register_lag_samples`` is NaN with an infinite
    uncertainty, and ``edge_offset_deg`` is the midpoint of the offsets the lag's range
    leaves (NaN, uncertainty ∞, where the phase at a count step may have wrapped).
    ``mean_step_deg`` is the mean speed over the count steps used [deg/sample]; ``reason``
    says why the lag is not separable ("" where it is).
    """

    edge_offset_deg: float
    edge_offset_std_deg: float
    register_lag_samples: float
    register_lag_std_samples: float
    count_steps: int
    lag_separable: bool = True
    mean_step_deg: float = float("nan")
    reason: str = ""

    def describe(self) -> str:
        """One line: the edge and the lag with their uncertainties, or why not.

        Examples
        --------
        >>> CountEdgeEstimate(1.2, 0.1, 2.0, 0.05, 300).describe()
        '+1.20 +- 0.10 deg from the phase wrap, register lag 2.00 +- 0.05 samples (300 count steps)'
        """
        steps = f"({self.count_steps} count steps)"
        if self.lag_separable:
            return (
                f"{self.edge_offset_deg:+.2f} +- {self.edge_offset_std_deg:.2f} deg from the "
                f"phase wrap, register lag {self.register_lag_samples:.2f} +- "
                f"{self.register_lag_std_samples:.2f} samples {steps}"
            )
        if np.isfinite(self.edge_offset_deg):
            edge = (
                f"{self.edge_offset_deg:+.2f} +- {self.edge_offset_std_deg:.2f} deg from the "
                "phase wrap (for a register lag of 0-3 samples)"
            )
        else:
            edge = "edge offset not estimated"
        return f"{edge}; register lag not separable: {self.reason} {steps}"


@njit(cache=True)
def _steps_kernel(
    phase: np.ndarray, raw: np.ndarray, modulus: int, steps: np.ndarray, seen: np.ndarray,
    last_phase: np.ndarray, last_count: np.ndarray, out: np.ndarray, stop_at: int,
) -> int:  # pragma: no cover - compiled  # fmt: skip
    """:func:`count_edge_steps` streamed into the ring ``steps`` (``seen`` count steps so
    far); ``last_phase`` = a ring of the last ``SPEED_WINDOW_SAMPLES + 1`` phases,
    unwrapped by their steps, then the samples seen, and ``last_count`` = ``[unwrapped
    count, raw count, has one]`` carry the samples before the block. Stops after the
    sample at which ``seen`` reaches ``stop_at``; returns the samples consumed."""
    half = modulus // 2
    w = SPEED_WINDOW_SAMPLES
    for s in range(phase.shape[0]):
        r = raw[s] % modulus
        if last_count[2] == 0:
            last_count[0] = r
            last_count[1] = r
            last_count[2] = 1
        d = r - last_count[1]
        d = (d + half) % modulus - half
        seen_samples = int(last_phase[w + 2])
        if d != 0 and seen_samples > w:
            past = phase[s] if d > 0 else 60.0 - phase[s]
            past -= 60.0 * np.round(past / 60.0)
            # the mean speed over the w samples before this one (its phase noise is not
            # this phase's, and the phase's own periodic errors average out), and the
            # second difference before it (the phase noise)
            j1 = (seen_samples - 1) % (w + 1)
            j0 = seen_samples % (w + 1)
            j2 = (seen_samples - 2) % (w + 1)
            j3 = (seen_samples - 3) % (w + 1)
            k = seen[0] % steps.shape[0]
            steps[k, 0] = past
            steps[k, 1] = abs(last_phase[j1] - last_phase[j0]) / w
            steps[k, 2] = last_phase[j1] - 2.0 * last_phase[j2] + last_phase[j3]
            seen[0] += 1
        last_count[0] += d
        last_count[1] = r
        # the phase unwrapped by its steps (modulo a period each) in a ring of w + 1
        if seen_samples == 0:
            u = phase[s]
        else:
            prev = last_phase[(seen_samples - 1) % (w + 1)]
            u = prev + (phase[s] - prev + 30.0) % 60.0 - 30.0
        last_phase[seen_samples % (w + 1)] = u
        last_phase[w + 2] = seen_samples + 1
        out[s] = seen[0]
        if seen[0] >= stop_at:
            return s + 1
    return phase.shape[0]


def count_edge_steps(
    phase: np.ndarray, count_unwrapped: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(past_deg, step_deg, d2_deg)`` at every count step of one sensor
    (``count_unwrapped`` changes from the sample before, with three samples before it):
    the phase read there as the distance past the wrap in the direction of the step, in
    [-30°, 30°); the speed before it, ``|φ_{k-1} - φ_{k-2}|`` [deg/sample]; and the second
    difference before that, ``φ_{k-1} - 2 φ_{k-2} + φ_{k-3}`` (modulo one period each).

    Examples
    --------
    >>> import numpy as np
    >>> k = np.arange(20)
    >>> phase = (34.0 + 8.0 * k) % 60.0                    # 8°/sample, wraps at k = 4, 11, 19
    >>> count = 3 + np.r_[0, (34.0 + 8.0 * k[:-1]) // 60]  # each count step one sample late
    >>> count_edge_steps(phase, count)  # only the step at k = 12 has its speed window behind it
    (array([10.]), array([8.]), array([0.]))
    """
    phase = np.asarray(phase, np.float64)
    n = np.asarray(count_unwrapped, np.int64)
    steps = np.empty((len(phase), 3))
    seen = np.zeros(1, np.int64)
    # an unwrapped count never wraps: any modulus beyond its range
    _steps_kernel(
        phase, n, 1 << 62, steps, seen, np.zeros(SPEED_WINDOW_SAMPLES + 3), np.zeros(3, np.int64),
        np.empty(len(phase), np.int64), 1 << 62,
    )  # fmt: skip
    k = int(seen[0])
    return steps[:k, _PAST].copy(), steps[:k, _STEP].copy(), steps[:k, _D2].copy()


def _robust_line(past: np.ndarray, v: np.ndarray) -> np.ndarray:
    """The count steps kept by two refits of ``past = m + b v`` (3.5 robust σ)."""
    a = np.column_stack([np.ones(len(past)), v])
    keep = np.ones(len(past), bool)
    for _ in range(3):
        coef, *_ = np.linalg.lstsq(a[keep], past[keep], rcond=None)
        resid = past - a @ coef
        mad = float(np.median(np.abs(resid[keep] - np.median(resid[keep]))))
        keep = np.abs(resid) <= 3.5 * 1.4826 * max(mad, 1e-9)
        if keep.sum() < MIN_COUNT_STEPS:
            keep[:] = True
            break
    return keep


def fit_count_edge(
    past_deg: np.ndarray, step_deg: np.ndarray, d2_deg: np.ndarray | None = None
) -> CountEdgeEstimate | None:
    """Fit ``φ_k = m + v_k (L + u)`` over count steps (module docstring); None with fewer
    than :data:`MIN_COUNT_STEPS` of them.

    ``d2_deg`` (the second differences before each step, :func:`count_edge_steps`) gives
    the regressor's noise; None: a noise-free regressor.

    Examples
    --------
    >>> import numpy as np
    >>> v = np.linspace(1.0, 3.0, 40)
    >>> e = fit_count_edge(1.5 + 2.5 * v, v)           # edge 1.5° past the wrap, lag 2
    >>> round(e.edge_offset_deg, 3), round(e.register_lag_samples, 3)
    (1.5, 2.0)
    >>> e = fit_count_edge(1.5 + 2.5 * np.full(40, 2.0), np.full(40, 2.0))  # constant speed
    >>> e.lag_separable, e.register_lag_std_samples, e.reason
    (False, inf, 'the speed hardly varied over the count steps')
    """
    past_all = np.asarray(past_deg, np.float64)
    v_all = np.asarray(step_deg, np.float64)
    d2_all = np.zeros(len(past_all)) if d2_deg is None else np.asarray(d2_deg, np.float64)
    if len(past_all) < MIN_COUNT_STEPS:
        return None
    # a step's phase may have wrapped where the edge's range plus the lag's travel
    # reaches half a period: those steps do not lie on the line
    safe = EDGE_RANGE_DEG + v_all * (MAX_LAG_SAMPLES + 1) < 30.0
    if safe.sum() < MIN_COUNT_STEPS:
        return CountEdgeEstimate(
            edge_offset_deg=float("nan"),
            edge_offset_std_deg=float("inf"),
            register_lag_samples=float("nan"),
            register_lag_std_samples=float("inf"),
            count_steps=len(past_all),
            lag_separable=False,
            mean_step_deg=float(np.mean(v_all)),
            reason="too fast: the phase at a count step is known only modulo a period",
        )
    past, v, d2 = past_all[safe], v_all[safe], d2_all[safe]
    keep = _robust_line(past, v)
    past, v, d2 = past[keep], v[keep], d2[keep]
    n = len(past)
    v_mean = float(np.mean(v))
    var_obs = float(np.var(v))
    # the regressor's noise: Var(mean step over w) = 2 σ_φ² / w² = Var(Δ²φ) / (3 w²)
    # for white phase noise (robust)
    d2_mad = float(np.median(np.abs(d2 - np.median(d2))))
    var_noise = (1.4826 * d2_mad) ** 2 / (3.0 * SPEED_WINDOW_SAMPLES**2)
    var_true = var_obs - var_noise
    p_mean = float(np.mean(past))
    if var_true <= var_noise or var_true <= 0.0:
        # lag and offset are one number: p̄ = m + v̄ (L + ½), L in 0..MAX_LAG_SAMPLES
        resid = past - p_mean
        se = float(np.sqrt(float(resid @ resid) / max(n - 1, 1) / n))
        half_range = 0.5 * MAX_LAG_SAMPLES * v_mean
        return CountEdgeEstimate(
            edge_offset_deg=p_mean - v_mean * (0.5 * MAX_LAG_SAMPLES + 0.5),
            edge_offset_std_deg=float(np.sqrt(se**2 + half_range**2 / 3.0)),
            register_lag_samples=float("nan"),
            register_lag_std_samples=float("inf"),
            count_steps=n,
            lag_separable=False,
            mean_step_deg=v_mean,
            reason="the speed hardly varied over the count steps",
        )
    # errors in variables: the least-squares slope is attenuated by var_true / var_obs
    lam = var_true / var_obs
    cov_vp = float(np.mean((v - v_mean) * (past - p_mean)))
    b = cov_vp / var_true
    m = p_mean - b * v_mean
    resid = past - m - b * v
    sigma2 = float(resid @ resid) / max(n - 2, 1)
    se_b = float(np.sqrt(sigma2 / (n * var_obs))) / lam
    # ... and no smaller than a delete-a-group jackknife over JACKKNIFE_GROUPS runs of
    # successive count steps says: steps that err together (a gap's distortion slows the
    # phase and shifts it at once) are not independent, and may carry the slope alone
    se_b = max(se_b, _jackknife_slope_se(past, v, var_noise))
    se_m = float(np.sqrt(sigma2 / n + (v_mean * se_b) ** 2))
    # the count edge falls between two samples: at the sample that shows the step, the
    # phase has moved on by u (½ on average) of a sample's travel, which the slope carries
    return CountEdgeEstimate(
        edge_offset_deg=float(m),
        edge_offset_std_deg=se_m,
        register_lag_samples=float(b) - 0.5,
        register_lag_std_samples=se_b,
        count_steps=n,
        lag_separable=True,
        mean_step_deg=v_mean,
    )


def _jackknife_slope_se(past: np.ndarray, v: np.ndarray, var_noise: float) -> float:
    """The delete-a-group jackknife standard error of the corrected slope, over
    :data:`JACKKNIFE_GROUPS` runs of successive count steps (∞ where a group's removal
    leaves no speed spread above the noise)."""
    groups = np.array_split(np.arange(len(past)), JACKKNIFE_GROUPS)
    slopes = []
    for g in groups:
        keep = np.ones(len(past), bool)
        keep[g] = False
        pv, vv = past[keep], v[keep]
        var_true = float(np.var(vv)) - var_noise
        if var_true <= 0.0:
            return float("inf")
        slopes.append(float(np.mean((vv - vv.mean()) * (pv - pv.mean()))) / var_true)
    k = len(slopes)
    s = np.asarray(slopes)
    return float(np.sqrt((k - 1) / k * float(np.sum((s - s.mean()) ** 2))))


def edge_band_deg(e: CountEdgeEstimate | None) -> float:
    """How far from its phase wrap a count edge lies, as far as ``e`` tells it [deg]:
    ``|m| + 3 σ_m`` where the offset is estimated within 0.5° and inside
    :data:`EDGE_RANGE_DEG`, else NaN (not known).

    Examples
    --------
    >>> round(edge_band_deg(CountEdgeEstimate(-4.0, 0.1, 1.0, 0.05, 300)), 2)
    4.3
    """
    if e is None or not e.edge_offset_std_deg < 0.5 or not abs(e.edge_offset_deg) <= EDGE_RANGE_DEG:
        return float("nan")
    return abs(e.edge_offset_deg) + 3.0 * e.edge_offset_std_deg


class CountEdgeEstimator(Stage):
    """Online count-edge estimate of one sensor from its raw phase and count.

    ``process(phase, count)`` keeps the last :data:`BUFFER_STEPS` count steps
    (:func:`count_edge_steps`, the count unwrapped at ``count_modulus``, the samples before
    a block kept in the state) and refits them every :data:`REFIT_STEPS` count steps;
    :attr:`estimate` fits them now (:func:`fit_count_edge`).

    Parameters
    ----------
    count_modulus
        Modulus at which the firmware counter wraps [counts].

    Notes
    -----
    ``process`` returns ``count_steps`` (the count steps seen so far, per sample) and
    ``edge_band_deg`` (:func:`edge_band_deg` of the last refit, per sample; NaN until one
    tells it). Both depend on the samples so far only, not on the blocks.
    """

    latency_samples = 0

    def __init__(self, count_modulus: int = 65536) -> None:
        self.count_modulus = int(count_modulus)
        super().__init__()

    def _reset(self) -> None:
        self._state = {
            "steps": np.zeros((BUFFER_STEPS, 3)),
            "seen": np.zeros(1, np.int64),
            # a ring of the last SPEED_WINDOW_SAMPLES + 1 phases unwrapped by their
            # steps [deg], a spare slot, and the samples seen
            "last_phase": np.zeros(SPEED_WINDOW_SAMPLES + 3),
            # the last sample's unwrapped and raw count, 1 once one was seen
            "last_count": np.zeros(3, np.int64),
            # the band of the last refit [deg] (NaN: none told it)
            "band": np.full(1, np.nan),
        }

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(phase, count)``."""
        phase = np.asarray(arrays[0], np.float64)
        raw = np.asarray(arrays[1], np.int64)
        out = np.empty(len(raw), np.int64)
        band = np.empty(len(raw))
        st = self._state
        done = 0
        while done < len(raw):
            target = (int(st["seen"][0]) // REFIT_STEPS + 1) * REFIT_STEPS
            used = _steps_kernel(
                phase[done:], raw[done:], self.count_modulus, st["steps"], st["seen"],
                st["last_phase"], st["last_count"], out[done:], target,
            )  # fmt: skip
            band[done : done + used] = st["band"][0]
            done += used
            if int(st["seen"][0]) >= target:
                # refitted at the sample that made the target: it applies from there on
                st["band"][0] = edge_band_deg(self.estimate)
                band[done - 1] = st["band"][0]
        return {"count_steps": out, "edge_band_deg": band}

    @property
    def estimate(self) -> CountEdgeEstimate | None:
        """The fit of the buffered count steps (None with too few of them)."""
        size = int(self._state["steps"].shape[0])
        seen = int(self._state["seen"][0])
        buf = self._state["steps"][: min(seen, size)]
        if seen > size:  # the ring in time order (the jackknife groups successive steps)
            buf = np.roll(buf, -(seen % size), axis=0)
        return fit_count_edge(buf[:, _PAST], buf[:, _STEP], buf[:, _D2])
