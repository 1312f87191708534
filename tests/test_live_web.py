"""The display end to end: frames on a virtual bus → pipeline → WebSocket → headless Chromium."""

from __future__ import annotations

import contextlib
import json
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("can")
pytest.importorskip("cantools")
pytest.importorskip("starlette")
pytest.importorskip("uvicorn")
pytest.importorskip("websockets")

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.io.can import FrameCodec, open_bus, recording_frames, send_paced
from maglev_spd.live.pipeline import LiveProcessor
from maglev_spd.live.runner import run_bus
from maglev_spd.live.web import DisplayServer
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.simulation.longstator import simulate_longstator

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
]
#: How long [s] a test waits for a value sent on the bus to reach the page before it calls
#: it lost. This is a liveness bound, not a latency figure: the frame-to-page latency
#: (about 0.1 s here: 20 Hz updates + 10 ms blocks + 20 ms hold) is measured by
#: ``bench/bench_live.py``; a shared CI machine under load can take seconds.
PAGE_TIMEOUT_S = 30.0
V = VehicleConfig()
L = LineConfig()


@contextlib.contextmanager
def live_stack(kind: str, points: tuple[int, ...] = (1, 2)):
    """Virtual bus + live runner thread + display server; yields (server, tx bus, codec)."""
    codec = (
        FrameCodec.for_longstator() if kind == "longstator" else FrameCodec.for_shortstator(points)
    )
    proc = LiveProcessor(codec, V, L)
    channel = f"web-{time.monotonic_ns()}"
    stop = threading.Event()
    with (
        DisplayServer(proc, port=0) as server,
        open_bus(f"virtual:{channel}") as rx,
        open_bus(f"virtual:{channel}") as tx,
    ):
        runner = threading.Thread(
            target=run_bus,
            args=(rx, proc),
            kwargs={
                "sinks": [server.sink],
                "stop": stop,
                "enabled": server.enabled,
                "quiet_s": 0.25,
            },
        )
        runner.start()
        try:
            yield server, tx, codec, proc
        finally:
            stop.set()
            runner.join(timeout=10)


@contextlib.contextmanager
def browser():
    if not CHROMIUM.exists():
        pytest.skip("Debian chromium is not installed (/usr/bin/chromium); .ci/run installs it")
    sync_api = pytest.importorskip("playwright.sync_api")
    with sync_api.sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS, headless=True)
        try:
            yield b
        finally:
            b.close()


def send_constant(tx, codec, gaps, seq0, n, period_s=2e-4):
    frames = []
    for k in range(n):
        values = {f"point{p}_gap{j}": gaps[j - 1] for p in codec.sources for j in range(1, 5)}
        for f in codec.encode_sample(values, seq0 + k, 0.0):
            frames.append(((seq0 + k) * period_s, f))
    send_paced(tx, iter(frames), 1.0)


def wait_text(page, selector, text, timeout_s):
    t0 = time.monotonic()
    page.wait_for_function(
        "([s, t]) => document.querySelector(s) && "
        "document.querySelector(s).textContent.includes(t)",
        arg=[selector, text],
        timeout=timeout_s * 1000,
        polling=20,
    )
    return time.monotonic() - t0


def saw_bus(page, label, min_frames, timeout_s):
    """Wait until the page has shown the bus ``label`` with at least ``min_frames`` frames
    received (its history: a burst's "receiving" lasts only until the bus goes quiet, which
    may come before a slow page is looked at)."""
    page.wait_for_function(
        "([l, n]) => window.__maglev.busSeen.some(([x, f]) => x === l && f >= n)",
        arg=[label, min_frames],
        timeout=timeout_s * 1000,
        polling=20,
    )


def test_server_binds_loopback_and_serves_static():
    proc = LiveProcessor(FrameCodec.for_longstator(), V, L)
    with DisplayServer(proc, port=0) as server:
        assert server.url.startswith("http://127.0.0.1:")
        page = urllib.request.urlopen(server.url, timeout=5).read().decode()
        assert "uPlot.iife.min.js" in page and "cdn" not in page.lower()
        js = urllib.request.urlopen(server.url + "static/uPlot.iife.min.js", timeout=5).read()
        assert len(js) > 10000


def warm_up_shortstator(points: tuple[int, ...] = (1, 2)) -> None:
    """Process a few frames once, so no numba compile (seconds on a cold cache under
    ``-n 2``) delays the timed part: the bus would go quiet before "receiving" shows."""
    codec = FrameCodec.for_shortstator(points)
    channel = f"warm-{time.monotonic_ns()}"
    with open_bus(f"virtual:{channel}") as rx, open_bus(f"virtual:{channel}") as tx:
        send_constant(tx, codec, (8.0, 8.0, 8.0, 8.0), 0, 100)
        run_bus(rx, LiveProcessor(codec, V, L), idle_exit_s=0.3, duration_s=20)


def test_page_shows_bus_values_in_two_tabs_and_survives_quiet():
    warm_up_shortstator()
    with browser() as b, live_stack("shortstator") as (server, tx, codec, _proc):
        tabs = [b.new_page(), b.new_page()]
        for tab in tabs:
            tab.goto(server.url)
            tab.wait_for_selector("#p2-g4", timeout=PAGE_TIMEOUT_S * 1000)
        send_constant(tx, codec, (8.11, 8.22, 8.33, 8.44), 0, 100)
        for tab in tabs:
            wait_text(tab, "#p2-g4", "8.44", PAGE_TIMEOUT_S)
        assert tabs[0].text_content("#p1-g1") == "8.11"
        saw_bus(tabs[0], "receiving", 1, PAGE_TIMEOUT_S)
        # The bus goes quiet ...
        wait_text(tabs[1], "#bus", "quiet", PAGE_TIMEOUT_S)
        wait_text(tabs[0], "#bus", "quiet", PAGE_TIMEOUT_S)
        n_first = tabs[0].evaluate("window.__maglev.busSeen.at(-1)[1]")
        # ... and comes back with new values 0.4 s later (seq continues on the sensor clock).
        send_constant(tx, codec, (9.5, 9.6, 9.7, 12.34), 2100, 100)
        wait_text(tabs[1], "#p2-g4", "12.34", PAGE_TIMEOUT_S)
        saw_bus(tabs[0], "receiving", n_first + 1, PAGE_TIMEOUT_S)
        assert tabs[0].text_content("#p1-g4") == "12.34"
        # The page measures its own frame -> page latency (same host clock on a virtual bus).
        lats = tabs[0].evaluate("window.__maglev.lat")
        assert lats and all(np.isfinite(lats)) and min(lats) >= 0
        assert "resyncs 1" in tabs[0].text_content("#counters")
        # A tab opened late gets the current state at once.
        late = b.new_page()
        late.goto(server.url)
        wait_text(late, "#p2-g4", "12.34", PAGE_TIMEOUT_S)


def test_longstator_page_and_bus_disconnect_button():
    rec = simulate_longstator("constant", seed=3, duration_s=1.0)
    with browser() as b, live_stack("longstator") as (server, tx, codec, proc):
        page = b.new_page()
        page.goto(server.url)
        page.wait_for_selector("#ls-count", timeout=PAGE_TIMEOUT_S * 1000)
        send_paced(tx, recording_frames(rec.columns, codec), 4.0)
        ref = run_switching(
            codec.quantize(rec.columns), switcher_from_config(V.longstator, V.switching)
        ).output
        wait_text(page, "#ls-count", str(int(ref["count"][-1])), PAGE_TIMEOUT_S)
        assert page.text_content("#ls-active") == f"sensor {int(ref['active'][-1])}"
        page.click("#toggle")
        wait_text(page, "#bus", "disconnected", PAGE_TIMEOUT_S)
        assert not server.enabled.is_set()
        page.click("#toggle")
        wait_text(page, "#bus", "", PAGE_TIMEOUT_S)
        time.sleep(0.2)
        assert server.enabled.is_set()
        n = proc.counters.frames_received
        assert n == 2 * len(rec)
        json.dumps(proc.counters.as_dict())
