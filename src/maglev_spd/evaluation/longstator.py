"""Long-stator switching metrics against simulator truth (design.md §6).

Definitions (all in samples of the recording):

- *phase error* ``e(k) = phase_unwrapped_deg(k) - (60 truth_count(k) + truth_phase_deg(k))``,
  not wrapped, so a lost count shows as ±60°.
- *zone*: a maximal run where ``truth_s{i}_valid`` is False (sensor i under a gap's
  influence). A zone is *distorted* when the sensor's own converted phase, referred to
  sensor 1, deviates from truth by more than ``distortion_tol_deg`` inside it; the first
  such sample is the *first distorted sample*.
- *detection*: the first ``distortion`` (or ``masked``) event of that sensor within the zone
  widened by
  ``margin_samples``; *switching delay* = detection − first distorted sample; a distorted
  zone without detection is a *missed switch*.
- *false switch*: a ``switch`` event away from a sensor (the event's value) that is not
  inside any of its widened zones (a switch from "no sensor" after an alarm is not one);
  *false detections*: ``distortion`` events outside every widened zone.
- *count slips*: over the maximal runs where both sensors are valid, the sum of the changes
  of the run's typical count error ``round(e / 60)`` (starting from 0).
- *max phase error excluding entries*: max |e| leaving out ``exclude_samples`` after each
  first distorted sample of the sensor that was active then.
- *max unflagged phase error*: max |e| over the samples without ``alarm`` - the error a
  user would not be warned about.
- *reading right*: a sensor at a sample where it is valid, not hit by EMI
  (``truth_s{i}_emi``, when the recording has it) and its raw reading ``60 n + p_h`` (the
  unwrapped firmware count, no spike handling), referred to sensor 1, is within
  ``distortion_tol_deg`` of the truth after the whole periods it is off by over most of
  that valid run (the counts it lost at earlier gaps). A phase-edge spike (the count not
  yet following a phase wrap) is a wrong reading.
- *false alarm samples*: ``alarm`` samples where both sensors read right - a correct
  consensus was there to be found; *of which at the start*: those in an alarm that runs
  from the recording's first sample (a start at a phase edge, where a count may be a
  period off on both sensors and only the phases' later motion tells).
- *false switches, sensor reading right*: the false switches away from a sensor that read
  right over the ``margin_samples`` before the switch and at it (the others left a sensor
  hit by EMI or reading an edge spike).
- *healthy floor*: max over both sensors of the error of the sensor's raw phase, modulo
  whole periods, where it is outside its zones and not hit by EMI
  (``truth_s{i}_emi``, when the recording has it) - the noise floor of a healthy sensor;
  sensor 2's in sensor 1's frame (plus the median of the two sensors' error difference on
  healthy track, the pair's offset that the output is referred to, read from a histogram
  of :data:`OFFSET_BIN_DEG` bins).

:class:`SwitchingScorer` computes all of them block by block in bounded memory;
:func:`evaluate_switching` is one block of it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from maglev_spd.errors import InputError, RecordingError
from maglev_spd.evaluation.stream_stats import BinnedQuantile, RunModes, RunTracker
from maglev_spd.longstator.events import EVENT_CODES, EventKind
from maglev_spd.longstator.preprocess import PhaseConverter

__all__ = [
    "SwitchingMetrics",
    "SwitchingScorer",
    "check_truth_columns",
    "evaluate_switching",
    "runs_of",
]

#: events that mark a detected distortion: the paper's detector flag, or the voter's mask
_DETECTION = np.array([EventKind.DISTORTION, EventKind.MASKED], np.int64)


def runs_of(mask: np.ndarray) -> list[tuple[int, int]]:
    """Maximal runs ``[start, stop)`` where ``mask`` is True.

    Examples
    --------
    >>> runs_of(np.array([0, 1, 1, 0, 1], bool))
    [(1, 3), (4, 5)]
    """
    m = np.r_[False, np.asarray(mask, bool), False]
    edges = np.flatnonzero(np.diff(m.astype(np.int8)))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@dataclass
class SwitchingMetrics:
    """Scores of one switching run (see the module docstring for definitions)."""

    samples: int
    zones: int
    distorted_zones: int
    detected: int
    missed_switches: int
    false_switches: int
    false_detections: int
    count_slips: int
    max_abs_count_error: int
    delays_samples: list[int] = field(default_factory=list)
    max_phase_error_deg: float = 0.0
    rms_phase_error_deg: float = 0.0
    max_phase_error_excl_deg: float = 0.0
    max_unflagged_error_deg: float = 0.0
    healthy_floor_deg: float = 0.0
    alarm_samples: int = 0
    false_alarm_samples: int = 0
    false_alarm_samples_at_start: int = 0
    false_switches_reading_right: int = 0
    peak_statistic: list[float] = field(default_factory=list)
    noise_statistic_p999: float = 0.0
    noise_statistic_max: float = 0.0

    def as_dict(self) -> dict[str, object]:
        """Plain dict (for JSON and tables)."""
        return asdict(self)


def check_truth_columns(
    output: Mapping[str, np.ndarray], recording: Mapping[str, np.ndarray], need: Sequence[str]
) -> int:
    """The output's number of rows, once the recording has the truth columns ``need`` and
    as many rows; else a :class:`~maglev_spd.errors.RecordingError` naming what is wrong."""
    missing = [c for c in need if c not in recording]
    if missing:
        raise RecordingError(f"truth column(s) {', '.join(missing)} missing: cannot evaluate")
    n = len(output["phase_unwrapped_deg"])
    if len(recording[need[0]]) != n:
        raise RecordingError(
            f"output has {n} rows but the truth recording has {len(recording[need[0]])}"
        )
    return n


#: truth columns :class:`SwitchingScorer` needs (the EMI flags are used when present)
SIM_TRUTH = ("truth_count", "truth_phase_deg", "truth_s1_valid", "truth_s2_valid")
#: the channels it reads besides the truth
SENSOR_CHANNELS = ("s1_phase", "s1_count", "s2_phase", "s2_count")
#: bin width of the pair offset's median on healthy track [deg]
OFFSET_BIN_DEG = 1e-3
_NO_PERIOD = np.iinfo(np.int64).min  # a raw reading not within tolerance of whole periods
_RIGHT = -2  # a reading-right key's run, once the run's typical period matched


@dataclass
class _Zone:
    """One sensor's gap zone as it is scored: ``[a, b)``, ``b`` None while open."""

    run: int
    a: int
    b: int | None = None
    first: int | None = None
    detected_at: int | None = None

    def covers(self, idx: int, margin: int) -> bool:
        return self.a - margin <= idx and (self.b is None or idx < self.b + margin)


class SwitchingScorer:
    """Score a switching output against its recording's simulator truth, block by block.

    Feed aligned blocks of the output and the recording (and the events, in index order,
    each by the block holding its index at the latest) to :meth:`process`, then call
    :meth:`finish`. Any split into blocks gives the same metrics as one block (the
    phase error's RMS up to rounding). What a metric needs of the whole recording is kept
    as bounded state: the open runs' period counts, the zones and events within
    ``2 margin_samples`` of the block's end, and a histogram for the pair offset's median
    (:data:`OFFSET_BIN_DEG` bins, so the healthy floor is within that of the exact
    median's). Decision ``statistics``, when given, are kept whole (the noise quantile
    needs them all): that is for suites of short recordings.

    Parameters
    ----------
    spacing_periods, count_modulus
        The sensor pair's spacing [periods] and the counter's modulus [counts].
    distortion_tol_deg
        A deviation from truth above this is a distortion; a raw reading within it of
        whole periods reads right [deg] (below 30).
    margin_samples, exclude_samples
        Zone widening and the samples excluded after a gap entry (module docstring).

    Examples
    --------
    >>> k = np.arange(1000)
    >>> true = 60000.0 + 0.5 * k                          # half a degree per sample
    >>> count, phase = (true // 60).astype(int), np.mod(true, 60.0)
    >>> rec = {"s1_phase": phase, "s1_count": count, "s2_phase": phase,
    ...        "s2_count": count - 3, "truth_count": count, "truth_phase_deg": phase,
    ...        "truth_s1_valid": np.ones(1000, bool), "truth_s2_valid": np.ones(1000, bool)}
    >>> out = {"phase_unwrapped_deg": true.copy(), "active": np.ones(1000, np.int8),
    ...        "alarm": np.zeros(1000, bool)}
    >>> rec["truth_s1_valid"][690:700] = False              # a gap zone ...
    >>> out["phase_unwrapped_deg"][700:] -= 60.0           # ... where a count is lost
    >>> sc = SwitchingScorer()
    >>> for lo in (0, 300, 600):
    ...     sc.process({c: v[lo:lo + 300 if lo < 600 else None] for c, v in out.items()},
    ...                {c: v[lo:lo + 300 if lo < 600 else None] for c, v in rec.items()})
    >>> m = sc.finish()
    >>> m.zones, m.count_slips, m.max_abs_count_error
    (1, 1, 1)
    """

    def __init__(
        self,
        *,
        spacing_periods: int = 3,
        count_modulus: int = 65536,
        distortion_tol_deg: float = 5.0,
        margin_samples: int = 20,
        exclude_samples: int = 10,
    ) -> None:
        if not 0.0 < distortion_tol_deg < 30.0:
            raise InputError(f"distortion_tol_deg={distortion_tol_deg!r} must be in (0, 30)")
        if margin_samples < 0 or exclude_samples < 0:
            raise InputError(
                f"margin_samples={margin_samples!r} and exclude_samples={exclude_samples!r} "
                "must be >= 0"
            )
        self.spacing_periods = int(spacing_periods)
        self.count_modulus = int(count_modulus)
        self.tol = float(distortion_tol_deg)
        self.margin = int(margin_samples)
        self.exclude = int(exclude_samples)
        self._conv = [PhaseConverter(count_modulus=self.count_modulus) for _ in (1, 2)]
        self._k = 0
        self._err_shift: float | None = None
        self._frames: list[float | None] = [None, None]
        self._valid_runs = [RunTracker(), RunTracker()]
        self._modes = [RunModes(), RunModes()]
        self._zone_runs = [RunTracker(), RunTracker()]
        self._zones: list[list[_Zone]] = [[], []]  # the zones not yet finalized
        self._zone_by_run: list[dict[int, _Zone]] = [{}, {}]
        self._both_runs = RunTracker()
        self._both_modes = RunModes()
        self._slip_prev = 0
        self._slips = 0
        self._last_active: int | None = None
        self._excl_end = 0
        self._start_alarm_open = True
        # reading right: (run 1, period 1, run 2, period 2, at start) -> alarm samples
        self._alarm_keys: dict[tuple[int, int, int, int, bool], int] = {}
        self._false_alarm = self._false_alarm_start = 0
        # the last margin samples' run ids, periods and readable flags, per sensor
        self._tail: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = [
            (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0, bool)) for _ in (1, 2)
        ]
        self._events = {
            "index": np.zeros(0, np.int64),
            "code": np.zeros(0, np.int64),
            "sensor": np.zeros(0, np.int64),
            "value": np.zeros(0, np.int64),
        }
        self._windowed_mask = np.zeros(0, bool)  # pending events whose window was read
        # switch events: id -> [is a false switch?, the sensor read right?] (None: pending)
        self._switches: dict[int, list[bool | None]] = {}
        self._right_wait: list[tuple[int, int, int, int]] = []  # (id, sensor, run, period)
        self._next_switch = 0
        self._event_switch_ids = np.zeros(0, np.int64)
        self._false_sw = self._false_sw_right = self._false_det = 0
        self._delays: list[list[int]] = [[], []]
        self._distorted = self._detected = self._missed = self._zones_total = 0
        self._max_err = self._max_excl = self._max_unflagged = 0.0
        self._sum_sq = 0.0
        self._alarm = 0
        self._max_count_err = 0
        self._any_excl_free = self._any_unflagged = False
        self._floor = [0.0, 0.0]
        self._e2_range = [np.inf, -np.inf]
        self._any_quiet = [False, False]
        self._offset = BinnedQuantile(-30.0, 30.0, OFFSET_BIN_DEG)
        self._stats: list[list[np.ndarray]] | None = None
        self._zone_spans: list[list[tuple[int, int]]] = [[], []]

    # -- per block ---------------------------------------------------------------------

    def process(
        self,
        output: Mapping[str, np.ndarray],
        recording: Mapping[str, np.ndarray],
        events: Mapping[str, np.ndarray] | None = None,
        statistics: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> None:
        """Score one block: ``output`` (``phase_unwrapped_deg``, ``active``, ``alarm``),
        the same rows of ``recording`` (channels and truth) and ``events`` (``index``,
        ``kind`` as names or codes, ``sensor``, ``value``) not given before."""
        n = check_truth_columns(output, recording, (*SIM_TRUTH, *SENSOR_CHANNELS))
        k0, k1 = self._k, self._k + n
        if events is not None:
            self._add_events(events)
        if statistics is not None:
            if self._stats is None:
                if k0:
                    raise InputError("statistics must be given from the first block on")
                self._stats = [[], []]
            for i in (0, 1):
                self._stats[i].append(np.asarray(statistics[i], np.float64))
        if n == 0:
            return
        turn = 60.0 * self.count_modulus
        truth = 60.0 * np.asarray(recording["truth_count"]).astype(np.float64) + np.asarray(
            recording["truth_phase_deg"], np.float64
        )
        err = np.asarray(output["phase_unwrapped_deg"]).astype(np.float64) - truth
        if self._err_shift is None:
            # the output's count frame starts at the raw count
            self._err_shift = float(turn * np.round(err[0] / turn))
        err -= self._err_shift
        active = np.asarray(output["active"], np.int64)
        alarm = np.asarray(output["alarm"], bool)
        valid = [np.asarray(recording[f"truth_s{i}_valid"], bool) for i in (1, 2)]
        emi = [
            np.asarray(recording[f"truth_s{i}_emi"], bool)
            if f"truth_s{i}_emi" in recording
            else np.zeros(n, bool)
            for i in (1, 2)
        ]
        ended_typical: list[dict[int, int]] = [{}, {}]
        readable = []
        run_ids = []
        periods_ok = []
        excl_new: list[tuple[int, int]] = []
        for s in (0, 1):
            referred, raw_err = self._sensor_errors(s, recording, truth, turn)
            # reading right (module docstring): the raw reading's whole periods, counted
            # per valid run; a sample reads right when it is within tolerance of them
            # and they are the run's typical ones
            periods = np.round(raw_err / 60.0)
            near = np.abs(raw_err - 60.0 * periods) < self.tol
            per = periods.astype(np.int64)
            ids, ended = self._valid_runs[s].step(valid[s], k0)
            self._modes[s].add(ids[valid[s]], per[valid[s]])
            for run, _, _ in ended:
                ended_typical[s][run] = self._end_valid_run(s, run)
            ok = valid[s] & near & ~emi[s]
            readable.append(ok)
            run_ids.append(ids)
            periods_ok.append(np.where(near, per, _NO_PERIOD))
            excl_new += self._zones_step(s, valid[s], referred, active, k0)
        self._alarm_step(alarm, readable, run_ids, periods_ok, ended_typical)
        self._switch_windows(k0, k1, readable, run_ids, periods_ok, ended_typical)
        for s in (0, 1):
            tail = self._tail[s]
            self._tail[s] = (
                np.r_[tail[0], run_ids[s]][len(tail[0]) + n - self.margin :],
                np.r_[tail[1], periods_ok[s]][len(tail[1]) + n - self.margin :],
                np.r_[tail[2], readable[s]][len(tail[2]) + n - self.margin :],
            )
        self._error_step(err, alarm, excl_new, k0)
        self._slip_step(valid[0] & valid[1], err, k0)
        self._floor_step(recording, valid, emi)
        self._last_active = int(active[-1])
        self._k = k1
        self._resolve_events(k1 - self.margin)
        self._finalize_zones(k1 - 2 * self.margin)

    def _sensor_errors(
        self, s: int, recording: Mapping[str, np.ndarray], truth: np.ndarray, turn: float
    ) -> tuple[np.ndarray, np.ndarray]:
        """Sensor ``s``'s converted phase (paper A §2's spike handling) and raw reading
        ``60 n + p_h``, referred to sensor 1, minus truth, in truth's frame."""
        i = s + 1
        phase = np.asarray(recording[f"s{i}_phase"], np.float64)
        conv = self._conv[s].process(phase, np.asarray(recording[f"s{i}_count"]))
        shift = self.spacing_periods if i == 2 else 0
        p = conv["p_ha"] + 60.0 * shift
        if self._frames[s] is None:
            self._frames[s] = float(turn * np.round((p[0] - truth[0]) / turn))
        frame = self._frames[s]
        assert frame is not None
        raw = 60.0 * (conv["count_unwrapped"] + shift)
        return p - frame - truth, raw + phase - frame - truth

    def _end_valid_run(self, s: int, run: int) -> int:
        """Close valid run ``run`` of sensor ``s``: resolve what waited on its typical
        periods, and return them."""
        typical = self._modes[s].pop_mode(run)
        keys, self._alarm_keys = self._alarm_keys, {}
        for key, cnt in keys.items():
            if key[2 * s] == run:
                if key[2 * s + 1] != typical:
                    continue
                key = (_RIGHT, 0, *key[2:]) if s == 0 else (*key[:2], _RIGHT, 0, key[4])
            self._add_alarm_key(key, cnt)
        waiting = []
        for sw_id, sensor, r, period in self._right_wait:
            if sensor == s and r == run:
                self._set_switch(sw_id, 1, period == typical)
            else:
                waiting.append((sw_id, sensor, r, period))
        self._right_wait = waiting
        return typical

    def _zones_step(
        self, s: int, valid: np.ndarray, referred: np.ndarray, active: np.ndarray, k0: int
    ) -> list[tuple[int, int]]:
        """Track sensor ``s``'s zones (runs where it is not valid) and their first
        distorted sample; return the exclusions that start in the block."""
        ids, ended = self._zone_runs[s].step(~valid, k0)
        by_run = self._zone_by_run[s]
        in_block = ids >= 0
        if in_block.any():
            runs, first_j = np.unique(ids[in_block], return_index=True)
            first_k = np.flatnonzero(in_block)[first_j]
            for run, j in zip(runs.tolist(), first_k.tolist(), strict=True):
                if run not in by_run:
                    by_run[run] = _Zone(run=run, a=k0 + j)
                    self._zones[s].append(by_run[run])
                    self._zones_total += 1
        dev = ~valid & (np.abs(referred) > self.tol)
        excl: list[tuple[int, int]] = []
        if dev.any():
            runs, first_j = np.unique(ids[dev], return_index=True)
            first_k = np.flatnonzero(dev)[first_j]
            for run, j in zip(runs.tolist(), first_k.tolist(), strict=True):
                zone = by_run[run]
                if zone.first is not None:
                    continue
                zone.first = k0 + j
                if j > 0:
                    before = int(active[j - 1])
                else:
                    before = int(active[0]) if self._last_active is None else self._last_active
                if before == s + 1:
                    excl.append((zone.first, zone.first + self.exclude))
        for run, a, stop in ended:
            by_run[run].b = stop
            self._zone_spans[s].append((a, stop))
        return excl

    def _alarm_step(
        self,
        alarm: np.ndarray,
        readable: list[np.ndarray],
        run_ids: list[np.ndarray],
        periods: list[np.ndarray],
        ended_typical: list[dict[int, int]],
    ) -> None:
        """Count the alarm samples where both sensors may read right, by the runs and
        periods that decide it when the runs end (``ended_typical``: the runs that
        ended in the block)."""
        at_start = np.zeros(len(alarm), bool)
        if self._start_alarm_open:
            quiet = np.flatnonzero(~alarm)
            stop = int(quiet[0]) if len(quiet) else len(alarm)
            at_start[:stop] = True
            self._start_alarm_open = not len(quiet)
        sel = alarm & readable[0] & readable[1]
        if not sel.any():
            return
        rows = np.stack(
            [run_ids[0][sel], periods[0][sel], run_ids[1][sel], periods[1][sel], at_start[sel]],
            axis=1,
        )
        keys, counts = np.unique(rows, axis=0, return_counts=True)
        for key, cnt in zip(keys.tolist(), counts.tolist(), strict=True):
            parts = [int(key[0]), int(key[1]), int(key[2]), int(key[3])]
            for s in (0, 1):
                typical = ended_typical[s].get(parts[2 * s])
                if typical is not None:
                    if parts[2 * s + 1] != typical:
                        break
                    parts[2 * s : 2 * s + 2] = [_RIGHT, 0]
            else:
                self._add_alarm_key((parts[0], parts[1], parts[2], parts[3], bool(key[4])), cnt)

    def _add_alarm_key(self, key: tuple[int, int, int, int, bool], cnt: int) -> None:
        if key[0] == _RIGHT and key[2] == _RIGHT:
            self._false_alarm += cnt
            self._false_alarm_start += cnt if key[4] else 0
        else:
            self._alarm_keys[key] = self._alarm_keys.get(key, 0) + cnt

    def _add_events(self, events: Mapping[str, np.ndarray]) -> None:
        idx = np.asarray(events.get("index", np.zeros(0, np.int64)), np.int64)
        kinds = np.asarray(events.get("kind", np.zeros(len(idx), np.int8)))
        if kinds.dtype.kind in ("U", "S", "O"):
            codes = np.array([EVENT_CODES.get(str(k), 0) for k in kinds], np.int64)
        else:
            codes = kinds.astype(np.int64)
        if len(idx) and idx.min() < self._k:
            raise InputError(
                f"event at sample {int(idx.min())} given after its block (samples up to "
                f"{self._k} were scored): give events with the block that holds them"
            )
        new = {
            "index": idx,
            "code": codes,
            "sensor": np.asarray(events.get("sensor", np.zeros(len(idx))), np.int64),
            "value": np.asarray(events.get("value", np.zeros(len(idx))), np.int64),
        }
        ids = np.full(len(idx), -1, np.int64)
        for j in np.flatnonzero((codes == EventKind.SWITCH) & np.isin(new["value"], (1, 2))):
            ids[j] = self._next_switch
            self._switches[self._next_switch] = [None, None]
            self._next_switch += 1
        merged = {k: np.r_[self._events[k], v] for k, v in new.items()}
        ids = np.r_[self._event_switch_ids, ids]
        windowed = np.r_[self._windowed_mask, np.zeros(len(idx), bool)]
        order = np.argsort(merged["index"], kind="stable")
        self._events = {k: v[order] for k, v in merged.items()}
        self._event_switch_ids = ids[order]
        self._windowed_mask = windowed[order]

    def _switch_windows(
        self,
        k0: int,
        k1: int,
        readable: list[np.ndarray],
        run_ids: list[np.ndarray],
        periods: list[np.ndarray],
        ended_typical: list[dict[int, int]],
    ) -> None:
        """For the switch events in the block: did the sensor switched away from read
        right over the ``margin_samples`` before the switch and at it?"""
        ev = self._events
        todo = np.flatnonzero(
            (self._event_switch_ids >= 0) & ~self._windowed_mask & (ev["index"] < k1)
        )
        for j in todo.tolist():
            self._windowed_mask[j] = True
            idx, s = int(ev["index"][j]), int(ev["value"][j]) - 1
            tail = self._tail[s]
            base = k0 - len(tail[0])
            lo, hi = max(0, idx - self.margin) - base, idx + 1 - base
            ok = np.r_[tail[2], readable[s]][lo:hi]
            runs = np.r_[tail[0], run_ids[s]][lo:hi]
            pers = np.r_[tail[1], periods[s]][lo:hi]
            sw_id = int(self._event_switch_ids[j])
            if not (ok.all() and (runs == runs[0]).all() and (pers == pers[0]).all()):
                self._set_switch(sw_id, 1, False)
            elif int(runs[0]) in ended_typical[s]:
                self._set_switch(sw_id, 1, int(pers[0]) == ended_typical[s][int(runs[0])])
            else:
                self._right_wait.append((sw_id, s, int(runs[0]), int(pers[0])))

    def _set_switch(self, sw_id: int, what: int, value: bool) -> None:
        """Record whether switch ``sw_id`` is false (``what`` 0) or left a sensor reading
        right (1); count it once both are known."""
        entry = self._switches[sw_id]
        entry[what] = value
        if entry[0] is not None and entry[1] is not None:
            del self._switches[sw_id]
            if entry[0]:
                self._false_sw += 1
                self._false_sw_right += int(entry[1])

    def _resolve_events(self, horizon: int) -> None:
        """Events before sample ``horizon`` (every zone that may cover them is known):
        switches in or out of a zone of the sensor left, detections in a zone or
        false."""
        ev = self._events
        done = int(np.searchsorted(ev["index"], horizon, side="left"))
        if done == 0:
            return
        for j in range(done):
            idx, code, sensor = int(ev["index"][j]), int(ev["code"][j]), int(ev["sensor"][j])
            sw_id = int(self._event_switch_ids[j])
            if sw_id >= 0:
                old = int(ev["value"][j])
                inside = any(z.covers(idx, self.margin) for z in self._zones[old - 1])
                self._set_switch(sw_id, 0, not inside)
            if code in (EventKind.DISTORTION, EventKind.MASKED):
                hit = False
                for zone in self._zones[sensor - 1]:
                    if zone.covers(idx, self.margin):
                        hit = True
                        if zone.detected_at is None or idx < zone.detected_at:
                            zone.detected_at = idx
                self._false_det += int(not hit)
        self._events = {k: v[done:] for k, v in ev.items()}
        self._event_switch_ids = self._event_switch_ids[done:]
        self._windowed_mask = self._windowed_mask[done:]

    def _finalize_zones(self, horizon: int) -> None:
        """Score the zones that closed before ``horizon`` (their events all resolved)."""
        for s in (0, 1):
            keep = []
            for zone in self._zones[s]:
                if zone.b is None or zone.b > horizon:
                    keep.append(zone)
                    continue
                if zone.first is not None:
                    self._distorted += 1
                    if zone.detected_at is not None:
                        self._detected += 1
                        self._delays[s].append(zone.detected_at - zone.first)
                    else:
                        self._missed += 1
                del self._zone_by_run[s][zone.run]
            self._zones[s] = keep

    def _error_step(
        self, err: np.ndarray, alarm: np.ndarray, excl_new: list[tuple[int, int]], k0: int
    ) -> None:
        n = len(err)
        excluded = np.zeros(n, bool)
        excluded[: max(0, self._excl_end - k0)] = True
        for a, b in excl_new:
            excluded[a - k0 : b - k0] = True
            self._excl_end = max(self._excl_end, b)
        abs_err = np.abs(err)
        self._max_err = max(self._max_err, float(abs_err.max()))
        self._sum_sq += float(np.sum(err**2))
        if (~excluded).any():
            self._any_excl_free = True
            self._max_excl = max(self._max_excl, float(abs_err[~excluded].max()))
        if (~alarm).any():
            self._any_unflagged = True
            self._max_unflagged = max(self._max_unflagged, float(abs_err[~alarm].max()))
        self._alarm += int(np.count_nonzero(alarm))

    def _slip_step(self, both_valid: np.ndarray, err: np.ndarray, k0: int) -> None:
        """Count slips: the changes of the typical count error between the runs where
        both sensors are valid."""
        count_err = np.round(err / 60.0).astype(np.int64)
        self._max_count_err = max(self._max_count_err, int(np.max(np.abs(count_err))))
        ids, ended = self._both_runs.step(both_valid, k0)
        self._both_modes.add(ids[both_valid], count_err[both_valid])
        for run, _, _ in ended:
            self._end_both_run(run)

    def _end_both_run(self, run: int) -> None:
        typical = self._both_modes.pop_mode(run)
        self._slips += abs(typical - self._slip_prev)
        self._slip_prev = typical

    def _floor_step(
        self, recording: Mapping[str, np.ndarray], valid: list[np.ndarray], emi: list[np.ndarray]
    ) -> None:
        """The healthy floor's parts: each sensor's raw phase error modulo whole periods
        where it is valid and not hit by EMI, and the pair's offset on healthy track."""
        truth_phase = np.asarray(recording["truth_phase_deg"], np.float64)
        errs, quiets = [], []
        for s in (0, 1):
            e = np.asarray(recording[f"s{s + 1}_phase"], np.float64) - truth_phase
            errs.append(e - 60.0 * np.round(e / 60.0))
            quiets.append(valid[s] & ~emi[s])
        both = quiets[0] & quiets[1]
        if both.any():
            d = errs[0][both] - errs[1][both]
            self._offset.add(d - 60.0 * np.round(d / 60.0))
        if quiets[0].any():
            self._any_quiet[0] = True
            self._floor[0] = max(self._floor[0], float(np.max(np.abs(errs[0][quiets[0]]))))
        if quiets[1].any():
            self._any_quiet[1] = True
            e2 = errs[1][quiets[1]]
            self._e2_range = [min(self._e2_range[0], float(e2.min())),
                              max(self._e2_range[1], float(e2.max()))]  # fmt: skip

    # -- end of stream -----------------------------------------------------------------

    def finish(self) -> SwitchingMetrics:
        """Close the open runs and zones and return the metrics of the whole stream."""
        n = self._k
        for s in (0, 1):
            for run, _, _ in self._valid_runs[s].close(n):
                self._end_valid_run(s, run)
            for run, a, stop in self._zone_runs[s].close(n):
                self._zone_by_run[s][run].b = stop
                self._zone_spans[s].append((a, stop))
        for run, _, _ in self._both_runs.close(n):
            self._end_both_run(run)
        # switches at or after the last sample: no window to read
        for j in np.flatnonzero((self._event_switch_ids >= 0) & ~self._windowed_mask):
            self._set_switch(int(self._event_switch_ids[j]), 1, False)
        self._resolve_events(np.iinfo(np.int64).max)
        self._finalize_zones(np.iinfo(np.int64).max)
        floor = self._floor[0] if self._any_quiet[0] else 0.0
        if self._any_quiet[1]:
            # sensor 2 in sensor 1's frame: plus the pair's offset on healthy track (the
            # output is referred to sensor 1; the switcher learns that offset)
            med = self._offset.quantile(0.5) if self._offset.count else 0.0
            lo, hi = self._e2_range
            floor = max(floor, hi + med, -(lo + med))
        peaks, noise_p999, noise_max = self._statistics_scores(n)
        return SwitchingMetrics(
            samples=n,
            zones=self._zones_total,
            distorted_zones=self._distorted,
            detected=self._detected,
            missed_switches=self._missed,
            false_switches=self._false_sw,
            false_detections=self._false_det,
            count_slips=int(self._slips),
            max_abs_count_error=self._max_count_err,
            delays_samples=self._delays[0] + self._delays[1],
            max_phase_error_deg=self._max_err,
            rms_phase_error_deg=float(np.sqrt(self._sum_sq / n)) if n else 0.0,
            max_phase_error_excl_deg=self._max_excl if self._any_excl_free else 0.0,
            max_unflagged_error_deg=self._max_unflagged if self._any_unflagged else 0.0,
            healthy_floor_deg=floor,
            alarm_samples=self._alarm,
            false_alarm_samples=self._false_alarm,
            false_alarm_samples_at_start=self._false_alarm_start,
            false_switches_reading_right=self._false_sw_right,
            peak_statistic=peaks,
            noise_statistic_p999=noise_p999,
            noise_statistic_max=noise_max,
        )

    def _statistics_scores(self, n: int) -> tuple[list[float], float, float]:
        """Peak decision statistic per zone and the noise quantiles outside the zones."""
        if self._stats is None:
            return [], 0.0, 0.0
        stats = [np.concatenate(parts) if parts else np.zeros(0) for parts in self._stats]
        peaks: list[float] = []
        quiet_parts = []
        for s in (0, 1):
            in_zone = np.zeros(n, bool)
            for a, b in sorted(self._zone_spans[s]):
                hi = min(n, b + self.margin)
                in_zone[max(0, a - self.margin) : hi] = True
                peaks.append(float(np.nanmax(np.r_[stats[s][a:hi], 0.0])))
            quiet_parts.append(stats[s][~in_zone])
        quiet = np.concatenate(quiet_parts)
        quiet = quiet[np.isfinite(quiet)]
        if not len(quiet):
            return peaks, 0.0, 0.0
        return peaks, float(np.quantile(quiet, 0.999)), float(np.max(quiet))


def evaluate_switching(
    output: dict[str, np.ndarray],
    events: dict[str, np.ndarray],
    recording: dict[str, np.ndarray],
    *,
    spacing_periods: int = 3,
    count_modulus: int = 65536,
    distortion_tol_deg: float = 5.0,
    margin_samples: int = 20,
    exclude_samples: int = 10,
    statistics: tuple[np.ndarray, np.ndarray] | None = None,
) -> SwitchingMetrics:
    """Score a switching output against the truth columns of its recording: one block of
    :class:`SwitchingScorer`.

    Parameters
    ----------
    output
        Switching result columns (``phase_unwrapped_deg``, ``active``, ``alarm``).
    events
        Events table columns (``index``, ``kind`` as names or codes, ``sensor``).
    recording
        Recording columns including ``s{i}_phase``, ``s{i}_count`` and the truth columns
        ``truth_count``, ``truth_phase_deg``, ``truth_s1_valid``, ``truth_s2_valid``.
    statistics
        Optional decision statistics of both sensors' detectors, for the peak-to-noise table.
    """
    check_truth_columns(output, recording, SIM_TRUTH)
    scorer = SwitchingScorer(
        spacing_periods=spacing_periods,
        count_modulus=count_modulus,
        distortion_tol_deg=distortion_tol_deg,
        margin_samples=margin_samples,
        exclude_samples=exclude_samples,
    )
    scorer.process(output, recording, events, statistics)
    return scorer.finish()
