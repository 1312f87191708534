"""The track-condition history as one self-contained HTML page (``track report -o``).

From a database of :func:`~maglev_spd.fleet.track_history.ingest`:

- the joints with an alert (width grown by more than ``growth_mm`` from the first to the
  latest day, latest |height step| above ``step_mm``), then every joint: observations,
  days, first and latest width and step, their trend [mm/day] and spread [mm];
- per joint with an alert, its daily median width and step against the day with the
  day's spread (sample standard deviation) as error bars;
- a plot along the line: each joint at the median train position of its observations
  [m], its latest width and its width growth, the alerts marked;
- the flagged observations (status not ``ok``) in a table of their own: they never enter
  a trend.

The figures are matplotlib PNGs embedded in the page (base64), so the file stands alone.
"""

from __future__ import annotations

import base64
import html
import io
import math
from pathlib import Path
from typing import Any

from maglev_spd.errors import RecordingError
from maglev_spd.fleet.track_history import joint_report

__all__ = ["track_report_html", "write_track_report_html"]

_STYLE = (
    "body{font-family:sans-serif;margin:2em;max-width:1100px}"
    "table{border-collapse:collapse;margin:1em 0}td,th{border:1px solid #bbb;padding:2px 6px;"
    "text-align:right}th{background:#eee}.alert{background:#fde2e2}h2{margin-top:1.5em}"
)
_TREND_HEADS = (
    ("joint", "joint", "d"),
    ("side", "side", "s"),
    ("observations", "observations", "d"),
    ("days", "days", "d"),
    ("first width [mm]", "first_width_mm", ".2f"),
    ("latest width [mm]", "latest_width_mm", ".2f"),
    ("growth [mm]", "width_growth_mm", "+.2f"),
    ("width trend [mm/day]", "width_slope_mm_per_day", "+.3f"),
    ("width spread [mm]", "width_std_mm", ".2f"),
    ("latest step [mm]", "latest_step_mm", "+.2f"),
    ("step trend [mm/day]", "step_slope_mm_per_day", "+.3f"),
    ("flagged", "flagged", "d"),
    ("alerts", "alerts", "s"),
)


def _cell(value: Any, spec: str) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    return html.escape(format(value if spec != "s" else str(value), spec))


def _table(rows: list[dict[str, Any]], heads: tuple[tuple[str, str, str], ...]) -> str:
    out = ["<table><tr>", *(f"<th>{html.escape(h)}</th>" for h, _, _ in heads), "</tr>"]
    for r in rows:
        cls = ' class="alert"' if r.get("alerts") else ""
        out.append(f"<tr{cls}>" + "".join(f"<td>{_cell(r[k], s)}</td>" for _, k, s in heads))
        out.append("</tr>")
    out.append("</table>")
    return "".join(out)


def _png(fig: Any) -> str:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)
    data = base64.b64encode(buf.getvalue()).decode()
    return f'<img alt="figure" src="data:image/png;base64,{data}">'


def _queries(db: str | Path) -> tuple[list[dict], list[dict], list[dict]]:
    """Daily medians per joint, each joint's median position, the flagged observations."""
    from maglev_spd.fleet.track_history import open_db

    with open_db(db) as con:

        def rows(sql: str) -> list[dict[str, Any]]:
            rel = con.execute(sql)
            names = [d[0] for d in rel.description]
            return [dict(zip(names, r, strict=True)) for r in rel.fetchall()]

        daily = rows("SELECT * FROM joint_daily ORDER BY joint, side, date")
        where = rows(
            "SELECT joint, side, median(position_m) AS position_m FROM joint_ok "
            "GROUP BY joint, side"
        )
        flagged = rows(
            "SELECT joint, side, train, date, recording, t_s, width_mm, step_mm, status "
            "FROM joint_observations WHERE on_map AND status_class <> 'ok' "
            "ORDER BY joint, side, date, t_s"
        )
    return daily, where, flagged


def track_report_html(
    db: str | Path, *, growth_mm: float = 2.0, step_mm: float = 2.0, title: str | None = None
) -> str:
    """The report page of the track database ``db`` (module docstring).

    Examples
    --------
    >>> from maglev_spd.errors import RecordingError
    >>> try:
    ...     track_report_html("missing.duckdb")
    ... except RecordingError as exc:
    ...     print(str(exc).split(":")[0])
    missing.duckdb
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    trend = joint_report(db, growth_mm=growth_mm, step_mm=step_mm)
    daily, where, flagged = _queries(db)
    hits = [r for r in trend if r["alerts"]]
    pos = {(r["joint"], r["side"]): r["position_m"] for r in where}
    parts = [
        f"<!doctype html><html><head><meta charset='utf-8'><title>"
        f"{html.escape(title or f'track condition: {db}')}</title><style>{_STYLE}</style>"
        "</head><body>",
        f"<h1>{html.escape(title or f'Track condition: {Path(db).name}')}</h1>",
        f"<p>{len(trend)} joints, {len(hits)} with an alert: width grown by more than "
        f"{growth_mm:g} mm from the first to the latest day, or latest |height step| above "
        f"{step_mm:g} mm. Trends and spreads count only the observations of joints on the "
        "line's map with status ok; the flagged ones are listed apart.</p>",
        '<h2 id="alerts">Joints with an alert</h2>',
        _table(hits, _TREND_HEADS) if hits else "<p>none</p>",
    ]
    # along the line
    if trend:
        fig, (ax1, ax2) = plt.subplots(2, 1, figsize=(10, 5), sharex=True)
        for r in trend:
            x = pos.get((r["joint"], r["side"]))
            if x is None:
                continue
            color = "tab:red" if r["alerts"] else "tab:blue"
            marker = "o" if r["side"] == "left" else "s"
            ax1.plot(x, r["latest_width_mm"], marker, color=color)
            ax2.plot(x, r["width_growth_mm"], marker, color=color)
            if r["alerts"]:
                ax1.annotate(str(r["joint"]), (x, r["latest_width_mm"]), fontsize=8)
        ax1.set_ylabel("latest width [mm]")
        ax2.set_ylabel("width growth [mm]")
        ax2.axhline(growth_mm, color="tab:red", lw=0.8, ls="--")
        ax2.set_xlabel("position along the line [m] (median train position at the joint)")
        ax1.set_title("joints along the line (red: alert; circle left, square right)")
        parts += ["<h2>Along the line</h2>", _png(fig)]
    # trends of the joints with an alert
    for r in hits:
        days = [d for d in daily if (d["joint"], d["side"]) == (r["joint"], r["side"])]
        if not days:
            continue
        fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3))
        dates = [d["date"] for d in days]
        for ax, key, label in ((ax1, "width", "width [mm]"), (ax2, "step", "step [mm]")):
            spread = [d[f"{key}_std_mm"] if d[f"{key}_std_mm"] is not None else 0 for d in days]
            ax.errorbar(dates, [d[f"{key}_mm"] for d in days], yerr=spread, fmt="o-", capsize=3)
            ax.set_ylabel(label)
            ax.tick_params(axis="x", labelrotation=30)
        ax1.set_title(f"joint {r['joint']} ({r['side']}): daily median ± spread")
        parts += [f"<h2>Joint {r['joint']} ({html.escape(str(r['side']))})</h2>", _png(fig)]
    parts += ['<h2 id="joints">Every joint</h2>', _table(trend, _TREND_HEADS)]
    flag_heads = (
        ("joint", "joint", "d"),
        ("side", "side", "s"),
        ("train", "train", "s"),
        ("date", "date", "s"),
        ("recording", "recording", "s"),
        ("t [s]", "t_s", ".3f"),
        ("width [mm]", "width_mm", ".2f"),
        ("step [mm]", "step_mm", "+.2f"),
        ("status", "status", "s"),
    )
    parts += [
        f'<h2 id="flagged">Flagged observations ({len(flagged)})</h2>',
        "<p>Status not ok: not in any trend above.</p>",
        _table(flagged, flag_heads) if flagged else "<p>none</p>",
        "</body></html>",
    ]
    return "\n".join(parts)


def write_track_report_html(
    db: str | Path, out: str | Path, *, growth_mm: float = 2.0, step_mm: float = 2.0
) -> None:
    """Write :func:`track_report_html` to ``out`` through the safe-write path."""
    from maglev_spd.outputs import write_text

    if not Path(db).exists():
        raise RecordingError("file does not exist", path=str(db))
    write_text(Path(out), track_report_html(db, growth_mm=growth_mm, step_mm=step_mm))
