"""The short-stator chains on the field sample of another sensor model (shared/foreign).

Run: PYTHONPATH=src python bench/foreign_shortstator.py [--root DIR] [--json FILE]
[--initial-speed-mps V]

For every folder of ``DIR`` (default ``/work/shared/foreign/shortstator``) it runs ``gaps``
with the improved chain (``lsq`` speed, ``map`` position where the folder has a joint map,
and ``snap`` without the map) and paper B's chain (``pair`` + ``panel``), and ``fuse`` on
the improved chain's events, through the same functions the command line calls
(:func:`~maglev_spd.shortstator.run.run_gaps`, :func:`~maglev_spd.shortstator.run.
run_fusion`), with nothing but the folder's ``vehicle.toml``, ``line.toml``,
``joint_map.parquet`` and ``start.txt``. It scores them from the contract's truth alone
(:func:`~maglev_spd.evaluation.contract_shortstator.evaluate_joint_events_contract`) and
prints one table: speed error p50/p99 by band of true speed, position p99 with and without
the map (over every event, and over the events whose status carries no positioner's caveat,
with the count of those more than 0.5 m off: silent position errors), the fused track's
position and speed p99, the false-fault rate (healthy probes named faulty or inconsistent,
per healthy probe-crossing) and false alarms, joint recall and wrongly named joints.

The truly faulty probes are those the folders' README describes (``TRUTH_FAULTS``); they
decide only which probe marks count as false.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

from maglev_spd.config import load_line, load_vehicle
from maglev_spd.evaluation.contract_shortstator import (
    SPEED_BANDS_KMH,
    evaluate_joint_events_contract,
    evaluate_track_contract,
)
from maglev_spd.recording import read_recording, shortstator_channels
from maglev_spd.shortstator.joint_table import read_joint_table
from maglev_spd.shortstator.run import run_fusion, run_gaps

ROOT = Path("/work/shared/foreign/shortstator")
#: (point, probe, onset after the first sample [s]) per folder, from the sample's README
TRUTH_FAULTS: dict[str, list[tuple[int, int, float]]] = {
    "ss02_fault1": [(1, 2, 7.7)],
    "ss03_fault2": [(1, 1, 0.0), (1, 2, 0.0)],
}
#: chain name → (speed, position); ``map`` only where the folder has a joint map
CHAINS = {"lsq+map": ("lsq", "map"), "lsq+snap": ("lsq", "snap"), "pair+panel": ("pair", "panel")}


def run_folder(folder: Path, initial_speed_mps: float | None = None) -> dict[str, Any]:
    """All chains on one folder: their metrics and the fused track's; ``initial_speed_mps``
    as ``gaps --initial-speed-mps`` (``None``: hold the first measured speed)."""
    rec = read_recording(folder / "recording.parquet")
    vehicle = load_vehicle(folder / "vehicle.toml")
    line = load_line(folder / "line.toml")
    jpath = folder / "joint_map.parquet"
    jm = read_joint_table(jpath) if jpath.exists() else None
    x0 = float((folder / "start.txt").read_text().split("=")[-1])
    faults = TRUTH_FAULTS.get(folder.name, [])
    points = sorted(shortstator_channels(rec))
    out: dict[str, Any] = {}
    for name, (speed, position) in CHAINS.items():
        if position == "map" and jm is None:
            continue
        t0 = time.perf_counter()
        try:
            ev = run_gaps(
                rec,
                vehicle,
                line,
                joint_map=jm if position == "map" else None,
                initial_position_m=x0,
                initial_speed_mps=initial_speed_mps,
                speed=speed,
                position=position,
            )
        except Exception as exc:  # a refusal is a result too
            out[name] = {"error": f"{type(exc).__name__}: {exc}"}
            continue
        if position != "map":  # ``joint`` is then a running number, not the map's id
            ev = {k: v for k, v in ev.items() if k != "joint"}
        m = evaluate_joint_events_contract(ev, rec.columns, vehicle, jm, faults, points)
        m["seconds"] = time.perf_counter() - t0
        if speed == "lsq" and (position == "map" or jm is None):
            tr = run_fusion(rec, ev, vehicle)
            m["track"] = evaluate_track_contract(tr, rec.columns)
        out[name] = m
    return out


def _fmt(x: float, nd: int = 2) -> str:
    return "-" if x != x else f"{x:.{nd}f}"


def table(results: dict[str, dict[str, Any]]) -> str:
    """One row per folder and chain."""
    bands = [f"{lo:g}-{hi:g}" for lo, hi in SPEED_BANDS_KMH]
    head = (
        f"{'folder':<13} {'chain':<10} {'ev':>4} "
        + " ".join(f"{'v' + b:>13}" for b in bands)
        + f" {'v p99 all':>9} {'x p99 m':>9} {'x ok p99':>9} {'silent':>6}"
        + f" {'trk x p99':>9} {'trk v p99':>9}"
        + f" {'falsefault':>10} {'alarms':>6} {'recall':>6} {'wrong':>5}"
    )
    lines = [
        head,
        " " * 29 + "(speed error p50/p99 by true speed band [km/h]; track v in km/h)",
    ]
    for folder, chains in results.items():
        for name, m in chains.items():
            if "error" in m:
                lines.append(f"{folder:<13} {name:<10} refused: {m['error']}")
                continue
            se = m["speed_err_kmh"]
            cells = " ".join(f"{_fmt(se[b]['p50']) + '/' + _fmt(se[b]['p99']):>13}" for b in bands)
            tr = m.get("track")
            lines.append(
                f"{folder:<13} {name:<10} {m['events']:>4} {cells}"
                f" {_fmt(se['all']['p99']):>9} {_fmt(m['position_err_m']['p99'], 3):>9}"
                f" {_fmt(m['position_err_unflagged_m']['p99'], 3):>9}"
                f" {m['silent_position_errors']:>6}"
                f" {_fmt(tr['position_err_m']['p99'], 3) if tr else '':>9}"
                f" {_fmt(tr['speed_err_kmh']['p99']) if tr else '':>9}"
                f" {100 * m['false_fault_rate']:>9.2f}% {m['false_alarms']:>6}"
                f" {_fmt(m['recall'], 3):>6} {m['wrong_names'] if m['expected_joints'] else '-':>5}"
            )
    return "\n".join(lines)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", type=Path, default=ROOT)
    ap.add_argument("--json", type=Path, default=None)
    ap.add_argument(
        "--initial-speed-mps",
        type=float,
        default=None,
        help="speed at the first sample (0: the start at a station is at rest); default: "
        "gaps' default, hold the first measured speed",
    )
    args = ap.parse_args()
    results = {
        f.name: run_folder(f, args.initial_speed_mps)
        for f in sorted(args.root.iterdir())
        if (f / "recording.parquet").exists()
    }
    print(table(results))
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
