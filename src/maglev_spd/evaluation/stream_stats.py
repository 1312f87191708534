"""Running statistics for scoring a recording block by block in bounded memory.

A scorer that reads a recording in batches cannot hold its samples; what it needs of
the whole recording it keeps here, in state whose size does not grow with the
recording's length:

- :class:`RunTracker`: the maximal runs of a mask (their ids, starts and stops) across
  blocks;
- :class:`RunModes`: per run, the counts of an integer value, so the run's most frequent
  value is known when it ends;
- :class:`BinnedQuantile`: quantiles of a bounded value from a histogram of fixed bins
  (each bin keeps its smallest and largest value, so a quantile is exact when the values
  of its bin are equal, and within a bin's width otherwise).

All three give the same result for any split of the stream into blocks.
"""

from __future__ import annotations

import numpy as np

__all__ = ["BinnedQuantile", "RunModes", "RunTracker"]


class RunTracker:
    """Maximal runs ``[start, stop)`` of a boolean mask fed block by block.

    :meth:`step` numbers every True sample with its run's id (0, 1, ... in order; -1
    where the mask is False) and reports the runs that ended in the block; :meth:`close`
    ends the open run at the end of the stream.

    Examples
    --------
    >>> tr = RunTracker()
    >>> ids, ended = tr.step(np.array([0, 1, 1], bool), 0)
    >>> ids.tolist(), ended
    ([-1, 0, 0], [])
    >>> ids, ended = tr.step(np.array([1, 0, 1], bool), 3)
    >>> ids.tolist(), ended
    ([0, -1, 1], [(0, 1, 4)])
    >>> tr.close(6)
    [(1, 5, 6)]
    """

    def __init__(self) -> None:
        self.open = False
        self.next_id = 0
        self.start = 0

    def step(self, mask: np.ndarray, k0: int) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
        """Run ids of the block starting at sample ``k0``, and the ``(id, start, stop)``
        of the runs that ended in it."""
        m = np.asarray(mask, bool)
        if len(m) == 0:
            return np.zeros(0, np.int64), []
        prev = np.r_[self.open, m[:-1]]
        starts = m & ~prev
        stops = ~m & prev
        ids = np.where(m, self.next_id - 1 + np.cumsum(starts), -1).astype(np.int64)
        start_of = dict(
            zip(ids[starts].tolist(), (k0 + np.flatnonzero(starts)).tolist(), strict=True)
        )
        if self.open:
            start_of[self.next_id - 1] = self.start
        ended: list[tuple[int, int, int]] = []
        for j in np.flatnonzero(stops).tolist():
            run = int(ids[j - 1]) if j > 0 else self.next_id - 1
            ended.append((run, start_of[run], k0 + j))
        if m[-1]:
            self.start = start_of[int(ids[-1])]
        self.next_id += int(starts.sum())
        self.open = bool(m[-1])
        return ids, ended

    def close(self, n: int) -> list[tuple[int, int, int]]:
        """End the open run at sample ``n`` (the stream's length)."""
        if not self.open:
            return []
        self.open = False
        return [(self.next_id - 1, self.start, n)]


class RunModes:
    """Counts of integer values per run id; :meth:`pop_mode` gives a run's most frequent
    value (the smallest of equally frequent ones, as ``np.unique`` and ``argmax``) and
    forgets the run.

    Examples
    --------
    >>> rm = RunModes()
    >>> rm.add(np.array([0, 0, 1]), np.array([5, 5, 7]))
    >>> rm.add(np.array([0]), np.array([4]))
    >>> rm.pop_mode(0), rm.pop_mode(1)
    (5, 7)
    """

    def __init__(self) -> None:
        self.counts: dict[int, dict[int, int]] = {}

    def add(self, run_ids: np.ndarray, values: np.ndarray) -> None:
        """Count ``values[k]`` in run ``run_ids[k]``."""
        r = np.asarray(run_ids, np.int64)
        if len(r) == 0:
            return
        v = np.asarray(values, np.int64)
        order = np.lexsort((v, r))
        r, v = r[order], v[order]
        first = np.flatnonzero(np.r_[True, (r[1:] != r[:-1]) | (v[1:] != v[:-1])])
        sizes = np.diff(np.r_[first, len(r)])
        for run, value, size in zip(
            r[first].tolist(), v[first].tolist(), sizes.tolist(), strict=True
        ):
            per = self.counts.setdefault(run, {})
            per[value] = per.get(value, 0) + size

    def pop_mode(self, run: int) -> int:
        """The most frequent value of ``run`` (0 for a run never counted)."""
        per = self.counts.pop(run, {})
        if not per:
            return 0
        top = max(per.values())
        return min(v for v, c in per.items() if c == top)


class BinnedQuantile:
    """Quantiles of values in ``[lo, hi]`` from a histogram of bins ``width`` wide.

    A value at a rank is the middle of the smallest and largest value in its bin: exact
    when they are equal, within ``width / 2`` otherwise; between ranks it is interpolated
    linearly as :func:`numpy.quantile` does. Values outside ``[lo, hi]`` go to the end
    bins; NaN is left out.

    Examples
    --------
    >>> bq = BinnedQuantile(-30.0, 30.0, 1e-3)
    >>> bq.add(np.full(5, 1.1)); bq.add(np.array([0.2, 7.0]))
    >>> round(bq.quantile(0.5), 12), bq.count
    (1.1, 7)
    """

    def __init__(self, lo: float, hi: float, width: float) -> None:
        self.lo = float(lo)
        self.width = float(width)
        bins = int(np.ceil((float(hi) - self.lo) / self.width)) + 1
        self.counts = np.zeros(bins, np.int64)
        self.mins = np.full(bins, np.inf)
        self.maxs = np.full(bins, -np.inf)

    @property
    def count(self) -> int:
        """How many values were added."""
        return int(self.counts.sum())

    def add(self, values: np.ndarray) -> None:
        """Add ``values`` (NaN left out)."""
        v = np.asarray(values, np.float64)
        v = v[~np.isnan(v)]
        if len(v) == 0:
            return
        idx = np.clip(np.floor((v - self.lo) / self.width), 0, len(self.counts) - 1)
        idx = idx.astype(np.int64)
        self.counts += np.bincount(idx, minlength=len(self.counts))
        np.minimum.at(self.mins, idx, v)
        np.maximum.at(self.maxs, idx, v)

    def _at_rank(self, cum: np.ndarray, rank: int) -> float:
        b = int(np.searchsorted(cum, rank, side="right"))
        return 0.5 * (float(self.mins[b]) + float(self.maxs[b]))

    def quantile(self, q: float) -> float:
        """The ``q`` quantile (NaN when no value was added)."""
        n = self.count
        if n == 0:
            return float("nan")
        cum = np.cumsum(self.counts)
        h = (n - 1) * float(q)
        lo = int(np.floor(h))
        v = self._at_rank(cum, lo)
        frac = h - lo
        if frac > 0 and lo + 1 < n:
            v += frac * (self._at_rank(cum, lo + 1) - v)
        return v
