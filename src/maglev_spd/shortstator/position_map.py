"""Positioning that survives missed and spurious joints: panel snapping with multi-panel
intervals, and matching to the line's joint map (beyond paper B §1.2.3–1.2.4).

Both stages have the interface of :class:`~maglev_spd.shortstator.position.PanelPositioner`:
inputs ``t`` [s] and ``speed_mps`` [m/s] of one point's joint events, outputs ``position_m``
(train reference) [m] and ``map_joint``. Both dead-reckon between joints with the
trapezoidal ``ΔD = ½(V_{k−1} + V_k)·Δt`` (signed, so reverse travel is integrated
backwards) from an *anchor*, the last joint they trust, and never move the anchor on a
joint they cannot explain:

* :class:`SnapPositioner` (no map): the distance since the anchor is snapped to the nearest
  sum of one to ``max_panels`` standard panel lengths when within ``snap_tol_m`` (a missed
  joint = two panels, recognised instead of snapped to one); a joint far from every such
  sum is spurious: it gets the dead-reckoned position and the anchor stays. An interval
  longer than every sum re-anchors at the dead-reckoned position (a non-standard panel).
* :class:`MapMatcher` (joint map of this rail side): the dead-reckoned position is matched
  to the nearest map joint within a gate ``gate_m + gate_fraction·|ΔD|``; outside it the
  event is spurious (``map_joint = −1``, dead-reckoned position). A missed joint needs
  nothing: the next joint is found by its position. When the start is unknown
  (``initial_position_m=None``), or after ``relock_after`` consecutive unmatched events,
  the matcher *acquires*: it keeps the dead-reckoned odometer reading of the last
  ``buffer_events`` events and tries every alignment of one of them with one map joint,
  scoring the events that land within the gate of a map joint (robust to spurious and
  missed joints); it locks once the best alignment beats the runner-up by ``lock_margin``
  events. Until locked, events have ``position_m = NaN``.

Examples
--------
>>> import numpy as np
>>> snap = SnapPositioner(panel_lengths_m=(12.0, 6.0), initial_position_m=0.0)
>>> # joints at 12, 24, (36 missed), 48, and a spurious one at 52.5
>>> snap.process(np.array([1.2, 2.4, 4.8, 5.25, 6.0]), np.full(5, 10.0))["position_m"].tolist()
[12.0, 24.0, 48.0, 52.5, 60.0]
>>> jm = tuple(float(x) for x in np.cumsum([12, 12, 9, 12, 6, 12, 12, 9, 6, 12, 12, 12]))
>>> mm = MapMatcher(joint_positions_m=jm, initial_position_m=None)
>>> t = np.array(jm) / 10.0
>>> out = mm.process(t, np.full(len(t), 10.0))
>>> out["map_joint"].tolist()[-4:], out["position_m"].tolist()[-1]
([8, 9, 10, 11], 126.0)
"""

from __future__ import annotations

import itertools

import numpy as np

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["MapMatcher", "SnapPositioner"]

# st: 0 t_last, 1 v_last (NaN: none), 2 anchor D (probe-1 position), 3 distance since anchor,
#     4 odometer, 5 locked, 6 consecutive unmatched, 7 last map joint (index into the map),
#     8 direction at it, 9 events seen, 10 alignment offset (map − odometer),
#     11, 12 least and most distance since the anchor (acceleration bounds),
#     13, 14 time and speed of the event before the last, 15 stop-aware distance since anchor,
#     16 1 when a stop was assumed since the anchor
_NST = 17


#: A speed that changed faster than this since the last event is implausible [m/s²] ...
_MAX_ACCEL_MPS2 = 2.5
#: ... beyond this margin [m/s] (measurement noise, the first events)
_SPEED_MARGIN_MPS = 1.0
#: A stop between two joints is possible only below this speed at the last joint [m/s]
#: (sqrt(2 · 2.5 m/s² · 24 m), braking to standstill within two 12 m panels)
_STOP_FROM_MPS = 11.0


def _integrate(
    st: np.ndarray, t: float, v: float, first: bool, t0: float, v0: float | None
) -> tuple[float, float]:
    """Trapezoidal distance since the last event (signed); returns (distance, the event's
    speed if usable else NaN).

    A speed that is not physically reachable from the last one (a passage garbled by a
    rail feature next to a joint can give any number) is replaced by the last speed.
    """
    if (
        np.isfinite(v)
        and np.isfinite(st[1])
        and not first
        and abs(v - st[1]) > _MAX_ACCEL_MPS2 * (t - st[0]) + _SPEED_MARGIN_MPS
    ):
        v = np.nan
    vk = v if np.isfinite(v) else st[1]
    if not np.isfinite(vk):
        vk = 0.0
    if first:
        vp = vk if v0 is None else v0
        return 0.5 * (vp + vk) * (t - t0), v
    vp = st[1] if np.isfinite(st[1]) else vk
    return 0.5 * (vp + vk) * (t - st[0]), v


def _bounds(v1: float, v2: float, dt: float, a_max: float) -> tuple[float, float]:
    """Least and most distance [m] (signed by travel) from speed ``v1`` to ``v2`` in ``dt``
    with ``|acceleration| ≤ a_max``: through the lowest (possibly a stop) or the highest
    speed reachable in between. A long interval at low speed (a stop between two joints)
    makes the trapezoid meaningless; these bounds stay true."""
    if not (np.isfinite(v1) and np.isfinite(v2)) or dt <= 0:
        return 0.0, 0.0
    if v1 * v2 < 0:  # reversed in between: anything from one extreme to the other
        r = max(abs(v1), abs(v2)) * dt
        return -r, r
    sgn = 1.0 if v1 + v2 >= 0 else -1.0
    u1, u2 = abs(v1), abs(v2)
    up = 0.5 * (u1 + u2 + a_max * dt)
    hi = (2 * up * up - u1 * u1 - u2 * u2) / (2 * a_max)
    uv = 0.5 * (u1 + u2 - a_max * dt)
    lo = (
        (u1 * u1 + u2 * u2 - 2 * uv * uv) / (2 * a_max)
        if uv >= 0
        else (u1 * u1 + u2 * u2) / (2 * a_max)
    )
    return (sgn * lo, sgn * hi) if sgn > 0 else (sgn * hi, sgn * lo)


class _DeadReckoner(Stage):
    """Shared constructor and integration of the two positioning stages."""

    latency_samples = 0

    def __init__(
        self,
        panel_lengths_m: tuple[float, ...] = (12.0, 9.0, 6.0),
        offset_m: float = 0.0,
        initial_position_m: float | None = 0.0,
        t0_s: float = 0.0,
        initial_speed_mps: float | None = None,
        joint_positions_m: tuple[float, ...] | None = None,
        joint_ids: tuple[int, ...] | None = None,
    ) -> None:
        lengths = np.asarray(panel_lengths_m, dtype=np.float64)
        if lengths.ndim != 1 or len(lengths) == 0 or np.any(lengths <= 0):
            raise InputError(f"panel_lengths_m={panel_lengths_m!r} must be positive lengths [m]")
        self.panel_lengths_m = tuple(float(x) for x in lengths)
        self.offset_m = offset_m
        self.initial_position_m = initial_position_m
        self.t0_s = t0_s
        self.initial_speed_mps = initial_speed_mps
        self.joint_positions_m = (
            None if joint_positions_m is None else tuple(float(x) for x in joint_positions_m)
        )
        self.joint_ids = None if joint_ids is None else tuple(int(i) for i in joint_ids)
        super().__init__()

    def _reset(self) -> None:
        st = np.zeros(_NST)
        st[0] = self.t0_s
        st[1] = np.nan
        x0 = np.nan if self.initial_position_m is None else self.initial_position_m
        st[2] = x0 - self.offset_m
        st[7] = -1
        st[13] = np.nan
        st[14] = np.nan
        self._state = {"st": st}

    def _check(self, t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        if t.shape != v.shape:
            raise InputError(f"t and speed_mps differ in shape: {t.shape} vs {v.shape}")
        return t, v


class SnapPositioner(_DeadReckoner):
    """Paper B's panel snapping, aware of missed (multi-panel) and spurious joints.

    Parameters
    ----------
    panel_lengths_m, offset_m, initial_position_m, t0_s, initial_speed_mps
        As for :class:`~maglev_spd.shortstator.position.PanelPositioner`.
    joint_positions_m, joint_ids
        Ignored (interface compatibility; use :class:`MapMatcher` with a map).
    max_panels
        Largest number of panels one interval may span (``2``: one missed joint in a row).
    snap_tol_m
        Largest distance [m] between the integrated interval and a panel sum that is snapped.

    Examples
    --------
    >>> SnapPositioner(panel_lengths_m=(12.0, 9.0)).candidates_m.tolist()
    [9.0, 12.0, 18.0, 21.0, 24.0]
    """

    def __init__(
        self,
        panel_lengths_m: tuple[float, ...] = (12.0, 9.0, 6.0),
        offset_m: float = 0.0,
        initial_position_m: float | None = 0.0,
        t0_s: float = 0.0,
        initial_speed_mps: float | None = None,
        joint_positions_m: tuple[float, ...] | None = None,
        joint_ids: tuple[int, ...] | None = None,
        max_panels: int = 2,
        snap_tol_m: float = 0.6,
    ) -> None:
        if initial_position_m is None:
            raise InputError(
                "SnapPositioner needs initial_position_m (without a joint map "
                "the start cannot be found)"
            )
        if max_panels < 1:
            raise InputError(f"{max_panels=} must be >= 1")
        self.max_panels = max_panels
        self.snap_tol_m = snap_tol_m
        super().__init__(
            panel_lengths_m,
            offset_m,
            initial_position_m,
            t0_s,
            initial_speed_mps,
            joint_positions_m,
            joint_ids,
        )
        sums = {
            round(sum(c), 9)
            for n in range(1, max_panels + 1)
            for c in itertools.combinations_with_replacement(self.panel_lengths_m, n)
        }
        self.candidates_m = np.array(sorted(sums))
        self.candidates_m.setflags(write=False)

    def process(self, t: np.ndarray, speed_mps: np.ndarray) -> Outputs:  # type: ignore[override]
        """Position at each joint event."""
        t, v = self._check(t, speed_mps)
        st = self._state["st"]
        pos = np.empty(len(t))
        cand = self.candidates_m
        for k in range(len(t)):
            first = st[9] == 0
            d, vk = _integrate(st, t[k], v[k], first, self.t0_s, self.initial_speed_mps)
            st[3] += d
            if first:
                # the first joint is not a whole panel from the start: integrated, anchored
                st[2] += st[3]
                st[3] = 0.0
                d_out = st[2]
            else:
                i = int(np.argmin(np.abs(abs(st[3]) - cand)))
                if abs(abs(st[3]) - cand[i]) <= self.snap_tol_m:
                    st[2] += float(np.sign(st[3])) * cand[i]
                    st[3] = 0.0
                    d_out = st[2]
                elif abs(st[3]) > cand[-1] + self.snap_tol_m:
                    # longer than any panel sum: a non-standard panel; trust the integral
                    st[2] += st[3]
                    st[3] = 0.0
                    d_out = st[2]
                else:
                    d_out = st[2] + st[3]  # spurious joint: dead-reckoned, anchor kept
            st[0] = t[k]
            if np.isfinite(vk):
                st[1] = vk
            st[9] += 1
            pos[k] = d_out + self.offset_m
        return {"position_m": pos, "map_joint": np.full(len(t), -1, dtype=np.int64)}


class MapMatcher(_DeadReckoner):
    """Associate every joint event with its joint on the line's map; find an unknown start.

    Parameters
    ----------
    panel_lengths_m, offset_m, t0_s, initial_speed_mps
        As for :class:`~maglev_spd.shortstator.position.PanelPositioner`.
    initial_position_m
        Train reference position at ``t0_s`` [m]; ``None`` = unknown (acquire from the
        sequence of inter-joint distances).
    joint_positions_m, joint_ids
        This rail side's joint map (required): positions [m], strictly increasing, and ids.
    gate_m, gate_fraction
        An event matches a map joint within ``gate_m + gate_fraction·|distance since the
        last matched joint|`` [m], at most 0.4 × the smallest map interval.
    relock_after
        Consecutive unmatched events after which the matcher re-acquires [-].
    buffer_events, min_events, lock_margin
        Events kept for acquisition; fewest events to lock on; how many more events the
        best alignment must explain than the runner-up [-].

    Examples
    --------
    >>> m = MapMatcher(joint_positions_m=(12.0, 24.0, 33.0), initial_position_m=0.0)
    >>> m.process(np.array([1.2, 2.4, 3.3]), np.full(3, 10.0))["map_joint"].tolist()
    [0, 1, 2]
    """

    def __init__(
        self,
        panel_lengths_m: tuple[float, ...] = (12.0, 9.0, 6.0),
        offset_m: float = 0.0,
        initial_position_m: float | None = 0.0,
        t0_s: float = 0.0,
        initial_speed_mps: float | None = None,
        joint_positions_m: tuple[float, ...] | None = None,
        joint_ids: tuple[int, ...] | None = None,
        gate_m: float = 0.3,
        gate_fraction: float = 0.03,
        relock_after: int = 4,
        buffer_events: int = 48,
        min_events: int = 8,
        lock_margin: int = 3,
    ) -> None:
        if joint_positions_m is None or len(joint_positions_m) < 2:
            raise InputError("MapMatcher needs the joint map of the rail side (>= 2 joints)")
        jp = np.asarray(joint_positions_m, dtype=np.float64)
        if np.any(np.diff(jp) <= 0):
            raise InputError("joint_positions_m must be strictly increasing [m]")
        ids = np.asarray(joint_ids if joint_ids is not None else range(len(jp)), dtype=np.int64)
        if len(ids) != len(jp):
            raise InputError("joint_ids and joint_positions_m differ in length")
        self.gate_m = gate_m
        self.gate_fraction = gate_fraction
        self.relock_after = relock_after
        self.buffer_events = buffer_events
        self.min_events = min_events
        self.lock_margin = lock_margin
        self._jp = jp
        self._ids = ids
        self._gate_max = 0.4 * float(np.min(np.diff(jp)))
        self._jp.setflags(write=False)
        self._ids.setflags(write=False)
        super().__init__(
            panel_lengths_m,
            offset_m,
            initial_position_m,
            t0_s,
            initial_speed_mps,
            joint_positions_m,
            joint_ids,
        )

    def _reset(self) -> None:
        super()._reset()
        self._state["st"][5] = 0.0 if self.initial_position_m is None else 1.0
        self._state["buf"] = np.full(self.buffer_events, np.nan)  # odometer at events
        self._state["n_buf"] = np.zeros(1, dtype=np.int64)

    def _nearest(self, x: float) -> int:
        i = int(np.searchsorted(self._jp, x))
        if i <= 0:
            return 0
        if i >= len(self._jp):
            return len(self._jp) - 1
        return i if self._jp[i] - x < x - self._jp[i - 1] else i - 1

    def _acquire(self) -> float | None:
        """Alignment offset (map position − odometer) explaining most buffered events."""
        buf = self._state["buf"]
        n = int(min(self._state["n_buf"][0], self.buffer_events))
        if n < self.min_events:
            return None
        odo = buf[:n]
        # every alignment of one buffered event with one map joint
        offsets = (self._jp[None, :] - odo[:, None]).ravel()
        offsets = np.unique(np.round(offsets, 2))
        pred = offsets[:, None] + odo[None, :]
        idx = np.clip(np.searchsorted(self._jp, pred), 1, len(self._jp) - 1)
        dist = np.minimum(np.abs(pred - self._jp[idx - 1]), np.abs(self._jp[idx] - pred))
        span = np.abs(odo - odo[-1])
        gate = np.minimum(self.gate_m + self.gate_fraction * span, self._gate_max)
        score = (dist <= gate[None, :]).sum(axis=1)
        best = int(np.argmax(score))
        # the runner-up must be a different alignment (not the same one shifted within gate)
        other = np.abs(offsets - offsets[best]) > self._gate_max
        second = int(score[other].max()) if other.any() else 0
        if score[best] >= self.min_events - 1 and score[best] - second >= self.lock_margin:
            # refine: mean residual of the explained events
            p = offsets[best] + odo
            k = np.array([self._nearest(x) for x in p])
            ok = np.abs(self._jp[k] - p) <= gate
            return float(offsets[best] + np.mean(self._jp[k][ok] - p[ok]))
        return None

    def process(self, t: np.ndarray, speed_mps: np.ndarray) -> Outputs:  # type: ignore[override]
        """Position and map joint at each joint event."""
        t, v = self._check(t, speed_mps)
        st = self._state["st"]
        buf = self._state["buf"]
        pos = np.full(len(t), np.nan)
        mj = np.full(len(t), -1, dtype=np.int64)
        for k in range(len(t)):
            first = st[9] == 0
            vprev = st[1]
            tprev = self.t0_s if first else st[0]
            d, vk = _integrate(st, t[k], v[k], first, self.t0_s, self.initial_speed_mps)
            st[3] += d
            st[4] += d
            v2 = vk if np.isfinite(vk) else vprev
            v1 = vprev if np.isfinite(vprev) else v2
            if first and self.initial_speed_mps is not None:
                v1 = self.initial_speed_mps
            lo, hi = _bounds(v1, v2, t[k] - tprev, _MAX_ACCEL_MPS2)
            if lo == hi == 0.0:
                lo = hi = d
            st[11] += min(lo, d)
            st[12] += max(hi, d)
            # a stop between two joints: the speed was falling at the last event and the
            # interval is longer than braking to standstill at that rate takes; then the
            # trapezoid is meaningless and the distance is braking + starting (same rate)
            # (only from below the speed that can stop within two panels at a_max, with the
            # rate taken over at least 0.1 s: a garbled passage gives events a few µs apart)
            d_stop = d
            if (
                not first
                and np.isfinite(st[14])
                and np.isfinite(vprev)
                and np.isfinite(v2)
                and tprev - st[13] >= 0.1
                and abs(vprev) < _STOP_FROM_MPS
            ):
                a1 = (vprev - st[14]) / (tprev - st[13])
                if (
                    a1 * vprev < 0
                    and abs(a1) > 0.2
                    and abs(vprev / a1) < t[k] - tprev
                    and vprev * v2 >= 0
                ):
                    d_stop = float(np.sign(vprev + v2)) * (vprev * vprev + v2 * v2) / (2 * abs(a1))
                    st[16] = 1.0
            st[15] += d_stop
            if t[k] - tprev >= 0.05:
                st[13] = tprev
                st[14] = vprev
            vdir = vk if np.isfinite(vk) else st[1]
            nb = int(self._state["n_buf"][0])
            if nb >= self.buffer_events:
                buf[:-1] = buf[1:]
                buf[-1] = st[4]
            else:
                buf[nb] = st[4]
            self._state["n_buf"][0] = nb + 1
            direction = 1.0 if vdir > 0 else -1.0 if vdir < 0 else st[8]
            if st[5] == 0.0:
                off = self._acquire()
                if off is not None:
                    st[5] = 1.0
                    st[2] = off + st[4] - st[3]  # anchor such that anchor + since = off + odo
                    st[7] = -1
            if st[5] == 1.0:
                pred = st[2] + st[3]
                gate = min(self.gate_m + self.gate_fraction * abs(st[3]), self._gate_max)
                if st[16] == 1.0:
                    pred = st[2] + st[15]
                    gate = self._gate_max
                # candidates: map joints the train can have reached (acceleration bounds),
                # the one nearest the dead-reckoned position
                lo_x, hi_x = st[2] + st[11] - gate, st[2] + st[12] + gate
                a_i = int(np.searchsorted(self._jp, min(lo_x, pred - gate)))
                b_i = int(np.searchsorted(self._jp, max(hi_x, pred + gate), side="right"))
                i = self._nearest(pred)
                ok = abs(self._jp[i] - pred) <= gate
                if not ok and b_i > a_i:
                    cand = np.arange(a_i, b_i)
                    cand = cand[~((cand == st[7]) & (direction == st[8]))]
                    if len(cand) == 1:  # unambiguous within the bounds
                        i = int(cand[0])
                        ok = True
                same = i == st[7] and direction == st[8]
                if ok and not same:
                    st[2] = self._jp[i]
                    st[3] = 0.0
                    st[11] = 0.0
                    st[12] = 0.0
                    st[15] = 0.0
                    st[16] = 0.0
                    st[6] = 0.0
                    st[7] = i
                    st[8] = direction
                    mj[k] = self._ids[i]
                    pos[k] = self._jp[i] + self.offset_m
                else:
                    st[6] += 1.0
                    pos[k] = pred + self.offset_m
                    if st[6] >= self.relock_after:
                        # lost: re-acquire from the events since (odometer continuous)
                        st[5] = 0.0
                        keep = int(min(self.relock_after, self.buffer_events))
                        nb = int(min(self._state["n_buf"][0], self.buffer_events))
                        buf[:keep] = buf[nb - keep : nb].copy()
                        buf[keep:] = np.nan
                        self._state["n_buf"][0] = keep
            st[0] = t[k]
            if np.isfinite(vk):
                st[1] = vk
            st[9] += 1
        return {"position_m": pos, "map_joint": mj}
