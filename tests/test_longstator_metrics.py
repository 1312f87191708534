"""The switching metrics that judge voting against a healthy sensor: the max error without
alarm and the healthy-sensor floor (evaluation/longstator.py)."""

import numpy as np

from maglev_spd.evaluation.longstator import evaluate_switching

from signals import split


def _case():
    n = 400
    true = 60.0 * 1000 + 1.0 * np.arange(n)
    p_true, c_true = split(true)
    s1 = true + 0.3  # sensor 1: 0.3° off everywhere ...
    s1[100] += 9.0  # ... an EMI hit (excluded from the floor)
    s1[200:260] -= 25.0  # ... and a gap zone (excluded)
    s2 = true - 180.0 - 0.8  # sensor 2: 0.8° off
    p1, n1 = split(s1)
    p2, n2 = split(s2)
    valid1 = np.ones(n, bool)
    valid1[200:260] = False
    emi1 = np.zeros(n, bool)
    emi1[100] = True
    rec = {
        "s1_phase": p1, "s1_count": n1, "s2_phase": p2, "s2_count": n2,
        "truth_count": c_true, "truth_phase_deg": p_true,
        "truth_s1_valid": valid1, "truth_s2_valid": np.ones(n, bool),
        "truth_s1_emi": emi1, "truth_s2_emi": np.zeros(n, bool),
    }  # fmt: skip
    out_r = true.copy()
    out_r[50] += 2.5  # unflagged error
    out_r[300] += 40.0  # a larger one, under alarm
    alarm = np.zeros(n, bool)
    alarm[300] = True
    output = {"phase_unwrapped_deg": out_r, "active": np.ones(n, np.int8), "alarm": alarm}
    events = {"index": np.zeros(0, np.int64), "kind": np.zeros(0, np.int8)}
    return output, events, rec


def test_unflagged_error_and_healthy_floor() -> None:
    output, events, rec = _case()
    m = evaluate_switching(output, events, rec)
    np.testing.assert_allclose(m.max_phase_error_deg, 40.0, atol=1e-9)
    np.testing.assert_allclose(m.max_unflagged_error_deg, 2.5, atol=1e-9)
    # sensor 2 (0.8° off) in sensor 1's frame (0.3° off): the pair's offset of 1.1°
    # removed, 0.3° off too
    np.testing.assert_allclose(m.healthy_floor_deg, 0.3, atol=1e-9)


def test_floor_counts_emi_when_the_recording_has_no_emi_truth() -> None:
    output, events, rec = _case()
    del rec["truth_s1_emi"], rec["truth_s2_emi"]
    np.testing.assert_allclose(evaluate_switching(output, events, rec).healthy_floor_deg, 9.3)


def test_false_alarms_and_switches_count_only_sensors_reading_right() -> None:
    """An alarm is false where both sensors read right (valid, no EMI, raw reading within
    tolerance after the whole periods it is off by in that valid run); a false switch
    (outside every gap zone) is also counted apart when the sensor it left read right
    over the 20 samples before it."""
    output, events, rec = _case()
    rec["s2_count"] = rec["s2_count"].copy()
    rec["s2_count"][10] -= 1  # a phase-edge spike on sensor 2: a wrong reading
    rec["s1_count"] = rec["s1_count"].copy()
    rec["s1_count"][262:] -= 1  # sensor 1 lost a count in its zone: still reading right
    alarm = np.zeros(len(output["alarm"]), bool)
    alarm[[10, 100, 230, 300, 350, 351]] = True  # spike, EMI, zone, and three right
    output["alarm"] = alarm
    events = {
        "index": np.array([105, 230, 290, 330]),
        "kind": np.array(["switch"] * 4),
        "sensor": np.array([2, 2, 1, 1]),
        "value": np.array([1, 1, 2, 2]),  # switched away from
    }
    m = evaluate_switching(output, events, rec)
    assert m.alarm_samples == 6 and m.false_alarm_samples == 3
    # 105: sensor 1 hit by EMI 5 samples before; 230: in its zone; 290, 330: reading right
    assert m.false_switches == 3 and m.false_switches_reading_right == 2


def test_false_alarms_at_the_start_are_those_of_an_alarm_from_the_first_sample() -> None:
    """False alarm samples of the alarm that runs from sample 0 are counted apart; a later
    alarm, or one that begins after sample 0, is not among them."""
    output, events, rec = _case()
    alarm = np.zeros(len(output["alarm"]), bool)
    alarm[:4] = True  # from the first sample, both sensors reading right: 4 at the start
    alarm[350:352] = True  # later: false, not at the start
    output["alarm"] = alarm
    m = evaluate_switching(output, events, rec)
    assert m.false_alarm_samples == 6 and m.false_alarm_samples_at_start == 4
    alarm[0] = False  # the alarm now begins at sample 1: none at the start
    assert evaluate_switching(output, events, rec).false_alarm_samples_at_start == 0


def test_runs_above_floor_ignore_float_rounding() -> None:
    """A run whose output is the sensor itself at the floor's sample differs from the floor
    by float rounding only: it is not above it; a run 0.05° above is."""
    from maglev_spd.evaluation.longstator import SwitchingMetrics
    from maglev_spd.evaluation.suite_longstator import aggregate, parse_case

    runs = []
    for seed, err in ((0, 1.2 + 1e-12), (1, 1.25), (2, 1.1)):
        m = SwitchingMetrics(
            samples=10, zones=0, distorted_zones=0, detected=0, missed_switches=0,
            false_switches=0, false_detections=0, count_slips=0, max_abs_count_error=0,
            max_unflagged_error_deg=err, healthy_floor_deg=1.2,
        )  # fmt: skip
        runs.append((parse_case(f"constant/low/mixed/seed{seed}"), {"voting": m.as_dict()}))
    agg = aggregate(runs)["voting"]
    assert agg["runs_above_floor"] == 1
    np.testing.assert_allclose(agg["max_excess_over_floor_deg"], 0.05)
