"""The short-stator Monte-Carlo suite: case names, pinned outcomes on a seeded subset, the
report files and the CLI (``evaluate --suite --system shortstator``, ``--replay``)."""

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from maglev_spd.cli import main
from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import ConfigError
from maglev_spd.evaluation import suite_shortstator
from maglev_spd.evaluation.report_shortstator import write_suite_report
from maglev_spd.evaluation.suite_shortstator import (
    ALGORITHMS,
    Case,
    aggregate,
    by_group,
    parse_case,
    run_case,
    scenario_of,
    suite_cases,
)
from maglev_spd.recording import read_table

from signals import map_events

SUBSET = (
    "shortstator/constant/healthy/70-100/seed0",
    "shortstator/constant/fault2/70-100/seed0",  # probes 1 and 3 of one point faulty
    "shortstator/constant/missed-spurious/70-100/seed0",
)

Results = list[tuple[Case, dict[str, dict[str, Any]]]]


@pytest.fixture(scope="module")
def results() -> Results:
    cases = [parse_case(n) for n in SUBSET]
    return [(c, run_case(c)) for c in cases]


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_case_names_round_trip_and_regenerate_the_same_scenario() -> None:
    cases = suite_cases("standard")
    assert len(cases) == len({c.name for c in cases}) == 171
    assert all(parse_case(c.name) == c for c in cases)
    assert len(suite_cases("full")) == 3 * 171 and len(suite_cases("quick")) == 12
    a, b = scenario_of(cases[7]), scenario_of(parse_case(cases[7].name))
    assert (a.speed_kmh, a.points, a.seed, a.faults) == (b.speed_kmh, b.points, b.seed, b.faults)
    assert 2 <= len(a.points) <= 4


@pytest.mark.parametrize(
    ("name", "message"),
    [
        ("shortstator/warp/healthy/40-70/seed0", "motion 'warp' unknown"),
        ("shortstator/constant/healthy/stand/seed0", "band 'stand' not allowed"),
        ("shortstator/constant/healthy/40-70", "expected shortstator/motion/condition/band"),
    ],
)
def test_bad_case_names_say_what_is_allowed(name: str, message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        parse_case(name)
    with pytest.raises(ConfigError, match="suite 'huge' unknown"):
        suite_cases("huge")


def test_healthy_probes_improved_chains_find_every_joint_without_alarm(results: Results) -> None:
    m = aggregate(results[:1])
    assert m["lsq+snap"]["crossings"] == 27
    for alg in ("lsq+snap", "lsq+map"):
        assert m[alg]["recall"] == 1.0 and m[alg]["precision"] == 1.0
        assert m[alg]["alarms"] == 0 and m[alg]["index_errors"] == 0
        assert m[alg]["speed_err_p99_kmh"] < 0.2
    assert m["lsq+map"]["position_err_max_m"] < 0.05


def test_probes_1_and_3_faulty_baseline_alarms_lsq_keeps_speed(results: Results) -> None:
    m = aggregate(results[1:2])
    sc = scenario_of(results[1][0])
    assert sorted(f.probe for f in sc.faults) == [1, 3]
    assert m["pair+panel"]["alarms"] == 10  # paper B: stop and alarm
    assert m["lsq+snap"]["alarms"] == 0 and m["lsq+snap"]["recall"] == 1.0
    assert m["lsq+snap"]["alarms_healthy_probes"] == 0


def test_missed_and_spurious_joints_break_only_the_panel_baseline(results: Results) -> None:
    m = aggregate(results[2:])
    assert m["pair+panel"]["position_err_max_m"] > 10.0  # paper B's nearest-panel correction
    assert m["lsq+map"]["position_err_max_m"] < 0.05
    assert m["lsq+map"]["index_errors"] == 0
    assert m["lsq+map"]["precision"] < 1.0  # spurious rail features are reported as joints


def test_speed_bands_partition_the_crossings(results: Results) -> None:
    total = aggregate(results)["lsq+map"]["crossings"]
    bands = by_group(results, "band")
    assert sum(b["lsq+map"]["crossings"] for b in bands.values()) == total
    assert set(bands) == {"0-10 km/h", "10-40 km/h", "40-70 km/h", "70-100 km/h"}


def test_report_files(results: Results, tmp_path: Path) -> None:
    agg = write_suite_report(tmp_path, "subset", results, elapsed_s=1.0, workers=1, full_cases=513)
    assert set(agg) == set(ALGORITHMS)
    for name in (
        "report.html",
        "summary.md",
        "summary.json",
        "speed_error.png",
        "position_error.png",
        "speed_error_cdf.png",
    ):
        assert (tmp_path / name).stat().st_size > 0, name
    md = (tmp_path / "summary.md").read_text()
    for text in (
        "By true speed at the joint",
        "By condition",
        "By motion",
        "lsq+map",
        "Estimated `full` suite",
        SUBSET[2],
    ):
        assert text in md, text
    assert "<table>" in (tmp_path / "report.html").read_text()


def test_cli_suite_and_replay(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    cases = [parse_case(SUBSET[0])]
    monkeypatch.setattr(suite_shortstator, "suite_cases", lambda name, seeds=None: cases)
    out = tmp_path / "suite"
    code, text, err = run(
        [
            "evaluate",
            "--suite",
            "quick",
            "--system",
            "shortstator",
            "--workers",
            "1",
            "--out",
            str(out),
        ],
        capsys,
    )
    assert code == 0, err
    assert "short-stator suite quick: 1 runs, 27 joint crossings" in text
    assert (out / "report.html").exists() and (out / "summary.json").exists()
    rec = tmp_path / "case.parquet"
    code, text, err = run(["evaluate", "--replay", SUBSET[1], "-o", str(rec)], capsys)
    assert code == 0, err
    cols = read_table(rec)[0]
    assert np.all(cols["truth_speed_mps"] > 0) and (tmp_path / "case.joints.parquet").exists()
    code, _, err = run(["evaluate", "--replay", "shortstator/constant/seed0"], capsys)
    assert code == 2 and "expected shortstator/motion/condition/band/seedN" in err
    code, _, err = run(["evaluate", "--suite", "quick", "--system", "maglev"], capsys)
    assert code == 2 and "--system 'maglev' unknown" in err


def test_a_withheld_joint_id_is_an_index_error_but_not_named_wrongly() -> None:
    """`wrong_ids` counts ids given but not the true one (the silent failure); a withheld
    id (−1, flagged) counts in `index_errors` only."""
    v, ln = VehicleConfig(), LineConfig()
    sim = suite_shortstator.simulate_case(parse_case(SUBSET[0]), v, ln)
    ev = dict(map_events(sim, v, ln))
    expected = suite_shortstator._expected(sim, v)

    def score(joint: np.ndarray) -> tuple[int, int]:
        m = suite_shortstator._score({**ev, "joint": joint}, sim, v, True, *expected)
        return int(m["ev_index_error"].sum()), int(m["ev_wrong_id"].sum())

    assert score(ev["joint"]) == (0, 0)
    joint = np.asarray(ev["joint"]).copy()
    joint[0] = -1  # withheld
    joint[1] = joint[1] + 1  # named wrongly
    assert score(joint) == (2, 1)
