"""The command line end to end: exit codes, one-line errors, files written."""

import json
from pathlib import Path

import numpy as np
import pytest

from maglev_spd.cli import main
from maglev_spd.recording import read_table


def run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    try:
        main(argv)
        code = 0
    except SystemExit as exc:
        code = int(exc.code or 0)
    cap = capsys.readouterr()
    return code, cap.out, cap.err


def test_help_explains_units(capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = run(["--help"], capsys)
    assert code == 0 and "degrees" in out and "switch" in out


def test_missing_file_is_one_line_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    code, _out, err = run(["info", "nope.parquet"], capsys)
    assert code == 2
    assert "nope.parquet: file does not exist" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_bad_option_value_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = run(
        ["simulate", "longstator", "-o", str(tmp_path / "r.parquet"), "--scenario", "warp"], capsys
    )
    assert code == 2 and "--scenario 'warp' unknown" in err


def test_bad_csv_names_row(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "r.csv"
    path.write_text("t,s1_phase,s1_count,s2_phase,s2_count\n0,1,2,1,0\n0.0005,61,2,1,0\n")
    code, _, err = run(["switch", str(path), "-o", str(tmp_path / "o.csv")], capsys)
    assert code == 2 and "column 's1_phase', row 1: phase 61.0 outside [0, 60)" in err


def test_switch_refuses_a_recording_of_another_sample_period(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``t`` in milliseconds (1000x the configured 500 µs period): exit 2, both named."""
    path = tmp_path / "ms.csv"
    rows = "".join(f"{0.5 * k},{(2.0 * k) % 60},{100 + (2 * k) // 60},1,97\n" for k in range(50))
    path.write_text("t,s1_phase,s1_count,s2_phase,s2_count\n" + rows)
    code, _, err = run(["switch", str(path), "-o", str(tmp_path / "o.csv")], capsys)
    assert code == 2 and "median step 0.5 s" in err and "sample_period_s = 0.0005 s" in err


def test_simulate_switch_evaluate_report(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rec = tmp_path / "rec.parquet"
    out = tmp_path / "out.parquet"
    assert run(["simulate", "longstator", "-o", str(rec), "--seed", "3"], capsys)[0] == 0
    code, text, _ = run(["info", str(rec)], capsys)
    assert code == 0 and "truth_position_m" in text
    assert run(["switch", str(rec), "-o", str(out)], capsys)[0] == 0
    cols, _ = read_table(out)
    assert list(cols) == [
        "t", "phase_deg", "count", "phase_unwrapped_deg", "active", "alarm",
        "position_m", "speed_mps", "pair_offset_deg", "resync",
    ]  # fmt: skip
    assert not cols["resync"].any()  # no hole in t: never restarted
    ok = ~cols["alarm"].astype(bool)
    assert np.isnan(cols["position_m"][~ok]).all() and np.isfinite(cols["position_m"][ok]).all()
    np.testing.assert_allclose(cols["position_m"][ok], 0.086 * cols["phase_unwrapped_deg"][ok] / 60)
    assert np.all((cols["phase_deg"] >= 0) & (cols["phase_deg"] < 60))
    np.testing.assert_allclose(
        cols["phase_unwrapped_deg"], 60.0 * cols["count"] + cols["phase_deg"]
    )
    events, _ = read_table(out.with_name("out.events.parquet"), allow_text=True)
    assert set(events) == {"t", "index", "kind", "sensor", "value"}
    js = tmp_path / "m.json"
    code, text, _ = run(["evaluate", str(out), "--truth", str(rec), "--json", str(js)], capsys)
    assert code == 0 and "count_slips" in js.read_text() and "evaluation against" in text
    code, text, _ = run(["report", str(rec), "-o", str(tmp_path / "fig")], capsys)
    assert code == 0
    assert len(list((tmp_path / "fig").glob("fig*.png"))) == 7


def test_suite_report_and_replay(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "suite"
    code, text, _ = run(
        ["evaluate", "--suite", "quick", "--distortion", "abrupt", "-o", str(out)], capsys
    )
    assert code == 0 and "long-stator suite quick" in text
    for name in ("report.html", "summary.md", "summary.json", "delays.png"):
        assert (out / name).exists(), name
    md = (out / "summary.md").read_text()
    assert "by crossing speed" in md and "voting" in md
    rec = tmp_path / "case.parquet"
    code, _, _ = run(["evaluate", "--replay", "reverse/low/abrupt/seed0", "-o", str(rec)], capsys)
    assert code == 0 and read_table(rec)[0]["truth_speed_mps"].min() < 0
    code, _, err = run(["evaluate", "--replay", "reverse/seed0"], capsys)
    assert code == 2 and "expected scenario/noise/distortion/seedN" in err


def test_suite_on_fresh_seeds(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--seeds FIRST-LAST`` runs a suite's grid on other seeds (a generalisation check);
    a malformed range, or ``--seeds`` without a suite, is a one-line error."""
    from maglev_spd.evaluation import suite_longstator, suite_shortstator

    cases = suite_longstator.suite_cases("full", "abrupt", range(300, 302))
    assert {c.seed for c in cases} == {300, 301}
    assert len(cases) == len(suite_longstator.suite_cases("quick", "abrupt")) * 2
    assert {c.seed for c in suite_shortstator.suite_cases("holdout", range(7, 8))} == {7}
    out = tmp_path / "fresh"
    code, text, _ = run(
        ["evaluate", "--suite", "quick", "--seeds", "300-300", "--out", str(out)], capsys
    )
    assert code == 0 and "seeds 300-300" in text
    names = [c["case"] for c in json.loads((out / "summary.json").read_text())["cases"]]
    assert names and all(n.endswith("/seed300") for n in names)
    for bad in ("300-200", "a-b", "-3"):
        code, _, err = run(["evaluate", "--suite", "quick", "--seeds", bad], capsys)
        assert code == 2 and "--seeds" in err and len(err.strip().splitlines()) == 1
    code, _, err = run(["evaluate", "--seeds", "1-2"], capsys)
    assert code == 2 and "--seeds needs --suite" in err


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    from maglev_spd import __version__

    code, out, _ = run(["--version"], capsys)
    assert code == 0 and out.strip() == f"maglev-spd {__version__}"


def test_report_on_a_recording_without_truth(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A user's own recording (no truth columns): every figure is written, in time since
    the start, around the first count correction, and the error panel says why it is
    empty."""
    from maglev_spd.recording import Recording, read_recording, write_recording

    rec = tmp_path / "rec.parquet"
    assert run(["simulate", "longstator", "-o", str(rec), "--seed", "3"], capsys)[0] == 0
    full = read_recording(rec)
    own = {k: v for k, v in full.columns.items() if not k.startswith("truth_")}
    mine = tmp_path / "mine.parquet"
    write_recording(Recording(own, vehicle_toml=full.vehicle_toml), mine)
    code, _, err = run(["report", str(mine), "--out", str(tmp_path / "fig")], capsys)
    assert code == 0, err
    assert len(list((tmp_path / "fig").glob("fig*.png"))) == 7


def test_info_summarises_a_joint_table_and_an_events_table(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``info`` on the simulator's joint table (text ``side``) and on a switch events
    table: their own summaries, not "column 'side': expected numbers"."""
    rec = tmp_path / "line.parquet"
    args = ["simulate", "shortstator", "-o", str(rec), "--distance-m", "30"]
    assert run(args, capsys)[0] == 0
    joints = next(tmp_path.glob("*joints.parquet"))
    code, out, err = run(["info", str(joints)], capsys)
    assert code == 0, err
    assert "joint table" in out and "left" in out and "position_m" in out
    ls = tmp_path / "ls.parquet"
    assert run(["simulate", "longstator", "-o", str(ls), "--seed", "3"], capsys)[0] == 0
    assert run(["switch", str(ls), "-o", str(tmp_path / "o.parquet")], capsys)[0] == 0
    code, out, err = run(["info", str(tmp_path / "o.events.parquet")], capsys)
    assert code == 0 and "events" in out and "pair-offset-acquired" in out, err


@pytest.mark.parametrize(
    "command",
    [
        ["info"], ["defaults"], ["demo"], ["replay"], ["live"], ["switch"], ["evaluate"],
        ["report"], ["gaps"], ["fuse"], ["evaluate-gaps"], ["report-gaps"], ["calibrate"],
        ["simulate", "longstator"], ["simulate", "shortstator"],
    ],
)  # fmt: skip
def test_every_command_help_has_an_example(
    command: list[str], capsys: pytest.CaptureFixture[str]
) -> None:
    code, out, _ = run([*command, "--help"], capsys)
    assert code == 0 and f"Example: maglev-spd {' '.join(command)}" in out


def test_the_switching_summary_fits_80_columns() -> None:
    """Four algorithms' metrics at 80 columns: nothing cut (no ellipsis), units shown."""
    from rich.console import Console

    from maglev_spd.cli.longstator import metrics_table

    m = {
        "count_slips": 105, "false_switches": 112, "missed_switches": 20,
        "delays_samples": [2, 266, -48], "max_phase_error_deg": 6720.5,
        "max_phase_error_excl_deg": 6710.2, "max_unflagged_error_deg": 109.5,
        "healthy_floor_deg": 2.1, "alarm_samples": 684124, "false_alarm_samples": 364027,
    }  # fmt: skip
    rows = {name: m for name in ("prediction", "full", "simplified", "voting")}
    console = Console(width=80, record=True)
    console.print(metrics_table(rows, "suite"))
    text = console.export_text()
    assert "…" not in text and "[samples]" in text and "[deg]" in text


def test_an_error_line_prints_brackets_as_written(capsys: pytest.CaptureFixture[str]) -> None:
    from maglev_spd.cli import root as cli

    cli._error_line("install maglev-spd[cluster]; see [switching] voting_gate_deg")
    err = capsys.readouterr().err
    assert "maglev-spd[cluster]" in err and "[switching] voting_gate_deg" in err


def _figure_texts(monkeypatch: pytest.MonkeyPatch) -> dict[str, list[str]]:
    """Capture every title, axis label and panel text of the short-stator figures."""
    from maglev_spd.evaluation import figures_shortstator as fs

    texts: dict[str, list[str]] = {}
    save = fs._save

    def capture(fig, path):  # type: ignore[no-untyped-def]
        got = []
        for ax in fig.axes:
            got += [ax.get_title(), ax.get_xlabel(), ax.get_ylabel()]
            got += [t.get_text() for t in ax.texts]
        texts[Path(path).name] = got
        return save(fig, path)

    monkeypatch.setattr(fs, "_save", capture)
    return texts


@pytest.mark.parametrize("with_truth", [True, False])
def test_shortstator_figures_are_honest_without_truth(
    with_truth: bool, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Figs. 2, 5, 6: time since the start with its unit, a y-label on every axis, and,
    without truth, "no truth in this recording" in the error panel and nothing called
    true."""
    from maglev_spd.evaluation.figures_shortstator import write_gap_figures

    t = 100.0 + np.arange(5000) / 5000.0  # t does not start at 0
    cols = {"t": t, **{f"point1_gap{j}": np.full(len(t), 8.0) for j in range(1, 5)}}
    if with_truth:
        cols |= {"truth_speed_mps": np.full(len(t), 10.0), "truth_position_m": 10.0 * (t - 100)}
    ev = {
        "t": np.array([100.2, 100.5, 100.7]),
        "point": np.array([1, 1, 1]),
        "speed_mps": np.array([10.1, 9.9, np.nan]),
        "position_m": np.array([2.0, np.nan, np.nan]),
        "status": np.array(["ok", "degraded: joint ambiguous", "fault: probe 1 dead"]),
    }
    texts = _figure_texts(monkeypatch)
    write_gap_figures(cols, ev, tmp_path)
    assert sorted(texts) == ["fig2_probes_over_joint.png", "fig5_speed.png", "fig6_position.png"]
    for name, got in texts.items():
        assert "time since the recording's start [s]" in got, name
        assert "true" not in " ".join(got).replace("truth", ""), (name, got)
    for name in ("fig5_speed.png", "fig6_position.png"):
        joined = " | ".join(texts[name])
        assert ("no truth in this recording" in joined) != with_truth, joined
        assert ("− truth [" in joined) == with_truth, joined


def test_old_option_spellings_warn_and_still_work(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``switch --block-ms 20`` (deprecated): a WARNING naming ``--block-s``, and the same
    result as ``--block-s 0.02``."""
    rec = tmp_path / "r.parquet"
    assert run(["simulate", "longstator", "-o", str(rec), "--duration-s", "2"], capsys)[0] == 0
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    code, _, err = run(["switch", str(rec), "-o", str(a), "--block-ms", "20"], capsys)
    assert code == 0 and "--block-ms is deprecated" in err and "--block-s" in err, err
    code, _, err = run(["switch", str(rec), "-o", str(b), "--block-s", "0.02"], capsys)
    assert code == 0 and "deprecated" not in err
    ra, rb = read_table(a)[0], read_table(b)[0]
    assert np.array_equal(ra["phase_unwrapped_deg"], rb["phase_unwrapped_deg"])


def test_shortstator_start_default(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``gaps`` without ``--initial-position-m``: without a map, positions from the first
    sample (0 m); with ``--initial-position-m 60`` (the simulator's start), on the line;
    with the joint map, the start is found on it; ``--unknown-start`` without a map is
    one line, exit 2."""
    rec = tmp_path / "line.parquet"
    args = ["simulate", "shortstator", "-o", str(rec), "--distance-m", "200", "--points", "1"]
    assert run(args, capsys)[0] == 0
    truth = read_table(rec)[0]
    x0 = float(truth["truth_position_m"][0])
    pos = {}
    for name, extra in (
        ("relative", []),
        ("given", ["--initial-position-m", str(x0)]),
        ("map", ["--joint-map", str(tmp_path / "line.joints.parquet")]),
    ):
        out = tmp_path / f"{name}.parquet"
        code, _, err = run(["gaps", str(rec), "-o", str(out), *extra], capsys)
        assert code == 0, err
        ev = read_table(out, allow_text=True)[0]
        ok = np.isfinite(ev["position_m"])
        want = np.interp(ev["t"][ok], truth["t"], truth["truth_position_m"])
        pos[name] = np.median(ev["position_m"][ok] - want)
    assert abs(pos["given"]) < 0.5 and abs(pos["map"]) < 0.5
    assert abs(pos["relative"] + x0) < 0.5  # positions relative to the first sample
    code, _, err = run(
        ["gaps", str(rec), "-o", str(tmp_path / "x.parquet"), "--unknown-start"], capsys
    )
    assert code == 2 and "joint map" in err and len(err.strip().splitlines()) == 1
