"""The short-stator demo: simulate the default scenario, run ``gaps``, evaluate, draw figures.

Examples
--------
>>> import tempfile, pathlib
>>> summary = run_shortstator_demo(pathlib.Path(tempfile.mkdtemp()))  # doctest: +SKIP
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.evaluation.figures_shortstator import write_gap_figures
from maglev_spd.evaluation.shortstator import evaluate_gaps
from maglev_spd.recording import write_recording, write_table
from maglev_spd.shortstator.joint_table import joint_table_path, write_joint_table
from maglev_spd.shortstator.pipeline import EVENTS_COLUMNS, analyze_gaps
from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator

__all__ = ["run_shortstator_demo"]


def run_shortstator_demo(out_dir: Path) -> dict[str, Any]:
    """Default scenario (constant 60 km/h over 300 m, points 1, 2, 11, 30 of the default
    3-car train); writes recording, joints, events and Figs. 2/5/6 into ``out_dir`` and
    returns headline metrics."""
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    v, ln = VehicleConfig(), LineConfig()
    sc = ShortStatorScenario(
        motion="constant", speed_kmh=60.0, distance_m=300.0, points=[1, 2, 11, 30], seed=0
    )
    sim = simulate_shortstator(v, ln, sc)
    c = sim.recording.columns
    write_recording(sim.recording, out_dir / "shortstator.parquet")
    write_joint_table(sim.joints, joint_table_path(out_dir / "shortstator.parquet"))
    chans = {p: [c[f"point{p}_gap{j}"] for j in range(1, 5)] for p in sim.points}
    ev = analyze_gaps(c["t"], chans, v, ln, initial_position_m=float(c["truth_position_m"][0]))
    write_table({k: ev[k] for k in EVENTS_COLUMNS}, out_dir / "shortstator_events.parquet")
    m = evaluate_gaps(ev, c, sim.joints, v)
    write_gap_figures(c, ev, out_dir)
    return {
        "joint_recall": m["recall"],
        "joint_precision": m["precision"],
        "speed_err_kmh_median": m["speed_err_kmh"]["median"],
        "speed_err_kmh_p99": m["speed_err_kmh"]["p99"],
        "position_err_m_max": m["position_err_m"]["max"],
        "width_err_mm_median": m["width_err_mm"]["median"],
        "step_err_mm_median": m["step_err_mm"]["median"],
        "events": m["events"],
        "recording_s": float(c["t"][-1] - c["t"][0]),
        "run_time_s": time.perf_counter() - t0,
    }
