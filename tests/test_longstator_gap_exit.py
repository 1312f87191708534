"""Gap exits of the voting switcher on a pair whose disagreement is noisy (σ_d ≈ 0.5°, as
on another sensor model's field sample) and whose gap zones are nearly a spacing long."""

import numpy as np
import pytest

from maglev_spd.longstator.voting import VotingSwitcher

SPEED_DEG = 0.925  # 10 km/h at 86 mm and 500 µs [deg/sample]
ZONE_DEG = 156.0  # the leading sensor's zone: 0.87 of the 3-period spacing
STALL_END_DEG = 140.0  # the phase stalls at half speed over this, then snaps back


def _stall(x: np.ndarray, start: float) -> np.ndarray:
    """A sensor's error crossing a gap zone from ``start``: its phase moves at half the
    speed (the error falls to -70°, so the count is lost on the way and the error passes
    back through 0 modulo 60° for several samples), snaps back to -61° and settles at one
    lost count (-60°) at the zone's end."""
    s = x - start
    e = np.zeros_like(x)
    stall = (s >= 0) & (s < STALL_END_DEG)
    e[stall] = -0.5 * s[stall]
    tail = (s >= STALL_END_DEG) & (s < ZONE_DEG)
    e[tail] = -61.0 + (s[tail] - STALL_END_DEG) / (ZONE_DEG - STALL_END_DEG)
    e[s >= ZONE_DEG] = -60.0
    return e


def _pair(seed: int, sigma: float):
    rng = np.random.default_rng(seed)
    k = np.arange(3000)
    x = 60.0 * 1000 + 7.0 + SPEED_DEG * k
    gap = x[0] + 900.0  # sensor 1 meets the gap here, sensor 2 three periods later
    u1 = x + _stall(x, gap) + rng.normal(0, sigma, len(k))
    u2 = x - 180.0 + _stall(x - 180.0, gap) + rng.normal(0, sigma, len(k))
    p1, n1 = np.mod(u1, 60.0), np.floor(u1 / 60.0).astype(np.int64)
    p2, n2 = np.mod(u2, 60.0), np.floor(u2 / 60.0).astype(np.int64)
    return x, p1, n1, p2, n2


@pytest.mark.parametrize("seed", range(8))
def test_a_sensor_passing_back_through_agreement_in_its_gap_is_not_the_output(seed: int) -> None:
    """The leading sensor's stalled phase passes back within the tolerance of the other
    one near its zone's end (one count lost) and is re-admitted there, still stalling. The
    trailing sensor cannot be entering that gap yet (it is a spacing behind the zone's
    start, and the pair's noise must not make that start look earlier), so the output
    stays on it: nothing more than the noise off, unalarmed."""
    x, p1, n1, p2, n2 = _pair(seed, sigma=0.35)
    out = VotingSwitcher(pair_offset_deg=0.0).process(p1, n1, p2, n2)
    err = out["phase_unwrapped_deg"] - x
    ok = ~out["alarm"]
    assert np.abs(err[ok]).max() < 3.0
    assert ok[100:].all()
