"""Run a :class:`~maglev_spd.live.pipeline.LiveProcessor` on a bus or a log; send results.

Results go out as DBC frames (``SwitchResult`` per long-stator sample, ``JointResultA/B``
per joint event, ``LiveStatus`` every 100 ms and on every change of bus state) and to any
number of sinks (the web display, a recorder for ``--out``).
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maglev_spd.io.can import SEQ_MODULUS
from maglev_spd.live.pipeline import LiveProcessor, LiveResult, merge_results

__all__ = ["ResultEncoder", "ResultRecorder", "run_bus", "run_log"]

Sink = Callable[[LiveResult, dict[str, Any]], None]


class ResultEncoder:
    """Encode results and counters as the DBC's result frames (cantools only)."""

    def __init__(self, db: Any) -> None:
        import can

        self._can = can
        self._switch = db.get_message_by_name("SwitchResult")
        self._joint_a = db.get_message_by_name("JointResultA")
        self._joint_b = db.get_message_by_name("JointResultB")
        self._status = db.get_message_by_name("LiveStatus")
        self._seq_switch = 0
        self._seq_joint = 0

    def _msg(self, m: Any, data: dict[str, Any]) -> Any:
        return self._can.Message(
            arbitration_id=m.frame_id,
            is_extended_id=False,
            data=m.encode(data, strict=False),
            timestamp=time.time(),
        )

    def frames(self, res: LiveResult) -> list[Any]:
        """Result frames of one step."""
        out = []
        s = res.samples
        if "phase_deg" in s:
            for k in range(len(s["t"])):
                out.append(
                    self._msg(
                        self._switch,
                        {
                            "phase_deg": min(float(s["phase_deg"][k]), 59.999),
                            "count": int(s["count"][k]),
                            "active": int(s["active"][k]),
                            "alarm": int(s["alarm"][k]),
                            "input_missing": int(s["input_missing"][k]),
                            "resync": int(s["resync"][k]),
                            "seq": self._seq_switch,
                        },
                    )
                )
                self._seq_switch = (self._seq_switch + 1) % SEQ_MODULUS
        e = res.events
        for k in range(len(e.get("t", ()))):
            seq = self._seq_joint
            self._seq_joint = (seq + 1) % SEQ_MODULUS
            out.append(
                self._msg(
                    self._joint_a,
                    {
                        "point": int(e["point"][k]),
                        "joint": int(e["joint"][k]) % 65536,
                        "speed_mps": _finite(e["speed_mps"][k]),
                        "status": int(e["status_code"][k]),
                        "seq": seq,
                    },
                )
            )
            out.append(
                self._msg(
                    self._joint_b,
                    {
                        "point": int(e["point"][k]),
                        "position_m": _finite(e["position_m"][k]),
                        "width_mm": _finite(e["width_mm"][k]),
                        "step_mm": _finite(e["step_mm"][k]),
                        "seq": seq % 16,
                    },
                )
            )
        return out

    def status(self, counters: dict[str, int], quiet: bool) -> Any:
        """The ``LiveStatus`` frame."""
        return self._msg(
            self._status,
            {
                "frames_lost": min(max(counters["frames_lost"], 0), 65535),
                "frames_reordered": min(counters["frames_reordered"], 65535),
                "frames_late": min(counters["frames_late"], 65535),
                "resyncs": min(counters["resyncs"], 255),
                "bus_quiet": int(quiet),
            },
        )


def _finite(x: Any) -> float:
    v = float(x)
    return v if np.isfinite(v) else 0.0


@dataclass
class ResultRecorder:
    """Sink that keeps every result (for ``--out`` and tests)."""

    parts: list[LiveResult] = field(default_factory=list)

    def __call__(self, res: LiveResult, state: dict[str, Any]) -> None:
        """Keep one step's result."""
        self.parts.append(res)

    def merged(self) -> LiveResult:
        """All results concatenated."""
        return merge_results(self.parts)


def _emit(
    results: Sequence[LiveResult],
    proc: LiveProcessor,
    encoder: ResultEncoder | None,
    out_bus: Any,
    sinks: Sequence[Sink],
    state: dict[str, Any],
) -> None:
    for res in results:
        if encoder is not None and out_bus is not None:
            for f in encoder.frames(res):
                out_bus.send(f)
        for sink in sinks:
            sink(res, state)


def run_log(
    frames: Iterable[Any],
    proc: LiveProcessor,
    *,
    encoder: ResultEncoder | None = None,
    out_bus: Any = None,
    sinks: Sequence[Sink] = (),
) -> LiveResult:
    """Feed a log's frames in file order; returns everything produced."""
    rec = ResultRecorder()
    allsinks: list[Sink] = [rec, *sinks]
    state = {"quiet": False, "connected": True, "counters": proc.counters.as_dict()}
    for i, f in enumerate(frames):
        proc.feed(f)
        if i % 64 == 63:
            state["counters"] = proc.counters.as_dict()
            _emit(proc.step(), proc, encoder, out_bus, allsinks, state)
    state["counters"] = proc.counters.as_dict()
    _emit([proc.finish()], proc, encoder, out_bus, allsinks, state)
    return rec.merged()


def run_bus(
    bus: Any,
    proc: LiveProcessor,
    *,
    encoder: ResultEncoder | None = None,
    out_bus: Any = None,
    sinks: Sequence[Sink] = (),
    stop: threading.Event | None = None,
    duration_s: float | None = None,
    idle_exit_s: float | None = None,
    quiet_s: float = 0.25,
    status_period_s: float = 0.1,
    enabled: threading.Event | None = None,
) -> LiveResult:
    """Receive from ``bus`` until ``stop`` is set, ``duration_s`` passed or idle too long.

    The bus is *quiet* after ``quiet_s`` without a sensor frame: everything pending is then
    processed (a late frame never stalls the output) and the state goes to every sink and
    into ``LiveStatus``; the first frame afterwards brings it back.
    """
    stop = stop or threading.Event()
    rec = ResultRecorder()
    allsinks: list[Sink] = [rec, *sinks]
    t_start = last_rx = time.monotonic()
    last_status = 0.0
    quiet = False
    state: dict[str, Any] = {"quiet": False, "connected": True, "counters": proc.counters.as_dict()}
    while not stop.is_set():
        msg = bus.recv(timeout=0.002)
        got = 0
        if enabled is not None and not enabled.is_set():
            while msg is not None:
                msg = bus.recv(timeout=0)
            state["connected"] = False
        else:
            state["connected"] = True
        while msg is not None:
            proc.feed(msg)
            got += 1
            if got >= 512:
                break
            msg = bus.recv(timeout=0)
        now = time.monotonic()
        if got:
            last_rx = now
        now_quiet = now - last_rx > quiet_s
        state["counters"] = proc.counters.as_dict()
        if now_quiet != quiet:
            quiet = now_quiet
            state["quiet"] = quiet
            if encoder is not None and out_bus is not None:
                out_bus.send(encoder.status(state["counters"], quiet))
            _emit(
                [LiveResult(frame_ts=proc.assembler.last_frame_ts)],
                proc,
                encoder,
                None,
                allsinks,
                state,
            )
        results = proc.step(quiet=now_quiet)
        if results:
            _emit(results, proc, encoder, out_bus, allsinks, state)
        if encoder is not None and out_bus is not None and now - last_status > status_period_s:
            last_status = now
            out_bus.send(encoder.status(state["counters"], quiet))
        if duration_s is not None and now - t_start > duration_s:
            break
        if idle_exit_s is not None and now - last_rx > idle_exit_s:
            break
    state["counters"] = proc.counters.as_dict()
    _emit([proc.finish()], proc, encoder, out_bus, allsinks, state)
    return rec.merged()
