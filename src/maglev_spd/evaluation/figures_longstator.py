"""Figures for the long-stator system, analogous to paper A's Figs. 5–10 and 12.

Time runs in seconds since the recording's first sample; phases are drawn relative to
sensor 1's converted phase at the window's start (the travel since then, not the
firmware's absolute count). The window is the one asked for (``report --window T0:T1``),
else the samples around sensor 1's first gap crossing. Legends sit right of the data;
without truth the error panel says so.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from maglev_spd.config import VehicleConfig
from maglev_spd.dsp.nlms import NlmsPredictor
from maglev_spd.dsp.swt import CausalSWT
from maglev_spd.evaluation.figure_window import window_rows
from maglev_spd.evaluation.longstator import runs_of
from maglev_spd.evaluation.longstator_contract import first_second_median
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.outputs import save_figure

__all__ = ["write_longstator_figures"]


def _window(
    columns: Mapping[str, np.ndarray], n: int, events: Mapping[str, np.ndarray], half: int = 250
) -> slice:
    """Samples around sensor 1's first gap crossing: from the truth where the recording
    has it, else around the voting switcher's first count correction (a count lost in a
    gap) or first mask; the first ``2 half`` samples when there is none."""
    if "truth_s1_valid" in columns:
        zones = runs_of(~np.asarray(columns["truth_s1_valid"], bool))
        if zones:
            a, b = zones[0]
            mid = (a + b) // 2
            half = max(half, (b - a) // 2 + 150)
            return slice(max(0, mid - half), min(n, mid + half))
    kinds = np.asarray(events["kind"])
    index = np.asarray(events["index"])
    corrected = index[kinds == "count-correction"]
    if len(corrected):  # a count lost in a gap: the mask before it began the distortion
        masks = index[(kinds == "masked") & (index <= corrected[0])]
        mid = (int(masks[-1]) if len(masks) else int(corrected[0]) - half // 2) + half // 4
        return slice(max(0, mid - half), min(n, mid + half))
    masked = index[kinds == "masked"]
    if len(masked):
        mid = int(masked[0])
        return slice(max(0, mid - half), min(n, mid + half))
    return slice(0, min(n, 2 * half))


def _ideal_phase(
    columns: Mapping[str, np.ndarray], p_ha: np.ndarray, modulus: int, tau_mm: float
) -> np.ndarray | None:
    """Sensor 1's ideal converted phase from the truth, in ``p_ha``'s frame, or None.

    From ``truth_count``/``truth_phase_deg`` (our simulator), else from the contract's
    ``truth_position_m`` (``60 x / τ``, its constant offset to sensor 1 taken as the median
    over the first second)."""
    if "truth_count" in columns:
        truth = 60.0 * columns["truth_count"].astype(float) + columns["truth_phase_deg"]
        return truth - 60.0 * modulus * np.round((truth[0] - p_ha[0]) / (60.0 * modulus))
    if "truth_position_m" in columns:
        ideal = 60.0 * np.asarray(columns["truth_position_m"], float) / (tau_mm * 1e-3)
        t = np.asarray(columns["t"], float)
        return ideal + first_second_median(p_ha - ideal, t, np.ones(len(t), bool))
    return None


def _no_truth(ax: plt.Axes) -> None:
    ax.text(
        0.5,
        0.5,
        "no truth in this recording: the output error cannot be shown",
        transform=ax.transAxes,
        ha="center",
        va="center",
        color="gray",
    )
    ax.set(yticks=[])


def _legend(ax: plt.Axes) -> None:
    """The legend outside the data, right of the axes."""
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0, fontsize="small")


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def write_longstator_figures(
    columns: Mapping[str, np.ndarray],
    vehicle: VehicleConfig,
    out_dir: Path,
    span_s: tuple[float, float] | None = None,
) -> list[Path]:
    """Write the figures; returns the paths.

    Parameters
    ----------
    columns
        The recording's columns (``t`` [s], the four long-stator channels, optional truth).
    vehicle
        The configuration the switchers run with.
    out_dir
        Directory for the PNGs.
    span_s
        ``(T0, T1)``: the window [s since the first sample] every figure shows (default:
        around sensor 1's first gap crossing).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sw_cfg = vehicle.switching
    modulus = vehicle.longstator.count_modulus
    p_ha = PhaseConverter(
        modulus, sw_cfg.spike_tolerance_deg, sw_cfg.spike_edge_window_deg
    ).process(columns["s1_phase"], columns["s1_count"])["p_ha"]
    n = len(p_ha)
    # the two-sensor runs first: voting's first mask places the window without truth
    run = run_switching(columns, switcher_from_config(vehicle.longstator, sw_cfg, "simplified"))
    vote = run_switching(columns, switcher_from_config(vehicle.longstator, sw_cfg, "voting"))
    win = (
        window_rows(columns["t"], span_s)
        if span_s is not None
        else _window(columns, n, vote.events)
    )
    t_all = np.asarray(columns["t"], float) - float(columns["t"][0])
    k = t_all[win]  # time since the recording's start [s]
    xlabel = "time since the recording's start [s]"
    truth = _ideal_phase(columns, p_ha, modulus, vehicle.longstator.tooth_slot_period_mm)
    # phases relative to sensor 1's converted phase at the window's start: the travel
    base = float(p_ha[win][0]) if n else 0.0
    paths = []

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(k, p_ha[win] - base, "k-", lw=1, label="converted signal $p_{ha}$ (sensor 1)")
    if truth is not None:
        ax.plot(k, truth[win] - base, "r--", lw=1, label="ideal (truth)")
    ax.set(
        xlabel=xlabel,
        ylabel=f"phase since t = {k[0]:.3f} s [deg]" if len(k) else "phase [deg]",
        title="Converted phase near a joint gap (cf. paper A Fig. 5)",
    )
    _legend(ax)
    paths.append(_save(fig, out_dir / "fig05_converted_signal.png"))

    pred = NlmsPredictor(sw_cfg.nlms_order, eps=sw_cfg.nlms_eps).process(p_ha)
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axs[0].plot(k, p_ha[win] - base, "k-", lw=1, label="$p_{ha}$")
    axs[0].plot(k, pred["prediction"][win] - base, "b--", lw=1, label="NLMS prediction")
    axs[0].set(ylabel="phase since window start [deg]", title="Adaptive prediction (cf. Fig. 6)")
    _legend(axs[0])
    axs[1].plot(k, np.abs(pred["error"][win]), "r-", lw=1)
    axs[1].axhline(sw_cfg.prediction_threshold_deg, color="gray", ls=":", label="threshold")
    axs[1].set(xlabel=xlabel, ylabel="|e(k)| [deg]")
    _legend(axs[1])
    paths.append(_save(fig, out_dir / "fig06_prediction_error.png"))

    swt = CausalSWT(
        sw_cfg.wavelet, sw_cfg.levels, sw_cfg.product_offset_c, sw_cfg.product_threshold
    )
    co = swt.process(p_ha)
    delays = swt.delays

    def aligned(key: str, delay: int) -> np.ndarray:
        # output at n describes index n - delay: shift back for plotting against k
        return np.r_[co[key][delay:], np.full(delay, np.nan)]

    jj = sw_cfg.levels
    fig, axs = plt.subplots(2, 2, figsize=(9, 5), sharex=True)
    a_top = aligned(f"a{jj}", int(delays[-1]))
    axs[0, 0].plot(k, p_ha[win] - base, "k-", lw=0.8)
    axs[0, 0].set(title="signal (scale 0)", ylabel="phase since window start [deg]")
    axs[0, 1].plot(k, a_top[win] - base, "k-", lw=0.8)
    axs[0, 1].set(title=f"scale coefficients $a^{jj}$", ylabel="phase since window start [deg]")
    for col, j in enumerate((jj - 1, jj)):
        axs[1, col].plot(k, aligned(f"d{j}", int(delays[j - 1]))[win], "b-", lw=0.8)
        axs[1, col].set(
            title=f"wavelet coefficients $d^{j}$", xlabel=xlabel, ylabel=f"$d^{j}$ [deg]"
        )
    fig.suptitle("Causal SWT (cf. Fig. 7)")
    paths.append(_save(fig, out_dir / "fig07_swt_coefficients.png"))

    prod = aligned(f"p{jj - 1}", int(delays[-1]))
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(k, prod[win], "b-", lw=1)
    ax.axhline(sw_cfg.product_threshold, color="gray", ls=":", label="T")
    ax.set(
        xlabel=xlabel,
        ylabel="$d^1(k') d^2(k)$ [deg²]",
        yscale="symlog",
        title="Multiscale product (cf. Fig. 8)",
    )
    _legend(ax)
    paths.append(_save(fig, out_dir / "fig08_multiscale_product.png"))

    rec = aligned("reconstruction", int(delays[-1]))
    pred_r = NlmsPredictor(sw_cfg.nlms_order, eps=sw_cfg.nlms_eps).process(co["reconstruction"])
    pr = np.r_[pred_r["prediction"][int(delays[-1]) :], np.full(int(delays[-1]), np.nan)]
    er = np.r_[pred_r["error"][int(delays[-1]) :], np.full(int(delays[-1]), np.nan)]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(k, rec[win] - base, "k-", lw=1, label="thresholded reconstruction")
    ax.plot(k, pr[win] - base, "b--", lw=1, label="prediction")
    ax.set(
        xlabel=xlabel,
        ylabel="phase since window start [deg]",
        title="Reconstructed and predicted signal (cf. Fig. 9)",
    )
    _legend(ax)
    paths.append(_save(fig, out_dir / "fig09_reconstruction.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(k, np.abs(er[win]), "r-", lw=1)
    ax.axhline(sw_cfg.prediction_threshold_deg, color="gray", ls=":", label="threshold")
    ax.set(
        xlabel=xlabel,
        ylabel="|e(k)| [deg]",
        title="Prediction error after wavelet denoising (cf. Fig. 10)",
    )
    _legend(ax)
    paths.append(_save(fig, out_dir / "fig10_denoised_prediction_error.png"))

    # Fig. 12: the two-sensor switching result over both sensors' crossings
    zones = []
    for i in (1, 2):
        key = f"truth_s{i}_valid"
        if key in columns:
            zones += runs_of(~np.asarray(columns[key], bool))
    if zones and span_s is None:
        first = min(z[0] for z in zones[:2] if z)
        last = max(z[1] for z in zones[:2] if z)
        w2 = slice(max(0, first - 150), min(n, last + 150))
    else:
        w2 = win
    k2 = t_all[w2]
    fig, axs = plt.subplots(
        3, 1, figsize=(9, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]}
    )
    axs[0].plot(k2, columns["s1_phase"][w2], "r-", lw=2.2, alpha=0.5, label="sensor 1")
    axs[0].plot(k2, columns["s2_phase"][w2], "b-", lw=0.9, alpha=0.7, label="sensor 2")
    axs[0].plot(k2, run.output["phase_deg"][w2], "k-", lw=1.3, label="paper A (simplified)")
    axs[0].plot(k2, vote.output["phase_deg"][w2], "g:", lw=1.3, label="voting")
    axs[0].set(
        ylabel="phase within the period [deg]", title="Two-sensor switching (cf. paper A Fig. 12)"
    )
    _legend(axs[0])
    if truth is not None:
        axs[1].plot(
            k2,
            (run.output["phase_unwrapped_deg"] - truth)[w2],
            "k-",
            lw=1,
            label="paper A (simplified)",
        )
        axs[1].plot(
            k2, (vote.output["phase_unwrapped_deg"] - truth)[w2], "g-", lw=1, label="voting"
        )
        axs[1].set(ylabel="output error [deg]")
        _legend(axs[1])
    else:
        _no_truth(axs[1])
    axs[2].step(k2, run.output["active"][w2], "k-", where="post", label="active (paper)")
    axs[2].step(k2, vote.output["active"][w2] + 0.05, "g-", where="post", label="active (voting)")
    axs[2].plot(k2, run.output["alarm"][w2].astype(int) * 0.5, "m-", lw=1, label="alarm (paper)")
    axs[2].set(xlabel=xlabel, ylabel="active sensor", yticks=[0, 1, 2])
    _legend(axs[2])
    paths.append(_save(fig, out_dir / "fig12_switching_result.png"))
    return paths
