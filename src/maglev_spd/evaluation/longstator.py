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
  healthy track, the pair's offset that the output is referred to).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from maglev_spd.errors import RecordingError
from maglev_spd.longstator.events import EVENT_CODES, EventKind
from maglev_spd.longstator.preprocess import PhaseConverter

__all__ = ["SwitchingMetrics", "check_truth_columns", "evaluate_switching", "runs_of"]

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


def _reading_right(
    raw_err: np.ndarray, valid: np.ndarray, emi: np.ndarray | None, tol_deg: float
) -> np.ndarray:
    """Where a sensor reads right: valid, no EMI, and its raw error ``raw_err`` [deg] within
    ``tol_deg`` of the whole periods it is off by over most of its valid run."""
    right = np.zeros(len(raw_err), bool)
    for a, b in runs_of(valid):
        periods = np.round(raw_err[a:b] / 60.0)
        vals, cnts = np.unique(periods, return_counts=True)
        typical = 60.0 * vals[np.argmax(cnts)]
        right[a:b] = np.abs(raw_err[a:b] - typical) < tol_deg
    if emi is not None:
        right &= ~emi
    return right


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
    """Score a switching output against the truth columns of its recording.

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
    n = check_truth_columns(
        output, recording, ("truth_count", "truth_phase_deg", "truth_s1_valid", "truth_s2_valid")
    )
    truth = 60.0 * recording["truth_count"].astype(np.float64) + recording["truth_phase_deg"]
    out = output["phase_unwrapped_deg"].astype(np.float64)
    turn = 60.0 * count_modulus
    err = out - truth
    err -= turn * np.round(err[0] / turn)  # the output's count frame starts at the raw count
    # each sensor referred to sensor 1, in the same frame as truth: its converted phase
    # (paper A §2's spike handling) and its raw reading 60 n + p_h
    referred = []
    right = []
    for i in (1, 2):
        conv = PhaseConverter(count_modulus=count_modulus).process(
            recording[f"s{i}_phase"], recording[f"s{i}_count"]
        )
        p = conv["p_ha"] + (60.0 * spacing_periods if i == 2 else 0.0)
        frame = turn * np.round((p[0] - truth[0]) / turn)
        referred.append(p - frame - truth)
        raw = 60.0 * (conv["count_unwrapped"] + (spacing_periods if i == 2 else 0))
        raw_err = raw + np.asarray(recording[f"s{i}_phase"], np.float64) - frame - truth
        emi = recording.get(f"truth_s{i}_emi")
        right.append(
            _reading_right(
                raw_err,
                np.asarray(recording[f"truth_s{i}_valid"], bool),
                None if emi is None else np.asarray(emi, bool),
                distortion_tol_deg,
            )
        )
    kinds = events.get("kind", np.zeros(0, np.int8))
    if kinds.dtype.kind in ("U", "S", "O"):
        codes = np.array([EVENT_CODES.get(str(k), 0) for k in kinds], np.int64)
    else:
        codes = np.asarray(kinds, np.int64)
    ev_index = np.asarray(events.get("index", np.zeros(0, np.int64)), np.int64)
    ev_sensor = np.asarray(events.get("sensor", np.zeros(0, np.int64)), np.int64)
    active = np.asarray(output["active"], np.int64)

    zones_total = distorted = detected = missed = 0
    delays: list[int] = []
    peaks: list[float] = []
    excluded = np.zeros(n, bool)
    in_zone = [np.zeros(n, bool), np.zeros(n, bool)]
    for i in (1, 2):
        valid = np.asarray(recording[f"truth_s{i}_valid"], bool)
        for a, b in runs_of(~valid):
            zones_total += 1
            lo, hi = max(0, a - margin_samples), min(n, b + margin_samples)
            in_zone[i - 1][lo:hi] = True
            dev = np.flatnonzero(np.abs(referred[i - 1][a:b]) > distortion_tol_deg)
            sel = np.isin(codes, _DETECTION) & (ev_sensor == i) & (ev_index >= lo) & (ev_index < hi)
            if statistics is not None:
                peaks.append(float(np.nanmax(np.r_[statistics[i - 1][a:hi], 0.0])))
            if len(dev) == 0:
                continue
            distorted += 1
            first = a + int(dev[0])
            if sel.any():
                detected += 1
                delays.append(int(ev_index[sel].min()) - first)
            else:
                missed += 1
            if active[max(first - 1, 0)] == i:
                excluded[first : first + exclude_samples] = True
    sw = codes == EventKind.SWITCH
    false_sw = false_sw_right = 0
    ev_value = np.asarray(events.get("value", np.zeros(len(ev_index), np.int64)), np.int64)
    for idx, old in zip(ev_index[sw], ev_value[sw], strict=True):
        # a switch event's value is the sensor switched away from (0: from no sensor)
        if old in (1, 2) and not in_zone[old - 1][idx]:
            false_sw += 1
            false_sw_right += bool(right[old - 1][max(0, idx - margin_samples) : idx + 1].all())
    dist = np.isin(codes, _DETECTION)
    false_det = sum(
        1 for idx, s in zip(ev_index[dist], ev_sensor[dist], strict=True) if not in_zone[s - 1][idx]
    )
    both_valid = np.asarray(recording["truth_s1_valid"], bool) & np.asarray(
        recording["truth_s2_valid"], bool
    )
    count_err = np.round(err / 60.0).astype(np.int64)
    slips = 0
    prev = 0
    for a, b in runs_of(both_valid):
        vals, cnts = np.unique(count_err[a:b], return_counts=True)
        typical = int(vals[np.argmax(cnts)])
        slips += abs(typical - prev)
        prev = typical
    abs_err = np.abs(err)
    unflagged = ~np.asarray(output["alarm"], bool)
    floor = 0.0
    quiets = []
    errs = []
    for i in (1, 2):
        quiet = np.asarray(recording[f"truth_s{i}_valid"], bool).copy()
        if f"truth_s{i}_emi" in recording:
            quiet &= ~np.asarray(recording[f"truth_s{i}_emi"], bool)
        # the sensor's raw phase against truth, modulo whole periods (the sensors are a
        # whole number of periods apart), so no converter's spike handling enters it
        e = np.asarray(recording[f"s{i}_phase"], np.float64) - recording["truth_phase_deg"]
        quiets.append(quiet)
        errs.append(e - 60.0 * np.round(e / 60.0))
    # sensor 2 in sensor 1's frame: plus the pair's mean offset on healthy track (the
    # output is referred to sensor 1; the switcher learns that offset)
    both = quiets[0] & quiets[1]
    if both.any():
        d = errs[0][both] - errs[1][both]
        errs[1] = errs[1] + float(np.median(d - 60.0 * np.round(d / 60.0)))
    for e, quiet in zip(errs, quiets, strict=True):
        if quiet.any():
            floor = max(floor, float(np.max(np.abs(e[quiet]))))
    noise_p999 = noise_max = 0.0
    if statistics is not None:
        quiet = np.r_[statistics[0][~in_zone[0]], statistics[1][~in_zone[1]]]
        quiet = quiet[np.isfinite(quiet)]
        if len(quiet):
            noise_p999 = float(np.quantile(quiet, 0.999))
            noise_max = float(np.max(quiet))
    false_alarm = ~unflagged & right[0] & right[1]
    start_alarm = runs_of(~unflagged)[0][1] if n and not unflagged[0] else 0
    return SwitchingMetrics(
        samples=n,
        zones=zones_total,
        distorted_zones=distorted,
        detected=detected,
        missed_switches=missed,
        false_switches=false_sw,
        false_detections=int(false_det),
        count_slips=int(slips),
        max_abs_count_error=int(np.max(np.abs(count_err))) if n else 0,
        delays_samples=delays,
        max_phase_error_deg=float(abs_err.max()) if n else 0.0,
        rms_phase_error_deg=float(np.sqrt(np.mean(err**2))) if n else 0.0,
        max_phase_error_excl_deg=float(abs_err[~excluded].max()) if (~excluded).any() else 0.0,
        max_unflagged_error_deg=float(abs_err[unflagged].max()) if unflagged.any() else 0.0,
        healthy_floor_deg=floor,
        alarm_samples=int(np.count_nonzero(output["alarm"])),
        false_alarm_samples=int(np.count_nonzero(false_alarm)),
        false_alarm_samples_at_start=int(np.count_nonzero(false_alarm[:start_alarm])),
        false_switches_reading_right=int(false_sw_right),
        peak_statistic=peaks,
        noise_statistic_p999=noise_p999,
        noise_statistic_max=noise_max,
    )
