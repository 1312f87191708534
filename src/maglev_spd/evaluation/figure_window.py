"""The time window a report's figures show: ``--window T0:T1`` in seconds since the
recording's first sample."""

from __future__ import annotations

import numpy as np

from maglev_spd.errors import InputError

__all__ = ["parse_window_s", "window_rows"]


def parse_window_s(spec: str | None) -> tuple[float, float] | None:
    """``"T0:T1"`` [s] -> ``(T0, T1)``; ``None`` stays ``None``.

    Examples
    --------
    >>> parse_window_s("1.5:2")
    (1.5, 2.0)
    >>> try:
    ...     parse_window_s("2:1")
    ... except InputError as exc:
    ...     print(exc)
    --window '2:1': expected T0:T1 in seconds since the first sample, 0 <= T0 < T1
    """
    if spec is None:
        return None
    msg = f"--window {spec!r}: expected T0:T1 in seconds since the first sample, 0 <= T0 < T1"
    parts = spec.split(":")
    if len(parts) != 2:
        raise InputError(msg)
    try:
        t0, t1 = float(parts[0]), float(parts[1])
    except ValueError:
        raise InputError(msg) from None
    if not (np.isfinite(t0) and np.isfinite(t1) and 0.0 <= t0 < t1):
        raise InputError(msg)
    return t0, t1


def window_rows(t: np.ndarray, span_s: tuple[float, float]) -> slice:
    """The rows whose time since the first sample lies in ``[T0, T1]``; an
    :class:`~maglev_spd.errors.InputError` naming the recording's length when none does.

    Examples
    --------
    >>> window_rows(np.arange(10) * 0.5 + 100.0, (1.0, 2.0))
    slice(2, 5, None)
    """
    t = np.asarray(t, np.float64)
    ts = t - float(t[0]) if len(t) else t
    lo = int(np.searchsorted(ts, span_s[0], side="left"))
    hi = int(np.searchsorted(ts, span_s[1], side="right"))
    if hi - lo < 2:
        length = float(ts[-1]) if len(ts) else 0.0
        raise InputError(
            f"--window {span_s[0]:g}:{span_s[1]:g}: fewer than 2 samples in it (the "
            f"recording spans 0 to {length:.3f} s)"
        )
    return slice(lo, hi)
