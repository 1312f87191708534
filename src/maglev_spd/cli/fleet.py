"""Fleet subcommands: ``batch`` (a fleet's recordings on dask.distributed) and ``track
ingest`` / ``track report`` (the joints' condition history in DuckDB); ``docs/fleet.md``."""

from __future__ import annotations

import math
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any

import typer

from maglev_spd.cli.root import app, console, err_console, number_check
from maglev_spd.errors import ConfigError
from maglev_spd.outputs import check_outputs

if TYPE_CHECKING:
    from maglev_spd.fleet.batch import RecordingStatus
    from maglev_spd.fleet.cluster import BatchSummary

track_app = typer.Typer(
    help="Track condition: the joints' width and height step over time, in DuckDB.",
    no_args_is_help=True,
    rich_markup_mode=None,
)
app.add_typer(track_app, name="track")


@app.command()
def batch(
    source: Annotated[
        Path, typer.Argument(help="Manifest (.csv/.toml) or a directory of recordings.")
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="Dataset folder (partitioned Parquet).")],
    scheduler: Annotated[
        str | None,
        typer.Option(
            help="Address of an existing dask scheduler (tcp://host:8786); default: a local "
            "cluster of --workers processes."
        ),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(
            help="Local worker processes (default: the cores, at most one per recording).",
            callback=number_check("--workers", ge=1, le=1024),
        ),
    ] = None,
    train: Annotated[
        str, typer.Option(help="Train id where the manifest gives none (and for a directory).")
    ] = "unknown",
    date: Annotated[
        str | None,
        typer.Option(
            help="Service day YYYY-MM-DD where the manifest gives none (default: the "
            "recording file's modification day)."
        ),
    ] = None,
    joint_map: Annotated[
        Path | None,
        typer.Option(help="Joint table of the line where the manifest gives none."),
    ] = None,
    initial_position_m: Annotated[
        str | None,
        typer.Option(
            help="Short-stator start position [m] (or 'unknown') where the manifest gives "
            "none; default: as gaps (unknown with a joint map, else 0 m)."
        ),
    ] = None,
    force: Annotated[
        bool, typer.Option(help="Redo every recording, even those already done.")
    ] = False,
    vehicle: Annotated[
        Path | None,
        typer.Option(help="vehicle.toml where the manifest gives none (default: embedded)."),
    ] = None,
    line: Annotated[
        Path | None,
        typer.Option(help="line.toml where the manifest gives none (default: embedded)."),
    ] = None,
) -> None:
    """Process a fleet's recordings on dask.distributed into a partitioned Parquet dataset:
    switch results, joint events and tracks by train and date, plus status.parquet.

    Each recording's system is recognised from its columns; one that fails is reported
    with its one-line error and does not stop the others; a rerun skips the recordings
    already done with the same inputs and version. Exit code 2 when any failed (the
    others' results and the status table are written all the same).

    Example: maglev-spd batch fleet.csv -o dataset/ --workers 2
    """
    from maglev_spd.fleet.cluster import run_batch
    from maglev_spd.fleet.manifest import read_manifest, scan_directory

    check_outputs([], [], out_dirs=[out])
    defaults: dict[str, Any] = {
        "train": train,
        "date": date,
        "vehicle": vehicle,
        "line": line,
        "joint_map": joint_map,
        "initial_position_m": initial_position_m,
    }
    cwd = Path.cwd()
    for key in ("vehicle", "line", "joint_map"):  # options are relative to the shell's folder
        if defaults[key] is not None:
            defaults[key] = str((cwd / defaults[key]).resolve())
    if source.is_dir():
        entries = scan_directory(source, defaults, exclude=out)
    elif source.exists():
        entries = read_manifest(source, defaults)
    else:
        raise ConfigError(f"{source}: no such manifest or directory")
    summary = _run_with_progress(run_batch, entries, out, scheduler, workers, force)
    _print_summary(summary, out)
    if summary.failed:
        err_console.print(
            f"[bold red]error:[/] {len(summary.failed)} of {len(summary.ran)} recording(s) "
            f"failed (their errors: {out / 'status.parquet'})",
            highlight=False,
            soft_wrap=True,
        )
        raise typer.Exit(2)


def _run_with_progress(
    run_batch: Any,
    entries: list[Any],
    out: Path,
    scheduler: str | None,
    workers: int | None,
    force: bool,
) -> BatchSummary:
    from maglev_spd.cli.longstator import progress_bar

    with progress_bar() as bar:
        task = bar.add_task("recordings", total=None)

        def on_start(n: int, cluster: str, dashboard: str) -> None:
            bar.update(task, total=n, description=f"recordings ({cluster})")
            if dashboard:
                console.print(f"dask dashboard: {dashboard}")

        def on_done(row: RecordingStatus) -> None:
            bar.advance(task)
            if row.status != "ok":
                named = row.error.startswith(row.path)
                text = row.error if named else f"{row.path}: {row.error}"
                err_console.print(f"[bold red]failed[/]: {text}", highlight=False, soft_wrap=True)

        return run_batch(
            entries,
            out,
            scheduler=scheduler,
            workers=workers,
            force=force,
            on_start=on_start,
            on_done=on_done,
        )


def _print_summary(summary: BatchSummary, out: Path) -> None:
    from rich.markup import escape
    from rich.table import Table

    table = Table(title=f"batch into {out}")
    for col in ("recording", "system", "status", "rows", "duration s", "run s"):
        table.add_column(col, justify="right" if col in ("rows", "duration s", "run s") else "left")
    table.add_column("note", no_wrap=True, overflow="ellipsis", max_width=36)
    for r in sorted(summary.ran, key=lambda r: r.recording):
        table.add_row(
            escape(r.recording),
            r.system or "-",
            r.status,
            str(r.rows),
            f"{r.duration_s:.2f}",
            f"{r.run_s:.2f}",
            escape(r.error or r.warning),
        )
    if summary.ran:
        console.print(table)
    ok = sum(r.status == "ok" for r in summary.ran)
    console.print(
        f"{ok} ok, {len(summary.failed)} failed, {len(summary.skipped)} skipped (already "
        f"done); status in {out / 'status.parquet'}"
        + (f"; ran on {summary.cluster}" if summary.cluster else "")
    )


@track_app.command("ingest")
def track_ingest(
    dataset: Annotated[Path, typer.Argument(help="Dataset written by `maglev-spd batch`.")],
    db: Annotated[Path, typer.Option("--db", help="DuckDB database to (re)build.")],
) -> None:
    """Load a dataset's joint events into a DuckDB database: table joint_observations and
    views joint_ok, joint_daily, joint_trend (docs/fleet.md shows the SQL).

    Example: maglev-spd track ingest dataset/ --db track.duckdb
    """
    from maglev_spd.fleet.track_history import ingest

    check_outputs([db], [dataset])
    s = ingest(dataset, db)
    console.print(
        f"wrote {db}: {s.observations} joint observations from {s.recordings} recording(s) "
        f"over {s.days} day(s); {s.usable} on the map with status ok, {s.joints} joints"
    )


@track_app.command("report")
def track_report(
    db: Annotated[Path, typer.Option("--db", help="Database written by `track ingest`.")],
    growth_mm: Annotated[
        float,
        typer.Option(
            help="Alert on a width grown by more than this from the first to the latest day [mm].",
            callback=number_check("--growth-mm", ge=0, unit="mm"),
        ),
    ] = 2.0,
    step_mm: Annotated[
        float,
        typer.Option(
            help="Alert on a latest |height step| above this [mm].",
            callback=number_check("--step-mm", ge=0, unit="mm"),
        ),
    ] = 2.0,
    all_joints: Annotated[
        bool, typer.Option("--all", help="Show every joint, not only those with an alert.")
    ] = False,
    out: Annotated[
        Path | None,
        typer.Option("-o", "--out", help="Also write the report as one HTML page (trends, plots)."),
    ] = None,
) -> None:
    """Per joint: width and height step on the first and latest day, their trend
    [mm/day] and spread, and the joints whose width grew or whose step exceeds a limit.

    Only observations of joints on the line's map with status ok count; the flagged ones
    are counted apart. Exit code 0 whether or not a joint has an alert.

    Example: maglev-spd track report --db track.duckdb --growth-mm 3
    """
    from rich.markup import escape
    from rich.table import Table

    from maglev_spd.fleet.track_history import joint_report

    check_outputs([out], [db])
    rows = joint_report(db, growth_mm=growth_mm, step_mm=step_mm)
    if out is not None:
        from maglev_spd.fleet.track_html import write_track_report_html

        write_track_report_html(db, out, growth_mm=growth_mm, step_mm=step_mm)
        console.print(f"wrote {out}")
    hits = [r for r in rows if r["alerts"]]
    shown = rows if all_joints else hits
    table = Table(title=f"track condition: {db}")
    heads = (
        ("joint", "joint", "d"),
        ("side", "side", "s"),
        ("obs", "observations", "d"),
        ("days", "days", "d"),
        ("width", "latest_width_mm", ".1f"),
        ("growth", "width_growth_mm", "+.1f"),
        ("/day", "width_slope_mm_per_day", "+.2f"),
        ("step", "latest_step_mm", "+.1f"),
        ("flag", "flagged", "d"),
        ("alerts", "alerts", "s"),
    )
    table = Table(
        title=f"track condition: {db}",
        caption=escape(
            "width, growth (first to latest day), step [mm]; /day: width trend [mm/day]; "
            "flag: observations not ok"
        ),
        caption_justify="left",
    )
    for head, _, _ in heads:
        table.add_column(head, justify="left" if head in ("side", "alerts") else "right")
    for r in shown:
        cells = []
        for _, key, spec in heads:
            v = r[key]
            missing = v is None or (isinstance(v, float) and not math.isfinite(v))
            cells.append("-" if missing else format(v if spec != "s" else str(v), spec))
        table.add_row(*cells)
    console.print(table)
    console.print(
        f"{len(hits)} of {len(rows)} joints with an alert (width growth > {growth_mm:g} mm "
        f"or |step| > {step_mm:g} mm)"
    )
