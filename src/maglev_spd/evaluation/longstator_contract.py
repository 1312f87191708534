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
- *healthy floor p99.9*: the 0.999 quantile of the sensors' own errors where they are
  valid, from a histogram of :data:`FLOOR_BIN_DEG` bins (within that of the exact one).

:class:`ContractSwitchingScorer` scores block by block: the constants need the first
second, so the samples are held until it is seen (and a sensor's until it is first
valid), then each block is scored as it comes in bounded memory.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass

import numpy as np

from maglev_spd.evaluation.longstator import check_truth_columns
from maglev_spd.evaluation.stream_stats import BinnedQuantile

__all__ = [
    "ContractSwitchingMetrics",
    "ContractSwitchingScorer",
    "evaluate_switching_contract",
    "first_second_median",
]

#: a count-error level held this long [samples] is settled (shorter: a spike)
SETTLED_SAMPLES = 10
#: the truth columns of the recording contract (design.md §2) that this scorer reads
CONTRACT_TRUTH = ("truth_position_m", "truth_s1_valid", "truth_s2_valid")
#: bin width of the healthy floor's quantile [deg]
FLOOR_BIN_DEG = 1e-3
#: the columns the scorer reads of the output and of the recording
OUTPUT_COLUMNS = ("phase_unwrapped_deg", "alarm")
RECORDING_COLUMNS = ("t", "s1_phase", "s2_phase", *CONTRACT_TRUTH)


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
    check_truth_columns(output, recording, ("t", *CONTRACT_TRUTH))
    scorer = ContractSwitchingScorer(
        tooth_slot_period_mm=tooth_slot_period_mm, silent_tol_deg=silent_tol_deg, start_s=start_s
    )
    scorer.process(output, recording)
    return scorer.finish()


def _wrap(e: np.ndarray) -> np.ndarray:
    """``e`` modulo whole periods, in [-30, 30] [deg]."""
    return e - 60.0 * np.round(e / 60.0)


class ContractSwitchingScorer:
    """:func:`evaluate_switching_contract` block by block: feed aligned blocks of the
    output and the recording to :meth:`process`, then call :meth:`finish`. Any split
    gives the metrics of one block.

    Examples
    --------
    >>> k = np.arange(4000)
    >>> x = 0.002 * k
    >>> ideal = 60.0 * x / 0.086
    >>> rec = {"t": 5e-4 * k, "truth_position_m": x, "truth_s1_valid": np.ones(4000, bool),
    ...        "truth_s2_valid": np.ones(4000, bool), "s1_phase": np.mod(ideal, 60.0),
    ...        "s2_phase": np.mod(ideal, 60.0)}
    >>> out = {"phase_unwrapped_deg": ideal.copy(), "alarm": np.zeros(4000, bool)}
    >>> out["phase_unwrapped_deg"][3000:] -= 60.0
    >>> sc = ContractSwitchingScorer()
    >>> for lo in range(0, 4000, 1500):
    ...     sc.process({c: v[lo:lo + 1500] for c, v in out.items()},
    ...                {c: v[lo:lo + 1500] for c, v in rec.items()})
    >>> m = sc.finish()
    >>> m.count_slips, m.silent_samples
    (1, 1000)
    """

    def __init__(
        self,
        *,
        tooth_slot_period_mm: float = 86.0,
        silent_tol_deg: float = 5.0,
        start_s: float = 0.05,
    ) -> None:
        self.tau_m = float(tooth_slot_period_mm) * 1e-3
        self.silent_tol_deg = float(silent_tol_deg)
        self.start_s = float(start_s)
        self._held: list[dict[str, np.ndarray]] = []
        self._consts: list[float] | None = None  # output, sensor 1, sensor 2
        self._t0: float | None = None
        self._n = self._silent = self._alarm = self._alarm_after = self._after = 0
        self._max_excess = -np.inf
        self._any_unflagged = False
        self._level: float | None = None  # the count-error level running, its length
        self._level_len = 0
        self._settled: float | None = None
        self._slips = 0
        self._floor = BinnedQuantile(0.0, 30.0, FLOOR_BIN_DEG)

    def process(
        self, output: Mapping[str, np.ndarray], recording: Mapping[str, np.ndarray]
    ) -> None:
        """Score one block: ``output`` (``phase_unwrapped_deg``, ``alarm``) and the same
        rows of ``recording`` (``t``, ``s{i}_phase`` and the contract's truth)."""
        n = check_truth_columns(output, recording, ("t", *CONTRACT_TRUTH))
        if n == 0:
            return
        t = np.asarray(recording["t"], np.float64)
        ideal = 60.0 * np.asarray(recording["truth_position_m"], np.float64) / self.tau_m
        block = {
            "t": t,
            "alarm": np.asarray(output["alarm"], bool),
            "raw": np.asarray(output["phase_unwrapped_deg"], np.float64) - ideal,
        }
        for i in (1, 2):
            block[f"e{i}"] = _wrap(np.asarray(recording[f"s{i}_phase"], np.float64) - ideal)
            block[f"v{i}"] = np.asarray(recording[f"truth_s{i}_valid"], bool)
        if self._t0 is None:
            self._t0 = float(t[0])
        self._n += n
        if self._consts is not None:
            self._score(block)
            return
        self._held.append(block)
        self._consts = self._constants(final=False)
        if self._consts is not None:
            self._flush()

    def _constants(self, *, final: bool) -> list[float] | None:
        """The output's and the sensors' constants (medians over their first second),
        once the held samples give them all (``final``: at the end, with what there is)."""
        held = {k: np.concatenate([b[k] for b in self._held]) for k in self._held[0]}
        t = held["t"]
        consts = []
        for diff, usable in (
            (held["raw"], ~held["alarm"]),
            (held["e1"], held["v1"]),
            (held["e2"], held["v2"]),
        ):
            idx = np.flatnonzero(usable)
            if not final and (len(idx) == 0 or t[-1] < t[idx[0]] + 1.0):
                return None
            c = first_second_median(diff, t, usable)
            consts.append(c)
        # a sensor never valid: no constant (its error is never used)
        return [consts[0], *(0.0 if np.isnan(c) else c for c in consts[1:])]

    def _flush(self) -> None:
        held, self._held = self._held, []
        for block in held:
            self._score(block)

    def _score(self, b: dict[str, np.ndarray]) -> None:
        assert self._consts is not None and self._t0 is not None
        err = b["raw"] - self._consts[0]
        own = []
        for i in (1, 2):
            e = b[f"e{i}"] - self._consts[i]
            mag = np.abs(_wrap(e))
            self._floor.add(mag[b[f"v{i}"]])
            own.append(np.where(b[f"v{i}"], mag, np.inf))
        healthy = np.minimum(own[0], own[1])
        healthy[~np.isfinite(healthy)] = 0.0
        excess = np.abs(err) - healthy
        unflagged = ~b["alarm"]
        self._silent += int(np.count_nonzero(unflagged & (excess > self.silent_tol_deg)))
        if unflagged.any():
            self._any_unflagged = True
            self._max_excess = max(self._max_excess, float(excess[unflagged].max()))
        self._levels(np.round(err[unflagged] / 60.0))
        after = b["t"] >= self._t0 + self.start_s
        self._after += int(after.sum())
        self._alarm += int(b["alarm"].sum())
        self._alarm_after += int(np.count_nonzero(b["alarm"] & after))

    def _levels(self, count_err: np.ndarray) -> None:
        """Count slips: changes between the settled levels of the count error on
        unflagged samples (a level holds for at least SETTLED_SAMPLES; shorter ones are
        spikes, which the silent samples count)."""
        if len(count_err) == 0:
            return
        starts = np.flatnonzero(np.r_[True, count_err[1:] != count_err[:-1]])
        levels = count_err[starts].tolist()
        lengths = np.diff(np.r_[starts, len(count_err)]).tolist()
        if self._level is not None:
            if levels[0] == self._level:
                lengths[0] += self._level_len
            else:
                levels.insert(0, self._level)
                lengths.insert(0, self._level_len)
        for level, length in zip(levels[:-1], lengths[:-1], strict=True):
            self._settle(level, length)
        self._level, self._level_len = levels[-1], lengths[-1]

    def _settle(self, level: float, length: int) -> None:
        if length >= SETTLED_SAMPLES:
            if self._settled is not None:
                self._slips += int(abs(level - self._settled))
            self._settled = level

    def finish(self) -> ContractSwitchingMetrics:
        """The metrics of the whole stream."""
        if self._consts is None and self._held:
            self._consts = self._constants(final=True)
            self._flush()
        if self._level is not None:
            self._settle(self._level, self._level_len)
            self._level = None
        return ContractSwitchingMetrics(
            samples=self._n,
            count_slips=self._slips,
            silent_samples=self._silent,
            max_unflagged_excess_deg=self._max_excess if self._any_unflagged else 0.0,
            alarm_samples=self._alarm,
            alarm_samples_after_start=self._alarm_after,
            alarm_share_after_start=self._alarm_after / self._after if self._after else 0.0,
            healthy_floor_p999_deg=self._floor.quantile(0.999) if self._floor.count else 0.0,
        )
