"""Run a switcher over a whole recording's columns, block by block (design.md §3).

The same code serves batch (one block) and replay (10–20 ms blocks); an optional callback
reports progress after each block.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from maglev_spd.longstator.events import EVENT_KINDS
from maglev_spd.longstator.switching import PaperSwitcher
from maglev_spd.stage import Stage, concat_outputs

__all__ = ["SwitchingRun", "position_and_speed", "run_switching"]

OUTPUT_COLUMNS = ("phase_deg", "count", "phase_unwrapped_deg", "active", "alarm")
#: samples over which ``speed_mps`` is the mean slope of the output (10 ms at 500 µs)
SPEED_WINDOW_SAMPLES = 20


def position_and_speed(
    phase_unwrapped_deg: np.ndarray,
    alarm: np.ndarray,
    tooth_slot_period_mm: float,
    sample_period_s: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Sensor 1's position along the stator [m] and speed [m/s] from the output phase.

    ``position_m = τ · phase_unwrapped_deg / 60`` (the count's origin is the firmware's);
    ``speed_mps`` is the mean slope over the last :data:`SPEED_WINDOW_SAMPLES` samples
    (causal; NaN for the first ones). Both are NaN wherever ``alarm`` is up within that
    window: no guess is given where the output is not trusted.

    Examples
    --------
    >>> r = 60.0 * 100 + 0.5 * np.arange(40)          # 0.5° per sample
    >>> alarm = np.zeros(40, bool); alarm[30] = True
    >>> x, v = position_and_speed(r, alarm, 86.0, 5e-4)
    >>> round(float(x[0]), 3), round(float(v[25]), 4), bool(np.isnan(v[35]))
    (8.6, 1.4333, True)
    """
    tau_m = tooth_slot_period_mm * 1e-3
    r = np.asarray(phase_unwrapped_deg, np.float64)
    bad = np.asarray(alarm, bool)
    position = np.where(bad, np.nan, tau_m * r / 60.0)
    w = SPEED_WINDOW_SAMPLES
    speed = np.full(len(r), np.nan)
    if len(r) > w:
        speed[w:] = (r[w:] - r[:-w]) / (w * sample_period_s) * tau_m / 60.0
        # any alarm in the window (k - w, k] makes the slope untrusted
        cum = np.r_[0, np.cumsum(bad)]
        any_bad = (cum[w + 1 :] - cum[1:-w]) > 0
        speed[w:][any_bad] = np.nan
    return position, speed


@dataclass
class SwitchingRun:
    """The result table, the events table and the detectors' statistics of one run."""

    output: dict[str, np.ndarray]
    events: dict[str, np.ndarray]
    statistics: tuple[np.ndarray, np.ndarray]


def run_switching(
    columns: Mapping[str, np.ndarray],
    switcher: Stage | None = None,
    *,
    block_size: int | None = None,
    progress: Callable[[int], None] | None = None,
    tooth_slot_period_mm: float | None = None,
    sample_period_s: float | None = None,
) -> SwitchingRun:
    """Feed ``s{1,2}_phase``/``s{1,2}_count`` through ``switcher`` in blocks.

    Parameters
    ----------
    columns
        Recording columns (``t`` and the four long-stator channels).
    switcher
        A switching stage (default: the paper's simplified switcher).
    block_size
        Samples per block (None: the whole recording in one block).
    progress
        Called with the number of samples done after each block.
    tooth_slot_period_mm, sample_period_s
        When both are given, the result also has ``position_m`` and ``speed_mps`` (see
        :func:`position_and_speed`); a switcher that learns the pair's offset adds
        ``pair_offset_deg``.
    """
    sw = switcher if switcher is not None else PaperSwitcher()
    t = np.asarray(columns["t"], np.float64)
    arrays = [np.asarray(columns[c]) for c in ("s1_phase", "s1_count", "s2_phase", "s2_count")]
    n = len(t)
    step = n if not block_size else int(block_size)
    parts = []
    for lo in range(0, max(n, 1), max(step, 1)):
        parts.append(sw.process(*[a[lo : lo + step] for a in arrays]))
        if progress is not None:
            progress(min(lo + step, n))
    out = concat_outputs(parts)
    result = {"t": t, **{k: out[k] for k in OUTPUT_COLUMNS}}
    if tooth_slot_period_mm is not None and sample_period_s is not None:
        result["position_m"], result["speed_mps"] = position_and_speed(
            out["phase_unwrapped_deg"], out["alarm"], tooth_slot_period_mm, sample_period_s
        )
    if "pair_offset_deg" in out:
        result["pair_offset_deg"] = out["pair_offset_deg"]
    idx = out["event_index"]
    events = {
        "t": t[idx] if len(idx) else np.zeros(0),
        "index": idx,
        "kind": np.array([EVENT_KINDS[int(k)] for k in out["event_kind"]], dtype=object),
        "sensor": out["event_sensor"].astype(np.int64),
        "value": out["event_value"],
    }
    return SwitchingRun(result, events, (out["statistic1"], out["statistic2"]))
