"""Detectors of joint-gap distortion in one sensor's converted phase ``p_ha`` — paper A
§3 (prediction error), §4 (wavelet denoising, then prediction) and §5 (multiscale product).

All three share one interface: ``process(p_ha)`` returns per sample a ``statistic`` and a
boolean ``flag`` (statistic above its threshold), and ``latency_samples`` is the delay of the
statistic behind the input it describes: 0 for (a), ``D_J`` (Eq. 14) for (b) and
``int((1 - c) D_J)`` (Eq. 15) for (c); for Haar, J = 2, c = 0.5 that is 0, 4 and 2 samples.

References
----------
Paper A (He et al., Sensors 2012), §3–5, Eqs. 2–15.
"""

from __future__ import annotations

import numpy as np

from maglev_spd.config import switching_default
from maglev_spd.dsp.nlms import NlmsPredictor
from maglev_spd.dsp.swt import CausalSWT
from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = [
    "DETECTORS",
    "FullDetector",
    "GapDetector",
    "PredictionDetector",
    "SimplifiedDetector",
    "make_detector",
]


class GapDetector(Stage):
    """Base of the gap detectors: a statistic per sample and ``flag = statistic > threshold``."""

    threshold: float

    def _flag(self, statistic: np.ndarray) -> np.ndarray:
        # NaN (not yet defined) compares False: no flag during warm-up
        return np.greater(statistic, self.threshold)

    @staticmethod
    def _check(arrays: tuple[np.ndarray, ...]) -> np.ndarray:
        if len(arrays) != 1:
            raise InputError(f"a detector takes one array p_ha, got {len(arrays)}")
        x = np.ascontiguousarray(arrays[0], dtype=np.float64)
        if x.ndim != 1:
            raise InputError(f"p_ha must be 1-D, got shape {x.shape}")
        return x


class PredictionDetector(GapDetector):
    """(a) |NLMS prediction error| of the converted phase (paper A §3), latency 0.

    Parameters
    ----------
    threshold
        Threshold on |e(k)| [deg].
    order, eps
        NLMS filter length m and regularisation (Eqs. 2–6).

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(40.0) * 2.0
    >>> x[20:] -= 60.0                                   # a lost count at sample 20
    >>> out = PredictionDetector(threshold=20.0).process(x)
    >>> int(np.argmax(out["flag"]))
    20
    """

    latency_samples = 0

    def __init__(
        self,
        threshold: float = switching_default("prediction_threshold_deg"),
        order: int = switching_default("nlms_order"),
        eps: float = switching_default("nlms_eps"),
    ) -> None:
        self.threshold = float(threshold)
        self.order = order
        self.eps = eps
        self._predictor = NlmsPredictor(order=order, eps=eps)
        super().__init__()

    def _substages(self) -> dict[str, Stage]:
        return {"nlms": self._predictor}

    def _reset(self) -> None:
        self._state = {}

    def process(self, *arrays: np.ndarray) -> Outputs:
        x = self._check(arrays)
        stat = np.abs(self._predictor.process(x)["error"])
        return {"statistic": stat, "flag": self._flag(stat)}


class FullDetector(GapDetector):
    """(b) Full algorithm: SWT denoising (Eq. 11 with product threshold), then NLMS
    prediction error of the reconstruction (paper A §4); latency ``D_J`` (Eq. 14).

    Parameters
    ----------
    threshold
        Threshold on |e(k)| of the reconstruction's prediction [deg].
    wavelet, levels, c, product_threshold
        SWT parameters (Eqs. 7–12); ``product_threshold`` is T.
    order, eps
        NLMS parameters.

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(60.0) * 2.0
    >>> x[30:] -= 60.0
    >>> det = FullDetector()
    >>> int(np.argmax(det.process(x)["flag"])) - 30, det.latency_samples
    (4, 4)
    """

    def __init__(
        self,
        threshold: float = switching_default("prediction_threshold_deg"),
        wavelet: str = switching_default("wavelet"),
        levels: int = switching_default("levels"),
        c: float = switching_default("product_offset_c"),
        product_threshold: float = switching_default("product_threshold"),
        order: int = switching_default("nlms_order"),
        eps: float = switching_default("nlms_eps"),
    ) -> None:
        self.threshold = float(threshold)
        self.wavelet = wavelet
        self.levels = levels
        self.c = c
        self.product_threshold = product_threshold
        self.order = order
        self.eps = eps
        self._swt = CausalSWT(wavelet, levels, c, product_threshold)
        self._predictor = NlmsPredictor(order=order, eps=eps)
        self.latency_samples = self._swt.latency_samples
        super().__init__()

    def _substages(self) -> dict[str, Stage]:
        return {"swt": self._swt, "nlms": self._predictor}

    def _reset(self) -> None:
        self._state = {}

    def process(self, *arrays: np.ndarray) -> Outputs:
        x = self._check(arrays)
        recon = self._swt.process(x)["reconstruction"]
        stat = np.abs(self._predictor.process(recon)["error"])
        return {"statistic": stat, "flag": self._flag(stat)}


class SimplifiedDetector(GapDetector):
    """(c) Simplified algorithm: threshold on the multiscale product of the two coarsest
    scales (paper A §5); the product peak lags a step by ``int((1 - c) D_J)`` (Eq. 15).

    Parameters
    ----------
    threshold
        Threshold T on the product d^{J-1}(k') d^J(k) [deg²] (paper: 10).
    wavelet, levels, c
        SWT parameters (Eqs. 7–12).

    Examples
    --------
    >>> import numpy as np
    >>> x = np.arange(60.0) * 2.0
    >>> x[30:] -= 60.0
    >>> det = SimplifiedDetector()
    >>> int(np.argmax(det.process(x)["flag"])) - 30, det.latency_samples
    (2, 2)
    """

    def __init__(
        self,
        threshold: float = switching_default("product_threshold"),
        wavelet: str = switching_default("wavelet"),
        levels: int = switching_default("levels"),
        c: float = switching_default("product_offset_c"),
    ) -> None:
        self.threshold = float(threshold)
        self.wavelet = wavelet
        self.levels = levels
        self.c = c
        self._swt = CausalSWT(wavelet, levels, c, threshold)
        self._key = f"p{levels - 1}"
        # Eq. 15: k_0 = k - int((1 - c)(2^{j+1} N - 2N - j))
        self.latency_samples = int((1.0 - c) * self._swt.latency_samples)
        super().__init__()

    def _substages(self) -> dict[str, Stage]:
        return {"swt": self._swt}

    def _reset(self) -> None:
        self._state = {}

    def process(self, *arrays: np.ndarray) -> Outputs:
        x = self._check(arrays)
        stat = self._swt.process(x)[self._key]
        return {"statistic": stat, "flag": self._flag(stat)}


DETECTORS: dict[str, type[GapDetector]] = {
    "prediction": PredictionDetector,
    "full": FullDetector,
    "simplified": SimplifiedDetector,
}


def make_detector(name: str, **params: float | int | str) -> GapDetector:
    """Build a detector by name (``prediction``, ``full``, ``simplified``)."""
    try:
        cls = DETECTORS[name]
    except KeyError:
        raise InputError(
            f"detector={name!r} is unknown; choose one of {', '.join(DETECTORS)}"
        ) from None
    return cls(**params)
