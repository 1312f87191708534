"""Figures for the long-stator system, analogous to paper A's Figs. 5–10 and 12."""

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
from maglev_spd.evaluation.longstator import runs_of
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.longstator.run import run_switching
from maglev_spd.longstator.switching import switcher_from_config
from maglev_spd.outputs import save_figure

__all__ = ["write_longstator_figures"]


def _window(columns: Mapping[str, np.ndarray], n: int, half: int = 250) -> slice:
    if "truth_s1_valid" in columns:
        zones = runs_of(~np.asarray(columns["truth_s1_valid"], bool))
        if zones:
            a, b = zones[0]
            mid = (a + b) // 2
            half = max(half, (b - a) // 2 + 150)
            return slice(max(0, mid - half), min(n, mid + half))
    return slice(0, min(n, 2 * half))


def _save(fig: plt.Figure, path: Path) -> Path:
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    plt.close(fig)
    return path


def write_longstator_figures(
    columns: Mapping[str, np.ndarray], vehicle: VehicleConfig, out_dir: Path
) -> list[Path]:
    """Write the figures for the first gap crossing of sensor 1; returns the paths."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    sw_cfg = vehicle.switching
    modulus = vehicle.longstator.count_modulus
    p_ha = PhaseConverter(
        modulus, sw_cfg.spike_tolerance_deg, sw_cfg.spike_edge_window_deg
    ).process(columns["s1_phase"], columns["s1_count"])["p_ha"]
    n = len(p_ha)
    win = _window(columns, n)
    k = np.arange(n)[win]
    truth = None
    if "truth_count" in columns:
        truth = 60.0 * columns["truth_count"].astype(float) + columns["truth_phase_deg"]
        truth = truth - 60.0 * modulus * np.round((truth[0] - p_ha[0]) / (60.0 * modulus))
    paths = []

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(k, p_ha[win], "k-", lw=1, label="converted signal $p_{ha}$ (sensor 1)")
    if truth is not None:
        ax.plot(k, truth[win], "r--", lw=1, label="ideal (truth)")
    ax.set(
        xlabel="sample k",
        ylabel="phase [deg]",
        title="Converted phase near a joint gap (cf. paper A Fig. 5)",
    )
    ax.legend()
    paths.append(_save(fig, out_dir / "fig05_converted_signal.png"))

    pred = NlmsPredictor(sw_cfg.nlms_order, eps=sw_cfg.nlms_eps).process(p_ha)
    fig, axs = plt.subplots(2, 1, figsize=(8, 5), sharex=True)
    axs[0].plot(k, p_ha[win], "k-", lw=1, label="$p_{ha}$")
    axs[0].plot(k, pred["prediction"][win], "b--", lw=1, label="NLMS prediction")
    axs[0].set(ylabel="phase [deg]", title="Adaptive prediction (cf. Fig. 6)")
    axs[0].legend()
    axs[1].plot(k, np.abs(pred["error"][win]), "r-", lw=1)
    axs[1].axhline(sw_cfg.prediction_threshold_deg, color="gray", ls=":", label="threshold")
    axs[1].set(xlabel="sample k", ylabel="|e(k)| [deg]")
    axs[1].legend()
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
    axs[0, 0].plot(k, p_ha[win], "k-", lw=0.8)
    axs[0, 0].set(title="signal (scale 0)")
    axs[0, 1].plot(k, a_top[win], "k-", lw=0.8)
    axs[0, 1].set(title=f"scale coefficients $a^{jj}$")
    for col, j in enumerate((jj - 1, jj)):
        axs[1, col].plot(k, aligned(f"d{j}", int(delays[j - 1]))[win], "b-", lw=0.8)
        axs[1, col].set(title=f"wavelet coefficients $d^{j}$", xlabel="sample k")
    fig.suptitle("Causal SWT (cf. Fig. 7)")
    paths.append(_save(fig, out_dir / "fig07_swt_coefficients.png"))

    prod = aligned(f"p{jj - 1}", int(delays[-1]))
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(k, prod[win], "b-", lw=1)
    ax.axhline(sw_cfg.product_threshold, color="gray", ls=":", label="T")
    ax.set(
        xlabel="sample k",
        ylabel="$d^1(k') d^2(k)$ [deg²]",
        yscale="symlog",
        title="Multiscale product (cf. Fig. 8)",
    )
    ax.legend()
    paths.append(_save(fig, out_dir / "fig08_multiscale_product.png"))

    rec = aligned("reconstruction", int(delays[-1]))
    pred_r = NlmsPredictor(sw_cfg.nlms_order, eps=sw_cfg.nlms_eps).process(co["reconstruction"])
    pr = np.r_[pred_r["prediction"][int(delays[-1]) :], np.full(int(delays[-1]), np.nan)]
    er = np.r_[pred_r["error"][int(delays[-1]) :], np.full(int(delays[-1]), np.nan)]
    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(k, rec[win], "k-", lw=1, label="thresholded reconstruction")
    ax.plot(k, pr[win], "b--", lw=1, label="prediction")
    ax.set(
        xlabel="sample k",
        ylabel="phase [deg]",
        title="Reconstructed and predicted signal (cf. Fig. 9)",
    )
    ax.legend()
    paths.append(_save(fig, out_dir / "fig09_reconstruction.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    ax.plot(k, np.abs(er[win]), "r-", lw=1)
    ax.axhline(sw_cfg.prediction_threshold_deg, color="gray", ls=":", label="threshold")
    ax.set(
        xlabel="sample k",
        ylabel="|e(k)| [deg]",
        title="Prediction error after wavelet denoising (cf. Fig. 10)",
    )
    ax.legend()
    paths.append(_save(fig, out_dir / "fig10_denoised_prediction_error.png"))

    # Fig. 12: the two-sensor switching result over both sensors' crossings
    run = run_switching(columns, switcher_from_config(vehicle.longstator, sw_cfg, "simplified"))
    vote = run_switching(columns, switcher_from_config(vehicle.longstator, sw_cfg, "voting"))
    zones = []
    for i in (1, 2):
        key = f"truth_s{i}_valid"
        if key in columns:
            zones += runs_of(~np.asarray(columns[key], bool))
    if zones:
        first = min(z[0] for z in zones[:2] if z)
        last = max(z[1] for z in zones[:2] if z)
        w2 = slice(max(0, first - 150), min(n, last + 150))
    else:
        w2 = win
    k2 = np.arange(n)[w2]
    fig, axs = plt.subplots(
        3, 1, figsize=(9, 6.5), sharex=True, gridspec_kw={"height_ratios": [3, 2, 1]}
    )
    axs[0].plot(k2, columns["s1_phase"][w2], "r--", lw=0.9, label="sensor 1")
    axs[0].plot(k2, columns["s2_phase"][w2], "b-", lw=0.9, alpha=0.7, label="sensor 2")
    axs[0].plot(k2, run.output["phase_deg"][w2], "k-", lw=1.3, label="paper A (simplified)")
    axs[0].plot(k2, vote.output["phase_deg"][w2], "g:", lw=1.3, label="voting")
    axs[0].set(ylabel="phase [deg]", title="Two-sensor switching (cf. paper A Fig. 12)")
    axs[0].legend(loc="upper right")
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
        axs[1].legend(loc="lower left")
    axs[2].step(k2, run.output["active"][w2], "k-", where="post", label="active (paper)")
    axs[2].step(k2, vote.output["active"][w2] + 0.05, "g-", where="post", label="active (voting)")
    axs[2].plot(k2, run.output["alarm"][w2].astype(int) * 0.5, "m-", lw=1, label="alarm (paper)")
    axs[2].set(xlabel="sample k", ylabel="active", yticks=[0, 1, 2])
    axs[2].legend(loc="upper right")
    paths.append(_save(fig, out_dir / "fig12_switching_result.png"))
    return paths
