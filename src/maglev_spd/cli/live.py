"""Live subcommands: ``replay`` (recording → CAN frames) and ``live`` (frames → results).

Importing this module registers the commands on :data:`maglev_spd.cli.root.app`.
"""

from __future__ import annotations

import contextlib
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Annotated, Any

import typer

from maglev_spd.cli.root import (
    acknowledge_interrupt,
    app,
    console,
    deprecated_option,
    err_console,
    number_check,
)
from maglev_spd.errors import InputError, RecordingError
from maglev_spd.outputs import check_outputs

__all__ = ["codec_for_recording", "drop_plan", "parse_points"]

BUS_HELP = (
    "python-can bus as INTERFACE:CHANNEL, e.g. socketcan:can0, or udp_multicast:239.74.163.2 "
    "to connect two shells on one machine (virtual:NAME connects only within one process)."
)
#: what to use instead of a virtual bus between two processes
ACROSS_PROCESSES = "udp_multicast:239.74.163.2 (extra 'live')"


def is_virtual_bus(spec: str | None) -> bool:
    """``virtual:NAME`` buses connect only within one process."""
    return spec is not None and spec.split(":", 1)[0].strip().lower() == "virtual"


def parse_points(spec: str | None) -> list[int] | None:
    """``"1,2,5"`` → ``[1, 2, 5]``; ``None``/``""`` → ``None``."""
    if not spec:
        return None
    try:
        pts = [int(p) for p in spec.split(",") if p.strip()]
    except ValueError:
        raise InputError(f"--points {spec!r}: expected comma-separated point numbers") from None
    if not pts or min(pts) < 1:
        raise InputError(f"--points {spec!r}: point numbers start at 1")
    return pts


def codec_for_recording(
    rec: Any, points: list[int] | None = None, count_modulus: int | None = None
) -> Any:
    """The frame codec that carries a recording's channels (a long-stator recording's
    counts checked against ``count_modulus``, default the vehicle default's)."""
    from maglev_spd.io.can import FrameCodec
    from maglev_spd.recording import check_longstator, shortstator_channels

    if rec.kind == "longstator":
        if count_modulus is None:
            check_longstator(rec)
        else:
            check_longstator(rec, count_modulus)
        return FrameCodec.for_longstator()
    chans = shortstator_channels(rec)
    if not chans:
        raise RecordingError(
            "neither long-stator channels nor point{p}_gap{j} found", path=rec.path
        )
    have = sorted(chans)
    pts = points or have
    missing = [p for p in pts if p not in chans]
    if missing:
        raise RecordingError(
            f"--points: point {missing[0]} not in the recording (has {have})", path=rec.path
        )
    return FrameCodec.for_shortstator(pts)


def drop_plan(
    n_samples: int, sources: tuple[int, ...], fraction: float, seed: int
) -> set[tuple[int, int]]:
    """Seeded ``(sample, source)`` pairs to drop on purpose (a fraction of all frames)."""
    import numpy as np

    if not 0.0 <= fraction < 1.0:
        raise InputError(f"--drop-fraction {fraction}: allowed 0 <= x < 1")
    if fraction == 0:
        return set()
    rng = np.random.default_rng(seed)
    mask = rng.random((n_samples, len(sources))) < fraction
    return {(int(k), sources[int(i)]) for k, i in zip(*np.nonzero(mask), strict=True)}


@app.command()
def replay(
    recording: Annotated[Path, typer.Argument(help="Recording (.parquet/.csv/.mf4).")],
    bus: Annotated[str | None, typer.Option(help=BUS_HELP)] = None,
    log: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--out",
            "--log",
            help="Write the frames to this .blf/.asc log instead of a bus (timestamps = "
            "recording t [s]).",
        ),
    ] = None,
    rate: Annotated[
        float,
        typer.Option(
            help="Time scale of the sending: 1 = original timing, 2 = twice as fast, 0 = as "
            "fast as possible.",
            callback=number_check("--rate", ge=0),
        ),
    ] = 1.0,
    points: Annotated[
        str | None,
        typer.Option(
            help="Short-stator levitation points to send, e.g. 1,2 (default: all in the recording)."
        ),
    ] = None,
    drop_fraction: Annotated[
        float,
        typer.Option(
            help="Leave out this fraction of frames (seeded; to test loss detection).",
            callback=number_check("--drop-fraction", ge=0, lt=1),
        ),
    ] = 0.0,
    seed: Annotated[
        int,
        typer.Option(help="Seed of --drop-fraction (>= 0).", callback=number_check("--seed", ge=0)),
    ] = 0,
    vehicle: Annotated[
        Path | None,
        typer.Option(help="vehicle.toml (overrides the recording's embedded one)."),
    ] = None,
    speed: Annotated[
        float | None,
        typer.Option("--speed", hidden=True, callback=number_check("--speed", ge=0)),
    ] = None,
) -> None:
    """Send a recording's samples as CAN frames at their original timing (or log them).

    Example: maglev-spd replay rec.parquet -o rec.blf
    """
    from maglev_spd.config import recording_configs
    from maglev_spd.io.can import open_bus, recording_frames, send_paced, write_log
    from maglev_spd.recording import read_recording

    rate = deprecated_option("--speed", "--rate", speed, rate)
    if (bus is None) == (log is None):
        raise InputError("give exactly one of --bus INTERFACE:CHANNEL or -o/--out FILE.blf|.asc")
    check_outputs([log], [recording, vehicle])
    rec = read_recording(recording)
    v, _ = recording_configs(rec, vehicle, None)
    codec = codec_for_recording(rec, parse_points(points), v.longstator.count_modulus)
    drop = drop_plan(len(rec), codec.sources, drop_fraction, seed)
    frames = recording_frames(rec.columns, codec, drop)
    if log is not None:
        n = write_log(frames, log)
        console.print(f"wrote {n} frames to {log}")
        return
    assert bus is not None
    if is_virtual_bus(bus):
        raise InputError(
            f"--bus {bus!r}: a virtual bus connects only within one process, so frames sent "
            f"from this command reach nobody (not a `live` in another shell); use "
            f"{ACROSS_PROCESSES}, a real interface, or -o FILE.blf"
        )
    with open_bus(bus) as b:
        n = send_paced(b, frames, rate)
    console.print(f"sent {n} frames on {bus} ({len(drop)} dropped on purpose)")


@contextlib.contextmanager
def _maybe_display(web: bool, host: str, port: int, proc: Any) -> Iterator[Any]:
    if not web:
        yield None
        return
    from maglev_spd.live.web import DisplayServer

    with DisplayServer(proc, host=host, port=port) as server:
        console.print(f"display on {server.url}")
        yield server


def _keep_display(server: Any, duration_s: float | None) -> None:
    """After a log is processed: keep the display up ``duration_s`` seconds, or until
    Ctrl-C when none is given (the page shows the whole run meanwhile)."""
    if duration_s:
        threading.Event().wait(duration_s)
        return
    console.print(f"log processed; the display stays up on {server.url} until Ctrl-C")
    try:
        while True:
            threading.Event().wait(3600.0)
    except KeyboardInterrupt:
        acknowledge_interrupt()


@app.command()
def live(
    bus: Annotated[str | None, typer.Option(help=BUS_HELP)] = None,
    log: Annotated[
        Path | None, typer.Option(help="Read frames from a .blf/.asc log instead of a bus.")
    ] = None,
    kind: Annotated[str, typer.Option(help="longstator or shortstator.")] = "longstator",
    points: Annotated[
        str | None,
        typer.Option(
            help="Short-stator points on the bus, e.g. 1,2 (default: all of the vehicle's)."
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--out",
            help="Write the results (switching result or joint events) to this table.",
        ),
    ] = None,
    block_s: Annotated[
        float,
        typer.Option(
            help="Block length fed to the stages [s], 0.001-1 (10-20 ms live).",
            callback=number_check("--block-s", ge=0.001, le=1, unit="s"),
        ),
    ] = 0.01,
    duration_s: Annotated[
        float | None,
        typer.Option(
            help="Stop after this many seconds [s] (with --log --web: keep the display up "
            "this long after the log ends; default there: until Ctrl-C).",
            callback=number_check("--duration-s", gt=0, unit="s"),
        ),
    ] = None,
    idle_exit: Annotated[
        float | None,
        typer.Option(
            help="Stop after the bus was quiet this long [s].",
            callback=number_check("--idle-exit", gt=0, unit="s"),
        ),
    ] = None,
    web: Annotated[bool, typer.Option(help="Serve the display (paper B Fig. 9).")] = False,
    host: Annotated[
        str, typer.Option(help="Display address; loopback unless given.")
    ] = "127.0.0.1",
    port: Annotated[
        int,
        typer.Option(
            help="Display port (0 = any free port).",
            callback=number_check("--port", ge=0, le=65535),
        ),
    ] = 8765,
    vehicle: Annotated[Path | None, typer.Option(help="vehicle.toml.")] = None,
    line: Annotated[Path | None, typer.Option(help="line.toml.")] = None,
    joint_map: Annotated[
        Path | None,
        typer.Option(help="Short-stator: the line's joint table; joints are matched to it."),
    ] = None,
    initial_position_m: Annotated[
        float | None,
        typer.Option(
            help="Short-stator train reference position at the first sample [m]. Default: "
            "with --joint-map unknown (found on the map), without 0 (positions from the "
            "first sample).",
            callback=number_check("--initial-position-m", unit="m"),
            show_default=False,
        ),
    ] = None,
    block_ms: Annotated[
        float | None,
        typer.Option(
            "--block-ms", hidden=True, callback=number_check("--block-ms", ge=1, le=1000, unit="ms")
        ),
    ] = None,
    duration: Annotated[
        float | None,
        typer.Option("--duration", hidden=True, callback=number_check("--duration", gt=0)),
    ] = None,
    initial_position: Annotated[
        float | None,
        typer.Option(
            "--initial-position", hidden=True, callback=number_check("--initial-position")
        ),
    ] = None,
) -> None:
    """Decode sensor frames, run the streaming stages in blocks, transmit result frames.

    Example: maglev-spd live --log rec.blf -o result.parquet
    """
    import numpy as np

    from maglev_spd.config import LineConfig, VehicleConfig, load_line, load_vehicle
    from maglev_spd.io.can import FrameCodec, load_database, open_bus, read_log
    from maglev_spd.live.pipeline import LiveProcessor
    from maglev_spd.live.runner import ResultEncoder, run_bus, run_log

    block_s = deprecated_option(
        "--block-ms", "--block-s", None if block_ms is None else block_ms * 1e-3, block_s
    )
    duration_s = deprecated_option("--duration", "--duration-s", duration, duration_s)
    initial_position_m = deprecated_option(
        "--initial-position", "--initial-position-m", initial_position, initial_position_m
    )
    if (bus is None) == (log is None):
        raise InputError("give exactly one of --bus INTERFACE:CHANNEL or --log FILE.blf|.asc")
    if kind not in ("longstator", "shortstator"):
        raise InputError(f"--kind {kind!r}: choose longstator or shortstator")
    check_outputs([out], [log, vehicle, line, joint_map])
    v = load_vehicle(vehicle) if vehicle else VehicleConfig()
    ln = load_line(line) if line else LineConfig()
    jm = None
    if joint_map is not None:
        from maglev_spd.shortstator.joint_table import read_joint_table

        jm = read_joint_table(joint_map)
    db = load_database()
    if kind == "longstator":
        codec = FrameCodec.for_longstator(db)
    else:
        pts = parse_points(points) or list(range(1, len(v.levitation_points) + 1))
        codec = FrameCodec.for_shortstator(pts, db)
    from maglev_spd.shortstator.start import resolve_initial_position_m

    proc = LiveProcessor(
        codec,
        v,
        ln,
        block_s=block_s,
        initial_position_m=resolve_initial_position_m(initial_position_m, jm),
        joint_map=jm,
    )
    truncated: list[str] = []
    junk: list[str] = []  # ASC lines skipped as not understood
    with _maybe_display(web, host, port, proc) as server:
        sinks = [server.sink] if server is not None else []
        if log is not None:
            result = run_log(read_log(log, truncated.append, junk.append), proc, sinks=sinks)
            if server is not None:
                _keep_display(server, duration_s)
        else:
            assert bus is not None
            if is_virtual_bus(bus):
                console.print(
                    f"note: {bus} is an in-process bus: a `replay` in another shell cannot "
                    f"reach it; use --bus {ACROSS_PROCESSES}",
                    highlight=False,
                )
            with open_bus(bus) as b:
                try:
                    result = run_bus(
                        b,
                        proc,
                        encoder=ResultEncoder(db),
                        out_bus=b,
                        sinks=sinks,
                        duration_s=duration_s,
                        idle_exit_s=idle_exit,
                        enabled=server.enabled if server is not None else None,
                    )
                except KeyboardInterrupt:
                    # Ctrl-C is how a user stops a live run: finish and write the results.
                    acknowledge_interrupt()
                    result = proc.finish()
    c = proc.counters
    console.print(
        f"samples {c.samples_processed}, frames {c.frames_received}, lost "
        f"{c.frames_lost}, reordered {c.frames_reordered}, late {c.frames_late}, "
        f"duplicate {c.frames_duplicate}, filled samples {c.samples_filled}, "
        f"resyncs {c.resyncs}, sender stalls {c.sender_stalls}, "
        f"clock conflicts {c.clock_conflicts}"
    )
    empty = not (result.samples if kind == "longstator" else result.events)
    if out is not None and empty and truncated:
        raise RecordingError(f"{truncated[0]}; no sensor frame before the cut")
    for why in truncated:
        err_console.print(
            f"[bold yellow]WARNING[/]: {why}: processed up to the cut",
            highlight=False,
            soft_wrap=True,
        )
    for why in junk:
        err_console.print(
            f"[bold yellow]WARNING[/]: {why}: their frames are missing from the results",
            highlight=False,
            soft_wrap=True,
        )
    if out is not None:
        from maglev_spd.recording import write_table

        if empty:
            hint = (
                f"; {bus} is an in-process bus: use {ACROSS_PROCESSES} between two shells"
                if is_virtual_bus(bus)
                else ""
            )
            raise RecordingError(
                f"no results to write (no sensor frames received{hint})", path=str(out)
            )
        table = (
            result.samples
            if kind == "longstator"
            else {
                k: (np.asarray(val).astype(str) if np.asarray(val).dtype == object else val)
                for k, val in result.events.items()
            }
        )
        if kind == "longstator":
            table = {
                k: table[k]
                for k in (
                    "t",
                    "phase_deg",
                    "count",
                    "phase_unwrapped_deg",
                    "active",
                    "alarm",
                    "input_missing",
                    "resync",
                )
            }
        if not table or not len(next(iter(table.values()))):
            raise RecordingError("no results to write (no sensor frames received)", path=str(out))
        if log is not None:  # every row says whether the log it comes from is incomplete
            rows = len(next(iter(table.values())))
            table = {**table, "log_incomplete": np.full(rows, bool(truncated or junk))}
        write_table(table, out)
        console.print(f"wrote {out}")
