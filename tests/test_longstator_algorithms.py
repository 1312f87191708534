"""Converter, detectors and the paper's switcher on synthetic signals with known answers."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from maglev_spd.errors import InputError
from maglev_spd.longstator.detectors import DETECTORS, make_detector
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.longstator.switching import EVENT_KINDS, PaperSwitcher

from signals import split as _split
from signals import two_sensors as _two_sensors
from stage_contract import check_stage_contract, split_points

PAPER_DELAY = {"prediction": 0, "full": 4, "simplified": 2}  # §5, Eqs. 14–15


def test_converter_unwraps_counter() -> None:
    true = 60.0 * 65534 + 2.0 * np.arange(400)
    phase, count = _split(true)
    out = PhaseConverter(count_modulus=65536).process(phase, count)
    np.testing.assert_allclose(out["p_ha"], true)
    assert out["count_unwrapped"][-1] == 65534 + 13


def test_converter_removes_edge_spikes_only_near_edges() -> None:
    true = 1000 * 60.0 + 0.5 * np.arange(300)
    phase, count = _split(true)
    count = count.copy()
    edges = np.flatnonzero(np.diff(count)) + 1
    count[edges] -= 1  # the count edge lags the phase wrap by one sample
    out = PhaseConverter().process(phase, count)
    assert out["spike"][edges].all()
    assert np.max(np.abs(out["p_ha"] - true)) <= 0.5 + 1e-9  # held for one sample
    # a 60-degree jump far from the period boundary is a real change: kept
    phase2 = np.full(10, 30.0)
    count2 = np.r_[np.full(5, 100), np.full(5, 99)]
    out2 = PhaseConverter().process(phase2, count2)
    assert not out2["spike"].any()


@given(
    modulus=st.integers(4, 2**40),
    counts=st.lists(st.integers(-(2**50), 2**50), min_size=1, max_size=60),
    near=st.booleans(),
)
def test_converter_unwraps_any_counter_like_integer_arithmetic(
    modulus: int, counts: list[int], near: bool
) -> None:
    """The unwrapped count follows each step of the raw count modulo the counter, taken
    in [-modulus/2, modulus/2) (exact Python integers as the reference), for counts
    inside and outside [0, modulus): the kernel divides only outside."""
    if near:  # a counter that mostly counts, now and then wraps or jumps
        counts = [counts[0] + sum(c % 3 - 1 for c in counts[: i + 1]) for i in range(len(counts))]
    half = modulus // 2
    want, last = [], None
    for c in counts:
        raw = c % modulus
        if last is None:
            want.append(raw)
        else:
            step = (raw - last) % modulus
            want.append(want[-1] + (step - modulus if step >= half else step))
        last = raw
    out = PhaseConverter(count_modulus=modulus).process(
        np.full(len(counts), 30.0), np.array(counts, dtype=np.int64)
    )
    assert out["count_unwrapped"].tolist() == want


@given(splits=split_points(500))
def test_converter_chunked(splits: list[int]) -> None:
    true = 60.0 * 65530 + 1.7 * np.arange(500)
    phase, count = _split(true)
    check_stage_contract(lambda: PhaseConverter(), [phase, count], splits)


@pytest.mark.parametrize("name", list(DETECTORS))
@pytest.mark.parametrize("slope", [0.3, 1.9, -1.9])
def test_detector_delay_matches_paper(name: str, slope: float) -> None:
    """Measured delay from the first distorted sample to the first flag (Eqs. 14–15).

    A lost count lags the motion: -60 deg moving forward, +60 deg in reverse.
    """
    step_at = 150
    x = 6000.0 + slope * np.arange(300)
    x[step_at:] -= 60.0 * np.sign(slope)
    det = make_detector(name)
    flags = det.process(x)["flag"]
    first = int(np.argmax(flags[20:])) + 20
    assert first - step_at == PAPER_DELAY[name] == det.latency_samples


@pytest.mark.parametrize("name", list(DETECTORS))
def test_detector_quiet_on_clean_motion(name: str) -> None:
    x = 6000.0 + 1.9 * np.arange(2000) + np.random.default_rng(0).normal(0, 0.2, 2000)
    assert not make_detector(name).process(x)["flag"][20:].any()


@pytest.mark.parametrize("name", list(DETECTORS))
@given(splits=split_points(300))
def test_detector_chunked(name: str, splits: list[int]) -> None:
    x = 6000.0 + 1.2 * np.arange(300) + np.random.default_rng(1).normal(0, 0.3, 300)
    x[120:] -= 60.0
    check_stage_contract(lambda: make_detector(name), [x], splits)


def test_make_detector_rejects_unknown() -> None:
    with pytest.raises(InputError, match="choose one of prediction, full, simplified"):
        make_detector("wavelets")


@pytest.mark.parametrize("name", list(DETECTORS))
@pytest.mark.parametrize("slope", [1.5, -1.5])
def test_switcher_corrects_both_losses(name: str, slope: float) -> None:
    loss = (300, 700) if slope > 0 else (700, 300)  # in reverse, sensor 2 meets the gap first
    true, n1, p1, n2, p2 = _two_sensors(slope=slope, loss_at=loss)
    # the thresholds and recovery time these delays were measured with (the
    # configuration's product threshold of 40 deg², tuned for 'simplified', also
    # thresholds 'full''s reconstruction, and its 4-sample recovery is shorter than
    # 'full''s distortion here)
    params = {"full": {"threshold": 20.0, "product_threshold": 10.0}}.get(name, {})
    sw = PaperSwitcher(name, detector_params=params, recovery_samples=40)
    out = sw.process(p1, n1, p2, n2)
    err = out["phase_unwrapped_deg"] - true
    delay = PAPER_DELAY[name]
    wrong = np.flatnonzero(np.abs(err) > 1e-6)
    # only the detector's delay after a loss of the *active* sensor is wrong, never
    # afterwards (no count slip); in reverse the first loss hits the inactive sensor 2
    hits = [loss[0], loss[1]] if slope > 0 else [loss[0]]
    expected = sorted(i for h in hits for i in range(h, h + delay))
    assert wrong.tolist() == expected
    kinds = [EVENT_KINDS[int(k)] for k in out["event_kind"]]
    # forward: 1 -> 2 at the first loss, 2 -> 1 at the second; reverse: the inactive sensor 2
    # is corrected without a switch, then 1 -> 2
    assert kinds.count("switch") == (2 if slope > 0 else 1)
    assert kinds.count("count-correction") == 2
    assert not out["alarm"][max(loss) + delay :].any()


def test_switcher_alarm_when_both_distorted() -> None:
    true, n1, p1, n2, p2 = _two_sensors(loss_at=(300, 302))
    out = PaperSwitcher("simplified", recovery_samples=40).process(p1, n1, p2, n2)
    assert out["alarm"][304:320].all()
    assert (out["active"][304:320] == 0).all()
    # the held output is the last trusted value, never a wrong count presented as trusted
    assert np.all(out["phase_unwrapped_deg"][304:320] <= true[304])


def test_switcher_guard_catches_silent_loss_of_inactive_sensor() -> None:
    # sensor 2 silently changes its count (its detector threshold is huge)
    true, n1, p1, n2, p2 = _two_sensors(loss_at=(10**6, 500))
    sw = PaperSwitcher("prediction", detector_params={"threshold": 1e9}, recovery_samples=30)
    out = sw.process(p1, n1, p2, n2)
    np.testing.assert_allclose(out["phase_unwrapped_deg"], true)
    kinds = [EVENT_KINDS[int(k)] for k in out["event_kind"]]
    assert "disagreement" in kinds and "count-correction" in kinds
    assert out["alarm"][500:530].all() and not out["alarm"][600:].any()


@given(splits=split_points(1200), name=st.sampled_from(list(DETECTORS)))
def test_switcher_chunked(splits: list[int], name: str) -> None:
    _true, n1, p1, n2, p2 = _two_sensors()
    check_stage_contract(lambda: PaperSwitcher(name), [p1, n1, p2, n2], splits)


def test_switcher_rejects_mismatched_arrays() -> None:
    with pytest.raises(InputError, match="one length"):
        PaperSwitcher().process(np.zeros(3), np.zeros(3), np.zeros(2), np.zeros(3))


def test_nearest_edge_rule_survives_emi_while_count_lags() -> None:
    """The count lags the phase edge by 40 samples (firmware hysteresis) and an EMI hit
    lands inside the lag. Paper A's hold rule then releases the held value and shows the
    lag as a whole period; the nearest rule keeps p_ha on the true phase."""
    from maglev_spd.longstator.preprocess import PhaseConverter

    true = 60.0 * 100 + 50.0 + 0.25 * np.arange(200)  # crosses an edge at sample 40
    phase = np.mod(true, 60.0)
    count = np.floor(true / 60.0).astype(np.int64)
    count[40:80] -= 1  # the count edge comes 40 samples (10°) late
    phase[50] = np.mod(phase[50] + 20.0, 60.0)  # EMI
    hold = PhaseConverter(edge_rule="hold").process(phase, count)["p_ha"]
    near = PhaseConverter(edge_rule="nearest").process(phase, count)["p_ha"]
    keep = np.arange(200) != 50
    assert np.abs(hold - true)[keep].max() > 50.0  # the paper's rule: a period off
    np.testing.assert_allclose(near[keep], true[keep], atol=1e-9)
    with pytest.raises(InputError, match="edge_rule"):
        PhaseConverter(edge_rule="round")


@pytest.mark.parametrize("late", [1, 3, 6])
def test_nearest_rule_takes_the_late_count_of_a_wrap_before_the_start(late: int) -> None:
    """The first sample may itself be a phase-edge spike: the phase wrapped just before
    the recording began and the count follows ``late`` samples later. The nearest rule
    takes that count step (towards the phase's side of the edge, before the phase has
    crossed it) so p_ha is right from it on; before, the spike lasted until the phase left
    the edge window (60 samples here). Mirrored going backwards; a wrap after the first
    sample is continuity as ever (right from the first sample)."""
    from maglev_spd.longstator.preprocess import PhaseConverter

    k = np.arange(120)
    cases = []
    for sign, start in ((1.0, 0.4), (-1.0, 59.6)):
        true = 60.0 * 100 + start + sign * 0.2 * k
        count = np.floor(true / 60.0).astype(np.int64)
        count[:late] -= int(sign)  # a whole period off until the late count edge
        cases.append((true, count, late))
    true = 60.0 * 100 + 59.2 + 0.2 * k  # wraps at sample 4, its count 3 samples late
    count = np.floor(true / 60.0).astype(np.int64)
    count[4:7] -= 1
    cases.append((true, count, 0))
    for true, count, first_right in cases:
        phase = np.mod(true, 60.0)
        near = PhaseConverter(edge_rule="nearest").process(phase, count)["p_ha"]
        np.testing.assert_allclose(near[first_right:], true[first_right:], atol=1e-9)
        if first_right:  # the spike at the start is passed on: nothing can tell it yet
            np.testing.assert_allclose(np.abs(near[:first_right] - true[:first_right]), 60.0)
        hold = PhaseConverter(edge_rule="hold").process(phase, count)["p_ha"]
        if first_right:  # paper A's rule, unchanged: the first sample stays the reference
            assert np.abs(hold - true)[first_right:].max() > 50.0


def test_nearest_rule_a_first_sample_wrapped_before_its_count_is_no_reference() -> None:
    """``accelerate/nominal/mixed/seed407``, sensor 2: the first sample's phase noise has
    wrapped it (0.01° for a true 59.92°) before its count, and the next sample is back
    below the edge (59.97°, the count right). Continuity took the first sample as the
    reference: every later sample in the edge window then read as a spike, corrected one
    period down just above 0 - where a count never leads its wrap - for the 90 samples
    until the phase left the window (93 false alarm samples in the voting switcher). A
    correction in that impossible direction now means the reference carried the spike:
    the raw value is right and becomes the reference."""
    true = 60.0 * 100 + 59.80 + 0.125 * np.arange(120)  # wraps at sample 2
    phase = np.mod(true, 60.0)
    count = np.floor(true / 60.0).astype(np.int64)
    phase[0] = 0.01  # wrapped by noise before its count (the count is right: 100)
    near = PhaseConverter(edge_rule="nearest").process(phase, count)["p_ha"]
    # samples 0 and 1 are a period apart, each possibly right: nothing can tell them yet
    np.testing.assert_allclose(np.abs(near[:2] - true[:2]), [59.79, 60.0], atol=1e-9)
    np.testing.assert_allclose(near[2:], true[2:], atol=1e-9)


@given(
    st.lists(st.floats(0.0, 59.999), min_size=2, max_size=40),
    st.lists(st.integers(-1, 1), min_size=2, max_size=40),
)
def test_nearest_rule_corrects_only_in_the_direction_an_edge_can_err(
    phases: list[float], steps: list[int]
) -> None:
    """A count lags its wrap just above 0 (the raw value one period low) and leads it just
    below 60 (one period high), in either direction of travel: the nearest rule moves a
    raw value up by a period only in the lower edge window, down only in the upper one,
    and by nothing else, whatever the input."""
    n = min(len(phases), len(steps))
    phase = np.array(phases[:n])
    count = 1000 + np.cumsum(steps[:n])
    conv = PhaseConverter(edge_rule="nearest")
    window = conv.spike_edge_window_deg
    d = conv.process(phase, count)["p_ha"] - (60.0 * count + phase)
    lower = phase < window
    upper = phase > 60.0 - window
    assert np.all(
        (np.abs(d) < 1e-9)
        | ((np.abs(d - 60.0) < 1e-9) & lower)
        | ((np.abs(d + 60.0) < 1e-9) & upper)
    )


@given(
    st.floats(-14.0, 14.0),
    st.floats(0.02, 1.0),
    st.sampled_from([1.0, -1.0]),
    st.floats(-2.0, 2.0),
)
def test_nearest_rule_is_right_wherever_its_start_is_closed(
    start_deg: float, speed_deg: float, sign: float, edge_offset_deg: float
) -> None:
    """Any start in or near the edge window (``start_deg`` from the wrap), either
    direction, a count edge up to 2° before or after the phase wrap: the converted phase
    is right at every sample whose ``start_open`` is 0. (A recording that begins just
    after a wrap whose count led it reads a period high at first; the converter took the
    first sample for the reference and stayed a period off, silently, until the phase
    left the edge window.)"""
    n = int(40.0 / speed_deg) + 1  # 40° of travel: out of the edge window at the end
    true = 60.0 * 500 + start_deg + sign * speed_deg * np.arange(n)
    phase = np.mod(true, 60.0)
    count = np.floor((true - edge_offset_deg) / 60.0).astype(np.int64)
    out = PhaseConverter(edge_rule="nearest").process(phase, count)
    closed = out["start_open"] == 0
    assert closed[-1]
    np.testing.assert_allclose(out["p_ha"][closed], true[closed], atol=1e-6)


def test_nearest_rule_an_emi_hit_just_under_the_spike_tolerance_is_no_reference() -> None:
    """An 11.5° EMI hit just below the phase edge, then the wrap with the count 3 samples
    late: the hit must not become the reference (it is more than half the spike tolerance
    off), or the lagging count reads 47° off it - no spike - and p_ha a whole period off."""
    from maglev_spd.longstator.preprocess import PhaseConverter

    true = 60.0 * 100 + 57.0 + 0.6 * np.arange(60)  # wraps at sample 5
    phase = np.mod(true, 60.0)
    count = np.floor(true / 60.0).astype(np.int64)
    count[5:8] -= 1
    phase[4] -= 11.5  # EMI
    near = PhaseConverter(edge_rule="nearest").process(phase, count)["p_ha"]
    keep = np.arange(60) != 4
    np.testing.assert_allclose(near[keep], true[keep], atol=1e-9)
