"""Class defaults are the configuration's defaults: a stage built in a notebook with its
defaults runs what ``maglev-spd switch`` runs (config.py is the one source)."""

import inspect

import numpy as np
import pytest

from maglev_spd.config import PAPER_A_DEFAULTS, SwitchingConfig, VehicleConfig
from maglev_spd.longstator.detectors import FullDetector, PredictionDetector, SimplifiedDetector
from maglev_spd.longstator.simulate import simulate_longstator
from maglev_spd.longstator.switching import PaperSwitcher, switcher_from_config
from maglev_spd.longstator.voting import VotingSwitcher

V = VehicleConfig()
LS, SW = V.longstator, V.switching
# class -> {constructor parameter: its configuration value}
MAPPING = {
    VotingSwitcher: {
        "sensor_spacing_periods": LS.sensor_spacing_periods,
        "count_modulus": LS.count_modulus,
        "tooth_slot_period_mm": LS.tooth_slot_period_mm,
        "sample_period_s": LS.sample_period_s,
        "pair_offset_deg": LS.pair_offset_deg,
        "gate_deg": SW.voting_gate_deg,
        "readmit_samples": SW.voting_readmit_samples,
        "max_coast_samples": SW.voting_max_coast_samples,
        "max_speed_mps": SW.voting_max_speed_mps,
        "spike_tolerance_deg": SW.spike_tolerance_deg,
        "spike_edge_window_deg": SW.spike_edge_window_deg,
        "count_edge_misalignment_deg": SW.voting_count_edge_misalignment_deg,
    },
    PaperSwitcher: {
        "sensor_spacing_periods": LS.sensor_spacing_periods,
        "count_modulus": LS.count_modulus,
        "recovery_samples": SW.recovery_samples,
        "agreement_tolerance_deg": SW.agreement_tolerance_deg,
        "spike_tolerance_deg": SW.spike_tolerance_deg,
        "spike_edge_window_deg": SW.spike_edge_window_deg,
    },
    PredictionDetector: {
        "threshold": SW.prediction_threshold_deg,
        "order": SW.nlms_order,
        "eps": SW.nlms_eps,
    },
    FullDetector: {
        "threshold": SW.prediction_threshold_deg,
        "wavelet": SW.wavelet,
        "levels": SW.levels,
        "c": SW.product_offset_c,
        "product_threshold": SW.product_threshold,
        "order": SW.nlms_order,
        "eps": SW.nlms_eps,
    },
    SimplifiedDetector: {
        "threshold": SW.product_threshold,
        "wavelet": SW.wavelet,
        "levels": SW.levels,
        "c": SW.product_offset_c,
    },
}


@pytest.mark.parametrize("cls", list(MAPPING), ids=lambda c: c.__name__)
def test_class_defaults_are_the_config_defaults(cls: type) -> None:
    params = inspect.signature(cls.__init__).parameters
    for name, value in MAPPING[cls].items():
        assert params[name].default == value, f"{cls.__name__}({name}=...)"


@pytest.mark.parametrize("name", ["prediction", "full", "simplified", "voting"])
def test_a_switcher_with_its_defaults_is_what_the_cli_runs(name: str) -> None:
    rec = simulate_longstator("stop-in-gap", seed=2)
    cols = [rec.columns[c] for c in ("s1_phase", "s1_count", "s2_phase", "s2_count")]
    cli = switcher_from_config(LS, SW, name).process(*cols)
    mine = (VotingSwitcher() if name == "voting" else PaperSwitcher(name)).process(*cols)
    for key in ("phase_unwrapped_deg", "active", "alarm"):
        np.testing.assert_array_equal(mine[key], cli[key])


def test_paper_a_values_are_selectable() -> None:
    paper = SwitchingConfig(**PAPER_A_DEFAULTS)
    assert paper.product_threshold == 10.0 != SwitchingConfig().product_threshold
    sw = switcher_from_config(LS, paper, "simplified")
    assert sw.detector_params["threshold"] == 10.0  # type: ignore[attr-defined]
