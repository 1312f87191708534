"""The DSP stages' compiled kernels, for compiled drivers that run them on their own state.

:class:`~maglev_spd.longstator.switching.PaperSwitcher` inlines them into its fused block
kernel; each stage's own ``process`` calls the same function, so there is one
implementation of each algorithm.

- :func:`nlms_kernel`: NLMS one-step prediction (:class:`~maglev_spd.dsp.nlms.NlmsPredictor`);
- :func:`swt_kernel`: causal stationary wavelet transform and multiscale products
  (:class:`~maglev_spd.dsp.swt.CausalSWT`).
"""

from __future__ import annotations

from maglev_spd.dsp.nlms import nlms_kernel
from maglev_spd.dsp.swt import swt_kernel

__all__ = ["nlms_kernel", "swt_kernel"]
