"""Compiled kernels shared by the long-stator switchers.

- :func:`emit`: append one event row ``(index, kind, sensor, value)`` (kinds:
  :class:`~maglev_spd.longstator.events.EventKind`);
- :func:`convert_kernel`: the phase converter ``p_ha = 60 n + p_h`` with spike removal
  (:class:`~maglev_spd.longstator.preprocess.PhaseConverter`), which the paper switcher's
  fused kernel inlines.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.longstator.preprocess import convert_kernel

__all__ = ["convert_kernel", "emit"]


@njit(cache=True, error_model="numpy", inline="always")
def emit(ev: np.ndarray, n_ev: np.ndarray, index: int, kind: int, sensor: int, value: int) -> None:
    """Write event ``(index, kind, sensor, value)`` to row ``n_ev[0]`` of ``ev`` and count
    it; an event beyond ``ev``'s capacity is dropped (callers size ``ev`` for the most a
    block can emit)."""
    i = n_ev[0]
    if i < ev.shape[0]:
        ev[i, 0] = index
        ev[i, 1] = kind
        ev[i, 2] = sensor
        ev[i, 3] = value
        n_ev[0] = i + 1
