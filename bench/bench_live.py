"""Live operation on this machine: latency, sustained frame rate, lost-frame reports.

Everything runs in one process on python-can's ``virtual`` bus (sender thread, live runner
thread, result listener thread, display server thread; all share one GIL), so the figures
are a lower bound for a deployment where the sensors are other nodes on a real bus.

1. Long-stator at the default full frame rate (2 sensors × 2 kHz = 4000 frames/s plus
   2000 result frames/s): latency from the later of a sample's two sensor frames being sent
   to its ``SwitchResult`` frame being received (median, p99), and from the newest frame to
   the value on the page in headless Chromium (if /usr/bin/chromium exists).
2. Short-stator: 1, 2, 4, … levitation points at 5 kHz each (the default train: 30 points,
   150 000 frames/s): the largest rate sent and processed without loss and without a
   growing backlog.
3. What the lost-frame detection reports for frames dropped on purpose.

Usage: ``python bench/bench_live.py [--json FILE] [--quick]`` (default < 60 s);
``python bench/bench_live.py --screenshot docs/live_display.png`` only takes the screenshot.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.io.can import FrameCodec, load_database, open_bus, recording_frames, send_paced
from maglev_spd.live.pipeline import LiveProcessor
from maglev_spd.live.runner import ResultEncoder, run_bus, run_log
from maglev_spd.live.web import DisplayServer
from maglev_spd.simulation.longstator import simulate_longstator
from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator

V = VehicleConfig()
L = LineConfig()
CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
]


def pct(x: list[float] | np.ndarray, q: float) -> float:
    """Percentile in milliseconds."""
    return float(np.percentile(np.asarray(x), q) * 1e3) if len(x) else float("nan")


@contextlib.contextmanager
def chromium_page(url: str) -> Any:
    """A headless Debian Chromium page on ``url`` (None when chromium is absent)."""
    if not CHROMIUM.exists():
        yield None
        return
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        page = b.new_page(viewport={"width": 1200, "height": 900})
        page.goto(url)
        yield page
        b.close()


def listen(bus: Any, frame_id: int, stop: threading.Event, out: list[float]) -> None:
    """Receive times of frames with ``frame_id`` until ``stop``."""
    while not stop.is_set():
        msg = bus.recv(timeout=0.01)
        while msg is not None:
            if msg.arbitration_id == frame_id:
                out.append(time.time())
            msg = bus.recv(timeout=0)


def bench_longstator(duration_s: float, with_page: bool) -> dict[str, Any]:
    """Frame → result frame and frame → page latency at 4000 frames/s."""
    rec = simulate_longstator("constant", seed=7, speed_kmh=15.0, duration_s=duration_s)
    codec = FrameCodec.for_longstator()
    db = load_database()
    frames = list(recording_frames(rec.columns, codec))
    proc = LiveProcessor(codec, V, L)
    chan = f"bench-{time.monotonic_ns()}"
    stop = threading.Event()
    rx_times: list[float] = []
    with (
        DisplayServer(proc, port=0) as server,
        open_bus(f"virtual:{chan}") as rx,
        open_bus(f"virtual:{chan}") as tx,
        open_bus(f"virtual:{chan}") as lis,
        chromium_page(server.url) if with_page else contextlib.nullcontext() as page,
    ):
        runner = threading.Thread(
            target=run_bus,
            args=(rx, proc),
            kwargs={
                "encoder": ResultEncoder(db),
                "out_bus": rx,
                "sinks": [server.sink],
                "stop": stop,
            },
        )
        listener = threading.Thread(
            target=listen,
            args=(lis, db.get_message_by_name("SwitchResult").frame_id, stop, rx_times),
        )
        runner.start()
        listener.start()
        time.sleep(0.5)
        t0 = time.perf_counter()
        send_paced(tx, iter(frames), 1.0)
        send_wall = time.perf_counter() - t0
        time.sleep(0.6)
        lat_page = page.evaluate("window.__maglev.lat") if page is not None else []
        stop.set()
        runner.join()
        listener.join()
    sent = np.array([f.timestamp for _, f in frames]).reshape(-1, 2).max(axis=1)
    n = min(len(sent), len(rx_times))
    lat = np.asarray(rx_times[:n]) - sent[:n]
    # The last partial block waits for the quiet timeout; leave it out of the statistics.
    lat = lat[: n - proc.block_samples]
    return {
        "frames_per_s_nominal": 2 / V.longstator.sample_period_s,
        "frames_per_s_sent": len(frames) / send_wall,
        "result_frames_per_s": 1 / V.longstator.sample_period_s,
        "duration_s": duration_s,
        "frames_lost": proc.counters.frames_lost,
        "results_received": len(rx_times),
        "samples": len(rec),
        "frame_to_result_ms": {"median": pct(lat, 50), "p99": pct(lat, 99), "max": pct(lat, 100)},
        "frame_to_page_ms": (
            {"median": pct(lat_page, 50), "p99": pct(lat_page, 99), "updates": len(lat_page)}
            if lat_page
            else None
        ),
    }


def bench_shortstator_rate(points_list: list[int], duration_s: float) -> dict[str, Any]:
    """Largest levitation-point count (× 5 kHz frames) sustained without loss or backlog."""
    n_max = max(points_list)
    sim = simulate_shortstator(
        V,
        L,
        ShortStatorScenario(
            speed_kmh=60, distance_m=60 / 3.6 * duration_s, points=list(range(1, n_max + 1)), seed=1
        ),
    )
    cols = sim.recording.columns
    rows = []
    sustained = 0
    for n in points_list:
        codec = FrameCodec.for_shortstator(list(range(1, n + 1)))
        k_end = int(duration_s * V.gap_sensor.sample_rate_hz)
        sub = {c: np.asarray(v)[:k_end] for c, v in cols.items()}
        frames = list(recording_frames(sub, codec))
        proc = LiveProcessor(codec, V, L)
        chan = f"rate-{n}-{time.monotonic_ns()}"
        stop = threading.Event()
        with open_bus(f"virtual:{chan}") as rx, open_bus(f"virtual:{chan}") as tx:
            runner = threading.Thread(target=run_bus, args=(rx, proc), kwargs={"stop": stop})
            runner.start()
            t0 = time.perf_counter()
            send_paced(tx, iter(frames), 1.0)
            t_send = time.perf_counter() - t0
            # Backlog: how long after the last frame until every sample was processed.
            t1 = time.perf_counter()
            while (
                proc.counters.samples_processed < k_end - proc.block_samples
                and time.perf_counter() - t1 < 10
            ):
                time.sleep(0.005)
            backlog = time.perf_counter() - t1
            stop.set()
            runner.join()
        rate_nominal = n * V.gap_sensor.sample_rate_hz
        rate_sent = len(frames) / t_send
        ok = proc.counters.frames_lost == 0 and rate_sent > 0.95 * rate_nominal and backlog < 0.5
        rows.append(
            {
                "points": n,
                "frames_per_s_nominal": rate_nominal,
                "frames_per_s_sent": round(rate_sent),
                "backlog_s": round(backlog, 3),
                "frames_lost": proc.counters.frames_lost,
                "sustained": ok,
            }
        )
        print(
            f"  {n:2d} points: nominal {rate_nominal:8.0f} frames/s, sent {rate_sent:8.0f}, "
            f"backlog {backlog:.3f} s, lost {proc.counters.frames_lost} -> "
            f"{'sustained' if ok else 'NOT sustained'}"
        )
        if not ok:
            break
        sustained = int(rate_nominal)
    return {
        "runs": rows,
        "sustained_frames_per_s": sustained,
        "default_train_frames_per_s": len(V.levitation_points) * V.gap_sensor.sample_rate_hz,
    }


def warm_up() -> None:
    """Run both systems' stages once before anything is timed: after an edit numba's
    cache is cold, and a compile inside a timed window is seconds of latency that has
    nothing to do with the steady state a live system runs in."""
    rec = simulate_longstator("constant", seed=1, duration_s=0.2)
    codec = FrameCodec.for_longstator()
    run_log((f for _, f in recording_frames(rec.columns, codec)), LiveProcessor(codec, V, L))
    short = simulate_shortstator(
        V, L, ShortStatorScenario(speed_kmh=36, distance_m=5, points=[1], seed=1)
    ).recording
    codec = FrameCodec.for_shortstator([1])
    run_log((f for _, f in recording_frames(short.columns, codec)), LiveProcessor(codec, V, L))


def bench_loss_reports() -> dict[str, Any]:
    """Counters after dropping frames on purpose (random 1 %, 5 %, a 40-frame burst)."""
    rec = simulate_longstator("constant", seed=2, duration_s=2.0)
    codec = FrameCodec.for_longstator()
    n = len(rec)
    out = {}
    rng = np.random.default_rng(0)
    plans = {
        "random_1pct": {(int(k), int(s)) for k in range(n) for s in (1, 2) if rng.random() < 0.01},
        "random_5pct": {(int(k), int(s)) for k in range(n) for s in (1, 2) if rng.random() < 0.05},
        "burst_40_sensor1": {(k, 1) for k in range(1000, 1040)},
        "burst_400_both_(quiet)": {(k, s) for k in range(1000, 1400) for s in (1, 2)},
    }
    for name, drop in plans.items():
        # The last sample's frames are kept: a loss is seen when the next frame arrives.
        drop = {d for d in drop if d[0] < n - 1}
        proc = LiveProcessor(codec, V, L)
        res = run_log((f for _, f in recording_frames(rec.columns, codec, drop)), proc)
        c = proc.counters.as_dict()
        out[name] = {
            "dropped": len(drop),
            "reported_lost": c["frames_lost"],
            "samples_flagged": int(res.samples["input_missing"].sum()),
            "samples_filled": c["samples_filled"],
            "resyncs": c["resyncs"],
            "alarm_samples": int(res.samples["alarm"].sum()),
        }
    return out


def screenshot(path: Path) -> None:
    """The display under replay of a 3-point short-stator run at 60 km/h (15 000 frames/s)."""
    sim = simulate_shortstator(
        V, L, ShortStatorScenario(speed_kmh=60, distance_m=80, points=[1, 2, 3], seed=3)
    )
    codec = FrameCodec.for_shortstator([1, 2, 3])
    proc = LiveProcessor(codec, V, L)
    chan = f"shot-{time.monotonic_ns()}"
    stop = threading.Event()
    with (
        DisplayServer(proc, port=0) as server,
        open_bus(f"virtual:{chan}") as rx,
        open_bus(f"virtual:{chan}") as tx,
        chromium_page(server.url) as page,
    ):
        if page is None:
            raise SystemExit("screenshot needs /usr/bin/chromium")
        runner = threading.Thread(
            target=run_bus,
            args=(rx, proc),
            kwargs={"sinks": [server.sink], "stop": stop, "enabled": server.enabled},
        )
        runner.start()
        time.sleep(0.5)
        k_stop = int(4.2 * V.gap_sensor.sample_rate_hz)
        cols = {c: np.asarray(v)[:k_stop] for c, v in sim.recording.columns.items()}
        send_paced(tx, recording_frames(cols, codec), 1.0)
        time.sleep(0.15)
        page.screenshot(path=str(path), full_page=True)
        stop.set()
        runner.join()
    print(f"wrote {path}")


def main() -> None:
    """Run the benchmarks and print/write the figures."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", type=Path, help="write the figures to this JSON file")
    ap.add_argument("--quick", action="store_true", help="shorter runs (about 15 s)")
    ap.add_argument("--screenshot", type=Path, help="only take the display screenshot")
    args = ap.parse_args()
    if args.screenshot:
        screenshot(args.screenshot)
        return
    warm_up()
    t0 = time.perf_counter()
    print("long-stator at full frame rate ...")
    long = bench_longstator(2.0 if args.quick else 6.0, with_page=True)
    print(json.dumps(long, indent=1))
    print("short-stator sustained rate ...")
    pts = [1, 2, 4] if args.quick else [1, 2, 4, 6, 8, 16, 30]
    short = bench_shortstator_rate(pts, 1.0 if args.quick else 2.0)
    print("lost-frame detection ...")
    loss = bench_loss_reports()
    print(json.dumps(loss, indent=1))
    result = {
        "longstator": long,
        "shortstator": short,
        "loss_detection": loss,
        "runtime_s": round(time.perf_counter() - t0, 1),
    }
    print(f"runtime {result['runtime_s']} s")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
