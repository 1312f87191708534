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

The distance of each inter-joint interval, its spread and its bounds come from
:mod:`~maglev_spd.shortstator.position_intervals`; the dead reckoning, revision and gating
shared by both stages from :mod:`~maglev_spd.shortstator.dead_reckoner`.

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
  slow-down explains, the slow-down's prior spread over its range (:func:`joint_nll`).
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
  among joints (``DeadReckoner._feature_test_penalty``).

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

from maglev_spd.shortstator.map_matcher import MapMatcher
from maglev_spd.shortstator.position_intervals import (
    FIRST,
    REGULAR,
    STOP,
    Interval,
    interval_distance,
    kinematic_bounds,
)
from maglev_spd.shortstator.snap_positioner import SnapPositioner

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
