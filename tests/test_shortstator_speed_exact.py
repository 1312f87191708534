"""The speed stages' plain-float shortcuts give numpy's bits exactly: the line fit with its
QR factors precomputed per probe geometry equals :func:`fit_crossings`, and ``np_sum``
equals ``np.sum`` for the few terms it is used on."""

from __future__ import annotations

import numpy as np
import pytest

from maglev_spd.shortstator.speed import np_sum
from maglev_spd.shortstator.speed_lsq import _line_designs, _line_fit, fit_crossings

X = (0.0, 0.08, 0.16, 0.24)


@pytest.mark.parametrize("sub", [(0, 1, 2, 3), (0, 2, 3), (1, 3), (0, 1, 2)])
def test_precomputed_line_fit_is_fit_crossings_bit_for_bit(sub):
    rng = np.random.default_rng(sum(sub))
    design = _line_designs(X)[sub]
    x = np.array(X)[list(sub)]
    for _ in range(200):
        t = rng.uniform(0, 100) + x / rng.uniform(0.3, 120) + rng.normal(0, 1e-5, len(x))
        coef, res, lev = fit_crossings(x, t, 1)
        alpha, beta, r = _line_fit(design, t.tolist())
        assert (alpha, beta) == tuple(coef.tolist())
        assert r == res.tolist()
        assert design[3] == lev.tolist()


def test_np_sum_rounds_as_numpy():
    rng = np.random.default_rng(0)
    for n in range(1, 12):
        for _ in range(200):
            v = rng.normal(size=n) * rng.uniform(0, 100, size=n)
            assert np_sum(v.tolist()) == float(np.sum(v))


def test_the_comparison_can_fail():
    # summed in another order, the bits differ for some inputs: the test above can fail
    rng = np.random.default_rng(1)
    vals = [rng.normal(size=4).tolist() for _ in range(200)]
    assert any(np_sum(v[::-1]) != float(np.sum(v)) for v in vals)
