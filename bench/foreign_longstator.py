"""Score ``switch`` on recordings from another sensor model, from the contract's truth.

Runs every long-stator folder under ``ROOT`` (default ``../shared/foreign/longstator``:
``recording.parquet`` + ``vehicle.toml``, geometry only) through the chosen algorithms and
scores each with :func:`~maglev_spd.evaluation.longstator_contract.evaluate_switching_contract`.

Usage: ``python bench/foreign_longstator.py [ROOT] [--algorithms voting,simplified]
[--edge-prior DEG] [--json out.json]``
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from maglev_spd.config import load_vehicle
from maglev_spd.evaluation.longstator_contract import evaluate_switching_contract
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.recording import read_recording

COLUMNS = (
    "count_slips",
    "silent_samples",
    "max_unflagged_excess_deg",
    "alarm_samples_after_start",
    "alarm_share_after_start",
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "root", nargs="?", default=str(Path(__file__).parents[1] / "../shared/foreign/longstator")
    )
    ap.add_argument("--algorithms", default="voting")
    ap.add_argument("--json", default=None)
    ap.add_argument("--edge-prior", type=float, default=None, help="count-edge prior [deg]")
    args = ap.parse_args()
    rows: dict[str, dict[str, object]] = {}
    for folder in sorted(Path(args.root).iterdir()):
        if not (folder / "recording.parquet").exists():
            continue
        rec = read_recording(folder / "recording.parquet")
        v = load_vehicle(folder / "vehicle.toml")
        for name in args.algorithms.split(","):
            switching = v.switching
            if args.edge_prior is not None:
                voting = switching.voting.model_copy(
                    update={"count_edge_misalignment_deg": args.edge_prior}
                )
                switching = switching.model_copy(update={"voting": voting})
            sw = switcher_from_config(v.longstator, switching, name)
            run = run_switching(rec.columns, sw)
            m = evaluate_switching_contract(
                run.output, rec.columns, tooth_slot_period_mm=v.longstator.tooth_slot_period_mm
            ).as_dict()
            est = getattr(sw, "pair_offset_estimate_deg", None)
            m["pair_offset_estimate_deg"] = None if est is None else float(est)
            rows[f"{folder.name}/{name}"] = m
            print(
                f"{folder.name:22s} {name:10s} "
                + "  ".join(
                    f"{c}={m[c]:.4g}" if isinstance(m[c], float) else f"{c}={m[c]}" for c in COLUMNS
                )
                + (f"  offset={m['pair_offset_estimate_deg']:.2f}" if est is not None else "")
            )
    if args.json:
        Path(args.json).write_text(json.dumps(rows, indent=1))


if __name__ == "__main__":
    main()
