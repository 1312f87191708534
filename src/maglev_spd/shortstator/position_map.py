"""Positioning that survives missed and spurious joints, stops and reversals: panel snapping
with multi-panel intervals, and matching to the line's joint map (beyond paper B
§1.2.3–1.2.4).

Both stages have the interface of :class:`~maglev_spd.shortstator.position.PanelPositioner`:
inputs ``t`` [s] and ``speed_mps`` [m/s] of one point's joint events, outputs ``position_m``
(train reference) [m] and ``map_joint`` (plus ``position_status``, below). Both
dead-reckon from an *anchor*, the last joint they trust, and decide at every event which
joint it is by *position gating*: the distance since the anchor is an estimate with a
standard deviation, hard kinematic bounds and a *slow-down range* (where the train would
be had it slowed or stood where no joint saw it), and the event is given the feasible
candidate joint with the least
``min((miss/σ)², slow penalty if in the slow-down range) + skip_penalty · (joints skipped)``
— within ``3σ`` (at least a gate floor) or, when a slow-down explains it, if it skips none.
Joints are counted from where the train last was at a joint or stood, so after a reversal
the next joint is the one just crossed. An event with no candidate is spurious and never
moves the anchor; a second event within 0.5 m after a joint in the same direction is that
joint's garbled passage (the map matcher names it that joint only when the dead reckoning
puts it within 0.5 m by 3σ; else its id is withheld: a rail feature just beyond).

The distance of one inter-joint interval ``[t₁, t₂]`` with speeds ``v₁, v₂`` comes from a
*two-line* speed model (:func:`interval_distance`): the speed leaves ``t₁`` along
``L₁(τ) = v₁ + a₁τ`` (``a₁`` the acceleration just before ``t₁``, the slope of the previous
interval) and arrives at ``t₂`` along ``L₂`` with slope ``a₂`` (the acceleration just after
``t₂``, the slope of the *next* interval); the profile follows ``L₁`` until the lines meet
and ``L₂`` after, and stands at zero between them when ``L₁`` reaches zero before ``L₂``
leaves it (a stop, or a reversal at a stop). With one piecewise-constant acceleration change
inside the interval this is exact; with constant acceleration it is the trapezoid
``½(v₁ + v₂)(t₂ − t₁)`` of paper B. ``a₂`` is not known when the event is emitted, so:

* **causally** an interval is the trapezoid, unless the train was braking at ``t₁`` and the
  braking line reaches zero before ``t₂`` (*stop*: braking distance ``v₁²/2a_b`` —
  ``a_b = |a₁|`` when braking was steady, else at least ``accel_nominal_mps2`` since ``a₁``
  then understates it — plus a restart ``v₂²/2a`` at an assumed
  ``a = max(accel_nominal_mps2, |v₂|/(time since the stop))``); an event without speed
  follows the last acceleration down to standstill;
* **one event later** the slope of the next interval gives ``a₂`` and the previous event is
  decided again from the state saved before it (its own output is not changed, but the
  anchor is; a joint it found stays found): a stop's restart rate and a kink at low speed
  (cruise → brake) are then measured instead of assumed.

The *first* interval, from the start of the run to the first joint event, was seen by no
joint: a start at a known moving speed is the trapezoid; a start from rest
(``initial_speed_mps=0``) or at an unknown speed (``None``) spans every departure, from a
late one at the service acceleration to one at once (or, speed unknown, a train moving at
the first event's speed all along), with the middle as estimate and a quarter of the range
as σ (:func:`_first_unseen`); a map match then waits for the joints after it to tell.

The per-interval standard deviation grows with the acceleration the end speeds do not
explain (a kink of ``Δa`` inside an interval of ``Δt`` moves the distance by up to
``Δa·Δt²/8``) and with the range of braking and restart rates around a stop; it is summed
since the anchor.

* :class:`SnapPositioner` (no map): the candidates are the joints it has crossed (kept, so a
  reversal crosses them again exactly) and, ahead of the farthest one, that joint plus a sum
  of one to ``max_panels`` standard panel lengths (a missed joint = two panels). An interval
  longer than every sum, even slowed down, re-anchors at the dead-reckoned position (a
  non-standard panel). A decision is *ambiguous* when another candidate scores within
  ``ambiguity_margin`` of the best (as for the map below); without a map nothing later
  tells, so from that event on every position says so in ``position_status``
  (``degraded: position uncertain by −a..+b m since t=… s (n ambiguous joint decisions; no
  joint map to tell)``, the shifts of the alternatives summed) until a reset. A position
  dead-reckoned instead of snapped (the first joint, a spurious event) with σ > 0.3 m is
  flagged on that event (``degraded: position dead-reckoned (σ … m) …``). A first joint
  dead-reckoned *from rest* is the anchor of every later joint, and no panel length tells
  its error: while its σ, after the one-event-late revision, stays above 0.3 m every later
  position says so too (``position uncertain by ±3σ since t=… s (the first joint
  dead-reckoned from rest, σ … m; …)``), until a reset. The revision's σ is honest, so an
  exact start is not flagged: it spans the profiles with one acceleration change that fit
  the slope after the joint (:func:`interval_distance`).
* :class:`MapMatcher` (joint map of this rail side): the candidates are the map's joints; a
  missed joint needs nothing. When the start is unknown (``initial_position_m=None``), or
  after ``relock_after`` consecutive unmatched events, the matcher *acquires*: it keeps the
  dead-reckoned odometer reading of the last ``buffer_events`` events and tries every
  alignment of one of them with one map joint, scoring the events that land within the gate
  of a map joint (robust to spurious and missed joints); it locks once the best alignment
  beats the runner-up by ``lock_margin`` events. Until locked, events have
  ``position_m = NaN``. Once locked, a slip by whole map intervals (an unseen stop taken for
  a missed joint, or the reverse) heals: nearby alignments are scored the same way on the
  events since the last stop or crawl, and a clearly better one replaces the current one.
  An association is *ambiguous* when another map joint this event may be (explained by the
  dead reckoning or by a slow-down) scores within ``ambiguity_margin`` of the best — an
  unseen stop against a missed joint, say (within the default 8 the alternative is at least
  1/55 as likely as the best, about the odds of a missed joint in a line of 2 % missed):
  the event and the ones after it withhold their ``map_joint`` (−1) and say so in
  ``position_status`` (``degraded: joint ambiguous since t=… s (map alignments −1..+0 joints
  fit as well); joint id withheld``) until one of the alignments explains ``resolve_margin``
  events more than every other (the map's panel pattern tells; the matcher moves over if it
  is not the current one). So does an event without a speed that matches no joint when the
  train may have reversed since the last one (it may have come back over the anchor). A
  match in a gate so wide (after a stop) that a rail feature next to the joint explains the
  event as well (``spurious_per_m``) withholds that event's id alone, and an unmatched event
  just after it (the joint, if the match was the feature) flags its dead-reckoned position.
  The joint's density there is a normal of the gate's σ, or, for a match only an unseen
  slow-down explains, the slow-down's prior spread over its range (:func:`_joint_nll`).
  A wrong id is the worst failure; a loud, withheld one is acceptable (design.md §1).
  Both stages read such a pair again (``relook_previous``): an event that matches nothing
  right after one that matched is decided once more with the previous event taken for a
  rail feature, and that reading is kept when this event then matches better than the
  previous one had (two joints closer than any panel cannot both be); within
  ``ambiguity_margin`` of the first reading the map matcher withholds the id and the snap
  positioner carries the shift in its uncertainty (flagged). The snap positioner flags a
  match that a rail feature explains as well (``spurious_per_m``, as the map matcher) on
  that event (``position may be off by …``): the re-reading comes one event later, and the
  matched event, already output, was the one left unflagged when it was a feature. In that
  weighing (both stages) an unseen slow-down costs its full ``slow_penalty`` when the
  slope across the interval is the braking's before it: the end speeds then show no
  harder braking, however cheap braking at the interval's start makes one for the decision
  among joints (``_DeadReckoner._feature_test_penalty``).

Both stages also output ``position_status`` per event: ``ok`` or ``degraded: <reason>``
(the reason words follow the events table's ``status``, design.md §2).

Examples
--------
>>> import numpy as np
>>> snap = SnapPositioner(panel_lengths_m=(12.0, 6.0), initial_position_m=0.0,
...                       initial_speed_mps=10.0)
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

import bisect
import functools
import itertools
import math
from typing import NamedTuple

import numpy as np

from maglev_spd.config import positioning_default, shortstator_line_default
from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = [
    "FIRST",
    "REGULAR",
    "STOP",
    "Interval",
    "MapMatcher",
    "SnapPositioner",
    "interval_distance",
    "kinematic_bounds",
]

#: A speed that changed faster than this since the last event is implausible [m/s²] ...
_MAX_ACCEL_MPS2 = 2.5
#: ... and a train in service accelerates and brakes at most this hard [m/s²] (the bounds of
#: an unseen slow-down or restart)
_SERVICE_ACCEL_MPS2 = 1.5
#: ... beyond this margin [m/s] (measurement noise, the first events)
_SPEED_MARGIN_MPS = 1.0
#: Slopes are taken only over intervals at least this long [s] (a passage garbled by a rail
#: feature gives events a few µs apart)
_MIN_SLOPE_DT_S = 0.05
#: An event this close to the anchor in the same direction is a duplicate of its passage [m]
#: (a crawl garbles a passage into several events within the probe span; a rail feature
#: this close to a joint is not told from it)
_DUPLICATE_M = 0.5
#: Speed below which a train counts as standing at the start of a run [m/s]
_AT_REST_MPS = 0.05
#: Bound of the speed where none was measured since a start at an unknown speed [m/s]:
#: twice the short-stator range of use (100 km/h, design.md §4), a bound and no estimate
_SPEED_BOUND_MPS = 200.0 / 3.6

#: rail features that look like joints, per metre of one side: the line's default
#: ``shortstator.spurious_features_per_km`` [1/m]
_SPURIOUS_PER_M = shortstator_line_default("spurious_features_per_km") / 1000.0

# interval kinds
REGULAR, STOP, FIRST = 0, 1, 2

# st: the running state of one point
_T, _V, _A = 0, 1, 2  # last event: time [s], valid speed [m/s] (NaN: none), accel from the left
_ANCHOR = 3  # probe-1 position of the anchor (last trusted joint) [m]
_SINCE, _VAR = 4, 5  # dead-reckoned distance since the anchor [m] and its variance [m²]
_LO, _HI = 6, 7  # hard kinematic bounds of that distance [m]
_STOP = 8  # where (relative to the anchor) the train last stood since the anchor; NaN: no stop
_SLO = 9  # least distance since the anchor if the train slowed or stood unseen [m]
_ODO = 10  # odometer: every interval summed [m]
_LOCKED, _UNMATCHED = 11, 12  # map: locked on the map; consecutive unmatched events
_LAST_J, _LAST_DIR = 13, 14  # anchor joint (map index; snap: 0) and travel direction there
_N = 15  # events seen
_P_T, _P_V, _P_OK = 16, 17, 18  # last event (time, raw speed) and 1 when its pre-state is saved
_SHI = 19  # most distance since the anchor under the same assumption [m]
_DIP = 20  # 1: an interval since the anchor shows a slow-down (Interval.dip); 0.5: braking
_MATCHED, _P_M = 21, 22  # 1 when the event just decided / the last event was matched
_A0 = 23  # acceleration from the left one event earlier [m/s²]
_NREL = 24  # map: buffered events since the last interval the odometer cannot be trusted over
_RELIABLE = 25  # 1 when the interval just integrated is one the odometer can be trusted over
_P_SCORE = 26  # snap: score of the last event's match (NaN: not matched by a score)
#: events in a row with a measured (plausible) speed, the one being decided included: with
#: 3 or more, the slopes ``_A0`` and ``_A`` come from measured speeds, not from a speed
#: extrapolated over an event without one
_MEASURED = 27
_NST = 28
# amb (map): an open ambiguity
_AMB_ON, _AMB_LO, _AMB_HI, _AMB_N, _AMB_T = 0, 1, 2, 3, 4
_AMB_SP = 5  # σ [m] of the last event's match when a rail feature explained it as well; 0: no
_NAMB = 6
# unc (snap): the position's uncertainty from ambiguous decisions since the start
_UNC_ON, _UNC_LO, _UNC_HI, _UNC_T, _UNC_N = 0, 1, 2, 3, 4
# ... and from a first joint dead-reckoned from rest: its variance [m²] (0: none) and time [s]
_UNC_DR_VAR, _UNC_DR_T = 5, 6
_NUNC = 7
#: a position that is dead-reckoned, not snapped to a joint (the first joint, a spurious
#: event), with a larger standard deviation [m] is flagged (3σ ≈ 1 m)
_DEAD_RECKONED_SD_M = 0.3
_NO_ALTERNATIVES = np.zeros(0)
_NO_ALTERNATIVES.setflags(write=False)
#: an interval with a larger standard deviation [m] or slow-down range [m] breaks the
#: odometer's relative accuracy (a stop, a crawl with an unseen slow-down)
_UNRELIABLE_SD_M, _UNRELIABLE_SLOW_M = 1.0, 3.0


def _steady(a_before: float, a_after: float) -> bool:
    """Whether two successive slopes [m/s²] are one steady acceleration (within 15 % of the
    later one, + 0.05 m/s²); ``False`` when either is unknown.

    Examples
    --------
    >>> _steady(-0.81, -0.80), _steady(-0.2, -0.8), _steady(math.nan, -0.8)
    (True, False, False)
    """
    return (
        math.isfinite(a_before)
        and math.isfinite(a_after)
        and abs(a_before - a_after) <= 0.15 * abs(a_after) + 0.05
    )


def _two_line(dt: float, v1: float, a1: float, v2: float, a2: float) -> float | None:
    """Distance [m] under the two-line speed profile (module docstring), or ``None`` when the
    lines do not meet inside the interval (inconsistent slopes)."""
    ta = -v1 / a1 if a1 * v1 < 0 else math.inf  # L₁ reaches zero
    tb = dt - v2 / a2 if a2 * v2 > 0 else -math.inf  # L₂ leaves zero
    if ta <= tb and ta <= dt and tb >= 0:
        # braking to a standstill, standing, starting (either direction)
        return math.copysign(v1 * v1 / (2 * abs(a1)), v1) + math.copysign(
            v2 * v2 / (2 * abs(a2)), v2
        )
    if a1 == a2:
        return None
    tau = (v2 - a2 * dt - v1) / (a1 - a2)
    if not 0.0 <= tau <= dt:
        return None
    vm = v1 + a1 * tau
    return 0.5 * (v1 + vm) * tau + 0.5 * (vm + v2) * (dt - tau)


def kinematic_bounds(v1: float, v2: float, dt: float, a_max: float) -> tuple[float, float]:
    """Least and most distance [m] (signed by travel) from speed ``v1`` to ``v2`` in ``dt``
    with ``|acceleration| ≤ a_max``: through the lowest (possibly a stop) or the highest
    speed reachable in between.

    Examples
    --------
    >>> [round(d, 3) for d in kinematic_bounds(5.0, 5.0, 0.2, 2.5)]
    [0.975, 1.025]
    """
    if not (math.isfinite(v1) and math.isfinite(v2)) or dt <= 0:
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


def _joint_nll(
    q2: float, slow_penalty: float, by_slow: bool, sigma_m: float, slow_width_m: float
) -> tuple[float, float, str]:
    """−2 ln of the density [1/m] of a matched event's dead-reckoned position if the event
    is the joint (to weigh against a rail feature's ``−2 ln spurious_per_m``), the spread
    [m] it implies and a note for the flags.

    Where the dead reckoning explains the match the density is a normal of σ about the
    joint: ``q² + 2 ln(σ√2π)``. Where only an unseen slow-down explains it (``by_slow``:
    the miss beyond ``√slow_penalty`` σ), the joint may be anywhere in the slow-down range,
    so the density is that range's prior ``exp(−slow_penalty/2)`` spread over its width
    (at least σ√2π): ``slow_penalty + 2 ln(width)`` — a normal of the small σ would make a
    match many σ away look as sure as one at the prediction.

    Examples
    --------
    >>> round(_joint_nll(1.0, 7.0, False, 0.1, 1.0)[0], 2)
    -1.77
    >>> nll, spread, note = _joint_nll(46.0, 7.0, True, 0.09, 1.0)
    >>> round(nll, 2), round(spread, 2), note
    (7.0, 0.33, 'slow-down range 1.00 m')
    """
    normal_m = sigma_m * math.sqrt(2 * math.pi)
    if by_slow:
        width_m = max(slow_width_m, normal_m)
        nll = slow_penalty + 2 * math.log(width_m)
        return nll, max(sigma_m, width_m / 3), f"slow-down range {width_m:.2f} m"
    return q2 + 2 * math.log(normal_m), sigma_m, f"gate σ {sigma_m:.2f} m"


class Interval(NamedTuple):
    """One inter-joint interval as :func:`interval_distance` estimates it (signed by travel)."""

    #: estimated distance [m]
    distance_m: float
    #: its variance [m²]
    var_m2: float
    #: hard kinematic bounds [m] (``|acceleration| ≤ accel_max_mps2``)
    lo_m: float
    hi_m: float
    #: ``REGULAR``, ``STOP`` or ``FIRST``
    kind: int
    #: where the train stood, from the first event, as early as plausible (the joints after
    #: it are counted from there) [m] (NaN: no stop in the model)
    stop_m: float
    #: acceleration at the second event from this interval alone (its chord; NaN: unknown,
    #: e.g. after a stop) [m/s²]
    accel_end_mps2: float
    #: range of the distance if the train slowed down or stood where no joint saw it [m]
    slow_lo_m: float
    slow_hi_m: float
    #: the speed dipped in between (the slope across is below the slopes either side): the
    #: train slowed or stood unseen, and the slow-down range is the estimate
    dip: bool = False


def _first_unseen(
    dt: float,
    v1: float,
    v2: float,
    a2: float,
    accel_max_mps2: float,
    accel_service_mps2: float,
) -> Interval:
    """The first interval, from the start of the run to the first joint event, when the
    speed in it was not seen: from rest (``v1`` = 0) or unknown (``v1`` NaN).

    No joint saw the train before the first event, so neither when it left nor how hard
    it accelerated is known: a station dwell, then a departure, puts the first joint as
    near as ``u²/2a`` (``u = |v2|``, ``a`` the service acceleration, or the least rate that
    reaches ``u`` in ``dt``); a departure at once, or (speed unknown) a train already
    moving at ``u``, puts it as far as ``u·dt − u²/2a`` (from rest) or ``u·dt``. The
    estimate is the middle of that range and its standard deviation a quarter of it (the
    ends 2σ away); the hard bounds are those of ``accel_max_mps2``. A speed unknown at the
    start allows the train to have braked into the first joint too (the hard upper bound).

    From rest, one event later the slope after the first event ``a₂`` places the
    departure when it still accelerated there: stood until ``tb = dt − u/a₂``, then
    accelerated at ``a₂`` — every profile with one change of acceleration that reaches
    ``v₂`` at ``a₂`` lies between that (``u²/2a₂``) and the constant rate ``u/dt`` from the
    start (the trapezoid), the other end 2σ away.
    """
    nan = math.nan
    u = abs(v2)
    sgn = 1.0 if v2 >= 0 else -1.0
    trap = 0.5 * u * dt
    # (the distance-proportional part of every interval's variance, as interval_distance)
    base_var = (0.01 + 0.002 * trap) ** 2
    if math.isfinite(v1):  # from rest
        lo, hi = kinematic_bounds(0.0, v2, dt, accel_max_mps2)
        if math.isfinite(a2) and a2 * v2 > 0.05 * u:
            tb = dt - v2 / a2
            if tb >= 0:
                d = u * u / (2 * abs(a2))
                var = base_var + ((trap - d) / 2) ** 2
                return Interval(sgn * d, var, lo, hi, FIRST, nan, nan, sgn * d, sgn * d)
            # the only profile with one change: the constant rate u/dt from the start
            chord = v2 / dt
            return Interval(sgn * trap, base_var, lo, hi, FIRST, nan, chord, sgn * trap, sgn * trap)
        a = min(max(accel_service_mps2, u / dt), accel_max_mps2)
        near = u * u / (2 * a)
        far = u * dt - near
        if far < near:  # faster than the hardest acceleration from rest allows
            near = far = trap
        chord = v2 / dt
    else:  # speed unknown: from rest, or moving at up to u all along
        a = accel_service_mps2
        near = u * u / (2 * a) if u <= a * dt else u * dt - 0.5 * a * dt * dt
        far = u * dt
        a_hard = accel_max_mps2
        lo_h = u * u / (2 * a_hard) if u <= a_hard * dt else u * dt - 0.5 * a_hard * dt * dt
        hi_h = u * dt + 0.5 * a_hard * dt * dt
        lo, hi = (lo_h, hi_h) if sgn > 0 else (-hi_h, -lo_h)
        chord = nan
        base_var = (0.01 + 0.002 * 0.5 * (near + far)) ** 2
    d = 0.5 * (near + far)
    var = base_var + ((far - near) / 4) ** 2
    return Interval(sgn * d, var, lo, hi, FIRST, nan, chord, sgn * d, sgn * d)


def interval_distance(
    dt: float,
    v1: float,
    a1: float,
    v2: float,
    a2: float = math.nan,
    *,
    first: bool = False,
    a0: float = math.nan,
    accel_nominal_mps2: float = positioning_default("accel_nominal_mps2"),
    accel_max_mps2: float = _MAX_ACCEL_MPS2,
    accel_service_mps2: float = _SERVICE_ACCEL_MPS2,
) -> Interval:
    """Distance travelled between two joint events, with its uncertainty (module docstring).

    Parameters
    ----------
    dt
        Time between the events [s].
    v1, v2
        Speed at the first and second event [m/s] (signed).
    a1
        Acceleration just before the first event [m/s²] (NaN: unknown).
    a2
        Acceleration just after the second event [m/s²] (NaN: not yet known, the causal
        estimate).
    first
        The interval starts at the beginning of the run, not at a joint.
    a0
        Acceleration one interval earlier [m/s²] (NaN: unknown): when it agrees with ``a1``
        the train was braking steadily and ``a1`` is its rate; else braking may have begun
        inside the last interval, whose slope then understates the rate.
    accel_nominal_mps2
        Acceleration assumed for a restart after a stop when not measured [m/s²].
    accel_max_mps2
        Largest acceleration of the train [m/s²] (hard bounds).
    accel_service_mps2
        Largest acceleration in service [m/s²]: bounds an unseen slow-down or restart.

    Returns
    -------
    Interval

    Examples
    --------
    >>> # braking at 1 m/s² from 3 m/s, 2 s standing, starting at 1 m/s² to 2 m/s
    >>> iv = interval_distance(7.0, 3.0, -1.0, 2.0, 1.0)
    >>> round(iv.distance_m, 6), iv.kind == STOP
    (6.5, True)
    >>> # where it stood, as early as braking at up to 1.5 m/s² allows (4.5 m at 1 m/s²)
    >>> round(iv.stop_m, 6)
    3.0
    >>> # cruising at 5 m/s, then braking at 1 m/s² from 2 s into the interval
    >>> round(interval_distance(4.0, 5.0, 0.0, 3.0, -1.0).distance_m, 6)
    18.0
    """
    nan = math.nan
    if dt <= 0:
        return Interval(0.0, 0.0, 0.0, 0.0, REGULAR, nan, nan, 0.0, 0.0)
    trap = 0.5 * (v1 + v2) * dt
    lo, hi = kinematic_bounds(v1, v2, dt, accel_max_mps2)
    # slowing down (or standing) unseen only ever shortens the way, at most as much as
    # service braking and acceleration allow
    slo, shi = kinematic_bounds(v1, v2, dt, accel_service_mps2)
    if v1 * v2 >= 0:
        slo, shi = (min(slo, trap), trap) if trap >= 0 else (trap, max(shi, trap))
    chord = (v2 - v1) / dt
    base_var = (0.01 + 0.002 * abs(trap)) ** 2
    if first:
        if math.isfinite(v1) and abs(v1) >= _AT_REST_MPS:
            var = base_var + (0.1 * dt * dt / 6) ** 2
            return Interval(trap, var, lo, hi, FIRST, nan, chord, trap, trap)
        return _first_unseen(dt, v1, v2, a2, accel_max_mps2, accel_service_mps2)
    if math.isfinite(a1) and a1 * v1 < 0 and (v1 + a1 * dt) * v1 < 0:
        # braking at the first event, and the braking line reaches zero before the second:
        # a stop (then a restart in either direction)
        # a₁ is a slope over the last interval: braking may have been harder at its end, so
        # the braking distance lies between the service rate's and a₁'s; the estimate takes
        # at least the nominal rate
        steady = _steady(a0, a1)
        a_b = abs(a1) if steady else max(abs(a1), accel_nominal_mps2)
        ta = abs(v1) / a_b
        b = math.copysign(v1 * v1 / (2 * a_b), v1)
        b_hi = math.copysign(v1 * v1 / (2 * abs(a1)), v1)
        a_fast = 1.2 * abs(a1) if steady else max(abs(a1), accel_service_mps2)
        b_lo = math.copysign(v1 * v1 / (2 * a_fast), v1)
        b_var = ((b_hi - b_lo) / 4) ** 2 + (0.05 * b) ** 2
        # the restart: at an assumed acceleration, at least what reaches v₂ in the time left
        a_lo = abs(v2) / max(dt - ta, 1e-3)
        a_c = max(accel_nominal_mps2, a_lo)
        # (the next interval is judged against the assumed rate, also once it is measured:
        # measured, it is that interval's own slope)
        a_end = math.copysign(a_c, v2) if v2 != 0 else nan
        r_lo = math.copysign(v2 * v2 / (2 * max(accel_service_mps2, a_lo)), v2)
        r_hi = math.copysign(v2 * v2 / (2 * min(max(a_lo, 0.2), accel_max_mps2)), v2)
        r_var = ((r_hi - r_lo) / 4) ** 2
        if math.isfinite(a2) and a2 * v2 > 0:
            # one event later: the slope after the second event measures the restart's rate
            # — an average if the acceleration ended in that interval, so a lower bound of
            # the rate: it narrows the assumed range, it does not leave it
            a_c = max(abs(a2), a_lo)
            r_var = ((r_hi - r_lo) / 6) ** 2
        r_c = math.copysign(v2 * v2 / (2 * a_c), v2)
        r_c = min(max(r_c, min(r_lo, r_hi)), max(r_lo, r_hi))
        var = base_var + b_var + r_var
        stands = ta <= dt - abs(v2) / a_c
        # ... or it started at once, accelerated hard and cruised at v₂ (a₁ is a lower bound
        # of the braking rate, so the stop may have come earlier)
        t_run = max(dt - abs(v1) / accel_max_mps2, 0.0)
        r_cruise = math.copysign(max(abs(v2) * t_run - v2 * v2 / (2 * accel_max_mps2), 0.0), v2)
        ends = (b_lo + r_lo, b_lo + r_hi, b_hi + r_lo, b_hi + r_hi, b_lo + r_cruise)
        # where it stood, for ranking the joints after it: as early as it can have been
        stop = b_lo if stands else nan
        return Interval(b + r_c, var, lo, hi, STOP, stop, a_end, min(ends), max(ends))
    if math.isfinite(a1) and math.isfinite(a2):
        var = base_var + (0.05 * dt * dt / 8) ** 2
        u = math.copysign(1.0, v2)  # in the direction of travel:
        if (
            v1 * v2 > 0
            and u * chord < min(u * a1, u * a2) - 0.05
            and u * a2 > 0.05
            and abs(slo - shi) > 0
        ):
            # cruise (or braking), slowing down further, speeding up again (faster at the
            # end): three phases the end speeds cannot place; anything in the slow range
            var = base_var + ((shi - slo) / 4) ** 2
            return Interval(0.5 * (slo + shi), var, lo, hi, REGULAR, nan, chord, slo, shi, True)
        # a kink inside this interval: the chord is an average of the slopes either side
        if min(a1, a2) <= chord <= max(a1, a2) and abs(a2 - a1) > 0.05:
            d2 = _two_line(dt, v1, a1, v2, a2)
            if d2 is not None:
                return Interval(d2, var, lo, hi, REGULAR, nan, chord, slo, shi)
        # the slopes either side do not bracket this one: two changes or more inside
        mismatch = max(abs(a1 - chord), abs(a2 - chord))
        var = base_var + (mismatch * dt * dt / 6) ** 2
        return Interval(trap, var, lo, hi, REGULAR, nan, chord, slo, shi)
    mismatch = abs(a1 - chord) if math.isfinite(a1) else 0.1
    var = base_var + (mismatch * dt * dt / 4) ** 2
    return Interval(trap, var, lo, hi, REGULAR, nan, chord, slo, shi)


class _DeadReckoner(Stage):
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
        if not 0.1 <= accel_nominal_mps2 <= _MAX_ACCEL_MPS2:
            raise InputError(f"{accel_nominal_mps2=} must lie in [0.1, {_MAX_ACCEL_MPS2}] m/s²")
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
        st = np.zeros(_NST)
        st[_T] = self.t0_s
        st[_V] = np.nan
        st[_A] = np.nan
        st[_A0] = np.nan
        x0 = np.nan if self.initial_position_m is None else self.initial_position_m
        st[_ANCHOR] = x0 - self.offset_m
        st[_STOP] = np.nan
        st[_LAST_J] = -1
        st[_P_SCORE] = np.nan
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
        v_last = float(st[_V])
        if (
            math.isfinite(v)
            and math.isfinite(v_last)
            and st[_N] > 0
            and abs(v - v_last) > _MAX_ACCEL_MPS2 * (t - float(st[_T])) + _SPEED_MARGIN_MPS
        ):
            return math.nan
        return float(v)

    def _interval(
        self, st: np.ndarray, t: float, v_raw: float, a2: float
    ) -> tuple[float, float, Interval]:
        """(this event's plausible speed or NaN, the speed used, :func:`interval_distance`
        since the last event)."""
        first = st[_N] == 0
        v = self._plausible(st, t, v_raw)
        self._speed_missing = not math.isfinite(v)
        # (Python floats: numpy scalar arithmetic is several times slower)
        v_last, a_last, t_last = float(st[_V]), float(st[_A]), float(st[_T])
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
            a0=float(st[_A0]),
            accel_nominal_mps2=self.accel_nominal_mps2,
        )
        return v, vk, res

    def _right_accel(self, st: np.ndarray, t: float, v_raw: float) -> float:
        """Slope of the interval from the last event to this one [m/s²] when it is a plain
        one (the acceleration just after the last event); NaN otherwise."""
        if st[_N] == 0 or not math.isfinite(st[_V]) or t - st[_T] < _MIN_SLOPE_DT_S:
            return math.nan
        v, _, iv = self._interval(st, t, v_raw, math.nan)
        if not math.isfinite(v) or iv.kind != REGULAR or v * st[_V] <= 0:
            return math.nan
        return float((v - st[_V]) / (t - st[_T]))

    def _step(self, t: float, v_raw: float, a2: float) -> tuple[float, int]:
        """Integrate one event, decide which joint it is; returns (position, map joint)."""
        st = self._state["st"]
        st[_MATCHED] = 0.0
        self._t_now = t  # (for the subclasses' decision: set before every use)
        self._event_flag = ""
        self._last_score = math.nan
        self._own_dead_reckoned = False
        a_start = float(st[_A]) if st[_N] else math.nan
        v, vk, iv = self._interval(st, t, v_raw, a2)
        st[_MEASURED] = 0.0 if self._speed_missing else st[_MEASURED] + 1.0
        # the acceleration at this event for the next interval (kept over a garbled passage's
        # events a few µs apart)
        if iv.kind != REGULAR or t - (st[_T] if st[_N] else self.t0_s) >= _MIN_SLOPE_DT_S:
            st[_A0] = st[_A]
            st[_A] = iv.accel_end_mps2
        if math.isfinite(iv.stop_m):
            st[_STOP] = st[_SINCE] + iv.stop_m
        st[_SINCE] += iv.distance_m
        st[_VAR] += iv.var_m2
        st[_LO] += iv.lo_m
        st[_HI] += iv.hi_m
        st[_SLO] += iv.slow_lo_m
        st[_SHI] += iv.slow_hi_m
        st[_RELIABLE] = float(
            iv.var_m2 <= _UNRELIABLE_SD_M**2 and iv.slow_hi_m - iv.slow_lo_m <= _UNRELIABLE_SLOW_M
        )
        if iv.dip:
            st[_DIP] = 1.0
        elif iv.kind == REGULAR and math.isfinite(a_start) and a_start * vk < 0:
            # it was braking at the interval's start: slowing down (to a stop) is no surprise
            st[_DIP] = max(st[_DIP], 0.5)
        st[_ODO] += iv.distance_m
        direction = 1.0 if vk > 0 else -1.0 if vk < 0 else st[_LAST_DIR]
        if (
            iv.kind != FIRST
            and abs(st[_SINCE]) <= _DUPLICATE_M
            and direction == st[_LAST_DIR]
            and st[_LAST_J] >= 0
        ):
            # a passage at a crawl garbled into several events: the anchor's joint again
            self._decide_sd = math.sqrt(float(st[_VAR]))
            pos, mj = st[_ANCHOR] + st[_SINCE] + self.offset_m, self._duplicate_id(st)
            st[_MATCHED] = 1.0
        else:
            self._decide_sd = math.sqrt(float(st[_VAR]))
            pos, mj = self._decide(st, direction, iv.kind == FIRST)
        st[_T] = t
        if math.isfinite(v):
            st[_V] = v
        st[_N] += 1
        return pos, mj

    def _anchor_at(self, st: np.ndarray, x: float, j: float, direction: float) -> None:
        """Make ``x`` the anchor (a trusted joint)."""
        st[_ANCHOR] = x
        for k in (_SINCE, _VAR, _LO, _HI, _SLO, _SHI, _DIP, _UNMATCHED):
            st[k] = 0.0
        st[_STOP] = np.nan
        st[_LAST_J] = j
        st[_LAST_DIR] = direction
        st[_MATCHED] = 1.0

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
        train slowed or stood where no joint saw it (:data:`_SLO`, :data:`_SHI`), which is
        as unlikely as a ``√slow_penalty``-σ miss (less after braking, none after a dip).
        The best is accepted within ``max(3σ, gate_floor)``, or when slowing down explains
        it and it skips no joint.
        """
        if len(cand) == 0 or self._force_spurious:  # (:meth:`_relook`: taken for a feature)
            return -1
        # plain floats over a handful of candidates (numpy costs ~1 µs per operation on
        # arrays this small), in the order of operations of the array expressions: the
        # same bits
        anchor = float(st[_ANCHOR])
        pred = anchor + float(st[_SINCE])
        sigma = max(math.sqrt(st[_VAR]), gate_floor / 3)
        f_lo = anchor + float(st[_LO]) - gate_floor
        f_hi = anchor + float(st[_HI]) + gate_floor
        widen = self._slow_widen_m(gate_floor, float(st[_VAR]))
        s_lo = anchor + float(st[_SLO]) - widen
        s_hi = anchor + float(st[_SHI]) + widen
        cl = cand if isinstance(cand, list) else cand.tolist()
        feasible = [f_lo <= c <= f_hi for c in cl]
        if not any(feasible):
            return -1
        miss = [abs(c - pred) for c in cl]
        slow = [s_lo <= c <= s_hi for c in cl]
        dip = float(st[_DIP])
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
                joint, self._match_sigma, self._match_note = _joint_nll(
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
        before it (:func:`_steady`), both from measured speeds (an event without one follows
        the last slope: steady by construction, not by evidence).

        Braking at the interval's start makes the slow-down cheap for the decision among
        joints (a braking train may brake harder, or stop); but when the end speeds are
        what that braking predicts, they show no harder braking, and against a rail feature
        where the dead reckoning puts the event the slow-down costs its full prior.
        Otherwise a rail feature 8.42 m after a joint while braking steadily at 0.80 m/s²
        (dead reckoning 8.38 ± 0.04 m) can be taken for the 6 m panel after an unseen
        harder braking: 2.4 m off and ``ok``.
        """
        anchor = float(st[_ANCHOR])
        if (
            by_slow
            and anchor + float(st[_SLO]) <= chosen_m <= anchor + float(st[_SHI])
            and st[_DIP] != 1.0
            and st[_MEASURED] >= 3.0
            and _steady(float(st[_A0]), float(st[_A]))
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
        if math.isfinite(st[_STOP]):
            return float(st[_ANCHOR] + st[_STOP])
        if direction != st[_LAST_DIR] and st[_LAST_DIR] != 0.0:
            return float(st[_ANCHOR] + 1e-3 * st[_LAST_DIR])
        return float(st[_ANCHOR])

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
        """Map joint of an event within :data:`_DUPLICATE_M` after the anchor in the same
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
        flag, anchor_first = self._event_flag, float(self._state["st"][_ANCHOR])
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
        st[_P_T], st[_P_V], st[_P_OK] = t, v, 1.0
        pos2, mj2 = self._step(t, v, math.nan)
        score = self._last_score
        if st[_MATCHED] == 1.0 and score < score_prev:
            st[_P_SCORE] = score
            note = f"the joint event at t={t_prev:.3f} s re-read as a rail feature"
            if score_prev - score < self.ambiguity_margin:
                mj2, more = self._close_call(anchor_first, float(st[_ANCHOR]), mj2)
                note += more
            own = self._event_flag.removeprefix("degraded: ")
            self._event_flag = f"degraded: {own}; {note}" if own else f"degraded: {note}"
            return pos2, mj2
        rival = st[_MATCHED] == 1.0 and score - score_prev < self.ambiguity_margin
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
            has_prev, t_prev, v_prev = st[_P_OK] == 1.0, float(st[_P_T]), float(st[_P_V])
            if has_prev:
                a2 = self._right_accel(st, t[k], v[k])
                if math.isfinite(a2):
                    # the previous event again, now that the acceleration after it is known
                    # (a joint it found stays found: the revision may move it, not drop it)
                    tp, vp, was = st[_P_T], st[_P_V], st[_P_M]
                    keep = self._kept_over_revision()
                    self._restore()
                    self._step(tp, vp, a2)
                    if st[_MATCHED] == 0.0 and was == 1.0:
                        self._restore()
                        self._step(tp, vp, math.nan)
                    self._keep_over_revision(keep)
                    st[_P_SCORE] = self._last_score
            # the state before the previous event (the saved one is replaced, not changed)
            pre_prev = (
                {key: self._state["pre." + key] for key in self._revisable}
                if self.relook_previous and has_prev
                else None
            )
            # (after a revision, the last decision is the previous event's)
            matched = st[_MATCHED] if math.isfinite(a2) else st[_P_M]
            prev = (t_prev, v_prev, a2, float(st[_P_SCORE]), matched == 1.0)
            self._save()
            st = self._state["st"]
            st[_P_T], st[_P_V], st[_P_OK] = t[k], v[k], 1.0
            pos[k], mj[k] = self._step(float(t[k]), float(v[k]), math.nan)
            st[_P_SCORE] = self._last_score
            if pre_prev is not None and st[_MATCHED] == 0.0 and prev[4] and math.isfinite(prev[3]):
                pos[k], mj[k] = self._relook(
                    pre_prev, prev, float(t[k]), float(v[k]), pos[k], int(mj[k])
                )
                st = self._state["st"]
            st[_P_M] = st[_MATCHED]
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


class SnapPositioner(_DeadReckoner):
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
        spurious_per_m: float = _SPURIOUS_PER_M,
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
        sd = math.sqrt(float(st[_VAR]))
        if sd > _DEAD_RECKONED_SD_M:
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
            x = st[_ANCHOR] + st[_SINCE]
            self._dead_reckoned(st)
            v0 = self.initial_speed_mps
            if (v0 is None or abs(v0) < _AT_REST_MPS) and float(st[_VAR]) > _DEAD_RECKONED_SD_M**2:
                # from rest or at an unknown speed: where the train started and how it
                # accelerated is not seen, and every joint snapped from this anchor carries
                # its error (no panel length tells): flagged from here on, until a reset.
                # One event later the revision re-decides this with the slope after it and
                # an honest σ (:func:`interval_distance`), which clears it when it is exact
                unc = self._state["unc"]
                unc[_UNC_DR_VAR], unc[_UNC_DR_T] = float(st[_VAR]), self._t_now
            self._anchor_at(st, x, 0.0, direction)
            self._remember(x)
            return x + self.offset_m, -1
        # plain floats over the few candidates (the order of operations of array
        # expressions: the same bits)
        known = [x for x in self._state["seen"].tolist() if math.isfinite(x)]
        anchor = float(st[_ANCHOR])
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
        if direction == st[_LAST_DIR]:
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
                off = float(st[_ANCHOR] + st[_SINCE]) - x
                self._event_flag = (
                    f"degraded: a joint or a rail feature ({self._match_note}); "
                    f"position may be off by {off:+.1f} m"
                )
            if len(self._alternatives):
                self._widen(x)
            self._anchor_at(st, x, 0.0, direction)
            self._remember(x)
            return x + self.offset_m, -1
        x = st[_ANCHOR] + st[_SINCE]
        self._dead_reckoned(st)
        shortest = st[_SLO] if st[_SINCE] >= 0 else -st[_SHI]
        if abs(st[_SINCE]) > self._d_max and shortest > self._d_max:
            # longer than any panel sum: a non-standard panel; trust the integral
            self._anchor_at(st, x, 0.0, direction)
            self._remember(x)
        return x + self.offset_m, -1  # else spurious: dead-reckoned, anchor kept


class MapMatcher(_DeadReckoner):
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
        spurious_per_m: float = _SPURIOUS_PER_M,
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
        self._state["st"][_LOCKED] = 0.0 if self.initial_position_m is None else 1.0
        self._state["buf"] = np.full(self.buffer_events, np.nan)  # odometer at events
        self._state["n_buf"] = np.zeros(1, dtype=np.int64)
        # an open ambiguity: [1 while open, least and most alternative shift (map joints),
        # events since it arose, its time [s], σ of a match a rail feature may have made]
        self._state["amb"] = np.zeros(_NAMB)

    def _joint_id(self, st: np.ndarray) -> int:
        if self._state["amb"][_AMB_ON]:
            return -1  # withheld: another joint is as likely (position_status says)
        return int(self._ids[int(st[_LAST_J])]) if st[_LAST_J] >= 0 and st[_LOCKED] else -1

    def _duplicate_id(self, st: np.ndarray) -> int:
        """The anchor's id when the dead reckoning puts this second event surely within
        :data:`_DUPLICATE_M` of the anchor (within 3σ, σ at least the gate floor's third);
        else withheld and flagged: a bump just beyond that is a rail feature next to the
        joint (holdout reverse/missed-spurious/70-100/seed101: 0.50 m after joint 26 at
        80 km/h, named joint 26), and 0.5 m is also where an event stops counting as the
        joint's (:func:`~maglev_spd.evaluation.shortstator.match_events`)."""
        since = abs(float(st[_SINCE]))
        floor = min(self.gate_m + self.gate_fraction * since, self._gate_max)
        sd = max(math.sqrt(float(st[_VAR])), floor / 3)
        mj = self._joint_id(st)
        if since + 3 * sd <= _DUPLICATE_M or mj < 0:
            return mj
        if self._may_have_reversed(st):
            # no speed, and not surely the anchor's passage again: "standing at the anchor"
            # is the dead reckoning's guess; the train may have come back over it and gone
            # on (fresh shuttle/fault2/10-40/seed202: 5 s without speed, back two joints,
            # the next one named 24 m off, "ok")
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
            and st[_LAST_J] >= 0
            and abs(st[_V]) <= _SERVICE_ACCEL_MPS2 * (self._t_now - st[_T])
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
        n = int(min(st[_NREL], self._state["n_buf"][0], self.buffer_events))
        j0 = int(st[_LAST_J]) if st[_LAST_J] >= 0 else self._nearest(st[_ANCHOR])
        if n - int(self._alignments(st, j0, 0, 0, n)[2][0]) < self.slip_margin:
            return  # the current alignment explains too many for another to beat it
        ks, shifts, score = self._alignments(st, j0, -self.slip_joints, self.slip_joints, n)
        cur = int(score[ks == j0][0])
        best = int(np.argmax(score))
        if score[best] - cur >= self.slip_margin:
            st[_ANCHOR] += shifts[best]
            st[_LAST_J] = float(ks[best]) if st[_LAST_J] >= 0 else -1.0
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
        base = st[_ANCHOR] + st[_SINCE] - st[_ODO]  # map position = base + odometer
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
        n = int(min(amb[_AMB_N], st[_NREL], self._state["n_buf"][0], self.buffer_events))
        if n < 2 or st[_LAST_J] < 0:
            return
        j0 = int(st[_LAST_J])
        lo, hi = int(amb[_AMB_LO]), int(amb[_AMB_HI])
        if min(j0 + hi, len(self._jp) - 1) - max(j0 + lo, 0) < 1:
            amb[_AMB_ON] = 0.0
            return
        # every nearby alignment competes, not only the ambiguous ones: the truth may lie
        # outside the range (a doubtful speed's unseen reversal took the train back, and
        # it had gone on: fresh stop-and-go/fault2/10-40/seed200 resolved to +1 on two
        # events that +2, the truth, also explained, and named 3 joints 12 m off, "ok")
        ks, shifts, score = self._alignments(st, j0, -self.slip_joints, self.slip_joints, n)
        best = int(np.argmax(score))
        others = np.delete(score, best)
        if lo <= ks[best] - j0 <= hi and score[best] - int(others.max()) >= self.resolve_margin:
            st[_ANCHOR] += shifts[best]
            st[_LAST_J] = float(ks[best])
            amb[_AMB_ON] = 0.0

    def _decide(self, st: np.ndarray, direction: float, first: bool) -> tuple[float, int]:
        buf = self._state["buf"]
        nb = int(self._state["n_buf"][0])
        if nb >= self.buffer_events:
            buf[:-1] = buf[1:]
            buf[-1] = st[_ODO]
        else:
            buf[nb] = st[_ODO]
        self._state["n_buf"][0] = nb + 1
        st[_NREL] = st[_NREL] + 1.0 if st[_RELIABLE] == 1.0 else 1.0
        amb = self._state["amb"]
        sp_prev, amb[_AMB_SP] = float(amb[_AMB_SP]), 0.0
        if amb[_AMB_ON]:
            amb[_AMB_N] += 1.0
            if st[_LOCKED] == 1.0:
                self._resolve(st)
        if st[_LOCKED] == 1.0 and st[_NREL] >= self.slip_events:
            self._check_alignment(st)
        if self._speed_unknown:
            # no speed since a start at an unknown speed: where the train is, the dead
            # reckoning cannot say; the map's panel pattern will (acquire afresh)
            st[_LOCKED] = 0.0
            st[_UNMATCHED] = 0.0
            amb[_AMB_ON] = 0.0
            self._state["n_buf"][0] = 0
            buf[:] = np.nan
            self._event_flag = (
                "degraded: position unknown (no speed measured since a start at an unknown "
                "speed); acquiring on the joint map"
            )
            return math.nan, -1
        if st[_LOCKED] == 0.0:
            off = self._acquire()
            if off is None:
                # no alignment explains the buffered events yet: no position, and the
                # event says so (a NaN position must not read "ok")
                self._event_flag = "degraded: position unknown, acquiring on the joint map"
                return math.nan, -1
            st[_LOCKED] = 1.0
            st[_ANCHOR] = off + st[_ODO] - st[_SINCE]  # anchor + since = off + odometer
            st[_LAST_J] = -1
            # the alignment places this event: nothing since the run's start widens it
            st[_VAR] = 0.0
            st[_LO] = st[_HI] = st[_SLO] = st[_SHI] = st[_SINCE]
            st[_DIP] = 0.0
            amb[_AMB_ON] = 0.0
        pred = st[_ANCHOR] + st[_SINCE]
        floor = min(self.gate_m + self.gate_fraction * abs(st[_SINCE]), self._gate_max)
        reach = max(abs(st[_LO]), abs(st[_HI]), 3 * math.sqrt(st[_VAR])) + self._gate_max
        # (plain floats over the few joints in reach: numpy costs ~1 µs per operation on
        # arrays this small; bisect_left / _right are searchsorted's left / right)
        jp = self._jp_list
        a_i = bisect.bisect_left(jp, pred - reach)
        b_i = bisect.bisect_right(jp, pred + reach)
        a_i, b_i = max(a_i - 1, 0), min(b_i + 1, len(jp))
        # the anchor itself is not crossed twice in the same direction
        last_j = st[_LAST_J] if direction == st[_LAST_DIR] else math.nan
        idx = [i for i in range(a_i, b_i) if i != last_j]
        cand = [jp[i] for i in idx]
        # joints skipped since the last joint matched (none matched yet: nothing to count)
        rank = self._rank_list(st, cand, direction) if st[_LAST_J] >= 0 else [0.0] * len(cand)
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
        st[_UNMATCHED] += 1.0
        self._own_dead_reckoned = True
        if sp_prev > 0 and abs(st[_SINCE]) <= 3 * sp_prev:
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
        if st[_UNMATCHED] >= self.relock_after:
            # lost: re-acquire from the events since (odometer continuous)
            st[_LOCKED] = 0.0
            st[_UNMATCHED] = 0.0
            amb[_AMB_ON] = 0.0
            keep = int(min(self.relock_after, self.buffer_events))
            nb = int(min(self._state["n_buf"][0], self.buffer_events))
            buf[:keep] = buf[nb - keep : nb].copy()
            buf[keep:] = np.nan
            self._state["n_buf"][0] = keep
        sd = math.sqrt(float(st[_VAR]))
        if sd > _DEAD_RECKONED_SD_M and not self._event_flag:
            # no map joint here, and the dead reckoning from the last one is this
            # uncertain (a start from rest before the first joint matched, say)
            self._event_flag = (
                f"degraded: position dead-reckoned (σ {sd:.1f} m), no map joint matched"
            )
        return pred + self.offset_m, -1
