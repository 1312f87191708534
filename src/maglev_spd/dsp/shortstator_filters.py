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

import numpy as np
from scipy.signal import butter, lfilter, lfilter_zi

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["ProbeFilter", "hold_invalid"]


def hold_invalid(x: np.ndarray, valid: np.ndarray, last: float) -> np.ndarray:
    """Replace invalid samples by the last valid one (``last`` before the block)."""
    idx = np.where(valid, np.arange(len(x)), -1)
    idx = np.maximum.accumulate(idx) if len(idx) else idx
    return np.where(idx >= 0, x[np.maximum(idx, 0)], last)


class ProbeFilter(Stage):
    """Decode and low-pass filter each probe, then differentiate (paper B §1.2.2, steps 1–2).

    Invalid samples (NaN, at or below ``range_min_mm + margin_mm``, at or above
    ``range_max_mm - margin_mm``) are replaced by the last valid reading before filtering
    and flagged in ``valid{j}``. The filter is a Butterworth low-pass run by
    :func:`scipy.signal.lfilter` with its state carried between blocks; its delay is the same
    for every probe, so it cancels in crossing-time differences.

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
        b, a = butter(order, cutoff_hz / (sample_rate_hz / 2))
        self._b, self._a = np.asarray(b), np.asarray(a)
        self._b.setflags(write=False)
        self._a.setflags(write=False)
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
        out: Outputs = {}
        st = self._state
        for j, raw in enumerate(gaps):
            x = np.asarray(raw, dtype=np.float64)
            valid = (np.isfinite(x) & (x > self.range_min_mm + self.margin_mm)
                     & (x < self.range_max_mm - self.margin_mm))
            last = st["last"][j]
            if not np.isfinite(last):
                first = np.flatnonzero(valid)
                last = x[first[0]] if len(first) else 8.0 if len(x) else np.nan
            held = hold_invalid(x, valid, last)
            if len(x):
                if not st["started"][0]:
                    st["zi"][j] = lfilter_zi(self._b, self._a) * held[0]
                s, st["zi"][j] = lfilter(self._b, self._a, held, zi=st["zi"][j])
                prev = st["prev_s"][j] if np.isfinite(st["prev_s"][j]) else s[0]
                d = np.diff(s, prepend=prev) * self.sample_rate_hz
                st["prev_s"][j] = s[-1]
                st["last"][j] = held[-1]
            else:
                s = np.zeros(0)
                d = np.zeros(0)
            out[f"s{j + 1}"] = s
            out[f"d{j + 1}"] = d
            out[f"valid{j + 1}"] = valid
        if any(len(g) for g in gaps):
            st["started"][0] = True
        return out
