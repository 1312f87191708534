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
- A lone sensor that reaches, one spacing on, the place where the other one's current
  mask began is held to ``tol`` of the prediction, not ``gate_deg``: at speed it gets
  there before the other one can be re-admitted, it is entering that same gap, and only
  the prediction checks it (a stall grows from zero through the gate's first degrees).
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
  ``READMIT_TRAVEL_DEG`` of travel (a count lost in its gap zone); the output is the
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
told - where the undecided one's first sample lay within its count edge's reach of the
wrap (below), as a count that led its wrap then must; so too, before the first
consensus, while one converter is undecided so and its sensor reads a whole period off
the other one. So too from the first sample while both phases stay within their
count edge's reach of the wrap (each sensor's own, learnt from its count steps by
:class:`~maglev_spd.longstator.count_edge.CountEdgeEstimator`, the configured
``count_edge_misalignment_deg`` until then) and the two agree: both counts may then be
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

from maglev_spd.config import switching_default, voting_default
from maglev_spd.errors import InputError
from maglev_spd.longstator.count_edge import EDGE_RANGE_DEG, CountEdgeEstimate, CountEdgeEstimator
from maglev_spd.longstator.events import EventKind
from maglev_spd.longstator.pair_offset import PairOffsetEstimator
from maglev_spd.longstator.preprocess import PhaseConverter
from maglev_spd.longstator.voting_kernel import vote_kernel
from maglev_spd.longstator.voting_state import GAIN_NAMES, SF_SIZE, ST_SIZE
from maglev_spd.stage import Outputs, Stage

__all__ = ["MAX_PERIODS_PER_SAMPLE", "MAX_REGISTER_LAG_SAMPLES", "VotingSwitcher"]

#: the default largest speed of use [tooth-slot periods per sample]: nearer a period per
#: sample, a sample's travel looks like a 60° count-edge spike to the converter
MAX_PERIODS_PER_SAMPLE = 0.6
_SPEED_WINDOW = 20  # samples over which the speed guard measures the raw counts' travel
#: the largest count-register lag a sensor may have [samples] (0-3), assumed where its
#: own is not learnt yet
MAX_REGISTER_LAG_SAMPLES = 3.0


class VotingSwitcher(Stage):
    """Two sensors plus a motion prediction vote; a distorted sensor is masked at once.

    The geometry and timing are ``[longstator]`` keys, ``spike_*`` ``[switching]`` keys
    and every other parameter a ``[switching.voting]`` key of the same name
    (:class:`~maglev_spd.config.VotingConfig`), whose defaults are the ones here.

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
        motion tells). It is the prior of each sensor's own reach, which replaces it once
        learnt from the sensor's count steps (``|m| + 3σ`` of
        :class:`~maglev_spd.longstator.count_edge.CountEdgeEstimator`'s fit, refitted every
        :data:`~maglev_spd.longstator.count_edge.REFIT_STEPS` count steps; it sees the
        edge in the directions the recording travelled, not the hysteresis of the
        others). A smaller value shortens that start-up alarm; one below a sensor's real
        edge may leave both counts a period off from the start. Must be below
        ``spike_edge_window_deg``.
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
    ``pair_offset_deg`` the offset ``δ`` applied to sensor 2 at each sample [deg],
    ``edge_band1_deg`` / ``edge_band2_deg`` each sensor's count-edge reach the start-up
    rule used at each sample (learnt, or ``count_edge_misalignment_deg``) [deg]; the
    estimator's acquisitions are events ``pair-offset-acquired`` / ``-reacquired`` with
    the new ``δ`` in millidegrees as their value.
    Latency 0 samples.
    """

    latency_samples = 0

    def __init__(
        self,
        sensor_spacing_periods: int = 3,
        count_modulus: int = 65536,
        gate_deg: float = voting_default("gate_deg"),
        k_sigma: float = voting_default("k_sigma"),
        tol_min_deg: float = voting_default("tol_min_deg"),
        tol_max_deg: float = voting_default("tol_max_deg"),
        readmit_samples: int = voting_default("readmit_samples"),
        confirm_samples: int = voting_default("confirm_samples"),
        max_coast_samples: int = voting_default("max_coast_samples"),
        track_alpha: float = voting_default("track_alpha"),
        track_alpha_lone: float = voting_default("track_alpha_lone"),
        track_beta: float = voting_default("track_beta"),
        max_accel_mps2: float = voting_default("max_accel_mps2"),
        max_speed_mps: float | None = voting_default("max_speed_mps"),
        tooth_slot_period_mm: float = 86.0,
        sample_period_s: float = 5e-4,
        spike_tolerance_deg: float = switching_default("spike_tolerance_deg"),
        spike_edge_window_deg: float = switching_default("spike_edge_window_deg"),
        count_edge_misalignment_deg: float = voting_default("count_edge_misalignment_deg"),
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
        }
        self._gains = np.array([gains[k] for k in GAIN_NAMES])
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
        where the count edges tell it, else :data:`MAX_REGISTER_LAG_SAMPLES`.

        A bound, not a correction: where a lag is learnt (only from count steps slower
        than the wrap of their phase allows, see
        :mod:`~maglev_spd.longstator.count_edge`) it misses the counter's own timing at
        speed, and with the lag known only within a sample the count of a start at speed
        is not told."""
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
        tell it - where it says the lag is not separable from the edge offset (a nearly
        constant speed, or at speed, where the phase at a count step is known only modulo
        a period), or its estimate is off the physical range (edge within
        :data:`~maglev_spd.longstator.count_edge.EDGE_RANGE_DEG` of the wrap, lag 0 to
        :data:`MAX_REGISTER_LAG_SAMPLES`) or uncertain by a quarter sample or more."""
        e = self.count_edges[sensor]
        if e is None or not e.lag_separable or not e.register_lag_std_samples < 0.25:
            return None
        if not abs(e.edge_offset_deg) <= EDGE_RANGE_DEG:
            return None
        if not -0.5 <= e.register_lag_samples <= MAX_REGISTER_LAG_SAMPLES + 0.5:
            return None
        return min(max(e.register_lag_samples + 2.0 * e.register_lag_std_samples, 0.0), 3.0)

    def summary_lines(self) -> list[str]:
        """What the switcher learnt about the pair, for a command's summary."""
        lines = []
        for i, e in enumerate(self.count_edges, start=1):
            if e is None:
                lines.append(f"sensor {i} count edge: not learnt (too few count steps)")
            else:
                lines.append(f"sensor {i} count edge learnt: {e.describe()}")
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
            "st": np.zeros(ST_SIZE, np.int64),
            "sf": np.zeros(SF_SIZE),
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
        # each sensor's count edge reach: learnt where its fit tells it, else the prior
        bands = [
            np.where(np.isnan(b), self.count_edge_misalignment_deg, b)
            for b in (
                self._edges[0].process(arrays[0], arrays[1])["edge_band_deg"],
                self._edges[1].process(arrays[2], arrays[3])["edge_band_deg"],
            )
        ]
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
        vote_kernel(
            c1["p_ha"],
            c2["p_ha"],
            off["pair_offset_deg"],
            off["pair_offset_known"],
            c1["count_unwrapped"],
            c2["count_unwrapped"],
            c1["start_open"],
            c2["start_open"],
            bands[0],
            bands[1],
            self._state["phase0"],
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
            "edge_band1_deg": bands[0],
            "edge_band2_deg": bands[1],
            "event_index": ev[:, 0].copy(),
            "event_kind": ev[:, 1].astype(np.int8),
            "event_sensor": ev[:, 2].astype(np.int8),
            "event_value": ev[:, 3].copy(),
        }
