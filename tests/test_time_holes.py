"""A hole in ``t`` is a resync (maglev_spd.holes): the stages restart after it, the outputs
are flagged until the position is re-established, and the summary says so."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.holes import HoleFinder, find_time_holes, segment_bounds
from maglev_spd.longstator.run import TIME_HOLE_KIND, run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.recording import Recording, read_table, write_recording
from maglev_spd.shortstator.joint_table import joint_table_path, read_joint_table
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.longstator import simulate_longstator

from cli_run import run_cli

V, L = VehicleConfig(), LineConfig()
PERIOD_S = V.longstator.sample_period_s
CHANNELS = ("s1_phase", "s1_count", "s2_phase", "s2_count")


def with_hole(columns: dict[str, np.ndarray], row: int, hole_s: float) -> dict[str, np.ndarray]:
    """``columns`` with ``t`` shifted by ``hole_s`` from ``row`` on."""
    t = np.asarray(columns["t"], np.float64)
    return {**columns, "t": np.where(np.arange(len(t)) >= row, t + hole_s, t)}


@pytest.fixture(scope="module")
def long_cols() -> dict[str, np.ndarray]:
    rec = simulate_longstator("constant", seed=1, duration_s=3.0)
    return with_hole(dict(rec.columns), 3000, 10.0)


def test_holes_found_block_by_block_as_whole() -> None:
    t = np.r_[np.arange(10), 50 + np.arange(10), 70 + np.arange(5)] * 1e-3
    whole = find_time_holes(t, 1e-3)
    assert [h.row for h in whole] == [10, 20]
    for cut in (1, 9, 10, 11, 20, 24):
        f = HoleFinder(1e-3)
        f.feed(t[:cut])
        f.feed(t[cut:])
        assert f.holes == whole, cut
    assert segment_bounds(len(t), whole) == [(0, 10), (10, 20), (20, 25)]
    assert find_time_holes(np.arange(100) * 1e-3, 1e-3) == []  # no hole: nothing


@pytest.mark.parametrize("algorithm", ["voting", "simplified"])
def test_switch_restarts_after_a_hole(long_cols: dict[str, np.ndarray], algorithm: str) -> None:
    """After the hole the output is a fresh switcher's on the samples after it, bit for
    bit; ``resync`` is set from the hole until the start-up ends; a ``time-hole`` event."""

    def run(cols: dict[str, np.ndarray], block: int | None = None):  # type: ignore[no-untyped-def]
        sw = switcher_from_config(V.longstator, V.switching, algorithm)
        return run_switching(
            cols, sw, block_size=block, tooth_slot_period_mm=86.0, sample_period_s=PERIOD_S
        )

    res = run(long_cols)
    assert [(h.row, round(h.length_s, 6)) for h in res.holes] == [(3000, 10.0005)]
    after = run({k: v[3000:] for k, v in long_cols.items()})
    for k in ("phase_unwrapped_deg", "count", "alarm", "active", "position_m", "speed_mps"):
        np.testing.assert_array_equal(res.output[k][3000:], after.output[k], err_msg=k)
    before = run({k: v[:3000] for k, v in long_cols.items()})
    np.testing.assert_array_equal(res.output["phase_unwrapped_deg"][:3000],
                                  before.output["phase_unwrapped_deg"])  # fmt: skip
    resync = res.output["resync"]
    assert not resync[:3000].any() and resync[3000]
    end = 3000 + int(np.flatnonzero(~resync[3000:])[0])
    assert not resync[end:].any()  # unflagged once re-established, for good
    if algorithm == "voting":  # its start-up alarm and the pair offset learnt again
        assert res.output["alarm"][3000] and not res.output["alarm"][end]
        kinds = list(res.events["kind"])
        acquired = [
            int(i) for i, k in zip(res.events["index"], kinds, strict=True)
            if k == "pair-offset-acquired"
        ]  # fmt: skip
        assert any(i >= 3000 for i in acquired) and end >= min(i for i in acquired if i >= 3000)
    assert np.isnan(res.output["speed_mps"][3000])  # no speed across the hole
    holes = np.flatnonzero(res.events["kind"] == TIME_HOLE_KIND)
    assert len(holes) == 1 and res.events["index"][holes[0]] == 3000
    # any block split, one at the hole included, gives the same bits
    for block in (1000, 2999, 3001, 777):
        chunked = run(long_cols, block)
        for k in res.output:
            np.testing.assert_array_equal(res.output[k], chunked.output[k], err_msg=k)
        for k in res.events:
            np.testing.assert_array_equal(res.events[k], chunked.events[k], err_msg=k)


def test_switch_keeps_the_counter_turn_across_a_hole(long_cols: dict[str, np.ndarray]) -> None:
    """Counts that wrapped before the hole: the output after it stays within half a
    counter turn of the output before it, not one turn off."""
    m = V.longstator.count_modulus
    cols = dict(long_cols)
    shift = m - int(np.asarray(cols["s1_count"])[1500])  # sensor 1 wraps at row ~1500
    for c in ("s1_count", "s2_count"):
        cols[c] = (np.asarray(cols[c]) + shift) % m
    sw = switcher_from_config(V.longstator, V.switching, "simplified")
    res = run_switching(cols, sw, sample_period_s=PERIOD_S, count_modulus=m)
    r = res.output["phase_unwrapped_deg"]
    assert r[2999] > 60.0 * m  # unwrapped past the counter's turn before the hole
    assert abs(r[3000] - r[2999]) < 60.0 * 10  # and continued, not one turn back, after it
    assert res.output["count"][3000] > m


@pytest.fixture(scope="module")
def short_rec(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, int]:
    d = tmp_path_factory.mktemp("holes")
    rec_path = d / "ss.parquet"
    code, _, err = run_cli(
        ["simulate", "shortstator", "-o", str(rec_path), "--distance-m", "200", "--points",
         "1,2", "--speed-kmh", "40"]
    )  # fmt: skip
    assert code == 0, err
    from maglev_spd.recording import read_recording

    rec = read_recording(rec_path)
    half = len(rec) // 2
    holed = d / "hole.parquet"
    write_recording(
        Recording(
            with_hole(dict(rec.columns), half, 2.0),
            vehicle_toml=rec.vehicle_toml,
            line_toml=rec.line_toml,
            kind=rec.kind,
        ),
        holed,
    )
    return holed, joint_table_path(rec_path), half


def test_gaps_with_a_map_reestablish_the_position_after_a_hole(
    short_rec: tuple[Path, Path, int],
) -> None:
    holed, joints, half = short_rec
    out = holed.with_name("ev.parquet")
    code, stdout, err = run_cli(["gaps", str(holed), "-o", str(out), "--joint-map", str(joints)])
    assert code == 0, err
    assert "time holes: 1 hole(s) in t" in stdout and "restart" in stdout, stdout
    ev = read_table(out, allow_text=True, allow_nan=True)[0]
    t_after = float(read_table(holed)[0]["t"][half])
    status = ev["status"].astype(str)
    before = ev["t"] < t_after
    assert not any("hole in t" in s for s in status[before])
    for p in (1, 2):
        rows = np.flatnonzero(~before & (ev["point"] == p))
        st = status[rows]
        good = np.flatnonzero(np.char.startswith(st, "ok") & np.isfinite(ev["position_m"][rows]))
        # flagged first: the position is unknown after the hole until the map gives it
        # (on this line's regular panels the intervals never tell: flagged to the end)
        first_ok = int(good[0]) if len(good) else len(rows)
        assert first_ok >= 1
        assert all("not re-established after a 2" in s for s in st[:first_ok])
        assert not any("hole in t" in s for s in st[first_ok:])  # then unflagged


def test_gaps_and_fuse_chunked_equal_whole_with_a_hole(short_rec: tuple[Path, Path, int]) -> None:
    holed, joints, half = short_rec
    cols = read_table(holed)[0]
    chans = {p: [cols[f"point{p}_gap{j}"] for j in range(1, 5)] for p in (1, 2)}
    jm = read_joint_table(joints)
    whole = analyze_gaps(cols["t"], chans, V, L, initial_position_m=60.0, joint_map=jm)
    for block in (5000, half, 3333):
        chunked = analyze_gaps(
            cols["t"], chans, V, L, initial_position_m=60.0, joint_map=jm, block_size=block
        )
        for k in whole:
            np.testing.assert_array_equal(whole[k], chunked[k], err_msg=k)
    track = holed.with_name("tr.parquet")
    code, stdout, err = run_cli(["fuse", str(holed), "-o", str(track), "--joint-map", str(joints)])
    assert code == 0 and "time holes: 1 hole(s)" in stdout, err + stdout
    tr = read_table(track, allow_nan=True)[0]
    t_before, t_after = cols["t"][half - 1], cols["t"][half]
    assert not ((tr["t"] > t_before) & (tr["t"] < t_after)).any()  # no track in the hole


def test_switch_cli_reports_the_hole(long_cols: dict[str, np.ndarray], tmp_path: Path) -> None:
    rec = tmp_path / "ls.parquet"
    write_recording(Recording({k: long_cols[k] for k in ("t", *CHANNELS)}), rec)
    out = tmp_path / "o.parquet"
    code, stdout, err = run_cli(["switch", str(rec), "-o", str(out)])
    assert code == 0, err
    assert "time holes: 1 hole(s) in t" in stdout and "resync samples" in stdout, stdout
    res = read_table(out, allow_nan=True)[0]
    ev = read_table(out.with_name("o.events.parquet"), allow_text=True)[0]
    assert res["resync"][3000] and not res["resync"][:3000].any()
    assert list(ev["kind"]).count(TIME_HOLE_KIND) == 1
