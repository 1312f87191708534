"""Scoring from the contract's truth alone (evaluation/contract_shortstator.py)."""

import numpy as np
import pytest

from maglev_spd.config import LevitationPoint, VehicleConfig
from maglev_spd.evaluation.contract_shortstator import (
    evaluate_joint_events_contract,
    evaluate_track_contract,
    named_probes,
)
from maglev_spd.recording import Recording, write_recording

V_MPS = 10.0
OFFSET_M = 2.0


def _vehicle() -> VehicleConfig:
    return VehicleConfig(
        levitation_points=[LevitationPoint(offset_m=OFFSET_M, side="left")],
    )


def _truth() -> dict[str, np.ndarray]:
    t = 100.0 + np.arange(0, 20.0, 0.01)  # a recording that does not start at 0
    return {
        "t": t,
        "truth_position_m": V_MPS * (t - t[0]),
        "truth_speed_mps": np.full(len(t), V_MPS),
    }


def _map() -> dict[str, np.ndarray]:
    # left joints every 12 m (one behind the start, never reached), one right joint that
    # the left point never sees
    pos = np.array([-10.0, 12.0, 24.0, 36.0, 48.0, 50.0])
    return {
        "joint": np.arange(6),
        "position_m": pos,
        "width_mm": np.full(6, 20.0),
        "step_mm": np.zeros(6),
        "side": np.array([0, 0, 0, 0, 0, 1], dtype=np.int8),
    }


def _events() -> dict[str, np.ndarray]:
    # the nose at joint + offset: probe 1 over joints 1..4; event 3 names joint 2 for
    # joint 3 (a wrong name)
    x_nose = np.array([12.0, 24.0, 36.0, 48.0]) + OFFSET_M
    t = 100.0 + x_nose / V_MPS
    return {
        "t": t,
        "point": np.ones(4, dtype=np.int64),
        "joint": np.array([1, 2, 2, 4]),
        "speed_mps": np.array([10.0, 10.1, 9.8, np.nan]),
        "position_m": x_nose + np.array([0.0, 0.01, -0.02, 1.0]),
        "status": np.array(
            [
                "ok",
                "degraded: probe 3 inconsistent; probes 1-2-4",
                "degraded: probe 2 noisy; probes 1-3-4",
                "fault: logical probes 1, 2, 3 faulty; speed stopped (alarm)",
            ]
        ),
        "direction": np.ones(4, dtype=np.int64),
    }


def test_contract_metrics_count_what_the_truth_implies():
    m = evaluate_joint_events_contract(
        _events(), _truth(), _vehicle(), _map(), truth_faults=[(1, 2, 2.0)]
    )
    assert m["events"] == 4
    assert m["expected_joints"] == 4  # left joints at 12, 24, 36, 48 m
    assert m["recall"] == 1.0 and m["precision"] == 1.0
    assert m["wrong_names"] == 1
    # probe 2 truly noisy from 2 s after the first sample: events 2..4 have 3 healthy probes
    assert m["healthy_crossings"] == 4 + 3 + 3 + 3
    # event 2 names healthy probe 3; event 3 names faulty probe 2 (right); event 4 names
    # 1 and 3 healthy (2 is faulty) and is an alarm with 3 healthy probes
    assert m["false_fault_marks"] == 1 + 0 + 2
    assert m["false_alarms"] == 1
    assert m["false_fault_events"] == 2
    assert m["speed_err_kmh"]["all"]["n"] == 3
    assert m["speed_err_kmh"]["all"]["max"] == pytest.approx(0.2 * 3.6)
    assert m["speed_err_kmh"]["20-40"]["n"] == 3  # 36 km/h
    assert m["speed_err_kmh"]["0-20"]["n"] == 0
    assert m["position_err_m"]["max"] == pytest.approx(1.0)


def test_contract_metrics_without_map_skip_joints():
    m = evaluate_joint_events_contract(_events(), _truth(), _vehicle())
    assert np.isnan(m["recall"]) and m["wrong_names"] == 0 and m["expected_joints"] == 0
    assert m["false_fault_marks"] == 1 + 1 + 3


def test_a_missed_and_a_spurious_event_lower_recall_and_precision():
    ev = _events()
    keep = [0, 1, 2]
    ev = {k: v[keep] for k, v in ev.items()}
    ev["t"] = ev["t"].copy()
    ev["t"][2] += 0.6 / V_MPS * 10  # 6 m off: matched to no joint
    m = evaluate_joint_events_contract(ev, _truth(), _vehicle(), _map())
    assert m["recall"] == pytest.approx(2 / 4)
    assert m["precision"] == pytest.approx(2 / 3)


def test_named_probes_reverse_logical():
    assert named_probes("fault: logical probes 1 faulty", -1, 4) == {4}
    assert named_probes("degraded: position may be off by +1.00 m against point 2's", 1, 4) == set()
    assert named_probes("fault: probe 1 dead; speed withheld (probes 2-3-4 bump)", 1, 4) == {1}


def test_track_errors():
    tr = _truth()
    track = {
        "t": tr["t"][::10],
        "position_m": tr["truth_position_m"][::10] + 0.5,
        "speed_mps": tr["truth_speed_mps"][::10] - 1.0,
    }
    m = evaluate_track_contract(track, tr)
    assert m["position_err_m"]["p99"] == pytest.approx(0.5)
    assert m["speed_err_kmh"]["p50"] == pytest.approx(3.6)


def test_cli_scores_a_recording_without_a_joint_table(tmp_path, capsys):
    from maglev_spd.cli import main
    from maglev_spd.recording import write_table

    tr = _truth()
    rec = tmp_path / "rec.parquet"
    write_recording(Recording(columns={**tr, "point1_gap1": np.full(len(tr["t"]), 8.0)}), rec)
    ev = tmp_path / "ev.parquet"
    events = _events()
    write_table({k: v for k, v in events.items() if k != "direction"}, ev)
    vt = tmp_path / "vehicle.toml"
    vt.write_text('[[levitation_points]]\noffset_m = 2.0\nside = "left"\n')
    out = tmp_path / "m.json"
    main(["evaluate-gaps", str(rec), str(ev), "--vehicle", str(vt), "-o", str(out),
          "--truth-fault", "1:2:2.0"])  # fmt: skip
    import json

    m = json.loads(out.read_text())
    assert m["false_fault_marks"] == 3 and np.isnan(m["recall"])
    assert "contract truth" in capsys.readouterr().out
