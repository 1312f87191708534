"""Figures analogous to paper B's Figs. 2, 5 and 6 (matplotlib, Agg backend).

Time runs in seconds since the recording's first sample; ``span_s`` (``report-gaps
--window T0:T1``) limits every figure to that window. Where the recording has truth
(``truth_speed_mps``, ``truth_position_m``), Figs. 5 and 6 draw it and the error of each
joint event below; where it has none, the error panel says so, and nothing is called
"true". Events whose status is not ``ok`` are drawn apart (flagged), and a point's fault
rows (no speed) as vertical marks. Legends sit outside the data.

Examples
--------
>>> import numpy as np, tempfile, pathlib
>>> t = np.arange(100) / 5000.0
>>> cols = {"t": t, **{f"point1_gap{j}": np.full(100, 8.0) for j in range(1, 5)},
...         "truth_speed_mps": np.ones(100), "truth_position_m": t}
>>> ev = {"t": np.array([0.01]), "point": np.array([1]), "speed_mps": np.array([1.0]),
...       "position_m": np.array([0.01]), "status": np.array(["ok"])}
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

from maglev_spd.config import VehicleConfig
from maglev_spd.evaluation.figure_window import window_rows
from maglev_spd.outputs import save_figure

__all__ = ["NO_TRUTH_NOTE", "write_gap_figures"]

#: What an error panel says when the recording has no truth for it.
NO_TRUTH_NOTE = "no truth in this recording: the {what} error cannot be shown"
XLABEL = "time since the recording's start [s]"


def _legend(ax: plt.Axes) -> None:
    """The legend outside the data, right of the axes."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="small")


def _no_truth(ax: plt.Axes, what: str) -> None:
    ax.text(
        0.5,
        0.5,
        NO_TRUTH_NOTE.format(what=what),
        transform=ax.transAxes,
        ha="center",
        va="center",
        color="gray",
    )
    ax.set(yticks=[])


def _save(fig: plt.Figure, path: Path) -> Path:
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def _probe_labels(n: int, vehicle: VehicleConfig | None) -> list[str]:
    """``probe j`` with its offset from probe 1 [mm] where the vehicle gives it."""
    offsets = None if vehicle is None else vehicle.gap_sensor.probe_offsets_mm
    if offsets is None or len(offsets) != n:
        return [f"probe {j}" for j in range(1, n + 1)]
    return [f"probe {j} ({float(o) - float(offsets[0]):.0f} mm)" for j, o in enumerate(offsets, 1)]


def write_gap_figures(
    columns: Mapping[str, np.ndarray],
    events: Mapping[str, np.ndarray],
    out_dir: Path,
    point: int = 1,
    window_s: float | None = None,
    vehicle: VehicleConfig | None = None,
    span_s: tuple[float, float] | None = None,
) -> list[Path]:
    """Write Fig. 2 (the probes of ``point`` over its first joint), Fig. 5 (speed at the
    joints) and Fig. 6 (position at the joints) as PNGs; returns their paths.

    Parameters
    ----------
    columns
        The recording's columns (``t`` [s], ``point{p}_gap{j}`` [mm], optional truth).
    events
        Joint events of ``gaps`` (``t``, ``point``, ``speed_mps``, ``position_m``,
        ``status``; ``position_std_m`` drawn as error bars where present).
    out_dir
        Directory for the PNGs.
    point
        Levitation point to show.
    window_s
        Length of Fig. 2's window after the joint [s] (default: 0.6 m of travel at the
        event's speed, 0.01-2 s).
    vehicle
        For the probes' offsets in Fig. 2's legend.
    span_s
        ``(T0, T1)`` [s since the first sample]: the window the figures show (Fig. 2: its
        first joint); default the whole recording.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    t = np.asarray(columns["t"], dtype=float)
    t0 = float(t[0]) if len(t) else 0.0
    ts = t - t0
    sel = np.asarray(events["point"]) == point
    if span_s is not None:
        rows = window_rows(t, span_s)
        columns = {k: np.asarray(c)[rows] for k, c in columns.items()}
        ts = ts[rows]
        ev_all = np.asarray(events["t"], dtype=float) - t0
        sel = sel & (ev_all >= span_s[0]) & (ev_all <= span_s[1])
    ev_t = np.asarray(events["t"], dtype=float)[sel] - t0
    n_ev = len(ev_t)
    status = (
        np.asarray(events["status"]).astype(str)[sel] if "status" in events else np.full(n_ev, "ok")
    )
    fault = np.char.startswith(status, "fault")
    ok = np.char.startswith(status, "ok")
    flagged = ~ok & ~fault
    speed = np.asarray(events["speed_mps"], dtype=float)[sel]
    paths = [
        _fig2(columns, ts, ev_t, speed, fault, point, window_s, vehicle, out_dir),
    ]
    pos_std = (
        np.asarray(events["position_std_m"], dtype=float)[sel]
        if "position_std_m" in events
        else np.zeros(n_ev)
    )
    for name, col, truth, what, unit, scale, paper in (
        ("fig5_speed.png", "speed_mps", "truth_speed_mps", "speed", "km/h", 3.6, 5),
        ("fig6_position.png", "position_m", "truth_position_m", "position", "m", 1.0, 6),
    ):
        val = np.asarray(events[col], dtype=float)[sel] * scale
        has_truth = truth in columns
        fig, axs = plt.subplots(
            2, 1, figsize=(9, 5), sharex=True, gridspec_kw={"height_ratios": [3, 2]}
        )
        ax = axs[0]
        if has_truth:
            ax.plot(ts, np.asarray(columns[truth], float) * scale, "-", lw=1.0, label="truth")
        for mask, style, label in (
            (ok, {"marker": "o", "mfc": "none", "color": "C1"}, "event, ok"),
            (flagged, {"marker": "s", "mfc": "none", "color": "C3"}, "event, flagged"),
        ):
            mask = mask & np.isfinite(val)
            if not mask.any():
                continue
            yerr = pos_std[mask] if col == "position_m" and np.any(pos_std[mask] > 0) else None
            ax.errorbar(ev_t[mask], val[mask], yerr=yerr, ls="none", ms=4, label=label, **style)
        blank = ~fault & ~np.isfinite(val)
        if blank.any():  # e.g. a start still being found on the joint map
            ax.plot(
                ev_t[blank],
                np.full(int(blank.sum()), 0.03),
                "|",
                ms=10,
                color="C7",
                transform=ax.get_xaxis_transform(),
                label=f"event without a {what}",
            )
        for k, tf in enumerate(ev_t[fault]):
            ax.axvline(
                tf, color="C3", lw=0.6, alpha=0.5, label="fault row (no speed)" if k == 0 else None
            )
        if not n_ev:
            ax.text(0.5, 0.5, f"no joint events of point {point}", transform=ax.transAxes,
                    ha="center", va="center", color="gray")  # fmt: skip
        ylabel = "speed [km/h]" if col == "speed_mps" else "train reference position [m]"
        title = f"{what.capitalize()} at the joints, point {point}"
        title += " vs truth" if has_truth else " (no truth in this recording)"
        ax.set(ylabel=ylabel, title=f"{title} (cf. paper B Fig. {paper})")
        if ax.get_legend_handles_labels()[0]:
            _legend(ax)
        if has_truth and n_ev:
            ref = np.interp(ev_t, ts, np.asarray(columns[truth], float) * scale)
            axs[1].plot(ev_t[~fault], (val - ref)[~fault], "o", ms=3, color="C1")
            axs[1].axhline(0.0, color="gray", lw=0.6)
            axs[1].set(ylabel=f"event − truth [{unit}]")
        elif has_truth:
            axs[1].set(ylabel=f"event − truth [{unit}]")
        else:
            _no_truth(axs[1], what)
        axs[1].set(xlabel=XLABEL)
        fig.tight_layout()
        paths.append(_save(fig, out_dir / name))
    return paths


def _fig2(
    columns: Mapping[str, np.ndarray],
    ts: np.ndarray,
    ev_t: np.ndarray,
    speed: np.ndarray,
    fault: np.ndarray,
    point: int,
    window_s: float | None,
    vehicle: VehicleConfig | None,
    out_dir: Path,
) -> Path:
    """Fig. 2: the probes of ``point`` around its first joint event with a speed."""
    fig, ax = plt.subplots(figsize=(9, 3.5))
    good = np.flatnonzero(~fault & np.isfinite(speed))
    if len(good):
        centre, v = float(ev_t[good[0]]), abs(float(speed[good[0]]))
        where = f"the first joint (event at {centre:.3f} s)"
    else:
        centre, v = float(ts[len(ts) // 2]) if len(ts) else 0.0, 1.0
        where = "no joint event with a speed: the middle of the recording"
    half = window_s or min(max(0.6 / max(v, 0.1), 0.01), 2.0)
    k = (ts >= centre - 0.3 * half) & (ts <= centre + half)
    n = 0
    while f"point{point}_gap{n + 1}" in columns:
        n += 1
    for j, label in enumerate(_probe_labels(n, vehicle), 1):
        ax.plot(ts[k], np.asarray(columns[f"point{point}_gap{j}"], float)[k], lw=1, label=label)
    if len(good):
        ax.axvline(centre, color="gray", ls=":", lw=1, label="joint event time")
    ax.set(
        xlabel=XLABEL,
        ylabel="gap reading [mm]",
        title=f"Point {point}: probes over {where} (cf. paper B Fig. 2)",
    )
    _legend(ax)
    fig.tight_layout()
    return _save(fig, out_dir / "fig2_probes_over_joint.png")
