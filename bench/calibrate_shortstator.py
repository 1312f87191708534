"""``maglev-spd calibrate`` on randomised short-stator sensors, scored against their truth.

Cases are :func:`random_shortstator.draw_case`'s (uneven 4-probe layouts 20-100 mm apart,
per-probe lag, gain, offset, footprint family and size, bump law, saturation, panel sets,
one faulty probe in a third of the cases). Per estimated quantity, the error against the
simulator's truth pooled over the probes of every calibrated point:

- offset [mm]: where lag and offset were separated, against the probe's geometric
  offset; elsewhere the estimate is the effective offset ``D + mean(v) Δδ`` at the
  recording's speeds, scored against that;
- delay [µs]: the probe's mean response delay, ``h / (exp(h/τ) - 1)`` for the simulator's
  sampled lag ``τ`` (and the lag ``τ`` itself where the estimate resolves it), apart where
  the timing separated lag and offset (``_sep``: the difference from the reference probe,
  and the delay) and where only the bump shape gave it (``_shape``);
- gain [-] and baseline [mm]: in the relative gauge of the estimate (probe ``j`` reads
  ``g_j s̄ + b_j``, ``s̄`` the mean of the point's healthy probes);
- footprint: the family, the cylinder's diameter and fringe, the Gaussian's FWHM.

The seeds are the development suite's (3000-3023 by default), never the holdout's.

``--foreign DIR`` instead calibrates every folder of a field sample (each with
``recording.parquet``, ``vehicle.toml`` from drawings, ``line.toml``, ``start.txt`` and
perhaps ``joint_map.parquet``), prints the estimates against the drawing's offsets, and
scores ``gaps`` (lsq, with the map where there is one) with the drawing's vehicle.toml and
with the calibrated one from the contract's truth.

Usage: ``python bench/calibrate_shortstator.py [--seeds 3000-3023] [--json F]
[--foreign ../shared/foreign/shortstator]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).parent))

from maglev_spd.errors import RecordingError
from maglev_spd.shortstator.commissioning import calibrate_shortstator
from maglev_spd.simulation.shortstator import simulate_shortstator
from random_shortstator import draw_case


def score_case(seed: int) -> dict[str, Any]:
    """Every estimate's error against the truth of case ``seed``."""
    vehicle, line, sc, faults = draw_case(seed)
    sim = simulate_shortstator(vehicle, line, sc)
    imp = sc.sensor
    assert imp is not None
    h = 1.0 / vehicle.gap_sensor.sample_rate_hz
    lag = np.asarray(imp.lag_s)
    q = np.exp(-h / lag)
    delay = q / (1 - q) * h
    gain, base = np.asarray(imp.gain), np.asarray(imp.offset_mm)
    offs = np.asarray(vehicle.gap_sensor.probe_offsets_mm)
    out: dict[str, Any] = {
        "seed": seed,
        "case": f"{sc.motion}/{sc.speed_kmh:.0f}kmh/{imp.footprint}",
    }
    names = ("offset_sep_mm", "offset_eff_mm", "delay_diff_sep_us", "delay_sep_us")
    names += ("delay_shape_us", "lag_sep_us", "lag_shape_us", "gain", "baseline_mm")
    errs: dict[str, list[float]] = {k: [] for k in names}
    t0 = time.perf_counter()
    try:
        cal = calibrate_shortstator(sim.recording.columns, vehicle, line)
    except RecordingError as exc:
        out["refused"] = str(exc)
        return out | {"errors": errs}
    out["seconds"] = round(time.perf_counter() - t0, 2)
    out["refused_points"] = list(cal.refused)
    fp_rows = []
    for pc in cal.points:
        tm = pc.timing
        healthy = pc.relative.healthy
        truly_bad = {pr for pt, pr, _ in faults if pt == pc.point}
        g_rel = gain / gain[healthy].mean()
        b_rel = base - g_rel * base[healthy].mean()
        r = tm.reference_probe - 1
        v = np.abs(tm.crossing_speed_mps[np.isfinite(tm.crossing_speed_mps)])
        for j, pr in enumerate(tm.probes):
            if not np.isfinite(pr.offset_mm) or (j + 1) in truly_bad:
                continue
            errs["gain"].append(float(pc.relative.gain[j] - g_rel[j]))
            errs["baseline_mm"].append(float(pc.relative.baseline_mm[j] - b_rel[j]))
            if j != r:
                if tm.separable:
                    errs["offset_sep_mm"].append(float(pr.offset_mm - offs[j]))
                else:
                    eff = offs[j] + 1000.0 * float(np.mean(v)) * (delay[j] - delay[r])
                    errs["offset_eff_mm"].append(float(pr.offset_mm - eff))
            kind = "sep" if tm.separable else "shape"
            if np.isfinite(pr.delay_s):
                errs[f"delay_{kind}_us"].append(1e6 * float(pr.delay_s - delay[j]))
            if np.isfinite(pr.lag_s):
                errs[f"lag_{kind}_us"].append(1e6 * float(pr.lag_s - lag[j]))
            if tm.separable and j != r:
                errs["delay_diff_sep_us"].append(
                    1e6 * float(pr.delay_difference_s - (delay[j] - delay[r]))
                )
        fp = pc.footprint
        if fp is not None:
            size = fp.fwhm_mm if fp.model == "gaussian" else fp.diameter_mm
            fp_rows.append(
                {
                    "point": pc.point,
                    "family_ok": fp.model == imp.footprint,
                    "size_err_mm": size - imp.diameter_mm,
                    "fringe_err_mm": fp.fringe_mm - imp.fringe_mm
                    if fp.model == "cylinder"
                    else None,
                }
            )
        out.setdefault("separable", []).append(tm.separable)
    out["footprint"] = fp_rows
    return out | {"errors": errs}


def foreign(root: Path) -> None:
    """Calibrate each folder of ``root`` and compare ``gaps`` with and without it."""
    from maglev_spd.config import load_line, load_vehicle, vehicle_from_toml_text
    from maglev_spd.evaluation.contract_shortstator import evaluate_joint_events_contract
    from maglev_spd.recording import read_recording, shortstator_channels
    from maglev_spd.shortstator.commissioning import calibrated_gap_sensor_toml
    from maglev_spd.shortstator.joint_table import read_joint_table
    from maglev_spd.shortstator.run import run_gaps

    for folder in sorted(p for p in root.iterdir() if (p / "recording.parquet").exists()):
        rec = read_recording(folder / "recording.parquet")
        drawing = load_vehicle(folder / "vehicle.toml")
        line = load_line(folder / "line.toml")
        jpath = folder / "joint_map.parquet"
        jm = read_joint_table(jpath) if jpath.exists() else None
        x0 = float((folder / "start.txt").read_text().split("=")[-1])
        t0 = time.perf_counter()
        cal = calibrate_shortstator(rec.columns, drawing, line)
        calibrated = vehicle_from_toml_text(calibrated_gap_sensor_toml(cal, drawing))
        print(f"== {folder.name}: calibrated in {time.perf_counter() - t0:.1f} s")
        for pc in cal.points:
            tm = pc.timing
            offs = " ".join(f"{p.offset_mm:7.2f}" for p in tm.probes)
            dl = " ".join(f"{1e6 * p.delay_s:5.0f}" for p in tm.probes)
            fp = pc.footprint
            shape = "-" if fp is None else f"{fp.model} D {fp.diameter_mm:.1f} F {fp.fwhm_mm:.1f}"
            print(
                f"  point {pc.point}: {tm.crossings} crossings, separable {tm.separable}; "
                f"offsets {offs} mm (drawing {drawing.gap_sensor.probe_offsets_mm}); "
                f"delays {dl} us; gains {np.round(pc.relative.gain, 4).tolist()}; {shape}; "
                f"{'; '.join(pc.notes)}"
            )
        for name, v in (("drawing", drawing), ("calibrated", calibrated)):
            ev = run_gaps(rec, v, line, joint_map=jm, initial_position_m=x0, speed="lsq")
            points = sorted(shortstator_channels(rec))
            m = evaluate_joint_events_contract(ev, rec.columns, v, jm, [], points)
            se = m["speed_err_kmh"]["all"]
            print(
                f"  gaps with the {name:10s} vehicle.toml: {m['events']} events, speed error "
                f"p50 {se['p50']:.3f} p99 {se['p99']:.3f} km/h, position p99 "
                f"{m['position_err_m']['p99']:.3f} m"
            )


def _stats(x: list[float]) -> str:
    if not x:
        return "-"
    a = np.abs(np.asarray(x))
    return f"n={len(a)} p50 {np.median(a):.3g} max {a.max():.3g}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="3000-3023", help="a-b (inclusive) or a,b,c")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--foreign", type=Path, help="a field sample's root folder instead")
    args = ap.parse_args()
    if args.foreign is not None:
        foreign(args.foreign)
        return
    if "-" in args.seeds:
        a, b = (int(x) for x in args.seeds.split("-"))
        seeds = list(range(a, b + 1))
    else:
        seeds = [int(x) for x in args.seeds.split(",")]
    rows = []
    for seed in seeds:
        row = score_case(seed)
        rows.append(row)
        brief = {k: _stats(v) for k, v in row["errors"].items() if v}
        print(seed, row["case"], row.get("refused", ""), row.get("separable"), brief, flush=True)
    pooled: dict[str, list[float]] = {}
    for row in rows:
        for k, v in row["errors"].items():
            pooled.setdefault(k, []).extend(v)
    fps = [f for row in rows for f in row.get("footprint", [])]
    print(f"\n{len(seeds)} seeds, {sum('refused' in r for r in rows)} refused")
    for k, v in pooled.items():
        print(f"{k:15s} {_stats(v)}")
    if fps:
        print(f"footprint family right {sum(f['family_ok'] for f in fps)}/{len(fps)} points")
        size = [f["size_err_mm"] for f in fps if f["family_ok"]]
        print(f"footprint size (D or FWHM) mm  {_stats(size)}")
        fr = [f["fringe_err_mm"] for f in fps if f["family_ok"] and f["fringe_err_mm"] is not None]
        print(f"cylinder fringe mm             {_stats(fr)}")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1, default=float))


if __name__ == "__main__":
    main()
