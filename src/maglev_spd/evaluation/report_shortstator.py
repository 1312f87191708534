"""The short-stator suite report: Markdown summary, JSON and an HTML page with tables and
figures (design.md §6 metrics per chain, motion, condition and speed band; worst cases)."""

from __future__ import annotations

import html
import json
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from maglev_spd.config import VehicleConfig
from maglev_spd.evaluation.report_page import (
    STYLE,
    provenance_html,
    save_small_figure,
    small_figure,
)
from maglev_spd.evaluation.suite_shortstator import (
    ALGORITHMS,
    CONDITIONS,
    FUSED_CHAIN,
    Case,
    aggregate,
    by_group,
    case_metrics,
)
from maglev_spd.outputs import save_figure, write_text

__all__ = ["COLUMNS", "FUSION_COLUMNS", "worst_cases", "write_suite_report"]

Results = list[tuple[Case, dict[str, dict[str, Any]]]]

#: (metric key, column heading, format)
COLUMNS = (
    ("crossings", "crossings", "d"),
    ("recall", "recall", ".4f"),
    ("precision", "precision", ".4f"),
    ("speed_err_p50_kmh", "speed err p50 [km/h]", ".4f"),
    ("speed_err_p99_kmh", "speed err p99 [km/h]", ".4f"),
    ("position_err_p99_m", "position err p99 [m]", ".3f"),
    ("final_err_max_m", "final position err max [m]", ".3f"),
    ("index_errors", "joint-index errors", "d"),
    ("wrong_ids", "of which named wrongly", "d"),
    ("position_flagged", "events with a position caveat", "d"),
    ("unflagged_slips", "unflagged events off > 1 m", "d"),
    ("width_err_p99_mm", "width err p99 [mm]", ".2f"),
    ("step_err_p99_mm", "step err p99 [mm]", ".3f"),
    ("alarms", "alarms", "d"),
    ("alarms_healthy_probes", "alarms, healthy probes", "d"),
)

#: the fused track's table (chain :data:`FUSED_CHAIN` only)
FUSION_COLUMNS = (
    ("fusion_pos_err_p99_m", "filter position err p99 [m]", ".3f"),
    ("fusion_speed_err_joints_p50_kmh", "filter speed err at joints p50 [km/h]", ".3f"),
    ("fusion_speed_err_joints_p99_kmh", "at joints p99 [km/h]", ".3f"),
    ("fusion_speed_err_between_p50_kmh", "between joints p50 [km/h]", ".3f"),
    ("fusion_speed_err_between_p99_kmh", "between joints p99 [km/h]", ".3f"),
    ("fusion_pos_cover_2sd", "position within 2σ", ".3f"),
    ("fusion_speed_cover_2sd", "speed within 2σ", ".3f"),
    ("smoother_pos_err_p99_m", "smoother position err p99 [m]", ".3f"),
    ("smoother_speed_err_p99_kmh", "smoother speed err p99 [km/h]", ".3f"),
    ("smoother_pos_cover_2sd", "smoother position within 2σ", ".3f"),
    ("restart_share", "restart windows (share of samples)", ".3f"),
    ("restart_speed_err_p99_kmh", "filter speed err p99 in them [km/h]", ".2f"),
)

_NOTES = [
    "Chains: `pair+panel` = paper B (`--speed pair --position panel`), `lsq+snap`, `lsq+map` "
    "(with the line's joint map); every chain on the same recordings, known start position "
    "and speed.",
    "A crossing = one levitation point crossing one visible joint (probe 1 and probe 4 both "
    "passed it). Recall = crossings with an event / crossings; precision = events that are "
    "the first of a distinct crossing / events (spurious rail features and duplicate events "
    "lower it).",
    "Errors are absolute values over every event with a value (speed: alarms have none); "
    "position = train reference. Final = the last event's position error per recording "
    "(the largest over its points), max over recordings.",
    "Joint-index errors: events whose joint id is not the true one, or none for a true "
    "joint, or one for a spurious feature (`lsq+map`: the map index, −1 before lock and for "
    "duplicates, and withheld where the association is ambiguous — flagged `degraded`; the "
    "others: the joint nearest their estimated position within 0.5 m). Of which named "
    "wrongly: an id given but not the true one (the silent failure; a withheld id is not).",
    "Alarms = events with status `fault` (no speed). By speed band: events and crossings "
    "binned by the true speed at the joint; final errors there are over all recordings.",
    f"Train-level fusion: the `{FUSED_CHAIN}` events fused by `TrainFusion` (causal "
    "filter) and smoothed offline (RTS), scored at 50 Hz against the truth. At joints = "
    "within 10 ms of an event; restart windows (the train moves again after standing and no "
    "event about it has been emitted) are left out of the filter's other columns: no causal "
    "estimate can know of the restart there. Within 2σ = fraction of samples whose error is "
    "within twice the reported standard deviation (95 % if calibrated). The suite records "
    "2–4 of the train's points, so events are seconds apart at low speed and a whole stop "
    "can fall between two of them; the whole train's fused track (all 30 points) is "
    "measured by `bench/compare_shortstator.py --only train`.",
]


def _fmt(v: object, spec: str) -> str:
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "–"
    if spec == "d":
        return str(int(v))  # type: ignore[call-overload]
    return format(float(v), spec)  # type: ignore[arg-type]


Columns = tuple[tuple[str, str, str], ...]


def _md_table(
    title: str, rows: dict[str, dict[str, dict[str, Any]]], columns: Columns = COLUMNS
) -> list[str]:
    out = [
        f"## {title}",
        "",
        "| group | chain | " + " | ".join(c[1] for c in columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    for group, agg in rows.items():
        for alg, m in agg.items():
            out.append(
                f"| {group} | {alg} | " + " | ".join(_fmt(m[k], f) for k, _, f in columns) + " |"
            )
    return [*out, ""]


def _html_table(
    title: str, rows: dict[str, dict[str, dict[str, Any]]], columns: Columns = COLUMNS
) -> str:
    head = "".join(f"<th>{html.escape(c[1])}</th>" for c in columns)
    body = []
    for group, agg in rows.items():
        for alg, m in agg.items():
            cells = "".join(f"<td>{_fmt(m[k], f)}</td>" for k, _, f in columns)
            body.append(f"<tr><td>{html.escape(group)}</td><td>{html.escape(alg)}</td>{cells}</tr>")
    return (
        f"<h2>{html.escape(title)}</h2><table><tr><th>group</th><th>chain</th>{head}"
        f"</tr>{''.join(body)}</table>"
    )


def _fusion_rows(
    groups: dict[str, dict[str, dict[str, dict[str, Any]]]],
) -> dict[str, dict[str, dict[str, Any]]]:
    """The fused chain's row of every group of the main tables (all runs, by motion, by
    condition)."""
    rows: dict[str, dict[str, dict[str, Any]]] = {}
    for title in ("All runs", "By motion", "By condition"):
        for group, agg in groups.get(title, {}).items():
            if FUSED_CHAIN in agg:
                rows[group] = {FUSED_CHAIN: agg[FUSED_CHAIN]}
    return rows


def worst_cases(results: Results, n: int = 5) -> list[tuple[Case, str]]:
    """Per chain the ``n`` recordings with the largest speed error and the ``n`` with the
    largest position error, plus the first ``n`` with a missed crossing and with an alarm on
    healthy probes; each with the reason it is listed."""
    out: dict[str, tuple[Case, list[str]]] = {}

    def add(case: Case, why: str) -> None:
        out.setdefault(case.name, (case, []))[1].append(why)

    for alg in results[0][1]:
        per = [(c, case_metrics([r[alg]])) for c, r in results]
        for key, label in (("speed_err_max_kmh", "speed"), ("position_err_max_m", "position")):
            ranked = sorted(per, key=lambda cm: -np.nan_to_num(cm[1][key], nan=-1.0))
            for c, _ in ranked[:n]:
                add(c, f"{alg} {label}")
        missed = [c for c, m in per if np.isfinite(m["recall"]) and m["recall"] < 1.0]
        for c in missed[:n]:
            add(c, f"{alg} missed crossing")
        alarmed = [c for c, m in per if not c.has_probe_faults and m["alarms"] > 0]
        for c in alarmed[:n]:
            add(c, f"{alg} alarm, healthy probes")
    return [(c, ", ".join(why)) for c, why in out.values()]


def _worst_rows(results: Results) -> list[dict[str, Any]]:
    by_name = {c.name: r for c, r in results}
    rows = []
    for case, why in worst_cases(results):
        row: dict[str, Any] = {"case": case.name, "listed for": why}
        for alg, rec in by_name[case.name].items():
            m = case_metrics([rec])
            row[alg] = (
                f"recall {_fmt(m['recall'], '.3f')}, speed max "
                f"{_fmt(m['speed_err_max_kmh'], '.3g')} km/h, position max "
                f"{_fmt(m['position_err_max_m'], '.3g')} m, alarms {m['alarms']}"
            )
        rows.append(row)
    return rows


def _worst_plot(name: str, per_chain: dict[str, dict[str, Any]], path: Path) -> str:
    """One worst case: each chain's speed error at its events, in event order."""
    fig, ax = small_figure()
    for alg, rec in per_chain.items():
        e = np.asarray(rec["ev_speed_err_kmh"], float)
        ax.plot(np.arange(1, len(e) + 1), e, ".-", ms=3, lw=0.6, label=alg)
    ax.axhline(0.0, color="gray", lw=0.5)
    ax.set(xlabel="joint event (in time order)", ylabel="speed error [km/h]", title=name)
    ax.title.set_fontsize(7)
    ax.legend(loc="upper left", bbox_to_anchor=(1.01, 1.0), fontsize=6, borderaxespad=0.0)
    return save_small_figure(fig, path)


def _bars(ax: Any, groups: dict[str, dict[str, dict[str, Any]]], key: str) -> None:
    algs = list(ALGORITHMS)
    width = 0.8 / len(algs)
    for i, alg in enumerate(algs):
        vals = [
            float(np.nan_to_num(groups[g][alg][key], nan=0.0)) if alg in groups[g] else 0.0
            for g in groups
        ]
        ax.bar(np.arange(len(groups)) + i * width, np.maximum(vals, 1e-6), width, label=alg)
    ax.set_xticks(np.arange(len(groups)) + 0.4 - width / 2, list(groups), rotation=20)
    ax.set_yscale("log")
    ax.legend(fontsize=8)


def _figures(results: Results, out_dir: Path) -> list[str]:
    names = []
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    bands = by_group(results, "band")
    _bars(axes[0], bands, "speed_err_p99_kmh")
    axes[0].set(ylabel="|speed error| p99 [km/h]", title="Speed error p99 by true speed")
    _bars(axes[1], by_group(results, "condition"), "speed_err_p99_kmh")
    axes[1].set(ylabel="|speed error| p99 [km/h]", title="Speed error p99 by condition")
    fig.tight_layout()
    save_figure(fig, out_dir / "speed_error.png", dpi=100)
    plt.close(fig)
    names.append("speed_error.png")
    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    _bars(axes[0], by_group(results, "motion"), "position_err_p99_m")
    axes[0].set(ylabel="|position error| p99 [m]", title="Position error p99 by motion")
    _bars(axes[1], by_group(results, "condition"), "position_err_p99_m")
    axes[1].set(ylabel="|position error| p99 [m]", title="Position error p99 by condition")
    fig.tight_layout()
    save_figure(fig, out_dir / "position_error.png", dpi=100)
    plt.close(fig)
    names.append("position_error.png")
    fig, ax = plt.subplots(figsize=(8, 4))
    for alg in results[0][1]:
        e = np.abs(np.concatenate([r[alg]["ev_speed_err_kmh"] for _, r in results]))
        e = np.sort(e[np.isfinite(e)])
        if len(e):
            ax.step(np.maximum(e, 1e-6), np.arange(1, len(e) + 1) / len(e), where="post", label=alg)
    ax.set(
        xscale="log",
        xlabel="|speed error| at a joint [km/h]",
        ylabel="fraction of events",
        title="Speed error distribution (all events)",
    )
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save_figure(fig, out_dir / "speed_error_cdf.png", dpi=100)
    plt.close(fig)
    names.append("speed_error_cdf.png")
    return names


def write_suite_report(
    out_dir: Path,
    title: str,
    results: Results,
    elapsed_s: float | None = None,
    workers: int | None = None,
    full_cases: int | None = None,
    vehicle: VehicleConfig | None = None,
    command: str = "maglev-spd evaluate --suite --system shortstator",
) -> dict[str, dict[str, Any]]:
    """Write ``summary.md``, ``summary.json`` and ``report.html`` (+ PNGs) into ``out_dir``.

    ``elapsed_s``, ``workers`` and ``full_cases`` (the number of cases of the ``full`` suite)
    add the run time and an estimate of the full suite's. The page carries the date, the
    package version, ``command`` and the configuration (``vehicle``), the metrics'
    definitions and, per worst case, a small plot of each chain's speed errors. Returns the
    headline aggregate per chain.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    agg = aggregate(results)
    groups = {
        "All runs": {"all": agg},
        "By motion": by_group(results, "motion"),
        "By condition": by_group(results, "condition"),
        "By true speed at the joint": by_group(results, "band"),
    }
    first = next(iter(agg.values()))
    cpu_s = sum(r[a]["seconds"] for _, r in results for a in r) + sum(
        next(iter(r.values()))["simulate_seconds"] for _, r in results
    )
    timing: dict[str, Any] = {"cases": len(results), "cpu_seconds": cpu_s}
    lines = [
        f"{len(results)} recordings, {first['crossings']} joint crossings, "
        f"{first['events']} events (chain {next(iter(agg))}); simulation + all chains "
        f"{cpu_s:.0f} CPU-s."
    ]
    if elapsed_s is not None:
        timing.update(elapsed_seconds=elapsed_s, workers=workers)
        lines.append(f"Wall time {elapsed_s:.0f} s on {workers} worker(s).")
    if full_cases is not None and workers:
        est = cpu_s / len(results) * full_cases / workers
        timing.update(full_cases=full_cases, full_estimate_seconds=est)
        lines.append(
            f"Estimated `full` suite ({full_cases} recordings): {est / 60:.0f} min "
            f"on {workers} worker(s)."
        )
    worst = _worst_rows(results)
    md = [
        f"# Short-stator suite: {title}",
        "",
        *lines,
        "",
        *[f"- {n}" for n in _NOTES],
        "",
        "Conditions: " + "; ".join(f"`{k}` {v}" for k, v in CONDITIONS.items()) + ".",
        "",
    ]
    for name, rows in groups.items():
        md += _md_table(name, rows)
    fusion = _fusion_rows(groups)
    md += _md_table(f"Train-level fusion of the {FUSED_CHAIN} events", fusion, FUSION_COLUMNS)
    md += ["## Worst cases (replay with `maglev-spd evaluate --replay CASE -o rec.parquet`)", ""]
    for row in worst:
        md.append(
            f"- `{row['case']}` ({row['listed for']}): "
            + "; ".join(f"{a}: {row[a]}" for a in ALGORITHMS if a in row)
        )
    write_text(out_dir / "summary.md", "\n".join(md) + "\n")
    per_case = [
        {"case": c.name, **{a: case_metrics([m]) for a, m in r.items()}} for c, r in results
    ]
    tables = {**groups, "Train-level fusion": fusion}
    write_text(
        out_dir / "summary.json",
        json.dumps(
            {
                "title": title,
                "timing": timing,
                "aggregate": agg,
                "tables": tables,
                "worst_cases": worst,
                "cases": per_case,
            },
            indent=1,
            default=float,
        ),
    )
    figs = _figures(results, out_dir)
    by_name = {c.name: r for c, r in results}
    worst_html = "".join(
        "<div class='worst'><img src='"
        + _worst_plot(r["case"], by_name[r["case"]], out_dir / f"worst_{i + 1}.png")
        + f"' alt='{html.escape(r['case'])}'><br><code>{html.escape(r['case'])}</code> "
        f"({html.escape(r['listed for'])})<br>"
        + "<br>".join(f"{html.escape(a)}: {html.escape(r[a])}" for a in ALGORITHMS if a in r)
        + "</div>"
        for i, r in enumerate(worst)
    )
    notes = "".join(f"<li>{html.escape(n).replace('`', '')}</li>" for n in _NOTES)
    page = [
        "<!doctype html><html><head><meta charset='utf-8'>",
        f"<title>maglev-spd short-stator suite {html.escape(title)}</title>",
        f"<style>{STYLE}</style></head><body>",
        f"<h1>Short-stator suite: {html.escape(title)}</h1>",
        provenance_html(vehicle, command),
        *[f"<p>{html.escape(x).replace('`', '')}</p>" for x in lines],
        f"<h2>Metrics</h2><ul>{notes}</ul>",
        *[_html_table(name, rows) for name, rows in groups.items()],
        _html_table(f"Train-level fusion of the {FUSED_CHAIN} events", fusion, FUSION_COLUMNS),
        *[f"<p><img src='{f}' alt='{f}'></p>" for f in figs],
        "<h2>Worst cases</h2><p>Regenerate one with <code>maglev-spd evaluate --replay CASE "
        "-o rec.parquet</code> (rec.joints.parquet is written beside it). Each plot: every "
        "chain's speed error at its joint events, in time order.</p>",
        worst_html,
        "</body></html>",
    ]
    write_text(out_dir / "report.html", "\n".join(page))
    return agg
