"""``maglev-spd calibrate``: commissioning estimates written into a vehicle.toml."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from maglev_spd.cli.root import app, console
from maglev_spd.errors import ConfigError

if TYPE_CHECKING:
    from maglev_spd.recording import Recording


@app.command()
def calibrate(
    recording: Annotated[
        Path, typer.Argument(help="Long- or short-stator recording (.parquet/.csv).")
    ],
    out: Annotated[Path, typer.Option("-o", "--out", help="vehicle.toml to write.")],
    vehicle: Annotated[
        Path | None,
        typer.Option(help="Base vehicle.toml (geometry from drawings; default: embedded)."),
    ] = None,
    line: Annotated[
        Path | None,
        typer.Option(
            help="line.toml (short-stator: its panel lengths fix the probe offsets' scale; "
            "default: embedded)."
        ),
    ] = None,
) -> None:
    """Estimate what a user would otherwise guess and write a complete vehicle.toml.

    From a long-stator recording: the sample period [s], the sensor pair's fractional phase
    offset [deg] and each sensor's count edge (offset from the phase wrap [deg] and register
    lag [samples]), each with its uncertainty and evidence as a comment.

    From a short-stator recording (gap channels point{p}_gap{j}), per levitation point:
    each probe's offset along the track [mm], effective delay and first-order lag [s]
    (told apart from the offset only where the speed varies), gain and baseline relative
    to the probes' mean, and the bump footprint (cylinder with fringe or Gaussian, its
    size) — see docs/shortstator.md. A recording too short or too still to estimate from
    is refused (exit 2).

    Example: maglev-spd calibrate run.parquet -o vehicle.toml --vehicle drawings.toml
    """
    from maglev_spd.config import recording_configs, to_toml_text, vehicle_from_toml_text
    from maglev_spd.longstator.calibration import calibrate_longstator, calibrated_vehicle_toml
    from maglev_spd.recording import check_longstator, check_time, read_recording

    rec = read_recording(recording)
    if rec.kind not in ("longstator", "shortstator"):
        raise ConfigError(
            f"{recording}: neither a long-stator (s1_phase ... s2_count) nor a short-stator "
            "(point{p}_gap{j}) recording"
        )
    check_time(rec)
    inputs = [p.resolve() for p in (recording, vehicle, line) if p is not None]
    if out.resolve() in inputs:
        raise ConfigError(f"{out}: the output would overwrite an input")
    if rec.kind == "shortstator":
        _calibrate_gap_sensor(rec, out, vehicle, line)
        return
    check_longstator(rec)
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
        console.print(f"sensor {i}: count edge {e.describe()}")
    console.print(f"wrote {out}")


def _calibrate_gap_sensor(
    rec: Recording, out: Path, vehicle: Path | None, line: Path | None
) -> None:
    """The short-stator branch of :func:`calibrate`."""
    from maglev_spd.config import recording_configs, vehicle_from_toml_text
    from maglev_spd.recording import check_sample_rate
    from maglev_spd.shortstator.commissioning import (
        calibrate_shortstator,
        calibrated_gap_sensor_toml,
    )

    v, ln = recording_configs(rec, vehicle, line)
    check_sample_rate(rec.t, v.gap_sensor.sample_rate_hz, rec.path)
    cal = calibrate_shortstator(rec.columns, v, ln)
    text = calibrated_gap_sensor_toml(cal, v)
    vehicle_from_toml_text(text, str(out))  # what is written must load
    out.write_text(text)
    for reason in cal.refused:
        console.print(f"not calibrated: {reason}", highlight=False)
    for pc in cal.points:
        tm = pc.timing
        sep = "lag and offset separated" if tm.separable else "lag and offset NOT separable"
        fp = pc.footprint
        shape = "footprint not fitted" if fp is None else f"footprint {fp.model}"
        console.print(
            f"point {pc.point}: {tm.crossings} crossings, {sep}, {shape}", highlight=False
        )
        for j, pr in enumerate(tm.probes, start=1):
            if pr.offset_mm != pr.offset_mm:  # NaN: left out
                console.print(f"  probe {j}: not estimated", highlight=False)
                continue
            console.print(
                f"  probe {j}: offset {pr.offset_mm:.2f} +- {pr.offset_std_mm:.2f} mm, delay "
                f"{pr.delay_s * 1e6:.0f} +- {pr.delay_std_s * 1e6:.0f} us, gain "
                f"{pc.relative.gain[j - 1]:.4f}, baseline {pc.relative.baseline_mm[j - 1]:+.3f} mm",
                highlight=False,
            )
    console.print(f"wrote {out}")
