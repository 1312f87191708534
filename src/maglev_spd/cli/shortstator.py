"""Short-stator subcommands: ``simulate shortstator``, ``gaps``, ``fuse``,
``evaluate-gaps``, ``report-gaps``.

Importing this module registers the commands on :data:`maglev_spd.cli.root.app`; the
library functions they call are in :mod:`maglev_spd.shortstator.run`.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Annotated, Any

import typer

from maglev_spd.cli.root import (
    app,
    console,
    deprecated_option,
    number_check,
    simulate_app,
)
from maglev_spd.errors import InputError, RecordingError
from maglev_spd.outputs import check_outputs, write_text


def parse_fault(spec: str) -> Any:
    """``POINT:PROBE:KIND[:ONSET_S[:max]]`` → :class:`ProbeFault` (e.g. ``1:2:dead:0.5``)."""
    from maglev_spd.simulation.shortstator import FAULT_KINDS, ProbeFault

    parts = spec.split(":")
    if len(parts) < 3 or parts[2] not in FAULT_KINDS:
        raise InputError(
            f"--fault {spec!r}: expected POINT:PROBE:KIND[:ONSET_S[:max]] with "
            f"KIND in {', '.join(FAULT_KINDS)}"
        )
    try:
        point, probe = int(parts[0]), int(parts[1])
        onset = float(parts[3]) if len(parts) > 3 else 0.0
    except ValueError:
        raise InputError(
            f"--fault {spec!r}: POINT, PROBE must be integers, ONSET_S a number"
        ) from None
    value = parts[4] if len(parts) > 4 else "zero"
    if value not in ("zero", "max"):
        raise InputError(f"--fault {spec!r}: last field must be 'zero' or 'max'")
    return ProbeFault(point, probe, parts[2], onset, value)  # type: ignore[arg-type]


def print_holes(holes: list[Any]) -> None:
    """The summary's line on the holes in ``t`` (:func:`maglev_spd.holes.describe_holes`)."""
    from maglev_spd.holes import describe_holes

    text = describe_holes(holes)
    console.print(f"time holes: {text}" if text else "time holes: none", highlight=False)


def report_holes(holes: list[Any], path: Path) -> None:
    """A WARNING on stderr naming the holes in ``t`` (the summary says it too)."""
    from maglev_spd.cli.root import err_console
    from maglev_spd.holes import describe_holes

    text = describe_holes(holes, str(path))
    if text is not None:
        err_console.print(f"[bold yellow]WARNING[/]: {text}", highlight=False, soft_wrap=True)


SpeedOpt = Annotated[
    str,
    typer.Option(
        "--speed-method",
        help="Speed stage: 'lsq' (least squares over all "
        "healthy probes, default) or 'pair' (paper B).",
    ),
]
PositionOpt = Annotated[
    str | None,
    typer.Option(
        "--position-method",
        help="Position stage: 'map' (joint map, "
        "default with --joint-map), 'snap' (panels, missed-joint aware, "
        "default without) or 'panel' (paper B).",
    ),
]
OldSpeedOpt = Annotated[str | None, typer.Option("--speed", hidden=True)]
OldPositionOpt = Annotated[str | None, typer.Option("--position", hidden=True)]
UnknownStartOpt = Annotated[
    bool,
    typer.Option(
        help="Start position unknown: find it by matching joint intervals to --joint-map "
        "(the default with --joint-map and no --initial-position-m)."
    ),
]
InitialPositionOpt = Annotated[
    float | None,
    typer.Option(
        "--initial-position-m",
        help="Train reference position at the first sample [m]. Default: with --joint-map "
        "unknown, found by matching the joint intervals to the map (events flagged until "
        "then); without a map 0, so position_m is the distance from where the train was at "
        "the first sample. A recording of `simulate shortstator` starts at 60 m.",
        callback=number_check("--initial-position-m", unit="m"),
        show_default=False,
    ),
]
BlockOpt = Annotated[
    float | None,
    typer.Option(
        "--block-s",
        help="Process in blocks of this length [s], as live (default: the whole recording).",
        callback=number_check("--block-s", gt=0, le=3600, unit="s"),
    ),
]
VehicleOpt = Annotated[
    Path | None,
    typer.Option("--vehicle", help="vehicle.toml (default: embedded in the recording)."),
]
LineOpt = Annotated[Path | None, typer.Option("--line", help="line.toml (default: embedded).")]


@simulate_app.command("shortstator")
def simulate_shortstator_cmd(
    out: Annotated[
        Path,
        typer.Option(
            "-o",
            "--out",
            help="Recording to write (.parquet/.csv); its joint table goes to "
            "OUT.joints.<ext> beside it.",
        ),
    ],
    motion: Annotated[
        str,
        typer.Option(
            help="constant, accelerate, brake, stop-and-go, reverse, landed or shuttle (stop and"
            " come back)."
        ),
    ] = "constant",
    speed_kmh: Annotated[
        float,
        typer.Option(
            help="Cruising speed [km/h], 1-100.",
            callback=number_check("--speed-kmh", ge=1, le=100, unit="km/h"),
        ),
    ] = 60.0,
    distance_m: Annotated[
        float,
        typer.Option(
            help="Distance of the cruising phases [m].",
            callback=number_check("--distance-m", gt=0, le=1e6, unit="m"),
        ),
    ] = 300.0,
    line_length_m: Annotated[
        float,
        typer.Option(
            help="Length of the random line [m].",
            callback=number_check("--line-length-m", gt=0, le=1e6, unit="m"),
        ),
    ] = 3000.0,
    points: Annotated[
        str, typer.Option(help="Levitation points to record: 'all' or e.g. '1,2,5'.")
    ] = "all",
    fault: Annotated[
        list[str] | None, typer.Option(help="POINT:PROBE:KIND[:ONSET_S[:max]], repeatable.")
    ] = None,
    joint_map: Annotated[
        Path | None, typer.Option(help="Use this joint table as the line.")
    ] = None,
    seed: Annotated[
        int, typer.Option(help="Random seed >= 0.", callback=number_check("--seed", ge=0))
    ] = 0,
    noise_mm: Annotated[
        float,
        typer.Option(
            help="Reading noise sigma [mm].",
            callback=number_check("--noise-mm", ge=0, le=100, unit="mm"),
        ),
    ] = 0.02,
    probe_gain_spread: Annotated[
        float,
        typer.Option(
            help="Probe gains 1 +- U(s) [-].",
            callback=number_check("--probe-gain-spread", ge=0, lt=1),
        ),
    ] = 0.0,
    spacing_tol_mm: Annotated[
        float,
        typer.Option(
            help="Probe position error sigma [mm].",
            callback=number_check("--spacing-tol-mm", ge=0, le=20, unit="mm"),
        ),
    ] = 0.0,
    missed_fraction: Annotated[
        float,
        typer.Option(
            help="Fraction of joints without a bump.",
            callback=number_check("--missed-fraction", ge=0, le=1),
        ),
    ] = 0.0,
    spurious_per_km: Annotated[
        float,
        typer.Option(
            help="Joint-like rail features per km and side (not in the joint table).",
            callback=number_check("--spurious-per-km", ge=0, le=1000, unit="per km"),
        ),
    ] = 0.0,
    vehicle: VehicleOpt = None,
    line: LineOpt = None,
) -> None:
    """Simulate gap-sensor readings of a short-stator train over rail joints (with truth).

    Example: maglev-spd simulate shortstator -o line.parquet --speed-kmh 60
    """

    from maglev_spd.config import load_line, load_vehicle
    from maglev_spd.shortstator.joint_table import (
        joint_table_path,
        read_joint_table,
        write_joint_table,
    )
    from maglev_spd.simulation.shortstator import ShortStatorBlocks, ShortStatorScenario

    check_outputs([out, joint_table_path(out)], [vehicle, line, joint_map])
    v, ln = load_vehicle(vehicle), load_line(line)
    pts = None
    if points != "all":
        try:
            pts = [int(x) for x in points.split(",") if x.strip()]
        except ValueError:
            raise InputError(
                f"--points {points!r}: expected 'all' or integers like 1,2,5"
            ) from None
    jm = read_joint_table(joint_map) if joint_map is not None else None
    sc = ShortStatorScenario(
        motion=motion,  # type: ignore[arg-type]
        speed_kmh=speed_kmh,
        distance_m=distance_m,
        line_length_m=line_length_m,
        points=pts,
        joint_map=jm,
        faults=tuple(parse_fault(f) for f in fault or []),
        seed=seed,
        noise_mm=noise_mm,
        probe_gain_spread=probe_gain_spread,
        spacing_tol_mm=spacing_tol_mm,
        missed_fraction=missed_fraction,
        spurious_per_km=spurious_per_km,
    )
    # these motions travel at least distance_m from the 60 m start: refuse a run beyond
    # the line before its (long) simulation
    if jm is None and motion in ONE_WAY and 60.0 + distance_m > line_length_m:
        raise InputError(
            f"--line-length-m {line_length_m:g}: the run reaches at least "
            f"{60.0 + distance_m:.1f} m, beyond the end of the line (give a longer line or a "
            "shorter --distance-m)"
        )
    with console.status("simulating"):
        run = ShortStatorBlocks(v, ln, sc)
        reach = run.max_position_m
        if jm is None and reach > line_length_m:
            raise InputError(
                f"--line-length-m {line_length_m:g}: the run reaches {reach:.1f} m, beyond "
                "the end of the line (give a longer line or a shorter --distance-m)"
            )
        jpath = joint_table_path(out)
        rows = run.write(out)
        write_joint_table(run.joints, jpath)
    console.print(
        f"wrote {out} ({rows} samples x {len(run.points)} points, "
        f"{(rows - 1) / run.fs:.2f} s) and {jpath} ({len(run.joints['joint'])} joints)"
    )


#: motions that travel at least ``distance_m`` away from their start
ONE_WAY = ("constant", "reverse", "accelerate", "brake", "stop-and-go")


@app.command("gaps")
def gaps_cmd(
    rec_path: Annotated[Path, typer.Argument(help="Short-stator recording.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Joint events (.parquet/.csv).")],
    initial_position_m: InitialPositionOpt = None,
    initial_speed_mps: Annotated[
        float | None,
        typer.Option(
            help="Speed at the first sample [m/s] (0: standing); default: unknown, the way to "
            "the first joint spans a departure from rest to moving at its speed all along.",
            callback=number_check("--initial-speed-mps", ge=-100, le=100, unit="m/s"),
        ),
    ] = None,
    joint_map: Annotated[
        Path | None, typer.Option(help="Joint table of the line: match joints to it.")
    ] = None,
    block_s: BlockOpt = None,
    speed_method: SpeedOpt = "lsq",
    position_method: PositionOpt = None,
    unknown_start: UnknownStartOpt = False,
    track: Annotated[
        Path | None, typer.Option(help="Also write the fused train track here.")
    ] = None,
    train_check: Annotated[
        bool | None,
        typer.Option(
            "--train-check/--no-train-check",
            help="Check each event's position against the other points' events of the "
            "last second and flag (and withhold the map id of) one more than 0.3 m outside "
            "the travel their two speeds allow at 2.5 m/s². Default: on, off for paper B's "
            "pair + panel chain.",
            show_default=False,
        ),
    ] = None,
    vehicle: VehicleOpt = None,
    line: LineOpt = None,
    speed: OldSpeedOpt = None,
    position: OldPositionOpt = None,
) -> None:
    """Speed, position, joint width and height step at every joint (paper B and beyond).

    Example: maglev-spd gaps line.parquet -o events.parquet --joint-map joints.parquet
    """
    import numpy as np
    from rich.table import Table

    from maglev_spd.recording import write_table
    from maglev_spd.shortstator.pipeline import EVENTS_COLUMNS
    from maglev_spd.shortstator.run import fuse_track, stream_gaps
    from maglev_spd.shortstator.start import resolve_initial_position_m

    speed_method = deprecated_option("--speed", "--speed-method", speed, speed_method)
    position_method = deprecated_option(
        "--position", "--position-method", position, position_method
    )
    check_outputs([out, track], [rec_path, joint_map, vehicle, line])
    x0 = resolve_initial_position_m(initial_position_m, joint_map, unknown_start=unknown_start)
    with console.status("processing"):
        ev, spans, holes, v, lags = stream_gaps(
            rec_path,
            vehicle,
            line,
            joint_map,
            initial_position_m=x0,
            initial_speed_mps=initial_speed_mps,
            block_s=block_s,
            speed=speed_method,
            position=position_method,
            train_check=train_check,
        )
    report_holes(holes, rec_path)
    write_table({k: ev[k] for k in EVENTS_COLUMNS}, out)
    if track is not None:
        write_table(fuse_track(spans, ev, v), track)
        console.print(f"wrote fused track {track}")
    table = Table(title=f"joint events: {out}")
    cols = ("point", "joints", "ok", "degraded", "fault", "median km/h", "last position m")
    for col in (*cols, "probe lags µs"):
        table.add_column(col, justify="right")
    for p in np.unique(ev["point"]):
        s = ev["point"] == p
        st = ev["status"][s].astype(str)
        ok = np.char.startswith(st, "ok")
        bad = np.char.startswith(st, "fault")
        sp = ev["speed_mps"][s]
        med = f"{np.nanmedian(sp) * 3.6:.2f}" if np.isfinite(sp).any() else "-"
        table.add_row(
            str(p),
            str(int(s.sum())),
            str(int(ok.sum())),
            str(int((~ok & ~bad).sum())),
            str(int(bad.sum())),
            med,
            f"{ev['position_m'][s][-1]:.2f}",
            # learned, relative to the probes' mean (ProbeTimingModel)
            " ".join(f"{round(x * 1e6):+d}" for x in lags[p]) if p in lags else "-",
        )
    console.print(table)
    print_holes(holes)
    alarms = np.char.startswith(ev["status"].astype(str), "fault")
    if alarms.any():
        first = int(np.flatnonzero(alarms)[0])
        console.print(
            f"[bold red]ALARM[/]: {int(alarms.sum())} joint events without speed; "
            f"first at t={ev['t'][first]:.3f} s, point {ev['point'][first]}: "
            f"{ev['status'][first]}",
            highlight=False,
        )


@app.command("fuse")
def fuse_cmd(
    rec_path: Annotated[Path, typer.Argument(help="Short-stator recording.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Fused track (.parquet/.csv).")],
    joint_map: Annotated[Path | None, typer.Option(help="Joint table of the line.")] = None,
    initial_position_m: InitialPositionOpt = None,
    rate_hz: Annotated[
        float | None,
        typer.Option(
            help="Output rate [Hz], at most 10 kHz; overrides the vehicle's [fusion] "
            "output_rate_hz.",
            callback=number_check("--rate-hz", gt=0, le=10000, unit="Hz"),
        ),
    ] = None,
    smooth: Annotated[
        bool,
        typer.Option(
            help="Offline: the Rauch–Tung–Striebel smoothed track (uses later events; not "
            "causal) instead of the live filter's."
        ),
    ] = False,
    down_weight_flagged: Annotated[
        bool,
        typer.Option(
            help="Flag the events the per-point stages marked degraded or fault to the "
            "fusion: where its prediction cannot check their position, it counts with "
            "the vehicle's [fusion] flagged_position_std_m more noise (a withheld map "
            "joint may be a panel off)."
        ),
    ] = False,
    unseen_manoeuvre_accel: Annotated[
        float | None,
        typer.Option(
            help="The reported std allows an acceleration step of this std since the last "
            "event, which no event has told of yet (braking that begins between sparse "
            "events) [m/s², >= 0]; 0 gives a tighter, less conservative std that does "
            "not cover such steps. The track itself does not change. Overrides the "
            "vehicle's [fusion] unseen_manoeuvre_accel_std_mps2.",
            callback=number_check("--unseen-manoeuvre-accel", ge=0, unit="m/s²"),
        ),
    ] = None,
    accel_fit_noise_v2: Annotated[
        float | None,
        typer.Option(
            help="How much less the events' own acceleration fits are trusted as the speed "
            "grows: their std is sqrt(0.01² + (k·v²)²) m/s² with this k [1/m, >= 0]. "
            "Probes a little off their configured offsets bend the crossing times like an "
            "acceleration (0.016 per 0.1 mm for four probes 80 mm apart); 0 for a sensor "
            "whose probe offsets are measured exactly. Overrides the vehicle's [fusion] "
            "sigma_event_accel_v2_per_m.",
            callback=number_check("--accel-fit-noise-v2", ge=0, unit="1/m"),
        ),
    ] = None,
    block_s: BlockOpt = None,
    speed_method: SpeedOpt = "lsq",
    position_method: PositionOpt = None,
    unknown_start: UnknownStartOpt = False,
    vehicle: VehicleOpt = None,
    line: LineOpt = None,
    speed: OldSpeedOpt = None,
    position: OldPositionOpt = None,
) -> None:
    """Train-level track: position, speed, acceleration and their std at a fixed rate.

    Example: maglev-spd fuse line.parquet -o track.parquet --joint-map joints.parquet
    """
    import numpy as np

    from maglev_spd.recording import write_table
    from maglev_spd.shortstator.run import fuse_track, stream_gaps
    from maglev_spd.shortstator.start import resolve_initial_position_m

    speed_method = deprecated_option("--speed", "--speed-method", speed, speed_method)
    position_method = deprecated_option(
        "--position", "--position-method", position, position_method
    )
    check_outputs([out], [rec_path, joint_map, vehicle, line])
    x0 = resolve_initial_position_m(initial_position_m, joint_map, unknown_start=unknown_start)
    with console.status("processing"):
        ev, spans, holes, v, _ = stream_gaps(
            rec_path,
            vehicle,
            line,
            joint_map,
            initial_position_m=x0,
            block_s=block_s,
            speed=speed_method,
            position=position_method,
        )
        tr = fuse_track(
            spans,
            ev,
            v,
            rate_hz,
            smooth=smooth,
            down_weight_flagged=down_weight_flagged,
            unseen_manoeuvre_accel_std_mps2=unseen_manoeuvre_accel,
            sigma_event_accel_v2_per_m=accel_fit_noise_v2,
        )
    report_holes(holes, rec_path)
    write_table(tr, out)
    ok = np.isfinite(tr["position_m"])
    console.print(
        f"wrote {out}: {len(tr['t'])} {'smoothed ' if smooth else ''}samples at "
        f"{v.fusion.output_rate_hz if rate_hz is None else rate_hz:g} Hz from "
        f"{len(ev['t'])} joint events ({int(ok.sum())} with a position)"
    )
    print_holes(holes)


def parse_truth_fault(spec: str) -> tuple[int, int, float]:
    """``POINT:PROBE[:ONSET_S]`` → ``(point, probe, onset_s)`` (onset after the first sample
    [s], default 0): a probe the recording's description says is faulty."""
    parts = spec.split(":")
    try:
        if len(parts) not in (2, 3):
            raise ValueError
        return int(parts[0]), int(parts[1]), float(parts[2]) if len(parts) == 3 else 0.0
    except ValueError:
        raise InputError(
            f"--truth-fault {spec!r}: expected POINT:PROBE[:ONSET_S] (integers, onset in s)"
        ) from None


@app.command("evaluate-gaps")
def evaluate_gaps_cmd(
    rec_path: Annotated[Path, typer.Argument(help="Recording with truth columns.")],
    events: Annotated[Path, typer.Argument(help="Joint events written by 'gaps'.")],
    joints: Annotated[
        Path | None,
        typer.Option(
            help="Joint table or surveyed joint map of the line (default: the simulator's "
            "REC.joints.<ext> beside the recording, else an older joints.<ext> there; without "
            "one, the joint metrics are skipped)."
        ),
    ] = None,
    truth_fault: Annotated[
        list[str] | None,
        typer.Option(
            help="POINT:PROBE[:ONSET_S]: this probe is truly faulty from ONSET_S after the "
            "first sample (repeatable); all others count as healthy for the false-fault rate."
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("-o", "--out", "--json", help="Write the metrics as JSON to this file."),
    ] = None,
    vehicle: VehicleOpt = None,
    line: LineOpt = None,
) -> None:
    """Score joint events against truth: recall/precision, speed, position, width, step.

    With the simulator's joint table beside the recording (or ``--joints`` naming one) it
    scores as the suites do; a recording without one (a customer's, another sensor
    model's) is scored from the contract's truth columns alone
    (:func:`~maglev_spd.evaluation.contract_shortstator.evaluate_joint_events_contract`).

    Example: maglev-spd evaluate-gaps line.parquet events.parquet -o metrics.json
    """
    import numpy as np

    from maglev_spd.config import recording_configs
    from maglev_spd.evaluation.contract_shortstator import evaluate_joint_events_contract
    from maglev_spd.evaluation.shortstator import evaluate_gaps
    from maglev_spd.recording import Recording, shortstator_channels
    from maglev_spd.shortstator.joint_table import find_joint_table, read_joint_table
    from maglev_spd.shortstator.run import read_events
    from maglev_spd.streaming import read_columns

    beside = find_joint_table(rec_path)
    check_outputs([out], [rec_path, events, joints, beside, vehicle, line])
    # only the three truth columns the scores use, not the gap channels
    rec, names = read_columns(rec_path, ["t", "truth_position_m", "truth_speed_mps"])
    v, _ = recording_configs(rec, vehicle, line)
    pts = sorted(shortstator_channels(Recording({c: np.zeros(0) for c in names})))
    faults = [parse_truth_fault(f) for f in truth_fault or []]
    ev = read_events(events)
    table_path = joints if joints is not None else beside
    if table_path is None:
        m = evaluate_joint_events_contract(ev, rec.columns, v, None, faults, points=pts)
        _print_contract_metrics(m)
    else:
        jt = read_joint_table(table_path)
        m = evaluate_gaps(ev, rec.columns, jt, v, points=pts)
        m["contract"] = evaluate_joint_events_contract(ev, rec.columns, v, jt, faults, pts)
        _print_metrics(m)
        _print_contract_metrics(m["contract"])
    if out is not None:
        write_text(out, json.dumps(m, indent=2))


def _print_contract_metrics(m: dict[str, Any]) -> None:
    from rich.table import Table

    table = Table(title="short-stator evaluation (contract truth)")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for band, s in m["speed_err_kmh"].items():
        table.add_row(
            f"|speed err| {band} km/h",
            f"p50 {s['p50']:.3g}, p99 {s['p99']:.3g}, max {s['max']:.3g} (n {s['n']})",
        )
    s = m["position_err_m"]
    table.add_row(
        "|position err| [m]", f"p50 {s['p50']:.3g}, p99 {s['p99']:.3g}, max {s['max']:.3g}"
    )
    for k in ("events", "expected_joints", "recall", "precision", "wrong_names"):
        table.add_row(k, f"{m[k]:.4g}" if isinstance(m[k], float) else str(m[k]))
    table.add_row(
        "false fault marks",
        f"{m['false_fault_marks']} of {m['healthy_crossings']} healthy probe-crossings "
        f"({m['false_fault_rate']:.3%}); false alarms {m['false_alarms']}",
    )
    console.print(table)


def _print_metrics(m: dict[str, Any]) -> None:
    from rich.table import Table

    table = Table(title="short-stator evaluation")
    table.add_column("metric")
    table.add_column("value", justify="right")
    for k in (
        "events",
        "expected_joints",
        "recall",
        "precision",
        "status_ok",
        "status_degraded",
        "status_fault",
    ):
        table.add_row(k, f"{m[k]:.4g}" if isinstance(m[k], float) else str(m[k]))
    for k, unit in (
        ("speed_err_kmh", "km/h"),
        ("speed_err_pct", "%"),
        ("position_err_m", "m"),
        ("width_err_mm", "mm"),
        ("step_err_mm", "mm"),
    ):
        s = m[k]
        extra = f", final {s['final']:.3g}" if "final" in s else ""
        table.add_row(
            f"|{k}| [{unit}]",
            f"median {s['median']:.3g}, p99 {s['p99']:.3g}, max {s['max']:.3g}{extra}",
        )
    console.print(table)


@app.command("report-gaps")
def report_gaps_cmd(
    rec_path: Annotated[Path, typer.Argument(help="Recording.")],
    events: Annotated[Path, typer.Argument(help="Joint events written by 'gaps'.")],
    out: Annotated[Path, typer.Option("-o", "--out", help="Directory for the figures.")],
    point: Annotated[
        int,
        typer.Option(help="Levitation point to show.", callback=number_check("--point", ge=1)),
    ] = 1,
    vehicle: VehicleOpt = None,
    window: Annotated[
        str | None,
        typer.Option("--window", help="T0:T1: show this window [s since the first sample]."),
    ] = None,
) -> None:
    """Figures like paper B's Figs. 2, 5, 6 (probes over a joint, speed, position).

    Time in seconds since the recording's first sample; without truth columns in the
    recording each figure says so in the panel where the error would be.

    Example: maglev-spd report-gaps line.parquet events.parquet -o figures/ --window 1:3
    """
    from maglev_spd.config import recording_configs
    from maglev_spd.evaluation.figure_window import parse_window_s
    from maglev_spd.evaluation.figures_shortstator import write_gap_figures
    from maglev_spd.recording import read_recording, shortstator_channels
    from maglev_spd.shortstator.run import read_events

    span_s = parse_window_s(window)
    check_outputs([], [rec_path, events, vehicle], out_dirs=[out])
    rec = read_recording(rec_path)
    v, _ = recording_configs(rec, vehicle, None)
    have = sorted(shortstator_channels(rec))
    if point not in have:
        raise RecordingError(
            f"--point {point}: no gap channels point{point}_gap{{j}} (points: "
            f"{', '.join(map(str, have)) or 'none'})",
            path=rec.path,
        )
    ev = read_events(events)
    paths = write_gap_figures(rec.columns, ev, out, point=point, vehicle=v, span_s=span_s)
    console.print("wrote " + ", ".join(str(p) for p in paths))
