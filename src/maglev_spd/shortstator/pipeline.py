"""Paper B's whole chain for one levitation point, and for all points of a recording's arrays.

Examples
--------
>>> from maglev_spd.config import VehicleConfig, LineConfig
>>> from maglev_spd.simulation.shortstator import ShortStatorScenario, simulate_shortstator
>>> sim = simulate_shortstator(VehicleConfig(), LineConfig(),
...     ShortStatorScenario(speed_kmh=36, distance_m=40, points=[1]))
>>> cols = sim.recording.columns
>>> ev = analyze_gaps(cols["t"], {1: [cols[f"point1_gap{j}"] for j in range(1, 5)]},
...     VehicleConfig(), LineConfig(), initial_position_m=60.0)
>>> bool(abs(np.median(ev["speed_mps"]) - 10.0) < 0.1)
True
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig, shortstator_line_default
from maglev_spd.dsp.shortstator_filters import ProbeFilter
from maglev_spd.errors import InputError
from maglev_spd.shortstator.consistency import TrainConsistencyCheck
from maglev_spd.shortstator.faults import FAULT_NAMES, ProbeFaultMonitor
from maglev_spd.shortstator.joints import MAX_JOINT_WIDTH_MM, CrossingDetector, events_to_outputs
from maglev_spd.shortstator.kernel import FUSED, WRITE_CODES, run_kernel
from maglev_spd.shortstator.position import PanelPositioner
from maglev_spd.shortstator.position_map import MapMatcher, SnapPositioner
from maglev_spd.shortstator.probe_model import lag_delay_s
from maglev_spd.shortstator.speed import PairSpeedEstimator
from maglev_spd.shortstator.speed_lsq import LsqSpeedEstimator
from maglev_spd.shortstator.start import DEFAULT_INITIAL_POSITION_M
from maglev_spd.shortstator.status import merge_position_status
from maglev_spd.stage import Outputs, Stage

__all__ = [
    "EVENTS_COLUMNS",
    "POSITIONING_KEYS",
    "POSITION_STAGES",
    "SPEED_STAGES",
    "GapPointPipeline",
    "analyze_gaps",
    "point_pipeline",
    "train_check_from_config",
]

#: Speed stages by name (same interface): paper B's pair rule, least squares over all probes.
SPEED_STAGES: dict[str, type[PairSpeedEstimator]] = {
    "pair": PairSpeedEstimator,
    "lsq": LsqSpeedEstimator,
}
#: Position stages by name (same interface ``(t, speed_mps) -> position_m, map_joint``):
#: paper B's nearest panel, panel snapping aware of missed/spurious joints, line-map matching.
POSITION_STAGES: dict[str, type[PanelPositioner] | type[SnapPositioner] | type[MapMatcher]] = {
    "panel": PanelPositioner,
    "snap": SnapPositioner,
    "map": MapMatcher,
}
#: The ``vehicle.toml`` ``[positioning]`` keys each position stage is built with (the
#: rest of its parameters come from the line and the run).
POSITIONING_KEYS: dict[str, tuple[str, ...]] = {
    "panel": (),
    "snap": (
        "accel_nominal_mps2",
        "skip_penalty",
        "slow_penalty",
        "max_panels",
        "snap_tol_m",
        "remember_joints",
        "length_penalty",
        "ambiguity_margin",
    ),
    "map": (
        "accel_nominal_mps2",
        "skip_penalty",
        "slow_penalty",
        "gate_m",
        "gate_fraction",
        "relock_after",
        "buffer_events",
        "min_events",
        "lock_margin",
        "slip_joints",
        "slip_margin",
        "slip_events",
        "ambiguity_margin",
        "resolve_margin",
    ),
}

EVENTS_COLUMNS = (
    "t",
    "point",
    "joint",
    "speed_mps",
    "position_m",
    "width_mm",
    "step_mm",
    "probes",
    "status",
)


class GapPointPipeline(Stage):
    """Filter → fault marks → crossings → pair speed → position for one levitation point.

    Parameters
    ----------
    vehicle
        Vehicle configuration (gap sensor geometry and range; the position stage's
        ``[positioning]`` keys, :data:`POSITIONING_KEYS`).
    panel_lengths_m
        Standard rail-panel lengths [m].
    offset_m
        The point's probe-1 offset behind the train reference [m].
    initial_position_m, initial_speed_mps, t0_s
        Known start of the run (see :class:`~maglev_spd.shortstator.position.PanelPositioner`).
    joint_positions_m, joint_ids
        This side's joint map, when known.
    speed, position
        Stage names (:data:`SPEED_STAGES`, :data:`POSITION_STAGES`).
    fused
        Run steps 1–4 (filter, faults, crossings) in one compiled pass
        (:func:`~maglev_spd.shortstator.kernel.point_kernel`); ``False`` runs the three stages
        one after the other. Same outputs and states either way (tested); the fused pass
        allocates no per-sample arrays and is several times faster.
    spurious_per_m
        Joint-like rail features per metre of this side that the improved positioners
        weigh a match against (``snap``, ``map``; the line's
        ``shortstator.spurious_features_per_km`` / 1000) [1/m].

    Inputs ``t`` [s] and the raw readings ``gap1..gapP`` [mm]; outputs the joint events of
    :class:`~maglev_spd.shortstator.speed.PairSpeedEstimator` plus ``position_m`` and
    ``map_joint``.

    A *fault row* is output, whether or not a joint is seen, at the sample where fewer than
    two probes are left healthy (with four probes: three or more marked faulty by
    :class:`~maglev_spd.shortstator.faults.ProbeFaultMonitor`), and again whenever the set
    of faulty probes changes while it lasts: ``t`` (that sample), ``status`` ``fault: probe
    1 dead; probe 2 dead; probe 3 stuck; fewer than two healthy probes, no speed (alarm)``,
    no speed, position or joint. No crossing can give a speed then, so the train's SPD must
    hear of it before the next joint, not at it. Rows come in the order of ``t_emit``.

    Examples
    --------
    >>> import numpy as np
    >>> pipe = GapPointPipeline(VehicleConfig())
    >>> out = pipe.process(np.arange(100) / 5000.0, *[np.full(100, 8.0)] * 4)
    >>> len(out["t"])
    0
    """

    latency_samples = 0

    def __init__(
        self,
        vehicle: VehicleConfig,
        panel_lengths_m: tuple[float, ...] = (12.0, 9.0, 6.0),
        offset_m: float = 0.0,
        initial_position_m: float | None = DEFAULT_INITIAL_POSITION_M,
        initial_speed_mps: float | None = None,
        t0_s: float = 0.0,
        joint_positions_m: tuple[float, ...] | None = None,
        joint_ids: tuple[int, ...] | None = None,
        speed: str = "lsq",
        position: str | None = None,
        fused: bool = True,
        spurious_per_m: float = shortstator_line_default("spurious_features_per_km") / 1000.0,
    ) -> None:
        if speed not in SPEED_STAGES:
            raise InputError(f"speed={speed!r} unknown (allowed: {', '.join(SPEED_STAGES)})")
        if position is None:
            position = "map" if joint_positions_m is not None else "snap"
        if position not in POSITION_STAGES:
            raise InputError(
                f"position={position!r} unknown (allowed: {', '.join(POSITION_STAGES)})"
            )
        if initial_position_m is None and position != "map":
            raise InputError(
                f"position={position!r} needs initial_position_m; an unknown start "
                "is found only by matching to the joint map (position='map')"
            )
        if position == "map" and joint_positions_m is None:
            raise InputError("position='map' needs the line's joint map (--joint-map)")
        self.speed = speed
        self.position = position
        self.fused = fused
        self.vehicle = vehicle
        self.panel_lengths_m = tuple(panel_lengths_m)
        self.offset_m = offset_m
        self.initial_position_m = initial_position_m
        self.initial_speed_mps = initial_speed_mps
        self.t0_s = t0_s
        self.joint_positions_m = joint_positions_m
        self.joint_ids = joint_ids
        self.spurious_per_m = spurious_per_m
        gs = vehicle.gap_sensor
        n = len(gs.probe_offsets_mm)
        fs = gs.sample_rate_hz
        self._filter = ProbeFilter(
            n, fs, range_min_mm=gs.range_min_mm, range_max_mm=gs.range_max_mm
        )
        self._faults = ProbeFaultMonitor(
            n, fs, range_min_mm=gs.range_min_mm, range_max_mm=gs.range_max_mm
        )
        self._crossings = CrossingDetector(
            n,
            fs,
            probe_offsets_mm=tuple(gs.probe_offsets_mm),
            reach_mm=gs.footprint_mm + MAX_JOINT_WIDTH_MM,
        )
        geometry = (tuple(gs.probe_offsets_mm), gs.footprint_mm, fs)
        self._speed: PairSpeedEstimator
        if SPEED_STAGES[speed] is LsqSpeedEstimator:
            # each probe's lag is learned from the intervals between panels' joints,
            # starting from the commissioned lags when calibrate wrote them
            lag0 = None if gs.probe_lag_s is None else lag_delay_s(gs.probe_lag_s, fs)
            self._speed = LsqSpeedEstimator(
                *geometry,
                off_mm=self._crossings.off_mm,
                t0_s=t0_s,
                panel_lengths_m=self.panel_lengths_m,
                initial_lags_s=lag0,
                map_feed=position == "map",
            )
        else:
            self._speed = SPEED_STAGES[speed](*geometry, off_mm=self._crossings.off_mm, t0_s=t0_s)
        args = (
            self.panel_lengths_m,
            offset_m,
            initial_position_m,
            t0_s,
            initial_speed_mps,
            joint_positions_m,
            joint_ids,
        )
        self._position: PanelPositioner | SnapPositioner | MapMatcher
        if position == "panel":
            self._position = PanelPositioner(*args)
        else:  # the improved positioners weigh a match against a rail feature
            improved = SnapPositioner if position == "snap" else MapMatcher
            tunables = {k: getattr(vehicle.positioning, k) for k in POSITIONING_KEYS[position]}
            self._position = improved(*args, spurious_per_m=spurious_per_m, **tunables)
        #: with a joint map the lsq speed names each passage on the map as it estimates it
        #: (the map's distances teach the probes' lags): the positions of this block's
        #: events so far, one output per event
        self._named: list[Outputs] | None = None
        if isinstance(self._speed, LsqSpeedEstimator) and self._speed.map_feed:
            self._named = []
            self._speed.set_joint_feed(self._name_joint)
        super().__init__()

    def _name_joint(self, t_event: float, speed_mps: float) -> float:
        """Position one passage as the speed stage estimates it; the map position [m] of
        its joint when the map matcher names it (NaN: not named)."""
        pos = self._position.process(np.array([t_event]), np.array([speed_mps]))
        if self._named is not None:
            self._named.append(pos)
        named = int(pos["map_joint"][0]) >= 0
        return float(pos["position_m"][0]) if named else math.nan

    @property
    def positioner(self) -> PanelPositioner | SnapPositioner | MapMatcher:
        """The position stage, as built from the line, the run and ``[positioning]``."""
        return self._position

    @property
    def probe_lags_s(self) -> np.ndarray | None:
        """Each probe's learned time offset (lag) relative to the probes' mean [s]
        (:class:`~maglev_spd.shortstator.probe_model.ProbeTimingModel`); ``None`` for
        paper B's pair speed, which does not learn it.

        Examples
        --------
        >>> pipe = point_pipeline(VehicleConfig(), LineConfig(), 1, initial_position_m=0.0,
        ...                       initial_speed_mps=None, t0_s=0.0)
        >>> pipe.probe_lags_s.tolist()
        [0.0, 0.0, 0.0, 0.0]
        """
        if isinstance(self._speed, LsqSpeedEstimator):
            return self._speed.timing.lags_s()
        return None

    @property
    def _stages(self) -> tuple[Stage, ...]:
        return (self._filter, self._faults, self._crossings, self._speed, self._position)

    def _substages(self) -> dict[str, Stage]:
        return {str(i): s for i, s in enumerate(self._stages)}

    def _reset(self) -> None:
        # the faulty probes (bit j: probe j + 1) of a standing fault alarm; 0: none
        self._state = {"alarm_mask": np.zeros(1, dtype=np.int64)}
        # the outputs of a block without events (most blocks of a live stream), once seen
        self._no_events: Outputs | None = None
        if self._named is not None:
            self._named = []

    def _fault_rows(self, t: np.ndarray, codes: np.ndarray) -> tuple[np.ndarray, list[str]]:
        """Indices into ``t`` and statuses of this block's fault rows (class docstring) from
        the probes' fault codes ``codes`` (P, N)."""
        n_probes = codes.shape[0]
        faulty = codes != 0
        bits = (faulty.astype(np.int64) << np.arange(n_probes, dtype=np.int64)[:, None]).sum(0)
        mask = np.where(n_probes - faulty.sum(axis=0) < 2, bits, 0)
        st = self._state["alarm_mask"]
        prev = np.concatenate([st, mask[:-1]])
        idx = np.flatnonzero((mask != prev) & (mask != 0))
        if len(mask):
            st[0] = mask[-1]
        statuses = []
        for i in idx:
            names = "; ".join(
                f"probe {j + 1} {FAULT_NAMES[int(codes[j, i])]}"
                for j in range(n_probes)
                if codes[j, i] != 0
            )
            statuses.append(f"fault: {names}; fewer than two healthy probes, no speed (alarm)")
        return idx, statuses

    @staticmethod
    def _with_fault_rows(
        out: Outputs, t: np.ndarray, idx: np.ndarray, statuses: list[str]
    ) -> Outputs:
        """``out`` with the fault rows at ``t[idx]`` merged in, in the order of ``t_emit``."""
        if not len(idx):
            return out
        rows: dict[str, np.ndarray] = {}
        n = len(idx)
        for key, col in out.items():
            col = np.asarray(col)
            if key in ("t", "t_emit"):
                rows[key] = t[idx].astype(col.dtype)
            elif key == "status":
                rows[key] = np.array(statuses, dtype=str)
            elif col.dtype.kind == "f":
                rows[key] = np.full(n, np.nan, dtype=col.dtype)
            elif col.dtype.kind in "iu":
                rows[key] = np.full(n, -1 if key in ("joint", "map_joint") else 0, col.dtype)
            elif col.dtype.kind == "b":
                rows[key] = np.zeros(n, dtype=bool)
            else:
                rows[key] = np.full(n, "", dtype=str)
        merged = {k: np.concatenate([np.asarray(out[k]), rows[k]]) for k in out}
        order = np.argsort(merged["t_emit"], kind="stable")
        return {k: v[order] for k, v in merged.items()}

    def _finish(self, ev: Outputs) -> Outputs:
        if self._named:  # positioned passage by passage as the speed stage estimated them
            named, self._named = self._named, []
            pos = {k: np.concatenate([np.asarray(p[k]) for p in named]) for k in named[0]}
            if len(pos["position_m"]) != len(ev["t"]):
                raise RuntimeError("joint feed out of step with the speed stage's events")
        else:
            pos = dict(self._position.process(ev["t"], ev["speed_mps"]))
        # the improved positioners say why a position or joint id is doubtful: the
        # event's status carries it (paper B's panel positioner has no such output)
        pstatus = pos.pop("position_status", None)
        out = {**ev, **pos}
        if "position_std_m" not in out:  # (paper B's panel positioner does not say)
            out["position_std_m"] = np.full(len(ev["t"]), np.nan)
        if pstatus is not None:
            out["status"] = merge_position_status(ev["status"], pstatus)
        return out

    def process(self, t: np.ndarray, *gaps: np.ndarray) -> Outputs:  # type: ignore[override]
        """Process one block of samples."""
        n = len(gaps)
        if self.fused:
            if n != self._filter.n_probes:
                raise InputError(f"expected {self._filter.n_probes} probe arrays, got {n}")
            t = np.ascontiguousarray(t, dtype=np.float64)
            try:
                x = np.array(gaps, dtype=np.float64)  # one copy in C, half the loop's time
            except (ValueError, TypeError):
                x = None  # ragged or not numbers: said below
            if x is None or x.shape != (n, len(t)) or t.ndim != 1:
                for j, g in enumerate(gaps):
                    if np.shape(g) != t.shape or t.ndim != 1:
                        raise InputError(
                            f"probe {j + 1}: shape {np.shape(g)} differs from t {t.shape} "
                            "(1-D arrays of one length expected)"
                        )
                raise InputError("the probes' readings must be numbers")
            codes = np.zeros((n, len(t)), dtype=np.int8)
            rows, steps = run_kernel(
                FUSED | WRITE_CODES,
                self._filter,
                self._faults,
                self._crossings,
                t,
                x,
                code_out=codes,
            )
            alarm_idx, alarm_status = self._fault_rows(t, codes)
            if (
                not len(rows)
                and not len(steps)
                and not len(alarm_idx)
                and self._no_events is not None
            ):
                # no crossing, no height step, no fault row: the speed and position stages
                # would take nothing and change nothing (in 20 ms blocks they cost most of a
                # block)
                return dict(self._no_events)
            cr = events_to_outputs(rows, steps)
        else:
            f = self._filter.process(*gaps)
            fc = self._faults.process(*gaps)
            cr = self._crossings.process(
                t, *[f[f"s{j + 1}"] for j in range(n)], *[fc[f"fault{j + 1}"] for j in range(n)]
            )
            t = np.asarray(t, dtype=np.float64)
            alarm_idx, alarm_status = self._fault_rows(
                t, np.array([fc[f"fault{j + 1}"] for j in range(n)]).reshape(n, len(t))
            )
        out = self._finish(self._speed.process(*cr.values()))
        if not len(out["t"]) and not len(alarm_idx):
            self._no_events = dict(out)
        return self._with_fault_rows(out, t, alarm_idx, alarm_status)

    def flush(self) -> Outputs:
        """Close the last open joint passage (end of the recording)."""
        return self._finish(self._speed.flush())


def point_pipeline(
    vehicle: VehicleConfig,
    line: LineConfig,
    point: int,
    *,
    initial_position_m: float | None,
    initial_speed_mps: float | None,
    t0_s: float,
    joint_map: Mapping[str, np.ndarray] | None = None,
    speed: str = "lsq",
    position: str | None = None,
) -> GapPointPipeline:
    """The :class:`GapPointPipeline` of levitation point ``point`` (1-based), from the
    configuration: its offset on the train, the line's panels and spurious-feature rate,
    and its side's joints from ``joint_map`` (``side`` 0 left / 1 right). The one wiring
    that batch (:func:`analyze_gaps`) and live (:class:`~maglev_spd.live.pipeline.LiveProcessor`)
    both use.

    Examples
    --------
    >>> pipe = point_pipeline(VehicleConfig(), LineConfig(), 1, initial_position_m=0.0,
    ...                       initial_speed_mps=None, t0_s=0.0)
    >>> pipe.offset_m == VehicleConfig().levitation_points[0].offset_m
    True
    """
    lp = vehicle.levitation_points[point - 1]
    jpos = jids = None
    if joint_map is not None:
        side = 0 if lp.side == "left" else 1
        sel = np.asarray(joint_map["side"]) == side
        # as Python floats / ints (the stages' parameter types), not numpy scalars
        jpos = tuple(np.asarray(joint_map["position_m"], dtype=float)[sel].tolist())
        jids = tuple(np.asarray(joint_map["joint"], dtype=int)[sel].tolist())
    return GapPointPipeline(
        vehicle,
        tuple(line.shortstator.panel_lengths_m),
        lp.offset_m,
        initial_position_m,
        initial_speed_mps,
        t0_s,
        jpos,
        jids,
        speed=speed,
        position=position,
        spurious_per_m=line.shortstator.spurious_features_per_km / 1000.0,
    )


def train_check_from_config(vehicle: VehicleConfig) -> TrainConsistencyCheck:
    """The train-level position check of a vehicle configuration: one state per levitation
    point, ``[positioning] train_check_*`` (what batch and live both run).

    Examples
    --------
    >>> train_check_from_config(VehicleConfig()).tol_m
    0.3
    """
    pos = vehicle.positioning
    return TrainConsistencyCheck(
        len(vehicle.levitation_points),
        horizon_s=pos.train_check_horizon_s,
        tol_m=pos.train_check_tol_m,
        accel_max_mps2=pos.train_check_accel_max_mps2,
    )


def analyze_gaps(
    t: np.ndarray,
    channels: Mapping[int, Sequence[np.ndarray]],
    vehicle: VehicleConfig,
    line: LineConfig,
    *,
    initial_position_m: float | None = DEFAULT_INITIAL_POSITION_M,
    initial_speed_mps: float | None = None,
    joint_map: Mapping[str, np.ndarray] | None = None,
    block_size: int | None = None,
    speed: str = "lsq",
    position: str | None = None,
    train_check: bool | None = None,
) -> dict[str, np.ndarray]:
    """Run :class:`GapPointPipeline` over every levitation point; joint events sorted by ``t``.

    Parameters
    ----------
    t
        Sample times [s], strictly increasing.
    channels
        Levitation point number (1-based, as in ``point{p}_gap{j}``) → its probes' readings.
    vehicle, line
        Configuration (probe geometry, the points' offsets and sides, panel lengths).
    initial_position_m, initial_speed_mps
        Train reference position [m] and speed [m/s] at ``t[0]``; a speed of ``None`` is
        unknown: the distance to the first joint spans a departure from rest to a train
        moving at the first measured speed all along, flagged until a joint map tells
        (:mod:`~maglev_spd.shortstator.position_map`; paper B's panel positioner holds the
        first measured speed instead, as the paper does). The position defaults to
        :data:`~maglev_spd.shortstator.start.DEFAULT_INITIAL_POSITION_M` (0: positions
        relative to the first sample); ``None`` is an unknown start, found on
        ``joint_map`` (:func:`~maglev_spd.shortstator.start.resolve_initial_position_m`).
    joint_map
        Joint table (``joint``, ``position_m``, ``side`` 0 = left / 1 = right); when given,
        joints are matched to it and ``joint`` is the map's index.
    speed, position
        Stage names (:data:`SPEED_STAGES`, :data:`POSITION_STAGES`); ``position=None`` =
        ``"map"`` with a joint map, else ``"snap"``. Paper B's baseline: ``"pair"``,
        ``"panel"``.
    block_size
        Process in blocks of this many samples (as a live system would); ``None`` = one block.
    train_check
        Check each event's position against the other points' events
        (:class:`~maglev_spd.shortstator.consistency.TrainConsistencyCheck`: an inconsistent
        one is flagged ``position may be off`` and its map id withheld). ``None`` = on,
        except for paper B's baseline chain (``speed="pair"`` with ``position="panel"``),
        which stays as the paper has it.

    Returns
    -------
    dict
        Columns of :data:`EVENTS_COLUMNS` plus ``direction``, ``n_crossings``,
        ``accel_mps2``, ``t_emit`` and ``position_std_m`` (the positioner's standard
        deviation of a flagged position [m]: 0 for a trusted one, NaN where the stage does
        not say).
    """
    t = np.asarray(t, dtype=np.float64)
    if t.ndim != 1 or len(t) < 2:
        raise InputError(f"t must be 1-D with >= 2 samples, got shape {t.shape}")
    from maglev_spd.shortstator.driver import GapsDriver

    n_probes = len(vehicle.gap_sensor.probe_offsets_mm)
    n_points = len(vehicle.levitation_points)
    for p, gaps in channels.items():
        if not 1 <= p <= n_points:
            raise InputError(f"point {p}: the vehicle has levitation points 1..{n_points}")
        if len(gaps) != n_probes:
            raise InputError(
                f"point {p}: has {len(gaps)} probe channels, the gap sensor has "
                f"{n_probes} (point{p}_gap1..gap{n_probes})"
            )
        for j, g in enumerate(gaps):
            if np.shape(g) != t.shape:
                raise InputError(
                    f"point{p}_gap{j + 1}: length {np.shape(g)} differs from t {t.shape}"
                )
    driver = GapsDriver(
        vehicle,
        line,
        list(channels),
        initial_position_m=initial_position_m,
        initial_speed_mps=initial_speed_mps,
        joint_map=joint_map,
        speed=speed,
        position=position,
        train_check=train_check,
    )
    step = block_size or len(t)
    for i in range(0, len(t), step):
        driver.feed(
            t[i : i + step],
            {p: [np.asarray(g)[i : i + step] for g in gaps] for p, gaps in channels.items()},
        )
    return driver.finish()
