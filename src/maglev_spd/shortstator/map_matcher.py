"""Matching of joint events to the line's joint map, with acquisition of an unknown start,
slip healing and withheld ids for ambiguous associations: :class:`MapMatcher` (the overview of
both positioners is in :mod:`~maglev_spd.shortstator.position_map`).

Examples
--------
>>> import numpy as np
>>> jm = tuple(float(x) for x in np.cumsum([12, 12, 9, 12, 6, 12, 12, 9, 6, 12, 12, 12]))
>>> mm = MapMatcher(joint_positions_m=jm, initial_position_m=None)
>>> out = mm.process(np.array(jm) / 10.0, np.full(len(jm), 10.0))
>>> out["map_joint"].tolist()[-2:]
[10, 11]
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from maglev_spd.config import positioning_default
from maglev_spd.errors import InputError
from maglev_spd.shortstator.dead_reckoner import (
    DEAD_RECKONED_SD_M,
    DUPLICATE_M,
    SPURIOUS_PER_M,
    ST_ANCHOR,
    ST_DIP,
    ST_HI,
    ST_LAST_DIR,
    ST_LAST_J,
    ST_LO,
    ST_LOCKED,
    ST_NREL,
    ST_ODO,
    ST_RELIABLE,
    ST_SHI,
    ST_SINCE,
    ST_SLO,
    ST_T,
    ST_UNMATCHED,
    ST_V,
    ST_VAR,
    DeadReckoner,
)
from maglev_spd.shortstator.position_intervals import SERVICE_ACCEL_MPS2

__all__ = ["MapMatcher"]

# amb (map): an open ambiguity
_AMB_ON, _AMB_LO, _AMB_HI, _AMB_N, _AMB_T = 0, 1, 2, 3, 4
_AMB_SP = 5  # σ [m] of the last event's match when a rail feature explained it as well; 0: no
_NAMB = 6


class MapMatcher(DeadReckoner):
    """Associate every joint event with its joint on the line's map; find an unknown start.

    The tunables are keys of ``[positioning]`` and ``spurious_per_m`` comes from the line,
    as for :class:`SnapPositioner`.

    Parameters
    ----------
    panel_lengths_m, offset_m, t0_s, initial_speed_mps
        As for :class:`~maglev_spd.shortstator.position.PanelPositioner`.
    initial_position_m
        Train reference position at ``t0_s`` [m]; ``None`` = unknown (acquire from the
        sequence of inter-joint distances).
    joint_positions_m, joint_ids
        This rail side's joint map (required): positions [m], strictly increasing, and ids.
    accel_nominal_mps2, skip_penalty, slow_penalty
        As for :class:`SnapPositioner`.
    gate_m, gate_fraction
        Smallest gate: an event matches a map joint within ``gate_m + gate_fraction·|distance
        since the last matched joint|`` [m] (at most 0.4 × the smallest map interval), or
        within 3σ of that distance when larger.
    relock_after
        Consecutive unmatched events after which the matcher re-acquires [-].
    buffer_events, min_events, lock_margin
        Events kept for acquisition; fewest events to lock on; how many more events the
        best alignment must explain than the runner-up [-].
    slip_joints, slip_margin, slip_events
        Once locked, alignments up to ``slip_joints`` map joints either way are scored on
        the recent events (since the last stop or crawl the odometer cannot bridge, at
        least ``slip_events``); one explaining ``slip_margin`` events more than the current
        one replaces it [-].
    ambiguity_margin
        A map joint other than the best that the event may be and that scores within this
        of the best makes the association ambiguous: ids are withheld (``map_joint`` −1,
        ``position_status`` degraded) until the events tell [-]; so does a rail feature
        (``spurious_per_m``) scoring within it, for that event alone (``0``: nothing is
        ever flagged ambiguous, the decisions are those of the best score).
    spurious_per_m
        Density of rail features that look like joints [1/m] (2e-3: 2 % spurious
        detections on ~10 m panels): a match in a gate so wide, or a
        slow-down range so wide, that such a feature explains the event within
        ``ambiguity_margin`` is flagged. A line with more features needs it raised (the
        suite's ``missed-spurious`` condition has 4e-3 per side).
    resolve_margin
        An open ambiguity is resolved by the alignment (among the ambiguous ones) that
        explains this many events more than every other within ``slip_joints`` since it
        arose (one outside the range that explains as many keeps it open) [-].

    An event that matches nothing right after one that matched is read again with that
    one taken for a rail feature (module docstring; within ``ambiguity_margin`` of the
    first reading its id is withheld); ``relook_previous = False`` on an instance turns
    this off.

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
        accel_nominal_mps2: float = positioning_default("accel_nominal_mps2"),
        skip_penalty: float = positioning_default("skip_penalty"),
        slow_penalty: float = positioning_default("slow_penalty"),
        gate_m: float = positioning_default("gate_m"),
        gate_fraction: float = positioning_default("gate_fraction"),
        relock_after: int = positioning_default("relock_after"),
        buffer_events: int = positioning_default("buffer_events"),
        min_events: int = positioning_default("min_events"),
        lock_margin: int = positioning_default("lock_margin"),
        slip_joints: int = positioning_default("slip_joints"),
        slip_margin: int = positioning_default("slip_margin"),
        slip_events: int = positioning_default("slip_events"),
        ambiguity_margin: float = positioning_default("ambiguity_margin"),
        resolve_margin: int = positioning_default("resolve_margin"),
        spurious_per_m: float = SPURIOUS_PER_M,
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
        self.slip_joints = slip_joints
        self.slip_margin = slip_margin
        self.slip_events = slip_events
        if ambiguity_margin < 0:
            raise InputError(f"{ambiguity_margin=} must be >= 0")
        self.ambiguity_margin = ambiguity_margin
        self.resolve_margin = resolve_margin
        if not 0.0 <= spurious_per_m < 1.0:
            raise InputError(f"{spurious_per_m=} must lie in [0, 1) per metre")
        self.spurious_per_m = spurious_per_m
        self._jp = jp
        self._jp_list = jp.tolist()
        self._ids = ids
        self._gate_max = 0.4 * float(np.min(np.diff(jp)))
        self._jp.setflags(write=False)
        self._jp_pad = np.concatenate([[-np.inf], jp, [np.inf]])
        self._jp_pad.setflags(write=False)
        self._ids.setflags(write=False)
        super().__init__(
            panel_lengths_m,
            offset_m,
            initial_position_m,
            t0_s,
            initial_speed_mps,
            joint_positions_m,
            joint_ids,
            accel_nominal_mps2,
            skip_penalty,
            slow_penalty,
        )

    _revisable = ("st", "buf", "n_buf", "amb")

    def _close_call(self, anchor_first: float, anchor_now: float, mj: int) -> tuple[int, str]:
        """This event's joint id is withheld (the first reading named another)."""
        return -1, "; joint id withheld"

    def _reset(self) -> None:
        super()._reset()
        self._state["st"][ST_LOCKED] = 0.0 if self.initial_position_m is None else 1.0
        self._state["buf"] = np.full(self.buffer_events, np.nan)  # odometer at events
        self._state["n_buf"] = np.zeros(1, dtype=np.int64)
        # an open ambiguity: [1 while open, least and most alternative shift (map joints),
        # events since it arose, its time [s], σ of a match a rail feature may have made]
        self._state["amb"] = np.zeros(_NAMB)

    def _joint_id(self, st: np.ndarray) -> int:
        if self._state["amb"][_AMB_ON]:
            return -1  # withheld: another joint is as likely (position_status says)
        return int(self._ids[int(st[ST_LAST_J])]) if st[ST_LAST_J] >= 0 and st[ST_LOCKED] else -1

    def _duplicate_id(self, st: np.ndarray) -> int:
        """The anchor's id when the dead reckoning puts this second event surely within
        :data:`DUPLICATE_M` of the anchor (within 3σ, σ at least the gate floor's third);
        else withheld and flagged: a bump just beyond that is a rail feature next to the
        joint, and 0.5 m is also where an event stops counting as the
        joint's (:func:`~maglev_spd.evaluation.shortstator.match_events`)."""
        since = abs(float(st[ST_SINCE]))
        floor = min(self.gate_m + self.gate_fraction * since, self._gate_max)
        sd = max(math.sqrt(float(st[ST_VAR])), floor / 3)
        mj = self._joint_id(st)
        if since + 3 * sd <= DUPLICATE_M or mj < 0:
            return mj
        if self._may_have_reversed(st):
            # no speed, and not surely the anchor's passage again: "standing at the anchor"
            # is the dead reckoning's guess; the train may have come back over it and gone
            # on
            self._open_range(-1, 1, self._t_now)
            return -1
        self._event_flag = (
            f"degraded: a second event {since:.2f} m after joint {mj} (its passage again or "
            "a rail feature next to it); joint id withheld"
        )
        return -1

    def _may_have_reversed(self, st: np.ndarray) -> bool:
        """The event being decided has no speed and the train, as slow as it last was,
        may have stopped and come back since the last event (the ambiguity checks on)."""
        return (
            self._speed_missing
            and self.ambiguity_margin > 0
            and st[ST_LAST_J] >= 0
            and abs(st[ST_V]) <= SERVICE_ACCEL_MPS2 * (self._t_now - st[ST_T])
        )

    def _kept_over_revision(self) -> float:
        # the event's output said a rail feature may have made its match: the next event
        # is judged with that in mind even if the revision is surer
        return float(self._state["amb"][_AMB_SP])

    def _keep_over_revision(self, kept: float) -> None:
        amb = self._state["amb"]
        amb[_AMB_SP] = max(float(amb[_AMB_SP]), kept)

    def _status(self) -> str:
        amb = self._state["amb"]
        if self._event_flag and not amb[_AMB_ON]:
            return self._event_flag
        if not amb[_AMB_ON]:
            return "ok"
        lo, hi = int(amb[_AMB_LO]), int(amb[_AMB_HI])
        return (
            f"degraded: joint ambiguous since t={amb[_AMB_T]:.3f} s (map alignments "
            f"{lo:+d}..{hi:+d} joints fit as well); joint id withheld"
        )

    def _open_ambiguity(self, st: np.ndarray, j: int, t: float) -> None:
        """The event just matched to map joint ``j`` may as well be one of
        :attr:`_alternatives`: withhold ids until the events after it tell (:meth:`_resolve`)."""
        k = np.searchsorted(self._jp, self._alternatives - 1e-6)
        self._open_range(min(int(np.min(k)) - j, 0), max(int(np.max(k)) - j, 0), t)

    def _open_range(self, lo: int, hi: int, t: float) -> None:
        """Open (or widen) the ambiguity to the alignments ``lo .. hi`` map joints from the
        current one."""
        amb = self._state["amb"]
        if amb[_AMB_ON]:  # still open: the alignments of both
            lo, hi = min(lo, int(amb[_AMB_LO])), max(hi, int(amb[_AMB_HI]))
        amb[_AMB_ON] = 1.0
        amb[_AMB_LO] = max(lo, -self.slip_joints)
        amb[_AMB_HI] = min(hi, self.slip_joints)
        amb[_AMB_N] = 0.0
        amb[_AMB_T] = t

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

    def _check_alignment(self, st: np.ndarray) -> None:
        """Move the anchor by whole map intervals when that explains the recent events
        (since the last interval the odometer cannot be trusted over) clearly better: a slip
        (an unseen stop taken for a missed joint, or the reverse) heals as soon as the
        panel lengths tell."""
        n = int(min(st[ST_NREL], self._state["n_buf"][0], self.buffer_events))
        j0 = int(st[ST_LAST_J]) if st[ST_LAST_J] >= 0 else self._nearest(st[ST_ANCHOR])
        if n - int(self._alignments(st, j0, 0, 0, n)[2][0]) < self.slip_margin:
            return  # the current alignment explains too many for another to beat it
        ks, shifts, score = self._alignments(st, j0, -self.slip_joints, self.slip_joints, n)
        cur = int(score[ks == j0][0])
        best = int(np.argmax(score))
        if score[best] - cur >= self.slip_margin:
            st[ST_ANCHOR] += shifts[best]
            st[ST_LAST_J] = float(ks[best]) if st[ST_LAST_J] >= 0 else -1.0
            self._state["amb"][_AMB_ON] = 0.0  # the events told

    def _alignments(
        self, st: np.ndarray, j0: int, lo: int, hi: int, n: int
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Alignments moving the anchor from map joint ``j0`` to ``j0 + lo .. j0 + hi``: the
        joints, the shifts [m] and how many of the last ``n`` buffered events each puts
        within the gate of a map joint."""
        buf = self._state["buf"]
        nb = int(min(self._state["n_buf"][0], self.buffer_events))
        odo = buf[nb - n : nb]
        base = st[ST_ANCHOR] + st[ST_SINCE] - st[ST_ODO]  # map position = base + odometer
        ks = np.arange(max(j0 + lo, 0), min(j0 + hi + 1, len(self._jp)))
        shifts = self._jp[ks] - self._jp[j0]
        pred = base + shifts[:, None] + odo[None, :]
        # distance to the nearest map joint (the padded map has a joint either side of any)
        pad = self._jp_pad
        idx = pad.searchsorted(pred)
        dist = np.minimum(pred - pad[idx - 1], pad[idx] - pred)
        gate = np.minimum(self.gate_m + self.gate_fraction * np.abs(odo - odo[-1]), self._gate_max)
        return ks, shifts, (dist <= gate[None, :]).sum(axis=1)

    def _resolve(self, st: np.ndarray) -> None:
        """Close an open ambiguity once one of its alignments explains ``resolve_margin``
        events more (since it arose, on an odometer that can be trusted) than every other
        within ``slip_joints``: move there if it is not the current one."""
        amb = self._state["amb"]
        n = int(min(amb[_AMB_N], st[ST_NREL], self._state["n_buf"][0], self.buffer_events))
        if n < 2 or st[ST_LAST_J] < 0:
            return
        j0 = int(st[ST_LAST_J])
        lo, hi = int(amb[_AMB_LO]), int(amb[_AMB_HI])
        if min(j0 + hi, len(self._jp) - 1) - max(j0 + lo, 0) < 1:
            amb[_AMB_ON] = 0.0
            return
        # every nearby alignment competes, not only the ambiguous ones: the truth may lie
        # outside the range (a doubtful speed's unseen reversal took the train back further
        # than the range spans)
        ks, shifts, score = self._alignments(st, j0, -self.slip_joints, self.slip_joints, n)
        best = int(np.argmax(score))
        others = np.delete(score, best)
        if lo <= ks[best] - j0 <= hi and score[best] - int(others.max()) >= self.resolve_margin:
            st[ST_ANCHOR] += shifts[best]
            st[ST_LAST_J] = float(ks[best])
            amb[_AMB_ON] = 0.0

    def _decide(self, st: np.ndarray, direction: float, first: bool) -> tuple[float, int]:
        buf = self._state["buf"]
        nb = int(self._state["n_buf"][0])
        if nb >= self.buffer_events:
            buf[:-1] = buf[1:]
            buf[-1] = st[ST_ODO]
        else:
            buf[nb] = st[ST_ODO]
        self._state["n_buf"][0] = nb + 1
        st[ST_NREL] = st[ST_NREL] + 1.0 if st[ST_RELIABLE] == 1.0 else 1.0
        amb = self._state["amb"]
        sp_prev, amb[_AMB_SP] = float(amb[_AMB_SP]), 0.0
        if amb[_AMB_ON]:
            amb[_AMB_N] += 1.0
            if st[ST_LOCKED] == 1.0:
                self._resolve(st)
        if st[ST_LOCKED] == 1.0 and st[ST_NREL] >= self.slip_events:
            self._check_alignment(st)
        if self._speed_unknown:
            # no speed since a start at an unknown speed: where the train is, the dead
            # reckoning cannot say; the map's panel pattern will (acquire afresh)
            st[ST_LOCKED] = 0.0
            st[ST_UNMATCHED] = 0.0
            amb[_AMB_ON] = 0.0
            self._state["n_buf"][0] = 0
            buf[:] = np.nan
            self._event_flag = (
                "degraded: position unknown (no speed measured since a start at an unknown "
                "speed); acquiring on the joint map"
            )
            return math.nan, -1
        if st[ST_LOCKED] == 0.0:
            off = self._acquire()
            if off is None:
                # no alignment explains the buffered events yet: no position, and the
                # event says so (a NaN position must not read "ok")
                self._event_flag = "degraded: position unknown, acquiring on the joint map"
                return math.nan, -1
            st[ST_LOCKED] = 1.0
            st[ST_ANCHOR] = off + st[ST_ODO] - st[ST_SINCE]  # anchor + since = off + odometer
            st[ST_LAST_J] = -1
            # the alignment places this event: nothing since the run's start widens it
            st[ST_VAR] = 0.0
            st[ST_LO] = st[ST_HI] = st[ST_SLO] = st[ST_SHI] = st[ST_SINCE]
            st[ST_DIP] = 0.0
            amb[_AMB_ON] = 0.0
        pred = st[ST_ANCHOR] + st[ST_SINCE]
        floor = min(self.gate_m + self.gate_fraction * abs(st[ST_SINCE]), self._gate_max)
        reach = max(abs(st[ST_LO]), abs(st[ST_HI]), 3 * math.sqrt(st[ST_VAR])) + self._gate_max
        # (plain floats over the few joints in reach: numpy costs ~1 µs per operation on
        # arrays this small; bisect_left / _right are searchsorted's left / right)
        jp = self._jp_list
        a_i = bisect.bisect_left(jp, pred - reach)
        b_i = bisect.bisect_right(jp, pred + reach)
        a_i, b_i = max(a_i - 1, 0), min(b_i + 1, len(jp))
        # the anchor itself is not crossed twice in the same direction
        last_j = st[ST_LAST_J] if direction == st[ST_LAST_DIR] else math.nan
        idx = [i for i in range(a_i, b_i) if i != last_j]
        cand = [jp[i] for i in idx]
        # joints skipped since the last joint matched (none matched yet: nothing to count)
        rank = self._rank_list(st, cand, direction) if st[ST_LAST_J] >= 0 else [0.0] * len(cand)
        i = self._choose(st, cand, rank, floor)
        if i >= 0:
            j = idx[i]
            self._anchor_at(st, float(self._jp[j]), float(j), direction)
            if len(self._alternatives):
                self._open_ambiguity(st, j, self._t_now)
            if self._maybe_spurious and not self._state["amb"][_AMB_ON]:
                # matched in a wide gate (after a stop, say): a rail feature next to the
                # joint is about as likely; this event alone withholds the id
                self._event_flag = (
                    f"degraded: joint {int(self._ids[j])} or a rail feature next to it "
                    f"({self._match_note}); joint id withheld"
                )
                amb[_AMB_SP] = self._match_sigma
                return float(self._jp[j]) + self.offset_m, -1
            return float(self._jp[j]) + self.offset_m, self._joint_id(st)
        st[ST_UNMATCHED] += 1.0
        self._own_dead_reckoned = True
        if sp_prev > 0 and abs(st[ST_SINCE]) <= 3 * sp_prev:
            # no joint here if the last event was its joint; if that was a rail feature,
            # this is the joint, and the dead reckoning from it is off by as much
            self._event_flag = (
                "degraded: unmatched just after a match a rail feature may have made; "
                f"position may be off by up to {3 * sp_prev:.1f} m"
            )
        if self._may_have_reversed(st):
            # no speed, no joint where the train would be going on: it may as well have
            # come back over the anchor (a reversal at a crawl the speed did not show), and
            # the dead reckoning from here cannot tell which way it went
            self._open_range(-1, 1, self._t_now)
        if st[ST_UNMATCHED] >= self.relock_after:
            # lost: re-acquire from the events since (odometer continuous)
            st[ST_LOCKED] = 0.0
            st[ST_UNMATCHED] = 0.0
            amb[_AMB_ON] = 0.0
            keep = int(min(self.relock_after, self.buffer_events))
            nb = int(min(self._state["n_buf"][0], self.buffer_events))
            buf[:keep] = buf[nb - keep : nb].copy()
            buf[keep:] = np.nan
            self._state["n_buf"][0] = keep
        sd = math.sqrt(float(st[ST_VAR]))
        if sd > DEAD_RECKONED_SD_M and not self._event_flag:
            # no map joint here, and the dead reckoning from the last one is this
            # uncertain (a start from rest before the first joint matched, say)
            self._event_flag = (
                f"degraded: position dead-reckoned (σ {sd:.1f} m), no map joint matched"
            )
        return pred + self.offset_m, -1
