"""Feed a short-stator recording block by block through every point's pipeline, restarting
the pipelines at holes in ``t`` (:mod:`maglev_spd.holes`).

The joint events are few (one per joint and point), so they are kept; the samples are
not: a caller reading a recording in row-group batches needs memory for one batch and the
events only. The events are kept compact: the train check runs on each block's events as
they are emitted (the check is a stage fed in emission order, so a block at a time is the
same as the whole segment), and their text columns (``status``, ``probes``) are held as
references to one string per distinct text, about 100 bytes an event in all; the segment
is sorted by crossing time at its end. :func:`~maglev_spd.shortstator.pipeline.
analyze_gaps` is this driver fed one block (or ``block_size`` blocks).

At a hole the pipelines of every point start afresh at the first sample after it, with an
unknown speed. With a joint map (and the ``map`` positioner) the position after the hole
is unknown too and is found again by matching joint intervals to the map: the events
before a point's first ``ok`` event with a position after the hole are flagged
``degraded: position not re-established after a ... s hole in t``; from that event on the
map's own statuses hold.
Without a map nothing can re-establish the position: the new segment starts from the
last event's position dead-reckoned across the hole at its speed, and every event after
the first hole is flagged ``degraded: position dead-reckoned across a ... s hole in t``.

Examples
--------
>>> import numpy as np
>>> from maglev_spd.config import LineConfig, VehicleConfig
>>> d = GapsDriver(VehicleConfig(), LineConfig(), [1], initial_position_m=60.0)
>>> t = np.r_[np.arange(100), 10_000 + np.arange(100)] / 5000.0
>>> d.feed(t, {1: [np.full(200, 8.0)] * 4})
>>> ev = d.finish()
>>> len(ev["t"]), [round(h.length_s, 3) for h in d.holes]
(0, [1.98])
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.holes import HoleFinder, TimeHole, segment_bounds
from maglev_spd.shortstator.consistency import tag_point_events
from maglev_spd.shortstator.pipeline import EVENTS_COLUMNS
from maglev_spd.shortstator.status import merge_position_status

__all__ = ["EVENT_KEYS", "GapsDriver"]

#: the text columns, held compact (one string object per distinct text of a block)
TEXT_KEYS = ("probes", "status")
#: the columns of the driver's events (the events table's plus the fusion's inputs)
EVENT_KEYS = (
    *EVENTS_COLUMNS,
    "direction",
    "n_crossings",
    "accel_mps2",
    "t_emit",
    "position_std_m",
)


class GapsDriver:
    """Every levitation point's :class:`~maglev_spd.shortstator.pipeline.GapPointPipeline`,
    fed block by block, restarted at holes in ``t``; the joint events at :meth:`finish`.

    Parameters are those of :func:`~maglev_spd.shortstator.pipeline.analyze_gaps`;
    ``points`` are the levitation points recorded (1-based). The holes' threshold is in
    the vehicle's ``gap_sensor.sample_rate_hz`` periods.
    """

    def __init__(
        self,
        vehicle: VehicleConfig,
        line: LineConfig,
        points: Sequence[int],
        *,
        initial_position_m: float | None = 0.0,
        initial_speed_mps: float | None = None,
        joint_map: Mapping[str, np.ndarray] | None = None,
        speed: str = "lsq",
        position: str | None = None,
        train_check: bool | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.line = line
        self.points = list(points)
        self.initial_position_m = initial_position_m
        self.initial_speed_mps = initial_speed_mps
        self.joint_map = joint_map
        self.speed = speed
        self.position = position
        self.train_check = (
            not (speed == "pair" and position == "panel") if train_check is None else train_check
        )
        self._finder = HoleFinder(1.0 / vehicle.gap_sensor.sample_rate_hz)
        self._segments: list[dict[str, np.ndarray]] = []
        self._pipes: dict[int, object] = {}
        self._blocks: list[dict[str, np.ndarray]] = []  # the segment's checked events
        self._emitted: dict[int, int] = {}  # events emitted per point in the segment
        self._check: object | None = None
        self._columns: dict[str, np.ndarray] | None = None  # each column's empty array
        self._hole: TimeHole | None = None  # the hole before the current segment
        self._seg_start: tuple[float | None, float | None] = (
            initial_position_m,
            initial_speed_mps,
        )
        self._map_restart = joint_map is not None and position in (None, "map")
        self._dead_reckoned_since: TimeHole | None = None
        self._lags: dict[int, np.ndarray] = {}

    @property
    def holes(self) -> list[TimeHole]:
        """The holes found so far."""
        return list(self._finder.holes)

    @property
    def probe_lags_s(self) -> dict[int, np.ndarray]:
        """Each point's probe lags (relative to the probes' mean) [s] as learned by the end
        of the last segment closed (:attr:`~maglev_spd.shortstator.pipeline.
        GapPointPipeline.probe_lags_s`); a point whose speed stage learns none is left out."""
        return dict(self._lags)

    def _start(self, t0_s: float) -> None:
        from maglev_spd.shortstator.pipeline import point_pipeline

        x0, v0 = self._seg_start
        self._pipes = {
            p: point_pipeline(
                self.vehicle,
                self.line,
                p,
                initial_position_m=x0,
                initial_speed_mps=v0,
                t0_s=t0_s,
                joint_map=self.joint_map,
                speed=self.speed,
                position=self.position,
            )
            for p in self.points
        }
        self._blocks = []
        self._emitted = {p: 0 for p in self.points}
        if self.train_check:
            from maglev_spd.shortstator.pipeline import train_check_from_config

            self._check = train_check_from_config(self.vehicle)
        else:
            self._check = None

    def feed(self, t: np.ndarray, channels: Mapping[int, Sequence[np.ndarray]]) -> None:
        """One block: ``t`` [s] and each point's probe readings [mm] for it."""
        t = np.asarray(t, dtype=np.float64)
        holes = self._finder.feed(t)
        row0 = self._finder.rows - len(t)
        for lo, hi in segment_bounds(len(t), holes, row0):
            hole = next((h for h in holes if h.row == row0 + lo), None)
            if hole is not None:
                self._end_segment(hole)
            if not self._pipes:
                self._start(float(t[lo]))
            new = {}
            for p, gaps in channels.items():
                new[p] = self._pipes[p].process(  # type: ignore[attr-defined]
                    t[lo:hi], *[np.asarray(g)[lo:hi] for g in gaps]
                )
            self._add_block(new)

    def _add_block(self, chunks: Mapping[int, Mapping[str, np.ndarray]]) -> None:
        """The points' events emitted in one block: tagged, merged point by point, checked
        against the train (in emission order), kept compact with their sort keys."""
        from maglev_spd.shortstator.consistency import check_train_consistency

        uses_map = self.joint_map is not None
        parts = []
        for rank, p in enumerate(self.points):
            c = chunks.get(p)
            if c is None:
                continue
            ev = tag_point_events(c, p, uses_map=uses_map)
            ev = {k: np.asarray(ev[k]) for k in EVENT_KEYS}
            if self._columns is None:
                self._columns = {k: v[:0] for k, v in ev.items()}
            n = len(ev["t"])
            if not n:
                continue
            ev["_rank"] = np.full(n, rank, np.int64)
            ev["_emit"] = self._emitted[p] + np.arange(n, dtype=np.int64)
            self._emitted[p] += n
            parts.append(ev)
        if not parts:
            return
        merged = {k: np.concatenate([e[k] for e in parts]) for k in parts[0]}
        if self._check is not None:
            merged = check_train_consistency(
                self._check,  # type: ignore[arg-type]
                merged,
                uses_map=uses_map,
            )
        self._blocks.append(_compact(merged))

    def _end_segment(self, next_hole: TimeHole | None) -> None:
        """Flush the pipelines, check the train, flag after the last hole; set the next
        segment's start from ``next_hole`` (``None``: the end)."""
        if self._pipes:
            flushed = {}
            for p, pipe in self._pipes.items():
                flushed[p] = pipe.flush()  # type: ignore[attr-defined]
                lags = pipe.probe_lags_s  # type: ignore[attr-defined]
                if lags is not None:
                    self._lags[p] = lags
            self._add_block(flushed)
            self._segments.append(self._flag(self._sorted_segment()))
            self._blocks = []
        self._pipes = {}
        if next_hole is None:
            return
        self._hole = next_hole
        if self._map_restart:
            self._seg_start = (None, None)
        else:
            self._dead_reckoned_since = self._dead_reckoned_since or next_hole
            self._seg_start = (self._dead_reckon(next_hole.t_after_s), None)

    def _sorted_segment(self) -> dict[str, np.ndarray]:
        """The segment's events sorted by crossing time ``t``, as a stable sort of the
        points' events one point after the other (the point's order, then emission)."""
        if not self._blocks:
            cols = self._columns or {}
            return {k: np.asarray(cols.get(k, np.zeros(0)))[:0] for k in EVENT_KEYS}
        seg = {k: np.concatenate([b[k] for b in self._blocks]) for k in self._blocks[0]}
        order = np.lexsort((seg.pop("_emit"), seg.pop("_rank"), seg["t"]))
        return {k: v[order] for k, v in seg.items()}

    def _dead_reckon(self, t_s: float) -> float | None:
        """The last event's position carried to ``t_s`` at its speed (else the last start)."""
        for seg in reversed(self._segments):
            ok = np.isfinite(seg["position_m"]) & np.isfinite(seg["speed_mps"])
            if ok.any():
                k = int(np.flatnonzero(ok)[-1])
                dt = t_s - float(seg["t"][k])
                return float(seg["position_m"][k] + seg["speed_mps"][k] * dt)
        return self._seg_start[0]

    def _flag(self, seg: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        status = np.asarray(seg["status"])
        if self._dead_reckoned_since is not None:
            h = self._dead_reckoned_since
            note = np.full(
                len(status),
                f"degraded: position dead-reckoned across a {h.length_s:.6g} s hole in t "
                f"before t={h.t_after_s:.3f} s",
            )
        elif self._hole is not None:
            h = self._hole
            text = (
                f"degraded: position not re-established after a {h.length_s:.6g} s hole in "
                f"t before t={h.t_after_s:.3f} s"
            )
            note = np.full(len(status), "ok", dtype=object)
            for p in np.unique(seg["point"]):
                rows = np.flatnonzero(seg["point"] == p)
                good = np.flatnonzero(
                    np.array([str(x).startswith("ok") for x in status[rows]], bool)
                    & np.isfinite(np.asarray(seg["position_m"], np.float64)[rows])
                )
                until = int(good[0]) if len(good) else len(rows)
                note[rows[:until]] = text
        else:
            return seg
        return _compact({**seg, "status": merge_position_status(status, note)})

    def finish(self) -> dict[str, np.ndarray]:
        """Close the last segment; every segment's events, sorted by ``t`` (the text
        columns as string arrays)."""
        self._end_segment(None)
        if not self._segments:
            return {k: np.zeros(0) for k in EVENT_KEYS}
        out = {k: np.concatenate([s[k] for s in self._segments]) for k in EVENT_KEYS}
        for k in TEXT_KEYS:
            out[k] = np.array(out[k].tolist(), dtype=str) if len(out[k]) else out[k].astype(str)
        return out


def _compact(events: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``events`` with its text columns as object arrays sharing one string per distinct
    text (a fixed-width string array takes its widest text's room for every row)."""
    out = dict(events)
    for k in TEXT_KEYS:
        if k in out:
            a = np.asarray(out[k])
            if a.dtype.kind in ("U", "S"):
                uniq, inv = np.unique(a, return_inverse=True)
                out[k] = np.asarray([str(u) for u in uniq], dtype=object)[inv.reshape(-1)]
    return out
