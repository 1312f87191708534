"""The voting switcher: masking from the first distorted sample, EMI, coasting, alarm."""

import numpy as np
import pytest
from hypothesis import given

from maglev_spd.longstator.switching import EVENT_KINDS
from maglev_spd.longstator.voting import VotingSwitcher

from stage_contract import check_stage_contract, split_points
from test_longstator_algorithms import _two_sensors


def _kinds(out: dict[str, np.ndarray]) -> list[str]:
    return [EVENT_KINDS[int(k)] for k in out["event_kind"]]


@pytest.mark.parametrize("slope", [1.5, -1.5, 0.05])
def test_lost_counts_masked_at_first_sample(slope: float) -> None:
    loss = (300, 700) if slope > 0 else (700, 300)
    true, n1, p1, n2, p2 = _two_sensors(slope=slope, loss_at=loss)
    out = VotingSwitcher().process(p1, n1, p2, n2)
    np.testing.assert_allclose(out["phase_unwrapped_deg"], true, atol=1e-9)
    assert not out["alarm"].any()
    assert _kinds(out).count("count-correction") == 2


def _noisy(true: np.ndarray, seed: int = 0, sigma: float = 0.2):
    rng = np.random.default_rng(seed)
    a = true + rng.normal(0, sigma, len(true))
    b = true - 180.0 + rng.normal(0, sigma, len(true))
    n1, n2 = np.floor(a / 60).astype(np.int64), np.floor(b / 60).astype(np.int64)
    return a - 60 * n1, n1, b - 60 * n2, n2


def test_emi_on_healthy_sensor_is_masked_without_alarm() -> None:
    true = 60.0 * 500 + 1.2 * np.arange(2000)
    p1, n1, p2, n2 = _noisy(true)
    p1[[400, 401, 1200]] = np.mod(p1[[400, 401, 1200]] + 35.0, 60.0)  # EMI hits, sensor 1
    p2[900] = np.mod(p2[900] - 25.0, 60.0)  # and sensor 2
    out = VotingSwitcher().process(p1, n1, p2, n2)
    err = np.abs(out["phase_unwrapped_deg"] - true)
    assert err.max() < 1.5  # within the healthy sensors' noise floor (sigma 0.2)
    assert not out["alarm"].any()


def test_emi_on_both_sensors_coasts_without_alarm() -> None:
    true = 60.0 * 500 + 1.2 * np.arange(1000)
    p1, n1, p2, n2 = _noisy(true, seed=1)
    p1[500] = np.mod(p1[500] + 30.0, 60.0)
    p2[500] = np.mod(p2[500] - 30.0, 60.0)
    out = VotingSwitcher().process(p1, n1, p2, n2)
    assert "coast" in _kinds(out) and not out["alarm"].any()
    assert np.abs(out["phase_unwrapped_deg"] - true).max() < 1.5


def test_both_sensors_distorted_raises_alarm() -> None:
    true = 60.0 * 500 + 1.2 * np.arange(1000)
    p1, n1, p2, n2 = _noisy(true, seed=2)
    rng = np.random.default_rng(5)
    p1[400:460] = rng.uniform(0, 60, 60)
    p2[400:460] = rng.uniform(0, 60, 60)
    out = VotingSwitcher(max_coast_samples=10).process(p1, n1, p2, n2)
    assert out["alarm"][412:460].all() and (out["active"][412:460] == 0).all()


@given(splits=split_points(1200))
def test_voting_chunked(splits: list[int]) -> None:
    _, n1, p1, n2, p2 = _two_sensors()
    check_stage_contract(lambda: VotingSwitcher(), [p1, n1, p2, n2], splits)
