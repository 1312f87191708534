"""The voting kernel's state layout, its constants and its packed parameters.

The kernel (:mod:`maglev_spd.longstator.voting_kernel`) keeps its state in two flat
arrays, ``st`` (int64) and ``sf`` (float64), so a block's loop allocates nothing and a
snapshot is two array copies. Each array is laid out by one legend (:data:`ST_LEGEND`,
:data:`SF_LEGEND`): a field's name, its number of slots, and what it holds, in slot
order. The ``ST_*`` / ``SF_*`` constants are the fields' first slots, unpacked in the
same order (a test checks that the names match); a per-sensor field has 2 slots,
``[ST_X + i]`` for sensor ``i + 1``. The kernel's scalar parameters travel packed in
``gains`` in the order :data:`GAIN_NAMES` (``G_*`` their indices).

The constants of the voting rule (module docstring of
:mod:`maglev_spd.longstator.voting`) live here too, so every step module reads one value.

Examples
--------
>>> ST_FIELDS[ST_ACTIVE][0], SF_FIELDS[1][0], GAIN_NAMES[G_DV_MAX]
('active', 'track_v', 'dv_max')
>>> ST_SIZE == sum(width for _, width, _ in ST_FIELDS)
True
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "COAST_V_STD_DEG",
    "CROSS_K_SIGMA",
    "DBAR_GAIN",
    "EARLY_HOLD_SAMPLES",
    "EMI_MASK_SAMPLES",
    "GAIN_NAMES",
    "G_ALPHA",
    "G_ALPHA_LONE",
    "G_BETA",
    "G_DV_MAX",
    "G_SIGMA_A",
    "LOCAL_ALPHA",
    "LOCAL_BETA",
    "LOCAL_WARMUP_SAMPLES",
    "LONE_LAG_GAIN",
    "ONSET_FRACTION",
    "ONSET_SAMPLES",
    "ONSET_SMOOTH_GAIN",
    "READMIT_SPAN_DEG",
    "READMIT_TRAVEL_DEG",
    "SAME_GAP_DEG",
    "SAME_GAP_NEAR_DEG",
    "SF_AGREE_D",
    "SF_BEFORE_STEP",
    "SF_BOTH_D",
    "SF_DBAR",
    "SF_D_SMOOTH",
    "SF_D_VAR",
    "SF_FIELDS",
    "SF_GAP_FROM",
    "SF_GAP_TO",
    "SF_LEGEND",
    "SF_LOCAL_V",
    "SF_LOCAL_VAR",
    "SF_LOCAL_X",
    "SF_LONE_LAG",
    "SF_MASKED_X",
    "SF_MASK_FROM",
    "SF_ONSET",
    "SF_OUT_RING",
    "SF_PLAUSIBLE",
    "SF_PREV_OUT",
    "SF_RUN_FROM",
    "SF_SIZE",
    "SF_STEP",
    "SF_TRACK_FIRST",
    "SF_TRACK_V",
    "SF_TRACK_X",
    "SPIKE_HOLD",
    "SPIKE_K_SIGMA",
    "SPIKE_REF_SAMPLES",
    "STANDSTILL_DEG",
    "STEADY_K_SIGMA",
    "ST_ACTIVE",
    "ST_AGREE_AT",
    "ST_AGREE_RUN",
    "ST_ALARM",
    "ST_AMBIGUOUS",
    "ST_BEFORE_STEP_AT",
    "ST_BOTH_AT",
    "ST_CLOSE_RUN",
    "ST_COAST_RUN",
    "ST_CONSENSUS",
    "ST_CORRECTION",
    "ST_CROSS_RUN",
    "ST_DIRECTION",
    "ST_EMI_HOLD_RUN",
    "ST_EXCURSION",
    "ST_FIELDS",
    "ST_HOLD_RUN",
    "ST_INDEX",
    "ST_LEGEND",
    "ST_LOCAL_RUN",
    "ST_MASKED",
    "ST_MASKED_AT",
    "ST_PAIR_RUN",
    "ST_PLAUSIBLE_AT",
    "ST_READMIT_AT",
    "ST_RIGHT_SENSOR",
    "ST_SIZE",
    "ST_STARTED",
    "ST_START_OPEN",
    "ST_TRACK_FIRST_AT",
    "ST_TRACK_UPDATES",
    "ST_WARM_ONCE",
    "WARMUP_SAMPLES",
]


WARMUP_SAMPLES = 50
EMI_MASK_SAMPLES = 5  # a mask lasting readmit + this is not a 1-2 sample EMI hit
SAME_GAP_DEG = 60.0  # the trailing sensor meets a gap within 1 period of 3τ behind
# ... and not more than this before its recorded zone: the recorded start is a few degrees
# after the true one (the stall reaches tol_min/2 there), and the other sensor's zone may
# end only ~13° before the trailing sensor's begins
SAME_GAP_NEAR_DEG = 10.0
ONSET_SAMPLES = 24  # close agreement this long marks "before a zone"
# ... within this fraction of tol_min: a gradual stall may stay under tol_min and pass
# through zero for 30-40° of travel before it grows (with tol_min itself the zone would be
# recorded that late, and the trailing sensor's window would open after its stall began)
ONSET_FRACTION = 0.5
# ... of the disagreement smoothed with this gain (about 4 samples), not of one sample: a
# pair whose disagreement noise is of the order of tol_min (σ_d ≈ 0.5°) rarely stays within
# it for ONSET_SAMPLES in a row, and a stale onset opens the trailing sensor's window
# while the leading one is still in its zone
ONSET_SMOOTH_GAIN = 0.25
READMIT_TRAVEL_DEG = 5.0  # re-admission after a gap zone needs this much travel (~7 mm)
# ... and an agreement over a whole period of travel needs only confirm_samples, not
# readmit_samples: a sensor stalled in a gap, its phase moving at another rate than the
# train, drifts out of the tolerance within a period; one that agrees over a period moves
# with the train (at speed, readmit_samples span several periods, and a coast over both
# sensors' zones would outlast max_coast_samples only for that)
READMIT_SPAN_DEG = 60.0
SPIKE_K_SIGMA = 3.0  # a jump of this many σ_loc (at least tol_min/2) is held: a hold is cheap
SPIKE_REF_SAMPLES = 4  # a jump back towards the output this many samples ago is not a hit
SPIKE_HOLD = 2  # samples a lone sensor's jump may be held on the local prediction
LOCAL_WARMUP_SAMPLES = 20  # the local α-β predictor settles on a ramp in about 10
# ... before that, the track's warm-up prediction (mean slope since the first agreement)
# is the reference for a common-mode hit once it has this many agreeing samples
EARLY_HOLD_SAMPLES = 10
LOCAL_ALPHA, LOCAL_BETA = 0.5, 0.1  # gains of the local α-β predictor of the output
LONE_LAG_GAIN = 0.1  # gain of the lone sensor's mean lead over the track (about 10 samples)
CROSS_K_SIGMA = 3.0  # a jump of the disagreement of this many σ is a hit on one sensor
STEADY_K_SIGMA = 2.0  # ... from a disagreement within this many σ of its slow mean
DBAR_GAIN = 0.02  # gain of the slow mean of the disagreement (about 50 samples)
COAST_V_STD_DEG = 0.01  # the track's velocity uncertainty in a coast [deg/sample]
STANDSTILL_DEG = 1e-3  # |track velocity| below this [deg/sample] keeps the last direction


# The kernel's state, one legend per array: a field's name, its number of slots, and what
# it holds, in slot order. The ``ST_*`` / ``SF_*`` constants below are the fields' first
# slots, unpacked in the same order (a test checks that the names match); a per-sensor
# field has 2 slots, ``[ST_X + i]`` for sensor ``i + 1``.
ST_LEGEND = """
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
                   only after WARMUP_SAMPLES of them)
track_first_at  1  index of the first of those updates
close_run       1  run of close agreement (smoothed disagreement below ONSET_FRACTION
                   tol_min)
consensus       1  1 once the two sensors have agreed (before that, nothing is trusted)
hold_run        1  samples the output has been held on the local prediction
agree_at        1  index of the last agreeing sample (its disagreement: SF_AGREE_D)
local_run       1  samples the local predictor has followed the output (its spike test
                   needs LOCAL_WARMUP_SAMPLES; not reset when the two sensors overrule
                   the track)
excursion       1  1 after an implausible start-up step (alarm until the output comes
                   back or the local predictor is warm again)
emi_hold_run    1  samples the output has been held over an EMI hit on the output sensor
                   while the other one can be entering a gap (0: no such hold)
before_step_at  1  index of the last output before the excursion's first step
plausible_at    2  index of the sensor's last plausible value (SF_PLAUSIBLE)
both_at         1  the last sample both sensors were unmasked at (SF_BOTH_D)
cross_run       1  samples the output has been the other sensor plus SF_DBAR (0: none)
right_sensor    1  0-based index of the right sensor found by edge_spike_at_start
readmit_at      2  index of the sensor's last re-admission
start_open      1  1 while both converters' starts are open and undecided
ambiguous       1  1 while both phases have stayed within their count edge's reach of the
                   wrap since the first sample
warm_once       1  1 once the track has learnt the speed since the (fresh) start
"""
SF_LEGEND = """
track_x      1  track position x [deg]
track_v      1  track velocity v [deg/sample]
d_var        1  disagreement variance σ_d² [deg²]
gap_from     2  track position where the sensor was last masked at a gap (it lost a
                count or stayed masked longer than an EMI hit) [deg]; +inf: none
                recorded
masked_x     2  track position where the sensor was last masked [deg]
track_first  1  the first agreeing measurement of the track's warm-up [deg]
gap_to       2  where the sensor was re-admitted after that gap [deg]; the gap zone is
                [SF_GAP_FROM + i, SF_GAP_TO + i]; -inf: none recorded
onset        1  the last place the two sensors agreed closely for a while [deg]
run_from     2  where the sensor's current agreement run began [deg]
local_x      1  local α-β predictor position [deg]
local_v      1  local α-β predictor velocity [deg/sample]
local_var    1  local predictor's residual variance σ_loc² [deg²]
agree_d      1  the last agreeing disagreement r1 - r2 [deg]
prev_out     1  the previous output [deg]
out_ring     4  the last SPIKE_REF_SAMPLES outputs, at n mod 4 [deg]
before_step  1  the last output before the excursion's first step [deg]
plausible    2  the sensor's referred value at its last plausible sample [deg]
dbar         1  slow mean d̄ of the disagreement r1 - r2 while the two agree [deg]
both_d       1  the disagreement at ST_BOTH_AT [deg]
step         2  the sensor's last step (NaN when its last sample was not plausible)
                [deg]
lone_lag     1  the mean lead of a lone sensor over the track (gain LONE_LAG_GAIN; 0
                once two sensors agree) [deg]
mask_from    2  where the sensor's current mask cluster began (mark_masked) [deg]
d_smooth     1  the disagreement r1 - r2 smoothed (gain ONSET_SMOOTH_GAIN) while both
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


ST_FIELDS = _fields(ST_LEGEND)
SF_FIELDS = _fields(SF_LEGEND)
#: the kernel's parameters packed in ``gains`` (read-only), in this order
GAIN_NAMES = ("alpha", "alpha_lone", "beta", "dv_max", "sigma_a")


def _offsets(fields: tuple[tuple[str, int, str], ...]) -> tuple[int, ...]:
    """Each field's first slot, in order, then the array's size."""
    starts = np.cumsum([0] + [width for _, width, _ in fields])
    return tuple(int(k) for k in starts)


(
    ST_STARTED,
    ST_ACTIVE,
    ST_ALARM,
    ST_INDEX,
    ST_MASKED,
    ST_CORRECTION,
    ST_AGREE_RUN,
    ST_COAST_RUN,
    ST_PAIR_RUN,
    ST_DIRECTION,
    ST_MASKED_AT,
    ST_TRACK_UPDATES,
    ST_TRACK_FIRST_AT,
    ST_CLOSE_RUN,
    ST_CONSENSUS,
    ST_HOLD_RUN,
    ST_AGREE_AT,
    ST_LOCAL_RUN,
    ST_EXCURSION,
    ST_EMI_HOLD_RUN,
    ST_BEFORE_STEP_AT,
    ST_PLAUSIBLE_AT,
    ST_BOTH_AT,
    ST_CROSS_RUN,
    ST_RIGHT_SENSOR,
    ST_READMIT_AT,
    ST_START_OPEN,
    ST_AMBIGUOUS,
    ST_WARM_ONCE,
    ST_SIZE,
) = _offsets(ST_FIELDS)
(
    SF_TRACK_X,
    SF_TRACK_V,
    SF_D_VAR,
    SF_GAP_FROM,
    SF_MASKED_X,
    SF_TRACK_FIRST,
    SF_GAP_TO,
    SF_ONSET,
    SF_RUN_FROM,
    SF_LOCAL_X,
    SF_LOCAL_V,
    SF_LOCAL_VAR,
    SF_AGREE_D,
    SF_PREV_OUT,
    SF_OUT_RING,
    SF_BEFORE_STEP,
    SF_PLAUSIBLE,
    SF_DBAR,
    SF_BOTH_D,
    SF_STEP,
    SF_LONE_LAG,
    SF_MASK_FROM,
    SF_D_SMOOTH,
    SF_SIZE,
) = _offsets(SF_FIELDS)
(G_ALPHA, G_ALPHA_LONE, G_BETA, G_DV_MAX, G_SIGMA_A) = range(len(GAIN_NAMES))
