"""NLMS one-step linear predictor — paper A §3, Eqs. 2–6.

``p̂(k) = wᵀ(k) p(k)`` with ``p(k) = [x(k-1) … x(k-m)]ᵀ`` (Eqs. 2–4), error
``e(k) = x(k) - p̂(k)`` and ``w(k+1) = w(k) + μ p(k) e(k)`` (Eq. 5) with
``μ = 1/λmax(p pᵀ)`` (Eq. 6). The rank-one matrix ``p pᵀ`` has the single non-zero
eigenvalue ``‖p‖²``, so Eq. 6 is NLMS with unit step; ``eps`` regularises ``‖p‖² = 0``.

References
----------
Paper A (He et al., Sensors 2012), Eqs. 2–6; Haykin, Adaptive Filter Theory, NLMS.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["NlmsPredictor"]


@njit(cache=True)
def nlms_kernel(
    x: np.ndarray,
    mu: float,
    eps: float,
    w: np.ndarray,
    hist: np.ndarray,
    filled: np.ndarray,
    out_pred: np.ndarray,
    out_err: np.ndarray,
) -> None:
    """Predict, then adapt, one sample at a time; ``hist[0]`` is x(k-1)."""
    m = w.shape[0]
    for s in range(x.shape[0]):
        xs = x[s]
        if filled[0] < m or not np.isfinite(xs):
            out_pred[s] = np.nan
            out_err[s] = np.nan
        else:
            pred = 0.0
            norm = 0.0
            for i in range(m):
                pred += w[i] * hist[i]
                norm += hist[i] * hist[i]
            e = xs - pred
            out_pred[s] = pred
            out_err[s] = e
            g = mu / (eps + norm) * e
            for i in range(m):
                w[i] += g * hist[i]
        if not np.isfinite(xs):
            filled[0] = 0  # a gap in the input restarts the history, never the weights
            continue
        for i in range(m - 1, 0, -1):
            hist[i] = hist[i - 1]
        hist[0] = xs
        if filled[0] < m:
            filled[0] += 1


class NlmsPredictor(Stage):
    """One-step NLMS predictor of a signal (paper A Eqs. 2–6), latency 0.

    Parameters
    ----------
    order
        Filter length m [samples].
    mu
        Step factor; 1.0 is Eq. 6 (μ = 1/λmax = 1/‖p‖²).
    eps
        Regularisation added to ‖p‖² [units of x squared].
    initial_weights
        ``"persistence"`` (w = [1, 0, …], predict the last value) or ``"zeros"``.

    Notes
    -----
    ``process(x)`` returns ``prediction`` p̂(k) and ``error`` e(k) per sample; NaN for the
    first m samples and after a NaN input until m finite samples have been seen again.

    Examples
    --------
    >>> import numpy as np
    >>> p = NlmsPredictor(order=2)
    >>> out = p.process(np.arange(10.0))
    >>> bool(abs(out["error"][-1]) < 0.2)
    True
    """

    latency_samples = 0

    def __init__(
        self,
        order: int = 2,
        mu: float = 1.0,
        eps: float = 1e-6,
        initial_weights: str = "persistence",
    ) -> None:
        if not (isinstance(order, int) and order >= 1):
            raise InputError(f"order={order!r} must be an integer >= 1")
        if not 0.0 < mu < 2.0:
            raise InputError(f"mu={mu!r} must be in (0, 2) for NLMS stability")
        if eps < 0:
            raise InputError(f"eps={eps!r} must be >= 0")
        if initial_weights not in ("persistence", "zeros"):
            raise InputError(
                f"initial_weights={initial_weights!r}; choose 'persistence' or 'zeros'"
            )
        self.order = order
        self.mu = float(mu)
        self.eps = float(eps)
        self.initial_weights = initial_weights
        super().__init__()

    def _reset(self) -> None:
        w = np.zeros(self.order)
        if self.initial_weights == "persistence":
            w[0] = 1.0
        self._state = {"w": w, "hist": np.zeros(self.order), "filled": np.zeros(1, np.int64)}

    @property
    def weights(self) -> np.ndarray:
        """Current weight vector w(k) (read-only copy)."""
        return self._state["w"].copy()

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``x``."""
        (x,) = arrays
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.ndim != 1:
            raise InputError(f"x must be 1-D, got shape {x.shape}")
        pred = np.empty(len(x))
        err = np.empty(len(x))
        st = self._state
        nlms_kernel(x, self.mu, self.eps, st["w"], st["hist"], st["filled"], pred, err)
        return {"prediction": pred, "error": err}
