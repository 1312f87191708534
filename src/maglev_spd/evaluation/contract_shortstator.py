"""Score short-stator joint events and fused tracks from the contract's truth alone.

The contract's truth (design.md §2) is ``truth_position_m`` (the train reference) and
``truth_speed_mps`` per sample, and, where the line is surveyed, a joint map (``joint``,
``position_m``, ``side``; ``width_mm`` and ``step_mm`` when measured). A recording from a
sensor model other than ours carries nothing more: no per-probe truth of its bumps. From
these alone:

- speed error of each event: ``speed_mps`` against ``truth_speed_mps`` interpolated at the
  event time ``t``, by band of the true speed;
- position error: ``position_m`` against ``truth_position_m`` at ``t``, over every event
  and over the events whose ``status`` carries no positioner's caveat
  (:func:`~maglev_spd.shortstator.status.position_flagged`), and the *silent position
  errors*: unflagged events more than ``silent_position_m`` off;
- with a joint map: the joints each point truly crossed (where its probe 1, at
  ``truth_position_m − offset_m``, and its last probe both passed a joint of its side),
  joint recall and precision (an event is matched to the joint of its side nearest to
  probe 1's true place at ``t``, within ``match_tol_m``), and *wrong names*: events whose
  ``joint`` (the map's id) is not the joint they were matched to;
- false faults, given which probes are truly faulty and since when (``truth_faults``,
  from the recording's description, not from its columns): a *healthy* probe named in an
  event's ``status`` (``probe 2 inconsistent``, ``logical probes 1, 2 faulty``) is one false
  fault mark; their rate is per healthy probe-crossing (events × truly healthy probes). A
  ``fault`` event (no speed) while two or more probes are truly healthy is a false alarm.

Examples
--------
>>> import numpy as np
>>> from maglev_spd.config import VehicleConfig
>>> t = np.linspace(0.0, 10.0, 1001)
>>> cols = {"t": t, "truth_position_m": 10.0 * t, "truth_speed_mps": np.full(1001, 10.0)}
>>> ev = {"t": np.array([1.0, 2.0]), "point": np.array([1, 1]),
...       "speed_mps": np.array([10.1, 9.9]), "position_m": np.array([10.0, 20.5]),
...       "status": np.array(["ok", "degraded: probe 2 inconsistent; probes 1-3-4"]),
...       "direction": np.array([1, 1])}
>>> m = evaluate_joint_events_contract(ev, cols, VehicleConfig())
>>> round(m["speed_err_kmh"]["all"]["p99"], 3), m["false_fault_marks"], m["healthy_crossings"]
(0.36, 1, 8)
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from maglev_spd.config import VehicleConfig
from maglev_spd.evaluation.shortstator import expected_joints, match_events
from maglev_spd.shortstator.status import position_flagged

__all__ = [
    "SPEED_BANDS_KMH",
    "evaluate_joint_events_contract",
    "evaluate_track_contract",
    "named_probes",
]

#: Bands of the true speed the speed error is reported by [km/h] (lower bound inclusive).
SPEED_BANDS_KMH: tuple[tuple[float, float], ...] = ((0, 20), (20, 40), (40, 60), (60, 100))

_PHYSICAL = re.compile(
    r"probe (\d+) (?:dead|stuck|noisy|drifting|dropouts|no crossing|inconsistent|"
    r"marked faulty|bump too long)"
)
_LOGICAL = re.compile(r"logical probes ([\d, ]+) faulty")


def named_probes(status: str, direction: int, n_probes: int) -> set[int]:
    """The physical probes (1-based) an event's ``status`` names as faulty or inconsistent.

    ``logical probes …`` (paper B's rule, in the direction of travel) are turned into
    physical ones with ``direction`` (−1: logical ``k`` is physical ``P + 1 − k``).

    Examples
    --------
    >>> sorted(named_probes("fault: logical probes 1, 2 faulty; speed stopped", -1, 4))
    [3, 4]
    >>> sorted(named_probes("degraded: probe 2 noisy; probe 4 no crossing; probes 1-3", 1, 4))
    [2, 4]
    """
    out = {int(m) for m in _PHYSICAL.findall(status)}
    for group in _LOGICAL.findall(status):
        for k in (int(s) for s in group.replace(" ", "").split(",") if s):
            out.add(n_probes + 1 - k if direction < 0 else k)
    return out


def _stats(err: np.ndarray) -> dict[str, float]:
    e = np.abs(err[np.isfinite(err)])
    if len(e) == 0:
        nan = float("nan")
        return {"p50": nan, "p99": nan, "max": nan, "n": 0}
    return {
        "p50": float(np.median(e)),
        "p99": float(np.percentile(e, 99)),
        "max": float(e.max()),
        "n": len(e),
    }


def evaluate_joint_events_contract(
    events: Mapping[str, np.ndarray],
    columns: Mapping[str, np.ndarray],
    vehicle: VehicleConfig,
    joint_map: Mapping[str, np.ndarray] | None = None,
    truth_faults: Sequence[tuple[int, int, float]] = (),
    points: Sequence[int] | None = None,
    match_tol_m: float = 0.5,
    speed_bands_kmh: Sequence[tuple[float, float]] = SPEED_BANDS_KMH,
    silent_position_m: float = 0.5,
) -> dict[str, Any]:
    """Metrics of joint events from the contract's truth columns (module docstring).

    Parameters
    ----------
    events
        Joint events (``t`` [s], ``point``, ``speed_mps``, ``position_m`` [m], ``status``;
        ``joint`` and ``direction`` when present).
    columns
        The recording's ``t`` [s], ``truth_position_m`` [m] and ``truth_speed_mps`` [m/s].
    vehicle
        The points' offsets and sides, the probe offsets.
    joint_map
        The line's joints (``joint``, ``position_m`` [m], ``side`` 0 left / 1 right), when
        surveyed; without it recall, precision and wrong names are NaN.
    truth_faults
        ``(point, probe, onset_s)``: that probe is faulty from ``onset_s`` [s] after the
        first sample on; every other probe is healthy.
    points
        Points recorded (default: those with events).
    match_tol_m
        Largest distance of an event's probe 1 from its matched joint [m].
    speed_bands_kmh
        Bands of ``|truth speed|`` for the speed error [km/h].
    silent_position_m
        An event without a positioner's caveat this far off [m] is a silent position error
        (the joint-matching tolerance: farther, it is another place than its joint).

    Returns
    -------
    dict
        ``events``; ``speed_err_kmh`` (``all`` and one entry per band ``"lo-hi"``, each
        ``p50``, ``p99``, ``max`` [km/h], ``n``); ``position_err_m`` (``p50``, ``p99``,
        ``max`` [m], ``n``), the same over unflagged events (``position_err_unflagged_m``)
        and ``silent_position_errors``; ``expected_joints``, ``recall``, ``precision``,
        ``wrong_names``; ``false_fault_marks``, ``healthy_crossings``,
        ``false_fault_rate`` (marks per healthy probe-crossing), ``false_alarms`` (fault
        events while ≥ 2 probes are healthy), ``false_fault_events`` (events with a false
        mark or a false alarm) and ``false_fault_event_rate``.
    """
    t = np.asarray(columns["t"], dtype=np.float64)
    xt = np.asarray(columns["truth_position_m"], dtype=np.float64)
    vt = np.asarray(columns["truth_speed_mps"], dtype=np.float64)
    et = np.asarray(events["t"], dtype=np.float64)
    n = len(et)
    point = np.asarray(events["point"], dtype=np.int64)
    if points is None:
        points = sorted({int(p) for p in point})
    ok_t = np.isfinite(et)
    tv = np.full(n, np.nan)
    tx = np.full(n, np.nan)
    tv[ok_t] = np.interp(et[ok_t], t, vt)
    tx[ok_t] = np.interp(et[ok_t], t, xt)
    speed = np.asarray(events["speed_mps"], dtype=np.float64)
    err_kmh = (speed - tv) * 3.6
    true_kmh = np.abs(tv) * 3.6
    speed_err: dict[str, dict[str, float]] = {"all": _stats(err_kmh)}
    for lo, hi in speed_bands_kmh:
        sel = (true_kmh >= lo) & (true_kmh < hi)
        speed_err[f"{lo:g}-{hi:g}"] = _stats(err_kmh[sel])
    pos_err = np.asarray(events["position_m"], dtype=np.float64) - tx
    pos_flag = position_flagged(np.asarray(events["status"]).astype(str))

    # joints against the map
    recall = precision = float("nan")
    n_expected = 0
    wrong = 0
    if joint_map is not None:
        m = match_events(
            {"t": np.where(ok_t, et, np.nan), "point": point}, columns, joint_map, vehicle,
            match_tol_m,
        )  # fmt: skip
        exp = expected_joints(columns, joint_map, vehicle, list(points))
        n_expected = len(exp)
        pairs = {(int(p), int(j)) for p, j in zip(point, m["joint_true"], strict=True) if j >= 0}
        recall = len(exp & pairs) / len(exp) if exp else float("nan")
        precision = len(pairs & exp) / n if n else float("nan")
        if "joint" in events:
            named = np.asarray(events["joint"], dtype=np.int64)
            wrong = int(np.sum((named >= 0) & (named != m["joint_true"])))

    # false faults
    n_probes = len(vehicle.gap_sensor.probe_offsets_mm)
    status = np.asarray(events["status"]).astype(str)
    direction = np.asarray(events.get("direction", np.ones(n)), dtype=np.int64)
    t_rel = et - t[0]
    marks = 0
    healthy_total = 0
    alarms = 0
    bad_events = 0
    for i in range(n):
        faulty = {pr for pt, pr, onset in truth_faults if pt == point[i] and t_rel[i] >= onset}
        healthy = set(range(1, n_probes + 1)) - faulty
        false_named = named_probes(status[i], int(direction[i]), n_probes) & healthy
        marks += len(false_named)
        healthy_total += len(healthy)
        alarm = status[i].startswith("fault") and len(healthy) >= 2
        alarms += alarm
        bad_events += bool(false_named) or alarm
    return {
        "events": n,
        "speed_err_kmh": speed_err,
        "position_err_m": _stats(pos_err),
        "position_err_unflagged_m": _stats(pos_err[~pos_flag]),
        "silent_position_errors": int(np.sum(~pos_flag & (np.abs(pos_err) > silent_position_m))),
        "expected_joints": n_expected,
        "recall": recall,
        "precision": precision,
        "wrong_names": wrong,
        "false_fault_marks": marks,
        "healthy_crossings": healthy_total,
        "false_fault_rate": marks / healthy_total if healthy_total else float("nan"),
        "false_alarms": alarms,
        "false_fault_events": bad_events,
        "false_fault_event_rate": bad_events / n if n else float("nan"),
    }


def evaluate_track_contract(
    track: Mapping[str, np.ndarray], columns: Mapping[str, np.ndarray]
) -> dict[str, Any]:
    """Errors of a fused track (``t``, ``position_m``, ``speed_mps``) against the truth
    interpolated at its times, over the rows with a position inside the recording.

    Returns ``position_err_m`` and ``speed_err_kmh`` (``p50``, ``p99``, ``max``, ``n``).

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0.0, 1.0, 11)
    >>> cols = {"t": t, "truth_position_m": t, "truth_speed_mps": np.ones(11)}
    >>> tr = {"t": t, "position_m": t + 0.01, "speed_mps": np.ones(11)}
    >>> round(evaluate_track_contract(tr, cols)["position_err_m"]["p99"], 6)
    0.01
    """
    t = np.asarray(columns["t"], dtype=np.float64)
    tt = np.asarray(track["t"], dtype=np.float64)
    inside = (tt >= t[0]) & (tt <= t[-1])
    pos = np.asarray(track["position_m"], dtype=np.float64)[inside]
    spd = np.asarray(track["speed_mps"], dtype=np.float64)[inside]
    tt = tt[inside]
    xt = np.interp(tt, t, np.asarray(columns["truth_position_m"], dtype=np.float64))
    vt = np.interp(tt, t, np.asarray(columns["truth_speed_mps"], dtype=np.float64))
    return {"position_err_m": _stats(pos - xt), "speed_err_kmh": _stats((spd - vt) * 3.6)}
