"""Write ``docs/validation.md`` and the README's results summary from the bench outputs.

Reads the JSON the benches wrote (never re-runs them): ``bench/random_longstator_
{random,holdout}.json`` and ``bench/foreign_longstator.json`` (long-stator, scored from the
contract's truth), ``bench/random_shortstator_{random,holdout}.json`` and
``bench/foreign_shortstator_after.json`` (short-stator), and ``bench/results.json`` (speed,
``make bench``). The metrics are defined once, then tabulated; the README gets one short
table per system between its ``<!-- results:begin -->``/``<!-- results:end -->`` markers.

Usage: ``python tools/validation_report.py [--check]`` (``--check``: exit 1 when
``docs/validation.md`` or the README's summary is not what the bench outputs give).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
BENCH = ROOT / "bench"
VALIDATION = ROOT / "docs" / "validation.md"
README = ROOT / "README.md"
BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"

#: long-stator sources: label -> (file, what it is)
LONG_SOURCES = {
    "random": ("random_longstator_random.json", "60 randomised pairs, seeds 1000-1059"),
    "holdout": ("random_longstator_holdout.json", "60 randomised pairs, seeds 9000-9059"),
    "foreign": ("foreign_longstator.json", "6 recordings of an independent sensor model"),
}
#: short-stator sources: label -> (file, what it is)
SHORT_SOURCES = {
    "random": ("random_shortstator_random.json", "24 randomised runs, seeds 3000-3023"),
    "holdout": ("random_shortstator_holdout.json", "24 randomised runs, seeds 8000-8023"),
    "foreign": ("foreign_shortstator_after.json", "4 recordings of an independent sensor model"),
}

METRICS = """\
## Metrics

Every figure is scored from the recording contract's truth columns alone
(`truth_position_m`, `truth_speed_mps`, `truth_s{1,2}_valid`) and, for the short-stator,
the surveyed joint map, so a recording of another sensor model is scored the same way as
our simulator's.

Long-stator (per sample, `src/maglev_spd/evaluation/longstator_contract.py`):

- **error** `e = phase_unwrapped_deg − 60·x/τ − c` [deg], `c` the median over the first
  second's unalarmed samples (a lost count shows as ±60°).
- **count slips**: changes of the settled level of `round(e/60)` over the unalarmed
  samples: a whole tooth-slot period gained or lost.
- **silent samples**: samples without `alarm` whose `|e|` exceeds the healthy sensor's own
  error by more than the tolerance: a wrong position not flagged. The figure that matters.
- **alarm after start**: samples in `alarm` after the start-up (the first second).
- **max excess** [deg]: the largest `|e|` above the healthy sensor's own error on
  unalarmed samples.

Short-stator (per joint event, `src/maglev_spd/evaluation/contract_shortstator.py`):

- **recall** / **precision**: joints truly crossed that got an event / events that match a
  joint (within the match tolerance); **wrong names**: events given another map joint's id.
- **v p99** [km/h]: the 99th percentile of `|speed_mps − truth_speed_mps|` at the events.
- **x p50**, **x p99** [m]: percentiles of `|position_m − truth_position_m|` at the events.
- **silent x**: events without a positioner's caveat in `status` more than 0.5 m off.
- **false faults** [%]: healthy probes named faulty, per healthy probe-crossing.

Over several runs: sums for counts, the worst run for p99 and max, the median run for p50.
"""


def _load(name: str) -> Any:
    return json.loads((BENCH / name).read_text())


def _fmt(x: float, digits: int = 2) -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x:.{digits}f}"


def _median(xs: list[float]) -> float:
    xs = sorted(x for x in xs if x is not None and math.isfinite(x))
    if not xs:
        return float("nan")
    k = len(xs) // 2
    return xs[k] if len(xs) % 2 else 0.5 * (xs[k - 1] + xs[k])


def _worst(xs: list[float]) -> float:
    xs = [x for x in xs if x is not None and math.isfinite(x)]
    return max(xs) if xs else float("nan")


def long_rows() -> list[dict[str, Any]]:
    """One row per (source, algorithm): runs, samples, slips, silent, alarms, excess."""
    rows = []
    for label, (name, _) in LONG_SOURCES.items():
        data = _load(name)
        if "runs" in data:  # the randomised suites: voting only
            groups = {"voting": data["runs"]}
        else:  # foreign: "folder/algorithm" -> metrics
            groups = {}
            for key, m in data.items():
                groups.setdefault(key.split("/")[1], []).append(m)
        for algo, runs in groups.items():
            rows.append(
                {
                    "suite": label,
                    "algorithm": algo,
                    "runs": len(runs),
                    "samples": sum(r["samples"] for r in runs),
                    "slips": sum(r["count_slips"] for r in runs),
                    "silent": sum(r["silent_samples"] for r in runs),
                    "alarm": sum(r["alarm_samples_after_start"] for r in runs),
                    "excess": _worst([r["max_unflagged_excess_deg"] for r in runs]),
                }
            )
    return rows


def short_rows() -> list[dict[str, Any]]:
    """One row per (source, chain)."""
    rows = []
    for label, (name, _) in SHORT_SOURCES.items():
        data = _load(name)
        groups: dict[str, list[dict[str, Any]]] = {}
        if isinstance(data, list):  # the randomised suites: case -> {"map": m, "snap": m}
            for case in data:
                for chain in ("map", "snap"):
                    groups.setdefault(f"lsq+{chain}", []).append(case[chain])
        else:  # foreign: folder -> chain -> m
            for chains in data.values():
                for chain, m in chains.items():
                    groups.setdefault(chain, []).append(m)
        for chain, runs in groups.items():
            recall = [r["recall"] for r in runs]
            rows.append(
                {
                    "suite": label,
                    "chain": chain,
                    "runs": len(runs),
                    "events": sum(r["events"] for r in runs),
                    "recall": min((x for x in recall if math.isfinite(x)), default=float("nan")),
                    "wrong": sum(r["wrong_names"] for r in runs if "wrong_names" in r),
                    "v_p99": _worst([r["speed_err_kmh"]["all"]["p99"] for r in runs]),
                    "x_p50": _median([r["position_err_m"]["p50"] for r in runs]),
                    "x_p99": _worst([r["position_err_m"]["p99"] for r in runs]),
                    "silent": sum(r.get("silent_position_errors", 0) for r in runs)
                    if all("silent_position_errors" in r for r in runs)
                    else None,
                    "false": 100.0
                    * sum(r["false_fault_marks"] for r in runs)
                    / max(sum(r["healthy_crossings"] for r in runs), 1),
                }
            )
    return rows


def long_table(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| suite | algorithm | runs | samples | slips | silent | alarm | max excess [deg] |",
        "|---|---|--:|--:|--:|--:|--:|--:|",
    ]
    for r in rows:
        out.append(
            f"| {r['suite']} | {r['algorithm']} | {r['runs']} | {r['samples']} | {r['slips']} "
            f"| {r['silent']} | {r['alarm']} | {_fmt(r['excess'], 1)} |"
        )
    return out


def short_table(rows: list[dict[str, Any]]) -> list[str]:
    out = [
        "| suite | chain | runs | events | recall | wrong | v p99 [km/h] | x p50 [m] "
        "| x p99 [m] | silent x | false faults [%] |",
        "|---|---|--:|--:|--:|--:|--:|--:|--:|--:|--:|",
    ]
    for r in rows:
        silent = "-" if r["silent"] is None else str(r["silent"])
        out.append(
            f"| {r['suite']} | {r['chain']} | {r['runs']} | {r['events']} "
            f"| {_fmt(r['recall'], 3)} | {r['wrong']} | {_fmt(r['v_p99'])} "
            f"| {_fmt(r['x_p50'], 3)} | {_fmt(r['x_p99'], 3)} | {silent} | {_fmt(r['false'])} |"
        )
    return out


def speed_table() -> list[str]:
    """Processing cost from ``bench/results.json`` (``make bench``)."""
    res = _load("results.json")
    out = ["| stage | mode | cost | real time |", "|---|---|--:|--:|"]
    for r in res["bench_longstator"]["rows"]:
        budget = r.get("fraction_of_500us_budget")
        rt = f"{1 / budget:.0f}×" if budget else "-"
        out.append(f"| {r['stage']} | {r['mode']} | {r['ns_per_sample']:.0f} ns/sample | {rt} |")
    for name, s in res["bench_shortstator"]["stages"].items():
        rt = s.get("real_time_factor_default_train")
        out.append(
            f"| short-stator {name} | whole recording | "
            f"{s['ns_per_sample_per_probe']:.0f} ns/sample/probe | "
            f"{'-' if rt is None else f'{rt:.0f}× (whole train)'} |"
        )
    live = res.get("bench_live", {}).get("longstator", {}).get("frame_to_result_ms")
    if live:
        out.append(
            f"| live long-stator | CAN frame to result | median {live['median']:.1f} ms, "
            f"p99 {live['p99']:.1f} ms | - |"
        )
    return out


def validation_text() -> str:
    """The whole of ``docs/validation.md``."""
    lines = [
        "# Validation",
        "",
        "Generated by `make report` (`tools/validation_report.py`) from the bench outputs "
        "in `bench/`; do not edit by hand. Each source is re-run by the bench beside it "
        "(`bench/random_longstator.py`, `bench/foreign_longstator.py`, "
        "`bench/random_shortstator.py`, `bench/foreign_shortstator.py`, `make bench`). "
        "The holdout seeds are never used for tuning; the foreign recordings come from an "
        "independent sensor model.",
        "",
        METRICS,
        "## Long-stator switching",
        "",
        *(f"- **{k}**: {what} (`bench/{f}`)" for k, (f, what) in LONG_SOURCES.items()),
        "",
        *long_table(long_rows()),
        "",
        "## Short-stator joints, speed and position",
        "",
        *(f"- **{k}**: {what} (`bench/{f}`)" for k, (f, what) in SHORT_SOURCES.items()),
        "",
        "`lsq+map` matches joints to the surveyed map; `lsq+snap` has no map (position from "
        "the panel length); `pair+panel` is paper B's chain. On the foreign recordings "
        "the start position is not given to the chains, so their positions carry the "
        "start's offset until the map fixes it.",
        "",
        *short_table(short_rows()),
        "",
        "## Processing cost",
        "",
        "One core of the bench machine (`bench/results.json`); real time = the sample period "
        "(500 µs long-stator) over the cost, or recording length over run time for a whole "
        "train's levitation points.",
        "",
        *speed_table(),
        "",
    ]
    return "\n".join(lines)


def readme_summary() -> str:
    """The README's results block: one short table per system (80 columns)."""
    lr = [r for r in long_rows() if r["algorithm"] == "voting"]
    sr = [r for r in short_rows() if r["chain"] == "lsq+map"]
    lines = [
        BEGIN,
        "Long-stator, voting switcher (metrics and all algorithms: "
        "[docs/validation.md](docs/validation.md)):",
        "",
        "| suite | runs | count slips | silent samples | alarm after start |",
        "|---|--:|--:|--:|--:|",
        *(
            f"| {r['suite']} | {r['runs']} | {r['slips']} | {r['silent']} | {r['alarm']} |"
            for r in lr
        ),
        "",
        "Short-stator, `lsq+map` chain:",
        "",
        "| suite | runs | recall | v p99 [km/h] | x p50 [m] | silent x |",
        "|---|--:|--:|--:|--:|--:|",
        *(
            f"| {r['suite']} | {r['runs']} | {_fmt(r['recall'], 3)} | {_fmt(r['v_p99'])} "
            f"| {_fmt(r['x_p50'], 3)} | {'-' if r['silent'] is None else r['silent']} |"
            for r in sr
        ),
        END,
    ]
    return "\n".join(lines)


def readme_with_summary(text: str) -> str:
    """``text`` (the README) with its results block replaced by :func:`readme_summary`."""
    if BEGIN not in text or END not in text:
        raise SystemExit(f"README.md: the markers {BEGIN} ... {END} are missing")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return head + readme_summary() + tail


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 when stale")
    args = parser.parse_args(argv)
    want_val = validation_text()
    want_readme = readme_with_summary(README.read_text())
    if args.check:
        stale = [
            p.name
            for p, want in ((VALIDATION, want_val), (README, want_readme))
            if not p.exists() or p.read_text() != want
        ]
        if stale:
            print(f"stale: {', '.join(stale)}; run `make report`", file=sys.stderr)
            return 1
        return 0
    VALIDATION.write_text(want_val)
    README.write_text(want_readme)
    print(f"wrote {VALIDATION.relative_to(ROOT)} and the results of {README.name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
