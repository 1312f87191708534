"""Inter-joint intervals of the dead reckoning: the distance, its spread and its hard
bounds between two joint events (beyond paper B §1.2.3, which takes the trapezoid).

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

Examples
--------
>>> iv = interval_distance(1.2, 10.0, 0.0, 10.0)
>>> round(iv.distance_m, 6), iv.kind == REGULAR
(12.0, True)
"""

from __future__ import annotations

import math
from typing import NamedTuple

from maglev_spd.config import positioning_default

__all__ = [
    "AT_REST_MPS",
    "FIRST",
    "MAX_ACCEL_MPS2",
    "REGULAR",
    "SERVICE_ACCEL_MPS2",
    "STOP",
    "Interval",
    "interval_distance",
    "is_steady",
    "joint_nll",
    "kinematic_bounds",
]

#: A speed that changed faster than this since the last event is implausible [m/s²] ...
MAX_ACCEL_MPS2 = 2.5
#: ... and a train in service accelerates and brakes at most this hard [m/s²] (the bounds of
#: an unseen slow-down or restart)
SERVICE_ACCEL_MPS2 = 1.5
#: Speed below which a train counts as standing at the start of a run [m/s]
AT_REST_MPS = 0.05

# interval kinds
REGULAR, STOP, FIRST = 0, 1, 2


def is_steady(a_before: float, a_after: float) -> bool:
    """Whether two successive slopes [m/s²] are one steady acceleration (within 15 % of the
    later one, + 0.05 m/s²); ``False`` when either is unknown.

    Examples
    --------
    >>> is_steady(-0.81, -0.80), is_steady(-0.2, -0.8), is_steady(math.nan, -0.8)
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


def joint_nll(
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
    >>> round(joint_nll(1.0, 7.0, False, 0.1, 1.0)[0], 2)
    -1.77
    >>> nll, spread, note = joint_nll(46.0, 7.0, True, 0.09, 1.0)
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
    accel_max_mps2: float = MAX_ACCEL_MPS2,
    accel_service_mps2: float = SERVICE_ACCEL_MPS2,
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
        if math.isfinite(v1) and abs(v1) >= AT_REST_MPS:
            var = base_var + (0.1 * dt * dt / 6) ** 2
            return Interval(trap, var, lo, hi, FIRST, nan, chord, trap, trap)
        return _first_unseen(dt, v1, v2, a2, accel_max_mps2, accel_service_mps2)
    if math.isfinite(a1) and a1 * v1 < 0 and (v1 + a1 * dt) * v1 < 0:
        # braking at the first event, and the braking line reaches zero before the second:
        # a stop (then a restart in either direction)
        # a₁ is a slope over the last interval: braking may have been harder at its end, so
        # the braking distance lies between the service rate's and a₁'s; the estimate takes
        # at least the nominal rate
        steady = is_steady(a0, a1)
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
