"""Long-stator switching scored from the recording contract's truth alone.

A recording from another sensor model carries only the contract's truth columns
(``truth_position_m``, ``truth_s1_valid``, ``truth_s2_valid``; no ``truth_count`` or
``truth_phase_deg``). Its ideal output is sensor 1's phase of travel, ``60 x / τ``, up to a
constant: sensor 1's phase zero is calibrated on its own and its count starts anywhere.
Definitions (in samples of the recording):

- *error* ``e(k) = phase_unwrapped_deg(k) - 60 x(k)/τ - c``, with ``c`` the median of
  that difference over the first second's unalarmed samples (a lost count shows as ±60°).
- *healthy error* ``h(k)``: the smallest, over the sensors valid at ``k``, of the sensor's
  own raw phase error modulo whole periods, each with its own constant removed the same
  way (0 where neither is valid). It is the error a healthy sensor has anyway.
- *silent samples*: unalarmed samples with ``|e| > h + silent_tol_deg``.
- *count slips*: over the unflagged samples in order, the sum of the changes between the
  settled levels of ``round(e / 60)`` (held for at least ``SETTLED_SAMPLES``).
- *alarm share after start*: alarm samples after the first ``start_s`` of the recording,
  over the samples after it.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from maglev_spd.evaluation.longstator import check_truth_columns

__all__ = ["ContractSwitchingMetrics", "evaluate_switching_contract", "first_second_median"]

#: a count-error level held this long [samples] is settled (shorter: a spike)
SETTLED_SAMPLES = 10
#: the truth columns of the recording contract (design.md §2) that this scorer reads
CONTRACT_TRUTH = ("truth_position_m", "truth_s1_valid", "truth_s2_valid")


@dataclass
class ContractSwitchingMetrics:
    """Scores of one switching run against the contract's truth (module docstring)."""

    samples: int
    count_slips: int
    silent_samples: int
    max_unflagged_excess_deg: float
    alarm_samples: int
    alarm_samples_after_start: int
    alarm_share_after_start: float
    healthy_floor_p999_deg: float

    def as_dict(self) -> dict[str, object]:
        """Plain dict (for JSON and tables)."""
        return asdict(self)


def first_second_median(diff: np.ndarray, t: np.ndarray, usable: np.ndarray) -> float:
    """Median of ``diff`` over the first second of ``usable`` samples (nan when none)."""
    idx = np.flatnonzero(usable)
    if len(idx) == 0:
        return float("nan")
    sel = idx[t[idx] < t[idx[0]] + 1.0]
    return float(np.median(diff[sel]))


def evaluate_switching_contract(
    output: dict[str, np.ndarray],
    recording: dict[str, np.ndarray],
    *,
    tooth_slot_period_mm: float = 86.0,
    silent_tol_deg: float = 5.0,
    start_s: float = 0.05,
) -> ContractSwitchingMetrics:
    """Score a switching output against ``truth_position_m`` and the validity flags.

    Parameters
    ----------
    output
        Switching result columns (``phase_unwrapped_deg``, ``alarm``).
    recording
        Recording columns: ``t``, ``s{i}_phase``, ``s{i}_count`` and the contract's truth.
    tooth_slot_period_mm
        τ [mm]: 60° of phase.
    silent_tol_deg
        An unalarmed sample this far [deg] above the healthy error is silently wrong.
    start_s
        Alarms in the first this many seconds are not counted in the share [s].

    Examples
    --------
    >>> import numpy as np
    >>> k = np.arange(4000)
    >>> x = 0.002 * k                                  # 2 mm per sample
    >>> ideal = 60.0 * x / 0.086 + 7.0
    >>> rec = {"t": 5e-4 * k, "truth_position_m": x, "truth_s1_valid": np.ones(4000, bool),
    ...        "truth_s2_valid": np.ones(4000, bool), "s1_phase": np.mod(ideal, 60.0),
    ...        "s1_count": (ideal // 60).astype(int), "s2_phase": np.mod(ideal, 60.0),
    ...        "s2_count": (ideal // 60).astype(int) - 3}
    >>> out = {"phase_unwrapped_deg": ideal.copy(), "alarm": np.zeros(4000, bool)}
    >>> out["phase_unwrapped_deg"][3000:] -= 60.0      # a lost count
    >>> m = evaluate_switching_contract(out, rec)
    >>> m.count_slips, m.silent_samples
    (1, 1000)
    """
    n = check_truth_columns(output, recording, ("t", *CONTRACT_TRUTH))
    t = np.asarray(recording["t"], np.float64)
    ideal = (
        60.0 * np.asarray(recording["truth_position_m"], np.float64) / (tooth_slot_period_mm * 1e-3)
    )
    alarm = np.asarray(output["alarm"], bool)
    raw = np.asarray(output["phase_unwrapped_deg"], np.float64) - ideal
    err = raw - first_second_median(raw, t, ~alarm)
    valid = [np.asarray(recording[f"truth_s{i}_valid"], bool) for i in (1, 2)]
    own = []
    for i in (1, 2):
        e = np.asarray(recording[f"s{i}_phase"], np.float64) - ideal
        e = e - 60.0 * np.round(e / 60.0)
        c = first_second_median(e, t, valid[i - 1])
        if np.isnan(c):
            c = float(np.median(e[valid[i - 1]])) if valid[i - 1].any() else 0.0
        e = e - c
        own.append(np.where(valid[i - 1], np.abs(e - 60.0 * np.round(e / 60.0)), np.inf))
    healthy = np.minimum(own[0], own[1])
    healthy[~np.isfinite(healthy)] = 0.0
    excess = np.abs(err) - healthy
    unflagged = ~alarm
    silent = unflagged & (excess > silent_tol_deg)
    # count slips: changes between the settled levels of the count error on unflagged
    # samples (a level holds for at least SETTLED_SAMPLES; shorter ones are spikes,
    # which the silent samples count)
    count_err = np.round(err[unflagged] / 60.0)
    starts = np.flatnonzero(np.r_[True, np.diff(count_err) != 0])
    lengths = np.diff(np.r_[starts, len(count_err)])
    levels = count_err[starts[lengths >= SETTLED_SAMPLES]]
    slips = int(np.abs(np.diff(levels)).sum()) if len(levels) else 0
    after = t >= t[0] + start_s if n else np.zeros(0, bool)
    n_after = int(after.sum())
    alarm_after = int(np.count_nonzero(alarm & after))
    floor = np.r_[own[0][valid[0]], own[1][valid[1]]]
    return ContractSwitchingMetrics(
        samples=n,
        count_slips=slips,
        silent_samples=int(silent.sum()),
        max_unflagged_excess_deg=float(excess[unflagged].max()) if unflagged.any() else 0.0,
        alarm_samples=int(alarm.sum()),
        alarm_samples_after_start=alarm_after,
        alarm_share_after_start=alarm_after / n_after if n_after else 0.0,
        healthy_floor_p999_deg=float(np.quantile(floor, 0.999)) if len(floor) else 0.0,
    )
