"""Long-stator subcommands: ``simulate longstator``, ``switch``, ``evaluate``, ``report``."""

from __future__ import annotations

import json
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from maglev_spd.cli.root import (
    app,
    console,
    deprecated_option,
    err_console,
    number_check,
    simulate_app,
)
from maglev_spd.errors import ConfigError, RecordingError
from maglev_spd.outputs import check_outputs, write_text

if TYPE_CHECKING:
    import numpy as np
    from rich.progress import Progress
    from rich.table import Table

    from maglev_spd.config import VehicleConfig
    from maglev_spd.recording import Recording

ALGORITHM_HELP = (
    "Paper A's switcher with the decision statistic 'prediction' (§3, NLMS error, 0-sample "
    "delay), 'full' (§4, wavelet denoising + prediction, 4 samples = 2 ms) or 'simplified' "
    "(§5, multiscale product, 2 samples = 1 ms); or 'voting' (two sensors + motion "
    "prediction, masks a distortion at its first sample). Default: the config's "
    "switching.algorithm (voting)."
)


def events_path(out: Path) -> Path:
    """Where the events table of a switching result lives: ``OUT.events.<suffix>``."""
    return out.with_name(out.stem + ".events" + out.suffix)


def progress_bar() -> Progress:
    """The progress bar used by long commands."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    return Progress(
        TextColumn("{task.description}"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total}"),
        TimeRemainingColumn(),
        console=console,
        transient=True,
    )


VehicleOpt = Annotated[
    Path | None,
    typer.Option("--vehicle", help="vehicle.toml (overrides the recording's embedded one)."),
]
LineOpt = Annotated[
    Path | None, typer.Option("--line", help="line.toml (overrides the recording's embedded one).")
]


@simulate_app.command("longstator")
def simulate_longstator_cmd(
    out: Annotated[Path, typer.Option("-o", "--out", help="Recording to write (.parquet/.csv).")],
    scenario: Annotated[
        str,
        typer.Option(
            help="constant, accelerate, brake-to-stop, stop-in-gap, reverse or stop-and-go."
        ),
    ] = "constant",
    seed: Annotated[
        int,
        typer.Option(
            help="Random seed >= 0 (same seed, same recording).",
            callback=number_check("--seed", ge=0),
        ),
    ] = 0,
    noise: Annotated[str, typer.Option(help="Noise level: low, nominal or high.")] = "nominal",
    duration_s: Annotated[
        float | None,
        typer.Option(
            help="Duration [s] (default: the scenario's; up to a day, written block by block).",
            callback=number_check("--duration-s", gt=0, le=86_400, unit="s"),
        ),
    ] = None,
    speed_kmh: Annotated[
        float | None,
        typer.Option(
            help="Cruising speed [km/h] (default: drawn by the scenario).",
            callback=number_check("--speed-kmh", gt=0, le=360, unit="km/h"),
        ),
    ] = None,
    vehicle: VehicleOpt = None,
    line: LineOpt = None,
) -> None:
    """Simulate two redundant long-stator positioning sensors over stator joint gaps.

    Example: maglev-spd simulate longstator -o rec.parquet --scenario stop-in-gap --seed 3
    """
    from maglev_spd.config import load_line, load_vehicle
    from maglev_spd.simulation.longstator import NOISE_LEVELS, SCENARIOS, write_longstator

    if scenario not in SCENARIOS:
        raise ConfigError(f"--scenario {scenario!r} unknown; choose one of {', '.join(SCENARIOS)}")
    if noise not in NOISE_LEVELS:
        raise ConfigError(f"--noise {noise!r} unknown; choose one of {', '.join(NOISE_LEVELS)}")
    check_outputs([out], [vehicle, line])
    with console.status("simulating ..."):
        rows, span_s = write_longstator(
            out,
            scenario,
            seed=seed,
            noise=noise,
            duration_s=duration_s,
            speed_kmh=speed_kmh,
            vehicle=load_vehicle(vehicle),
            line=load_line(line),
        )
    console.print(
        f"wrote {out}: {rows} samples, {span_s:.2f} s, "
        f"scenario {scenario}, seed {seed}, noise {noise}"
    )


@app.command()
def switch(
    recording: Annotated[Path, typer.Argument(help="Long-stator recording (.parquet/.csv).")],
    out: Annotated[
        Path,
        typer.Option(
            "-o", "--out", help="Result table to write; the events go to OUT.events.<suffix>."
        ),
    ],
    algorithm: Annotated[str | None, typer.Option(help=ALGORITHM_HELP)] = None,
    block_s: Annotated[
        float,
        typer.Option(
            help="Block length fed to the streaming stages [s] (0 = each batch read from the "
            "file, 65536 rows, in one block); the results are the same for any block.",
            callback=number_check("--block-s", ge=0, le=3600, unit="s"),
        ),
    ] = 5.0,
    vehicle: VehicleOpt = None,
    line: LineOpt = None,
    block_ms: Annotated[
        float | None,
        typer.Option(
            "--block-ms", hidden=True, callback=number_check("--block-ms", ge=0, unit="ms")
        ),
    ] = None,
) -> None:
    """Switch between the two positioning sensors (paper A §6): one continuous phase.

    Example: maglev-spd switch rec.parquet -o out.parquet --vehicle vehicle.toml
    """
    import numpy as np
    from rich.table import Table

    from maglev_spd.config import recording_configs
    from maglev_spd.holes import describe_holes
    from maglev_spd.longstator.events import EventKind
    from maglev_spd.longstator.run import SwitchingDriver
    from maglev_spd.longstator.switching import ALGORITHMS, switcher_from_config
    from maglev_spd.recording import (
        LONGSTATOR_CHANNELS,
        Recording,
        check_longstator,
        check_sample_rate,
        write_table,
    )
    from maglev_spd.streaming import RecordingStream, TableWriter, rows_offset

    check_outputs([out, events_path(out)], [recording, vehicle, line])
    stream = RecordingStream(recording)
    names = ["t", *LONGSTATOR_CHANNELS]
    head = stream.head(names)
    v, _ = recording_configs(head, vehicle, line)
    check_longstator(head, v.longstator.count_modulus)
    check_sample_rate(
        head.t, 1.0 / v.longstator.sample_period_s, head.path, key="longstator.sample_period_s"
    )
    if algorithm is not None and algorithm not in ALGORITHMS:
        raise ConfigError(f"--algorithm {algorithm!r}; choose one of {', '.join(ALGORITHMS)}")
    name = algorithm or v.switching.algorithm
    sw = switcher_from_config(v.longstator, v.switching, name)
    block_s = deprecated_option(
        "--block-ms", "--block-s", None if block_ms is None else block_ms * 1e-3, block_s
    )
    block = max(round(block_s / v.longstator.sample_period_s), 1) if block_s > 0 else None
    driver = SwitchingDriver(
        sw,
        tooth_slot_period_mm=v.longstator.tooth_slot_period_mm,
        sample_period_s=v.longstator.sample_period_s,
        count_modulus=v.longstator.count_modulus,
    )
    events: list[dict[str, np.ndarray]] = []  # few: kept until the end
    rows = alarms = resyncs = 0
    active = np.zeros(3, np.int64)
    with progress_bar() as bar, TableWriter(out) as writer:
        task = bar.add_task(f"switching ({name})", total=stream.num_rows)
        for cols in stream.batches(names):
            with rows_offset(rows):
                check_longstator(Recording(cols, path=str(recording)), v.longstator.count_modulus)
            n = len(cols["t"])
            step = n if block is None else block
            for lo in range(0, n, step):
                res, ev = driver.feed(*[cols[c][lo : lo + step] for c in names])
                del res["statistic1"], res["statistic2"]
                writer.write(res)
                events.append(ev)
                alarms += int(res["alarm"].sum())
                resyncs += int(res["resync"].sum())
                active += np.bincount(np.asarray(res["active"], np.int64), minlength=3)[:3]
            rows += n
            bar.update(task, completed=rows)
    from maglev_spd.stage import concat_outputs

    all_events = concat_outputs(events)
    write_table(all_events, events_path(out))
    holes_text = describe_holes(driver.holes, str(recording))
    if holes_text is not None:
        err_console.print(f"[bold yellow]WARNING[/]: {holes_text}", highlight=False, soft_wrap=True)
    kinds = list(all_events["kind"])
    table = Table(title=f"switching result ({name})")
    for col in ("samples", "switches", "count corrections", "alarm samples", "active 1/2/0"):
        table.add_column(col, justify="right")
    table.add_row(
        str(rows),
        str(kinds.count(EventKind.SWITCH.label)),
        str(kinds.count(EventKind.COUNT_CORRECTION.label)),
        str(alarms),
        f"{int(active[1])}/{int(active[2])}/{int(active[0])}",
    )
    console.print(table)
    text = describe_holes(driver.holes)
    console.print(f"time holes: {text}" if text else "time holes: none", highlight=False)
    if driver.holes:
        console.print(
            f"resync samples (flagged until the pair re-established the position): {resyncs}"
        )
    offset = getattr(driver.switcher, "pair_offset_estimate_deg", None)
    if offset is not None:
        if np.isnan(offset):
            console.print("pair offset: not acquired (the two sensors never agreed steadily)")
        else:
            mm = offset * v.longstator.tooth_slot_period_mm / 60.0
            console.print(
                f"pair offset learnt: sensor 2 + {v.longstator.sensor_spacing_periods} periods "
                f"{offset:+.2f} deg ({mm:+.2f} mm) reads sensor 1; residual RMS "
                f"{getattr(driver.switcher, 'pair_offset_std_deg', float('nan')):.2f} deg"
            )
    for line in getattr(sw, "summary_lines", list)():
        console.print(line)
    console.print(f"wrote {out} and {events_path(out)}")


def _read_events(out: Path) -> dict[str, np.ndarray]:
    from maglev_spd.recording import read_table

    path = events_path(out)
    if not path.exists():
        raise RecordingError(
            "events table missing (run `maglev-spd switch` to write it)", path=str(path)
        )
    columns, _ = read_table(path, allow_text=True)
    return columns


#: the rows of :func:`metrics_table`: label (with unit) -> how a run's metrics give it
METRIC_ROWS = (
    ("count slips", "count_slips"),
    ("false switches", "false_switches"),
    ("missed switches", "missed_switches"),
    ("delay med/p99 [samples] (1)", "delays_samples"),
    ("max phase error [deg]", "max_phase_error_deg"),
    ("  outside gap entries [deg]", "max_phase_error_excl_deg"),
    ("  without alarm [deg]", "max_unflagged_error_deg"),
    ("healthy sensor's floor [deg]", "healthy_floor_deg"),
    ("alarm samples", "alarm_samples"),
    ("  of them false (2)", "false_alarm_samples"),
)
METRIC_NOTES = (
    "(1) from the first sample a sensor is more than 5 deg off; negative: masked before "
    "(voting masks as the distortion begins).",
    "(2) both sensors were reading right.",
)


def _metric_cell(m: dict[str, object], key: str) -> str:
    import numpy as np

    if key == "delays_samples":
        d = np.asarray(m["delays_samples"], float)
        return f"{np.median(d):.0f}/{np.quantile(d, 0.99):.0f}" if len(d) else "-"
    v = m.get(key, "-")
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def metrics_table(rows: dict[str, dict[str, object]], title: str) -> Table:
    """A rich table of switching metrics: one row per metric (its unit in the label), one
    column per algorithm or result, so four algorithms fit in 80 columns; the footnotes
    explain the delay's sign and the false alarms.
    """
    from rich.table import Table
    from rich.text import Text

    table = Table(title=title, caption="\n".join(METRIC_NOTES), caption_justify="left")
    table.add_column("metric", no_wrap=True)
    for name in rows:
        table.add_column(name, justify="right", no_wrap=True)
    for label, key in METRIC_ROWS:  # Text: the units' brackets are not markup
        table.add_row(Text(label), *(_metric_cell(m, key) for m in rows.values()))
    return table


def metrics_markdown(rows: dict[str, dict[str, object]], title: str) -> str:
    """The same table as Markdown (for a saved summary)."""
    lines = [f"### {title}", "", "| metric | " + " | ".join(rows) + " |"]
    lines.append("|---|" + "---|" * len(rows))
    for label, key in METRIC_ROWS:
        lines.append(
            f"| {label.strip()} | " + " | ".join(_metric_cell(m, key) for m in rows.values()) + " |"
        )
    return "\n".join([*lines, "", *METRIC_NOTES, ""])


SYSTEMS = ("longstator", "shortstator", "both")


@app.command()
def evaluate(
    result: Annotated[
        Path | None,
        typer.Argument(help="Result of `switch`, or joint events of `gaps`, to score."),
    ] = None,
    truth: Annotated[
        Path | None, typer.Option("--truth", help="The recording with truth columns.")
    ] = None,
    suite: Annotated[
        str | None,
        typer.Option(
            help="Run a seeded suite instead: quick, standard, full or holdout (seeds no "
            "other suite uses)."
        ),
    ] = None,
    system: Annotated[
        str,
        typer.Option(
            help="Suite only: longstator (paper A switchers), shortstator (paper B chain vs "
            "lsq+snap and lsq+map) or both (into OUT/longstator and OUT/shortstator)."
        ),
    ] = "longstator",
    distortion: Annotated[
        str,
        typer.Option(
            help="Long-stator suite only: gap distortion shape: mixed, abrupt or gradual."
        ),
    ] = "mixed",
    seeds: Annotated[
        str | None,
        typer.Option(
            help="Suite only: run the suite's grid on these seeds instead, FIRST-LAST "
            "inclusive (e.g. 200-239): fresh seeds no suite uses, to check that a change "
            "generalises."
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            help="Suite only: worker processes (default: all cores).",
            callback=number_check("--workers", ge=1),
        ),
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option(
            "-o",
            "--out",
            help="Output: the directory a suite writes report.html, summary.md and "
            "summary.json to (default out/suite), or the recording --replay writes "
            "(default replay.parquet).",
        ),
    ] = None,
    json_out: Annotated[
        Path | None,
        typer.Option(
            "--json", help="Scoring a result: also write its metrics as JSON to this file."
        ),
    ] = None,
    replay: Annotated[
        str | None,
        typer.Option(
            help="Regenerate one suite case's recording (e.g. constant/high/mixed/"
            "seed3, or shortstator/reverse/fault1/40-70/seed0: its joint table goes to "
            "OUT.joints.<ext> beside it) into the file given by -o/--out."
        ),
    ] = None,
    vehicle: VehicleOpt = None,
) -> None:
    """Score a result against the truth of its recording, run a seeded suite with every
    algorithm (report.html, summary.md), or regenerate one suite case (design.md §6).

    Example: maglev-spd evaluate out.parquet --truth rec.parquet --json metrics.json
    """
    from rich.table import Table

    from maglev_spd.config import load_vehicle, recording_configs
    from maglev_spd.recording import write_recording

    if replay is not None and suite is not None:
        raise ConfigError("give one of --replay CASE or --suite NAME")
    replay_out = out if replay is not None else None
    out_dir = out or Path("out/suite")
    check_outputs(
        [json_out, replay_out],
        [result, truth, vehicle],
        out_dirs=[out_dir] if suite is not None else [],
    )
    if replay is not None:
        target = replay_out or Path("replay.parquet")
        if replay.startswith("shortstator/"):
            _replay_shortstator(replay, target, load_vehicle(vehicle))
            return
        from maglev_spd.evaluation.suite_longstator import parse_case, simulate_case

        write_recording(simulate_case(parse_case(replay), load_vehicle(vehicle)), target)
        console.print(f"wrote {target} (case {replay})")
        return
    if suite is not None:
        if system not in SYSTEMS:
            raise ConfigError(f"--system {system!r} unknown; choose one of {', '.join(SYSTEMS)}")
        seed_range = parse_seed_range(seeds) if seeds is not None else None
        both = system == "both"
        if system in ("longstator", "both"):
            _evaluate_suite(
                suite,
                out_dir / "longstator" if both else out_dir,
                distortion,
                load_vehicle(vehicle),
                workers,
                seed_range,
            )
        if system in ("shortstator", "both"):
            _evaluate_suite_shortstator(
                suite,
                out_dir / "shortstator" if both else out_dir,
                load_vehicle(vehicle),
                workers,
                seed_range,
            )
        return
    if seeds is not None:
        raise ConfigError("--seeds needs --suite NAME")
    from maglev_spd.evaluation.longstator_contract import ContractSwitchingMetrics
    from maglev_spd.evaluation.longstator_files import score_switching_files
    from maglev_spd.streaming import RecordingStream

    if result is None or truth is None:
        raise ConfigError("give RESULT and --truth REC, or --suite NAME")
    columns = RecordingStream(result).columns
    if "speed_mps" in columns and "joint" in columns:  # short-stator joint events
        from maglev_spd.cli.shortstator import evaluate_gaps_cmd

        evaluate_gaps_cmd(truth, result, out=json_out)
        return
    v, _ = recording_configs(RecordingStream(truth).head(["t"]), vehicle, None)
    if "phase_unwrapped_deg" not in columns:
        raise RecordingError(
            "not a switching result (no phase_unwrapped_deg column)", path=str(result)
        )
    sim_truth = "truth_count" in RecordingStream(truth).columns
    if sim_truth and not events_path(result).exists():
        _read_events(result)  # its one-line error
    m = score_switching_files(
        result,
        truth,
        events=events_path(result),
        spacing_periods=v.longstator.sensor_spacing_periods,
        count_modulus=v.longstator.count_modulus,
        tooth_slot_period_mm=v.longstator.tooth_slot_period_mm,
    )
    if isinstance(m, ContractSwitchingMetrics):  # a recording with the contract's truth only
        mc = m.as_dict()
        table = Table(title=f"evaluation against {truth} (truth_position_m)")
        for col in mc:
            table.add_column(col.replace("_", " "), justify="right")
        table.add_row(*(f"{x:.4g}" if isinstance(x, float) else str(x) for x in mc.values()))
        console.print(table)
        if json_out is not None:
            write_text(json_out, json.dumps(mc, indent=1))
        return
    console.print(metrics_table({result.name: m.as_dict()}, f"evaluation against {truth}"))
    console.print(
        f"gap zones {m.zones}, distorted {m.distorted_zones}, detected {m.detected}, "
        f"false detections {m.false_detections}, RMS phase error "
        f"{m.rms_phase_error_deg:.3f} deg"
    )
    if json_out is not None:
        write_text(json_out, json.dumps(m.as_dict(), indent=2))


def parse_seed_range(text: str) -> range:
    """``FIRST-LAST`` (inclusive, non-negative integers) as a range of seeds.

    Examples
    --------
    >>> parse_seed_range("200-239")
    range(200, 240)
    >>> parse_seed_range("7")
    range(7, 8)
    """
    first, sep, last = text.partition("-")
    try:
        lo, hi = int(first), int(last if sep else first)
    except ValueError:
        raise ConfigError(f"--seeds {text!r}: expected FIRST-LAST, e.g. 200-239") from None
    if not 0 <= lo <= hi:
        raise ConfigError(f"--seeds {text!r}: need 0 <= FIRST <= LAST")
    return range(lo, hi + 1)


def _evaluate_suite(
    name: str,
    out_dir: Path,
    distortion: str,
    vehicle: VehicleConfig,
    workers: int | None = None,
    seeds: range | None = None,
) -> None:
    from maglev_spd.evaluation.report_longstator import write_suite_report
    from maglev_spd.evaluation.suite_longstator import run_suite, suite_cases

    cases = suite_cases(name, distortion, seeds)
    if seeds is not None:
        name = f"{name} grid, seeds {seeds.start}-{seeds.stop - 1}"
    with progress_bar() as bar:
        task = bar.add_task(f"suite {name}", total=len(cases))
        results = run_suite(
            cases,
            workers=workers,
            vehicle=vehicle,
            progress=lambda done: bar.update(task, completed=done),
        )
    agg = write_suite_report(
        out_dir,
        f"{name}, {distortion} distortion",
        results,
        vehicle,
        command=f"maglev-spd evaluate --suite {name} --distortion {distortion}",
    )
    console.print(metrics_table(agg, f"long-stator suite {name}: {len(cases)} runs"))
    console.print(f"wrote {out_dir / 'report.html'}, summary.md and summary.json")


def _replay_shortstator(name: str, target: Path, vehicle: VehicleConfig) -> None:
    from maglev_spd.evaluation.suite_shortstator import parse_case, simulate_case
    from maglev_spd.recording import write_recording
    from maglev_spd.shortstator.joint_table import joint_table_path, write_joint_table

    jpath = joint_table_path(target)
    check_outputs([target, jpath])
    sim = simulate_case(parse_case(name), vehicle)
    write_recording(sim.recording, target)
    write_joint_table(sim.joints, jpath)
    points = ",".join(str(p) for p in sim.points)
    console.print(
        f"wrote {target} and {jpath} (case {name}: points {points}, start "
        f"{float(sim.recording.columns['truth_position_m'][0]):.3f} m)"
    )


def shortstator_suite_table(rows: dict[str, dict[str, object]], title: str) -> Table:
    """A rich table of the short-stator suite's headline metrics: one column per chain."""
    import numpy as np
    from rich.markup import escape
    from rich.table import Table

    from maglev_spd.evaluation.report_shortstator import COLUMNS

    table = Table(title=title)
    table.add_column("metric")
    for name in rows:
        table.add_column(name, justify="right", no_wrap=True)
    for key, head, spec in COLUMNS:
        cells = []
        for m in rows.values():
            v = m[key]
            finite = not isinstance(v, float) or np.isfinite(v)
            cells.append(format(v, spec) if finite else "-")
        table.add_row(escape(head), *cells)
    return table


def _evaluate_suite_shortstator(
    name: str,
    out_dir: Path,
    vehicle: VehicleConfig,
    workers: int | None,
    seeds: range | None = None,
) -> None:
    import os
    import time

    from maglev_spd.evaluation.report_shortstator import write_suite_report
    from maglev_spd.evaluation.suite_shortstator import run_suite, suite_cases

    cases = suite_cases(name, seeds)
    if seeds is not None:
        name = f"{name} grid, seeds {seeds.start}-{seeds.stop - 1}"
    n_workers = workers or min(len(cases), os.cpu_count() or 1)
    t0 = time.perf_counter()
    with progress_bar() as bar:
        task = bar.add_task(f"short-stator suite {name}", total=len(cases))
        results = run_suite(
            cases,
            workers=n_workers,
            vehicle=vehicle,
            progress=lambda done: bar.update(task, completed=done),
        )
    elapsed = time.perf_counter() - t0
    agg = write_suite_report(
        out_dir,
        name,
        results,
        elapsed_s=elapsed,
        workers=n_workers,
        full_cases=len(suite_cases("full")),
        vehicle=vehicle,
        command=f"maglev-spd evaluate --suite {name} --system shortstator",
    )
    crossings = next(iter(agg.values()))["crossings"]
    console.print(
        shortstator_suite_table(
            agg, f"short-stator suite {name}: {len(cases)} runs, {crossings} joint crossings"
        )
    )
    console.print(
        f"wrote {out_dir / 'report.html'}, summary.md and summary.json ({elapsed:.0f} s on "
        f"{n_workers} worker(s))"
    )


@app.command()
def report(
    recording: Annotated[Path, typer.Argument(help="Long-stator recording (.parquet/.csv).")],
    out_dir: Annotated[
        Path, typer.Option("-o", "--out", help="Directory for the PNG figures.")
    ] = Path("out/report"),
    events: Annotated[
        Path | None,
        typer.Option(help="Short-stator only: joint events of `gaps` to draw (default: run gaps)."),
    ] = None,
    joint_map: Annotated[
        Path | None,
        typer.Option(help="Short-stator only, without --events: the line's joint table for gaps."),
    ] = None,
    initial_position_m: Annotated[
        float | None,
        typer.Option(
            help="Short-stator only, without --events: the train reference position at the "
            "first sample [m], as for gaps (default: unknown with --joint-map, else 0 = "
            "positions from the first sample).",
            callback=number_check("--initial-position-m", unit="m"),
        ),
    ] = None,
    vehicle: VehicleOpt = None,
    line: LineOpt = None,
    window: Annotated[
        str | None,
        typer.Option(
            "--window",
            help="T0:T1: show this window [s since the first sample] (default: around "
            "sensor 1's first gap crossing; short-stator: the whole recording).",
        ),
    ] = None,
) -> None:
    """Figures like paper A's Figs. 5-10 and 12 (long-stator recording) or paper B's
    Figs. 2, 5, 6 (short-stator recording).

    Without truth columns in the recording, each figure says so where the error would be.

    Example: maglev-spd report rec.parquet -o figures/ --window 2.5:3.0
    """
    from maglev_spd.config import recording_configs
    from maglev_spd.evaluation.figure_window import parse_window_s
    from maglev_spd.evaluation.figures_longstator import write_longstator_figures
    from maglev_spd.recording import check_longstator, read_recording

    span_s = parse_window_s(window)
    check_outputs([], [recording, events, joint_map, vehicle, line], out_dirs=[out_dir])
    rec = read_recording(recording)
    if rec.kind == "shortstator":
        _report_shortstator(
            rec, events, out_dir, vehicle, line, joint_map, initial_position_m, span_s
        )
        return
    v, _ = recording_configs(rec, vehicle, None)
    check_longstator(rec, v.longstator.count_modulus)
    with console.status("drawing figures ..."):
        paths = write_longstator_figures(rec.columns, v, out_dir, span_s)
    for p in paths:
        console.print(f"wrote {p}")


def _report_shortstator(
    rec: Recording,
    events: Path | None,
    out_dir: Path,
    vehicle: Path | None,
    line: Path | None,
    joint_map: Path | None,
    initial_position_m: float | None,
    span_s: tuple[float, float] | None = None,
) -> None:
    from maglev_spd.config import recording_configs
    from maglev_spd.evaluation.figures_shortstator import write_gap_figures
    from maglev_spd.shortstator.joint_table import read_joint_table
    from maglev_spd.shortstator.run import read_events, run_gaps
    from maglev_spd.shortstator.start import resolve_initial_position_m

    v, ln = recording_configs(rec, vehicle, line)
    if events is not None:
        ev = read_events(events)
    else:
        jm = read_joint_table(joint_map) if joint_map is not None else None
        with console.status("running gaps ..."):
            ev = run_gaps(
                rec,
                v,
                ln,
                joint_map=jm,
                initial_position_m=resolve_initial_position_m(initial_position_m, jm),
            )
    points = sorted(int(p) for p in set(ev["point"].tolist())) or [1]
    paths = write_gap_figures(rec.columns, ev, out_dir, point=points[0], vehicle=v, span_s=span_s)
    for p in paths:
        console.print(f"wrote {p}")
