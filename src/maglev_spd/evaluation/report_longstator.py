"""The long-stator suite report: Markdown summary and an HTML page with tables and figures."""

from __future__ import annotations

import html
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from maglev_spd.config import VehicleConfig
from maglev_spd.evaluation import longstator as metrics_module
from maglev_spd.evaluation.report_page import (
    STYLE,
    definitions_html,
    provenance_html,
    save_small_figure,
    small_figure,
)
from maglev_spd.evaluation.suite_longstator import Case, aggregate, by_group, simulate_case
from maglev_spd.outputs import save_figure, write_text

__all__ = ["write_suite_report"]

_COLS = (
    ("count_slips", "count slips"),
    ("false_switches", "false switches"),
    ("false_switches_reading_right", "of which from a sensor reading right"),
    ("missed_switches", "missed switches"),
    ("delay_median", "delay median [samples]"),
    ("delay_p99", "delay p99 [samples]"),
    ("max_phase_error_deg", "max phase error [deg]"),
    ("max_unflagged_error_deg", "max error without alarm [deg]"),
    ("healthy_floor_deg", "healthy-sensor floor [deg]"),
    ("runs_above_floor", "runs above floor"),
    ("max_excess_over_floor_deg", "max excess over floor [deg]"),
    ("alarm_samples", "alarm samples"),
    ("false_alarm_samples", "false alarm samples (both sensors reading right)"),
    ("false_alarm_samples_at_start", "of which in an alarm from the first sample"),
)


def _fmt(v: object) -> str:
    return f"{v:.1f}" if isinstance(v, float) else str(v)


def _md_table(title: str, rows: dict[str, dict[str, dict[str, object]]]) -> list[str]:
    """One row per (group, algorithm)."""
    out = [
        f"## {title}",
        "",
        "| group | algorithm | " + " | ".join(c[1] for c in _COLS) + " |",
        "|---|---|" + "---|" * len(_COLS),
    ]
    for group, agg in rows.items():
        for alg, m in agg.items():
            out.append(f"| {group} | {alg} | " + " | ".join(_fmt(m[k]) for k, _ in _COLS) + " |")
    return [*out, ""]


def _html_table(title: str, rows: dict[str, dict[str, dict[str, object]]]) -> str:
    head = "".join(f"<th>{html.escape(c[1])}</th>" for c in _COLS)
    body = []
    for group, agg in rows.items():
        for alg, m in agg.items():
            cells = "".join(f"<td>{_fmt(m[k])}</td>" for k, _ in _COLS)
            body.append(f"<tr><td>{html.escape(group)}</td><td>{alg}</td>{cells}</tr>")
    return (
        f"<h2>{html.escape(title)}</h2><table><tr><th>group</th><th>algorithm</th>{head}"
        f"</tr>{''.join(body)}</table>"
    )


def _figures(results: list[tuple[Case, dict[str, dict]]], out_dir: Path) -> list[str]:
    algs = list(results[0][1])
    per_scenario = by_group(results, "scenario")
    fig, ax = plt.subplots(figsize=(9, 3.8))
    width = 0.8 / len(algs)
    for i, alg in enumerate(algs):
        vals = [float(per_scenario[s][alg]["count_slips"]) for s in per_scenario]  # type: ignore[arg-type]
        ax.bar(np.arange(len(per_scenario)) + i * width, vals, width, label=alg)
    ax.set_xticks(np.arange(len(per_scenario)) + 0.4 - width / 2, list(per_scenario))
    ax.set(ylabel="count slips", title="Count slips by scenario (lower is better)")
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out_dir / "slips_by_scenario.png", dpi=100)
    plt.close(fig)
    agg = aggregate(results)
    fig, ax = plt.subplots(figsize=(9, 3.5))
    for alg in algs:
        d = np.asarray(agg[alg]["delays_samples"], float)
        if len(d):
            ax.hist(
                np.clip(d, -10, 60),
                bins=[float(b) for b in np.arange(-10.5, 61.5, 1.0)],
                histtype="step",
                label=alg,
                lw=1.5,
            )
    ax.set(
        xlabel="switching delay [samples] (clipped to [-10, 60])",
        ylabel="crossings",
        title="Delay from the first distorted sample to detection",
    )
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out_dir / "delays.png", dpi=100)
    plt.close(fig)
    return ["slips_by_scenario.png", "delays.png"]


def _worst_plot(case: Case, algs: list[str], vehicle: VehicleConfig | None, path: Path) -> str:
    """One worst case: each algorithm's output error against truth over time (the case
    re-simulated from its seed, as ``evaluate --replay`` does)."""
    from maglev_spd.longstator.run import run_switching
    from maglev_spd.longstator.switching import switcher_from_config

    v = vehicle or VehicleConfig()
    rec = simulate_case(case, v)
    c = rec.columns
    t = np.asarray(c["t"], float) - float(c["t"][0])
    truth = 60.0 * np.asarray(c["truth_count"], float) + np.asarray(c["truth_phase_deg"], float)
    turn = 60.0 * v.longstator.count_modulus
    fig, ax = small_figure()
    for alg in algs:
        out = run_switching(c, switcher_from_config(v.longstator, v.switching, alg)).output
        err = np.asarray(out["phase_unwrapped_deg"], float) - truth
        err -= turn * np.round(err[0] / turn)
        err[np.asarray(out["alarm"], bool)] = np.nan  # alarmed samples: no claim made
        ax.plot(t, err, lw=0.9, label=alg)
    ax.set(xlabel="time [s]", ylabel="error [deg]", title=case.name)
    ax.title.set_fontsize(7)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, borderaxespad=0.0)
    return save_small_figure(fig, path)


def write_suite_report(
    out_dir: Path,
    title: str,
    results: list[tuple[Case, dict[str, dict]]],
    vehicle: VehicleConfig | None = None,
    command: str = "maglev-spd evaluate --suite",
) -> dict[str, dict[str, object]]:
    """Write ``summary.md``, ``summary.json`` and ``report.html`` (+ PNGs) into ``out_dir``.

    The page carries the date, the package version, ``command`` and the configuration
    (``vehicle``, default the defaults), the metrics' definitions and, per worst case, a
    small plot of each algorithm's output error (without alarm) over time. Returns the
    headline aggregate per algorithm.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    agg = aggregate(results)
    groups = {
        "all runs": {"all": agg},
        "by scenario": by_group(results, "scenario"),
        "by noise level": by_group(results, "noise"),
        "by crossing speed": by_group(results, "speed"),
    }
    worst = sorted(
        results, key=lambda cr: -max(float(m["max_phase_error_deg"]) for m in cr[1].values())
    )[:8]
    md = [
        f"# Long-stator suite: {title}",
        "",
        f"{len(results)} runs, {next(iter(agg.values()))['gap_crossings']} gap crossings.",
        "",
    ]
    for name, rows in groups.items():
        md += _md_table(name, rows)
    md += ["## Worst cases (replay with `maglev-spd evaluate --replay CASE -o rec.parquet`)", ""]
    md += [
        f"- `{c.name}`: "
        + ", ".join(
            f"{a} {float(m['max_phase_error_deg']):.1f} deg / {m['count_slips']} slips"
            for a, m in r.items()
        )
        for c, r in worst
    ]
    write_text(out_dir / "summary.md", "\n".join(md) + "\n")
    per_case = [
        {
            "case": c.name,
            **{a: {k: v for k, v in m.items() if k != "delays_samples"} for a, m in r.items()},
        }
        for c, r in results
    ]
    write_text(
        out_dir / "summary.json",
        json.dumps({"aggregate": agg, "cases": per_case}, indent=1, default=float),
    )
    figs = _figures(results, out_dir)
    algs = list(results[0][1]) if results else []
    worst_html = []
    for i, (c, r) in enumerate(worst):
        png = _worst_plot(c, algs, vehicle, out_dir / f"worst_{i + 1}.png")
        scores = ", ".join(
            f"{a} {float(m['max_phase_error_deg']):.1f} deg / {m['count_slips']} slips"
            for a, m in r.items()
        )
        worst_html.append(
            f"<div class='worst'><img src='{png}' alt='{html.escape(c.name)}'><br>"
            f"<code>{html.escape(c.name)}</code>: {html.escape(scores)}</div>"
        )
    page = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>maglev-spd suite {html.escape(title)}</title><style>{STYLE}</style>",
        "</head><body>",
        f"<h1>Long-stator suite: {html.escape(title)}</h1>",
        provenance_html(vehicle, command),
        f"<p>{len(results)} runs.</p>",
        "<h2>Metrics</h2><p>In samples of the recording, against the simulator's truth "
        "(<code>maglev_spd.evaluation.longstator</code>):</p>",
        definitions_html(metrics_module.__doc__),
        *[_html_table(name, rows) for name, rows in groups.items()],
        *[f"<p><img src='{f}' alt='{f}'></p>" for f in figs],
        "<h2>Worst cases</h2><p>By the largest phase error; each plot shows every "
        "algorithm's output error over time (gaps: samples in alarm). Regenerate one with "
        "<code>maglev-spd evaluate --replay CASE -o rec.parquet</code>.</p>",
        *worst_html,
        "</body></html>",
    ]
    write_text(out_dir / "report.html", "\n".join(page))
    return agg
