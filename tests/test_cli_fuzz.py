"""Fuzzing the command line as a hostile but realistic user would.

Every case runs one subcommand on a generated bad file, config, option value or output
path and checks the three promises: the exit code is 0 or 2, stderr holds no traceback
(and a refusal is one line), and no input file changed (hashes before and after). Plus an
interrupt sent to a running ``switch``, and a disk that fills up while writing.

``make test`` runs the profile in ``tests/conftest.py`` (a few hundred cases);
``make fuzz`` runs the same tests with the ``fuzz`` profile (many more examples).
"""

from __future__ import annotations

import contextlib
import errno
import functools
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from maglev_spd.recording import Recording, read_table, write_recording

from cli_run import run_cli
from fuzz_tally import TALLY


def examples(n: int) -> int:
    """``n`` examples under the default profile (25), proportionally more under ``fuzz``."""
    return max(1, n * settings.default.max_examples // 25)


def _digest(path: Path) -> str:
    if path.is_dir():
        return "dir:" + ",".join(sorted(p.name for p in path.iterdir()))
    return hashlib.sha256(path.read_bytes()).hexdigest() if path.exists() else "absent"


def check_promises(
    case_class: str, argv: list[str], inputs: list[Path], *, one_line: bool = True
) -> tuple[int, str]:
    """Run ``argv``; assert exit code in {0, 2}, no traceback, inputs unchanged."""
    before = {p: _digest(p) for p in inputs}
    code, _out, err = run_cli(argv)
    tally = TALLY.setdefault(case_class, Counter())
    tally["cases"] += 1
    tally[f"exit {code}"] += 1
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err and "Exception ignored" not in err, (argv, err)
    if code == 2 and one_line:
        assert len(err.strip().splitlines()) == 1, (argv, err)
    for p, h in before.items():
        assert _digest(p) == h, f"{p} changed by {argv}"
    return code, err


def no_partials(folder: Path) -> list[str]:
    """Temporary files left behind in ``folder`` (must be none)."""
    return [p.name for p in folder.rglob("*") if ".partial" in p.name]


# ---------------------------------------------------------------- shared small inputs


def _longstator_rec(n: int = 1000, counts_offset: int = 0) -> Recording:
    k = np.arange(n)
    x = 10.0 * 5e-4 * k / 0.086 * 60.0 + 30.0
    x2 = x - 180.0 + 2.0
    return Recording(
        {
            "t": k * 5e-4,
            "s1_phase": x % 60.0,
            "s1_count": (x // 60).astype(np.int64) + 100 + counts_offset,
            "s2_phase": x2 % 60.0,
            "s2_count": (x2 // 60).astype(np.int64) + 100 + counts_offset,
        },
        kind="longstator",
    )


@functools.lru_cache(maxsize=1)
def inputs_dir() -> Path:
    """Valid inputs, made once: a long-stator recording, a short-stator one with its joint
    table and events, CAN logs and an MDF4 copy."""
    d = Path(tempfile.mkdtemp(prefix="maglev-fuzz-"))
    write_recording(_longstator_rec(), d / "ls.parquet")
    write_recording(_longstator_rec(), d / "ls.csv")
    code, _, err = run_cli(
        [
            "simulate", "shortstator", "-o", str(d / "ss.parquet"), "--distance-m", "20",
            "--points", "1,2", "--speed-kmh", "40",
        ]
    )  # fmt: skip
    assert code == 0, err
    code, _, err = run_cli(["gaps", str(d / "ss.parquet"), "-o", str(d / "ev.parquet")])
    assert code == 0, err
    code, _, err = run_cli(["switch", str(d / "ls.parquet"), "-o", str(d / "res.parquet")])
    assert code == 0, err
    for suffix in (".blf", ".asc"):
        code, _, err = run_cli(["replay", str(d / "ls.parquet"), "--log", str(d / f"ls{suffix}")])
        assert code == 0, err
    return d


@pytest.fixture
def work(tmp_path: Path) -> Path:
    """A fresh copy of the shared inputs."""
    shutil.copytree(inputs_dir(), tmp_path, dirs_exist_ok=True)
    return tmp_path


@contextlib.contextmanager
def fresh_copy() -> Iterator[Path]:
    """A fresh copy of the shared inputs for one hypothesis example."""
    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        shutil.copytree(inputs_dir(), d, dirs_exist_ok=True)
        yield d


# ---------------------------------------------------------------- bad recordings

CSV_HEAD = "t,s1_phase,s1_count,s2_phase,s2_count\n"
GOOD_ROWS = [f"{k * 5e-4:.4f},{(2.0 * k) % 60},{100 + (2 * k) // 60},1.0,97\n" for k in range(40)]
CSV_CELLS = ["nan", "", "inf", "-1", "abc", "1e400", "60", "70000", "0.5", "1e-9", '"x"', "-0"]

RECORDING_COMMANDS = [
    ["info"],
    ["switch", "-o", "{out}"],
    ["gaps", "-o", "{out}"],
    ["fuse", "-o", "{out}"],
    ["report", "--out", "{outdir}"],
    ["replay", "--log", "{blf}"],
]


def _argv(template: list[str], rec: Path, d: Path) -> list[str]:
    fill = {"out": str(d / "o.parquet"), "outdir": str(d / "figs"), "blf": str(d / "o.blf")}
    return [template[0], str(rec), *(a.format(**fill) for a in template[1:])]


@settings(max_examples=examples(40))
@given(
    cmd=st.sampled_from(RECORDING_COMMANDS),
    row=st.integers(0, len(GOOD_ROWS) - 1),
    col=st.integers(0, 4),
    cell=st.sampled_from(CSV_CELLS),
    cut=st.none() | st.integers(0, 2000),
)
def test_bad_csv_recordings(cmd: list[str], row: int, col: int, cell: str, cut: int | None) -> None:
    """One bad cell (NaN, text, out of range, backwards time, ...) or a file cut short."""
    with fresh_copy() as d:
        rows = [r.rstrip("\n").split(",") for r in GOOD_ROWS]
        rows[row][col] = cell
        text = CSV_HEAD + "".join(",".join(r) + "\n" for r in rows)
        if cut is not None:
            text = text[:cut]
        rec = d / "bad.csv"
        rec.write_text(text)
        check_promises("bad CSV recording", _argv(cmd, rec, d), [rec])


@settings(max_examples=examples(30))
@given(
    cmd=st.sampled_from(RECORDING_COMMANDS),
    source=st.sampled_from(["ls.parquet", "ss.parquet", "ev.parquet"]),
    cut=st.floats(0.0, 0.99),
    flips=st.lists(st.integers(0, 10**7), max_size=4),
    as_mf4=st.booleans(),
)
def test_truncated_or_corrupt_binary_recordings(
    cmd: list[str], source: str, cut: float, flips: list[int], as_mf4: bool
) -> None:
    """A Parquet (or MF4) recording cut short or with flipped bytes, or the wrong table."""
    with fresh_copy() as d:
        src = d / source
        if as_mf4 and source != "ev.parquet":  # ev is a table, not a recording
            mf4 = d / "src.mf4"
            from maglev_spd.recording import read_recording

            write_recording(read_recording(src), mf4)
            src = mf4
        data = bytearray(src.read_bytes())
        for f in flips:
            data[f % len(data)] ^= 0xFF
        data = data[: max(int(len(data) * cut), 0)] if cut > 0 else data
        rec = d / ("bad" + src.suffix)
        rec.write_bytes(bytes(data))
        check_promises("corrupt/truncated Parquet or MF4", _argv(cmd, rec, d), [rec])


@settings(max_examples=examples(15))
@given(
    cmd=st.sampled_from(RECORDING_COMMANDS),
    data=st.binary(min_size=0, max_size=300),
    suffix=st.sampled_from([".parquet", ".csv", ".mf4", ".txt"]),
)
def test_random_bytes_as_recording(cmd: list[str], data: bytes, suffix: str) -> None:
    """Random bytes under a recording's name."""
    with fresh_copy() as d:
        rec = d / ("junk" + suffix)
        rec.write_bytes(data)
        check_promises("random bytes as recording", _argv(cmd, rec, d), [rec])


@pytest.mark.parametrize("cmd", RECORDING_COMMANDS, ids=lambda c: c[0])
def test_column_names_that_are_not_utf8_are_refused(cmd: list[str]) -> None:
    """A CSV whose header is not UTF-8 text (found by the random-bytes case)."""
    with fresh_copy() as d:
        rec = d / "junk.csv"
        rec.write_bytes(b"e\xc3\xc3\xc33\x80\n\n\xff0t-0\xff\xff03\xff2")
        code, err = check_promises("non-UTF-8 header", _argv(cmd, rec, d), [rec])
        assert code == 2 and "UTF-8" in err, err


def test_counts_at_or_above_the_modulus_are_refused(work: Path) -> None:
    """A count >= count_modulus (65536) is not a reading of a 16-bit counter."""
    rec = work / "wrap.parquet"
    write_recording(_longstator_rec(counts_offset=65536), rec)
    code, err = check_promises(
        "count >= count_modulus", ["switch", str(rec), "-o", str(work / "x.csv")], [rec]
    )
    assert code == 2 and "s1_count" in err and "count_modulus = 65536" in err


# ---------------------------------------------------------------- bad configs

TOML_KEYS = [
    "longstator.sample_period_s",
    "longstator.count_modulus",
    "longstator.sensor_spacing_periods",
    "switching.algorithm",
    "gap_sensor.sample_rate_hz",
    "gap_sensor.probe_offsets_mm",
    "levitation_points",
    "nosuch.key",
]
TOML_VALUES = ['"x"', "-1", "0", "1e300", "nan", "inf", "[]", "[1, 2]", "true", "{}", "1"]


@settings(max_examples=examples(30))
@given(
    cmd=st.sampled_from(
        [["switch", "ls.parquet", "-o", "o.parquet"], ["gaps", "ss.parquet", "-o", "o.parquet"]]
    ),
    which=st.sampled_from(["--vehicle", "--line"]),
    body=st.one_of(
        st.binary(max_size=200).map(lambda b: ("bytes", b)),
        st.text(max_size=80).map(lambda t: ("text", t.encode("utf-8", "surrogatepass"))),
        st.tuples(st.sampled_from(TOML_KEYS), st.sampled_from(TOML_VALUES)).map(
            lambda kv: (
                "toml",
                (
                    f"[{kv[0].split('.')[0]}]\n{kv[0].split('.')[1]} = {kv[1]}\n"
                    if "." in kv[0]
                    else f"{kv[0]} = {kv[1]}\n"
                ).encode(),
            )
        ),
    ),
)
def test_bad_config_files(cmd: list[str], which: str, body: tuple[str, bytes]) -> None:
    """Binary, non-TOML and out-of-range config files."""
    with fresh_copy() as d:
        cfg = d / "bad.toml"
        cfg.write_bytes(body[1])
        argv = [cmd[0], str(d / cmd[1]), cmd[2], str(d / cmd[3]), which, str(cfg)]
        check_promises(f"bad config ({body[0]})", argv, [cfg, d / cmd[1]])


# ---------------------------------------------------------------- bad option values

NUMBERS = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "-1", "0", "-5", "1e9", "1e300", "abc", "", "1.5"]),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.integers(-(10**12), 10**12).map(str),
)
#: (command with {placeholders}, option): every numeric option of every subcommand.
NUMERIC_OPTIONS = [
    ("switch {ls} -o {o}", "--block-s"),
    ("switch {ls} -o {o}", "--block-ms"),
    ("gaps {ss} -o {o}", "--initial-position-m"),
    ("gaps {ss} -o {o}", "--initial-speed-mps"),
    ("gaps {ss} -o {o}", "--block-s"),
    ("fuse {ss} -o {o}", "--rate-hz"),
    ("fuse {ss} -o {o}", "--initial-position-m"),
    ("fuse {ss} -o {o}", "--block-s"),
    ("fuse {ss} -o {o}", "--unseen-manoeuvre-accel"),
    ("fuse {ss} -o {o}", "--accel-fit-noise-v2"),
    ("simulate longstator -o {o}", "--seed"),
    ("simulate longstator -o {o}", "--duration-s"),
    ("simulate longstator -o {o}", "--speed-kmh"),
    ("simulate shortstator -o {o} --distance-m 10", "--seed"),
    ("simulate shortstator -o {o} --distance-m 10", "--noise-mm"),
    ("simulate shortstator -o {o} --distance-m 10", "--missed-fraction"),
    ("simulate shortstator -o {o} --distance-m 10", "--probe-gain-spread"),
    ("simulate shortstator -o {o} --distance-m 10", "--spacing-tol-mm"),
    ("simulate shortstator -o {o} --distance-m 10", "--spurious-per-km"),
    ("simulate shortstator -o {o} --distance-m 10", "--speed-kmh"),
    ("simulate shortstator -o {o}", "--distance-m"),
    ("simulate shortstator -o {o} --distance-m 10", "--line-length-m"),
    ("report-gaps {ss} {ev} -o {figs}", "--point"),
    ("replay {ls} -o {blf}", "--rate"),
    ("replay {ls} -o {blf}", "--speed"),
    ("replay {ls} -o {blf}", "--drop-fraction"),
    ("replay {ls} -o {blf}", "--seed"),
    ("live --log {lsblf} -o {o}", "--block-s"),
    ("live --log {lsblf} -o {o}", "--block-ms"),
    ("live --log {lsblf} -o {o}", "--duration-s"),
    ("live --log {lsblf} -o {o}", "--initial-position-m"),
    ("live --log {lsblf} -o {o}", "--initial-position"),
    ("live --bus virtual:fuzz --idle-exit 0.2 -o {o}", "--idle-exit"),
    ("evaluate --suite quick -o {figs}", "--workers"),
]


def _fill(cmd: str, d: Path) -> list[str]:
    names = {
        "ls": d / "ls.parquet",
        "ss": d / "ss.parquet",
        "ev": d / "ev.parquet",
        "o": d / "o.parquet",
        "figs": d / "figs",
        "blf": d / "o.blf",
        "lsblf": d / "ls.blf",
    }
    return [a.format(**{k: str(v) for k, v in names.items()}) for a in cmd.split()]


#: Values that must be refused by every option's range (and "-5" by the unsigned ones).
MUST_REFUSE = ["nan", "inf", "-inf", "-5"]
SIGNED = ("--initial-position-m", "--initial-position", "--initial-speed-mps")


#: simulator options whose valid values set the amount of work: (largest value run, the
#: option's own maximum). A valid value between the two (a day-long recording) would run
#: for minutes, so the case is skipped; values above the maximum must still be refused.
WORK_SIZES = {"--duration-s": (5.0, 86_400.0), "--distance-m": (200.0, 1e6)}


def _too_much_work(option: str, value: str) -> bool:
    if option not in WORK_SIZES:
        return False
    try:
        x = float(value)
    except ValueError:
        return False
    run_up_to, maximum = WORK_SIZES[option]
    return run_up_to < x <= maximum


@settings(max_examples=examples(50))
@given(case=st.sampled_from(NUMERIC_OPTIONS), value=NUMBERS)
def test_numeric_options(case: tuple[str, str], value: str) -> None:
    """Every numeric option with hostile values: refused at parse time or run cleanly."""
    cmd, option = case
    if option == "--workers" and value not in MUST_REFUSE:
        return  # a valid worker count would run the whole suite
    if option == "--idle-exit" and value not in MUST_REFUSE:
        return  # a valid idle time waits on an empty bus
    if cmd.startswith("simulate") and _too_much_work(option, value):
        return
    with fresh_copy() as d:
        argv = [*_fill(cmd, d), f"{option}={value}"]
        inputs = [d / n for n in ("ls.parquet", "ss.parquet", "ev.parquet", "ls.blf")]
        code, err = check_promises("bad numeric option", argv, inputs)
        if value in MUST_REFUSE and not (value == "-5" and option in SIGNED):
            assert code == 2 and option in err, (argv, err)


@pytest.mark.parametrize(
    ("argv", "needle"),
    [
        ("switch {ls} -o {o} --block-s -5", "--block-s -5.0"),
        ("switch {ls} -o {o} --block-s nan", "--block-s nan"),
        ("switch {ls} -o {o} --block-ms -5", "--block-ms -5.0"),
        ("gaps {ss} -o {o} --block-s 0", "--block-s 0.0"),
        ("gaps {ss} -o {o} --block-s -1", "--block-s -1.0"),
        ("gaps {ss} -o {o} --initial-position-m nan", "--initial-position-m nan"),
        ("gaps {ss} -o {o} --initial-speed-mps inf", "--initial-speed-mps inf"),
        ("simulate longstator -o {o} --seed -1", "--seed -1"),
        ("simulate shortstator -o {o} --noise-mm -1", "--noise-mm -1.0"),
        ("simulate shortstator -o {o} --missed-fraction 1.5", "--missed-fraction 1.5"),
        ("fuse {ss} -o {o} --rate-hz 1e9", "--rate-hz 1000000000.0"),
        ("live --log {lsblf} --duration-s -1", "--duration-s -1.0"),
        ("live --log {lsblf} --block-s 2", "--block-s 2.0"),
        ("report-gaps {ss} {ev} -o {figs} --point 99", "--point 99"),
        ("live --bus nosuchiface:can0", "'nosuchiface:can0': cannot open"),
        ("live --bus virtual:fuzz-empty --idle-exit 0.3 --out {o}", "no results to write"),
    ],
)
def test_audit_options_are_refused(argv: str, needle: str, work: Path) -> None:
    """Out-of-range and malformed option values: each one line, exit 2, naming the option."""
    code, err = check_promises("audit option", _fill(argv, work), [work / "ss.parquet"])
    assert code == 2 and needle in err, err
    assert not (work / "o.parquet").exists()


# ---------------------------------------------------------------- output paths


@pytest.mark.parametrize(
    ("argv", "needle", "victims"),
    [
        ("switch {ls} -o {ls}", "is also an input", ["ls.parquet"]),
        ("gaps {ss} -o {ss}", "is also an input", ["ss.parquet"]),
        ("fuse {ss} -o {ss}", "is also an input", ["ss.parquet"]),
        ("gaps {ss} -o {o} --track {o}", "resolve to the same file", []),
        ("evaluate {res} --truth {ls} --json {ls}", "is also an input", ["ls.parquet"]),
        ("evaluate-gaps {ss} {ev} -o {ssjoints}", "is also an input", ["ss.joints.parquet"]),
        ("simulate shortstator -o {ssjoints} --joint-map {ssjoints}", "is also an input", []),
        ("switch {ls} -o {dir}", "is a directory", []),
        ("switch {ls} -o {under_file}", "not a directory", []),
        ("report {ls} -o {ls}", "is a file", ["ls.parquet"]),
        ("switch {ls} -o /proc/maglev-fuzz.parquet", "cannot write", []),
        ("switch {ls} -o {link}", "is also an input", ["ls.parquet"]),
    ],
)
def test_outputs_never_replace_inputs(
    argv: str, needle: str, victims: list[str], work: Path
) -> None:
    """An output that is an input (also through a symlink), a folder, under a file, ..."""
    (work / "adir").mkdir()
    (work / "link.parquet").symlink_to(work / "ls.parquet")
    names = {
        "ls": work / "ls.parquet",
        "ss": work / "ss.parquet",
        "ev": work / "ev.parquet",
        "res": work / "res.parquet",
        "o": work / "o.parquet",
        "ssjoints": work / "ss.joints.parquet",
        "dir": work / "adir",
        "under_file": work / "ls.parquet" / "x.parquet",
        "link": work / "link.parquet",
    }
    cmd = [a.format(**{k: str(v) for k, v in names.items()}) for a in argv.split()]
    inputs = [work / v for v in victims] + [names["ls"], names["ss"], names["ev"]]
    code, err = check_promises("output path", cmd, inputs)
    assert code == 2 and needle in err, err
    assert not no_partials(work)


def test_two_simulations_in_one_folder_keep_their_own_joint_tables(work: Path) -> None:
    """``REC.joints.parquet``: a second recording no longer replaces the first one's."""
    for name, seed in (("a", "1"), ("b", "2")):
        argv = ["simulate", "shortstator", "-o", str(work / f"{name}.parquet")]
        code, _, err = run_cli([*argv, "--distance-m", "20", "--points", "1", "--seed", seed])
        assert code == 0, err
    a, b = (read_joints(work / f"{n}.joints.parquet") for n in "ab")
    assert not np.array_equal(a, b)
    code, _, err = run_cli(["gaps", str(work / "a.parquet"), "-o", str(work / "ea.parquet")])
    assert code == 0, err
    m = work / "m.json"
    argv = ["evaluate-gaps", str(work / "a.parquet"), str(work / "ea.parquet"), "-o", str(m)]
    code, _, err = run_cli(argv)
    assert code == 0, err
    assert json.loads(m.read_text())["recall"] > 0.9


def read_joints(path: Path) -> np.ndarray:
    from maglev_spd.shortstator.joint_table import read_joint_table

    return read_joint_table(path)["position_m"]


def test_an_older_shared_joints_table_is_still_read(work: Path) -> None:
    """A recording simulated before ``REC.joints.<ext>``: ``joints.<ext>`` beside it."""
    (work / "ss.joints.parquet").rename(work / "joints.parquet")
    code, out, err = run_cli(["evaluate-gaps", str(work / "ss.parquet"), str(work / "ev.parquet")])
    assert code == 0, err
    assert "short-stator evaluation" in out and "width_err_mm" in out


# ---------------------------------------------------------------- CAN logs and MDF


@settings(max_examples=examples(25))
@given(
    suffix=st.sampled_from([".blf", ".asc"]),
    cut=st.floats(0.0, 1.0),
    flips=st.lists(st.integers(0, 10**6), max_size=3),
    junk=st.none() | st.text(max_size=30),
)
def test_corrupt_or_truncated_can_logs(
    suffix: str, cut: float, flips: list[int], junk: str | None
) -> None:
    """``live --log`` on a log cut short, with flipped bytes or a junk line: exit 0 with a
    truncation warning, or one line exit 2; never a traceback."""
    with fresh_copy() as d:
        data = bytearray((d / f"ls{suffix}").read_bytes())
        for f in flips:
            data[f % len(data)] ^= 0x5A
        data = data[: int(len(data) * cut)] if cut < 1.0 else data
        if junk is not None and suffix == ".asc":
            lines = bytes(data).split(b"\n")
            lines.insert(len(lines) // 2, junk.encode("utf-8", "surrogatepass"))
            data = bytearray(b"\n".join(lines))
        log = d / f"bad{suffix}"
        log.write_bytes(bytes(data))
        code, err = check_promises(
            "corrupt/truncated CAN log",
            ["live", "--log", str(log), "--out", str(d / "o.parquet")],
            [log],
            one_line=False,
        )
        if code == 2:
            assert len(err.strip().splitlines()) == 1, err
        if cut < 0.9 and code == 0:
            assert "truncated" in err, err


def test_a_truncated_blf_says_so(work: Path) -> None:
    data = (work / "ls.blf").read_bytes()
    (work / "half.blf").write_bytes(data[: len(data) // 2])
    code, _, err = run_cli(["live", "--log", str(work / "half.blf"), "--out", str(work / "o.csv")])
    assert code == 0 and "truncated" in err and "processed up to the cut" in err, err
    out = read_table(work / "o.csv")[0]
    assert out["log_incomplete"].all()  # every row of the result says its log was cut


def test_an_asc_junk_line_is_counted_and_flagged(work: Path) -> None:
    """Two lines python-can skips in an ASC log: a WARNING counts them, and the result's
    ``log_incomplete`` column is true; the clean log's is false."""
    from maglev_spd.io.can import FrameCodec, recording_frames, write_log
    from maglev_spd.recording import read_recording

    rec = read_recording(work / "ls.parquet")
    clean = work / "clean.asc"
    write_log(
        recording_frames({k: v[:400] for k, v in rec.columns.items()}, FrameCodec.for_longstator()),
        clean,
    )
    lines = clean.read_text().splitlines(keepends=True)
    lines.insert(200, "this is not a frame\n")
    lines.insert(100, "1.25\n")
    dirty = work / "dirty.asc"
    dirty.write_text("".join(lines))
    code, _, err = run_cli(["live", "--log", str(clean), "--out", str(work / "c.csv")])
    assert code == 0 and "not understood" not in err, err
    assert not read_table(work / "c.csv")[0]["log_incomplete"].any()
    code, _, err = run_cli(["live", "--log", str(dirty), "--out", str(work / "d.csv")])
    assert code == 0 and "2 line(s) not understood and skipped (first at line 101)" in err, err
    assert read_table(work / "d.csv")[0]["log_incomplete"].all()


# ---------------------------------------------------------------- full disk


def test_full_disk_replaces_nothing(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The second output (the events table) hits a full disk: neither output is replaced,
    no temporary file is left, one line, exit 2."""
    import pyarrow.parquet as pq

    old = {p: _digest(work / p) for p in ("res.parquet", "res.events.parquet")}
    real = pq.write_table
    calls = []

    def filling_up(table: object, where: object, *a: object, **k: object) -> None:
        calls.append(where)
        if ".events" in str(where):  # the result table went out first (in row groups)
            Path(str(where)).write_bytes(b"PAR1 half a file")
            raise OSError(errno.ENOSPC, "No space left on device")
        real(table, where, *a, **k)

    monkeypatch.setattr(pq, "write_table", filling_up)
    code, _, err = run_cli(["switch", str(work / "ls.parquet"), "-o", str(work / "res.parquet")])
    assert code == 2 and "No space left on device" in err and "Traceback" not in err, err
    assert len(err.strip().splitlines()) == 1
    assert {p: _digest(work / p) for p in old} == old
    assert not no_partials(work)


def test_full_disk_while_writing_csv(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``fuse -o x.csv`` on a full disk: no CSV cut off mid-number."""
    import pyarrow.csv as pacsv

    (work / "x.csv").write_text("old\n")

    def filling_up(table: object, where: object, *a: object, **k: object) -> None:
        Path(str(where)).write_text("t,position_m\n0.0,12.3")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(pacsv, "write_csv", filling_up)
    code, _, err = run_cli(["fuse", str(work / "ss.parquet"), "-o", str(work / "x.csv")])
    assert code == 2 and "x.csv" in err and "disk full" in err, err
    assert (work / "x.csv").read_text() == "old\n" and not no_partials(work)


def test_read_only_folder(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A folder the user may not write to (root ignores modes: simulated by os.access)."""
    real = os.access
    ro = work / "ro"
    ro.mkdir()
    monkeypatch.setattr(os, "access", lambda p, m, **k: Path(p) != ro and real(p, m, **k))
    code, err = check_promises(
        "output path", ["switch", str(work / "ls.parquet"), "-o", str(ro / "x.parquet")], []
    )
    assert code == 2 and "not writable" in err


def test_stdout_on_a_full_device_is_one_line(work: Path) -> None:
    """``> /dev/full``: one line on stderr, exit 2, nothing written, no interpreter noise."""
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    with open("/dev/full", "w") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "maglev_spd.cli", "switch", "ls.parquet", "-o", "n.parquet"],
            cwd=work,
            stdout=full,
            stderr=subprocess.PIPE,
            text=True,
            env=_child_env(),
            timeout=120,
        )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip().splitlines() == ["error: standard output: No space left on device"]
    assert not (work / "n.parquet").exists() and not no_partials(work)


# ---------------------------------------------------------------- interrupts


def _child_env() -> dict[str, str]:
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[1] / "src")
    env["PYTHONPATH"] = src + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("MPLBACKEND", "Agg")
    return env


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM])
def test_interrupt_mid_run_keeps_the_old_outputs(sig: signal.Signals, tmp_path: Path) -> None:
    """``switch`` sent SIGINT (SIGTERM) while it runs: exit 130 (143), "aborted", the old
    result and events untouched, no temporary file left."""
    rec = tmp_path / "long.parquet"
    write_recording(_longstator_rec(100_000), rec)
    out, events = tmp_path / "out.parquet", tmp_path / "out.events.parquet"
    out.write_bytes(b"old result")
    events.write_bytes(b"old events")
    # 1-sample blocks: many seconds of work, so the signal lands mid-run
    argv = ["switch", str(rec), "-o", str(out), "--block-s", "0.0005"]
    proc = subprocess.Popen(
        [sys.executable, "-m", "maglev_spd.cli", *argv],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=_child_env(),
    )
    # signal once the result is being written (its temporary file exists): the command
    # is then mid-run, its handlers installed, however slow the machine's start-up
    deadline = time.monotonic() + 120.0
    while not no_partials(tmp_path) and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    time.sleep(0.5)
    assert proc.poll() is None, "switch finished before the signal: make the run longer"
    proc.send_signal(sig)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 128 + int(sig), err
    assert err.strip().splitlines() == ["aborted"], err
    assert out.read_bytes() == b"old result" and events.read_bytes() == b"old events"
    assert not no_partials(tmp_path)


def test_keyboard_interrupt_inside_a_kernel_is_an_abort(
    work: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A Ctrl-C that reaches Python inside a numba kernel surfaces as ``SystemError``
    (``CPUDispatcher(...) returned a result with an exception set``): still an abort."""
    import maglev_spd.cli.root as cli
    from maglev_spd.shortstator.driver import GapsDriver

    real = GapsDriver.feed  # what gaps runs, batch by batch

    def interrupted(*a: object, **k: object) -> object:
        cli._SIGNALS.append(int(signal.SIGINT))
        try:
            raise KeyboardInterrupt
        except KeyboardInterrupt as exc:
            raise SystemError(
                "CPUDispatcher(<function f>) returned a result with an exception set"
            ) from exc
        return real(*a, **k)  # pragma: no cover

    monkeypatch.setattr(GapsDriver, "feed", interrupted)
    (work / "o.parquet").write_bytes(b"old")
    code, _, err = run_cli(["gaps", str(work / "ss.parquet"), "-o", str(work / "o.parquet")])
    assert code == 130 and err.strip() == "aborted", err
    assert (work / "o.parquet").read_bytes() == b"old"


def test_internal_error_asks_for_a_report(work: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A bug (not a user mistake) keeps its traceback, asks for a report, exits 1."""
    from maglev_spd.shortstator.driver import GapsDriver

    def broken(*a: object, **k: object) -> object:
        raise ZeroDivisionError("a bug")

    monkeypatch.setattr(GapsDriver, "feed", broken)
    code, _, err = run_cli(["gaps", str(work / "ss.parquet"), "-o", str(work / "o.parquet")])
    assert code == 1 and "Traceback" in err and "please report it" in err
    assert not (work / "o.parquet").exists()


# ---------------------------------------------------------------- silent holes


def test_a_hole_in_t_is_reported_and_flags_the_events_after_it(work: Path) -> None:
    """A 10 s hole in ``t``: a WARNING naming it, and no event after it says ``ok``."""
    from maglev_spd.recording import read_recording

    rec = read_recording(work / "ss.parquet")
    cols = dict(rec.columns)
    half = len(rec) // 2
    cols["t"] = np.where(np.arange(len(rec)) >= half, rec.t + 10.0, rec.t)
    holed = work / "hole.parquet"
    write_recording(
        Recording(cols, vehicle_toml=rec.vehicle_toml, line_toml=rec.line_toml, kind=rec.kind),
        holed,
    )
    code, _, err = run_cli(["gaps", str(holed), "-o", str(work / "hev.parquet")])
    assert code == 0 and "WARNING" in err and "1 hole(s)" in err and f"row {half}" in err, err
    ev = read_table(work / "hev.parquet", allow_text=True, allow_nan=True)[0]
    after = ev["t"] >= cols["t"][half]
    assert after.any() and (~after).any()
    assert all("dead-reckoned across a 10" in str(s) for s in ev["status"][after])
    assert not any("hole in t" in str(s) for s in ev["status"][~after])


def test_messages_name_the_file(work: Path) -> None:
    """A 1-sample recording and a joint map with two joints at one place: the file named."""
    from maglev_spd.recording import read_recording

    rec = read_recording(work / "ss.parquet")
    one = work / "one.parquet"
    write_recording(Recording({k: v[:1] for k, v in rec.columns.items()}, kind=rec.kind), one)
    code, err = check_promises("short input", ["gaps", str(one), "-o", str(work / "e.csv")], [one])
    assert code == 2 and "one.parquet" in err and "at least 2" in err, err
    jm = work / "dup.csv"
    jm.write_text("joint,position_m,width_mm,step_mm,side\n0,12.0,20,0,left\n1,12.0,20,0,left\n")
    argv = ["gaps", str(work / "ss.parquet"), "-o", str(work / "e.csv"), "--joint-map", str(jm)]
    code, err = check_promises("short input", argv, [jm])
    assert code == 2 and "dup.csv" in err and "row 1" in err, err
