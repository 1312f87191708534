"""``maglev-spd calibrate``: commissioning estimates written into a vehicle.toml."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from maglev_spd.cli import app, console, recording_configs
from maglev_spd.errors import ConfigError


@app.command()
def calibrate(
    recording: Annotated[Path, typer.Argument(help="Long-stator recording (.parquet/.csv).")],
    out: Annotated[Path, typer.Option("-o", "--out", help="vehicle.toml to write.")],
    vehicle: Annotated[
        Path | None,
        typer.Option(help="Base vehicle.toml (geometry from drawings; default: embedded)."),
    ] = None,
) -> None:
    """Estimate what a user would otherwise guess and write a complete vehicle.toml.

    From a long-stator recording: the sample period [s], the sensor pair's fractional phase
    offset [deg] and each sensor's count edge (offset from the phase wrap [deg] and register
    lag [samples]), each with its uncertainty and evidence as a comment. A recording too
    short or too still to estimate from is refused (exit 2). Short-stator recordings are
    not served yet.

    Example: maglev-spd calibrate run.parquet -o vehicle.toml --vehicle drawings.toml
    """
    from maglev_spd.config import to_toml_text, vehicle_from_toml_text
    from maglev_spd.longstator.calibration import calibrate_longstator, calibrated_vehicle_toml
    from maglev_spd.recording import check_longstator, check_time, read_recording

    rec = read_recording(recording)
    if rec.kind != "longstator":
        raise ConfigError(
            f"{recording}: calibrate serves long-stator recordings (s1_phase ... s2_count); "
            "gap-sensor calibration is not available yet"
        )
    check_time(rec)
    check_longstator(rec)
    if out.resolve() == recording.resolve() or (vehicle and out.resolve() == vehicle.resolve()):
        raise ConfigError(f"{out}: the output would overwrite an input")
    v, _ = recording_configs(rec, vehicle, None)
    cal = calibrate_longstator(rec.columns, v.longstator)
    text = calibrated_vehicle_toml(cal, to_toml_text(v), v.longstator)
    vehicle_from_toml_text(text, str(out))  # what is written must load
    out.write_text(text)
    console.print(
        f"sample period {cal.sample_period_s:.6g} s; pair offset {cal.pair_offset_deg:+.3f} "
        f"+- {cal.pair_offset_std_deg:.3f} deg"
    )
    for i, e in enumerate(cal.edges, start=1):
        console.print(
            f"sensor {i}: count edge {e.edge_offset_deg:+.2f} +- {e.edge_offset_std_deg:.2f} deg, "
            f"register lag {e.register_lag_samples:.2f} +- {e.register_lag_std_samples:.2f} "
            f"samples ({e.count_steps} count steps)"
        )
    console.print(f"wrote {out}")
