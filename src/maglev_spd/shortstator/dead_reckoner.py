"""The dead reckoning shared by the two positioning stages
(:mod:`~maglev_spd.shortstator.position_map`): the constructor, the interval integration
since the anchor, the one-event-late revision and the position gating of joint candidates.

Subclasses (:class:`~maglev_spd.shortstator.snap_positioner.SnapPositioner`,
:class:`~maglev_spd.shortstator.map_matcher.MapMatcher`) give the candidate joints and what
a match does. The running state of one point is a float array whose slots are named by the
``ST_*`` constants below.
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from maglev_spd.config import positioning_default, shortstator_line_default
from maglev_spd.errors import InputError
from maglev_spd.shortstator.position_intervals import (
    FIRST,
    MAX_ACCEL_MPS2,
    REGULAR,
    Interval,
    interval_distance,
    is_steady,
    joint_nll,
)
from maglev_spd.stage import Outputs, Stage

__all__ = ["DEAD_RECKONED_SD_M", "DUPLICATE_M", "SPURIOUS_PER_M", "DeadReckoner"]

#: ... beyond this margin [m/s] (measurement noise, the first events)
_SPEED_MARGIN_MPS = 1.0
#: Slopes are taken only over intervals at least this long [s] (a passage garbled by a rail
#: feature gives events a few µs apart)
_MIN_SLOPE_DT_S = 0.05
#: An event this close to the anchor in the same direction is a duplicate of its passage [m]
#: (a crawl garbles a passage into several events within the probe span; a rail feature
#: this close to a joint is not told from it)
DUPLICATE_M = 0.5
#: Bound of the speed where none was measured since a start at an unknown speed [m/s]:
#: twice the short-stator range of use (100 km/h, design.md §4), a bound and no estimate
_SPEED_BOUND_MPS = 200.0 / 3.6
#: rail features that look like joints, per metre of one side: the line's default
#: ``shortstator.spurious_features_per_km`` [1/m]
SPURIOUS_PER_M = shortstator_line_default("spurious_features_per_km") / 1000.0
#: a position that is dead-reckoned, not snapped to a joint (the first joint, a spurious
#: event), with a larger standard deviation [m] is flagged (3σ ≈ 1 m)
DEAD_RECKONED_SD_M = 0.3
_NO_ALTERNATIVES = np.zeros(0)
_NO_ALTERNATIVES.setflags(write=False)
#: an interval with a larger standard deviation [m] or slow-down range [m] breaks the
#: odometer's relative accuracy (a stop, a crawl with an unseen slow-down)
_UNRELIABLE_SD_M, _UNRELIABLE_SLOW_M = 1.0, 3.0


# st: the running state of one point
# last event: time [s], valid speed [m/s] (NaN: none), accel from the left
ST_T, ST_V, ST_A = 0, 1, 2
ST_ANCHOR = 3  # probe-1 position of the anchor (last trusted joint) [m]
ST_SINCE, ST_VAR = 4, 5  # dead-reckoned distance since the anchor [m] and its variance [m²]
ST_LO, ST_HI = 6, 7  # hard kinematic bounds of that distance [m]
# where (relative to the anchor) the train last stood since the anchor; NaN: no stop
ST_STOP = 8
ST_SLO = 9  # least distance since the anchor if the train slowed or stood unseen [m]
ST_ODO = 10  # odometer: every interval summed [m]
ST_LOCKED, ST_UNMATCHED = 11, 12  # map: locked on the map; consecutive unmatched events
ST_LAST_J, ST_LAST_DIR = 13, 14  # anchor joint (map index; snap: 0) and travel direction there
ST_N = 15  # events seen
# last event (time, raw speed) and 1 when its pre-state is saved
ST_P_T, ST_P_V, ST_P_OK = 16, 17, 18
ST_SHI = 19  # most distance since the anchor under the same assumption [m]
ST_DIP = 20  # 1: an interval since the anchor shows a slow-down (Interval.dip); 0.5: braking
ST_MATCHED, ST_P_M = 21, 22  # 1 when the event just decided / the last event was matched
ST_A0 = 23  # acceleration from the left one event earlier [m/s²]
# map: buffered events since the last interval the odometer cannot be trusted over
ST_NREL = 24
ST_RELIABLE = 25  # 1 when the interval just integrated is one the odometer can be trusted over
ST_P_SCORE = 26  # snap: score of the last event's match (NaN: not matched by a score)
#: events in a row with a measured (plausible) speed, the one being decided included: with
#: 3 or more, the slopes ``ST_A0`` and ``ST_A`` come from measured speeds, not from a speed
#: extrapolated over an event without one
ST_MEASURED = 27
ST_NST = 28


class DeadReckoner(Stage):
    """Shared constructor, interval estimation, one-event-late revision and gating of the two
    positioning stages; subclasses give the candidate joints and what a match does."""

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
        accel_nominal_mps2: float = positioning_default("accel_nominal_mps2"),
        skip_penalty: float = positioning_default("skip_penalty"),
        slow_penalty: float = positioning_default("slow_penalty"),
    ) -> None:
        lengths = np.asarray(panel_lengths_m, dtype=np.float64)
        if lengths.ndim != 1 or len(lengths) == 0 or np.any(lengths <= 0):
            raise InputError(f"panel_lengths_m={panel_lengths_m!r} must be positive lengths [m]")
        if not 0.1 <= accel_nominal_mps2 <= MAX_ACCEL_MPS2:
            raise InputError(f"{accel_nominal_mps2=} must lie in [0.1, {MAX_ACCEL_MPS2}] m/s²")
        if skip_penalty < 0 or slow_penalty < 0:
            raise InputError(f"{skip_penalty=} and {slow_penalty=} must be >= 0")
        self.panel_lengths_m = tuple(float(x) for x in lengths)
        self.offset_m = offset_m
        self.initial_position_m = initial_position_m
        self.t0_s = t0_s
        self.initial_speed_mps = initial_speed_mps
        self.joint_positions_m = (
            None if joint_positions_m is None else tuple(float(x) for x in joint_positions_m)
        )
        self.joint_ids = None if joint_ids is None else tuple(int(i) for i in joint_ids)
        self.accel_nominal_mps2 = accel_nominal_mps2
        self.skip_penalty = skip_penalty
        self.slow_penalty = slow_penalty
        super().__init__()

    #: longest plausible joint interval [m] (subclasses set it)
    _d_max = math.inf
    #: candidates scored within this of the best are alternatives (:meth:`_choose`) [-]
    ambiguity_margin = 0.0
    #: the alternatives of the last :meth:`_choose` (probe-1 positions [m])
    _alternatives = np.zeros(0)
    #: time of the event being decided [s]
    _t_now = math.nan
    #: the event being decided has no (plausible) speed of its own
    _speed_missing = False
    #: ... and none was measured before it since a start at an unknown speed
    _speed_unknown = False
    #: the last :meth:`_choose`'s match may as well be a rail feature that is no joint
    _maybe_spurious = False
    #: rail features that are no joint, per metre (MapMatcher) [1/m]
    spurious_per_m = 0.0
    #: the reason the event being decided alone is flagged ("" = none)
    _event_flag = ""
    #: σ of the last :meth:`_choose` [m] (a slow-down's match: a third of its range)
    _match_sigma = math.nan
    #: how far the last :meth:`_choose`'s match may be off, in words (for the flags)
    _match_note = ""
    #: state keys a decision changes (saved before every event for the revision)
    _revisable: tuple[str, ...] = ("st",)
    #: an event that matches nothing right after a match may mean the match was a rail
    #: feature and this the joint (:meth:`_relook`)
    relook_previous = True
    #: the event being decided is taken for a rail feature whatever the candidates
    _force_spurious = False
    #: score of the last :meth:`_choose` that matched (NaN: none in this step)
    _last_score = math.nan
    #: σ [m] of the dead reckoning since the anchor when the event being decided was
    #: decided (the gate's, before a match moved the anchor)
    _decide_sd = 0.0
    #: the event being decided is placed by the dead reckoning, not at a joint (a match a
    #: rail feature explains as well keeps the joint's position: it is the joint far more
    #: often than not, and the fused track is better for taking it at the joint's σ)
    _own_dead_reckoned = False

    def _reset(self) -> None:
        st = np.zeros(ST_NST)
        st[ST_T] = self.t0_s
        st[ST_V] = np.nan
        st[ST_A] = np.nan
        st[ST_A0] = np.nan
        x0 = np.nan if self.initial_position_m is None else self.initial_position_m
        st[ST_ANCHOR] = x0 - self.offset_m
        st[ST_STOP] = np.nan
        st[ST_LAST_J] = -1
        st[ST_P_SCORE] = np.nan
        self._state = {"st": st}

    def _check(self, t: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = np.asarray(t, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        if t.shape != v.shape:
            raise InputError(f"t and speed_mps differ in shape: {t.shape} vs {v.shape}")
        return t, v

    def _plausible(self, st: np.ndarray, t: float, v: float) -> float:
        """The event's speed, or NaN when it is not reachable from the last one (a passage
        garbled by a rail feature next to a joint can give any number)."""
        v_last = float(st[ST_V])
        if (
            math.isfinite(v)
            and math.isfinite(v_last)
            and st[ST_N] > 0
            and abs(v - v_last) > MAX_ACCEL_MPS2 * (t - float(st[ST_T])) + _SPEED_MARGIN_MPS
        ):
            return math.nan
        return float(v)

    def _interval(
        self, st: np.ndarray, t: float, v_raw: float, a2: float
    ) -> tuple[float, float, Interval]:
        """(this event's plausible speed or NaN, the speed used, :func:`interval_distance`
        since the last event)."""
        first = st[ST_N] == 0
        v = self._plausible(st, t, v_raw)
        self._speed_missing = not math.isfinite(v)
        # (Python floats: numpy scalar arithmetic is several times slower)
        v_last, a_last, t_last = float(st[ST_V]), float(st[ST_A]), float(st[ST_T])
        vk = v if math.isfinite(v) else v_last
        if not math.isfinite(v) and math.isfinite(v_last) and math.isfinite(a_last) and not first:
            # no speed (alarm, implausible): follow the acceleration of the last event, to a
            # standstill at most (a braking train stops, it does not reverse by itself)
            vk = v_last + a_last * (t - t_last)
            if vk * v_last <= 0:  # (from a standstill: still standing, as far as we know)
                vk = 0.0
            v = vk
        # no speed measured yet, and none known at the start: the way since is unknown
        self._speed_unknown = not math.isfinite(vk) and self.initial_speed_mps is None
        if not math.isfinite(vk):
            vk = 0.0
        if self._speed_unknown:
            # any speed up to the bound, either way: the dead reckoning knows nothing
            b = _SPEED_BOUND_MPS * max(t - (t_last if not first else self.t0_s), 0.0)
            kind = FIRST if first else REGULAR
            return v, vk, Interval(0.0, (b / 2) ** 2, -b, b, kind, math.nan, math.nan, 0.0, 0.0)
        if first:
            v0 = self.initial_speed_mps
            # (an unknown start speed is NaN: the first interval spans rest to cruising)
            t1, v1, a1 = self.t0_s, math.nan if v0 is None else float(v0), math.nan
        else:
            t1, v1, a1 = t_last, v_last if math.isfinite(v_last) else vk, a_last
        res = interval_distance(
            t - t1,
            v1,
            a1,
            vk,
            a2,
            first=bool(first),
            a0=float(st[ST_A0]),
            accel_nominal_mps2=self.accel_nominal_mps2,
        )
        return v, vk, res

    def _right_accel(self, st: np.ndarray, t: float, v_raw: float) -> float:
        """Slope of the interval from the last event to this one [m/s²] when it is a plain
        one (the acceleration just after the last event); NaN otherwise."""
        if st[ST_N] == 0 or not math.isfinite(st[ST_V]) or t - st[ST_T] < _MIN_SLOPE_DT_S:
            return math.nan
        v, _, iv = self._interval(st, t, v_raw, math.nan)
        if not math.isfinite(v) or iv.kind != REGULAR or v * st[ST_V] <= 0:
            return math.nan
        return float((v - st[ST_V]) / (t - st[ST_T]))

    def _step(self, t: float, v_raw: float, a2: float) -> tuple[float, int]:
        """Integrate one event, decide which joint it is; returns (position, map joint)."""
        st = self._state["st"]
        st[ST_MATCHED] = 0.0
        self._t_now = t  # (for the subclasses' decision: set before every use)
        self._event_flag = ""
        self._last_score = math.nan
        self._own_dead_reckoned = False
        a_start = float(st[ST_A]) if st[ST_N] else math.nan
        v, vk, iv = self._interval(st, t, v_raw, a2)
        st[ST_MEASURED] = 0.0 if self._speed_missing else st[ST_MEASURED] + 1.0
        # the acceleration at this event for the next interval (kept over a garbled passage's
        # events a few µs apart)
        if iv.kind != REGULAR or t - (st[ST_T] if st[ST_N] else self.t0_s) >= _MIN_SLOPE_DT_S:
            st[ST_A0] = st[ST_A]
            st[ST_A] = iv.accel_end_mps2
        if math.isfinite(iv.stop_m):
            st[ST_STOP] = st[ST_SINCE] + iv.stop_m
        st[ST_SINCE] += iv.distance_m
        st[ST_VAR] += iv.var_m2
        st[ST_LO] += iv.lo_m
        st[ST_HI] += iv.hi_m
        st[ST_SLO] += iv.slow_lo_m
        st[ST_SHI] += iv.slow_hi_m
        st[ST_RELIABLE] = float(
            iv.var_m2 <= _UNRELIABLE_SD_M**2 and iv.slow_hi_m - iv.slow_lo_m <= _UNRELIABLE_SLOW_M
        )
        if iv.dip:
            st[ST_DIP] = 1.0
        elif iv.kind == REGULAR and math.isfinite(a_start) and a_start * vk < 0:
            # it was braking at the interval's start: slowing down (to a stop) is no surprise
            st[ST_DIP] = max(st[ST_DIP], 0.5)
        st[ST_ODO] += iv.distance_m
        direction = 1.0 if vk > 0 else -1.0 if vk < 0 else st[ST_LAST_DIR]
        if (
            iv.kind != FIRST
            and abs(st[ST_SINCE]) <= DUPLICATE_M
            and direction == st[ST_LAST_DIR]
            and st[ST_LAST_J] >= 0
        ):
            # a passage at a crawl garbled into several events: the anchor's joint again
            self._decide_sd = math.sqrt(float(st[ST_VAR]))
            pos, mj = st[ST_ANCHOR] + st[ST_SINCE] + self.offset_m, self._duplicate_id(st)
            st[ST_MATCHED] = 1.0
        else:
            self._decide_sd = math.sqrt(float(st[ST_VAR]))
            pos, mj = self._decide(st, direction, iv.kind == FIRST)
        st[ST_T] = t
        if math.isfinite(v):
            st[ST_V] = v
        st[ST_N] += 1
        return pos, mj

    def _anchor_at(self, st: np.ndarray, x: float, j: float, direction: float) -> None:
        """Make ``x`` the anchor (a trusted joint)."""
        st[ST_ANCHOR] = x
        for k in (ST_SINCE, ST_VAR, ST_LO, ST_HI, ST_SLO, ST_SHI, ST_DIP, ST_UNMATCHED):
            st[k] = 0.0
        st[ST_STOP] = np.nan
        st[ST_LAST_J] = j
        st[ST_LAST_DIR] = direction
        st[ST_MATCHED] = 1.0

    def _choose(
        self,
        st: np.ndarray,
        cand: np.ndarray | list[float],
        rank: np.ndarray | list[float],
        gate_floor: float,
        prefer: np.ndarray | list[float] | None = None,
    ) -> int:
        """Index into ``cand`` (absolute probe-1 positions [m]) of the joint this event is,
        or −1 (spurious).

        A candidate must be feasible (within the kinematic bounds since the anchor). Its
        score is ``min((miss / σ)², slow_penalty if within the slow-down range) +
        skip_penalty · rank (+ prefer)``: either the dead reckoning explains it, or the
        train slowed or stood where no joint saw it (:data:`ST_SLO`, :data:`ST_SHI`), which is
        as unlikely as a ``√slow_penalty``-σ miss (less after braking, none after a dip).
        The best is accepted within ``max(3σ, gate_floor)``, or when slowing down explains
        it and it skips no joint.
        """
        if len(cand) == 0 or self._force_spurious:  # (:meth:`_relook`: taken for a feature)
            return -1
        # plain floats over a handful of candidates (numpy costs ~1 µs per operation on
        # arrays this small), in the order of operations of the array expressions: the
        # same bits
        anchor = float(st[ST_ANCHOR])
        pred = anchor + float(st[ST_SINCE])
        sigma = max(math.sqrt(st[ST_VAR]), gate_floor / 3)
        f_lo = anchor + float(st[ST_LO]) - gate_floor
        f_hi = anchor + float(st[ST_HI]) + gate_floor
        widen = self._slow_widen_m(gate_floor, float(st[ST_VAR]))
        s_lo = anchor + float(st[ST_SLO]) - widen
        s_hi = anchor + float(st[ST_SHI]) + widen
        cl = cand if isinstance(cand, list) else cand.tolist()
        feasible = [f_lo <= c <= f_hi for c in cl]
        if not any(feasible):
            return -1
        miss = [abs(c - pred) for c in cl]
        slow = [s_lo <= c <= s_hi for c in cl]
        dip = float(st[ST_DIP])
        pen = 0.0 if dip == 1.0 else self.slow_penalty * (0.3 if dip else 1.0)
        fit = []
        for m, sl in zip(miss, slow, strict=True):
            q = m / sigma
            f = q * q
            fit.append(f if not sl or f <= pen or f != f else pen)  # np.minimum, NaN kept
        rl = rank if isinstance(rank, list) else rank.tolist()
        score = [
            fit[i] + self.skip_penalty * rl[i] if feasible[i] else math.inf for i in range(len(cl))
        ]
        if prefer is not None:
            pl = prefer if isinstance(prefer, list) else prefer.tolist()
            score = [x + p for x, p in zip(score, pl, strict=True)]
        # np.argmin: the first smallest, or the first NaN
        best = 0
        for i, x in enumerate(score):
            if x != x:
                best = i
                break
            if x < score[best]:
                best = i
        self._alternatives = _NO_ALTERNATIVES
        self._maybe_spurious = False
        if not math.isfinite(score[best]):
            return -1
        gate = max(3 * sigma, gate_floor)
        if miss[best] <= gate or (slow[best] and rl[best] == 0):
            # the other joints this event may as well be: explained by the dead reckoning
            # or by a slow-down (a missed joint more is what the score weighs), and scored
            # within ambiguity_margin of the best
            limit = score[best] + self.ambiguity_margin
            near = [
                i != best and feasible[i] and (miss[i] <= gate or slow[i]) and score[i] < limit
                for i in range(len(cl))
            ]
            if any(near):
                self._alternatives = np.array([c for c, n in zip(cl, near, strict=True) if n])
            # ... or a rail feature, not a joint: −2 ln of its density against the joint's
            if fit[best] < math.inf and self.spurious_per_m > 0 and self.ambiguity_margin > 0:
                q = miss[best] / sigma
                by_slow = slow[best] and q * q > pen  # only an unseen slow-down explains it
                pen_feature = self._feature_test_penalty(st, pen, by_slow, cl[best])
                joint, self._match_sigma, self._match_note = joint_nll(
                    q * q, pen_feature, by_slow, sigma, s_hi - s_lo
                )
                self._maybe_spurious = (
                    -2 * math.log(self.spurious_per_m) - joint < self.ambiguity_margin
                )
            self._last_score = float(score[best])
            return best
        return -1

    def _feature_test_penalty(
        self, st: np.ndarray, pen: float, by_slow: bool, chosen_m: float
    ) -> float:
        """The slow-down penalty of a match at ``chosen_m`` (probe-1 position [m]) weighed
        against a rail feature (:meth:`_choose`): the decision's ``pen``, but the full
        ``slow_penalty`` when only an unseen slow-down explains the match and the joint is
        short of the dead reckoning (inside the kinematic slow-down range, not only its
        widening), no dip was seen, and the slope across the interval is the braking's
        before it (:func:`is_steady`), both from measured speeds (an event without one follows
        the last slope: steady by construction, not by evidence).

        Braking at the interval's start makes the slow-down cheap for the decision among
        joints (a braking train may brake harder, or stop); but when the end speeds are
        what that braking predicts, they show no harder braking, and against a rail feature
        where the dead reckoning puts the event the slow-down costs its full prior.
        Otherwise a rail feature 8.42 m after a joint while braking steadily at 0.80 m/s²
        (dead reckoning 8.38 ± 0.04 m) can be taken for the 6 m panel after an unseen
        harder braking: 2.4 m off and ``ok``.
        """
        anchor = float(st[ST_ANCHOR])
        if (
            by_slow
            and anchor + float(st[ST_SLO]) <= chosen_m <= anchor + float(st[ST_SHI])
            and st[ST_DIP] != 1.0
            and st[ST_MEASURED] >= 3.0
            and is_steady(float(st[ST_A0]), float(st[ST_A]))
        ):
            return self.slow_penalty
        return pen

    def _slow_widen_m(self, gate_floor: float, var_m2: float) -> float:
        """How far beyond the kinematic slow-down range [m] a candidate still counts as
        explained by an unseen slow-down (the map's: its gate floor)."""
        return gate_floor

    @staticmethod
    def _ref(st: np.ndarray, direction: float) -> float:
        """Where the train last was at a joint or stood: the anchor, or where it stopped
        since; after an unseen reversal just past the anchor in the old direction."""
        if math.isfinite(st[ST_STOP]):
            return float(st[ST_ANCHOR] + st[ST_STOP])
        if direction != st[ST_LAST_DIR] and st[ST_LAST_DIR] != 0.0:
            return float(st[ST_ANCHOR] + 1e-3 * st[ST_LAST_DIR])
        return float(st[ST_ANCHOR])

    @classmethod
    def _rank_list(cls, st: np.ndarray, cand: list[float], direction: float) -> list[float]:
        """:meth:`_ranks` of a few candidates in plain floats (the same numbers)."""
        ref = cls._ref(st, direction)
        key = [(c - ref) * direction for c in cand]
        srt = sorted(k for k in key if k > 1e-6)
        return [float(bisect.bisect_left(srt, k - 1e-6)) if k > 1e-6 else 1e6 for k in key]

    @classmethod
    def _ranks(cls, st: np.ndarray, cand: np.ndarray, direction: float) -> np.ndarray:
        """Number of candidate joints strictly between :meth:`_ref` and each candidate in
        the direction of travel (0 = the next joint; behind: 10⁶)."""
        key = (cand - cls._ref(st, direction)) * direction
        srt = np.sort(key[key > 1e-6])
        r = np.searchsorted(srt, key - 1e-6, side="left").astype(np.float64)
        return np.where(key > 1e-6, r, 1e6)

    def _decide(self, st: np.ndarray, direction: float, first: bool) -> tuple[float, int]:
        raise NotImplementedError

    def _joint_id(self, st: np.ndarray) -> int:
        """Id of the anchor joint as an output ``map_joint`` (−1 without a map)."""
        return -1

    def _duplicate_id(self, st: np.ndarray) -> int:
        """Map joint of an event within :data:`DUPLICATE_M` after the anchor in the same
        direction (its passage again, or a rail feature too close to tell)."""
        return self._joint_id(st)

    def _status(self) -> str:
        """``position_status`` of the event just decided: ``ok``, or ``degraded: <reason>``."""
        return "ok"

    def _kept_over_revision(self) -> float:
        """What the revision of the last event must not forget of its first decision."""
        return 0.0

    def _keep_over_revision(self, kept: float) -> None:
        """Put back after the revision what :meth:`_kept_over_revision` returned."""

    def _relook(
        self,
        pre_prev: dict[str, np.ndarray],
        prev: tuple[float, float, float, float, bool],
        t: float,
        v: float,
        pos: float,
        mj: int,
    ) -> tuple[float, int]:
        """This event (``t, v``; decided: ``pos, mj``) matched nothing right after one that
        matched (``prev``: its time, speed, revision acceleration, match score;
        ``pre_prev``: the state before it). Two joints closer than any panel cannot both be:
        decide the previous event again as a rail feature (dead-reckoned, the anchor kept),
        then this one; when this one now matches with a lower score than the previous
        event's match had, that reading is kept and this event says so (within
        ``ambiguity_margin`` of the other reading: :meth:`_close_call`); else the first
        reading stands. Returns this event's position and map joint."""
        t_prev, v_prev, a2_prev, score_prev, _ = prev
        keys = [*self._revisable, *("pre." + k for k in self._revisable)]
        first_reading = {k: self._state[k].copy() for k in keys}
        flag, anchor_first = self._event_flag, float(self._state["st"][ST_ANCHOR])
        sd_first, dr_first = self._decide_sd, self._own_dead_reckoned
        for k, arr in pre_prev.items():
            self._state[k][...] = arr
        self._force_spurious = True
        try:
            self._step(t_prev, v_prev, a2_prev)
        finally:
            self._force_spurious = False
        self._save()
        st = self._state["st"]
        st[ST_P_T], st[ST_P_V], st[ST_P_OK] = t, v, 1.0
        pos2, mj2 = self._step(t, v, math.nan)
        score = self._last_score
        if st[ST_MATCHED] == 1.0 and score < score_prev:
            st[ST_P_SCORE] = score
            note = f"the joint event at t={t_prev:.3f} s re-read as a rail feature"
            if score_prev - score < self.ambiguity_margin:
                mj2, more = self._close_call(anchor_first, float(st[ST_ANCHOR]), mj2)
                note += more
            own = self._event_flag.removeprefix("degraded: ")
            self._event_flag = f"degraded: {own}; {note}" if own else f"degraded: {note}"
            return pos2, mj2
        rival = st[ST_MATCHED] == 1.0 and score - score_prev < self.ambiguity_margin
        for k, arr in first_reading.items():  # the first reading stands
            self._state[k][...] = arr
        self._event_flag = flag
        self._decide_sd, self._own_dead_reckoned = sd_first, dr_first
        if rival:
            # ... but only just: the previous event may have been the rail feature and
            # this one the joint (a feature 2.6 m before the first joint after a start
            # from rest took its id, and this joint was left 2.6 m off, both "ok")
            note = (
                f"position may be off: the joint event at t={t_prev:.3f} s read as a rail "
                "feature fits within the ambiguity margin"
            )
            own = flag.removeprefix("degraded: ")
            self._event_flag = f"degraded: {own}; {note}" if own else f"degraded: {note}"
        return pos, mj

    def _close_call(self, anchor_first: float, anchor_now: float, mj: int) -> tuple[int, str]:
        """The re-reading (:meth:`_relook`) beat the first one by less than
        ``ambiguity_margin``: what this event's map joint becomes and what its status adds."""
        return mj, ""

    def _save(self) -> None:
        for k in self._revisable:
            self._state["pre." + k] = self._state[k].copy()

    def _restore(self) -> None:
        for k in self._revisable:
            self._state[k][...] = self._state["pre." + k]

    def process(self, t: np.ndarray, speed_mps: np.ndarray) -> Outputs:  # type: ignore[override]
        """Position (and map joint) at each joint event."""
        t, v = self._check(t, speed_mps)
        pos = np.full(len(t), np.nan)
        mj = np.full(len(t), -1, dtype=np.int64)
        sd = np.zeros(len(t))
        status: list[str] = []
        for k in range(len(t)):
            st = self._state["st"]
            a2 = math.nan
            has_prev, t_prev, v_prev = st[ST_P_OK] == 1.0, float(st[ST_P_T]), float(st[ST_P_V])
            if has_prev:
                a2 = self._right_accel(st, t[k], v[k])
                if math.isfinite(a2):
                    # the previous event again, now that the acceleration after it is known
                    # (a joint it found stays found: the revision may move it, not drop it)
                    tp, vp, was = st[ST_P_T], st[ST_P_V], st[ST_P_M]
                    keep = self._kept_over_revision()
                    self._restore()
                    self._step(tp, vp, a2)
                    if st[ST_MATCHED] == 0.0 and was == 1.0:
                        self._restore()
                        self._step(tp, vp, math.nan)
                    self._keep_over_revision(keep)
                    st[ST_P_SCORE] = self._last_score
            # the state before the previous event (the saved one is replaced, not changed)
            pre_prev = (
                {key: self._state["pre." + key] for key in self._revisable}
                if self.relook_previous and has_prev
                else None
            )
            # (after a revision, the last decision is the previous event's)
            matched = st[ST_MATCHED] if math.isfinite(a2) else st[ST_P_M]
            prev = (t_prev, v_prev, a2, float(st[ST_P_SCORE]), matched == 1.0)
            self._save()
            st = self._state["st"]
            st[ST_P_T], st[ST_P_V], st[ST_P_OK] = t[k], v[k], 1.0
            pos[k], mj[k] = self._step(float(t[k]), float(v[k]), math.nan)
            st[ST_P_SCORE] = self._last_score
            if (
                pre_prev is not None
                and st[ST_MATCHED] == 0.0
                and prev[4]
                and math.isfinite(prev[3])
            ):
                pos[k], mj[k] = self._relook(
                    pre_prev, prev, float(t[k]), float(v[k]), pos[k], int(mj[k])
                )
                st = self._state["st"]
            st[ST_P_M] = st[ST_MATCHED]
            status.append(self._status())
            # the σ of a position the dead reckoning placed (not at a joint); a joint's
            # position is the joint's, and an ambiguous or carried doubt about which joint
            # it is stays in the status (a Gaussian cannot say "this joint or the next")
            sd[k] = self._decide_sd if self._own_dead_reckoned and status[-1] != "ok" else 0.0
        return {
            "position_m": pos,
            "map_joint": mj,
            "position_status": np.array(status, dtype=str),
            "position_std_m": sd,
        }
