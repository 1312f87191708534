"""``maglev-spd demo``: the main job on the built-in default scenarios, end to end."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Annotated

import typer

from maglev_spd.cli.root import app, console


def longstator_demo(out_dir: Path) -> dict[str, dict[str, object]]:
    """simulate → switch (paper A's three detectors and voting) → evaluate → report."""
    from maglev_spd.config import VehicleConfig
    from maglev_spd.evaluation.figures_longstator import write_longstator_figures
    from maglev_spd.evaluation.longstator import evaluate_switching
    from maglev_spd.longstator.run import run_switching
    from maglev_spd.longstator.switching import ALGORITHMS, switcher_from_config
    from maglev_spd.recording import write_recording, write_table
    from maglev_spd.simulation.longstator import simulate_longstator

    out_dir.mkdir(parents=True, exist_ok=True)
    vehicle = VehicleConfig()
    rec = simulate_longstator("constant", seed=0, vehicle=vehicle)
    write_recording(rec, out_dir / "longstator.parquet")
    rows: dict[str, dict[str, object]] = {}
    for det in ALGORITHMS:
        sw = switcher_from_config(vehicle.longstator, vehicle.switching, det)
        run = run_switching(rec.columns, sw, block_size=40)
        write_table(run.output, out_dir / f"switch_{det}.parquet")
        write_table(run.events, out_dir / f"switch_{det}.events.parquet")
        rows[det] = evaluate_switching(
            run.output, run.events, rec.columns, statistics=run.statistics
        ).as_dict()
    write_longstator_figures(rec.columns, vehicle, out_dir / "figures_longstator")
    return rows


@app.command()
def demo(
    out: Annotated[Path, typer.Option("-o", "--out", help="Output directory.")] = Path("out/demo"),
) -> None:
    """Simulate the default scenarios, run baselines and improved algorithms, print a
    summary and write recordings, results and figures to OUT.

    Example: maglev-spd demo --out out/demo
    """
    from rich.table import Table

    from maglev_spd.cli.longstator import metrics_markdown, metrics_table
    from maglev_spd.outputs import check_outputs, write_text

    check_outputs([], out_dirs=[out])
    t0 = time.perf_counter()
    with console.status("long-stator: simulate, switch, evaluate, report ..."):
        rows = longstator_demo(out / "longstator")
    title = "long-stator: default scenario (constant speed, seed 0)"
    console.print(metrics_table(rows, title))
    from maglev_spd.evaluation.demo_shortstator import run_shortstator_demo

    with console.status("short-stator: simulate, gaps, evaluate, report ..."):
        summary = run_shortstator_demo(out / "shortstator")
    table = Table(title="short-stator: default scenario")
    table.add_column("metric")
    table.add_column("value", justify="right")
    md = [metrics_markdown(rows, title), "### short-stator: default scenario", ""]
    md += ["| metric | value |", "|---|---|"]
    for key, val in summary.items():
        cell = f"{val:.4g}" if isinstance(val, float) else str(val)
        table.add_row(str(key), cell)
        md.append(f"| {key} | {cell} |")
    console.print(table)
    write_text(out / "summary.md", "\n".join(md) + "\n")
    console.print(
        f"summary in {out}/summary.md; figures and results in {out}/ "
        f"({time.perf_counter() - t0:.1f} s)"
    )
