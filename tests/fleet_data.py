"""Tiny simulated recordings for the fleet tests (a second of signal each)."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.recording import write_recording
from maglev_spd.shortstator.joint_table import write_joint_table
from maglev_spd.simulation.longstator import simulate_longstator
from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator


def write_longstator(path: Path, seed: int = 1, duration_s: float = 1.0) -> Path:
    """A long-stator recording of ``duration_s`` [s] at ``path``."""
    write_recording(simulate_longstator("constant", seed=seed, duration_s=duration_s), path)
    return path


def write_shortstator(
    path: Path,
    seed: int = 1,
    *,
    joint_map: Mapping[str, np.ndarray] | None = None,
    distance_m: float = 20.0,
    speed_kmh: float = 60.0,
) -> dict[str, np.ndarray]:
    """A short-stator recording (points 1 and 2) at ``path``; returns the line's joints
    (written beside it as ``REC.joints.parquet``)."""
    sc = ShortStatorScenario(
        speed_kmh=speed_kmh,
        distance_m=distance_m,
        line_length_m=200.0,
        points=[1, 2],
        seed=seed,
        joint_map=joint_map,
    )
    sim = simulate_shortstator(VehicleConfig(), LineConfig(), sc)
    write_recording(sim.recording, path)
    write_joint_table(sim.joints, path.with_name(path.stem + ".joints.parquet"))
    return sim.joints
