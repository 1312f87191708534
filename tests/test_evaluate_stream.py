"""Long-stator scoring in batches: the streaming scorers give the metrics of one block for
any split, the file scorer reads result, events and recording in batches and equals the
in-memory scorer (evaluation/longstator.py, longstator_contract.py, longstator_files.py)."""

from __future__ import annotations

import itertools

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from maglev_spd.errors import RecordingError
from maglev_spd.evaluation.longstator import SwitchingScorer, evaluate_switching, runs_of
from maglev_spd.evaluation.longstator_contract import (
    ContractSwitchingScorer,
    evaluate_switching_contract,
)
from maglev_spd.evaluation.longstator_files import score_switching_files
from maglev_spd.evaluation.stream_stats import BinnedQuantile, RunModes, RunTracker
from maglev_spd.recording import Recording, write_recording
from maglev_spd.streaming import RecordingStream, aligned_batches

from signals import split
from stage_contract import split_points


def metrics_case():
    """The case of test_longstator_metrics: 0.3° / 0.8° off sensors, an EMI hit, a zone."""
    n = 400
    true = 60.0 * 1000 + 1.0 * np.arange(n)
    p_true, c_true = split(true)
    s1 = true + 0.3
    s1[100] += 9.0
    s1[200:260] -= 25.0
    s2 = true - 180.0 - 0.8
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
    out_r[50] += 2.5
    out_r[300] += 40.0
    output = {"phase_unwrapped_deg": out_r, "active": np.ones(n, np.int8),
              "alarm": np.zeros(n, bool)}  # fmt: skip
    return output, rec


def _assert_same(whole: dict, chunked: dict) -> None:
    assert whole.keys() == chunked.keys()
    for key, value in whole.items():
        if key == "rms_phase_error_deg":  # a sum of squares: equal up to rounding
            np.testing.assert_allclose(chunked[key], value, rtol=1e-12, err_msg=key)
        else:
            assert chunked[key] == value, (key, value, chunked[key])


def _chunks(n: int, splits: list[int]) -> list[tuple[int, int]]:
    return list(itertools.pairwise([0, *splits, n]))


def _score_chunked(output, events, rec, splits, statistics=None):
    scorer = SwitchingScorer()
    idx = events["index"]
    for lo, hi in _chunks(len(rec["truth_count"]), splits):
        sel = (idx >= lo) & (idx < hi)
        stats = None if statistics is None else (statistics[0][lo:hi], statistics[1][lo:hi])
        scorer.process(
            {k: v[lo:hi] for k, v in output.items()},
            {k: v[lo:hi] for k, v in rec.items()},
            {k: v[sel] for k, v in events.items()},
            stats,
        )
    return scorer.finish()


def _case_with_events():
    output, rec = metrics_case()
    rec["s2_count"] = rec["s2_count"].copy()
    rec["s2_count"][10] -= 1
    rec["s1_count"] = rec["s1_count"].copy()
    rec["s1_count"][262:] -= 1
    alarm = np.zeros(len(output["alarm"]), bool)
    alarm[[0, 1, 10, 100, 230, 300, 350, 351]] = True
    output["alarm"] = alarm
    output["active"] = output["active"].copy()
    output["active"][199:] = 2
    events = {
        "index": np.array([50, 105, 195, 205, 230, 290, 330, 399]),
        "kind": np.array(
            ["distortion", "switch", "distortion", "masked", "switch", "switch", "switch", "switch"]
        ),
        "sensor": np.array([2, 2, 1, 1, 2, 1, 1, 1]),
        "value": np.array([0, 1, 0, 0, 1, 2, 2, 0]),
    }
    return output, events, rec


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_switching_scorer_chunked_equals_whole(data) -> None:
    output, events, rec = _case_with_events()
    whole = evaluate_switching(output, events, rec).as_dict()
    assert whole["false_switches"] == 3 and whole["false_switches_reading_right"] == 2
    assert whole["false_alarm_samples"] == 5 and whole["false_alarm_samples_at_start"] == 2
    assert whole["detected"] == 1 and whole["false_detections"] == 1
    splits = data.draw(split_points(len(rec["truth_count"]), max_splits=12))
    _assert_same(whole, _score_chunked(output, events, rec, splits).as_dict())


def test_switching_scorer_every_single_split() -> None:
    output, events, rec = _case_with_events()
    whole = evaluate_switching(output, events, rec).as_dict()
    for k in range(0, len(rec["truth_count"]) + 1, 7):
        _assert_same(whole, _score_chunked(output, events, rec, [k]).as_dict())
    # one sample at a time
    _assert_same(whole, _score_chunked(output, events, rec, list(range(400))).as_dict())


@pytest.fixture(scope="module")
def simulated():
    from maglev_spd.config import VehicleConfig
    from maglev_spd.evaluation.suite_longstator import parse_case, simulate_case
    from maglev_spd.longstator.run import run_switching
    from maglev_spd.longstator.switching import switcher_from_config

    v = VehicleConfig()
    rec = simulate_case(parse_case("constant/high/mixed/seed3"), v)
    runs = {
        det: run_switching(rec.columns, switcher_from_config(v.longstator, v.switching, det))
        for det in ("prediction", "voting")
    }
    return rec, runs


@pytest.mark.parametrize("det", ["prediction", "voting"])
def test_switching_scorer_simulated_chunked_equals_whole(simulated, det) -> None:
    rec, runs = simulated
    run = runs[det]
    whole = evaluate_switching(run.output, run.events, rec.columns, statistics=run.statistics)
    assert whole.zones > 0 and whole.distorted_zones > 0
    n = len(rec)
    rng = np.random.default_rng(7)
    splits = sorted(rng.choice(np.arange(1, n), size=25, replace=False).tolist())
    chunked = _score_chunked(run.output, run.events, rec.columns, splits, run.statistics)
    _assert_same(whole.as_dict(), chunked.as_dict())


def test_events_given_late_are_refused() -> None:
    output, events, rec = _case_with_events()
    scorer = SwitchingScorer()
    scorer.process({k: v[:200] for k, v in output.items()}, {k: v[:200] for k, v in rec.items()})
    with pytest.raises(ValueError, match="given after its block"):
        scorer.process(
            {k: v[200:] for k, v in output.items()},
            {k: v[200:] for k, v in rec.items()},
            events,
        )


def _contract_case():
    k = np.arange(6000)
    x = 0.002 * k + 0.0005 * np.sin(k / 300.0)
    ideal = 60.0 * x / 0.086
    rng = np.random.default_rng(3)
    valid1 = np.ones(6000, bool)
    valid1[2500:2600] = False
    rec = {
        "t": 12.0 + 5e-4 * k,
        "truth_position_m": x,
        "truth_s1_valid": valid1,
        "truth_s2_valid": np.ones(6000, bool),
        "s1_phase": np.mod(ideal + 2.0 + rng.normal(0, 0.3, 6000), 60.0),
        "s2_phase": np.mod(ideal - 1.0 + rng.normal(0, 0.3, 6000), 60.0),
    }
    out = {"phase_unwrapped_deg": ideal + 5.0, "alarm": np.zeros(6000, bool)}
    out["phase_unwrapped_deg"][4000:] -= 60.0  # a lost count
    out["phase_unwrapped_deg"][4500:4505] += 30.0  # silent spike
    out["alarm"][:2500] = True  # the constant waits for the first unalarmed second
    return out, rec


@settings(max_examples=40, deadline=None)
@given(st.data())
def test_contract_scorer_chunked_equals_whole(data) -> None:
    out, rec = _contract_case()
    whole = evaluate_switching_contract(out, rec).as_dict()
    assert whole["count_slips"] == 1 and whole["silent_samples"] >= 2000
    splits = data.draw(split_points(6000, max_splits=12))
    scorer = ContractSwitchingScorer()
    for lo, hi in _chunks(6000, splits):
        scorer.process({k: v[lo:hi] for k, v in out.items()}, {k: v[lo:hi] for k, v in rec.items()})
    assert scorer.finish().as_dict() == whole


def test_file_scorer_equals_in_memory(tmp_path, simulated) -> None:
    rec, runs = simulated
    run = runs["voting"]
    write_recording(rec, tmp_path / "rec.parquet")
    write_recording(Recording(run.output), tmp_path / "out.parquet")
    pq.write_table(pa.table(dict(run.events)), tmp_path / "out.events.parquet", row_group_size=3)
    whole = evaluate_switching(run.output, run.events, rec.columns).as_dict()
    got = score_switching_files(
        tmp_path / "out.parquet",
        tmp_path / "rec.parquet",
        events=tmp_path / "out.events.parquet",
        batch_rows=777,
    ).as_dict()
    _assert_same(whole, got)


def test_contract_file_scorer_and_row_mismatch(tmp_path) -> None:
    out, rec = _contract_case()
    write_recording(Recording(rec), tmp_path / "rec.parquet")
    write_recording(Recording(out), tmp_path / "out.parquet")
    got = score_switching_files(tmp_path / "out.parquet", tmp_path / "rec.parquet", batch_rows=500)
    assert got.as_dict() == evaluate_switching_contract(out, rec).as_dict()
    short = {k: v[:5900] for k, v in out.items()}
    write_recording(Recording(short), tmp_path / "short.parquet")
    with pytest.raises(RecordingError, match="has 5900 rows but .* has 6000"):
        score_switching_files(tmp_path / "short.parquet", tmp_path / "rec.parquet", batch_rows=700)


def test_aligned_batches_pair_rows_whatever_the_batches(tmp_path) -> None:
    write_recording(Recording({"t": np.arange(10.0)}), tmp_path / "a.parquet")
    write_recording(Recording({"x": np.arange(10.0)}), tmp_path / "b.csv")
    pairs = list(
        aligned_batches(
            RecordingStream(tmp_path / "a.parquet", 3), ["t"],
            RecordingStream(tmp_path / "b.csv", 4), ["x"],
        )
    )  # fmt: skip
    assert all(len(a["t"]) == len(b["x"]) for a, b in pairs)
    np.testing.assert_array_equal(np.concatenate([b["x"] for _, b in pairs]), np.arange(10.0))


@settings(max_examples=30, deadline=None)
@given(st.lists(st.booleans(), min_size=1, max_size=60), st.data())
def test_run_tracker_matches_runs_of(mask, data) -> None:
    m = np.array(mask, bool)
    splits = data.draw(split_points(len(m)))
    tr = RunTracker()
    ended = []
    ids = []
    for lo, hi in _chunks(len(m), splits):
        i, e = tr.step(m[lo:hi], lo)
        ids.append(i)
        ended += e
    ended += tr.close(len(m))
    assert [(a, b) for _, a, b in ended] == runs_of(m)
    assert [r for r, _, _ in ended] == list(range(len(ended)))
    all_ids = np.concatenate(ids)
    for run, a, b in ended:
        assert (all_ids[a:b] == run).all()
    assert (all_ids[~m] == -1).all()


def test_run_modes_ties_take_the_smallest() -> None:
    rm = RunModes()
    rm.add(np.array([3, 3, 3, 3]), np.array([2, -1, 2, -1]))
    assert rm.pop_mode(3) == -1 and rm.pop_mode(3) == 0


def test_binned_quantile_within_a_bin_of_numpy() -> None:
    rng = np.random.default_rng(0)
    x = rng.normal(0.0, 2.0, 5001)
    bq = BinnedQuantile(-30.0, 30.0, 1e-3)
    for part in np.array_split(x, 7):
        bq.add(part)
    for q in (0.0, 0.1, 0.5, 0.999, 1.0):
        assert abs(bq.quantile(q) - np.quantile(x, q)) <= 1e-3
    # a value repeated: exact
    bq = BinnedQuantile(0.0, 30.0, 1e-3)
    bq.add(np.full(10, 0.1234567))
    assert bq.quantile(0.5) == 0.1234567
