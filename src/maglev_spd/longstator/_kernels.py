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

__all__ = ["NO_REFCOUNT", "convert_kernel", "emit"]


def _no_refcount_options() -> dict[str, bool]:
    """``{"_nrt": False}`` where this numba knows the option, else ``{}``.

    A kernel that allocates nothing may be compiled without numba's reference counting:
    its inlined helpers then pass array arguments without an atomic incref/decref each
    (the voting kernel runs 2-3x faster). The option is numba's own (``CPUTargetOptions``),
    not a documented one, so a numba without it compiles the same kernel with reference
    counting - slower, never different.
    """
    try:
        from numba.core.cpu import CPUTargetOptions
    except ImportError:  # pragma: no cover - another numba layout
        return {}
    return {"_nrt": False} if hasattr(CPUTargetOptions, "_nrt") else {}


#: numba options for a kernel that allocates nothing (see :func:`_no_refcount_options`)
NO_REFCOUNT = _no_refcount_options()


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
