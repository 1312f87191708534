"""What the live pipeline does per system: build the stages, run a block, tag the output.

:class:`~maglev_spd.live.pipeline.LiveProcessor` assembles samples from frames the same way
for both systems and hands each block to one adapter: :class:`LongStatorAdapter` (the
sensor pair's switcher, one output row per sample) or :class:`ShortStatorAdapter` (one
pipeline per levitation point, joint events merged at train level). The stages are the
ones batch processing builds (:func:`~maglev_spd.longstator.switching.
switcher_from_config`, :func:`~maglev_spd.shortstator.pipeline.point_pipeline`), so a
lossless stream gives exactly the batch result.

A new system's live support is one more adapter with the same four members:
``sample_period_s``, ``n_values``, ``start(t0)``/``restart()`` and ``run_block``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import InputError
from maglev_spd.shortstator.consistency import (
    merge_train_events,
    tag_point_events,
)
from maglev_spd.shortstator.start import DEFAULT_INITIAL_POSITION_M

__all__ = [
    "STATUS_INPUT_MISSING",
    "STATUS_RESYNC",
    "LiveResult",
    "LongStatorAdapter",
    "ShortStatorAdapter",
    "SystemAdapter",
    "status_code",
]

STATUS_INPUT_MISSING = 16
STATUS_RESYNC = 32
# A joint passage takes well under this long [s]: a held (filled-in) input within it of an
# event's crossing time taints the event.
_PASSAGE_S = 0.5
_LONGSTATOR_OUTPUTS = ("phase_deg", "count", "phase_unwrapped_deg", "active", "alarm")


def status_code(status: str) -> int:
    """Joint-event status text → 0 ok, 1 degraded, 2 fault (the result frame's low bits).

    Examples
    --------
    >>> status_code("ok"), status_code("degraded: probe 2 faulty"), status_code("fault")
    (0, 1, 2)
    """
    if status.startswith("ok"):
        return 0
    if status.startswith("fault"):
        return 2
    return 1


@dataclass
class LiveResult:
    """What one processing step produced."""

    samples: dict[str, np.ndarray] = field(default_factory=dict)
    events: dict[str, np.ndarray] = field(default_factory=dict)
    resync: bool = False
    frame_ts: float = 0.0

    @property
    def n_samples(self) -> int:
        """Samples in this step."""
        return len(self.samples.get("t", ()))


class SystemAdapter(Protocol):
    """The per-system part of live processing (see the module docstring)."""

    sample_period_s: float
    n_values: int

    @property
    def started(self) -> bool:
        """Whether the stages are built."""

    def start(self, t0: float) -> None:
        """Build fresh stages for a stream (re)starting at ``t0`` [s]."""

    def restart(self) -> None:
        """Drop the stages after a resync; the next block starts fresh ones."""

    def run_block(
        self, t: np.ndarray, vals: np.ndarray, missing: np.ndarray, final: bool = False
    ) -> LiveResult:
        """Process one block: times ``t`` [s], values ``(n, sources, n_values)``, and the
        ``missing`` (held) mask ``(n, sources)``; ``final`` closes open passages."""


class LongStatorAdapter:
    """The sensor pair's switcher; one output row per sample.

    Parameters
    ----------
    vehicle
        The vehicle (its ``longstator`` and ``switching`` sections).
    algorithm
        Switcher name (default: the config's).

    Examples
    --------
    >>> ad = LongStatorAdapter(VehicleConfig())
    >>> ad.start(0.0)
    >>> vals = np.zeros((4, 2, 2))
    >>> res = ad.run_block(np.arange(4) * 5e-4, vals, np.zeros((4, 2), bool))
    >>> sorted(res.samples)[:3], res.samples["resync"].tolist()
    (['active', 'alarm', 'count'], [False, False, False, False])
    """

    def __init__(self, vehicle: VehicleConfig, algorithm: str | None = None) -> None:
        self.vehicle = vehicle
        self.algorithm = algorithm
        self.sample_period_s = vehicle.longstator.sample_period_s
        self.n_values = 2
        self._switcher: Any = None
        self._resync_mark = False

    @property
    def started(self) -> bool:
        """Whether the switcher is built."""
        return self._switcher is not None

    def start(self, t0: float) -> None:
        """Build a fresh switcher (``t0`` is not needed: the count stays absolute)."""
        from maglev_spd.longstator.switching import switcher_from_config

        self._switcher = switcher_from_config(
            self.vehicle.longstator, self.vehicle.switching, self.algorithm
        )

    def restart(self) -> None:
        """Drop the switcher; the first sample after the resync is marked."""
        self._switcher = None
        self._resync_mark = True

    def run_block(
        self, t: np.ndarray, vals: np.ndarray, missing: np.ndarray, final: bool = False
    ) -> LiveResult:
        """Run the switcher over one block (``final`` changes nothing: no open state)."""
        res = LiveResult()
        if not len(t):
            return res
        c1 = vals[:, 0, 1].astype(np.int64)
        c2 = vals[:, 1, 1].astype(np.int64)
        out = self._switcher.process(vals[:, 0, 0], c1, vals[:, 1, 0], c2)
        resync = np.zeros(len(t), bool)
        if self._resync_mark:
            resync[0] = True
            self._resync_mark = False
        res.samples = {
            "t": t,
            "s1_phase": vals[:, 0, 0],
            "s1_count": c1,
            "s2_phase": vals[:, 1, 0],
            "s2_count": c2,
            **{k: out[k] for k in _LONGSTATOR_OUTPUTS},
            "input_missing": np.asarray(missing.any(axis=1)),
            "resync": resync,
        }
        return res


class ShortStatorAdapter:
    """One pipeline per levitation point; their joint events merged at train level.

    After a resync each point restarts from its last event, extrapolated at that event's
    speed, and every event until the next block with events is flagged (status bit 32).

    Parameters
    ----------
    vehicle, line
        Configuration.
    sources
        The levitation points on the bus (1-based).
    initial_position_m, initial_speed_mps, joint_map
        Start of run and line map, as in ``maglev-spd gaps``.

    Examples
    --------
    >>> ad = ShortStatorAdapter(VehicleConfig(), LineConfig(), [1])
    >>> ad.start(0.0)
    >>> t = np.arange(50) / 5000.0
    >>> res = ad.run_block(t, np.full((50, 1, 4), 10.0), np.zeros((50, 1), bool), final=True)
    >>> len(res.events.get("t", ())), len(res.samples["point1_gap1"])
    (0, 50)
    """

    def __init__(
        self,
        vehicle: VehicleConfig,
        line: LineConfig,
        sources: Sequence[int],
        *,
        initial_position_m: float | None = DEFAULT_INITIAL_POSITION_M,
        initial_speed_mps: float | None = None,
        joint_map: dict[str, np.ndarray] | None = None,
    ) -> None:
        n_points = len(vehicle.levitation_points)
        for p in sources:
            if not 1 <= p <= n_points:
                raise InputError(f"point {p}: the vehicle has levitation points 1..{n_points}")
        self.vehicle = vehicle
        self.line = line
        self.sources = list(sources)
        self.initial_position_m = initial_position_m
        self.initial_speed_mps = initial_speed_mps
        self.joint_map = joint_map
        self.sample_period_s = 1.0 / vehicle.gap_sensor.sample_rate_hz
        self.n_values = len(vehicle.gap_sensor.probe_offsets_mm)
        self._pipes: dict[int, Any] = {}
        self._last_event: dict[int, tuple[float, float, float]] = {}
        self._filled_until: dict[int, float] = {}
        # the train-level check of the events (reset with the pipelines, after a resync)
        from maglev_spd.shortstator.pipeline import train_check_from_config

        self._check = train_check_from_config(vehicle)
        self._resync_pending = False

    @property
    def started(self) -> bool:
        """Whether the points' pipelines are built."""
        return bool(self._pipes)

    def start(self, t0: float) -> None:
        """Build every point's pipeline, from its last event when there was one."""
        from maglev_spd.shortstator.pipeline import point_pipeline

        self._check.reset()
        for p in self.sources:
            x0, v0 = self.initial_position_m, self.initial_speed_mps
            if p in self._last_event:
                te, xe, ve = self._last_event[p]
                x0, v0 = xe + ve * (t0 - te), ve
            self._pipes[p] = point_pipeline(
                self.vehicle,
                self.line,
                p,
                initial_position_m=x0,
                initial_speed_mps=v0,
                t0_s=t0,
                joint_map=self.joint_map,
            )

    def restart(self) -> None:
        """Drop the pipelines; the events until the next ones are flagged."""
        self._pipes.clear()
        self._resync_pending = True

    def _flag(self, ev: dict[str, np.ndarray], p: int) -> dict[str, np.ndarray]:
        """Status codes, and the flags of held input and of a resync."""
        codes = np.array([status_code(str(s)) for s in ev["status"]], np.int64)
        status = np.asarray(ev["status"], dtype=object).copy()
        taint = np.asarray(ev["t"]) - _PASSAGE_S <= self._filled_until.get(p, -np.inf)
        codes[taint] |= STATUS_INPUT_MISSING
        for r in np.flatnonzero(taint):
            status[r] = f"{status[r]}; input frames missing (held)"
        if self._resync_pending:
            codes |= STATUS_RESYNC
            status = np.array(
                [f"{s}; after resync (position extrapolated)" for s in status], dtype=object
            )
        return {**ev, "status": status, "status_code": codes}

    def run_block(
        self, t: np.ndarray, vals: np.ndarray, missing: np.ndarray, final: bool = False
    ) -> LiveResult:
        """Run every point's pipeline over one block and merge their events."""
        res = LiveResult()
        uses_map = self.joint_map is not None
        parts = []
        samples: dict[str, np.ndarray] = {"t": t}
        for i, p in enumerate(self.sources):
            pipe = self._pipes[p]
            gaps = [vals[:, i, j] for j in range(vals.shape[2])]
            for j, g in enumerate(gaps):
                samples[f"point{p}_gap{j + 1}"] = g
            if missing[:, i].any():
                self._filled_until[p] = float(t[missing[:, i]][-1])
            chunks = [pipe.process(t, *gaps)] if len(t) else []
            if final:
                chunks.append(pipe.flush())
            for ev in chunks:
                if ev is None or not len(ev["t"]):
                    continue
                ev = self._flag(tag_point_events(ev, p, uses_map), p)
                parts.append(ev)
                k = len(ev["t"]) - 1
                self._last_event[p] = (
                    float(ev["t"][k]),
                    float(ev["position_m"][k]),
                    float(ev["speed_mps"][k]),
                )
        if parts:
            self._resync_pending = False
            # each point's position against the other points' events, as analyze_gaps
            merged = merge_train_events(parts, self._check, uses_map=uses_map)
            level = np.array([status_code(str(s)) for s in merged["status"]], np.int64)
            codes = merged["status_code"]
            merged["status_code"] = (codes & ~3) | np.maximum(codes & 3, level)
            res.events = merged
        res.samples = samples
        return res
