"""Figures analogous to paper B's Figs. 2, 5 and 6 (matplotlib, Agg backend).

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> t = np.arange(100) / 5000.0
>>> cols = {"t": t, **{f"point1_gap{j}": np.full(100, 8.0) for j in range(1, 5)},
...         "truth_speed_mps": np.ones(100), "truth_position_m": t}
>>> ev = {"t": np.array([0.01]), "point": np.array([1]), "speed_mps": np.array([1.0]),
...       "position_m": np.array([0.01])}
>>> out = pathlib.Path(tempfile.mkdtemp())
>>> sorted(p.name for p in write_gap_figures(cols, ev, out))
['fig2_probes_over_joint.png', 'fig5_speed.png', 'fig6_position.png']
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from maglev_spd.outputs import save_figure

__all__ = ["write_gap_figures"]


def write_gap_figures(
    columns: Mapping[str, np.ndarray],
    events: Mapping[str, np.ndarray],
    out_dir: Path,
    point: int = 1,
    window_s: float | None = None,
) -> list[Path]:
    """Write Fig. 2 (four probes over a joint), Fig. 5 (speed), Fig. 6 (position) PNGs."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = np.asarray(columns["t"], dtype=float)
    ev_t = np.asarray(events["t"], dtype=float)
    sel = np.asarray(events["point"]) == point
    paths = []
    # Fig. 2: the four probes of one point around its first joint
    fig, ax = plt.subplots(figsize=(7, 3.5))
    centre = ev_t[sel][0] if sel.any() else t[len(t) // 2]
    speed = abs(float(np.asarray(events["speed_mps"])[sel][0])) if sel.any() else 1.0
    half = window_s or min(max(0.6 / max(speed, 0.1), 0.01), 2.0)
    k = (t >= centre - 0.3 * half) & (t <= centre + half)
    j = 1
    while f"point{point}_gap{j}" in columns:
        ax.plot(t[k], np.asarray(columns[f"point{point}_gap{j}"])[k], label=f"gap {j}")
        j += 1
    ax.set_xlabel("t [s]")
    ax.set_ylabel("levitation gap reading [mm]")
    ax.set_title(f"Point {point}: the four probes over a rail joint (cf. paper B Fig. 2)")
    ax.legend()
    fig.tight_layout()
    paths.append(out_dir / "fig2_probes_over_joint.png")
    save_figure(fig, paths[-1], dpi=110)
    plt.close(fig)
    # Fig. 5 / Fig. 6
    for name, col, truth, unit, scale in (
        ("fig5_speed.png", "speed_mps", "truth_speed_mps", "speed [km/h]", 3.6),
        ("fig6_position.png", "position_m", "truth_position_m", "position [m]", 1.0),
    ):
        fig, ax = plt.subplots(figsize=(7, 3.5))
        if truth in columns:
            ax.plot(t, np.asarray(columns[truth]) * scale, "-", lw=1.2, label="true")
        ax.plot(
            ev_t[sel],
            np.asarray(events[col])[sel] * scale,
            "o",
            mfc="none",
            ms=4,
            label=f"computed at joints (point {point})",
        )
        ax.set_xlabel("t [s]")
        ax.set_ylabel(unit)
        ax.set_title(
            "Computed vs true "
            + unit.split()[0]
            + (" (cf. paper B Fig. 5)" if "speed" in col else " (cf. paper B Fig. 6)")
        )
        ax.legend()
        fig.tight_layout()
        paths.append(out_dir / name)
        save_figure(fig, paths[-1], dpi=110)
        plt.close(fig)
    return paths
