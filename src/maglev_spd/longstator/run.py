"""Run a switcher over a whole recording's columns, block by block (design.md §3).

The same code serves batch (one block) and replay (10–20 ms blocks); an optional callback
reports progress after each block.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from maglev_spd.longstator.events import EVENT_KINDS
from maglev_spd.longstator.switching import PaperSwitcher
from maglev_spd.stage import Stage, concat_outputs

__all__ = [
    "TIME_HOLE_KIND",
    "SwitchingDriver",
    "SwitchingRun",
    "position_and_speed",
    "run_switching",
]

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


#: the events-table kind of a hole in ``t`` (the switcher restarts after it)
TIME_HOLE_KIND = "time-hole"


@dataclass
class SwitchingRun:
    """The result table, the events table and the detectors' statistics of one run, and
    the holes in ``t`` the switcher was restarted at (:class:`~maglev_spd.holes.TimeHole`)."""

    output: dict[str, np.ndarray]
    events: dict[str, np.ndarray]
    statistics: tuple[np.ndarray, np.ndarray]
    holes: list[Any] = field(default_factory=list)


class SwitchingDriver:
    """Feed a recording block by block through a switcher, restarting it at holes in ``t``.

    Each block's result rows and events come back at once, so a caller can write them out
    and keep nothing (bounded memory); the concatenated results are the same for any block
    split (tested). At a hole (:mod:`maglev_spd.holes`) the driver starts a fresh copy of
    the switcher (:meth:`~maglev_spd.stage.Stage.clone`): a new start-up, whose pair
    offset and count are learnt again. The new segment's output is re-referred by whole
    counter turns (``count_modulus``) to lie within half a turn of the last output before
    the hole (assumed: the train moves less than half a turn during a hole, 2.8 km with a
    65536-count counter and 86 mm periods). ``resync`` is true from the first sample after
    the hole until the new start-up is over: the first sample without ``alarm`` at or
    after the ``pair-offset-acquired`` event of a switcher that learns the pair's offset,
    or the first sample without ``alarm`` of one that does not (at least the first sample
    after the hole). The events get a ``time-hole`` row (``value``: the hole's length
    [s]) at that first sample.

    Parameters
    ----------
    switcher
        The switching stage of the first segment (later segments run clones of it).
    tooth_slot_period_mm, sample_period_s
        Both given: the result has ``position_m`` and ``speed_mps``
        (:func:`position_and_speed`, per segment: the speed's window never spans a hole).
        ``sample_period_s`` also sets the holes' threshold (none are looked for without it).
    count_modulus
        The firmware counter's modulus [counts].

    Examples
    --------
    >>> t = np.r_[np.arange(50), 1000 + np.arange(50)] * 5e-4
    >>> phase = (np.arange(100) * 0.5) % 60.0
    >>> count = (np.arange(100) * 0.5 // 60.0).astype(int) + 10
    >>> d = SwitchingDriver(PaperSwitcher(), sample_period_s=5e-4)
    >>> out, ev = d.feed(t, phase, count, phase, count - 2)
    >>> bool(out["resync"][50]), list(ev["kind"]).count(TIME_HOLE_KIND), len(d.holes)
    (True, 1, 1)
    """

    def __init__(
        self,
        switcher: Stage,
        *,
        tooth_slot_period_mm: float | None = None,
        sample_period_s: float | None = None,
        count_modulus: int = 65536,
    ) -> None:
        from maglev_spd.holes import HoleFinder

        self._template = switcher.clone()
        self.switcher = switcher
        self.tooth_slot_period_mm = tooth_slot_period_mm
        self.sample_period_s = sample_period_s
        self.count_modulus = int(count_modulus)
        self._finder = HoleFinder(sample_period_s) if sample_period_s is not None else None
        self.rows = 0  # rows fed so far
        self._seg_row0 = 0  # the row the current switcher started at
        self._shift = 0  # whole counter turns [counts] added to this segment's output
        self._anchor_deg: float | None = None  # a new segment's output is re-referred to it
        self._last_r: float | None = None
        self._resync = False  # this segment's start-up is not over yet
        self._offset_acquired = False
        self._tail_r = np.zeros(0)
        self._tail_alarm = np.zeros(0, bool)

    @property
    def holes(self) -> list[Any]:
        """The holes found so far (:class:`~maglev_spd.holes.TimeHole`)."""
        return list(self._finder.holes) if self._finder is not None else []

    def _learns_offset(self) -> bool:
        return hasattr(self.switcher, "pair_offset_estimate_deg") and (
            getattr(self.switcher, "pair_offset_deg", None) is None
        )

    def _restart(self, row: int) -> None:
        self.switcher = self._template.clone()
        self._seg_row0 = row
        self._anchor_deg = self._last_r
        self._resync = True
        self._offset_acquired = False
        self._tail_r = np.zeros(0)
        self._tail_alarm = np.zeros(0, bool)

    def feed(
        self, t: np.ndarray, *channels: np.ndarray
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """One block: ``t`` and ``s1_phase, s1_count, s2_phase, s2_count``; returns its
        result rows and events (global ``index``)."""
        from maglev_spd.holes import segment_bounds

        t = np.asarray(t, np.float64)
        arrays = [np.asarray(c) for c in channels]
        holes = self._finder.feed(t) if self._finder is not None else []
        row0 = self.rows
        parts, events = [], []
        for lo, hi in segment_bounds(len(t), holes, row0):
            hole = next((h for h in holes if h.row == row0 + lo), None)
            if hole is not None:
                self._restart(row0 + lo)
            out, ev = self._piece(row0 + lo, t[lo:hi], [a[lo:hi] for a in arrays])
            if hole is not None:
                mark = {
                    "t": np.array([hole.t_after_s]),
                    "index": np.array([hole.row], np.int64),
                    "kind": np.array([TIME_HOLE_KIND], dtype=object),
                    "sensor": np.zeros(1, np.int64),
                    "value": np.array([hole.length_s]),
                }
                events.append(mark)
            parts.append(out)
            events.append(ev)
        self.rows += len(t)
        if not parts:  # an empty block
            out, ev = self._piece(row0, t, arrays)
            parts, events = [out], [ev]
        return concat_outputs(parts), concat_outputs(events)

    def _piece(
        self, row: int, t: np.ndarray, arrays: list[np.ndarray]
    ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
        """Run one hole-free piece starting at global ``row`` through the switcher."""
        out = self.switcher.process(*arrays)
        r = np.asarray(out["phase_unwrapped_deg"], np.float64)
        count = np.asarray(out["count"], np.int64)
        if self._anchor_deg is not None and len(r):
            turn = 60.0 * self.count_modulus
            self._shift = int(np.round((self._anchor_deg - r[0]) / turn)) * self.count_modulus
            self._anchor_deg = None
        if self._shift:
            r = r + 60.0 * self._shift
            count = count + self._shift
        alarm = np.asarray(out["alarm"], bool)
        kinds = np.array([EVENT_KINDS[int(k)] for k in out["event_kind"]], dtype=object)
        idx = np.asarray(out["event_index"], np.int64) + self._seg_row0  # global rows
        resync = np.zeros(len(r), bool)
        if self._resync and len(r):
            start = 0 if row > self._seg_row0 else 1  # the hole's first sample always
            if self._learns_offset() and not self._offset_acquired:
                got = np.flatnonzero(kinds == "pair-offset-acquired")
                self._offset_acquired = bool(len(got))
                start = max(start, int(idx[got[0]]) - row if len(got) else len(r))
            clear = np.flatnonzero(~alarm[start:])
            end = start + int(clear[0]) if len(clear) else len(r)
            resync[:end] = True
            self._resync = end >= len(r)
        result = {
            "t": t,
            "phase_deg": np.asarray(out["phase_deg"]),
            "count": count,
            "phase_unwrapped_deg": r,
            "active": np.asarray(out["active"]),
            "alarm": alarm,
        }
        if self.tooth_slot_period_mm is not None and self.sample_period_s is not None:
            k = len(self._tail_r)
            r_all, a_all = np.r_[self._tail_r, r], np.r_[self._tail_alarm, alarm]
            pos, speed = position_and_speed(
                r_all, a_all, self.tooth_slot_period_mm, self.sample_period_s
            )
            result["position_m"], result["speed_mps"] = pos[k:], speed[k:]
            self._tail_r = r_all[-SPEED_WINDOW_SAMPLES:]
            self._tail_alarm = a_all[-SPEED_WINDOW_SAMPLES:]
        if "pair_offset_deg" in out:
            result["pair_offset_deg"] = np.asarray(out["pair_offset_deg"])
        if self._finder is not None:
            result["resync"] = resync
        result["statistic1"] = np.asarray(out["statistic1"])
        result["statistic2"] = np.asarray(out["statistic2"])
        if len(r):
            self._last_r = float(r[-1])
        local = np.clip(idx - row, 0, max(len(t) - 1, 0))
        events = {
            "t": t[local] if len(idx) else np.zeros(0),
            "index": idx,
            "kind": kinds,
            "sensor": np.asarray(out["event_sensor"]).astype(np.int64),
            "value": np.asarray(out["event_value"], np.float64),
        }
        return result, events


def run_switching(
    columns: Mapping[str, np.ndarray],
    switcher: Stage | None = None,
    *,
    block_size: int | None = None,
    progress: Callable[[int], None] | None = None,
    tooth_slot_period_mm: float | None = None,
    sample_period_s: float | None = None,
    count_modulus: int = 65536,
) -> SwitchingRun:
    """Feed ``s{1,2}_phase``/``s{1,2}_count`` through ``switcher`` in blocks
    (:class:`SwitchingDriver`: restarted at every hole in ``t`` when ``sample_period_s``
    is given).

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
        ``pair_offset_deg``. With ``sample_period_s`` the result has ``resync``.
    count_modulus
        The firmware counter's modulus [counts] (re-referring a segment after a hole).
    """
    sw = switcher if switcher is not None else PaperSwitcher()
    driver = SwitchingDriver(
        sw,
        tooth_slot_period_mm=tooth_slot_period_mm,
        sample_period_s=sample_period_s,
        count_modulus=count_modulus,
    )
    t = np.asarray(columns["t"], np.float64)
    arrays = [np.asarray(columns[c]) for c in ("s1_phase", "s1_count", "s2_phase", "s2_count")]
    n = len(t)
    step = n if not block_size else int(block_size)
    parts, events = [], []
    for lo in range(0, max(n, 1), max(step, 1)):
        out, ev = driver.feed(t[lo : lo + step], *[a[lo : lo + step] for a in arrays])
        parts.append(out)
        events.append(ev)
        if progress is not None:
            progress(min(lo + step, n))
    result = concat_outputs(parts)
    stats = (result.pop("statistic1"), result.pop("statistic2"))
    return SwitchingRun(result, concat_outputs(events), stats, driver.holes)
