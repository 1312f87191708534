"""Zero-delay masking of a distorted positioning sensor by voting (beyond paper A).

Three estimates of the phase referred to sensor 1 exist at every sample: sensor 1
(``r_1``), sensor 2 plus the calibrated offset (``r_2``), and a motion-model prediction
``r̂ = x + v`` of a constant-velocity track whose velocity may change by at most
``max_accel_mps2`` (a train cannot follow a sensor whose phase stalls). The track is fed
the output sensor while the two agree (gain ``alpha``; not their mean, which carries half
of the other one's stall under the tolerance), the lone healthy sensor
with a small gain ``alpha_lone`` (so a slowly stalling lone sensor drifts away from it),
and nothing while they disagree or the output coasts (it extrapolates). The output is the
*active* sensor's value while it is consistent, so its error is that of a healthy sensor
(no averaging delay, no filter lag):

- Two healthy sensors are consistent when they agree within the tolerance ``tol`` and with
  the prediction within ``gate_deg`` (so a common-mode EMI burst on both is coasted over).
  ``tol`` adapts to the measured disagreement noise of the two healthy sensors:
  ``tol = clip(k_sigma · σ_d, tol_min_deg, tol_max_deg)``, with σ_d from successive
  differences of the disagreement, so a slow stall or a static offset does not widen it.
- While they agree, the output is the sensor that *cannot* be entering a gap, so a slow
  stall never reaches the output while it is still below ``tol``. With non-overlapping
  influence zones only the *leading* sensor in the direction of travel can be entering a
  gap while both are healthy - except where the gap that masked one sensor (a recorded gap
  zone, from the last close agreement before the mask to the re-admission) reaches the
  other one, 3 periods (180°) further on: there the trailing sensor is the one entering.
  Moving the output between two agreeing sensors is a ``handover`` event, not a switch.
- When they disagree, the sensor that can be entering a gap is masked, unless the other is
  clearly the inconsistent one (an EMI hit: off the prediction by more than ``tol`` and
  twice as far as the first one). An EMI hit on the output sensor is not handed to the
  other one (it is the sensor that can be entering a gap: its stall may have begun, under
  ``tol``): the output is held on the fast local prediction for 2 samples (an EMI hit
  lasts 1-2; the second may be smaller and look healthy), nothing is masked, and only a
  hit that lasts longer is handed over. The output sensor counts as hit also when it is
  farther from that local prediction (which follows it) than the other sensor is, though
  within ``tol`` of the slow track.
- An inconsistent sensor is *masked* at once — on the first distorted sample, with no
  detection delay — and the output moves to the other sensor.
- A masked sensor is re-admitted only after its count is re-synchronised (the whole number
  of periods by which it differs from the output) and it has agreed within ``tol`` for
  ``readmit_samples`` in a row; after a gap zone or with a count to correct, that agreement
  must also span 5° of travel (a sensor standing still in a gap can agree by chance, modulo
  60°, for any number of samples). A sensor masked for a short EMI hit, with no count to
  correct, may instead come back after ``confirm_samples`` against the prediction when it
  is closer to it than the output (the lone output sensor may be starting to stall).
- An EMI hit on the output sensor too small for that (under the tolerance and the spike
  threshold below), while the other one is steady: the disagreement of the two jumps by
  more than 3 σ in one sample from within 2 σ of its slow mean, the output sensor is the
  farther from the local prediction and its own step changed the more, and the other one
  is within half the spike threshold of the local prediction; the output is then the
  other sensor plus the mean disagreement, for at most 2 samples. A stall of the other
  sensor moves the disagreement off its mean gradually first, and is not followed.
- An EMI hit smaller than ``gate_deg`` on a lone sensor, or on both agreeing sensors at
  once, is held on a fast local α-β prediction of the output for at most 2 samples (4 for
  a jump larger than ``gate_deg``, which no motion makes: a hold on noise just before a
  two-sample hit must not use the hold up; also at a hand-over then) when it
  jumps by more than 3 times that predictor's RMS residual, and at least ``tol_min_deg/2``
  (the slow track is no reference for this: it may lag a real deceleration by a few
  degrees) - unless the jump goes back towards the output of 4 samples before (carried on
  at the track's speed): that is the end of an excursion the local predictor followed, and
  the local predictor restarts from it. It is not chained to a hold over an EMI hit on the
  output sensor (the local prediction drifts while held). The output coming out of a
  coast onto a sensor is tested too (the output was the prediction, not a sensor).
- When neither sensor is consistent the output coasts on the prediction (event ``coast``)
  and both are masked; a sensor that agrees with the prediction for ``confirm_samples``
  counted from the coast's start (``readmit_samples`` if it was masked for longer than an
  EMI hit: it may be standing in a gap) ends the coast — the prediction changes a count
  only of a sensor masked that long, one that agrees with it by whole periods over
  ``_READMIT_TRAVEL_DEG`` of travel (a count lost in its gap zone); the output is the
  prediction plus the lag the slow track had behind a lone sensor, against which a sensor
  masked for an EMI hit is also compared. Two masked
  sensors that agree with each other, and not with the prediction, for
  ``confirm_samples`` counted from the coast's start (so a common-mode hit's samples do not
  count) overrule the prediction (it drifted): they are re-admitted as they are and the
  track learns the speed again - not in a short coast when they are farther off it than
  it can have drifted (a common-mode hit lasting longer than ``confirm_samples``: the
  coast goes on), and unless they are a whole number of periods off a
  prediction that cannot have drifted that far at the acceleration limit: then both carry
  a count error (one lost at a gap by a sensor that never came back before the other was
  masked, then the other's), and their counts are corrected to it (near the phase edge it
  may be a count spike on both instead: they wait until the phase leaves the edge window).
  ``alarm`` is raised only when the coast lasts longer than ``max_coast_samples`` — so a
  one-sample EMI burst on both sensors gives no alarm, a real double failure does; after
  such a long coast the sensors must agree with each other for ``readmit_samples`` (the
  alarm stays up until then).

Until the two sensors have agreed once, nothing is trusted: a disagreement at start-up
gives ``active = 0`` and ``alarm`` (a sensor masked then for an EMI hit, with no count to
correct, is re-admitted after ``confirm_samples`` of agreement, which ends it); so does
a common-mode EMI hit before the local predictor knows the speed, seen as a step no train
can make in one sample (``max_speed_mps``) - until the output comes back, within at most 3
samples, to a plausible travel from where it was before the step (the excursion was the
hit: the alarm ends there), or else until the output has moved plausibly for 20 samples.
A recording that begins at a phase edge may begin with both counts past their wrap (or
both lagging it, their phases match): while both converters' starts are open and one has
crossed the edge with no count step (``start_open``, see
:class:`~maglev_spd.longstator.preprocess.PhaseConverter`) either sensor may read a whole
period off, so nothing is trusted (``active = 0``, ``alarm``) until the converters have
told. So too from the first sample while both phases stay within 2.5° of the edge (a
count edge lies at most that close to its wrap) and the two agree: both counts may then be
a period off the same way, which only the phases' motion tells. If a converter then jumps
a whole period (the first counts had led, or had lagged and stepped), the switcher starts
afresh there, else it goes on warm.
Reversal needs no special case: the prediction follows
the output and the direction of travel is the sign of the track velocity (kept through a
standstill). The converter uses the ``nearest`` edge rule (see
:class:`~maglev_spd.longstator.preprocess.PhaseConverter`), so an EMI hit while the count
lags the phase edge cannot turn the lag into a whole period on both sensors.

Examples
--------
>>> import numpy as np
>>> k = np.arange(400)
>>> true = 2.0 * k + 6000.0
>>> p1, n1 = np.mod(true, 60.0), (true // 60).astype(int)
>>> p2, n2 = p1.copy(), n1 - 3
>>> n1[200:] -= 1                                   # sensor 1 loses a count
>>> out = VotingSwitcher().process(p1, n1, p2, n2)
>>> bool(np.all(out["phase_unwrapped_deg"] == true))   # masked from the first sample
True
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.errors import InputError
from maglev_spd.longstator._kernels import NO_REFCOUNT, emit
from maglev_spd.longstator.count_edge import CountEdgeEstimate, CountEdgeEstimator
from maglev_spd.longstator.events import EventKind
from maglev_spd.longstator.pair_offset import PairOffsetEstimator
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.stage import Outputs, Stage

__all__ = ["VotingSwitcher"]

_WARMUP_SAMPLES = 50
_EMI_MASK_SAMPLES = 5  # a mask lasting readmit + this is not a 1-2 sample EMI hit
_SAME_GAP_DEG = 60.0  # the trailing sensor meets a gap within 1 period of 3τ behind
# ... and not more than this before its recorded zone: the recorded start is a few degrees
# after the true one (the stall reaches tol_min/2 there), and the other sensor's zone may
# end only ~13° before the trailing sensor's begins
_SAME_GAP_NEAR_DEG = 10.0
_ONSET_SAMPLES = 24  # close agreement this long marks "before a zone"
# ... within this fraction of tol_min: a gradual stall may stay under tol_min and pass
# through zero for 30-40° of travel before it grows (with tol_min itself the zone would be
# recorded that late, and the trailing sensor's window would open after its stall began)
_ONSET_FRACTION = 0.5
# ... of the disagreement smoothed with this gain (about 4 samples), not of one sample: a
# pair whose disagreement noise is of the order of tol_min (σ_d ≈ 0.5°) rarely stays within
# it for _ONSET_SAMPLES in a row, and a stale onset opens the trailing sensor's window
# while the leading one is still in its zone
_ONSET_SMOOTH_GAIN = 0.25
_READMIT_TRAVEL_DEG = 5.0  # re-admission after a gap zone needs this much travel (~7 mm)
# ... and an agreement over a whole period of travel needs only confirm_samples, not
# readmit_samples: a sensor stalled in a gap, its phase moving at another rate than the
# train, drifts out of the tolerance within a period; one that agrees over a period moves
# with the train (at speed, readmit_samples span several periods, and a coast over both
# sensors' zones would outlast max_coast_samples only for that)
_READMIT_SPAN_DEG = 60.0
_SPIKE_K_SIGMA = 3.0  # a jump of this many σ_loc (at least tol_min/2) is held: a hold is cheap
_SPIKE_REF_SAMPLES = 4  # a jump back towards the output this many samples ago is not a hit
_SPIKE_HOLD = 2  # samples a lone sensor's jump may be held on the local prediction
_LOCAL_WARMUP_SAMPLES = 20  # the local α-β predictor settles on a ramp in about 10
# ... before that, the track's warm-up prediction (mean slope since the first agreement)
# is the reference for a common-mode hit once it has this many agreeing samples
_EARLY_HOLD_SAMPLES = 10
_LOCAL_ALPHA, _LOCAL_BETA = 0.5, 0.1  # gains of the local α-β predictor of the output
_LONE_LAG_GAIN = 0.1  # gain of the lone sensor's mean lead over the track (about 10 samples)
# A count edge lies this close to its phase wrap at most (count-edge offset and
# hysteresis; the simulator's sensors read a count a period off only within 1.99° of the
# edge): at an open start inside it, the count is not known yet [deg]. The default of
# ``VotingSwitcher(count_edge_misalignment_deg=...)``.
_COUNT_EDGE_MISALIGNMENT_DEG = 2.5
_CROSS_K_SIGMA = 3.0  # a jump of the disagreement of this many σ is a hit on one sensor
_STEADY_K_SIGMA = 2.0  # ... from a disagreement within this many σ of its slow mean
_DBAR_GAIN = 0.02  # gain of the slow mean of the disagreement (about 50 samples)
_COAST_V_STD_DEG = 0.01  # the track's velocity uncertainty in a coast [deg/sample]
_STANDSTILL_DEG = 1e-3  # |track velocity| below this [deg/sample] keeps the last direction
#: the default largest speed of use [tooth-slot periods per sample]: nearer a period per
#: sample, a sample's travel looks like a 60° count-edge spike to the converter
MAX_PERIODS_PER_SAMPLE = 0.6
_SPEED_WINDOW = 20  # samples over which the speed guard measures the raw counts' travel
#: the largest count-register lag a sensor may have [samples] (0-3), assumed where its
#: own is not learnt yet
MAX_REGISTER_LAG_SAMPLES = 3.0


# The kernel's state, one legend per array: a field's name, its number of slots, and what
# it holds, in slot order. The ``_ST_*`` / ``_SF_*`` constants below are the fields' first
# slots, unpacked in the same order (a test checks that the names match); a per-sensor
# field has 2 slots, ``[_ST_X + i]`` for sensor ``i + 1``.
_ST_LEGEND = """
started         1  1 once the first sample (of a fresh start) has been seen
active          1  the output sensor (1, 2; 0: none)
alarm           1  1 while the alarm is up
index           1  index of the next sample
masked          2  1 while the sensor is masked
correction      2  the sensor's count correction [periods]
agree_run       2  samples a masked sensor has agreed with its reference
coast_run       1  samples the output has coasted on the prediction (0: not coasting)
pair_run        1  samples two masked sensors have agreed with each other in a coast
direction       1  direction of travel: +1 forward (sensor 1 leads), -1 reverse
masked_at       2  index at which the sensor was last masked
track_updates   1  track updates from agreeing sensors (the prediction is a reference
                   only after _WARMUP_SAMPLES of them)
track_first_at  1  index of the first of those updates
close_run       1  run of close agreement (smoothed disagreement below _ONSET_FRACTION
                   tol_min)
consensus       1  1 once the two sensors have agreed (before that, nothing is trusted)
hold_run        1  samples the output has been held on the local prediction
agree_at        1  index of the last agreeing sample (its disagreement: _SF_AGREE_D)
local_run       1  samples the local predictor has followed the output (its spike test
                   needs _LOCAL_WARMUP_SAMPLES; not reset when the two sensors overrule
                   the track)
excursion       1  1 after an implausible start-up step (alarm until the output comes
                   back or the local predictor is warm again)
emi_hold_run    1  samples the output has been held over an EMI hit on the output sensor
                   while the other one can be entering a gap (0: no such hold)
before_step_at  1  index of the last output before the excursion's first step
plausible_at    2  index of the sensor's last plausible value (_SF_PLAUSIBLE)
both_at         1  the last sample both sensors were unmasked at (_SF_BOTH_D)
cross_run       1  samples the output has been the other sensor plus _SF_DBAR (0: none)
right_sensor    1  0-based index of the right sensor found by _edge_spike_at_start
readmit_at      2  index of the sensor's last re-admission
start_open      1  1 while both converters' starts are open and undecided
ambiguous       1  1 while both phases have stayed within count_edge_misalignment_deg of
                   the edge since the first sample
warm_once       1  1 once the track has learnt the speed since the (fresh) start
"""
_SF_LEGEND = """
track_x      1  track position x [deg]
track_v      1  track velocity v [deg/sample]
d_var        1  disagreement variance σ_d² [deg²]
gap_from     2  track position where the sensor was last masked at a gap (it lost a
                count or stayed masked longer than an EMI hit) [deg]; +inf: none
                recorded
masked_x     2  track position where the sensor was last masked [deg]
track_first  1  the first agreeing measurement of the track's warm-up [deg]
gap_to       2  where the sensor was re-admitted after that gap [deg]; the gap zone is
                [_SF_GAP_FROM + i, _SF_GAP_TO + i]; -inf: none recorded
onset        1  the last place the two sensors agreed closely for a while [deg]
run_from     2  where the sensor's current agreement run began [deg]
local_x      1  local α-β predictor position [deg]
local_v      1  local α-β predictor velocity [deg/sample]
local_var    1  local predictor's residual variance σ_loc² [deg²]
agree_d      1  the last agreeing disagreement r1 - r2 [deg]
prev_out     1  the previous output [deg]
out_ring     4  the last _SPIKE_REF_SAMPLES outputs, at n mod 4 [deg]
before_step  1  the last output before the excursion's first step [deg]
plausible    2  the sensor's referred value at its last plausible sample [deg]
dbar         1  slow mean d̄ of the disagreement r1 - r2 while the two agree [deg]
both_d       1  the disagreement at _ST_BOTH_AT [deg]
step         2  the sensor's last step (NaN when its last sample was not plausible)
                [deg]
lone_lag     1  the mean lead of a lone sensor over the track (gain _LONE_LAG_GAIN; 0
                once two sensors agree) [deg]
mask_from    2  where the sensor's current mask cluster began (_mark_masked) [deg]
d_smooth     1  the disagreement r1 - r2 smoothed (gain _ONSET_SMOOTH_GAIN) while both
                are healthy, restarted when they were not at the last sample [deg]
"""


def _fields(legend: str) -> tuple[tuple[str, int, str], ...]:
    """The ``(name, slots, meaning)`` of each field of a legend (a meaning may go on over
    indented lines)."""
    rows: list[tuple[str, int, str]] = []
    for line in legend.strip("\n").splitlines():
        if line.startswith(" "):
            name, slots, meaning = rows[-1]
            rows[-1] = (name, slots, f"{meaning} {line.strip()}")
        else:
            name, width, text = line.split(maxsplit=2)
            rows.append((name, int(width), text))
    return tuple(rows)


_ST_FIELDS = _fields(_ST_LEGEND)
_SF_FIELDS = _fields(_SF_LEGEND)
#: the kernel's parameters packed in ``gains`` (read-only), in this order
_GAIN_NAMES = ("alpha", "alpha_lone", "beta", "dv_max", "sigma_a", "edge_misalign")


def _offsets(fields: tuple[tuple[str, int, str], ...]) -> tuple[int, ...]:
    """Each field's first slot, in order, then the array's size."""
    starts = np.cumsum([0] + [width for _, width, _ in fields])
    return tuple(int(k) for k in starts)


(
    _ST_STARTED,
    _ST_ACTIVE,
    _ST_ALARM,
    _ST_INDEX,
    _ST_MASKED,
    _ST_CORRECTION,
    _ST_AGREE_RUN,
    _ST_COAST_RUN,
    _ST_PAIR_RUN,
    _ST_DIRECTION,
    _ST_MASKED_AT,
    _ST_TRACK_UPDATES,
    _ST_TRACK_FIRST_AT,
    _ST_CLOSE_RUN,
    _ST_CONSENSUS,
    _ST_HOLD_RUN,
    _ST_AGREE_AT,
    _ST_LOCAL_RUN,
    _ST_EXCURSION,
    _ST_EMI_HOLD_RUN,
    _ST_BEFORE_STEP_AT,
    _ST_PLAUSIBLE_AT,
    _ST_BOTH_AT,
    _ST_CROSS_RUN,
    _ST_RIGHT_SENSOR,
    _ST_READMIT_AT,
    _ST_START_OPEN,
    _ST_AMBIGUOUS,
    _ST_WARM_ONCE,
    _ST_SIZE,
) = _offsets(_ST_FIELDS)
(
    _SF_TRACK_X,
    _SF_TRACK_V,
    _SF_D_VAR,
    _SF_GAP_FROM,
    _SF_MASKED_X,
    _SF_TRACK_FIRST,
    _SF_GAP_TO,
    _SF_ONSET,
    _SF_RUN_FROM,
    _SF_LOCAL_X,
    _SF_LOCAL_V,
    _SF_LOCAL_VAR,
    _SF_AGREE_D,
    _SF_PREV_OUT,
    _SF_OUT_RING,
    _SF_BEFORE_STEP,
    _SF_PLAUSIBLE,
    _SF_DBAR,
    _SF_BOTH_D,
    _SF_STEP,
    _SF_LONE_LAG,
    _SF_MASK_FROM,
    _SF_D_SMOOTH,
    _SF_SIZE,
) = _offsets(_SF_FIELDS)
(_G_ALPHA, _G_ALPHA_LONE, _G_BETA, _G_DV_MAX, _G_SIGMA_A, _G_EDGE_MISALIGN) = range(
    len(_GAIN_NAMES)
)


@njit(cache=True)
def _edge_distance(value: float) -> float:  # pragma: no cover - compiled
    """Distance [deg] of a converted value's phase from the nearest period edge."""
    phase = value - 60.0 * np.floor(value / 60.0)
    return min(phase, 60.0 - phase)


@njit(cache=True)
def _record_gap_zone(sf: np.ndarray, i: int, pred: float, spac: float) -> None:
    """Sensor ``i`` (0-based) comes back after a lost count or a long mask: that was a gap
    zone, from the last close agreement before the mask cluster (``_SF_ONSET``) or else the
    cluster's first mask, to here (``_SF_GAP_FROM + i`` to ``_SF_GAP_TO + i``); a second
    mask in the same zone widens the record. Whichever way the sensor comes back (against
    the output, the prediction, or the other sensor)."""
    first = sf[_SF_MASK_FROM + i]  # the first mask of this cluster (see _mark_masked)
    onset = sf[_SF_ONSET] if abs(sf[_SF_ONSET] - first) < spac else first
    a = min(sf[_SF_MASKED_X + i], onset, pred, first)
    b = max(sf[_SF_MASKED_X + i], onset, pred, first)
    if a < sf[_SF_GAP_TO + i] + _SAME_GAP_DEG and sf[_SF_GAP_FROM + i] - _SAME_GAP_DEG < b:
        a = min(a, sf[_SF_GAP_FROM + i])
        b = max(b, sf[_SF_GAP_TO + i])
    sf[_SF_GAP_FROM + i] = a
    sf[_SF_GAP_TO + i] = b


@njit(cache=True)
def _mark_masked(sf: np.ndarray, st: np.ndarray, i: int, n: int, place: float, within: int) -> None:
    """Sensor ``i`` (0-based) is masked at sample ``n``, track position ``place``. A mask
    within ``within`` samples of the sensor's last re-admission continues the cluster of
    masks that re-admission ended (``_SF_MASK_FROM + i`` keeps where the cluster
    began): a gradual stall may pass back through zero and be re-admitted for a few
    samples before it grows; the zone then began at the cluster's first mask, not at this
    one, and the trailing sensor's window must open from there (from this mask it would
    open too late: the trailing sensor's stall would reach the output)."""
    if n - st[_ST_READMIT_AT + i] > within:
        sf[_SF_MASK_FROM + i] = place
    sf[_SF_MASKED_X + i] = place
    st[_ST_MASKED_AT + i] = n


@njit(cache=True)
def _edge_spike_at_start(
    u1: float,
    u2: float,
    n1: int,
    n2: int,
    spacing: int,
    st: np.ndarray,
    window: float,
    tol: float,
    off2: float,
) -> bool:
    """Two raw readings ``60 n + p_h`` (count ``n`` unwrapped, phase from ``u mod 60``) a
    whole period apart, both phases in the same edge window: a count can lead its phase
    wrap only just below 60 (reading one period high) and lag it only just above 0 (one
    period low), so the higher reading is the spike in the upper window and the lower one
    in the lower window. Writes the right sensor's 0-based index to ``_ST_RIGHT_SENSOR``."""
    p1 = u1 - 60.0 * np.floor(u1 / 60.0)
    p2 = u2 - 60.0 * np.floor(u2 / 60.0)
    upper = p1 > 60.0 - window and p2 > 60.0 - window
    lower = p1 < window and p2 < window
    if not (upper or lower):
        return False
    d = (60.0 * (n1 + st[_ST_CORRECTION]) + p1) - (
        60.0 * (n2 + st[_ST_CORRECTION + 1] + spacing) + p2 + off2
    )
    if abs(abs(d) - 60.0) >= tol:
        return False
    if (
        abs(
            (u1 + 60.0 * st[_ST_CORRECTION])
            - (u2 + off2 + 60.0 * (st[_ST_CORRECTION + 1] + spacing))
        )
        < tol
    ):
        return False  # the spiking one's converter has removed its spike: they agree
    one_is_higher = d > 0.0
    # upper window: the higher one leads (wrong); lower window: the lower one lags (wrong)
    good = 1 if one_is_higher == upper else 0
    # ... and the right one's converted value must be its raw reading (its converter may
    # carry a spike of its own start by continuity)
    if np.floor((u2 if good else u1) / 60.0) != (n2 if good else n1):
        return False
    st[_ST_RIGHT_SENSOR] = good
    return True


@njit(cache=True, inline="always")
def _step_limits(
    st: np.ndarray, step_max_now: float, step_cap: float, tol_min: float
) -> tuple[float, float]:  # pragma: no cover - compiled
    """The largest plausible step of a sensor in one sample [deg], and its travel part
    ``step_max - 2 tol_min``: until the track has first learnt the speed, at the
    converters' measured speed (so a common-mode hit larger than the train's own travel is
    caught); after that at the largest speed of use (the local predictor and the track
    then judge the steps)."""
    if st[_ST_TRACK_UPDATES] >= _WARMUP_SAMPLES:
        st[_ST_WARM_ONCE] = 1
    step_max = step_max_now if st[_ST_WARM_ONCE] == 0 else step_cap
    return step_max, step_max - 2.0 * tol_min


@njit(cache=True, inline="always")
def _refer(
    st: np.ndarray, u1: float, u2: float, off2: float, spacing: int
) -> tuple[float, float]:  # pragma: no cover - compiled
    """The two sensors referred to sensor 1: ``r_1 = u_1 + 60 c_1`` and
    ``r_2 = u_2 + δ + 60 (c_2 + S)``, with the count corrections ``c_i``, the pair's
    fractional offset ``δ`` and the spacing ``S`` [deg]."""
    r1 = u1 + 60.0 * st[_ST_CORRECTION]
    r2 = u2 + off2 + 60.0 * (st[_ST_CORRECTION + 1] + spacing)
    return r1, r2


@njit(cache=True, inline="always")
def _offset_unknown(
    st: np.ndarray, s: int, n: int, u1: float, u2: float, off2: float, spacing: int,
    out_r: np.ndarray, out_active: np.ndarray, out_alarm: np.ndarray, out_dev1: np.ndarray,
    out_dev2: np.ndarray, out_masked: np.ndarray, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """The pair's offset is not known yet: the two sensors cannot be compared, so nothing
    is trusted (``alarm``, no active sensor, sensor 1 shown) and nothing is decided (the
    vote starts afresh once the offset is known)."""
    if st[_ST_ALARM] == 0:
        emit(ev, n_ev, n, EventKind.ALARM_ON, 0, 0)
        st[_ST_ALARM] = 1
    out_r[s] = u1
    out_active[s] = 0
    out_alarm[s] = True
    out_dev1[s] = 0.0
    out_dev2[s] = abs(u2 + off2 + 60.0 * spacing - u1)
    out_masked[s, 0] = False
    out_masked[s, 1] = False
    st[_ST_INDEX] = n + 1


@njit(cache=True, inline="always")
def _start_open(
    st: np.ndarray, sf: np.ndarray, n: int, u1: float, u2: float, off2: float, open1: int,
    open2: int, spacing: int, edge_misalign: float, travel: float, tol_min: float,
) -> bool:  # pragma: no cover - compiled  # fmt: skip
    """Whether the start is still open (nothing trusted); starts afresh when it told that
    all before was a period off.

    Both converters' starts open and one crossed the edge with no count step
    (:class:`PhaseConverter`'s ``start_open`` 3): each may read a whole period off, the
    same way (their phases match). So too while both starts are open and both phases have
    stayed within a count edge's reach (``edge_misalign``) of the wrap since the first
    sample (the latch ``_ST_AMBIGUOUS``): a first sample just below 60 whose counts have
    both led their wraps reads 60° high on both, just above 0 with both lagging 60° low.
    Once a phase has been farther than that from the edge, its count has told (one that
    had led steps back there). If a converter then jumps a whole period from its last
    plausible value (the first counts had led their wraps, or lagged and stepped), all
    that came before was a period off: the state is cleared (keeping the alarm and the
    index) and the switcher starts afresh at this sample; otherwise it goes on, warm."""
    start_open = open1 >= 2 and open2 >= 2 and (open1 == 3 or open2 == 3)
    if st[_ST_STARTED] == 0 and st[_ST_START_OPEN] == 0:  # the recording's first sample
        st[_ST_AMBIGUOUS] = 1
    near = (
        open1 >= 2
        and open2 >= 2
        and _edge_distance(u1) < edge_misalign
        and _edge_distance(u2) < edge_misalign
    )
    if not near:
        st[_ST_AMBIGUOUS] = 0
    if start_open or st[_ST_AMBIGUOUS] == 1:
        st[_ST_START_OPEN] = 1
    elif st[_ST_START_OPEN] == 1:
        st[_ST_START_OPEN] = 0
        r1, r2 = _refer(st, u1, u2, off2, spacing)
        d1 = abs(r1 - sf[_SF_PLAUSIBLE])
        d2 = abs(r2 - sf[_SF_PLAUSIBLE + 1])
        b1 = abs(d1 - 60.0) <= (n - st[_ST_PLAUSIBLE_AT]) * travel + 2 * tol_min
        b2 = abs(d2 - 60.0) <= (n - st[_ST_PLAUSIBLE_AT + 1]) * travel + 2 * tol_min
        if b1 or b2:
            alarm_on = st[_ST_ALARM]
            st[:] = 0
            sf[:] = 0.0
            st[_ST_ALARM] = alarm_on
            st[_ST_INDEX] = n
    return start_open


@njit(cache=True, inline="always")
def _first_sample(
    st: np.ndarray, sf: np.ndarray, u1: float, u2: float, spacing: int, modulus: int,
    tol_min: float, k_sigma: float,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """The first sample (of a fresh start): sensor 2's counter-wrap correction puts
    ``r_1 - r_2`` within half a counter turn; the track, the local predictor and the output
    history start at sensor 1 (so the first prediction ``x + v`` is its first value); the
    variances start at the tolerance floor's; no gap zone, mask or re-admission yet."""
    d = u1 - u2 - 60.0 * spacing
    st[_ST_CORRECTION + 1] = int(np.round(d / (60.0 * modulus))) * modulus
    st[_ST_STARTED] = 1
    st[_ST_ACTIVE] = 1
    sf[_SF_TRACK_X] = u1
    sf[_SF_ONSET] = u1
    sf[_SF_LOCAL_X] = u1
    sf[_SF_PREV_OUT] = u1
    sf[_SF_OUT_RING : _SF_OUT_RING + _SPIKE_REF_SAMPLES] = u1
    sf[_SF_LOCAL_V] = 0.0
    sf[_SF_LOCAL_VAR] = (tol_min / k_sigma) ** 2
    st[_ST_AGREE_AT] = -2
    st[_ST_READMIT_AT : _ST_READMIT_AT + 2] = -(1 << 40)
    sf[_SF_TRACK_V] = 0.0
    sf[_SF_D_VAR] = (0.5 * tol_min / k_sigma) ** 2
    # a gap zone from +inf to -inf: none recorded yet
    sf[_SF_GAP_FROM : _SF_GAP_FROM + 2] = np.inf
    sf[_SF_MASKED_X : _SF_MASKED_X + 2] = np.inf
    sf[_SF_GAP_TO : _SF_GAP_TO + 2] = -np.inf


@njit(cache=True, inline="always")
def _plausibility(
    st: np.ndarray, sf: np.ndarray, r1: float, r2: float, n: int, first: bool, travel: float,
    tol_min: float,
) -> tuple[bool, bool, float, float]:  # pragma: no cover - compiled  # fmt: skip
    """``(plausible1, plausible2, jerk1, jerk2)``: whether each sensor is within the travel
    at the speed limit (plus ``2 tol_min`` for the noise) of its last plausible value, over
    the samples in between, ``|r_i - r_i(k_i)| <= (n - k_i) travel + 2 tol_min`` (then it
    becomes the last plausible value); and each sensor's change of step (its second
    difference) since the last sample (NaN when a step is not known)."""
    step1 = r1 - sf[_SF_PLAUSIBLE] if st[_ST_PLAUSIBLE_AT] == n - 1 else np.nan
    step2 = r2 - sf[_SF_PLAUSIBLE + 1] if st[_ST_PLAUSIBLE_AT + 1] == n - 1 else np.nan
    jerk1 = abs(step1 - sf[_SF_STEP])
    jerk2 = abs(step2 - sf[_SF_STEP + 1])
    sf[_SF_STEP] = step1
    sf[_SF_STEP + 1] = step2
    plausible1 = (
        first or abs(r1 - sf[_SF_PLAUSIBLE]) <= (n - st[_ST_PLAUSIBLE_AT]) * travel + 2 * tol_min
    )
    plausible2 = (
        first
        or abs(r2 - sf[_SF_PLAUSIBLE + 1]) <= (n - st[_ST_PLAUSIBLE_AT + 1]) * travel + 2 * tol_min
    )
    if plausible1:
        sf[_SF_PLAUSIBLE] = r1
        st[_ST_PLAUSIBLE_AT] = n
    if plausible2:
        sf[_SF_PLAUSIBLE + 1] = r2
        st[_ST_PLAUSIBLE_AT + 1] = n
    return plausible1, plausible2, jerk1, jerk2


@njit(cache=True, inline="always")
def _edge_spike_consensus(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], n: int, readmit: int,
    ev: np.ndarray, n_ev: np.ndarray,
) -> float:  # pragma: no cover - compiled  # fmt: skip
    """A phase-edge spike on one sensor before the first consensus, which the edge window
    tells apart (:func:`_edge_spike_at_start` found the right sensor): the right one is
    the first consensus - the track, the local predictor and the output history start
    from it, the spiking one is masked (the right one re-admitted if it was masked).
    Returns the new prediction (the right sensor's value)."""
    good = st[_ST_RIGHT_SENSOR]
    y0 = r[good]
    for i in range(2):
        if (i == good) == (st[_ST_MASKED + i] == 1):
            st[_ST_MASKED + i] = 1 - st[_ST_MASKED + i]
            st[_ST_AGREE_RUN + i] = 0
            if st[_ST_MASKED + i] == 1:
                _mark_masked(sf, st, i, n, y0, readmit + _EMI_MASK_SAMPLES)
            else:
                st[_ST_READMIT_AT + i] = n
            kind = EventKind.MASKED if st[_ST_MASKED + i] == 1 else EventKind.READMITTED
            emit(ev, n_ev, n, kind, i + 1, 0)
    sf[_SF_TRACK_X] = y0
    sf[_SF_TRACK_V] = 0.0
    sf[_SF_ONSET] = y0
    sf[_SF_LOCAL_X] = y0
    sf[_SF_LOCAL_V] = 0.0
    sf[_SF_PREV_OUT] = y0
    sf[_SF_OUT_RING : _SF_OUT_RING + _SPIKE_REF_SAMPLES] = y0
    sf[_SF_PLAUSIBLE + good] = y0
    st[_ST_PLAUSIBLE_AT + good] = n
    st[_ST_CONSENSUS] = 1
    return y0


@njit(cache=True, inline="always")
def _readmit_before_consensus(
    st: np.ndarray, r1: float, r2: float, n: int, tol: float, plausible1: bool,
    plausible2: bool, readmit: int, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Before the first consensus, a sensor masked for an EMI hit (a short mask) that
    agrees with the other one now (``|r_1 - r_2| < tol``), where at least one of them moved
    plausibly from its last plausible value, is re-admitted before the vote: the first
    consensus is then as well founded as one at the very first sample, and an agreement a
    common-mode hit makes (both sensors jump together) is not one."""
    i = 0 if st[_ST_MASKED] == 1 else 1
    short = n - st[_ST_MASKED_AT + i] <= readmit + _EMI_MASK_SAMPLES
    if short and abs(r1 - r2) < tol and (plausible1 or plausible2):
        st[_ST_MASKED + i] = 0
        st[_ST_AGREE_RUN + i] = 0
        st[_ST_READMIT_AT + i] = n
        emit(ev, n_ev, n, EventKind.READMITTED, i + 1, 0)


@njit(cache=True, inline="always")
def _lead_sensor(
    st: np.ndarray, sf: np.ndarray, pred: float, spac: float
) -> int:  # pragma: no cover - compiled
    """The sensor (1, 2) that can be entering a gap now.

    The direction of travel is the sign of the track velocity, kept through a standstill
    (``|v| <= _STANDSTILL_DEG``). The leading sensor in that direction can be entering a
    gap (the trailing one enters only after the leading one has left: the zones do not
    overlap) - except where the gap that masked one sensor reaches the other one, ``spac``
    (``S·60°``) further on: ``r_2`` is referred to sensor 1, so sensor 2 meets a gap at
    ``r = (where sensor 1 met it) + S·60°``, in either direction. That window opens
    ``_SAME_GAP_NEAR_DEG`` before the recorded zone on the side the train approaches from
    (the other sensor's zone may end only ~13° before: keep clear of it) and closes
    ``_SAME_GAP_DEG`` after it."""
    if sf[_SF_TRACK_V] > _STANDSTILL_DEG:
        st[_ST_DIRECTION] = 1
    elif sf[_SF_TRACK_V] < -_STANDSTILL_DEG:
        st[_ST_DIRECTION] = -1
    lead = 1 if st[_ST_DIRECTION] >= 0 else 2
    m_lo, m_hi = (_SAME_GAP_NEAR_DEG, _SAME_GAP_DEG)
    if st[_ST_DIRECTION] < 0:
        m_lo, m_hi = m_hi, m_lo
    if sf[_SF_GAP_FROM] + spac - m_lo < pred < sf[_SF_GAP_TO] + spac + m_hi:
        lead = 2  # sensor 1 met a gap one spacing back: sensor 2 meets it now
    elif sf[_SF_GAP_FROM + 1] - spac - m_lo < pred < sf[_SF_GAP_TO + 1] - spac + m_hi:
        lead = 1  # sensor 2 met a gap one spacing ahead: sensor 1 meets it now
    return lead


@njit(cache=True, inline="always")
def _learn_disagreement(
    st: np.ndarray, sf: np.ndarray, r1: float, r2: float, n: int, sig_a: float
) -> None:  # pragma: no cover - compiled
    """Two agreeing sensors: learn the disagreement ``d = r_1 - r_2``. σ_d² from successive
    differences of ``d`` (white noise: ``Var(Δd) = 2 σ_d²``, an EMA of gain ``sig_a`` of
    ``Δd²/2``), so a slow stall or a static offset under ``tol`` does not widen ``tol``
    (an EMA of ``d²`` learns them); the slow mean ``d̄`` (gain ``_DBAR_GAIN``)."""
    dd = r1 - r2
    if st[_ST_AGREE_AT] == n - 1:
        dd1 = dd - sf[_SF_AGREE_D]
        sf[_SF_D_VAR] += sig_a * (0.5 * dd1 * dd1 - sf[_SF_D_VAR])
    sf[_SF_AGREE_D] = dd
    st[_ST_AGREE_AT] = n
    if st[_ST_TRACK_UPDATES] == 0:
        sf[_SF_DBAR] = dd
    else:
        sf[_SF_DBAR] += _DBAR_GAIN * (dd - sf[_SF_DBAR])


@njit(cache=True, inline="always")
def _disagreement_vote(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], pred: float, tol: float,
    gate: float, lead: int, active: int,
) -> tuple[int, bool]:  # pragma: no cover - compiled  # fmt: skip
    """Two healthy sensors that disagree by ``tol`` or more: ``(chosen, emi_hold)``.

    Only the sensor that can be entering a gap (``lead``) is masked, unless the other one
    is clearly the inconsistent one (an EMI hit): off the prediction by more than ``tol``
    and twice as far as the lead one. An EMI hit on the output sensor (the trailing one,
    while the local predictor is warm and not already held ``_SPIKE_HOLD`` samples) is not
    handed over to the lead one, whose stall may be starting under ``tol``: the output is
    held on the local prediction instead (``emi_hold``; an EMI hit lasts 1-2 samples) and
    nothing is masked. The output sensor counts as hit also when it is farther from the
    local prediction (which follows it) than the other sensor is, though within ``tol`` of
    the slow track. A chosen sensor must be within ``gate`` of the prediction (0: none)."""
    e_lead = abs(r[lead - 1] - pred)
    e_trail = abs(r[2 - lead] - pred)
    lp = sf[_SF_LOCAL_X] + sf[_SF_LOCAL_V]
    hit_out = (
        active == 3 - lead
        and st[_ST_LOCAL_RUN] >= _LOCAL_WARMUP_SAMPLES
        and st[_ST_EMI_HOLD_RUN] < _SPIKE_HOLD
    )
    jumped = abs(r[2 - lead] - lp) > abs(r[lead - 1] - lp)
    if hit_out and jumped:
        return active, True
    if e_trail > tol and e_trail > 2.0 * e_lead:
        if hit_out:
            return active, True
        return (lead if e_lead < gate else 0), False
    return (3 - lead if e_trail < gate else 0), False


@njit(cache=True, inline="always")
def _vote(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], ok1: bool, ok2: bool, pred: float,
    tol: float, gate: float, tol_min: float, lead: int, active: int, n: int, sig_a: float,
    gate_deg: float,
) -> tuple[int, bool, bool]:  # pragma: no cover - compiled  # fmt: skip
    """``(chosen, agree, emi_hold)``: the sensor the output takes (0: none, coast).

    Both healthy: the place where they last agreed within ``_ONSET_FRACTION tol_min`` (their
    disagreement smoothed over a few samples, so the noise does not break the run) for
    ``_ONSET_SAMPLES`` (not ``tol``: σ_d learns a slow stall, and a stall may stay under
    ``tol_min`` for long or pass through zero) is where a gap zone starts. A hold over an
    EMI hit on the output sensor lasts ``_SPIKE_HOLD`` samples (the hit's second sample may
    be smaller and pass as healthy). Two that agree (``|r_1 - r_2| < tol``, their mean
    within ``gate`` of the prediction) give the sensor that cannot be entering a gap, so a
    stall that has not yet grown past the tolerance never reaches the output; both jumping
    together off the prediction (common-mode EMI) is a coast. Else
    :func:`_disagreement_vote`. A lone healthy sensor is chosen within ``gate`` of the
    prediction - or, while the track is no reference yet, within ``gate_deg`` of the local
    predictor once that is warm."""
    r1, r2 = r
    chosen = 0
    agree = False
    emi_hold = False
    if ok1 and ok2:
        d_s = sf[_SF_D_SMOOTH]
        d_s = d_s + _ONSET_SMOOTH_GAIN * (r1 - r2 - d_s) if st[_ST_BOTH_AT] == n - 1 else r1 - r2
        sf[_SF_D_SMOOTH] = d_s
        st[_ST_CLOSE_RUN] = st[_ST_CLOSE_RUN] + 1 if abs(d_s) < _ONSET_FRACTION * tol_min else 0
        if st[_ST_CLOSE_RUN] >= _ONSET_SAMPLES:
            sf[_SF_ONSET] = pred
        if 0 < st[_ST_EMI_HOLD_RUN] < _SPIKE_HOLD:
            chosen = active
            emi_hold = True
        elif abs(r1 - r2) < tol:
            if abs(0.5 * (r1 + r2) - pred) < gate:
                agree = True
                chosen = 3 - lead
                _learn_disagreement(st, sf, r1, r2, n, sig_a)
        else:
            chosen, emi_hold = _disagreement_vote(st, sf, r, pred, tol, gate, lead, active)
    elif ok1 or ok2:
        i = 0 if ok1 else 1
        ref, lone_gate = pred, gate
        if not np.isfinite(gate) and st[_ST_LOCAL_RUN] >= _LOCAL_WARMUP_SAMPLES:
            # the track is no reference yet, the local predictor is: a lone sensor far off
            # it (one crossing its gap soon after the start, at speed) is not followed
            ref = sf[_SF_LOCAL_X] + sf[_SF_LOCAL_V]
            lone_gate = gate_deg
        elif not np.isfinite(gate) and st[_ST_TRACK_UPDATES] >= _EARLY_HOLD_SAMPLES:
            # neither is warm, but the track's warm-up prediction (the mean slope over
            # _EARLY_HOLD_SAMPLES or more agreeing samples) is: a lone sensor off it by more
            # than the gate is crossing its gap (at speed, within a few samples of the first
            # agreement), not moving as a train can
            lone_gate = gate_deg
        if abs(r[i] - ref) < lone_gate:
            chosen = i + 1
    return chosen, agree, emi_hold


@njit(cache=True, inline="always")
def _mask_inconsistent(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], chosen: int, emi_hold: bool,
    pred: float, tol: float, gate: float, n: int, readmit: int, ev: np.ndarray,
    n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Mask, at once, every healthy sensor inconsistent with the chosen one
    (``|r_i - r_chosen| >= tol``), or with the prediction when none is chosen
    (``|r_i - r̂| >= gate``); nothing during a hold over an EMI hit. Where it was masked is
    recorded (a gap if it lasts or loses a count)."""
    st[_ST_EMI_HOLD_RUN] = st[_ST_EMI_HOLD_RUN] + 1 if emi_hold else 0
    for i in range(2):
        if st[_ST_MASKED + i] != 0 or emi_hold:
            continue
        if chosen != 0:
            bad = i + 1 != chosen and abs(r[i] - r[chosen - 1]) >= tol
        else:
            bad = abs(r[i] - pred) >= gate
        if bad:
            st[_ST_MASKED + i] = 1
            st[_ST_AGREE_RUN + i] = 0
            _mark_masked(sf, st, i, n, pred, readmit + _EMI_MASK_SAMPLES)
            emit(ev, n_ev, n, EventKind.MASKED, i + 1, 0)


@njit(cache=True, inline="always")
def _is_spike(
    st: np.ndarray, r: tuple[float, float], y: float, lp: float, ref: float, spike_tol: float,
    chosen: int, active: int, agree: bool, after_emi_hold: bool, tol: float, tol_max: float,
    gate_deg: float,
) -> bool:  # pragma: no cover - compiled  # fmt: skip
    """An EMI hit smaller than ``gate_deg`` on a lone sensor or on both agreeing ones, seen
    by the fast local α-β predictor ``lp`` of the output: ``|y - lp| > spike_tol``.

    Not across a switch or a hand-over, except out of a coast (the output was the
    prediction) or, at a hand-over between two agreeing sensors, a jump larger than
    ``tol_max`` (they differ by less than ``tol``: a common-mode hit came with it), or one
    the former output sensor made too (both jumped the same way from ``lp``: a common-mode
    hit at the hand-over, which the jump of the disagreement alone cannot be). Only once
    the local predictor is warm (its own warm-up, not the track's: the track re-learns the
    speed after the sensors overruled it, and a hit in those samples must be held). Away
    from where the output was ``_SPIKE_REF_SAMPLES`` ago, carried on at the track's speed
    (``ref``): a jump back towards it ends an excursion the local predictor followed (a
    ripple, or a hit it was not held on). Not chained to a hold over an EMI hit on the
    output sensor (``lp`` drifts while held), unless the jump is larger than ``tol``, more
    than ``lp`` drifts in 2 samples. At most ``_SPIKE_HOLD`` samples, 2 more for a jump
    larger than ``min(gate_deg, tol)``, which no motion makes against ``lp``: a hold on
    noise just before a two-sample hit must not use up the hold."""
    return (
        (agree or st[_ST_MASKED] + st[_ST_MASKED + 1] == 1)
        and (
            chosen == active
            or st[_ST_COAST_RUN] > 0
            or (agree and abs(y - lp) > tol_max)
            or (
                agree
                and active != 0
                and abs(r[active - 1] - lp) > spike_tol
                and (r[active - 1] - lp) * (y - lp) > 0
            )
        )
        and st[_ST_LOCAL_RUN] >= _LOCAL_WARMUP_SAMPLES
        and abs(y - lp) > spike_tol
        and abs(y - ref) > abs(lp - ref)
        and (not after_emi_hold or abs(y - lp) > tol)
        and (
            st[_ST_HOLD_RUN] < _SPIKE_HOLD
            or (st[_ST_HOLD_RUN] < _SPIKE_HOLD + 2 and abs(y - lp) > min(gate_deg, tol))
        )
    )


@njit(cache=True, inline="always")
def _is_early_spike(
    st: np.ndarray, y: float, pred: float, chosen: int, active: int, agree: bool,
    tol_min: float,
) -> bool:  # pragma: no cover - compiled  # fmt: skip
    """While the local predictor is still warming up: the track's warm-up prediction (the
    mean slope since the first agreement, once it has ``_EARLY_HOLD_SAMPLES`` agreeing
    samples) is the reference for a common-mode hit on agreeing sensors, or for the first
    stalled samples of a lone sensor entering its gap - a jump of more
    than ``2 tol_min`` from it, held at most ``_SPIKE_HOLD`` samples (a hold on noise costs
    the prediction's error, well under it)."""
    return (
        (agree or st[_ST_MASKED] + st[_ST_MASKED + 1] == 1)
        and chosen == active
        and st[_ST_LOCAL_RUN] < _LOCAL_WARMUP_SAMPLES
        and _EARLY_HOLD_SAMPLES <= st[_ST_TRACK_UPDATES] < _WARMUP_SAMPLES
        and st[_ST_COAST_RUN] == 0
        and abs(y - pred) > 2.0 * tol_min
        and st[_ST_HOLD_RUN] < _SPIKE_HOLD
    )


@njit(cache=True, inline="always")
def _cross_over(
    st: np.ndarray, sf: np.ndarray, r1: float, r2: float, y: float, lp: float, spike_tol: float,
    chosen: int, active: int, agree: bool, jerk1: float, jerk2: float, n: int,
) -> tuple[float, bool]:  # pragma: no cover - compiled  # fmt: skip
    """``(y, cross)``: a hit on the output sensor under the spike threshold, with the other
    one steady, is crossed over to the other sensor plus the mean disagreement ``d̄``.

    The disagreement ``d = r_1 - r_2`` jumps by more than ``_CROSS_K_SIGMA √2 σ_d`` from a
    sample where it sat within ``_STEADY_K_SIGMA σ_d`` of ``d̄`` (on the second sample:
    ``d`` is still more than ``_CROSS_K_SIGMA σ_d`` from ``d̄``); the output sensor is the
    one that jumped - farther from the local prediction ``lp`` and the larger change of its
    own step (both must say so: the local predictor may lag a braking, a sensor's step is
    noisy); and the other sensor plus ``d̄`` is within ``spike_tol/2`` of ``lp``. The output
    is then the other sensor plus ``d̄`` (the output sensor's bias kept) for at most
    ``_SPIKE_HOLD`` samples. A stall of the other sensor (the one that can be entering a
    gap) moves ``d`` gradually: ``d`` has left ``d̄`` before it jumps, and it is the other
    sensor's step that changes - the cross-over is not taken."""
    cross = False
    if (
        agree
        and chosen == active
        and st[_ST_LOCAL_RUN] >= _LOCAL_WARMUP_SAMPLES
        and st[_ST_TRACK_UPDATES] >= _WARMUP_SAMPLES
        and st[_ST_BOTH_AT] == n - 1
        and st[_ST_CROSS_RUN] < _SPIKE_HOLD
    ):
        dbar = sf[_SF_DBAR]
        o = r2 + dbar if chosen == 1 else r1 - dbar
        if st[_ST_CROSS_RUN] == 0:
            jump = abs((r1 - r2) - sf[_SF_BOTH_D]) > _CROSS_K_SIGMA * np.sqrt(
                2.0 * sf[_SF_D_VAR]
            ) and abs(sf[_SF_BOTH_D] - dbar) < _STEADY_K_SIGMA * np.sqrt(sf[_SF_D_VAR])
        else:
            jump = abs((r1 - r2) - dbar) > _CROSS_K_SIGMA * np.sqrt(sf[_SF_D_VAR])
        out_jumped = abs(y - lp) > abs(o - lp) and (jerk1 > jerk2 if chosen == 1 else jerk2 > jerk1)
        cross = jump and abs(o - lp) < 0.5 * spike_tol and out_jumped
        if cross:
            y = o
    st[_ST_CROSS_RUN] = st[_ST_CROSS_RUN] + 1 if cross else 0
    return y, cross


@njit(cache=True, inline="always")
def _sensor_output(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], chosen: int, active: int,
    agree: bool, emi_hold: bool, after_emi_hold: bool, pred: float, tol: float, tol_min: float,
    tol_max: float, gate_deg: float, jerk1: float, jerk2: float, n: int,
) -> tuple[float, bool, bool]:  # pragma: no cover - compiled  # fmt: skip
    """``(y, held, snap)``: the output when a sensor is chosen - its value, or held.

    An EMI hit smaller than ``gate_deg`` on a lone sensor, or on both agreeing ones, is
    tested against a fast local α-β predictor of the output ``lp = x_loc + v_loc`` (the
    slow track may lag a real deceleration by a few degrees; this one follows within a few
    samples): a jump of more than ``spike_tol = max(_SPIKE_K_SIGMA σ_loc, tol_min/2)`` (a
    hold costs little, the local prediction is good over 2 samples) is held on ``lp``
    (:func:`_is_spike`); so is a hold over an EMI hit on the output sensor (``emi_hold``).
    Before the local predictor is warm, :func:`_is_early_spike` holds on the prediction.
    Otherwise :func:`_cross_over` may take the other sensor; a jump the output takes (the
    end of an excursion, a switch) restarts the local predictor from it (``snap``), or its
    slow re-convergence would look like hits in the next samples."""
    y = r[chosen - 1]
    lp = sf[_SF_LOCAL_X] + sf[_SF_LOCAL_V]
    ref = sf[_SF_OUT_RING + n % _SPIKE_REF_SAMPLES] + _SPIKE_REF_SAMPLES * sf[_SF_TRACK_V]
    spike_tol = max(_SPIKE_K_SIGMA * np.sqrt(sf[_SF_LOCAL_VAR]), 0.5 * tol_min)
    if emi_hold:
        return lp, True, False
    if _is_spike(
        st, r, y, lp, ref, spike_tol, chosen, active, agree, after_emi_hold, tol, tol_max, gate_deg
    ):
        st[_ST_HOLD_RUN] += 1
        return lp, True, False
    if _is_early_spike(st, y, pred, chosen, active, agree, tol_min):
        st[_ST_HOLD_RUN] += 1
        return pred, True, False
    st[_ST_HOLD_RUN] = 0
    y, cross = _cross_over(
        st, sf, r[0], r[1], y, lp, spike_tol, chosen, active, agree, jerk1, jerk2, n
    )
    snap = abs(y - lp) > spike_tol and not cross
    return y, False, snap


@njit(cache=True, inline="always")
def _coast(
    st: np.ndarray, sf: np.ndarray, pred: float, active: int, max_coast: int, n: int,
    ev: np.ndarray, n_ev: np.ndarray,
) -> tuple[float, int]:  # pragma: no cover - compiled  # fmt: skip
    """``(y, active)`` when no sensor is chosen: the output coasts on the prediction plus
    the lag the track had behind a lone sensor (0 after two agreeing ones). Agreement with
    the prediction counts from the coast's start (a sensor masked entering a gap agreed
    with the output until now, but its stall may only be starting). Past ``max_coast``
    samples there is no active sensor (``alarm``)."""
    y = pred + sf[_SF_LONE_LAG]
    if st[_ST_COAST_RUN] == 0:
        emit(ev, n_ev, n, EventKind.COAST, 0, 0)
        st[_ST_AGREE_RUN] = 0
        st[_ST_AGREE_RUN + 1] = 0
        st[_ST_PAIR_RUN] = 0
    st[_ST_COAST_RUN] += 1
    if st[_ST_COAST_RUN] > max_coast:
        active = 0
    return y, active


@njit(cache=True, inline="always")
def _readmit(
    st: np.ndarray, sf: np.ndarray, i: int, delta: int, gap: bool, pred: float, spac: float,
    n: int, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Re-admit sensor ``i`` (0-based), its count corrected by ``delta`` periods; ``gap``:
    it comes back from a gap zone (:func:`_record_gap_zone`)."""
    if gap:
        _record_gap_zone(sf, i, pred, spac)
    if delta != 0:
        st[_ST_CORRECTION + i] += delta
        emit(ev, n_ev, n, EventKind.COUNT_CORRECTION, i + 1, delta)
    st[_ST_MASKED + i] = 0
    st[_ST_READMIT_AT + i] = n
    emit(ev, n_ev, n, EventKind.READMITTED, i + 1, 0)


@njit(cache=True, inline="always")
def _readmit_against_output(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], u: tuple[float, float],
    counts: tuple[int, int], y: float, pred: float, tol: float, n: int, readmit: int,
    confirm: int, spac: float, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Re-synchronise and re-admit masked sensors against the output ``y``.

    A masked sensor agrees when ``|y - r_i - 60 Δ| < tol`` with ``Δ = round((y - r_i)/60)``
    the whole periods of its count to correct; or - for a short (EMI) mask, with no count
    to correct, once the local predictor is warm - when it is within ``tol`` of the
    prediction and closer to it than the output (``near_pred``: the lone output sensor may
    be starting to stall at a gap). It is re-admitted after ``readmit`` agreeing samples
    (``confirm`` when ``near_pred``, for a short mask with no count to correct before
    the first consensus: the alarm is up until then although both agree, or when the
    agreement spans ``_READMIT_SPAN_DEG`` of travel, at speed); after a gap zone
    or with a count to correct the agreement must also span ``_READMIT_TRAVEL_DEG`` of
    travel (a sensor standing still in a gap may agree by chance, modulo 60°, for any
    number of samples). No count correction while the sensor's converter carries a spike
    correction of its own (its value is not its raw reading): the spike ends when its
    phase leaves the edge window, and a count corrected by it would be a period off then."""
    for i in range(2):
        if st[_ST_MASKED + i] == 1:
            diff = y - r[i]
            delta = int(np.round(diff / 60.0))
            e_pred = abs(pred - r[i])
            near_pred = (
                delta == 0
                and st[_ST_LOCAL_RUN] >= _LOCAL_WARMUP_SAMPLES
                and n - st[_ST_MASKED_AT + i] <= readmit + _EMI_MASK_SAMPLES
                and e_pred < min(tol, abs(pred - y))
            )
            if abs(diff - 60.0 * delta) < tol or near_pred:
                if st[_ST_AGREE_RUN + i] == 0:
                    sf[_SF_RUN_FROM + i] = pred  # where this agreement run began
                st[_ST_AGREE_RUN + i] += 1
                short = delta == 0 and n - st[_ST_MASKED_AT + i] <= readmit + _EMI_MASK_SAMPLES
                moved = short or abs(pred - sf[_SF_RUN_FROM + i]) >= _READMIT_TRAVEL_DEG
                quick = (
                    near_pred
                    or (short and st[_ST_CONSENSUS] == 0)
                    or abs(pred - sf[_SF_RUN_FROM + i]) >= _READMIT_SPAN_DEG
                )
                carried = np.floor(u[i] / 60.0) != counts[i]
                if (
                    st[_ST_AGREE_RUN + i] >= (confirm if quick else readmit)
                    and moved
                    and not (delta != 0 and carried)
                ):
                    gap = delta != 0 or n - st[_ST_MASKED_AT + i] > readmit + _EMI_MASK_SAMPLES
                    _readmit(st, sf, i, delta, gap, pred, spac, n, ev, n_ev)
            else:
                st[_ST_AGREE_RUN + i] = 0


@njit(cache=True, inline="always")
def _readmit_in_coast(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], u: tuple[float, float],
    counts: tuple[int, int], pred: float, tol: float, n: int, readmit: int, confirm: int,
    max_coast: int, dv_max: float, spac: float, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Re-admit masked sensors against the prediction while coasting.

    A sensor masked for an EMI hit is compared with the prediction plus the track's lag
    behind the lone sensor before the coast (the lone track follows slowly, so it lags an
    acceleration): it comes back to where it was relative to the track, no more, after
    ``confirm`` samples, unless it is whole periods off the prediction (a count lost at a
    gap, which at speed passes within those samples: re-synchronised as below once the
    agreement spans ``_READMIT_SPAN_DEG``). A sensor back from a gap zone may have lost a
    count there: it is
    re-synchronised to the prediction by whole periods, after ``readmit`` samples (it may
    be standing in the gap, agreeing by chance modulo 60°; ``confirm`` if the agreement
    spans ``_READMIT_SPAN_DEG`` of travel), over ``_READMIT_TRAVEL_DEG`` of
    travel with a count to correct, and not while its converter carries a spike correction.
    The prediction is a reference while the coast is short (``max_coast``), or for as long
    as it cannot have drifted by half the tolerance at the acceleration limit,
    ``dv_max k²/2 + _COAST_V_STD_DEG k < tol/2`` after ``k`` samples (at speed a coast over
    both sensors' zones lasts longer than ``max_coast`` samples but only a few mm)."""
    for i in range(2):
        if st[_ST_MASKED + i] == 1:
            short = n - st[_ST_MASKED_AT + i] <= readmit + _EMI_MASK_SAMPLES
            # whole periods off the prediction is a count lost at a gap, not an EMI hit
            # (which leaves the count as it was) - once it holds over a period of travel
            # (at speed a gap zone passes well within an EMI mask's samples)
            lost = short and np.round((pred - r[i]) / 60.0) != 0
            if lost:
                short = False
            lag = sf[_SF_LONE_LAG] if short else 0.0
            diff = pred + lag - r[i]
            delta = 0 if short else int(np.round(diff / 60.0))
            k_c = float(st[_ST_COAST_RUN])
            drift_c = 0.5 * dv_max * k_c * k_c + _COAST_V_STD_DEG * k_c
            reference = st[_ST_COAST_RUN] <= max_coast or drift_c < 0.5 * tol
            if reference and abs(diff - 60.0 * delta) < tol:
                if st[_ST_AGREE_RUN + i] == 0:
                    sf[_SF_RUN_FROM + i] = pred  # where this agreement run began
                st[_ST_AGREE_RUN + i] += 1
                resync_ok = delta == 0 or (
                    abs(pred - sf[_SF_RUN_FROM + i]) >= _READMIT_TRAVEL_DEG
                    and np.floor(u[i] / 60.0) == counts[i]
                )
                spanned = abs(pred - sf[_SF_RUN_FROM + i]) >= _READMIT_SPAN_DEG
                need = confirm if short or spanned else readmit
                if st[_ST_AGREE_RUN + i] >= need and resync_ok and (spanned or not lost):
                    _readmit(st, sf, i, delta, not short, pred, spac, n, ev, n_ev)
            else:
                st[_ST_AGREE_RUN + i] = 0


@njit(cache=True, inline="always")
def _pair_overrules(
    st: np.ndarray, sf: np.ndarray, r1: float, r2: float, u1: float, u2: float, pred: float,
    y: float, active: int, tol: float, n: int, readmit: int, confirm: int, max_coast: int,
    dv_max: float, edge_window: float, spac: float, gate_deg: float, ev: np.ndarray,
    n_ev: np.ndarray,
) -> tuple[float, float, float, float, int]:  # pragma: no cover - compiled  # fmt: skip
    """``(r1, r2, pred, y, active)``: two masked sensors that agree with each other, and
    not with the prediction, overrule it while coasting (it drifted).

    Only where the pair disagrees with the prediction (``|(r_1 + r_2)/2 - r̂| >= tol``, or
    a long coast): in a short coast a pair that agrees with the prediction comes back
    against it, and the samples of a common-mode hit (both thrown alike) must not count
    towards the pair's run. After ``confirm`` samples (``readmit`` after a long coast,
    when the alarm is up until then) both are re-admitted as they are, the track learns
    the speed again and the local predictor restarts from them (event
    ``readmit-unreferenced``) - unless:

    - the pair is a whole number of periods off a prediction that cannot have drifted that
      far, ``drift = tol + dv_max k²/2 + _COAST_V_STD_DEG k < 20°`` after ``k`` samples
      (within ``drift`` plus what ``gate_deg`` allows beyond ``tol``):
      both carry a count error (one lost at a gap by a sensor that was never re-admitted,
      the other masked before it could be, then the other's at the same gap: zones never
      overlap, so two counts are never lost at once) and their counts are corrected to the
      prediction - but near the phase edge (``edge_window``) it may instead be a count
      spike on both, which passes: no overrule until it does;
    - in a short coast the pair is farther off the prediction than it can have drifted
      (and not by whole periods): a common-mode hit that lasts, the coast goes on (and
      raises the alarm if it lasts ``max_coast`` samples)."""
    pair_off = st[_ST_COAST_RUN] > max_coast or abs(0.5 * (r1 + r2) - pred) >= tol
    if not (abs(r1 - r2) < tol and pair_off):
        st[_ST_PAIR_RUN] = 0
        return r1, r2, pred, y, active
    st[_ST_PAIR_RUN] += 1
    need = confirm if st[_ST_COAST_RUN] <= max_coast else readmit
    k_per = np.round((pred - r1) / 60.0)
    drift = (
        tol
        + 0.5 * dv_max * st[_ST_COAST_RUN] * st[_ST_COAST_RUN]
        + _COAST_V_STD_DEG * st[_ST_COAST_RUN]
    )
    # whole periods off within the gate: a sensor's own error against the smooth
    # prediction (its phase ripple within a period, common to both, at speed ±1°) is not
    # in their disagreement's tolerance
    whole = (
        k_per != 0
        and abs(pred - r1 - 60.0 * k_per) < drift + max(gate_deg - tol, 0.0)
        and drift < 20.0
    )
    at_edge = min(_edge_distance(u1), _edge_distance(u2)) < edge_window
    jumped = st[_ST_COAST_RUN] <= max_coast and not whole and abs(0.5 * (r1 + r2) - pred) >= drift
    if (
        st[_ST_PAIR_RUN] >= need
        and st[_ST_MASKED] == 1
        and st[_ST_MASKED + 1] == 1
        and not (whole and at_edge)
        and not jumped
    ):
        if whole:
            for i in range(2):
                st[_ST_CORRECTION + i] += int(k_per)
                emit(ev, n_ev, n, EventKind.COUNT_CORRECTION, i + 1, int(k_per))
            r1 += 60.0 * k_per
            r2 += 60.0 * k_per
        for i in range(2):
            if st[_ST_MASKED + i] == 1 and n - st[_ST_MASKED_AT + i] > readmit + _EMI_MASK_SAMPLES:
                _record_gap_zone(sf, i, pred, spac)
        st[_ST_MASKED] = 0
        st[_ST_MASKED + 1] = 0
        st[_ST_COAST_RUN] = 0
        st[_ST_TRACK_UPDATES] = 0  # learn the speed again before trusting the prediction
        active = 1
        y = r1
        pred = r1
        sf[_SF_LOCAL_X] = r1 - sf[_SF_LOCAL_V]  # the local predictor restarts from them too
        emit(ev, n_ev, n, EventKind.READMIT_UNREFERENCED, 0, 0)
    return r1, r2, pred, y, active


@njit(cache=True, inline="always")
def _update_track(
    st: np.ndarray, sf: np.ndarray, r: tuple[float, float], chosen: int, agree: bool,
    held: bool, y: float, pred: float, n: int, alpha: float, alpha_lone: float, beta: float,
    dv_max: float,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """The slow track: constant velocity, acceleration-limited.

    ``x = r̂ + g (m - r̂)``, ``v += clip(β (m - r̂), ±dv_max)``, fed with gain ``alpha`` the
    sensor that cannot be entering a gap while the two agree (not their mean: it carries
    half the other one's stall, under ``tol``, into the track), ``alpha_lone`` a lone
    sensor (so a slowly stalling lone sensor drifts away from it; the lone sensor's mean
    lead over the track is learnt, gain ``_LONE_LAG_GAIN``), and nothing while they
    disagree, the output coasts, or a held EMI hit (in its warm-up the track would take
    the hit as its position and slope). For its first ``_WARMUP_SAMPLES`` agreeing samples
    the velocity is the mean slope since the first one, before the acceleration limit
    applies (a sensor's phase ripples within a period, so a fast tracker would end its
    warm-up on a ripple)."""
    lone = False
    if held:
        gain = 0.0
        meas = pred
    elif agree:
        gain = alpha
        meas = r[chosen - 1]
    elif chosen != 0 and (st[_ST_MASKED] + st[_ST_MASKED + 1]) == 1:
        gain = alpha_lone
        meas = y
        lone = True
    else:
        gain = 0.0
        meas = pred
    resid = meas - pred
    sf[_SF_TRACK_X] = pred + gain * resid
    if lone:
        sf[_SF_LONE_LAG] += _LONE_LAG_GAIN * (resid - sf[_SF_LONE_LAG])
    elif agree:
        sf[_SF_LONE_LAG] = 0.0
    if gain > 0.0:
        if agree and st[_ST_TRACK_UPDATES] < _WARMUP_SAMPLES:
            if st[_ST_TRACK_UPDATES] == 0:
                sf[_SF_TRACK_FIRST] = meas
                st[_ST_TRACK_FIRST_AT] = n
            st[_ST_TRACK_UPDATES] += 1
            if n > st[_ST_TRACK_FIRST_AT]:
                sf[_SF_TRACK_V] = (meas - sf[_SF_TRACK_FIRST]) / (n - st[_ST_TRACK_FIRST_AT])
            sf[_SF_TRACK_X] = meas
        else:
            sf[_SF_TRACK_V] += min(max(beta * resid, -dv_max), dv_max)


@njit(cache=True, inline="always")
def _update_local(
    st: np.ndarray, sf: np.ndarray, y: float, snap: bool, had_consensus: bool, alarm: bool,
    n: int, step_max: float, tol_min: float, sig_a: float,
) -> bool:  # pragma: no cover - compiled  # fmt: skip
    """The local α-β predictor of the output, and the start-up excursion; returns whether
    this sample is part of an excursion.

    ``e = y - (x_loc + v_loc)``, ``x_loc += v_loc + _LOCAL_ALPHA e`` (or ``y`` on a
    snap), ``v_loc += _LOCAL_BETA e``. Start-up, before the local predictor knows the
    speed: an output step between consecutive samples larger than ``step_max`` (the
    travel at the speed limit plus ``2 tol_min``) from a trusted output (the first
    consensus may well be far from an untrusted start) is an EMI hit on both sensors
    (they agreed on it): the alarm is raised until the output has moved plausibly for
    the local warm-up again - or until it comes back, at most ``_SPIKE_HOLD + 1`` samples
    later, within a plausible travel of where it was before the first implausible step:
    that excursion was the hit (an EMI hit lasts 1-2 samples), the local predictor
    restarts from its two ends and the alarm ends. σ_loc² (gain ``sig_a``) learns from
    trusted outputs only - not while held, before the first consensus, nor from a start-up
    hit's excursion and its end (the local predictor restarts there): a hit it learnt
    would hide the next one."""
    lres = y - (sf[_SF_LOCAL_X] + sf[_SF_LOCAL_V])
    sf[_SF_LOCAL_X] = y if snap else sf[_SF_LOCAL_X] + sf[_SF_LOCAL_V] + _LOCAL_ALPHA * lres
    sf[_SF_LOCAL_V] += _LOCAL_BETA * lres
    excursion = (
        st[_ST_LOCAL_RUN] < _LOCAL_WARMUP_SAMPLES
        and had_consensus
        and abs(y - sf[_SF_PREV_OUT]) > step_max
    )
    if excursion:
        k_back = n - st[_ST_BEFORE_STEP_AT]
        back = (
            st[_ST_EXCURSION] == 1
            and k_back <= _SPIKE_HOLD + 1
            and abs(y - sf[_SF_BEFORE_STEP]) <= k_back * (step_max - 2.0 * tol_min) + 2.0 * tol_min
        )
        if back:
            st[_ST_EXCURSION] = 0
            sf[_SF_LOCAL_X] = y
            sf[_SF_LOCAL_V] = (y - sf[_SF_BEFORE_STEP]) / k_back
        elif st[_ST_EXCURSION] == 0:
            sf[_SF_BEFORE_STEP] = sf[_SF_PREV_OUT]  # the last output before the excursion
            st[_ST_BEFORE_STEP_AT] = n - 1
            st[_ST_EXCURSION] = 1
        st[_ST_LOCAL_RUN] = 0
    elif st[_ST_LOCAL_RUN] < _LOCAL_WARMUP_SAMPLES:
        st[_ST_LOCAL_RUN] += 1
        if st[_ST_LOCAL_RUN] == _LOCAL_WARMUP_SAMPLES:
            st[_ST_EXCURSION] = 0
    if st[_ST_HOLD_RUN] == 0 and not alarm and not excursion:
        sf[_SF_LOCAL_VAR] += sig_a * (lres * lres - sf[_SF_LOCAL_VAR])
    return excursion


@njit(cache=True, inline="always")
def _write_output(
    st: np.ndarray, sf: np.ndarray, s: int, n: int, y: float, r1: float, r2: float,
    both_healthy: bool, active: int, shown: int, alarm: bool, out_r: np.ndarray,
    out_active: np.ndarray, out_alarm: np.ndarray, out_dev1: np.ndarray, out_dev2: np.ndarray,
    out_masked: np.ndarray, ev: np.ndarray, n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled  # fmt: skip
    """Keep the output history (the previous output, the ring of the last
    ``_SPIKE_REF_SAMPLES``, the disagreement while both were healthy), emit
    ``alarm-on``/``alarm-off`` where the alarm changes, and write sample ``s``'s
    outputs: ``y``, the shown sensor, the alarm, each sensor's deviation ``|r_i - y|``,
    the masks."""
    sf[_SF_PREV_OUT] = y
    sf[_SF_OUT_RING + n % _SPIKE_REF_SAMPLES] = y
    if both_healthy:
        sf[_SF_BOTH_D] = r1 - r2
        st[_ST_BOTH_AT] = n
    if alarm and st[_ST_ALARM] == 0:
        emit(ev, n_ev, n, EventKind.ALARM_ON, 0, 0)
    elif not alarm and st[_ST_ALARM] == 1:
        emit(ev, n_ev, n, EventKind.ALARM_OFF, active, 0)
    st[_ST_ALARM] = 1 if alarm else 0
    st[_ST_ACTIVE] = active
    out_r[s] = y
    out_active[s] = shown
    out_alarm[s] = alarm
    out_dev1[s] = abs(r1 - y)
    out_dev2[s] = abs(r2 - y)
    out_masked[s, 0] = st[_ST_MASKED] == 1
    out_masked[s, 1] = st[_ST_MASKED + 1] == 1
    st[_ST_INDEX] = n + 1


# NO_REFCOUNT: the kernel allocates nothing, and without numba's reference counting the
# state and output arrays its inlined helpers take cost nothing to pass. With it, numba
# increfs and decrefs each array argument at every inlined call, and LLVM's refcount
# pruning leaves about 30 such atomic pairs per sample in place (2.3x the run time).
@njit(cache=True, **NO_REFCOUNT)  # type: ignore[call-overload]  # (numba's stubs omit _nrt)
def _vote_kernel(
    u1: np.ndarray,
    u2: np.ndarray,
    off2: np.ndarray,
    off_known: np.ndarray,
    n1: np.ndarray,
    n2: np.ndarray,
    open1: np.ndarray,
    open2: np.ndarray,
    edge_window: float,
    spacing: int,
    modulus: int,
    readmit: int,
    confirm: int,
    max_coast: int,
    gate_deg: float,
    k_sigma: float,
    tol_min: float,
    tol_max: float,
    step_max_arr: np.ndarray,
    step_cap: float,
    gains: np.ndarray,
    st: np.ndarray,
    sf: np.ndarray,
    out_r: np.ndarray,
    out_active: np.ndarray,
    out_alarm: np.ndarray,
    out_dev1: np.ndarray,
    out_dev2: np.ndarray,
    out_masked: np.ndarray,
    ev: np.ndarray,
    n_ev: np.ndarray,
) -> None:  # pragma: no cover - compiled
    """The voting rule (module docstring) over one block, sample by sample, one helper
    per step of the rule.

    ``st`` (int64) and ``sf`` (float64) are the switcher's state, laid out by
    ``_ST_FIELDS`` and ``_SF_FIELDS`` (name, slots, meaning: the legend);
    ``gains`` holds the ``_GAIN_NAMES``. Outputs go to ``out_*``, events to ``ev``
    (their number in ``n_ev[0]``).
    """
    alpha, alpha_lone, beta = gains[_G_ALPHA], gains[_G_ALPHA_LONE], gains[_G_BETA]
    dv_max, sig_a, edge_misalign = gains[_G_DV_MAX], gains[_G_SIGMA_A], gains[_G_EDGE_MISALIGN]
    spac = 60.0 * spacing
    for s in range(u1.shape[0]):
        n = st[_ST_INDEX]
        step_max, travel = _step_limits(st, step_max_arr[s], step_cap, tol_min)
        if off_known[s] == 0 and st[_ST_STARTED] == 0:
            _offset_unknown(
                st, s, n, u1[s], u2[s], off2[s], spacing,
                out_r, out_active, out_alarm, out_dev1, out_dev2, out_masked, ev, n_ev,
            )  # fmt: skip
            continue
        start_open = _start_open(
            st, sf, n, u1[s], u2[s], off2[s], open1[s], open2[s], spacing, edge_misalign,
            travel, tol_min,
        )  # fmt: skip
        first = st[_ST_STARTED] == 0  # the first sample (of a fresh start)
        if first:
            _first_sample(st, sf, u1[s], u2[s], spacing, modulus, tol_min, k_sigma)
        had_consensus = st[_ST_CONSENSUS] == 1  # the previous output was trusted
        r1, r2 = _refer(st, u1[s], u2[s], off2[s], spacing)
        r = (r1, r2)
        # an open start that stayed at the edge, the two a period apart: the edge rule
        # tells which one is the spike
        ambiguous = st[_ST_AMBIGUOUS] == 1 and abs(r1 - r2) < 0.5 * 60.0
        # the track's prediction r̂ = x + v, the adaptive tolerance
        # tol = clip(k_sigma σ_d, tol_min, tol_max), and the gate (none until the track
        # has learnt the speed from agreeing sensors: it is no reference before)
        pred = sf[_SF_TRACK_X] + sf[_SF_TRACK_V]
        tol = min(max(k_sigma * np.sqrt(sf[_SF_D_VAR]), tol_min), tol_max)
        gate = gate_deg if st[_ST_TRACK_UPDATES] >= _WARMUP_SAMPLES else np.inf
        plausible1, plausible2, jerk1, jerk2 = _plausibility(
            st, sf, r1, r2, n, first, travel, tol_min
        )
        if st[_ST_CONSENSUS] == 0 and _edge_spike_at_start(
            u1[s], u2[s], n1[s], n2[s], spacing, st, edge_window, tol, off2[s]
        ):
            pred = _edge_spike_consensus(st, sf, r, n, readmit, ev, n_ev)
        elif st[_ST_CONSENSUS] == 0 and st[_ST_MASKED] + st[_ST_MASKED + 1] == 1 and not first:
            _readmit_before_consensus(st, r1, r2, n, tol, plausible1, plausible2, readmit, ev, n_ev)
        ok1 = st[_ST_MASKED] == 0
        ok2 = st[_ST_MASKED + 1] == 0
        active = st[_ST_ACTIVE]
        after_emi_hold = st[_ST_EMI_HOLD_RUN] > 0  # held over an EMI hit last sample
        lead = _lead_sensor(st, sf, pred, spac)
        chosen, agree, emi_hold = _vote(
            st, sf, r, ok1, ok2, pred, tol, gate, tol_min, lead, active, n, sig_a, gate_deg
        )
        _mask_inconsistent(st, sf, r, chosen, emi_hold, pred, tol, gate, n, readmit, ev, n_ev)
        snap = False
        if chosen != 0:
            y, held, snap = _sensor_output(
                st, sf, r, chosen, active, agree, emi_hold, after_emi_hold, pred, tol,
                tol_min, tol_max, gate_deg, jerk1, jerk2, n,
            )  # fmt: skip
            if chosen != active:
                # between two agreeing sensors it is a planned hand-over, not a switch
                kind = EventKind.HANDOVER if agree and active != 0 else EventKind.SWITCH
                emit(ev, n_ev, n, kind, chosen, active)
            active = chosen
            st[_ST_COAST_RUN] = 0
            st[_ST_PAIR_RUN] = 0
            _readmit_against_output(
                st, sf, r, (u1[s], u2[s]), (n1[s], n2[s]), y, pred, tol, n, readmit,
                confirm, spac, ev, n_ev,
            )  # fmt: skip
        else:
            held = False
            y, active = _coast(st, sf, pred, active, max_coast, n, ev, n_ev)
            _readmit_in_coast(
                st, sf, r, (u1[s], u2[s]), (n1[s], n2[s]), pred, tol, n, readmit, confirm,
                max_coast, dv_max, spac, ev, n_ev,
            )  # fmt: skip
            r1, r2, pred, y, active = _pair_overrules(
                st, sf, r1, r2, u1[s], u2[s], pred, y, active, tol, n, readmit, confirm,
                max_coast, dv_max, edge_window, spac, gate_deg, ev, n_ev,
            )  # fmt: skip
        _update_track(st, sf, r, chosen, agree, held, y, pred, n, alpha, alpha_lone, beta, dv_max)
        if agree:
            st[_ST_CONSENSUS] = 1
        # no consensus yet since the start: nothing is trusted (shown as active 0)
        shown = active if st[_ST_CONSENSUS] == 1 else 0
        alarm = shown == 0
        # a lone sensor with nothing to check it against yet (the track has fewer than
        # _EARLY_HOLD_SAMPLES agreeing samples, the local predictor is not warm), the
        # other one masked after they agreed, so fast that the lone one reaches the
        # place of that mask (a gap's, if it is one) one spacing on before the mask can
        # have told an EMI hit (readmit + _EMI_MASK_SAMPLES samples)
        masked_i = 0 if st[_ST_MASKED] == 1 else 1
        unchecked = (
            chosen != 0
            and st[_ST_MASKED] + st[_ST_MASKED + 1] == 1
            and st[_ST_MASKED_AT + masked_i] > st[_ST_TRACK_FIRST_AT]
            and spac < (readmit + _EMI_MASK_SAMPLES) * abs(sf[_SF_TRACK_V])
            and st[_ST_WARM_ONCE] == 0
            and st[_ST_TRACK_UPDATES] < _EARLY_HOLD_SAMPLES
            and st[_ST_LOCAL_RUN] < _LOCAL_WARMUP_SAMPLES
        )
        _update_local(st, sf, y, snap, had_consensus, alarm, n, step_max, tol_min, sig_a)
        if st[_ST_EXCURSION] == 1 or start_open or ambiguous or unchecked:
            shown = 0
            alarm = True
        _write_output(
            st, sf, s, n, y, r1, r2, ok1 and ok2, active, shown, alarm,
            out_r, out_active, out_alarm, out_dev1, out_dev2, out_masked, ev, n_ev,
        )  # fmt: skip


class VotingSwitcher(Stage):
    """Two sensors plus a motion prediction vote; a distorted sensor is masked at once.

    Parameters
    ----------
    sensor_spacing_periods
        Calibrated offset between the sensors [tooth-slot periods].
    count_modulus
        Firmware counter modulus [counts].
    gate_deg
        A sensor matches the prediction when within this [deg].
    k_sigma, tol_min_deg, tol_max_deg
        Agreement tolerance ``clip(k_sigma σ_d, tol_min, tol_max)`` from the running RMS
        disagreement σ_d of the two healthy sensors [-, deg, deg].
    readmit_samples
        Agreeing samples before a masked sensor is re-admitted [samples].
    confirm_samples
        During a short coast, samples a masked sensor must agree with the prediction to
        end the coast [samples].
    max_coast_samples
        Samples of coasting on the prediction before ``alarm`` [samples].
    track_alpha, track_alpha_lone, track_beta
        Position gain of the track while both sensors agree, position gain with one sensor,
        velocity gain [-].
    max_accel_mps2
        Largest acceleration the track may follow [m/s²].
    max_speed_mps
        Largest speed of use [m/s]; None: what the sample period allows,
        ``MAX_PERIODS_PER_SAMPLE`` (0.6) tooth-slot periods per sample (103 m/s at 86 mm
        and 500 µs). Faster - both raw counts moving more than this speed allows over 20 samples,
        plus 2 counts - is ``alarm`` with no active sensor (event ``over-speed`` where it
        begins): the rules are not made for it, and an alarm is better than a silently
        wrong count. At start-up, before
        the local predictor knows the speed, an output step between consecutive samples
        larger than this speed's travel plus ``2 tol_min_deg`` is an EMI hit on both sensors:
        ``alarm`` until the output has moved plausibly for 20 samples.
    tooth_slot_period_mm, sample_period_s
        Geometry and timing that convert ``max_accel_mps2`` and ``max_speed_mps`` to
        degrees per sample.
    spike_tolerance_deg, spike_edge_window_deg
        Edge-spike removal of the converter (paper A §2).
    count_edge_misalignment_deg
        How far from its phase wrap a sensor's count edge may lie [deg]: the slight
        misalignment of phase and count edges (paper A §2) plus the counter's hysteresis.
        A recording that starts with both phases this close to the edge is ``alarm`` until
        a phase has left it (both counts may be a period off the same way, which only the
        motion tells). 2.5° covers the simulator's sensors (a count a period off only
        within 1.99° of the edge); a sensor whose edge offset is known to be smaller
        shortens that start-up alarm. Must be below ``spike_edge_window_deg``.
    pair_offset_deg
        Starting value of the pair's fractional phase offset ``δ`` [deg] (sensor 2 plus
        ``60 S`` plus ``δ`` reads sensor 1); None: acquired from the data. Either way it
        is tracked online by :class:`~maglev_spd.longstator.pair_offset.PairOffsetEstimator`
        and used wherever the two sensors are compared or handed over.

    Notes
    -----
    ``process(s1_phase, s1_count, s2_phase, s2_count)`` returns the same keys as
    :class:`~maglev_spd.longstator.switching.PaperSwitcher`; ``statistic1/2`` are the
    sensors' deviations from the output [deg], ``flag1/2`` whether each is masked, and
    ``pair_offset_deg`` the offset ``δ`` applied to sensor 2 at each sample [deg]; the
    estimator's acquisitions are events ``pair-offset-acquired`` / ``-reacquired`` with
    the new ``δ`` in millidegrees as their value.
    Latency 0 samples.
    """

    latency_samples = 0

    def __init__(
        self,
        sensor_spacing_periods: int = 3,
        count_modulus: int = 65536,
        gate_deg: float = 6.0,
        k_sigma: float = 6.0,
        tol_min_deg: float = 1.5,
        tol_max_deg: float = 5.0,
        readmit_samples: int = 8,
        confirm_samples: int = 3,
        max_coast_samples: int = 10,
        track_alpha: float = 0.3,
        track_alpha_lone: float = 0.02,
        track_beta: float = 0.02,
        max_accel_mps2: float = 3.0,
        max_speed_mps: float | None = None,
        tooth_slot_period_mm: float = 86.0,
        sample_period_s: float = 5e-4,
        spike_tolerance_deg: float = 12.0,
        spike_edge_window_deg: float = 12.0,
        count_edge_misalignment_deg: float = _COUNT_EDGE_MISALIGNMENT_DEG,
        pair_offset_deg: float | None = None,
    ) -> None:
        if not 0 < count_edge_misalignment_deg < spike_edge_window_deg:
            raise InputError(
                f"count_edge_misalignment_deg={count_edge_misalignment_deg}: must be > 0 and "
                f"below spike_edge_window_deg={spike_edge_window_deg} [deg]"
            )
        if not 0 < tol_min_deg <= tol_max_deg:
            raise InputError(f"need 0 < tol_min_deg={tol_min_deg} <= tol_max_deg={tol_max_deg}")
        if gate_deg <= 0 or readmit_samples < 1 or max_coast_samples < 0:
            raise InputError("gate_deg > 0, readmit_samples >= 1, max_coast_samples >= 0")
        self.sensor_spacing_periods = int(sensor_spacing_periods)
        self.count_modulus = int(count_modulus)
        self.gate_deg = float(gate_deg)
        self.k_sigma = float(k_sigma)
        self.tol_min_deg = float(tol_min_deg)
        self.tol_max_deg = float(tol_max_deg)
        self.readmit_samples = int(readmit_samples)
        self.confirm_samples = int(confirm_samples)
        self.max_coast_samples = int(max_coast_samples)
        self.track_alpha = float(track_alpha)
        self.track_alpha_lone = float(track_alpha_lone)
        self.track_beta = float(track_beta)
        if max_speed_mps is None:  # what the sample period allows
            max_speed_mps = MAX_PERIODS_PER_SAMPLE * tooth_slot_period_mm * 1e-3 / sample_period_s
        if max_speed_mps <= 0:
            raise InputError(f"max_speed_mps={max_speed_mps}: must be > 0 [m/s]")
        self.max_accel_mps2 = float(max_accel_mps2)
        self.max_speed_mps = float(max_speed_mps)
        self.tooth_slot_period_mm = float(tooth_slot_period_mm)
        self.sample_period_s = float(sample_period_s)
        # a [m/s²] -> velocity change per sample in deg/sample: a dt² · 60 / τ
        dv_max = max_accel_mps2 * sample_period_s**2 * 60.0 / (tooth_slot_period_mm * 1e-3)
        # the largest plausible step of the output between two samples [deg]: the travel
        # at max_speed_mps, v dt · 60 / τ, plus twice the agreement tolerance for the noise
        # the speed guard's limit: max_speed_mps in tooth-slot periods per sample
        self._periods_per_sample = max_speed_mps * sample_period_s / (tooth_slot_period_mm * 1e-3)
        self._step_max_deg = 2.0 * self.tol_min_deg + max_speed_mps * sample_period_s * 60.0 / (
            tooth_slot_period_mm * 1e-3
        )
        self.count_edge_misalignment_deg = float(count_edge_misalignment_deg)
        gains = {
            "alpha": track_alpha,
            "alpha_lone": track_alpha_lone,
            "beta": track_beta,
            "dv_max": dv_max,
            "sigma_a": 0.01,  # gain of the disagreement's and the local residual's variances
            "edge_misalign": count_edge_misalignment_deg,
        }
        self._gains = np.array([gains[k] for k in _GAIN_NAMES])
        self._gains.setflags(write=False)
        self.spike_tolerance_deg = float(spike_tolerance_deg)
        self.spike_edge_window_deg = float(spike_edge_window_deg)
        self._conv = [
            PhaseConverter(count_modulus, spike_tolerance_deg, spike_edge_window_deg, "motion")
            for _ in range(2)
        ]
        self.pair_offset_deg = None if pair_offset_deg is None else float(pair_offset_deg)
        self._offset = PairOffsetEstimator(self.sensor_spacing_periods, self.pair_offset_deg)
        self._edges = [CountEdgeEstimator(count_modulus) for _ in range(2)]
        super().__init__()

    @property
    def pair_offset_estimate_deg(self) -> float:
        """The current estimate of the pair's fractional offset ``δ`` [deg] (NaN until
        acquired)."""
        return self._offset.offset_deg

    @property
    def pair_offset_std_deg(self) -> float:
        """RMS residual of the pair's disagreement about ``δ`` [deg]."""
        return self._offset.offset_std_deg

    @property
    def count_edges(self) -> tuple[CountEdgeEstimate | None, CountEdgeEstimate | None]:
        """Each sensor's count edge learnt online (offset from the phase wrap, register
        lag; :class:`~maglev_spd.longstator.count_edge.CountEdgeEstimator`): None until
        it has seen enough count steps."""
        return (self._edges[0].estimate, self._edges[1].estimate)

    @property
    def absolute_count_uncertainty_periods(self) -> int:
        """Whole periods by which the output's absolute count may be low from the start
        (0: it is right); an upper bound.

        A count register that lags its phase register by ``L`` samples (plus one for the
        comparators' hysteresis) reads the count of that travel back: at the recording's
        first sample, which sets the output's count origin, up to
        ``ceil((|v| (L + 1) - w) / 60)`` periods low, ``v`` the speed where the vote
        starts [deg/sample] and ``w`` the converter's edge window
        (``spike_edge_window_deg``: a lag within it is told at the start). Relative counts
        (and slips) are unaffected. ``L`` is the learnt lag (:meth:`learnt_register_lag`)
        where the count edges tell it, else :data:`MAX_REGISTER_LAG_SAMPLES`."""
        v = float(self._state["v_start"][0])
        if not np.isfinite(v):
            return 0
        worst = 0
        for i in range(2):
            lag = self.learnt_register_lag(i)
            lag = MAX_REGISTER_LAG_SAMPLES if lag is None else lag
            reach = abs(v) * (lag + 1.0)
            if reach > self.spike_edge_window_deg:
                need = (reach - self.spike_edge_window_deg) / 60.0
                worst = max(worst, int(np.ceil(need - 1e-9)))
        return worst

    def learnt_register_lag(self, sensor: int) -> float | None:
        """Sensor ``sensor``'s (0-based) register lag [samples] as far as its count edge
        tells it: the learnt lag plus two standard deviations, or None where the fit cannot
        tell it - at a constant speed lag and edge offset are one number; an estimate off
        the physical range (edge within 15° of the wrap, lag 0 to
        :data:`MAX_REGISTER_LAG_SAMPLES`), or uncertain by a quarter sample or more, is
        that; and at speed the phase at a count step (known modulo a period) wraps."""
        e = self.count_edges[sensor]
        if e is None or e.register_lag_std_samples >= 0.25 or abs(e.edge_offset_deg) > 15.0:
            return None
        if not -0.5 <= e.register_lag_samples <= MAX_REGISTER_LAG_SAMPLES + 0.5:
            return None
        lag = min(max(e.register_lag_samples + 2.0 * e.register_lag_std_samples, 0.0), 3.0)
        v = float(self._state["v_start"][0])
        if np.isfinite(v) and abs(v) * (lag + 1.0) >= 30.0:
            return None
        return lag

    def summary_lines(self) -> list[str]:
        """What the switcher learnt about the pair, for a command's summary."""
        lines = []
        for i, e in enumerate(self.count_edges, start=1):
            if e is None:
                lines.append(f"sensor {i} count edge: not learnt (too few count steps)")
            else:
                lines.append(
                    f"sensor {i} count edge learnt: {e.edge_offset_deg:+.2f} +- "
                    f"{e.edge_offset_std_deg:.2f} deg from the phase wrap, register lag "
                    f"{e.register_lag_samples:.2f} +- {e.register_lag_std_samples:.2f} "
                    f"samples ({e.count_steps} count steps)"
                )
        k = self.absolute_count_uncertainty_periods
        if k:
            lines.append(
                f"absolute count: may be up to {k} period(s) low from the start (a count "
                "register lagging its phase at speed); relative counts are unaffected"
            )
        return lines

    def _substages(self) -> dict[str, Stage]:
        return {
            "conv0": self._conv[0],
            "conv1": self._conv[1],
            "offset": self._offset,
            "edge0": self._edges[0],
            "edge1": self._edges[1],
        }

    def _reset(self) -> None:
        self._state = {
            "st": np.zeros(_ST_SIZE, np.int64),
            "sf": np.zeros(_SF_SIZE),
            # the last _SPEED_WINDOW raw unwrapped counts of both sensors, and how many
            # samples have been seen (for the speed guard)
            "counts": np.zeros((2, _SPEED_WINDOW), np.int64),
            "seen": np.zeros(1, np.int64),
            "over": np.zeros(1, np.bool_),
            # the converters' speed where the vote first trusts its output [deg/sample]
            # (NaN: not yet) and each sensor's first phase [deg] (NaN: none seen yet)
            "v_start": np.full(1, np.nan),
            "phase0": np.full(2, np.nan),
        }

    def _over_speed(self, n1: np.ndarray, n2: np.ndarray) -> np.ndarray:
        """Where both raw counts moved farther over the last ``_SPEED_WINDOW`` samples than
        ``max_speed_mps`` allows (plus 2 counts: quantisation and a lost count)."""
        st = self._state
        w = _SPEED_WINDOW
        seen = int(st["seen"][0])
        limit = w * self._periods_per_sample + 2.0
        moved = []
        for i, cnt in enumerate((n1, n2)):
            hist = np.r_[st["counts"][i], cnt]
            d = np.abs(hist[w:] - hist[:-w]).astype(np.float64)
            # the first w samples of a recording have no full window yet
            d[: max(0, w - seen)] = 0.0
            moved.append(d)
            st["counts"][i] = hist[-w:]
        st["seen"][0] = seen + len(n1)
        return (moved[0] > limit) & (moved[1] > limit)

    def _plausible_steps(self, c1: Outputs, c2: Outputs) -> np.ndarray:
        """The largest plausible step of a sensor per sample [deg]: twice ``tol_min`` plus
        the travel at the converters' measured speed (the larger of the two, plus 20 % and
        2° per sample for its error and the acceleration), at most the travel at
        ``max_speed_mps``: before the local predictor knows the speed, a common-mode hit
        larger than that is implausible at the speed the train is going, not only at the
        largest speed of use."""
        v = np.maximum(np.abs(c1["velocity_deg"]), np.abs(c2["velocity_deg"]))
        travel = np.minimum(1.2 * v + 2.0, self._step_max_deg - 2.0 * self.tol_min_deg)
        return 2.0 * self.tol_min_deg + travel

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(s1_phase, s1_count, s2_phase, s2_count)``."""
        if len(arrays) != 4:
            raise InputError("process takes s1_phase, s1_count, s2_phase, s2_count")
        if len({len(a) for a in arrays}) != 1:
            raise InputError("all four arrays must have one length")
        c1 = self._conv[0].process(arrays[0], arrays[1])
        c2 = self._conv[1].process(arrays[2], arrays[3])
        self._edges[0].process(arrays[0], arrays[1])
        self._edges[1].process(arrays[2], arrays[3])
        if len(arrays[0]) and np.isnan(self._state["phase0"][0]):
            self._state["phase0"][:] = (arrays[0][0], arrays[2][0])
        off = self._offset.process(c1["p_ha"], c2["p_ha"])
        over = self._over_speed(c1["count_unwrapped"], c2["count_unwrapped"])
        n = len(arrays[0])
        out_r = np.empty(n)
        active = np.empty(n, np.int8)
        alarm = np.empty(n, np.bool_)
        dev1 = np.empty(n)
        dev2 = np.empty(n)
        masked = np.empty((n, 2), np.bool_)
        ev = np.empty((4 * n + 8, 4), np.int64)
        n_ev = np.zeros(1, np.int64)
        _vote_kernel(
            c1["p_ha"],
            c2["p_ha"],
            off["pair_offset_deg"],
            off["pair_offset_known"],
            c1["count_unwrapped"],
            c2["count_unwrapped"],
            c1["start_open"],
            c2["start_open"],
            self.spike_edge_window_deg,
            self.sensor_spacing_periods,
            self.count_modulus,
            self.readmit_samples,
            self.confirm_samples,
            self.max_coast_samples,
            self.gate_deg,
            self.k_sigma,
            self.tol_min_deg,
            self.tol_max_deg,
            self._plausible_steps(c1, c2),
            self._step_max_deg,
            self._gains,
            self._state["st"],
            self._state["sf"],
            out_r,
            active,
            alarm,
            dev1,
            dev2,
            masked,
            ev,
            n_ev,
        )
        ev = ev[: n_ev[0]]
        if over.any() or self._state["over"][0]:
            # faster than max_speed_mps: the rules are not made for it - alarm, no sensor
            active[over] = 0
            alarm[over] = True
            prev = np.r_[self._state["over"][0], over[:-1]]
            start0 = int(self._state["seen"][0]) - n
            rise = np.flatnonzero(over & ~prev) + start0
            extra = np.column_stack(
                [
                    rise,
                    np.full(len(rise), EventKind.OVER_SPEED, np.int64),
                    np.zeros_like(rise),
                    np.zeros_like(rise),
                ]
            )
            ev = np.concatenate([ev, extra.astype(np.int64)])
            ev = ev[np.argsort(ev[:, 0], kind="stable")]
            self._state["over"][0] = over[-1] if n else self._state["over"][0]
        if len(off["event_index"]):  # the offset's acquisitions join the events, in order
            kinds = np.array(
                [
                    EventKind.PAIR_OFFSET_ACQUIRED if k == 1 else EventKind.PAIR_OFFSET_REACQUIRED
                    for k in off["event_kind"]
                ],
                np.int64,
            )
            extra = np.column_stack(
                [off["event_index"], kinds, np.full(len(kinds), 2), off["event_value"]]
            )
            ev = np.concatenate([ev, extra])
            ev = ev[np.argsort(ev[:, 0], kind="stable")]
        trusted = np.flatnonzero(~alarm) if np.isnan(self._state["v_start"][0]) else ev[:0, 0]
        if len(trusted):
            k = trusted[0]
            v1, v2 = c1["velocity_deg"][k], c2["velocity_deg"][k]
            self._state["v_start"][0] = v1 if abs(v1) >= abs(v2) else v2
        count = np.floor(out_r / 60.0).astype(np.int64)
        return {
            "phase_unwrapped_deg": out_r,
            "count": count,
            "phase_deg": out_r - 60.0 * count,
            "active": active,
            "alarm": alarm,
            "statistic1": dev1,
            "statistic2": dev2,
            "flag1": masked[:, 0].copy(),
            "flag2": masked[:, 1].copy(),
            "pair_offset_deg": off["pair_offset_deg"],
            "event_index": ev[:, 0].copy(),
            "event_kind": ev[:, 1].astype(np.int8),
            "event_sensor": ev[:, 2].astype(np.int8),
            "event_value": ev[:, 3].copy(),
        }
