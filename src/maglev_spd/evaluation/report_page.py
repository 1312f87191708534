"""What every suite page carries besides its tables: when and with which package version
and configuration it was made, the metrics' definitions, and a small plot per worst case."""

from __future__ import annotations

import datetime
import html
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

from maglev_spd.config import VehicleConfig, to_toml_text
from maglev_spd.outputs import save_figure

__all__ = ["STYLE", "definitions_html", "provenance_html", "save_small_figure", "small_figure"]

STYLE = (
    "body{font-family:sans-serif;margin:2em}table{border-collapse:collapse;margin:1em 0}"
    "td,th{border:1px solid #bbb;padding:3px 8px;text-align:right}th{background:#eee}"
    "pre{background:#f6f6f6;padding:.5em;max-height:30em;overflow:auto}"
    ".worst{display:inline-block;vertical-align:top;margin:0 1em 1em 0;max-width:30em}"
)


def provenance_html(vehicle: VehicleConfig | None, command: str) -> str:
    """Date (UTC), package version, the command and the configuration used (collapsed).

    Examples
    --------
    >>> text = provenance_html(None, "maglev-spd evaluate --suite quick")
    >>> "maglev-spd " in text and "vehicle.toml" in text
    True
    """
    from maglev_spd import __version__

    now = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    config = vehicle if vehicle is not None else VehicleConfig()
    which = "" if config != VehicleConfig() else ": the defaults"
    return (
        f"<p>Made {now} by maglev-spd {html.escape(__version__)}: "
        f"<code>{html.escape(command)}</code>.</p>"
        f"<details><summary>Configuration used (vehicle.toml{which})</summary>"
        f"<pre>{html.escape(to_toml_text(config))}</pre></details>"
    )


def definitions_html(doc: str | None) -> str:
    """The ``- *term* ...`` bullets of a module docstring's definitions as an HTML list
    (the scorer's docstring is the one place they are written).

    Examples
    --------
    >>> definitions_html("Intro.\\n\\n- *a* is one\\n  thing.\\n- *b* two.\\n")
    '<ul><li><em>a</em> is one thing.</li><li><em>b</em> two.</li></ul>'
    """
    items: list[str] = []
    for line in (doc or "").splitlines():
        s = line.strip()
        if s.startswith("- "):
            items.append(s[2:])
        elif s and items and line.startswith("  "):
            items[-1] += " " + s
        elif not s and items:
            continue
        elif items:
            break
    out = []
    for item in items:
        text = html.escape(item).replace("``", "")
        parts = text.split("*")
        text = "".join(f"<em>{p}</em>" if i % 2 else p for i, p in enumerate(parts))
        out.append(f"<li>{text}</li>")
    return f"<ul>{''.join(out)}</ul>"


def small_figure() -> tuple[plt.Figure, plt.Axes]:
    """A small figure for one worst case."""
    return plt.subplots(figsize=(4.6, 2.2))


def save_small_figure(fig: plt.Figure, path: Path) -> str:
    """Save and close; returns the file name for the page."""
    fig.tight_layout()
    save_figure(fig, path, dpi=80)
    plt.close(fig)
    return Path(path).name
