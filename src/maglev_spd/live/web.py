"""The live display (paper B Fig. 9): a small Starlette app pushed over a WebSocket.

:class:`DisplayServer` serves ``static/index.html`` (uPlot is vendored beside it; no CDN)
on 127.0.0.1 unless another host is given, and broadcasts one JSON update about every
50 ms (20 Hz) to every open tab: the samples of the steps since the last update, decimated
for the strip charts, the newest value of every channel, the joint events, the bus state
(receiving / quiet / disconnected) and the frame counters. A tab that connects late first
gets the newest state, so several tabs show the same thing. The page reconnects by itself
when the server goes away and comes back.

Each update carries ``frame_ts``, the timestamp of the newest frame it includes (same host
clock as the page's ``Date.now()`` on a virtual bus), so the page measures the latency from
the frame on the bus to the value on screen.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import socket
import threading
import time
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from maglev_spd.errors import InputError
from maglev_spd.live.pipeline import LiveProcessor, LiveResult

__all__ = ["DisplayServer", "summarize_result"]

STATIC_DIR = Path(str(resources.files("maglev_spd.live") / "static"))
UPDATE_PERIOD_S = 0.05
CHART_RATE_HZ = 200.0
LOOPBACK = ("127.0.0.1", "localhost", "::1")


def _f(x: Any, nd: int = 4) -> float | None:
    v = float(x)
    return round(v, nd) if np.isfinite(v) else None


def _decimate(n: int, period_s: float) -> slice:
    step = max(round(1.0 / (CHART_RATE_HZ * period_s)), 1)
    return slice(0, n, step)


def summarize_result(res: LiveResult, proc: LiveProcessor) -> dict[str, Any]:
    """One step's result as JSON-able charts, newest values and events."""
    out: dict[str, Any] = {}
    s = res.samples
    n = len(s.get("t", ()))
    if n:
        sl = _decimate(n, proc.sample_period_s)
        # Chart time: seconds since the first frame (the sample clock's anchor).
        t0 = proc.assembler.anchor_ts or 0.0
        out["t"] = [_f(x - t0, 5) for x in s["t"][sl]]
        if proc.kind == "longstator":
            spacing = proc.vehicle.longstator.sensor_spacing_periods
            # Sensor 2 referred to sensor 1 (n1 - n2 = spacing): the phases overlay.
            p1 = 60.0 * s["s1_count"] + s["s1_phase"]
            p2 = 60.0 * (s["s2_count"] + spacing) + s["s2_phase"]
            out["long"] = {
                "s1": [_f(x, 3) for x in p1[sl]],
                "s2": [_f(x, 3) for x in p2[sl]],
                "out": [_f(x, 3) for x in s["phase_unwrapped_deg"][sl]],
                "active": [int(x) for x in s["active"][sl]],
                "latest": {
                    "s1_phase": _f(s["s1_phase"][-1], 3),
                    "s2_phase": _f(s["s2_phase"][-1], 3),
                    "s1_count": int(s["s1_count"][-1]),
                    "s2_count": int(s["s2_count"][-1]),
                    "phase_deg": _f(s["phase_deg"][-1], 3),
                    "count": int(s["count"][-1]),
                    "active": int(s["active"][-1]),
                    "alarm": bool(s["alarm"].any()),
                    "input_missing": bool(s["input_missing"].any()),
                },
            }
        else:
            pts: dict[str, Any] = {}
            for p in proc.codec.sources:
                g = [s[f"point{p}_gap{j}"] for j in range(1, 5)]
                pts[str(p)] = {
                    "latest": [_f(x[-1], 2) for x in g],
                    "series": [[_f(v, 2) for v in x[sl]] for x in g],
                }
            out["points"] = pts
    e = res.events
    if e and len(e.get("t", ())):
        out["events"] = [
            {
                "t": _f(e["t"][k] - (proc.assembler.anchor_ts or 0.0), 4),
                "point": int(e["point"][k]),
                "joint": int(e["joint"][k]),
                "speed_mps": _f(e["speed_mps"][k], 3),
                "position_m": _f(e["position_m"][k], 3),
                "width_mm": _f(e["width_mm"][k], 2),
                "step_mm": _f(e["step_mm"][k], 2),
                "status": str(e["status"][k]),
                "status_code": int(e["status_code"][k]),
            }
            for k in range(len(e["t"]))
        ]
    return out


class DisplayServer:
    """Serve the display while the live pipeline runs (a context manager).

    Parameters
    ----------
    proc
        The live processor whose results are shown (gives the kind, points, clock).
    host
        Address to bind; loopback by default, anything else only when asked for.
    port
        TCP port; 0 picks a free one (see :attr:`url`).

    Examples
    --------
    >>> from maglev_spd.config import LineConfig, VehicleConfig
    >>> from maglev_spd.io.can import FrameCodec
    >>> proc = LiveProcessor(FrameCodec.for_longstator(), VehicleConfig(), LineConfig())
    >>> with DisplayServer(proc, port=0) as server:
    ...     server.url.startswith("http://127.0.0.1:")
    True
    """

    def __init__(self, proc: LiveProcessor, host: str = "127.0.0.1", port: int = 8765) -> None:
        if not 0 <= port <= 65535:
            raise InputError(f"--port {port}: allowed 0..65535")
        self.proc = proc
        self.host = host
        self.port = port
        self._lock = threading.Lock()
        self._pending: list[dict[str, Any]] = []
        self._state: dict[str, Any] = {"quiet": False, "connected": True, "counters": {}}
        self._latest: dict[str, Any] = {}
        self._events: list[dict[str, Any]] = []
        self._clients: set[Any] = set()
        self.enabled = threading.Event()
        self.enabled.set()
        self._server: Any = None
        self._thread: threading.Thread | None = None
        self._frame_ts = 0.0

    @property
    def url(self) -> str:
        """Where the page is served."""
        host = f"[{self.host}]" if ":" in self.host else self.host
        return f"http://{host}:{self.port}/"

    # ------------------------------------------------------------------ sink
    def sink(self, res: LiveResult, state: dict[str, Any]) -> None:
        """Runner sink: queue one step's result for the next broadcast (thread-safe)."""
        summary = summarize_result(res, self.proc)
        with self._lock:
            self._state = {**state, "connected": self.enabled.is_set()}
            self._frame_ts = max(self._frame_ts, res.frame_ts)
            if summary:
                self._pending.append(summary)

    def _drain(self) -> dict[str, Any]:
        with self._lock:
            parts, self._pending = self._pending, []
            state = dict(self._state)
            state["connected"] = self.enabled.is_set()
            frame_ts = self._frame_ts
        msg: dict[str, Any] = {
            "type": "update",
            "kind": self.proc.kind,
            "state": state,
            "frame_ts": frame_ts,
            "server_ts": time.time(),
            "t": [],
        }
        events: list[dict[str, Any]] = []
        for p in parts:
            msg["t"] += p.get("t", [])
            events += p.get("events", [])
            if "long" in p:
                lg = msg.setdefault("long", {"s1": [], "s2": [], "out": [], "active": []})
                for k in ("s1", "s2", "out", "active"):
                    lg[k] += p["long"][k]
                lg["latest"] = p["long"]["latest"]
            if "points" in p:
                pts = msg.setdefault("points", {})
                for key, val in p["points"].items():
                    cur = pts.setdefault(key, {"series": [[], [], [], []]})
                    for j in range(4):
                        cur["series"][j] += val["series"][j]
                    cur["latest"] = val["latest"]
        msg["events"] = events
        self._events = (self._events + events)[-200:]
        if "long" in msg:
            self._latest["long"] = msg["long"]["latest"]
        if "points" in msg:
            lp = self._latest.setdefault("points", {})
            for key, val in msg["points"].items():
                lp[key] = val["latest"]
        return msg

    # ------------------------------------------------------------------ app
    def _app(self) -> Any:
        from starlette.applications import Starlette
        from starlette.responses import FileResponse
        from starlette.routing import Mount, Route, WebSocketRoute
        from starlette.staticfiles import StaticFiles
        from starlette.websockets import WebSocket, WebSocketDisconnect

        async def index(request: Any) -> Any:
            return FileResponse(STATIC_DIR / "index.html")

        async def ws(websocket: WebSocket) -> None:
            await websocket.accept()
            hello = {
                "type": "hello",
                "kind": self.proc.kind,
                "state": self._state,
                "latest": self._latest,
                "events": self._events,
                "points": list(self.proc.codec.sources),
                "update_period_s": UPDATE_PERIOD_S,
            }
            # No await between the snapshot and joining the broadcast: no update is missed.
            self._clients.add(websocket)
            await websocket.send_text(json.dumps(hello))
            try:
                while True:
                    cmd = json.loads(await websocket.receive_text())
                    if cmd.get("cmd") == "disconnect":
                        self.enabled.clear()
                    elif cmd.get("cmd") == "connect":
                        self.enabled.set()
            except (WebSocketDisconnect, json.JSONDecodeError, RuntimeError):
                pass
            finally:
                self._clients.discard(websocket)

        async def broadcast() -> None:
            while True:
                await asyncio.sleep(UPDATE_PERIOD_S)
                if not self._clients:
                    self._drain()
                    continue
                text = json.dumps(self._drain())
                for client in list(self._clients):
                    try:
                        await client.send_text(text)
                    except Exception:
                        self._clients.discard(client)

        @contextlib.asynccontextmanager
        async def lifespan(app: Any) -> Any:
            task = asyncio.create_task(broadcast())
            yield
            task.cancel()

        return Starlette(
            routes=[
                Route("/", index),
                WebSocketRoute("/ws", ws),
                Mount("/static", StaticFiles(directory=str(STATIC_DIR)), name="static"),
            ],
            lifespan=lifespan,
        )

    def __enter__(self) -> DisplayServer:
        import uvicorn

        family = socket.AF_INET6 if ":" in self.host else socket.AF_INET
        sock = socket.socket(family, socket.SOCK_STREAM)
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            sock.bind((self.host, self.port))
        except OSError as exc:
            sock.close()
            raise InputError(
                f"--host {self.host} --port {self.port}: cannot bind ({exc})"
            ) from None
        self.port = sock.getsockname()[1]
        config = uvicorn.Config(
            self._app(),
            log_level="warning",
            lifespan="on",
            ws="websockets-sansio" if _has_sansio() else "websockets",
        )
        self._server = uvicorn.Server(config)
        self._thread = threading.Thread(
            target=self._server.run,
            kwargs={"sockets": [sock]},
            name="maglev-spd-display",
            daemon=True,
        )
        self._thread.start()
        deadline = time.monotonic() + 10
        while not self._server.started and time.monotonic() < deadline:
            time.sleep(0.01)
        self._sock = sock
        return self

    def __exit__(self, *exc: object) -> None:
        if self._server is not None:
            self._server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout=5)
        self._sock.close()


def _has_sansio() -> bool:
    try:
        import uvicorn.protocols.websockets.websockets_sansio_impl  # noqa: F401
    except ImportError:
        return False
    return True
