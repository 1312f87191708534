"""Causal streaming stationary wavelet transform (à-trous), multiscale products and
thresholded reconstruction — paper A §4, Eqs. 7–12, with the delays of Eqs. 13–15.

Why our own code: ``pywt.swt`` is batch-only, periodic at the edges, needs
``len(x) % 2**level == 0`` and looks ahead; a switching decision must be made sample by
sample. ``pywt`` remains the source of the filter banks and the reference in the tests.

Definitions (paper A Eqs. 9–10, windows looking forward from index ``k``)::

    a^{j+1}(k) = sum_i h_i a^j(k + i 2^j)      d^{j+1}(k) = sum_i g_i a^j(k + i 2^j)

with ``h = rec_lo``, ``g = rec_hi`` of the pywt wavelet and ``a^0 = x``; away from the periodic
end of ``pywt.swt(x, level=J)``, ``d^j(k)`` equals its level-j detail at index
``k + (N - 1)(2^j - 1)`` (the same index for Haar), where ``2N`` is the filter length.
The coefficient of index
``k`` at level ``j`` is emitted at input sample ``k + D_j`` where (Eq. 13)::

    D_j = sum_{i=1..j} (2^i N - 1)        (Haar, N = 1: D_1 = 1, D_2 = 4)

i.e. when the whole window of Eq. 9 of length ``2^{j+1} N`` (trailing zero taps of the
dilated filter included, as the paper counts it) has arrived. The multiscale product of
scales ``j`` and ``j+1`` (Eq. 12) is ``P^j(k) = d^j(k') d^{j+1}(k)`` with
``k' = k + int(c (2^{j+1} N - 1))``, emitted with ``d^{j+1}(k)``. Thresholding zeroes
``d^{j+1}(k)`` and ``d^j(k')`` wherever ``P^j(k) < T`` (a coefficient touched by two products
is zeroed when either is below ``T``); the reconstruction (Eq. 11, with the factor 1/2 per
level that the undecimated transform needs and the paper leaves out) of index ``k`` is
emitted at ``k + D_J`` (Eq. 14).

References
----------
He, Long, Xue, "Switching algorithm for maglev train double-modular redundant positioning
sensors", Sensors 12 (2012), §4–5, Eqs. 7–15.
"""

from __future__ import annotations

import numpy as np
import pywt
from numba import njit

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["CausalSWT", "level_delays"]


def level_delays(filter_half_length: int, levels: int) -> np.ndarray:
    """Emission delays ``D_j`` of Eq. 13 for ``j = 1..levels`` [samples].

    Examples
    --------
    >>> level_delays(1, 2).tolist()   # Haar (N = 1): D_1 = 1, D_2 = 4 (Eq. 13)
    [1, 4]
    """
    n = filter_half_length
    return np.cumsum([2**i * n - 1 for i in range(1, levels + 1)]).astype(np.int64)


# inlined into the long-stator switcher's fused kernel; no divisor here can be 0 (see
# maglev_spd.longstator.switching._paper_block_kernel)
@njit(cache=True, error_model="numpy", inline="always")
def swt_kernel(
    x: np.ndarray,
    h: np.ndarray,
    g: np.ndarray,
    delays: np.ndarray,
    support: np.ndarray,
    offsets: np.ndarray,
    threshold: float,
    reconstruct: bool,
    count: np.ndarray,
    ahist: np.ndarray,
    dhist: np.ndarray,
    keep: np.ndarray,
    phist: np.ndarray,
    rhist: np.ndarray,
    out_d: np.ndarray,
    out_a: np.ndarray,
    out_p: np.ndarray,
    out_r: np.ndarray,
) -> None:
    """Advance the causal SWT by ``len(x)`` samples, writing the delayed outputs.

    ``ahist[j]`` holds a^j (a^0 = x), ``dhist[j]`` d^j, ``keep[j]`` the threshold mask of
    d^j, ``phist[j]`` P^j, ``rhist[j]`` the reconstructed a^j, all as ring buffers indexed
    by absolute coefficient index modulo the buffer length. With ``reconstruct`` False only
    the products are computed, for callers that use nothing else (the simplified detector):
    the reconstruction (half the work) and the threshold masks it reads are skipped, and
    ``keep``, ``rhist``, ``out_d``, ``out_a`` and ``out_r`` are left untouched.
    """
    levels = delays.shape[0]
    taps = h.shape[0]
    size = ahist.shape[1]
    mask = size - 1
    nan = np.nan
    for s in range(x.shape[0]):
        n = count[0]
        ahist[0, n & mask] = x[s]
        # analysis, Eqs. 9-10: index k at level j as soon as its true support arrived
        for j in range(1, levels + 1):
            k = n - support[j - 1]
            if k < 0:
                continue
            step = 1 << (j - 1)
            acc_a = 0.0
            acc_d = 0.0
            for i in range(taps):
                v = ahist[j - 1, (k + i * step) & mask]
                acc_a += h[i] * v
                acc_d += g[i] * v
            ahist[j, k & mask] = acc_a
            dhist[j, k & mask] = acc_d
            if reconstruct:
                keep[j, k & mask] = 1.0
        # multiscale products, Eq. 12, emitted with d^{j+1}(q) at q + D_{j+1}
        for j in range(1, levels):
            q = n - delays[j]
            if q < 0:
                continue
            kp = q + offsets[j - 1]
            prod = dhist[j, kp & mask] * dhist[j + 1, q & mask]
            phist[j, q & mask] = prod
            if reconstruct and prod < threshold:
                keep[j + 1, q & mask] = 0.0
                keep[j, kp & mask] = 0.0
        # thresholded reconstruction, Eq. 11 (x 1/2 per level), index r = n - D_J
        r = n - delays[levels - 1]
        if reconstruct and r >= 0:
            rhist[levels, r & mask] = ahist[levels, r & mask]
            for j in range(levels, 0, -1):
                step = 1 << (j - 1)
                acc = 0.0
                ok = True
                for i in range(taps):
                    m = r - i * step
                    if m < 0:
                        ok = False
                        break
                    acc += h[i] * rhist[j, m & mask]
                    acc += g[i] * dhist[j, m & mask] * keep[j, m & mask]
                rhist[j - 1, r & mask] = 0.5 * acc if ok else nan
        # delayed, time-aligned outputs
        if reconstruct:
            for j in range(1, levels + 1):
                k = n - delays[j - 1]
                out_d[j - 1, s] = dhist[j, k & mask] if k >= 0 else nan
            out_a[s] = ahist[levels, r & mask] if r >= 0 else nan
            out_r[s] = rhist[0, r & mask] if r >= 0 else nan
        for j in range(1, levels):
            q = n - delays[j]
            out_p[j - 1, s] = phist[j, q & mask] if q >= 0 else nan
        count[0] = n + 1


class CausalSWT(Stage):
    """Causal à-trous SWT with multiscale products and thresholded reconstruction.

    Parameters
    ----------
    wavelet
        Name of an orthogonal wavelet known to pywt (``"haar"``, ``"db2"``, ``"sym4"`` ...).
    levels
        Number of scales J (>= 2 so that a product of adjacent scales exists).
    c
        Offset factor of Eq. 12, in [0, 1].
    threshold
        Threshold T on the products for the reconstruction [units of x squared].

    Notes
    -----
    ``process(x)`` returns, aligned with the input samples (NaN until defined):

    - ``d1 .. dJ``: ``d^j(n - D_j)`` (latency ``D_j``, Eq. 13);
    - ``aJ``: ``a^J(n - D_J)``;
    - ``p1 .. p{J-1}``: ``P^j(n - D_{j+1})``, product of scales j and j+1;
    - ``reconstruction``: thresholded reconstruction of ``x(n - D_J)`` (Eq. 14).

    Examples
    --------
    >>> import numpy as np
    >>> swt = CausalSWT("haar", levels=2)
    >>> x = np.r_[np.zeros(8), np.full(8, 60.0)]          # a step at sample 8
    >>> out = swt.process(x)
    >>> int(np.nanargmax(out["p1"])) - 8                  # product peak 2 samples late (Eq. 15)
    2
    >>> swt.latency_samples                               # reconstruction delay (Eq. 14)
    4

    References
    ----------
    Paper A (He et al., Sensors 2012), Eqs. 9–15.
    """

    def __init__(
        self, wavelet: str = "haar", levels: int = 2, c: float = 0.5, threshold: float = 10.0
    ) -> None:
        try:
            w = pywt.Wavelet(wavelet)
        except ValueError:
            raise InputError(
                f"wavelet={wavelet!r} is not a pywt wavelet; choose one of "
                f"{', '.join(pywt.wavelist(kind='discrete')[:12])}, ..."
            ) from None
        if not w.orthogonal:
            raise InputError(f"wavelet={wavelet!r} is not orthogonal; use e.g. haar, dbN, symN")
        if not (isinstance(levels, int) and 2 <= levels <= 8):
            raise InputError(f"levels={levels!r} must be an integer in [2, 8]")
        if not 0.0 <= c <= 1.0:
            raise InputError(f"c={c!r} must be in [0, 1] (Eq. 12)")
        self.wavelet = wavelet
        self.levels = levels
        self.c = float(c)
        self.threshold = float(threshold)
        h = np.asarray(w.rec_lo, dtype=np.float64)
        g = np.asarray(w.rec_hi, dtype=np.float64)
        self._n = len(h) // 2
        self._h, self._g = h, g
        self._delays = level_delays(self._n, levels)
        # true data dependence of level j: sum (2N - 1) 2^{i-1}
        self._support = np.cumsum(
            [(2 * self._n - 1) * 2 ** (i - 1) for i in range(1, levels + 1)]
        ).astype(np.int64)
        self._offsets = np.array(
            [int(self.c * (2 ** (j + 1) * self._n - 1)) for j in range(1, levels)], np.int64
        )
        for arr in (self._h, self._g, self._delays, self._support, self._offsets):
            arr.setflags(write=False)
        need = int(self._delays[-1] + (2 * self._n) * 2**levels + 4)
        self._size = 1 << int(np.ceil(np.log2(need)))
        self.latency_samples = int(self._delays[-1])
        super().__init__()

    #: The ring buffers of the state, in the order :func:`swt_kernel` takes them.
    HISTORY_KEYS = ("ahist", "dhist", "keep", "phist", "rhist")

    def kernel_constants(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(h, g, delays, support, offsets)``, the constant (read-only) array arguments of
        :func:`swt_kernel`, for compiled drivers that run the kernel on their own state."""
        return self._h, self._g, self._delays, self._support, self._offsets

    @property
    def delays(self) -> np.ndarray:
        """Emission delay ``D_j`` of each level's coefficients [samples] (Eq. 13)."""
        return self._delays

    @property
    def product_offsets(self) -> np.ndarray:
        """``k' - k`` of Eq. 12 for each adjacent pair of scales [samples]."""
        return self._offsets

    def _reset(self) -> None:
        j1 = self.levels + 1
        self._state = {
            "count": np.zeros(1, np.int64),
            **{key: np.zeros((j1, self._size)) for key in self.HISTORY_KEYS},
        }

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of the signal ``x`` (1-D float)."""
        (x,) = arrays
        x = np.ascontiguousarray(x, dtype=np.float64)
        if x.ndim != 1:
            raise InputError(f"x must be 1-D, got shape {x.shape}")
        n = len(x)
        out_d = np.empty((self.levels, n))
        out_p = np.empty((self.levels - 1, n))
        out_a = np.empty(n)
        out_r = np.empty(n)
        st = self._state
        swt_kernel(
            x,
            self._h,
            self._g,
            self._delays,
            self._support,
            self._offsets,
            self.threshold,
            True,
            st["count"],
            st["ahist"],
            st["dhist"],
            st["keep"],
            st["phist"],
            st["rhist"],
            out_d,
            out_a,
            out_p,
            out_r,
        )
        out: Outputs = {f"d{j + 1}": out_d[j] for j in range(self.levels)}
        out[f"a{self.levels}"] = out_a
        out.update({f"p{j + 1}": out_p[j] for j in range(self.levels - 1)})
        out["reconstruction"] = out_r
        return out
