"""Train-level check of each joint event's position against the other points' events.

Every levitation point's positioner dead-reckons and matches joints on its own, from its
own events only; a rail feature where its dead reckoning is wide (the first event after a
start from rest) can be taken for a joint metres away, with nothing on that point to say
so. The other points of the same train crossed other joints a moment before, and each of
their events gives the train reference position and speed at its time.
:class:`TrainConsistencyCheck` compares each event with the nearest-in-time trusted event
of another point (within ``horizon_s``): between the two, with the two measured speeds
and ``|acceleration| ≤ accel_max_mps2``, the train can have travelled only so little or so
much (the positioners' kinematic bounds, :func:`~maglev_spd.shortstator.position_map.
kinematic_bounds`). An event whose position lies more than ``tol_m`` outside that range is
*inconsistent*: its caller flags it (``position may be off``) and withholds its joint id.
It is no reference itself, nor is an event the caller does not trust (a position flag, a
fault, no speed).

Events go in in the order they are emitted (``t_emit``), the order a live system sees
them; the reference may be an event of a later crossing time that was emitted earlier.
Which of two inconsistent events is wrong is not known: the later one is flagged, the
earlier one was emitted already. A loud flag on a right event is the price of no silent
slip.

Examples
--------
>>> import numpy as np
>>> chk = TrainConsistencyCheck(n_points=2)
>>> out = chk.process(np.array([1.0, 1.1]), np.array([2, 1]), np.array([50.0, 53.5]),
...     np.array([5.0, 5.0]), np.array([True, True]))
>>> out["inconsistent"].tolist(), [round(float(x), 2) for x in out["off_m"]]
([False, True], [nan, 2.99])
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from maglev_spd.config import positioning_default
from maglev_spd.errors import InputError
from maglev_spd.shortstator.position_map import kinematic_bounds
from maglev_spd.shortstator.status import merge_position_status, position_flagged
from maglev_spd.stage import Outputs, Stage

__all__ = [
    "TrainConsistencyCheck",
    "check_train_consistency",
    "merge_train_events",
    "tag_point_events",
]


class TrainConsistencyCheck(Stage):
    """Each event's train position against the nearest trusted event of another point.

    ``horizon_s``, ``tol_m`` and ``accel_max_mps2`` are ``vehicle.toml``'s ``[positioning]``
    ``train_check_*`` keys, whose defaults are the ones here
    (:func:`~maglev_spd.shortstator.pipeline.train_check_from_config`).

    Parameters
    ----------
    n_points
        Levitation points of the train (events name them 1..n_points).
    horizon_s
        A reference event at most this far in time from the event [s].
    tol_m
        Allowed distance outside the kinematic range [m]: the events' own position errors
        (mm at a joint) and the speeds' (cm over a second), with margin; a rail feature
        0.2 m from a joint stays within.
    accel_max_mps2
        Largest |acceleration| of the train [m/s²] (the positioners' 2.5 m/s²).

    ``process(t, point, position_m, speed_mps, trusted)`` takes the events in emission
    order and returns ``inconsistent`` (bool), ``off_m`` (how far this event's position
    lies outside the range the reference allows [m], signed, 0 inside it, NaN without a
    reference or a speed), ``reference_point`` (0 without) and ``reference_t`` [s].
    Latency: 0 events.
    """

    def __init__(
        self,
        n_points: int,
        horizon_s: float = positioning_default("train_check_horizon_s"),
        tol_m: float = positioning_default("train_check_tol_m"),
        accel_max_mps2: float = positioning_default("train_check_accel_max_mps2"),
    ) -> None:
        if n_points < 1:
            raise InputError(f"n_points={n_points} must be >= 1")
        for name, v in (
            ("horizon_s", horizon_s),
            ("tol_m", tol_m),
            ("accel_max_mps2", accel_max_mps2),
        ):
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name}={v} must be finite and > 0")
        self.n_points = int(n_points)
        self.horizon_s = float(horizon_s)
        self.tol_m = float(tol_m)
        self.accel_max_mps2 = float(accel_max_mps2)
        super().__init__()

    def _reset(self) -> None:
        n = self.n_points
        # each point's last trusted, consistent event: t [s], x [m], v [m/s]
        self._state = {"ref": np.full((n, 3), np.nan)}

    def process(  # type: ignore[override]
        self,
        t: np.ndarray,
        point: np.ndarray,
        position_m: np.ndarray,
        speed_mps: np.ndarray,
        trusted: np.ndarray,
    ) -> Outputs:
        t = np.asarray(t, dtype=np.float64)
        n = len(t)
        point = np.asarray(point, dtype=np.int64)
        x = np.asarray(position_m, dtype=np.float64)
        v = np.asarray(speed_mps, dtype=np.float64)
        ok = np.asarray(trusted, dtype=bool)
        if any(len(arr) != n for arr in (point, x, v, ok)):
            raise InputError("TrainConsistencyCheck: inputs differ in length")
        if n and (point.min() < 1 or point.max() > self.n_points):
            raise InputError(f"point numbers must lie in 1..{self.n_points}")
        ref = self._state["ref"]
        inconsistent = np.zeros(n, dtype=bool)
        off = np.full(n, np.nan)
        ref_point = np.zeros(n, dtype=np.int64)
        ref_t = np.full(n, np.nan)
        # a handful of events per second: plain Python over the few points
        for i in range(n):
            p = int(point[i]) - 1
            best, best_dt = -1, math.inf
            for q in range(self.n_points):
                dt = abs(t[i] - ref[q, 0])
                if q != p and dt <= self.horizon_s and dt < best_dt:
                    best, best_dt = q, dt
            if best >= 0 and math.isfinite(x[i]) and math.isfinite(v[i]):
                tq, xq, vq = ref[best]
                # the two in time order: the distance between them against the range the
                # two speeds allow (the later one's position minus the earlier one's)
                later = t[i] >= tq
                d = x[i] - xq if later else xq - x[i]
                lo, hi = (
                    kinematic_bounds(vq, v[i], t[i] - tq, self.accel_max_mps2)
                    if later
                    else kinematic_bounds(v[i], vq, tq - t[i], self.accel_max_mps2)
                )
                outside = d - min(max(d, lo), hi)
                off[i] = outside if later else -outside
                ref_point[i] = best + 1
                ref_t[i] = tq
                inconsistent[i] = abs(outside) > self.tol_m
            if ok[i] and not inconsistent[i] and math.isfinite(x[i]) and math.isfinite(v[i]):
                ref[p] = (t[i], x[i], v[i])
        return {
            "inconsistent": inconsistent,
            "off_m": off,
            "reference_point": ref_point,
            "reference_t": ref_t,
        }


def check_train_consistency(
    check: TrainConsistencyCheck, events: dict[str, np.ndarray], uses_map: bool
) -> dict[str, np.ndarray]:
    """Run ``check`` over a block of joint events (any order; taken in emission order,
    ``t_emit``) and fold its verdict in: an inconsistent event's ``status`` gains ``position
    may be off by … m against point q's event at t=… s`` (``ok`` becomes ``degraded``) and,
    with a map, its ``joint`` is withheld (−1, ``joint id withheld``). Returns the events in
    their input order."""
    n = len(events["t"])
    if not n:
        return events
    order = np.argsort(events.get("t_emit", events["t"]), kind="stable")
    status = np.asarray(events["status"]).astype(str)
    speed = np.asarray(events["speed_mps"], dtype=np.float64)
    trusted = ~np.char.startswith(status, "fault") & ~position_flagged(status) & np.isfinite(speed)
    res = check.process(
        events["t"][order],
        events["point"][order],
        events["position_m"][order],
        speed[order],
        trusted[order],
    )
    if not res["inconsistent"].any():
        return events
    reasons = np.full(n, "ok", dtype=object)
    joint = np.asarray(events["joint"]).copy()
    for j in np.flatnonzero(res["inconsistent"]):
        i = order[j]
        reason = (
            f"degraded: position may be off by {res['off_m'][j]:+.2f} m against point "
            f"{res['reference_point'][j]}'s event at t={res['reference_t'][j]:.3f} s"
        )
        if uses_map and joint[i] >= 0:
            reason += "; joint id withheld"
            joint[i] = -1
        reasons[i] = reason
    return {**events, "status": merge_position_status(status, reasons), "joint": joint}


def tag_point_events(
    events: Mapping[str, np.ndarray], point: int, uses_map: bool
) -> dict[str, np.ndarray]:
    """One levitation point's joint events as rows of the train's events table.

    Adds the ``point`` column (1-based) and, with a joint map, names each joint by its map
    index (``joint`` = ``map_joint``). Batch (:func:`~maglev_spd.shortstator.pipeline.
    analyze_gaps`) and live (:class:`~maglev_spd.live.pipeline.LiveProcessor`) both tag
    their points' events here, so the two tables agree column for column.

    Examples
    --------
    >>> ev = {"t": np.array([1.0, 2.0]), "joint": np.array([0, 1]),
    ...       "map_joint": np.array([7, 8])}
    >>> out = tag_point_events(ev, 3, uses_map=True)
    >>> out["point"].tolist(), out["joint"].tolist()
    ([3, 3], [7, 8])
    """
    out = dict(events)
    if uses_map:
        out["joint"] = out["map_joint"]
    out["point"] = np.full(len(out["t"]), point, dtype=np.int64)
    return out


def merge_train_events(
    parts: Sequence[Mapping[str, np.ndarray]],
    check: TrainConsistencyCheck | None,
    uses_map: bool,
    keys: Sequence[str] | None = None,
) -> dict[str, np.ndarray]:
    """Merge the points' tagged events into one table sorted by crossing time ``t``.

    Parameters
    ----------
    parts
        Each point's events (:func:`tag_point_events`), all with the same columns.
    check
        The train-level check to fold in (:func:`check_train_consistency`), or ``None``
        for none (paper B's baseline chain); it keeps its state from call to call.
    uses_map
        Whether the joints are named by a joint map (an inconsistent event's id is then
        withheld).
    keys
        Columns to keep (default: those of the first part).

    Returns
    -------
    dict
        The merged columns, stably sorted by ``t``; empty arrays when ``parts`` is empty
        and ``keys`` are given.

    Examples
    --------
    >>> a = {"t": np.array([2.0]), "point": np.array([1]), "status": np.array(["ok"])}
    >>> b = {"t": np.array([1.0]), "point": np.array([2]), "status": np.array(["ok"])}
    >>> merge_train_events([a, b], None, uses_map=False)["point"].tolist()
    [2, 1]
    """
    if not parts:
        return {k: np.zeros(0) for k in keys or ()}
    cols = list(keys) if keys is not None else list(parts[0])
    merged = {k: np.concatenate([np.asarray(e[k]) for e in parts]) for k in cols}
    if check is not None:
        merged = check_train_consistency(check, merged, uses_map=uses_map)
    order = np.argsort(merged["t"], kind="stable")
    return {k: v[order] for k, v in merged.items()}
