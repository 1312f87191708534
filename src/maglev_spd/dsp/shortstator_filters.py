"""Multi-channel causal filtering and differentiation of gap-probe readings (paper B steps 1–2).

Examples
--------
>>> import numpy as np
>>> f = ProbeFilter(n_probes=2, sample_rate_hz=5000.0)
>>> x = np.full(10, 8.0)
>>> out = f.process(x, x)
>>> bool(np.allclose(out["s1"], 8.0)), bool(np.allclose(out["d1"], 0.0))
(True, True)
"""

from __future__ import annotations

import functools

import numpy as np
from numba import njit

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = [
    "ProbeFilter",
    "butter_lowpass",
    "filter_block",
    "filter_start",
    "hold_invalid",
    "lfilter_zi",
]


def hold_invalid(x: np.ndarray, valid: np.ndarray, last: float) -> np.ndarray:
    """Replace invalid samples by the last valid one (``last`` before the block)."""
    idx = np.where(valid, np.arange(len(x)), -1)
    idx = np.maximum.accumulate(idx) if len(idx) else idx
    return np.where(idx >= 0, x[np.maximum(idx, 0)], last)


@njit(cache=True)
def filter_start(x: np.ndarray, par: np.ndarray, last: np.ndarray) -> None:  # pragma: no cover
    """Before a block of raw readings ``x`` (P, N): a probe without a valid reading yet holds
    the block's first valid one (8 mm if none), as :func:`hold_invalid` is started."""
    n_p, n = x.shape
    if n == 0:
        return
    lo, hi = par[0], par[1]
    for j in range(n_p):
        if not np.isfinite(last[j]):
            last[j] = 8.0
            for k in range(n):
                v = x[j, k]
                if np.isfinite(v) and v > lo and v < hi:
                    last[j] = v
                    break


@njit(cache=True)
def filter_block(
    x: np.ndarray,
    par: np.ndarray,
    b: np.ndarray,
    a: np.ndarray,
    zi0: np.ndarray,
    zi: np.ndarray,
    last: np.ndarray,
    prev_s: np.ndarray,
    started: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
    """:class:`ProbeFilter` on a block ``x`` (P, N): filtered readings, derivative, validity."""
    n_p, n = x.shape
    s = np.empty((n_p, n))
    d = np.empty((n_p, n))
    valid = np.empty((n_p, n), dtype=np.bool_)
    m = zi.shape[1]
    filter_start(x, par, last)
    for k in range(n):
        first = k == 0 and not started[0]
        for j in range(n_p):
            v = x[j, k]
            ok = np.isfinite(v) and v > par[0] and v < par[1]
            valid[j, k] = ok
            if ok:
                last[j] = v
            h = last[j]  # invalid readings hold the last valid one
            if first:
                for i in range(m):
                    zi[j, i] = zi0[i] * h  # steady state: lfilter_zi · x0
            # direct form II transposed in lfilter's order of operations (same rounding):
            # y = b0·x + z0; z_i = z_{i+1} + b_{i+1}·x − a_{i+1}·y; z_{m−1} = b_m·x − a_m·y
            y = b[0] * h + zi[j, 0]
            for i in range(m - 1):
                zi[j, i] = zi[j, i + 1] + h * b[i + 1] - y * a[i + 1]
            zi[j, m - 1] = h * b[m] - y * a[m]
            prev = prev_s[j] if np.isfinite(prev_s[j]) else y
            d[j, k] = (y - prev) * par[2]
            prev_s[j] = y
            s[j, k] = y
    if n > 0:
        started[0] = True
    return s, d, valid


def butter_lowpass(order: int, wn: float) -> tuple[np.ndarray, np.ndarray]:
    """Digital Butterworth low-pass ``b, a``, the same numbers as
    ``scipy.signal.butter(order, wn)`` (the same operations in the same order), without
    importing :mod:`scipy.signal`, whose import would dominate a short command's start-up.

    ``wn`` is the cut-off as a fraction of the Nyquist frequency, in (0, 1).

    Examples
    --------
    >>> b, a = butter_lowpass(2, 0.4)
    >>> [round(float(v), 6) for v in b], [round(float(v), 6) for v in a]
    ([0.206572, 0.413144, 0.206572], [1.0, -0.369527, 0.195816])
    """
    # analog prototype: poles p_m = -exp(j·pi·m / 2N), m = -N+1, -N+3, ..., N-1; no zeros
    m = np.arange(-order + 1, order, 2, dtype=np.float64)
    p = -np.exp(1j * np.pi * m / (2 * order))
    z = np.asarray([], dtype=np.float64)
    # pre-warp the cut-off for the bilinear transform at fs = 2: w = 2·fs·tan(pi·wn / fs)
    fs = 2.0
    warped = float(2 * fs * np.tan(np.pi * np.asarray(wn, dtype=np.float64) / fs))
    # low-pass to low-pass: scale radially by w, gain k·w^(#poles - #zeros)
    degree = len(p) - len(z)
    z, p, k = warped * z, warped * p, 1.0 * warped**degree
    # bilinear transform s -> 2fs(z - 1)/(z + 1); zeros at infinity go to z = -1
    fs2 = 2.0 * fs
    z_z = np.concatenate(((fs2 + z) / (fs2 - z), -np.ones(degree)))
    p_z = (fs2 + p) / (fs2 - p)
    k_z = k * np.real(np.prod(fs2 - z) / np.prod(fs2 - p))
    b = np.multiply(np.atleast_1d(np.asarray(k_z, dtype=np.float64)), _poly(z_z))
    return b, np.atleast_1d(_poly(p_z))


def _poly(roots: np.ndarray) -> np.ndarray:
    # coefficients of prod(x - r), real when the roots come in conjugate pairs (as np.poly)
    a = np.ones((1,), dtype=roots.dtype)
    one = np.ones_like(roots[0])
    for r in roots:
        a = np.convolve(a, np.stack((one, -r)), mode="full")
    if np.iscomplexobj(a):
        c = np.asarray(roots, dtype=np.complex128)
        if np.all(np.sort(np.imag(c)) == np.sort(np.imag(np.conj(c)))):
            a = np.asarray(np.real(a), copy=True)
    return a


def lfilter_zi(b: np.ndarray, a: np.ndarray) -> np.ndarray:
    """Steady-state initial state of ``lfilter(b, a)`` for a unit step, the same numbers as
    ``scipy.signal.lfilter_zi`` (``a[0]`` non-zero), without importing :mod:`scipy.signal`.

    Solves ``zi = A·zi + B`` with ``A = companion(a).T`` and ``B = b[1:] - a[1:]·b[0]``.
    """
    b, a = np.atleast_1d(np.asarray(b)), np.atleast_1d(np.asarray(a))
    if a[0] != 1.0:
        b, a = b / a[0], a / a[0]
    n = max(len(a), len(b))
    a = np.concatenate((a, np.zeros(n - len(a), dtype=a.dtype)))
    b = np.concatenate((b, np.zeros(n - len(b), dtype=b.dtype)))
    companion = np.zeros((n - 1, n - 1), dtype=np.result_type(a, 1.0))
    companion[0] = -a[1:] / (1.0 * a[0])
    companion[np.arange(1, n - 1), np.arange(0, n - 2)] = 1
    i_minus_a = np.asarray(np.eye(n - 1) - companion.T, dtype=np.result_type(a, b))
    return np.asarray(np.linalg.solve(i_minus_a, b[1:] - a[1:] * b[0]))


@functools.cache
def _design(order: int, wn: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Butterworth ``b, a`` and ``lfilter_zi`` (read-only; designed once per setting: a
    train has dozens of levitation points with the same filter, ~0.5 ms a design)."""
    b, a = butter_lowpass(order, wn)
    b, a = np.asarray(b, dtype=np.float64), np.asarray(a, dtype=np.float64)
    zi0 = np.asarray(lfilter_zi(b, a), dtype=np.float64)
    for arr in (b, a, zi0):
        arr.setflags(write=False)
    return b, a, zi0


class ProbeFilter(Stage):
    """Decode and low-pass filter each probe, then differentiate (paper B §1.2.2, steps 1–2).

    Invalid samples (NaN, at or below ``range_min_mm + margin_mm``, at or above
    ``range_max_mm - margin_mm``) are replaced by the last valid reading before filtering
    and flagged in ``valid{j}``. The filter is a Butterworth low-pass in direct form II
    transposed (the structure and rounding of :func:`scipy.signal.lfilter`, which the tests
    use as reference) in a compiled kernel, its state carried between blocks; its delay is
    the same for every probe, so it cancels in crossing-time differences.

    Parameters
    ----------
    n_probes
        Number of probes (channels) [-].
    sample_rate_hz
        Sample rate [Hz].
    cutoff_hz
        Low-pass cutoff [Hz]; default 1000 Hz keeps a 1.8 ms bump (100 km/h) intact.
    order
        Filter order [-].
    range_min_mm, range_max_mm, margin_mm
        Measuring range of the sensor and the margin inside it that counts as clipped [mm].

    Outputs ``s{j}`` filtered gap [mm], ``d{j}`` its derivative [mm/s], ``valid{j}`` (bool).
    Latency: 0 samples (the group delay of the filter, about 1 sample at the default
    settings, is common to all probes and documented rather than compensated).

    Examples
    --------
    >>> f = ProbeFilter(n_probes=1)
    >>> f.process(np.array([8.0, np.nan, 8.0]))["valid1"].tolist()
    [True, False, True]
    """

    latency_samples = 0

    def __init__(
        self,
        n_probes: int = 4,
        sample_rate_hz: float = 5000.0,
        cutoff_hz: float = 1000.0,
        order: int = 2,
        range_min_mm: float = 0.0,
        range_max_mm: float = 30.0,
        margin_mm: float = 0.05,
    ) -> None:
        if n_probes < 1:
            raise InputError(f"{n_probes=} must be >= 1")
        if not 0.0 < cutoff_hz < sample_rate_hz / 2:
            raise InputError(f"{cutoff_hz=} must lie in (0, {sample_rate_hz / 2}) Hz")
        self.n_probes = n_probes
        self.sample_rate_hz = sample_rate_hz
        self.cutoff_hz = cutoff_hz
        self.order = order
        self.range_min_mm = range_min_mm
        self.range_max_mm = range_max_mm
        self.margin_mm = margin_mm
        self._b, self._a, self._zi0 = _design(order, cutoff_hz / (sample_rate_hz / 2))
        # kernel coefficients: equal lengths, normalised by a[0] (as lfilter does)
        m = max(len(self._a), len(self._b))
        self._kb = np.zeros(m)
        self._ka = np.zeros(m)
        self._kb[: len(self._b)] = self._b / self._a[0]
        self._ka[: len(self._a)] = self._a / self._a[0]
        self._par = np.array([range_min_mm + margin_mm, range_max_mm - margin_mm, sample_rate_hz])
        for arr in (self._b, self._a, self._zi0, self._kb, self._ka, self._par):
            arr.setflags(write=False)
        super().__init__()

    def _reset(self) -> None:
        m = max(len(self._a), len(self._b)) - 1
        self._state = {
            "zi": np.zeros((self.n_probes, m)),
            "last": np.full(self.n_probes, np.nan),
            "prev_s": np.full(self.n_probes, np.nan),
            "started": np.zeros(1, dtype=bool),
        }

    def process(self, *gaps: np.ndarray) -> Outputs:
        """Filter one block; ``gaps`` are the probes' readings [mm], probe 1 first."""
        if len(gaps) != self.n_probes:
            raise InputError(f"expected {self.n_probes} probe arrays, got {len(gaps)}")
        n = len(gaps[0])
        x = np.empty((self.n_probes, n))
        for j, g in enumerate(gaps):
            if np.shape(g) != (n,):
                raise InputError(
                    f"probe {j + 1}: shape {np.shape(g)}, expected ({n},) like probe 1"
                )
            x[j] = g
        st = self._state
        s, d, valid = filter_block(
            x,
            self._par,
            self._kb,
            self._ka,
            self._zi0,
            st["zi"],
            st["last"],
            st["prev_s"],
            st["started"],
        )
        out: Outputs = {}
        for j in range(self.n_probes):
            out[f"s{j + 1}"] = s[j]
            out[f"d{j + 1}"] = d[j]
            out[f"valid{j + 1}"] = valid[j]
        return out
