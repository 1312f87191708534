"""Causal SWT against pywt.swt, NLMS against padasip, delays against paper A Eqs. 13–15."""

import numpy as np
import padasip
import pytest
import pywt
from hypothesis import given

from maglev_spd.dsp.nlms import NlmsPredictor
from maglev_spd.dsp.swt import CausalSWT, level_delays
from maglev_spd.errors import InputError

from stage_contract import check_stage_contract, split_points

SWT_ATOL = 1e-9  # float64 round-off over a few taps


def _signal(n: int = 512, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=n).cumsum() * 3.0


@pytest.mark.parametrize("wavelet", ["haar", "db2", "db4", "sym4"])
@pytest.mark.parametrize("levels", [2, 3])
def test_swt_matches_pywt(wavelet: str, levels: int) -> None:
    x = _signal()
    swt = CausalSWT(wavelet, levels=levels, threshold=-np.inf)
    out = swt.process(x)
    ref = pywt.swt(x, wavelet, level=levels, trim_approx=False)  # coarsest first
    n_half = len(pywt.Wavelet(wavelet).rec_lo) // 2
    for j in range(1, levels + 1):
        mine = out[f"d{j}"][swt.delays[j - 1] :]  # undo the emission delay D_j
        shift = (n_half - 1) * (2**j - 1)  # pywt's alignment for longer filters
        theirs = ref[levels - j][1][shift:]
        m = len(x) - 2 * (2 * n_half) * 2**levels  # stay clear of pywt's periodic end
        np.testing.assert_allclose(mine[64:m], theirs[64:m], atol=SWT_ATOL)
    # without thresholding, Eq. 11 (x 1/2 per level) reconstructs the input exactly
    rec = out["reconstruction"][swt.latency_samples :]
    np.testing.assert_allclose(rec[100:400], x[100:400], atol=SWT_ATOL)


def test_swt_rejects_bad_parameters() -> None:
    with pytest.raises(InputError, match="wavelet='nope'"):
        CausalSWT("nope")
    with pytest.raises(InputError, match="not orthogonal"):
        CausalSWT("bior2.2")
    with pytest.raises(InputError, match="levels=1"):
        CausalSWT("haar", levels=1)
    with pytest.raises(InputError, match="c=1.5"):
        CausalSWT("haar", c=1.5)


def test_delays_equal_eq13() -> None:
    # Eq. 13: k - k_j = 2^{j+1} N - 2N - j
    for n_half in (1, 2, 3):
        for j in (1, 2, 3):
            assert level_delays(n_half, j)[-1] == 2 ** (j + 1) * n_half - 2 * n_half - j


def _ramp_with_step(step_at: int, n: int = 120, slope: float = 1.9, drop: float = 60.0):
    x = 3000.0 + slope * np.arange(n)
    x[step_at:] -= drop
    return x


def test_measured_product_delay_is_eq15() -> None:
    # Eq. 15: the product peaks int((1 - c)(2^{j+1}N - 2N - j)) = 2 samples after the step
    for step_at in (40, 41, 57):
        out = CausalSWT("haar", levels=2, c=0.5).process(_ramp_with_step(step_at))
        assert int(np.nanargmax(out["p1"])) - step_at == 2


def test_measured_reconstruction_delay_is_eq14() -> None:
    # Eq. 14: the reconstruction of sample k is available at k + 4 (Haar, j = 2)
    x = _ramp_with_step(50)
    out = CausalSWT("haar", levels=2).process(x)
    rec = out["reconstruction"]
    jump = np.flatnonzero(np.abs(np.diff(rec)) > 30.0)
    assert jump.tolist() == [50 + 4 - 1]


def test_threshold_removes_noise_keeps_step() -> None:
    rng = np.random.default_rng(3)
    x = _ramp_with_step(200, n=400) + rng.normal(0, 0.3, 400)
    out = CausalSWT("haar", levels=2, threshold=10.0).process(x)
    rec = out["reconstruction"][4:]
    clean = _ramp_with_step(200, n=400)[:-4]
    resid_noisy = np.std(x[50:190] - clean[50:190])
    resid_rec = np.std(rec[50:190] - clean[50:190])
    assert resid_rec < 0.8 * resid_noisy
    assert abs((rec[205] - rec[195]) - (clean[205] - clean[195])) < 3.0  # step kept


@given(splits=split_points(300))
def test_swt_chunked_equals_whole(splits: list[int]) -> None:
    x = _signal(300, seed=1)
    check_stage_contract(lambda: CausalSWT("db2", levels=3, threshold=5.0), [x], splits)


@pytest.mark.parametrize("order", [1, 2, 5])
def test_nlms_matches_padasip(order: int) -> None:
    x = np.cumsum(np.random.default_rng(order).normal(1.0, 0.3, 600)) + 1000.0
    w0 = np.zeros(order)
    w0[0] = 1.0
    ref = padasip.filters.FilterNLMS(n=order, mu=1.0, eps=1e-6, w=w0.copy())
    regressors = np.array([x[k - order : k][::-1] for k in range(order, len(x))])
    y, e, _ = ref.run(x[order:], regressors)
    out = NlmsPredictor(order=order, eps=1e-6).process(x)
    np.testing.assert_allclose(out["prediction"][order:], y, rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(out["error"][order:], e, rtol=1e-12, atol=1e-9)
    assert np.isnan(out["error"][:order]).all()


def test_nlms_unit_step_is_eq6() -> None:
    # μ = 1/λmax(p pᵀ) = 1/‖p‖²: after an update the a-posteriori error is zero
    p = NlmsPredictor(order=3, eps=0.0)
    x = np.array([5.0, 3.0, 4.0, 10.0])
    p.process(x)
    w = p.weights
    assert w @ np.array([4.0, 3.0, 5.0]) == pytest.approx(10.0)


def test_nlms_nan_restarts_history() -> None:
    x = np.arange(20.0)
    x[10] = np.nan
    out = NlmsPredictor(order=2).process(x)
    assert np.isnan(out["error"][10:13]).all() and np.isfinite(out["error"][13:]).all()


@given(splits=split_points(200))
def test_nlms_chunked_equals_whole(splits: list[int]) -> None:
    x = _signal(200, seed=2)
    check_stage_contract(lambda: NlmsPredictor(order=3), [x], splits)
