"""Synthetic two-sensor signals with known answers, shared by the long-stator tests."""

import numpy as np


def split(true: np.ndarray, modulus: int = 65536) -> tuple[np.ndarray, np.ndarray]:
    count = np.floor(true / 60.0).astype(np.int64)
    return true - 60.0 * count, np.mod(count, modulus)


def two_sensors(
    n: int = 1200,
    slope: float = 1.5,
    loss_at: tuple[int, int] = (300, 700),
    start: float = 60.0 * 65530,
):
    """Sensor 1 loses a count at loss_at[0], sensor 2 at loss_at[1] (3 periods behind)."""
    true = start + slope * np.arange(n)
    p1, n1 = split(true)
    p2, n2 = split(true - 180.0)
    n1 = n1.copy()
    n2 = n2.copy()
    step = -1 if slope > 0 else 1
    n1[loss_at[0] :] += step
    n2[loss_at[1] :] += step
    return true, np.mod(n1, 65536), p1, np.mod(n2, 65536), p2
