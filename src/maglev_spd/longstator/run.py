"""Run a switcher over a whole recording's columns, block by block (design.md §3).

The same code serves batch (one block) and replay (10–20 ms blocks); an optional callback
reports progress after each block.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from maglev_spd.longstator.switching import EVENT_KINDS, PaperSwitcher
from maglev_spd.stage import Stage, concat_outputs

__all__ = ["SwitchingRun", "run_switching"]

OUTPUT_COLUMNS = ("phase_deg", "count", "phase_unwrapped_deg", "active", "alarm")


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
    idx = out["event_index"]
    events = {
        "t": t[idx] if len(idx) else np.zeros(0),
        "index": idx,
        "kind": np.array([EVENT_KINDS[int(k)] for k in out["event_kind"]], dtype=object),
        "sensor": out["event_sensor"].astype(np.int64),
        "value": out["event_value"],
    }
    return SwitchingRun(result, events, (out["statistic1"], out["statistic2"]))
