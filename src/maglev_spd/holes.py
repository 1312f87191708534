"""Holes in a recording's time column: where the stages restart (a resync).

A step of ``t`` longer than :data:`HOLE_FACTOR` configured sample periods means samples are
missing there (a logger pause, a cut-and-joined file). No stage can carry its state across
such a hole as if no time had passed unobserved, so the drivers
(:func:`~maglev_spd.longstator.run.run_switching`,
:func:`~maglev_spd.shortstator.pipeline.analyze_gaps`) split the recording into
*segments* at the holes and run fresh stages on each: a new start-up, whose outputs are
flagged until the pair (long-stator) or a joint matched to the map (short-stator)
re-establishes the position.

The threshold is in configured sample periods (the recording's rate is checked against
the configuration first), so a reader that sees the recording block by block finds the
same holes as one that sees it whole (:class:`HoleFinder`).

Examples
--------
>>> import numpy as np
>>> t = np.r_[np.arange(5) * 1e-3, 1.0 + np.arange(5) * 1e-3]
>>> holes = find_time_holes(t, 1e-3)
>>> [(h.row, round(h.length_s, 3)) for h in holes]
[(5, 0.996)]
>>> segment_bounds(len(t), holes)
[(0, 5), (5, 10)]
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

import numpy as np

__all__ = [
    "HOLE_FACTOR",
    "HoleFinder",
    "TimeHole",
    "describe_holes",
    "find_time_holes",
    "segment_bounds",
]

#: a step of ``t`` longer than this many configured sample periods is a hole
HOLE_FACTOR = 5.0


@dataclass(frozen=True)
class TimeHole:
    """One hole: ``row`` is the first sample after it (0-based, in the whole recording)."""

    row: int
    t_before_s: float
    t_after_s: float

    @property
    def length_s(self) -> float:
        """The step of ``t`` over the hole [s]."""
        return self.t_after_s - self.t_before_s

    def as_dict(self) -> dict[str, float | int]:
        """``row``, ``t_before_s``, ``t_after_s``, ``length_s`` (for a JSON summary)."""
        return {
            "row": self.row,
            "t_before_s": self.t_before_s,
            "t_after_s": self.t_after_s,
            "length_s": self.length_s,
        }


def find_time_holes(
    t: np.ndarray, sample_period_s: float, factor: float = HOLE_FACTOR, *, row0: int = 0
) -> list[TimeHole]:
    """Every step of ``t`` longer than ``factor · sample_period_s``; ``row0`` is the row of
    ``t[0]`` in the whole recording (a block's offset)."""
    t = np.asarray(t, np.float64)
    if len(t) < 2:
        return []
    bad = np.flatnonzero(np.diff(t) > factor * sample_period_s)
    return [TimeHole(row0 + int(k) + 1, float(t[k]), float(t[k + 1])) for k in bad]


def segment_bounds(n: int, holes: list[TimeHole], row0: int = 0) -> list[tuple[int, int]]:
    """``(lo, hi)`` row ranges (local to a block starting at ``row0``) between the holes."""
    cuts = [h.row - row0 for h in holes if 0 < h.row - row0 < n]
    edges = [0, *cuts, n]
    return [(lo, hi) for lo, hi in itertools.pairwise(edges) if hi > lo]


class HoleFinder:
    """Find holes block by block (the step between two blocks included).

    Examples
    --------
    >>> import numpy as np
    >>> f = HoleFinder(1e-3)
    >>> f.feed(np.arange(3) * 1e-3), [h.row for h in f.feed(np.array([0.5, 0.501]))]
    ([], [3])
    """

    def __init__(self, sample_period_s: float, factor: float = HOLE_FACTOR) -> None:
        self.sample_period_s = sample_period_s
        self.factor = factor
        self.rows = 0
        self.last_t: float | None = None
        self.holes: list[TimeHole] = []

    def feed(self, t: np.ndarray) -> list[TimeHole]:
        """The holes before or inside this block (also kept in :attr:`holes`)."""
        t = np.asarray(t, np.float64)
        if not len(t):
            return []
        if self.last_t is not None:
            found = find_time_holes(
                np.r_[self.last_t, t], self.sample_period_s, self.factor, row0=self.rows - 1
            )
        else:
            found = find_time_holes(t, self.sample_period_s, self.factor, row0=self.rows)
        self.rows += len(t)
        self.last_t = float(t[-1])
        self.holes.extend(found)
        return found


def describe_holes(holes: list[TimeHole], path: str | None = None) -> str | None:
    """One line on the holes (the command's summary and warning), or ``None``."""
    if not holes:
        return None
    big = max(holes, key=lambda h: h.length_s)
    total = sum(h.length_s for h in holes)
    where = f"{path}, column 't': " if path else ""
    return (
        f"{where}{len(holes)} hole(s) in t longer than {HOLE_FACTOR:g} sample periods "
        f"({total:.6g} s missing; largest {big.length_s:.6g} s before row {big.row}, "
        f"t={big.t_after_s:.6g} s): the stages restart after each hole and their outputs are "
        "flagged until the position is re-established"
    )
