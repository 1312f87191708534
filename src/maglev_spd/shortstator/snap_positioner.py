"""Paper B's panel snapping (§1.2.3–1.2.4), aware of missed (multi-panel) and spurious
joints, stops and reversals: :class:`SnapPositioner` (the overview of both positioners is in
:mod:`~maglev_spd.shortstator.position_map`).

Examples
--------
>>> import numpy as np
>>> snap = SnapPositioner(panel_lengths_m=(12.0, 6.0), initial_position_m=0.0,
...                       initial_speed_mps=10.0)
>>> snap.process(np.array([1.2, 2.4, 4.8]), np.full(3, 10.0))["position_m"].tolist()
[12.0, 24.0, 48.0]
"""

from __future__ import annotations

import functools
import itertools
import math

import numpy as np

from maglev_spd.config import positioning_default
from maglev_spd.errors import InputError
from maglev_spd.shortstator.dead_reckoner import (
    DEAD_RECKONED_SD_M,
    SPURIOUS_PER_M,
    ST_ANCHOR,
    ST_LAST_DIR,
    ST_SHI,
    ST_SINCE,
    ST_SLO,
    ST_VAR,
    DeadReckoner,
)
from maglev_spd.shortstator.position_intervals import AT_REST_MPS

__all__ = ["SnapPositioner"]

# unc (snap): the position's uncertainty from ambiguous decisions since the start
_UNC_ON, _UNC_LO, _UNC_HI, _UNC_T, _UNC_N = 0, 1, 2, 3, 4
# ... and from a first joint dead-reckoned from rest: its variance [m²] (0: none) and time [s]
_UNC_DR_VAR, _UNC_DR_T = 5, 6
_NUNC = 7


@functools.cache
def _panel_sums(
    panel_lengths_m: tuple[float, ...], max_panels: int, length_penalty: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The inter-joint distances of 1..``max_panels`` panels [m] (sorted), how many panels
    each needs at least (a missed joint per extra panel), and the penalty of each for a
    single panel of another than the standard length (the first of ``panel_lengths_m``);
    read-only, once per panel setting (a train builds one positioner per point)."""
    sums = {
        round(sum(c), 9)
        for n in range(1, max_panels + 1)
        for c in itertools.combinations_with_replacement(panel_lengths_m, n)
    }
    candidates = np.array(sorted(sums))
    panels = np.array(
        [
            min(
                n
                for n in range(1, max_panels + 1)
                for c in itertools.combinations_with_replacement(panel_lengths_m, n)
                if abs(sum(c) - s) < 1e-6
            )
            for s in candidates
        ],
        dtype=np.float64,
    )
    order = {round(x, 9): length_penalty * min(i, 1) for i, x in enumerate(panel_lengths_m)}
    length_order = np.array([order.get(round(x, 9), 0.0) for x in candidates])
    for a in (candidates, panels, length_order):
        a.setflags(write=False)
    return candidates, panels, length_order


class SnapPositioner(DeadReckoner):
    """Paper B's panel snapping, aware of missed (multi-panel) and spurious joints, stops and
    reversals.

    The tunables (from ``accel_nominal_mps2`` on, but ``spurious_per_m``) are keys of
    ``vehicle.toml``'s ``[positioning]`` (:class:`~maglev_spd.config.PositioningConfig`),
    whose defaults are the ones here; ``spurious_per_m``'s is ``line.toml``'s
    ``shortstator.spurious_features_per_km`` / 1000.

    Parameters
    ----------
    panel_lengths_m, offset_m, initial_position_m, t0_s, initial_speed_mps
        As for :class:`~maglev_spd.shortstator.position.PanelPositioner`.
    joint_positions_m, joint_ids
        Ignored (interface compatibility; use :class:`MapMatcher` with a map).
    accel_nominal_mps2
        Restart acceleration assumed after a stop until the next event measures it [m/s²].
    skip_penalty
        Score of every joint a candidate skips (a missed joint), in units of squared
        standard deviations [-] (6 ≈ −2 ln 0.05: one joint in 20 missed).
    slow_penalty
        Score of explaining a distance by an unseen slow-down or stop [-].
    max_panels
        Largest number of panels one interval may span (``2``: one missed joint in a row).
    snap_tol_m
        Smallest gate [m]: an interval within this of a candidate is always snapped.
    remember_joints
        How many crossed joints are kept as exact candidates for a reversal [-].
    length_penalty
        Score of a single panel of another length than the standard one (the first of
        ``panel_lengths_m``) [-] (3: the standard length is about 4.5× as common).
    ambiguity_margin
        A candidate other than the best that the event may be (explained by the dead
        reckoning or by a slow-down) and that scores within this of the best makes the
        decision *ambiguous* [-] (8, as :class:`MapMatcher`: the alternative is at least
        1/55 as likely). Without a map nothing later tells which was right, so from that
        event on every position is flagged (``position_status`` ``degraded: position
        uncertain by −a..+b m since t=… s …``, the range summed over every ambiguous
        decision) until :meth:`reset` (a new known start). ``0``: nothing is flagged
        ambiguous. The decisions, and so the positions, are the same for every value.
    spurious_per_m
        Density of rail features that look like joints [1/m] (2e-3, as
        :class:`MapMatcher`): a match that such a feature explains within
        ``ambiguity_margin`` (a wide gate after a stop or reversal, or a match only an
        unseen slow-down explains) flags that event (``degraded: a joint or a rail feature
        (gate σ … m); position may be off by … m``, the dead-reckoned position's shift); the
        next event tells (:meth:`_relook`). ``0``: never.

    A start from rest (``initial_speed_mps`` below 0.05 m/s) whose first joint stays
    dead-reckoned with σ > 0.3 m after the one-event-late revision (the train reached its
    speed before the joint: where is not known) flags every later position the same way,
    ±3σ of that joint (``… (the first joint dead-reckoned from rest, σ … m; no joint map to
    tell)``); the first joint's own event says ``position dead-reckoned``. Positions are
    unchanged by it.

    An event that matches nothing right after one that matched is read again with that
    one taken for a rail feature (module docstring); set the attribute
    ``relook_previous = False`` on an instance for the decisions without it.

    Examples
    --------
    >>> SnapPositioner(panel_lengths_m=(12.0, 9.0)).candidates_m.tolist()
    [9.0, 12.0, 18.0, 21.0, 24.0]
    >>> # 12 m panels at 4 m/s; 8 m past the third joint the train stops and comes back
    >>> snap = SnapPositioner(panel_lengths_m=(12.0,), initial_position_m=0.0,
    ...                       initial_speed_mps=4.0)
    >>> t, v = np.array([3.0, 6.0, 9.0, 19.0, 22.0]), np.array([4.0, 4.0, 4.0, -4.0, -4.0])
    >>> snap.process(t, v)["position_m"].round(3).tolist()
    [12.0, 24.0, 36.0, 36.0, 24.0]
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
        max_panels: int = positioning_default("max_panels"),
        snap_tol_m: float = positioning_default("snap_tol_m"),
        remember_joints: int = positioning_default("remember_joints"),
        length_penalty: float = positioning_default("length_penalty"),
        ambiguity_margin: float = positioning_default("ambiguity_margin"),
        spurious_per_m: float = SPURIOUS_PER_M,
    ) -> None:
        if initial_position_m is None:
            raise InputError(
                "SnapPositioner needs initial_position_m (without a joint map "
                "the start cannot be found)"
            )
        if max_panels < 1:
            raise InputError(f"{max_panels=} must be >= 1")
        if remember_joints < 1:
            raise InputError(f"{remember_joints=} must be >= 1")
        if not ambiguity_margin >= 0:
            raise InputError(f"{ambiguity_margin=} must be >= 0")
        if not 0.0 <= spurious_per_m < 1.0:
            raise InputError(f"{spurious_per_m=} must lie in [0, 1) per metre")
        self.ambiguity_margin = ambiguity_margin
        self.spurious_per_m = spurious_per_m
        self.max_panels = max_panels
        self.snap_tol_m = snap_tol_m
        self.remember_joints = remember_joints
        self.length_penalty = length_penalty
        self.candidates_m, self._panels, self._length_order = _panel_sums(
            tuple(float(x) for x in panel_lengths_m), max_panels, float(length_penalty)
        )
        self._d_max = float(self.candidates_m[-1]) + snap_tol_m
        self._cand_list = self.candidates_m.tolist()
        self._panels_list = self._panels.tolist()
        self._length_order_list = self._length_order.tolist()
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

    _revisable = ("st", "seen", "unc")

    def _reset(self) -> None:
        super()._reset()
        self._state["seen"] = np.full(self.remember_joints, np.nan)  # crossed joints [m]
        # [1 once a decision was ambiguous, least and most shift of the position it may
        # carry [m] (summed over the ambiguous decisions), time of the first [s], count]
        self._state["unc"] = np.zeros(_NUNC)

    def _status(self) -> str:
        unc = self._state["unc"]
        # the first joint's own event says it was dead-reckoned; the events after it carry it
        carried = unc[_UNC_DR_VAR] > 0 and self._t_now > unc[_UNC_DR_T]
        if not unc[_UNC_ON] and not carried:
            return self._event_flag or "ok"
        n = int(unc[_UNC_N])
        lo, hi, since, why = float(unc[_UNC_LO]), float(unc[_UNC_HI]), math.inf, []
        if unc[_UNC_ON]:
            since = float(unc[_UNC_T])
            why.append(f"{n} ambiguous joint decision{'s' if n > 1 else ''}")
        if carried:
            sd = math.sqrt(float(unc[_UNC_DR_VAR]))
            lo, hi, since = lo - 3 * sd, hi + 3 * sd, min(since, float(unc[_UNC_DR_T]))
            start = "rest" if self.initial_speed_mps is not None else "an unknown speed"
            why.append(f"the first joint dead-reckoned from {start}, σ {sd:.1f} m")
        reason = (
            f"degraded: position uncertain by {lo:+.1f}..{hi:+.1f} m since t={since:.3f} s "
            f"({', '.join(why)}; no joint map to tell)"
        )
        return (
            f"{reason}; {self._event_flag.removeprefix('degraded: ')}"
            if self._event_flag
            else reason
        )

    def _widen(self, chosen_m: float) -> None:
        """The decision for ``chosen_m`` had :attr:`_alternatives`: the position from here
        on may be shifted by as much as any of them (and any earlier ambiguity)."""
        unc = self._state["unc"]
        shift = (self._alternatives - chosen_m).tolist()
        if not unc[_UNC_ON]:
            unc[_UNC_ON], unc[_UNC_T] = 1.0, self._t_now
        unc[_UNC_LO] += min(min(shift), 0.0)
        unc[_UNC_HI] += max(max(shift), 0.0)
        unc[_UNC_N] += 1.0

    def _dead_reckoned(self, st: np.ndarray) -> None:
        """Flag this event when its position, dead-reckoned instead of snapped, is this
        uncertain."""
        self._own_dead_reckoned = True
        sd = math.sqrt(float(st[ST_VAR]))
        if sd > DEAD_RECKONED_SD_M:
            self._event_flag = (
                f"degraded: position dead-reckoned (σ {sd:.1f} m), no joint to snap to"
            )

    def _slow_widen_m(self, gate_floor: float, var_m2: float) -> float:
        """The slow-down range is kinematic (service acceleration): widened by 3σ of the
        dead reckoning (at least 0.1 m), not by the 0.6 m snap tolerance, which let a rail
        feature 10.4 m after a joint at a constant 6.95 m/s pass as the 9 m panel after an
        unseen slow-down (the range reached 9.58 m)."""
        return max(3.0 * math.sqrt(var_m2), 0.1)

    def _remember(self, x: float) -> None:
        seen = self._state["seen"]
        sl = seen.tolist()  # (plain floats: numpy costs ~1 µs per operation on 8 numbers)
        if any(abs(s - x) < 1e-6 for s in sl):
            return
        free = [i for i, s in enumerate(sl) if s != s]
        if free:
            seen[free[0]] = x
        else:  # forget the one farthest from here (the first of equals, as np.argmax)
            seen[max(range(len(sl)), key=lambda i: abs(sl[i] - x))] = x

    def _close_call(self, anchor_first: float, anchor_now: float, mj: int) -> tuple[int, str]:
        """The position carries the first reading's shift from here on (the persistent
        flag). Without it, a 10.4 m feature after a braking joint can pass as the 9 m panel
        (a harder braking explains it), the joint 1.6 m after it as a feature, and every
        later position is 3 m off without a flag."""
        self._alternatives = np.array([anchor_first])
        self._widen(anchor_now)
        return mj, ""

    def _decide(self, st: np.ndarray, direction: float, first: bool) -> tuple[float, int]:
        if first:
            # the first joint is not a whole panel from the start: integrated, anchored
            x = st[ST_ANCHOR] + st[ST_SINCE]
            self._dead_reckoned(st)
            v0 = self.initial_speed_mps
            if (v0 is None or abs(v0) < AT_REST_MPS) and float(st[ST_VAR]) > DEAD_RECKONED_SD_M**2:
                # from rest or at an unknown speed: where the train started and how it
                # accelerated is not seen, and every joint snapped from this anchor carries
                # its error (no panel length tells): flagged from here on, until a reset.
                # One event later the revision re-decides this with the slope after it and
                # an honest σ (:func:`interval_distance`), which clears it when it is exact
                unc = self._state["unc"]
                unc[_UNC_DR_VAR], unc[_UNC_DR_T] = float(st[ST_VAR]), self._t_now
            self._anchor_at(st, x, 0.0, direction)
            self._remember(x)
            return x + self.offset_m, -1
        # plain floats over the few candidates (the order of operations of array
        # expressions: the same bits)
        known = [x for x in self._state["seen"].tolist() if math.isfinite(x)]
        anchor = float(st[ST_ANCHOR])
        # ahead of the farthest crossed joint in the direction of travel: panel sums; they
        # skip the crossed joints up to it and one joint per extra panel
        front = (max(known) if direction > 0 else min(known)) if known else anchor
        ahead = [front + direction * c for c in self._cand_list]
        ref = self._ref(st, direction)
        key_front = (front - ref) * direction
        passed = 0.0
        for x in known:
            key = (x - ref) * direction
            if key > 1e-6 and key <= key_front + 1e-6:
                passed += 1.0
        cand = known + ahead
        rank = self._rank_list(st, known, direction) + [passed + p - 1 for p in self._panels_list]
        prefer = [0.0] * len(known) + self._length_order_list
        # the anchor itself is not crossed twice in the same direction
        if direction == st[ST_LAST_DIR]:
            keep = [i for i, c in enumerate(cand) if not abs(c - anchor) < 1e-6]
            if len(keep) < len(cand):
                cand = [cand[i] for i in keep]
                rank = [rank[i] for i in keep]
                prefer = [prefer[i] for i in keep]
        i = self._choose(st, cand, rank, self.snap_tol_m, prefer)
        if i >= 0:
            x = cand[i]
            if self._maybe_spurious:
                # a rail feature in the gate is about as likely (:meth:`_choose`): then the
                # train is where the dead reckoning says; the next event tells (a joint
                # that then matches nothing re-reads this one, :meth:`_relook`)
                off = float(st[ST_ANCHOR] + st[ST_SINCE]) - x
                self._event_flag = (
                    f"degraded: a joint or a rail feature ({self._match_note}); "
                    f"position may be off by {off:+.1f} m"
                )
            if len(self._alternatives):
                self._widen(x)
            self._anchor_at(st, x, 0.0, direction)
            self._remember(x)
            return x + self.offset_m, -1
        x = st[ST_ANCHOR] + st[ST_SINCE]
        self._dead_reckoned(st)
        shortest = st[ST_SLO] if st[ST_SINCE] >= 0 else -st[ST_SHI]
        if abs(st[ST_SINCE]) > self._d_max and shortest > self._d_max:
            # longer than any panel sum: a non-standard panel; trust the integral
            self._anchor_at(st, x, 0.0, direction)
            self._remember(x)
        return x + self.offset_m, -1  # else spurious: dead-reckoned, anchor kept
