"""Counter unwrap, the converted phase ``p_ha = 60 n + p_h`` (paper A Eq. 1) and removal of
the ~60° spikes caused by slightly misaligned phase and count edges (paper A §2).

References
----------
Paper A (He et al., Sensors 2012), §2, Eq. 1.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = ["EDGE_RULES", "PhaseConverter"]

EDGE_RULES = ("hold", "nearest", "motion")

PERIOD_DEG = 60.0
_OUTLIER_ACCEPT = 3  # a jump that persists this many samples becomes the reference
# ... a jump of at least this fraction of the spike tolerance is one (nearest rule): a
# smaller one may become the reference, and a later 60° jump off it still reads as a spike
# (an EMI hit near the tolerance just below the phase edge, taken as the reference, would
# leave the next sample's lagging count off it by less than 60 - tolerance: no spike, and
# a whole period off)
_OUTLIER_FRACTION = 0.5
# motion rule: gain of the converter's velocity estimate after its first few samples
_VELOCITY_GAIN = 0.2
# motion rule: the most samples a count register may lag its phase register (plus one
# for the comparators' hysteresis)
_MAX_REGISTER_LAG = 4.0
# motion rule: samples over which the count's own velocity is measured (its ring buffer
# follows the converter's 4 int slots), and how far [deg/sample] the phase steps' velocity
# may stray from it: one count in the window (3°/sample) plus the register lag's jitter
_CONV_INT = 4
_COUNT_WINDOW = 20
# motion rule: the largest step of a train in one sample [deg]: 0.6 periods, the speed of
# use's bound (VotingSwitcher's MAX_PERIODS_PER_SAMPLE)
_MAX_STEP_DEG = 0.6 * PERIOD_DEG
_COUNT_V_TOL_DEG = 2.0 * PERIOD_DEG / _COUNT_WINDOW


# inlined into the long-stator switcher's fused kernel; no divisor here can be 0 (see
# maglev_spd.longstator.switching._paper_block_kernel)
@njit(cache=True, error_model="numpy", inline="always")
def convert_kernel(
    phase: np.ndarray,
    count: np.ndarray,
    modulus: int,
    tol: float,
    window: float,
    st_i: np.ndarray,
    st_f: np.ndarray,
    out_pha: np.ndarray,
    out_n: np.ndarray,
    out_spike: np.ndarray,
    out_open: np.ndarray,
    nearest: bool,
    motion: bool,
    out_v: np.ndarray,
) -> None:
    """``st_i = [started, last_raw_count, unwrapped_count, outlier_run]``,
    ``st_f = [last_clean_pha, has_previous]`` (``has_previous`` 2: the first sample was
    inside the edge window and the phase has neither left the window nor crossed its edge
    since - the *start is open*, nearest rule only; 3: it has crossed the edge with no
    count step, and no count step or exit from the window has told since whether the
    first sample's count had led the wrap or this count lags it; ``out_open`` (int8) is
    this state after each sample, 0 once the start is closed; the slot is reused so that
    the state layout, which the fused switcher packs, does not change).

    ``nearest=False`` is paper A §2: a spike is replaced by the former value, which then
    stays the reference. ``nearest=True`` (ours): near an edge the count is moved by ±1
    when that continues the last trusted value, and a jump that is neither (an EMI hit)
    is passed on but does not become the reference until it persists for
    ``_OUTLIER_ACCEPT`` samples - an EMI hit while the count lags the phase edge then cannot
    make the lag permanent (with hold, a hit releases the held value and the lagging
    count shows as a whole period for as long as the lag lasts). The first sample may be
    such a spike itself (its count not yet following a phase wrap just before the
    recording began): while the start is open, a count step towards the side of the edge
    the phase is on (up just above 0, down just below 60) before any crossing of the edge
    is that late count edge, not a spike - it is taken, and becomes the reference. (With
    continuity alone the first sample's lag lasted until the phase left the window.) If
    the phase crosses the edge with no count step while the start is open, either the
    first sample's count had led the wrap (it read a period high, or low going backwards)
    or this count lags it: the converted value continues the first sample, ``out_open``
    3 says the sample could be a period off, and a count step (the lag ends) or the phase
    leaving the window with no step (no count lags that far: the first count had led)
    decides. And a count lags its wrap only just above 0 (the raw value a period low) and
    leads it only just below 60 (a period high), in either direction of travel: a
    correction the other way means the reference carries a spike (a first sample whose
    phase noise wrapped it before its count, followed by samples back below the edge), so
    the raw value is taken as the new reference instead.

    ``motion=True`` (with ``nearest``; ``st_f`` then has two more slots, ``[2]`` velocity
    [deg/sample] and ``[3]`` trusted updates so far, and ``st_i`` a ring of the last
    ``_COUNT_WINDOW`` unwrapped counts and its sample count): every jump is measured from the
    reference carried on at the velocity of the trusted values, ``ref + v·k`` for a
    reference ``k`` samples old, not from the reference itself, so a train's own travel
    per sample (up to 35° at 100 m/s, 500 µs, 86 mm) is neither an outlier nor, near an
    edge, part of a 60° spike. The velocity is the mean step of the first trusted values,
    then an average with gain ``_VELOCITY_GAIN`` over consecutive trusted samples,
    re-seeded from the count's own velocity over ``_COUNT_WINDOW`` samples when it strays
    farther from it than ``_COUNT_V_TOL_DEG``; until two steps have been taken, a large
    step that is not a 60° edge spike is the travel, taken as it is. Where the travel in
    ``_MAX_REGISTER_LAG`` samples exceeds the edge window (at speed), a raw value whole
    periods behind the carried-on reference in the direction of travel - at most that
    travel's periods plus one - is a count read through its register's lag (0-3 samples):
    it is moved up to the reference, and ``count_unwrapped`` reports the count the phase
    implies."""
    half = modulus // 2
    for s in range(phase.shape[0]):
        # ``%`` only when needed: an integer division costs more than all the rest of a
        # sample, and a firmware count already is in [0, modulus)
        raw = count[s]
        if raw < 0 or raw >= modulus:
            raw %= modulus
        step = 0
        if st_i[0] == 0:
            st_i[0] = 1
            st_i[2] = raw
        else:
            step = raw - st_i[1]  # in (-modulus, modulus): ``% modulus`` is one addition
            if step < 0:
                step += modulus
            if step >= half:
                step -= modulus
            st_i[2] += step
        st_i[1] = raw
        pha = PERIOD_DEG * st_i[2] + phase[s]
        spike = False
        lagged = False
        trusted = True
        near_edge = phase[s] < window or phase[s] > PERIOD_DEG - window
        ref = st_f[0]
        if motion and st_f[1] > 0.0:
            ref = st_f[0] + st_f[2] * (st_i[3] + 1)  # the reference carried on
        if st_f[1] > 0.0:  # a previous converted value exists
            jump = abs(pha - ref)
            late_edge = False
            if st_f[1] > 2.0:  # the edge crossed with no count step after an open start
                prev = st_f[0] - PERIOD_DEG * np.floor(st_f[0] / PERIOD_DEG)
                if step != 0:
                    st_f[1] = 1.0  # the count followed the wrap late: continuity was right
                elif not near_edge:
                    # out of the window with no count step, a period off continuity: no
                    # count lags its wrap that far, so the first sample's count had led it
                    # (before the recording began) - the raw value is right. A phase thrown
                    # out by an EMI hit (no period jump) tells nothing: still open, unless
                    # it lasts as long as the outlier rule takes to accept a jump
                    late_edge = abs(jump - PERIOD_DEG) < _OUTLIER_FRACTION * tol
                    if late_edge or st_i[3] + 1 >= _OUTLIER_ACCEPT:
                        st_f[1] = 1.0
                elif (prev < window) != (phase[s] < window) and jump < _OUTLIER_FRACTION * tol:
                    st_f[1] = 2.0  # back across the edge, on the first sample's side
            elif st_f[1] > 1.0:  # the start is open (nearest only)
                prev = st_f[0] - PERIOD_DEG * np.floor(st_f[0] / PERIOD_DEG)
                crossed = (prev < window) != (phase[s] < window)
                if not near_edge:
                    st_f[1] = 1.0
                elif crossed:
                    # with a count step it is the wrap; without one, the first sample's
                    # count may have led the wrap or this one lags it: open until it tells
                    # (unless the phase jumped there: an EMI hit, the outlier rule's)
                    wrap = step == 0 and abs(jump - PERIOD_DEG) < _OUTLIER_FRACTION * tol
                    st_f[1] = 3.0 if wrap else 1.0
                elif step != 0:
                    # a count step before the phase crossed the edge: it follows the
                    # wrap that came before the first sample if it moves towards the
                    # phase's side of the edge
                    late_edge = (step > 0) == (phase[s] < window)
                    st_f[1] = 1.0
            # a count register lagging its phase register by up to _MAX_REGISTER_LAG
            # samples reads up to that many samples' travel behind the phase: where that
            # reach exceeds the edge window (at speed), whole periods behind the carried-on
            # reference in the direction of travel are that lag, not a jump
            reach = abs(st_f[2]) * _MAX_REGISTER_LAG if motion else 0.0
            behind = 0.0
            if reach > window and st_f[3] >= 2.0:
                sign = 1.0 if st_f[2] > 0.0 else -1.0
                behind = np.round(sign * (ref - pha) / PERIOD_DEG)
                if not (
                    1.0 <= behind <= np.ceil(reach / PERIOD_DEG) + 1.0
                    and abs(pha + sign * PERIOD_DEG * behind - ref) < tol
                ):
                    behind = 0.0
            # ... and a lagging count never reads ahead: whole periods ahead of the carried-on
            # reference, away from the edge (where a count leading its wrap reads a period
            # high), mean the reference is behind (a count lost in a gap's distortion that
            # the raw count did not lose): the raw value is right
            ahead = False
            if reach > window and st_f[3] >= 2.0 and not near_edge:
                sign = 1.0 if st_f[2] > 0.0 else -1.0
                k_ahead = np.round(sign * (pha - ref) / PERIOD_DEG)
                ahead = k_ahead >= 1.0 and abs(pha - sign * PERIOD_DEG * k_ahead - ref) < tol
            edge_spike = near_edge and abs(jump - PERIOD_DEG) < tol
            if motion and st_f[3] < 2.0 and jump >= _OUTLIER_FRACTION * tol and not edge_spike:
                pass  # velocity not known yet: a large step is the travel, taken as it is
            elif behind > 0.0:
                pha += (1.0 if st_f[2] > 0.0 else -1.0) * PERIOD_DEG * behind
                lagged = True
            elif ahead:
                pass  # the raw value is right, and the reference from here on
            elif nearest and late_edge:
                pass  # the late count edge: the raw value is right and the reference
            elif nearest:
                if near_edge and abs(jump - PERIOD_DEG) < tol:
                    up = pha < ref  # the raw value reads one period low
                    if up == (phase[s] < window):
                        pha += PERIOD_DEG if up else -PERIOD_DEG
                        spike = True
                    # else a count would lead its wrap just above 0 or lag it just below
                    # 60, which an edge never does: the reference carries a spike (a
                    # first sample whose phase had wrapped before its count), and the
                    # raw value, which is right, becomes the reference
                elif jump >= _OUTLIER_FRACTION * tol and st_i[3] + 1 < _OUTLIER_ACCEPT:
                    trusted = False
            elif near_edge and abs(jump - PERIOD_DEG) < tol:
                # §2: "make the current sampling phase equal to the former"
                pha = st_f[0]
                spike = True
        if motion:
            # the count's own velocity over the last _COUNT_WINDOW samples [deg/sample]:
            # coarse (a count in the window is 60/_COUNT_WINDOW deg/sample) but never a
            # period off; the phase steps' velocity that strays farther from it than the
            # count's resolution allows is re-seeded from it (a count lost in a gap, taken
            # after the outlier rule, would otherwise teach a step a period too long)
            pos = _CONV_INT + int(st_i[_CONV_INT + _COUNT_WINDOW]) % _COUNT_WINDOW
            old_count = st_i[pos]
            st_i[pos] = st_i[2]
            st_i[_CONV_INT + _COUNT_WINDOW] += 1
            if st_i[_CONV_INT + _COUNT_WINDOW] > _COUNT_WINDOW:
                v_count = PERIOD_DEG * (st_i[2] - old_count) / _COUNT_WINDOW
                if abs(st_f[2] - v_count) > _COUNT_V_TOL_DEG:
                    st_f[2] = v_count
        if trusted:
            # the velocity learns from consecutive trusted samples only: a step over
            # outliers may span a count lost in between
            # and not from a step no train makes (a late count edge at the start)
            step_v = pha - st_f[0]
            if motion and st_f[1] > 0.0 and st_i[3] == 0 and abs(step_v) <= _MAX_STEP_DEG:
                st_f[3] += 1.0
                st_f[2] += max(1.0 / st_f[3], _VELOCITY_GAIN) * (step_v - st_f[2])
            st_f[0] = pha
            st_i[3] = 0
        else:
            st_i[3] += 1
        if st_f[1] == 0.0:
            st_f[1] = 2.0 if nearest and near_edge else 1.0
        out_pha[s] = pha
        # a count read through its register's lag is reported as the phase implies it
        out_n[s] = np.int64(np.floor(pha / PERIOD_DEG)) if lagged else st_i[2]
        out_spike[s] = spike
        out_open[s] = np.int8(st_f[1]) if st_f[1] > 1.0 else np.int8(0)
        if motion:
            out_v[s] = st_f[2]


class PhaseConverter(Stage):
    """Unwrap the firmware counter and form the converted phase ``p_ha`` without edge spikes.

    Parameters
    ----------
    count_modulus
        Modulus at which the firmware counter wraps [counts].
    spike_tolerance_deg
        A jump of ``60 ± tolerance`` from the previous converted value is a spike [deg].
    spike_edge_window_deg
        Spikes are only removed while the raw phase is within this distance of 0 or 60,
        where phase and count edges can disagree [deg].
    edge_rule
        ``"hold"`` (paper A §2: a spike takes the former value), ``"nearest"`` (ours: the
        count is moved by one period to continue the last trusted value, and isolated
        jumps do not become the reference) or ``"motion"`` (``nearest`` with every jump
        measured from the last trusted value carried on at its velocity: for speeds up to
        0.58 periods per sample).

    Notes
    -----
    ``process(phase_deg, count)`` returns ``p_ha`` (absolute: ``60·n + p_h`` with ``n`` the
    unwrapped count, starting at the first raw count), ``count_unwrapped`` (int64),
    ``spike`` (bool: the sample was replaced by the previous value), ``start_open``
    (int8, nearest and motion rules only; 0 for every sample once the start is closed): 2
    while the recording's first sample was in the edge window and the phase has neither
    left the window nor crossed the edge since; 3 once it has crossed the edge with no
    count step - this sample may read a whole period off (the first sample's count may have
    led the wrap, or this one lags it) until a count step or the phase's exit from the
    window tells; and ``velocity_deg`` (motion rule: its velocity estimate after each
    sample [deg/sample]; 0 otherwise). Latency 0.

    Examples
    --------
    >>> import numpy as np
    >>> conv = PhaseConverter(count_modulus=16)
    >>> out = conv.process(np.array([50.0, 58.0, 1.0, 4.0]), np.array([15, 15, 15, 0]))
    >>> out["p_ha"].tolist(), out["spike"].tolist()   # 3rd sample: phase wrapped, count not
    ([950.0, 958.0, 958.0, 964.0], [False, False, True, False])
    """

    latency_samples = 0

    def __init__(
        self,
        count_modulus: int = 65536,
        spike_tolerance_deg: float = 12.0,
        spike_edge_window_deg: float = 12.0,
        edge_rule: str = "hold",
    ) -> None:
        if not (isinstance(count_modulus, int | np.integer) and count_modulus >= 4):
            raise InputError(f"count_modulus={count_modulus!r} must be an integer >= 4")
        if edge_rule not in EDGE_RULES:
            raise InputError(f"edge_rule={edge_rule!r}: choose one of {', '.join(EDGE_RULES)}")
        self.edge_rule = edge_rule
        self.count_modulus = int(count_modulus)
        self.spike_tolerance_deg = float(spike_tolerance_deg)
        self.spike_edge_window_deg = float(spike_edge_window_deg)
        super().__init__()

    def _reset(self) -> None:
        motion = self.edge_rule == "motion"
        n_int = _CONV_INT + _COUNT_WINDOW + 1 if motion else _CONV_INT
        self._state = {"int": np.zeros(n_int, np.int64), "float": np.zeros(4 if motion else 2)}

    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of ``(phase_deg, count)``."""
        phase, count = arrays
        phase = np.ascontiguousarray(phase, dtype=np.float64)
        count = np.ascontiguousarray(count, dtype=np.int64)
        if phase.shape != count.shape or phase.ndim != 1:
            raise InputError(
                f"phase and count must be 1-D of equal length, got {phase.shape}, {count.shape}"
            )
        n = len(phase)
        pha = np.empty(n)
        cnt = np.empty(n, np.int64)
        spike = np.empty(n, np.bool_)
        start_open = np.empty(n, np.int8)
        velocity = np.zeros(n)
        st = self._state
        convert_kernel(
            phase,
            count,
            self.count_modulus,
            self.spike_tolerance_deg,
            self.spike_edge_window_deg,
            st["int"],
            st["float"],
            pha,
            cnt,
            spike,
            start_open,
            self.edge_rule in ("nearest", "motion"),
            self.edge_rule == "motion",
            velocity,
        )
        return {
            "p_ha": pha,
            "count_unwrapped": cnt,
            "spike": spike,
            "start_open": start_open,
            "velocity_deg": velocity,
        }
