"""Each sensor's count edge, estimated from its own signals: where it lies off the phase
wrap, and how many samples the count register lags the phase register.

A quadrature counter steps where its comparators switch, which is not exactly where the
sensor's own atan2 phase wraps: the edge sits ``m`` degrees past the wrap (the comparators'
alignment, up to ±6°, plus their hysteresis), and the count register may be read ``L``
samples late (0-3). Where the count steps, the phase read at that sample is the edge's
offset plus the travel during the register's lag:

    φ_k = m + v_k L        (forward; mirrored, ``60 - φ``, in reverse)

with ``v_k`` the phase's step per sample there. A least-squares fit over the count steps
gives ``m`` [deg] and ``L`` [samples] (the fitted slope less half a sample: the edge falls
between two samples); ``L`` is told apart from ``m`` only where the speed varies (its
uncertainty says how well). Count steps inside a gap's distortion read a phase that says
nothing about the edge: two refits leave out the steps more than 3.5 robust σ off the line.

:func:`count_edge_steps` and :func:`fit_count_edge` are the maths;
:class:`CountEdgeEstimator` applies them online (the last :data:`BUFFER_STEPS` count steps,
streamed), and :func:`~maglev_spd.longstator.calibration.calibrate_longstator` over a
whole recording.

Examples
--------
>>> import numpy as np
>>> k = np.arange(8000)
>>> true = 60.0 * 400 + 0.3 * k + 0.0002 * k**2            # accelerating
>>> lagged = np.r_[np.full(2, true[0]), true[:-2]]          # the count 2 samples late
>>> est = CountEdgeEstimator()
>>> _ = est.process(np.mod(true, 60.0), (lagged // 60).astype(int))
>>> e = est.estimate
>>> round(e.register_lag_samples), abs(e.edge_offset_deg) < 0.5
(2, True)
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from maglev_spd.stage import Outputs, Stage

__all__ = [
    "BUFFER_STEPS",
    "MIN_COUNT_STEPS",
    "CountEdgeEstimate",
    "CountEdgeEstimator",
    "count_edge_steps",
    "fit_count_edge",
]

#: a sensor needs at least this many count steps for its count edge to be estimated
MIN_COUNT_STEPS = 20
#: the online estimator fits the last this many count steps
BUFFER_STEPS = 512


@dataclass(frozen=True)
class CountEdgeEstimate:
    """One sensor's count edge: offset from the phase wrap and register lag."""

    edge_offset_deg: float
    edge_offset_std_deg: float
    register_lag_samples: float
    register_lag_std_samples: float
    count_steps: int


@njit(cache=True)
def _steps_kernel(
    phase: np.ndarray, raw: np.ndarray, modulus: int, steps: np.ndarray, seen: np.ndarray,
    last_phase: np.ndarray, last_count: np.ndarray, out: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """:func:`count_edge_steps` streamed into the ring ``steps`` (``seen`` count steps so
    far); ``last_phase`` / ``last_count`` = ``[unwrapped count, raw count, has one]``
    carry the sample before the block."""
    half = modulus // 2
    for s in range(phase.shape[0]):
        r = raw[s] % modulus
        if last_count[2] == 0:
            last_count[0] = r
            last_count[1] = r
            last_count[2] = 1
            last_phase[0] = phase[s]
        d = r - last_count[1]
        d = (d + half) % modulus - half
        if d != 0:
            past = phase[s] if d > 0 else 60.0 - phase[s]
            past -= 60.0 * np.round(past / 60.0)
            step = abs((phase[s] - last_phase[0] + 30.0) % 60.0 - 30.0)
            k = seen[0] % steps.shape[0]
            steps[k, 0] = past
            steps[k, 1] = step
            seen[0] += 1
        last_count[0] += d
        last_count[1] = r
        last_phase[0] = phase[s]
        out[s] = seen[0]


def count_edge_steps(
    phase: np.ndarray, count_unwrapped: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(past_deg, step_deg)`` at every count step of one sensor (``count_unwrapped``
    changes from the sample before): the phase read there as the distance past the wrap in
    the direction of the step, in [-30°, 30°), and the phase's step per sample from the
    sample before (modulo one period).

    Examples
    --------
    >>> import numpy as np
    >>> phase = np.array([50.0, 58.0, 1.0, 9.0, 17.0])
    >>> count = np.array([3, 3, 3, 4, 4])            # the count steps one sample late
    >>> count_edge_steps(phase, count)
    (array([9.]), array([8.]))
    """
    phase = np.asarray(phase, np.float64)
    n = np.asarray(count_unwrapped, np.int64)
    steps = np.empty((len(phase), 2))
    seen = np.zeros(1, np.int64)
    # an unwrapped count never wraps: any modulus beyond its range
    _steps_kernel(
        phase, n, 1 << 62, steps, seen, np.zeros(1), np.zeros(3, np.int64),
        np.empty(len(phase), np.int64),
    )  # fmt: skip
    k = int(seen[0])
    return steps[:k, 0].copy(), steps[:k, 1].copy()


def fit_count_edge(past_deg: np.ndarray, step_deg: np.ndarray) -> CountEdgeEstimate | None:
    """Fit ``φ_k = m + v_k L`` over count steps (module docstring); None with fewer than
    :data:`MIN_COUNT_STEPS` of them.

    Examples
    --------
    >>> import numpy as np
    >>> v = np.linspace(1.0, 20.0, 40)
    >>> e = fit_count_edge(1.5 + 2.5 * v, v)           # edge 1.5° past the wrap, lag 2
    >>> round(e.edge_offset_deg, 3), round(e.register_lag_samples, 3)
    (1.5, 2.0)
    """
    past = np.asarray(past_deg, np.float64)
    v = np.asarray(step_deg, np.float64)
    if len(past) < MIN_COUNT_STEPS:
        return None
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
    coef, *_ = np.linalg.lstsq(a[keep], past[keep], rcond=None)
    a, past = a[keep], past[keep]
    resid = past - a @ coef
    sigma2 = float(resid @ resid) / max(len(past) - 2, 1)
    cov = sigma2 * np.linalg.pinv(a.T @ a)
    # the count edge falls between two samples: at the sample that shows the step, the
    # phase has moved on by half a sample's travel on average, which the slope carries
    return CountEdgeEstimate(
        edge_offset_deg=float(coef[0]),
        edge_offset_std_deg=float(np.sqrt(max(cov[0, 0], 0.0))),
        register_lag_samples=float(coef[1]) - 0.5,
        register_lag_std_samples=float(np.sqrt(max(cov[1, 1], 0.0))),
        count_steps=int(keep.sum()),
    )


class CountEdgeEstimator(Stage):
    """Online count-edge estimate of one sensor from its raw phase and count.

    ``process(phase, count)`` keeps the last :data:`BUFFER_STEPS` count steps
    (:func:`count_edge_steps`, the count unwrapped at ``count_modulus``, the sample before
    a block kept in the state); :attr:`estimate` fits them (:func:`fit_count_edge`).

    Parameters
    ----------
    count_modulus
        Modulus at which the firmware counter wraps [counts].

    Notes
    -----
    ``process`` returns ``count_steps`` (the count steps seen so far, per sample).
    """

    latency_samples = 0

    def __init__(self, count_modulus: int = 65536) -> None:
        self.count_modulus = int(count_modulus)
        super().__init__()

    def _reset(self) -> None:
        self._state = {
            "steps": np.zeros((BUFFER_STEPS, 2)),
            "seen": np.zeros(1, np.int64),
            # the last sample: phase [deg]; unwrapped and raw count, 1 once one was seen
            "last_phase": np.zeros(1),
            "last_count": np.zeros(3, np.int64),
        }

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(phase, count)``."""
        phase = np.asarray(arrays[0], np.float64)
        raw = np.asarray(arrays[1], np.int64)
        out = np.empty(len(raw), np.int64)
        st = self._state
        _steps_kernel(
            phase, raw, self.count_modulus, st["steps"], st["seen"], st["last_phase"],
            st["last_count"], out,
        )  # fmt: skip
        return {"count_steps": out}

    @property
    def estimate(self) -> CountEdgeEstimate | None:
        """The fit of the buffered count steps (None with too few of them)."""
        seen = int(self._state["steps"].shape[0])
        k = min(int(self._state["seen"][0]), seen)
        buf = self._state["steps"][:k]
        return fit_count_edge(buf[:, 0], buf[:, 1])
