"""The fused PaperSwitcher (one compiled call per block) against the composed stages it
replaced: two PhaseConverters and two detectors feeding ``_switch_kernel``, bit for bit."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from maglev_spd.dsp.swt import CausalSWT
from maglev_spd.errors import InputError
from maglev_spd.longstator.detectors import DETECTORS, PredictionDetector, make_detector
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.longstator.switching import (
    EVENT_KINDS,
    PaperSwitcher,
    _sensor_state,
    _switch_kernel,
)
from maglev_spd.simulation.longstator import simulate_longstator
from maglev_spd.stage import Outputs, concat_outputs

from signals import two_sensors as _two_sensors


class ComposedSwitcher:
    """PaperSwitcher as it was before fusion: six kernel calls per block (the reference)."""

    def __init__(self, detector: str, detector_params: dict[str, Any] | None = None, **kw: Any):
        self.sw = PaperSwitcher(detector, detector_params, **kw)  # parameters only
        self.conv = [
            PhaseConverter(
                self.sw.count_modulus, self.sw.spike_tolerance_deg, self.sw.spike_edge_window_deg
            )
            for _ in range(2)
        ]
        self.det = [make_detector(detector, **(detector_params or {})) for _ in range(2)]
        self.st = np.zeros(14, np.int64)
        self.st_out = np.zeros(1)

    def process(self, *arrays: np.ndarray) -> Outputs:
        c1 = self.conv[0].process(arrays[0], arrays[1])
        c2 = self.conv[1].process(arrays[2], arrays[3])
        d1 = self.det[0].process(c1["p_ha"])
        d2 = self.det[1].process(c2["p_ha"])
        n = len(arrays[0])
        out_r = np.empty(n)
        active = np.empty(n, np.int8)
        alarm = np.empty(n, np.bool_)
        ev = np.empty((4 * n + 8, 4), np.int64)
        n_ev = np.zeros(1, np.int64)
        sw = self.sw
        _switch_kernel(
            c1["p_ha"],
            c2["p_ha"],
            d1["flag"],
            d2["flag"],
            sw.sensor_spacing_periods,
            sw.count_modulus,
            sw.recovery_samples,
            sw.agreement_tolerance_deg,
            self.st,
            self.st_out,
            out_r,
            active,
            alarm,
            ev,
            n_ev,
        )
        ev = ev[: n_ev[0]]
        with np.errstate(invalid="ignore"):  # NaN -> INT64_MIN, as the fused kernel says
            count = np.floor(out_r / 60.0).astype(np.int64)
        phase = out_r - 60.0 * count
        return {
            "phase_unwrapped_deg": out_r,
            "count": count,
            "phase_deg": phase,
            "active": active,
            "alarm": alarm,
            "statistic1": d1["statistic"],
            "statistic2": d2["statistic"],
            "flag1": d1["flag"],
            "flag2": d2["flag"],
            "event_index": ev[:, 0].copy(),
            "event_kind": ev[:, 1].astype(np.int8),
            "event_sensor": ev[:, 2].astype(np.int8),
            "event_value": ev[:, 3].copy(),
        }


def run(stage: Any, arrays: list[np.ndarray], block: int | None) -> Outputs:
    n = len(arrays[0])
    step = block or max(n, 1)
    return concat_outputs(
        [stage.process(*[a[lo : lo + step] for a in arrays]) for lo in range(0, n, step)]
    )


def assert_identical(a: Outputs, b: Outputs) -> None:
    """Same keys, dtypes, shapes and bytes (NaN payloads and signed zeros included)."""
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        np.testing.assert_array_equal(a[key], b[key], err_msg=f"output {key!r}")
        assert a[key].tobytes() == b[key].tobytes(), key


def recording(scenario: str, seed: int, **kw: Any) -> list[np.ndarray]:
    c = simulate_longstator(scenario, seed=seed, distortion="mixed", **kw).columns
    return [c["s1_phase"], c["s1_count"], c["s2_phase"], c["s2_count"]]


RECORDINGS = {
    "constant": ("constant", 3, {"noise": "low"}),
    "reverse-long": ("reverse", 1, {"sensor_family": "long"}),
    "stop-in-gap-high": ("stop-in-gap", 4, {"noise": "high"}),
}


@pytest.fixture(scope="module")
def recordings() -> dict[str, list[np.ndarray]]:
    return {name: recording(sc, seed, **kw) for name, (sc, seed, kw) in RECORDINGS.items()}


@pytest.mark.parametrize("name", list(DETECTORS))
@pytest.mark.parametrize("block", [40, None, 7])
def test_fused_is_bit_identical_to_composed(
    recordings: dict[str, list[np.ndarray]], name: str, block: int | None
) -> None:
    kinds: set[str] = set()
    for arrays in recordings.values():
        fused = run(PaperSwitcher(name), arrays, block)
        assert_identical(fused, run(ComposedSwitcher(name), arrays, block))
        kinds |= {EVENT_KINDS[int(k)] for k in fused["event_kind"]}
    # the comparison covered the switching logic, not only quiet samples
    assert {"distortion", "switch", "count-correction", "readmitted"} <= kinds


@pytest.mark.parametrize(
    ("name", "params"),
    [
        ("simplified", {"wavelet": "db2", "levels": 3, "c": 0.3, "threshold": 5.0}),
        ("full", {"wavelet": "sym4", "levels": 3, "order": 3, "product_threshold": 4.0}),
        ("prediction", {"order": 4, "eps": 1e-3, "threshold": 10.0}),
    ],
)
def test_fused_is_bit_identical_with_other_parameters(
    recordings: dict[str, list[np.ndarray]], name: str, params: dict[str, Any]
) -> None:
    arrays = recordings["stop-in-gap-high"]
    kw = {"recovery_samples": 25, "agreement_tolerance_deg": 7.0, "spike_tolerance_deg": 9.0}
    fused = run(PaperSwitcher(name, params, **kw), arrays, 40)
    assert_identical(fused, run(ComposedSwitcher(name, params, **kw), arrays, 40))


def test_fused_is_bit_identical_on_bad_values() -> None:
    """NaN, inf and a jumping counter take the same path through both."""
    arrays = [a.copy() for a in recording("constant", 11)]
    arrays[0][500:503] = np.nan
    arrays[2][900] = np.inf
    arrays[3][1200:] += 7
    for name in DETECTORS:
        assert_identical(
            run(PaperSwitcher(name), arrays, 40), run(ComposedSwitcher(name), arrays, 40)
        )


def test_comparison_detects_a_perturbation(recordings: dict[str, list[np.ndarray]]) -> None:
    """The bit-identity check is not vacuous: a 1e-9 deg change of one sample fails it."""
    arrays = recordings["constant"]
    fused = run(PaperSwitcher("simplified"), arrays, 40)
    active1 = int(np.flatnonzero(fused["active"] == 1)[100])
    bumped = [a.copy() for a in arrays]
    bumped[0][active1] += 1e-9
    with pytest.raises(AssertionError):
        assert_identical(fused, run(ComposedSwitcher("simplified"), bumped, 40))
    lost = [a.copy() for a in arrays]  # sensor 2 silently loses a count mid-run
    lost[3][len(lost[3]) // 2 :] -= 1
    with pytest.raises(AssertionError):
        assert_identical(fused, run(ComposedSwitcher("simplified"), lost, 40))


@pytest.mark.parametrize("name", list(DETECTORS))
def test_fused_state_is_the_component_stages_state(name: str) -> None:
    """The packed state holds what the composed stages hold after the same input (but for
    the reconstruction and its masks, which the simplified detector does not compute)."""
    _true, n1, p1, n2, p2 = _two_sensors()
    sw, ref = PaperSwitcher(name), ComposedSwitcher(name)
    for lo in range(0, 600, 40):
        sw.process(p1[lo : lo + 40], n1[lo : lo + 40], p2[lo : lo + 40], n2[lo : lo + 40])
        ref.process(p1[lo : lo + 40], n1[lo : lo + 40], p2[lo : lo + 40], n2[lo : lo + 40])
    sf, si = sw.snapshot()["float"], sw.snapshot()["int"]
    np.testing.assert_array_equal(si[:14], ref.st)
    np.testing.assert_array_equal(sf[:1], ref.st_out)
    for i in range(2):
        conv_i, conv_f, swt_count, buffers, w, hist, filled = _sensor_state.py_func(
            sf, si, i, *sw._dims
        )
        np.testing.assert_array_equal(conv_i, ref.conv[i]._state["int"])
        np.testing.assert_array_equal(conv_f, ref.conv[i]._state["float"])
        det = ref.det[i]
        swt = getattr(det, "_swt", None)
        if swt is not None:
            np.testing.assert_array_equal(swt_count, swt._state["count"])
            for b, key in enumerate(CausalSWT.HISTORY_KEYS):
                if key in ("keep", "rhist") and name == "simplified":
                    assert not buffers[b].any()  # the product needs no reconstruction
                    continue
                np.testing.assert_array_equal(buffers[b], swt._state[key], err_msg=key)
        nlms = getattr(det, "_predictor", None)
        if nlms is not None:
            np.testing.assert_array_equal(w, nlms._state["w"])
            np.testing.assert_array_equal(hist, nlms._state["hist"])
            np.testing.assert_array_equal(filled, nlms._state["filled"])


def test_fused_accepts_other_dtypes_lists_and_read_only_blocks() -> None:
    _true, n1, p1, n2, p2 = _two_sensors()
    ro = [a.copy() for a in (p1, n1, p2, n2)]
    for a in ro:
        a.setflags(write=False)
    variants = [
        [p1.astype(np.float32), n1.astype(np.int32), p2, n2.astype(np.uint16)],
        [p1.tolist(), n1.tolist(), p2.tolist(), n2.tolist()],
        ro,
        [p1[::-1].copy()[::-1], n1, p2, n2],  # non-contiguous view
    ]
    for arrays in variants:
        want = ComposedSwitcher("full").process(*arrays)
        assert_identical(PaperSwitcher("full").process(*arrays), want)


@pytest.mark.parametrize(
    "arrays",
    [
        [np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3)],
        [np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2)), np.zeros((3, 2))],
        [np.zeros(3), np.zeros(3), np.zeros(3)],
    ],
)
def test_fused_rejects_bad_blocks(arrays: list[np.ndarray]) -> None:
    sw = PaperSwitcher()
    with pytest.raises(InputError, match="s1_phase, s1_count, s2_phase, s2_count"):
        sw.process(*arrays)


def test_restore_rejects_a_snapshot_of_another_configuration() -> None:
    snap = PaperSwitcher("full").snapshot()
    with pytest.raises(InputError, match="snapshot does not fit"):
        PaperSwitcher("simplified").restore(snap)
    PaperSwitcher("full").restore(snap)


def test_empty_block_and_no_event_outputs() -> None:
    sw = PaperSwitcher()
    out = sw.process(np.zeros(0), np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64))
    assert all(len(v) == 0 for v in out.values())
    assert out["event_kind"].dtype == np.int8 and out["event_index"].dtype == np.int64


def test_fused_flags_like_the_detectors_at_a_tie() -> None:
    """A statistic exactly at the threshold is not a flag (``>``, as GapDetector._flag)."""
    n = 200
    threshold = PredictionDetector().threshold
    p1 = np.full(n, 30.0)
    p1[100:] += threshold  # |e| of the persistence prediction is exactly the threshold
    c = np.full(n, 1000, np.int64)
    arrays = [p1, c, np.full(n, 30.0), c - 3]
    fused = run(PaperSwitcher("prediction"), arrays, 40)
    assert fused["statistic1"][100] == threshold and not fused["flag1"][100]
    assert_identical(fused, run(ComposedSwitcher("prediction"), arrays, 40))


def test_a_large_block_leaves_no_large_scratch_behind() -> None:
    _true, n1, p1, n2, p2 = _two_sensors(n=20_000)
    sw = PaperSwitcher()
    sw.process(p1[:400], n1[:400], p2[:400], n2[:400])
    kept = sw._ev
    assert kept.shape[0] >= 4 * 400 + 9
    sw.process(p1[400:], n1[400:], p2[400:], n2[400:])
    assert sw._ev is kept  # a batch-sized event buffer is not kept in the stage
