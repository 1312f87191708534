"""CAN round trips (virtual bus, BLF/ASC logs) equal batch; lost/reordered frames are reported."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest

pytest.importorskip("can")
pytest.importorskip("cantools")

from maglev_spd.cli import main
from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.io.can import (
    FrameCodec,
    load_database,
    open_bus,
    read_log,
    recording_frames,
    send_paced,
    write_log,
)
from maglev_spd.live.pipeline import LiveProcessor
from maglev_spd.live.runner import ResultEncoder, run_bus, run_log
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.recording import write_recording
from maglev_spd.shortstator.pipeline import analyze_gaps
from maglev_spd.simulation.longstator import simulate_longstator
from maglev_spd.simulation.shortstator import (
    ShortStatorScenario,
    simulate_shortstator,
)

V = VehicleConfig()
L = LineConfig()
RESULT_KEYS = ("phase_unwrapped_deg", "count", "active", "alarm")


@pytest.fixture(scope="module")
def long_rec():
    return simulate_longstator("stop-and-go", seed=2, duration_s=1.5)


@pytest.fixture(scope="module")
def short_rec():
    return simulate_shortstator(
        V, L, ShortStatorScenario(speed_kmh=36, distance_m=30, points=[1, 2], seed=4)
    ).recording


def batch_switch(columns):
    return run_switching(columns, switcher_from_config(V.longstator, V.switching)).output


def test_dbc_is_shipped_and_has_units():
    db = load_database()
    names = {m.name for m in db.messages}
    assert {
        "PosSensor1",
        "PosSensor2",
        "GapPoint01",
        "GapPoint30",
        "SwitchResult",
        "JointResultA",
        "JointResultB",
        "LiveStatus",
    } <= names
    gap = db.get_message_by_name("GapPoint01")
    assert gap.get_signal_by_name("gap1").unit == "mm"
    assert db.get_message_by_name("JointResultA").get_signal_by_name("speed_mps").unit == "m/s"
    assert all(not m.is_extended_frame for m in db.messages)


def test_quantize_matches_cantools(long_rec):
    codec = FrameCodec.for_longstator()
    q = codec.quantize(long_rec.columns)
    for k in (0, 100, 777):
        values = {
            c: float(long_rec.columns[c][k])
            for c in codec.channel_names[1] + codec.channel_names[2]
        }
        for f in codec.encode_sample(values, k, 0.0):
            s, seq, _, vals = codec.decode(f)
            assert seq == k % 256
            assert vals == pytest.approx((q[f"s{s}_phase"][k], q[f"s{s}_count"][k]), abs=1e-9)


@pytest.mark.parametrize("suffix", [".blf", ".asc"])
def test_longstator_log_round_trip_equals_batch(long_rec, tmp_path, suffix):
    codec = FrameCodec.for_longstator()
    path = tmp_path / f"frames{suffix}"
    n = write_log(recording_frames(long_rec.columns, codec), path)
    assert n == 2 * len(long_rec)
    out = run_log(read_log(path), LiveProcessor(codec, V, L)).samples
    ref = batch_switch(codec.quantize(long_rec.columns))
    np.testing.assert_allclose(out["t"], ref["t"], rtol=0, atol=1e-6)
    for k in RESULT_KEYS:
        np.testing.assert_array_equal(out[k], ref[k], err_msg=k)
    assert not out["input_missing"].any()


def test_shortstator_log_round_trip_equals_batch(short_rec, tmp_path):
    codec = FrameCodec.for_shortstator([1, 2])
    path = tmp_path / "gaps.blf"
    write_log(recording_frames(short_rec.columns, codec), path)
    proc = LiveProcessor(codec, V, L, block_s=0.02, initial_position_m=60.0)
    ev = run_log(read_log(path), proc).events
    q = codec.quantize(short_rec.columns)
    ref = analyze_gaps(
        q["t"],
        {p: [q[f"point{p}_gap{j}"] for j in range(1, 5)] for p in (1, 2)},
        V,
        L,
        initial_position_m=60.0,
    )
    assert len(ref["t"]) >= 4
    o1 = np.lexsort((ev["t"], ev["point"]))
    o2 = np.lexsort((ref["t"], ref["point"]))
    for k in ("t", "speed_mps", "position_m", "width_mm", "step_mm"):
        np.testing.assert_allclose(ev[k][o1], ref[k][o2], rtol=0, atol=1e-6, err_msg=k)
    assert list(ev["status"][o1]) == list(ref["status"][o2])
    assert proc.counters.frames_lost == 0


def _warm_up(long_rec, codec, db) -> None:
    """One short round trip first, so no numba compile runs while frames are sent flat out.

    The sender stamps frames with the wall clock; a compile holding the GIL for longer than
    the assembler's ``reanchor_s`` (0.2 s) stalls the sender thread, and the gap in the
    timestamps reads as a bus silence (a fresh clone's cold cache under ``-n 2`` did this
    once: 3008 samples for 3001).
    """
    channel = f"warm-{time.monotonic_ns()}"
    with open_bus(f"virtual:{channel}") as rx, open_bus(f"virtual:{channel}") as tx:
        frames = list(recording_frames(long_rec.columns, codec))[:400]
        send_paced(tx, iter(frames), 0.0)
        run_bus(
            rx,
            LiveProcessor(codec, V, L),
            encoder=ResultEncoder(db),
            out_bus=rx,
            idle_exit_s=0.3,
            duration_s=10,
        )


def send_stamped(bus, frames) -> None:
    """Send ``(t, frame)`` flat out, each frame stamped with its sample time ``t``."""
    for t, f in frames:
        f.timestamp = t
        bus.send(f)


def test_virtual_bus_round_trip_and_result_frames(long_rec):
    codec = FrameCodec.for_longstator()
    db = load_database()
    ref = batch_switch(codec.quantize(long_rec.columns))
    _warm_up(long_rec, codec, db)
    channel = f"test-{time.monotonic_ns()}"
    with (
        open_bus(f"virtual:{channel}") as rx,
        open_bus(f"virtual:{channel}") as tx,
        open_bus(f"virtual:{channel}") as listener,
    ):
        # frames stamped with their sample time, not the wall clock, and a quiet bus only
        # after seconds: a sender thread stalled by a loaded machine must not read as a bus
        # silence (which resyncs the live output by design; tests/test_live_web.py covers it)
        sender = threading.Thread(
            target=send_stamped, args=(tx, recording_frames(long_rec.columns, codec))
        )
        proc = LiveProcessor(codec, V, L)
        sender.start()
        out = run_bus(
            rx,
            proc,
            encoder=ResultEncoder(db),
            out_bus=rx,
            idle_exit_s=3.0,
            quiet_s=3.0,
            duration_s=60,
        ).samples
        sender.join()
        results = []
        msg = listener.recv(timeout=0.1)
        while msg is not None:
            if msg.arbitration_id == db.get_message_by_name("SwitchResult").frame_id:
                results.append(db.decode_message(msg.arbitration_id, msg.data))
            msg = listener.recv(timeout=0)
    for k in RESULT_KEYS:
        np.testing.assert_array_equal(out[k], ref[k], err_msg=k)
    assert proc.counters.frames_lost == 0
    assert len(results) == len(long_rec)
    assert [r["count"] for r in results] == ref["count"].tolist()
    np.testing.assert_allclose([r["phase_deg"] for r in results], ref["phase_deg"], atol=6e-4)


def test_dropped_frames_are_reported_and_flagged(long_rec):
    codec = FrameCodec.for_longstator()
    rng = np.random.default_rng(0)
    ks = rng.choice(np.arange(10, len(long_rec) - 10), 25, replace=False)
    drop = {(int(k), int(s)) for k, s in zip(ks, rng.integers(1, 3, len(ks)), strict=True)}
    proc = LiveProcessor(codec, V, L)
    out = run_log((f for _, f in recording_frames(long_rec.columns, codec, drop)), proc)
    c = proc.counters
    assert c.frames_lost == len(drop)
    assert c.samples_filled == len({k for k, _ in drop})
    np.testing.assert_array_equal(
        np.flatnonzero(out.samples["input_missing"]), sorted({k for k, _ in drop})
    )
    assert len(out.samples["t"]) == len(long_rec)  # the pipeline never stalls


def test_reordered_frame_is_used_duplicate_and_late_are_dropped(long_rec):
    codec = FrameCodec.for_longstator()
    frames = [f for _, f in recording_frames(long_rec.columns, codec)]
    frames[200], frames[202] = frames[202], frames[200]  # sample 101 before 100 (sensor 1)
    frames.insert(300, frames[298])  # duplicate
    frames.insert(400, frames[20])  # 190 samples late: already processed
    frames.insert(1200, frames[40])  # 580 samples late: would alias, timestamp tells
    proc = LiveProcessor(codec, V, L)
    out = run_log(frames, proc).samples
    c = proc.counters
    assert (c.frames_reordered, c.frames_duplicate, c.frames_late, c.frames_lost) == (1, 1, 2, 0)
    ref = batch_switch(codec.quantize(long_rec.columns))
    for k in RESULT_KEYS:
        np.testing.assert_array_equal(out[k], ref[k], err_msg=k)


def test_quiet_gap_resyncs_instead_of_filling(long_rec):
    codec = FrameCodec.for_longstator()
    frames = [f for _, f in recording_frames(long_rec.columns, codec)]
    # The bus goes quiet after sample 999 for 0.5 s (1000 samples), then comes back.
    kept = frames[:2000] + frames[4000:]
    proc = LiveProcessor(codec, V, L)
    out = run_log(kept, proc).samples
    assert proc.counters.resyncs == 1
    assert proc.counters.samples_filled == 0
    assert out["resync"].sum() == 1
    assert len(out["t"]) == len(long_rec) - 1000
    assert out["t"][1000] - out["t"][999] == pytest.approx(0.5 + 5e-4, abs=1e-9)
    assert out["resync"][1000] and out["count"][1000] == long_rec.columns["s1_count"][2000]
    assert proc.counters.frames_lost == 0


def test_cli_replay_log_then_live_log(long_rec, tmp_path, capsys):
    rec = tmp_path / "rec.parquet"
    write_recording(long_rec, rec)
    blf = tmp_path / "rec.blf"
    main(["replay", str(rec), "--log", str(blf), "--drop-fraction", "0.01", "--seed", "1"])
    out = tmp_path / "out.parquet"
    main(["live", "--log", str(blf), "--out", str(out)])
    text = capsys.readouterr().out
    assert "lost" in text and out.exists()
    lost = int(text.split("lost ")[1].split(",")[0])
    assert 10 < lost < 60


@pytest.mark.parametrize(
    "argv",
    [
        ["live", "--bus", "novirtual"],
        ["live"],
        ["live", "--log", "nope.blf"],
        ["live", "--log", "x.txt"],
    ],
)
def test_cli_bad_input_exits_2(argv, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    assert e.value.code == 2
    assert "error" in capsys.readouterr().err


def test_one_sensor_silent_for_300_samples_is_lost_not_aliased(long_rec):
    codec = FrameCodec.for_longstator()
    drop = {(k, 2) for k in range(500, 800)}  # longer than the 8-bit counter's cycle
    proc = LiveProcessor(codec, V, L)
    out = run_log((f for _, f in recording_frames(long_rec.columns, codec, drop)), proc)
    assert proc.counters.frames_lost == 300
    assert (proc.counters.frames_late, proc.counters.resyncs) == (0, 0)
    np.testing.assert_array_equal(np.flatnonzero(out.samples["input_missing"]), np.arange(500, 800))
    np.testing.assert_array_equal(
        out.samples["s2_phase"][800:], codec.quantize(long_rec.columns)["s2_phase"][800:]
    )


def test_joint_event_with_a_lost_frame_is_flagged(short_rec):
    codec = FrameCodec.for_shortstator([1, 2])
    q = codec.quantize(short_rec.columns)
    ref = analyze_gaps(
        q["t"],
        {p: [q[f"point{p}_gap{j}"] for j in range(1, 5)] for p in (1, 2)},
        V,
        L,
        initial_position_m=60.0,
    )
    t_ev = float(ref["t"][ref["point"] == 1][1])
    k = int(np.searchsorted(q["t"], t_ev))
    drop = {(kk, 1) for kk in range(k - 3, k)}
    proc = LiveProcessor(codec, V, L, initial_position_m=60.0)
    ev = run_log((f for _, f in recording_frames(short_rec.columns, codec, drop)), proc).events
    assert proc.counters.frames_lost == 3
    sel = (ev["point"] == 1) & (np.abs(ev["t"] - t_ev) < 0.05)
    assert sel.any()
    assert all(int(c) & 16 for c in ev["status_code"][sel])
    assert all("input frames missing" in s for s in ev["status"][sel])
    clean = ev["point"] == 2
    assert not any(int(c) & 16 for c in ev["status_code"][clean])


def _restamped(long_rec, codec, stamp):
    """The recording's frames with ``frame.timestamp = stamp(sample index)``."""
    frames = []
    for k, (_, f) in enumerate(recording_frames(long_rec.columns, codec)):
        f.timestamp = stamp(k // 2)
        frames.append(f)
    return frames


def test_sender_stall_in_a_flat_out_stream_is_placed_by_the_counter(long_rec):
    """Frames sent as fast as possible (1 µs apart) with the sender stalled 0.3 s (longer
    than ``reanchor_s``) at sample 1000: the timestamps do not run on the sample clock, so
    the stall is not a bus silence; every sample lands where it was, as in batch."""
    codec = FrameCodec.for_longstator()
    frames = _restamped(long_rec, codec, lambda k: 1e-6 * k + (0.3 if k >= 1000 else 0.0))
    proc = LiveProcessor(codec, V, L)
    out = run_log(frames, proc).samples
    c = proc.counters
    assert (c.sender_stalls, c.clock_conflicts, c.resyncs, c.frames_lost) == (1, 0, 0, 0)
    assert len(out["t"]) == len(long_rec)
    np.testing.assert_allclose(out["t"], long_rec.columns["t"], rtol=0, atol=1e-9)
    ref = batch_switch(codec.quantize(long_rec.columns))
    for k in RESULT_KEYS:
        np.testing.assert_array_equal(out[k], ref[k], err_msg=k)


def test_counter_contradicting_the_clock_restarts_flagged_not_shifted(long_rec):
    """A real-time stream whose sender stalls 0.3 s at sample 1000 and then continues its
    counter (a paced replay that fell behind): the clock says 600 samples passed, the
    counter says 1. The frame is placed by the counter and the stages restart there,
    flagged, instead of shifting the rest of the run by whole counter cycles."""
    codec = FrameCodec.for_longstator()
    period = V.longstator.sample_period_s
    frames = _restamped(long_rec, codec, lambda k: period * k + (0.3 if k >= 1000 else 0.0))
    proc = LiveProcessor(codec, V, L)
    out = run_log(frames, proc).samples
    c = proc.counters
    assert (c.sender_stalls, c.clock_conflicts, c.resyncs, c.frames_lost) == (0, 1, 1, 0)
    assert len(out["t"]) == len(long_rec)
    np.testing.assert_allclose(out["t"], long_rec.columns["t"], rtol=0, atol=1e-9)
    assert np.flatnonzero(out["resync"]).tolist() == [1000]
    ref = batch_switch(codec.quantize(long_rec.columns))
    np.testing.assert_array_equal(out["count"][:1000], ref["count"][:1000])
    # the restarted switcher refers its count to sensor 1's firmware counter, as batch does
    np.testing.assert_array_equal(out["count"][1000:], ref["count"][1000:])


def test_silence_with_a_clock_off_the_counter_is_placed_by_the_clock(long_rec):
    """The bus is silent for 1000 samples, but the timestamps say 0.3 s more: the counter
    contradicts the clock and does not read as a stalled sender going on, so the clock
    places the next frame (the counter's nearest sample to it), after a resync; no frame
    is dropped as late."""
    codec = FrameCodec.for_longstator()
    period = V.longstator.sample_period_s
    frames = _restamped(long_rec, codec, lambda k: period * k + (0.3 if k >= 2000 else 0.0))
    kept = frames[:2000] + frames[4000:]  # samples 1000..1999 never sent
    proc = LiveProcessor(codec, V, L)
    out = run_log(kept, proc).samples
    c = proc.counters
    assert (c.clock_conflicts, c.resyncs, c.frames_late, c.frames_lost) == (1, 1, 0, 0)
    assert len(out["t"]) == len(long_rec) - 1000
    assert out["resync"][1000]


def test_silence_in_a_stream_received_in_bursts_is_placed_by_the_clock(long_rec):
    """Host receive times in bursts of 40 samples (20 ms: an adapter that delivers frames
    in batches) still run on the sample clock: a bus silence of 1000 samples is placed by
    the timestamps (a resync), not by the counter alone (which would drop the rest as
    late)."""
    codec = FrameCodec.for_longstator()
    period = V.longstator.sample_period_s
    frames = _restamped(long_rec, codec, lambda k: period * (k // 40 * 40 + 39))
    kept = frames[:2000] + frames[4000:]  # samples 1000..1999 never sent
    proc = LiveProcessor(codec, V, L)
    out = run_log(kept, proc).samples
    c = proc.counters
    assert (c.sender_stalls, c.resyncs, c.frames_late, c.frames_lost) == (0, 1, 0, 0)
    assert len(out["t"]) == len(long_rec) - 1000
