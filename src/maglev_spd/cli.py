"""The ``maglev-spd`` command line (design.md §2).

Each subcommand is a thin layer: it reads files, builds the stages from validated
configuration, runs them with a progress bar, writes files and prints a rich summary.
User mistakes end with one line on stderr and exit code 2, never a traceback.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console
from rich.table import Table

from maglev_spd.config import (
    LineConfig,
    VehicleConfig,
    line_from_toml_text,
    load_line,
    load_vehicle,
    vehicle_from_toml_text,
)
from maglev_spd.errors import SpdError
from maglev_spd.recording import Recording, read_recording, summarize

app = typer.Typer(
    name="maglev-spd",
    help="Speed and position detection for maglev trains from raw onboard sensor signals.\n\n"
    "Units: time in seconds, phase in electrical degrees (0-60 per 86 mm tooth-slot period), "
    "positions in metres, joint widths and gaps in millimetres, speeds in m/s (km/h in "
    "summaries).",
    no_args_is_help=True,
    add_completion=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
)
simulate_app = typer.Typer(
    help="Simulate a recording with truth (seeded).", no_args_is_help=True, rich_markup_mode=None
)
app.add_typer(simulate_app, name="simulate")

console = Console()
err_console = Console(stderr=True)


def _print_version(value: bool) -> None:
    if value:
        from maglev_spd import __version__

        typer.echo(f"maglev-spd {__version__}")
        raise typer.Exit()


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", callback=_print_version, is_eager=True, help="Print the version."
        ),
    ] = False,
) -> None:
    """Speed and position detection for maglev trains from raw onboard sensor signals."""


def recording_configs(
    rec: Recording, vehicle: Path | None, line: Path | None
) -> tuple[VehicleConfig, LineConfig]:
    """The configs a command uses: files given as options, else the recording's embedded
    TOML, else the defaults."""
    src = rec.path or "<recording>"
    if vehicle is not None:
        v = load_vehicle(vehicle)
    elif rec.vehicle_toml:
        v = vehicle_from_toml_text(rec.vehicle_toml, f"{src} (embedded vehicle.toml)")
    else:
        v = VehicleConfig()
    if line is not None:
        ln = load_line(line)
    elif rec.line_toml:
        ln = line_from_toml_text(rec.line_toml, f"{src} (embedded line.toml)")
    else:
        ln = LineConfig()
    return v, ln


@app.command()
def info(
    path: Annotated[Path, typer.Argument(help="Recording (.parquet or .csv).")],
) -> None:
    """Summarise a recording: duration [s], sample rate [Hz], channels, time gaps, truth."""
    rec = read_recording(path)
    s = summarize(rec)
    table = Table(title=f"{path}", show_header=False)
    for key in (
        "kind",
        "rows",
        "duration_s",
        "sample_rate_hz",
        "time_gaps",
        "largest_time_gap_s",
        "embedded_config",
    ):
        val = s[key]
        table.add_row(key, f"{val:.6g}" if isinstance(val, float) else str(val))
    table.add_row("channels", ", ".join(s["channels"]) or "none")  # type: ignore[arg-type]
    table.add_row("truth", ", ".join(s["truth"]) or "none")  # type: ignore[arg-type]
    console.print(table)


@app.command()
def defaults(
    which: Annotated[str, typer.Argument(help="vehicle or line")] = "vehicle",
) -> None:
    """Print the default vehicle.toml or line.toml (every key, with its default value)."""
    from maglev_spd.config import LineConfig, VehicleConfig, to_toml_text
    from maglev_spd.errors import ConfigError

    if which not in ("vehicle", "line"):
        raise ConfigError(f"defaults {which!r}: choose vehicle or line")
    model = VehicleConfig() if which == "vehicle" else LineConfig()
    typer.echo(to_toml_text(model), nl=False)


def _register_subcommands() -> None:
    # Subsystem commands live beside their subsystem; importing registers them on `app`.
    from maglev_spd import (  # noqa: F401
        cli_calibrate,
        cli_demo,
        cli_live,
        cli_longstator,
        cli_shortstator,
    )


def main(argv: list[str] | None = None) -> None:
    """Entry point: run the app, turning user mistakes into one line and exit code 2."""
    _register_subcommands()
    try:
        app(args=argv, standalone_mode=False)
    except SpdError as exc:
        err_console.print(f"[bold red]error:[/] {exc}", highlight=False, soft_wrap=True)
        sys.exit(2)
    except typer.Exit as exc:
        sys.exit(exc.exit_code)
    except typer.Abort:
        err_console.print("aborted")
        sys.exit(130)
    except Exception as exc:
        # typer's (vendored click) usage errors: they know how to show themselves.
        show = getattr(exc, "show", None)
        if callable(show) and hasattr(exc, "exit_code"):
            show()
            sys.exit(2)
        raise


if __name__ == "__main__":  # python -m maglev_spd.cli
    # The subcommand modules register on maglev_spd.cli.app, which under -m is a different
    # module object from this __main__: run that one's main.
    from maglev_spd import cli as _cli

    _cli.main()
