"""Probe-pair choice by the fault rules and V = L/t at every joint (paper B steps 4–5).

The crossings of one levitation point are grouped into joint passages; the group closes
when every probe not marked faulty has crossed, or when a crossing arrives that cannot
belong to it (a probe already in the group, or a time the group's speed does not predict).
Travel direction follows from the order of the crossings; in reverse the probe order is
reversed (*logical* probe ``k`` is physical probe ``P + 1 − k``) before the rules apply.

A passage cut by the stream's start (the probes leading in the direction of travel crossed
before the first sample) or end (the trailing ones not yet, at :meth:`flush`) is dropped:
its missing probes are not marked faulty, the crossings present are a contiguous run of
probes at the sensor's trailing (start) / leading (end) end, in the order of travel.
A passage whose only crossings come from probes marked faulty is dropped (a noisy or
dropping-out probe makes bumps of its own). Fault set ``F`` (logical probes) = probes marked by
step 3 (any fault code during their bump
or at the group's end) ∪ probes without a crossing ∪ probes whose crossing is inconsistent
with the others (beyond the paper: with ≥ 3 crossings a line ``t = α + β·x`` is fitted and
the worst probe is dropped while its residual exceeds ``2/fs + 0.1·span``). Then, paper B
step 4 and design.md §5, with the open cases decided here:

============================  =========  ==========================================
F                             pair       status
============================  =========  ==========================================
{}                            1–3        ok
{1}, {2}, {1, 2}              3–4        degraded
{3}, {4}, {3, 4}              1–2        degraded
{1, 3}                        —          fault: alarm, speed stopped (paper)
three or more                 —          fault: alarm, speed stopped (paper)
{1, 4} (open)                 2–3        degraded: the only healthy pair
{2, 3} (open)                 1–4        degraded: the only healthy pair
{2, 4} (open)                 1–3        degraded: the healthy pair of the {} case
============================  =========  ==========================================

The paper's rules read "1 or 2 faulty → 3–4; 3 or 4 faulty → 1–2"; for {1, 4}, {2, 3} and
{2, 4} they point at a faulty pair either way, so we use the one pair of healthy probes left
(both crossings present and consistent when a third exists). ``V = L/t`` (step 5) with
``L`` the pair's probe spacing; signed, negative in reverse.

Joint width: the bump of a raised-cosine footprint over a joint has half-length
``H = (footprint + width)/2``; from the bump's area above ``off_mm`` and its peak ``A``,
``H = |V|·area / (A·(θ + sin θ)/π)``, ``θ = arccos(2·off/A − 1)``, averaged over the pair.
Height step: from the widest healthy probe pair's step measurement in the passage.

References: Tang et al., J. Hunan Univ. Tech. 39(1) 2025, §1.2.2 steps 4–5.

Examples
--------
>>> import numpy as np
>>> est = PairSpeedEstimator()
>>> v = 10.0
>>> tc = 1.0 + np.array([0.0, 0.08, 0.16, 0.24]) / v
>>> ev = est.process(np.array([1, 2, 3, 4]), tc, np.full(4, 12.0), np.full(4, 0.06),
...     np.full(4, 0.006), np.zeros(4, int), np.zeros(4, int), tc + 0.004,
...     np.zeros(0), np.zeros(0, int), np.zeros(0, int), np.zeros(0))
>>> round(float(ev["speed_mps"][0]), 6), str(ev["probes"][0]), str(ev["status"][0])
(10.0, '1-3', 'ok')
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

import numpy as np

from maglev_spd.errors import InputError
from maglev_spd.stage import Outputs, Stage

__all__ = [
    "BUMP_TOO_LONG",
    "EVENT_FIELDS",
    "SET_ASIDE",
    "PairSpeedEstimator",
    "choose_pair",
    "fault_words",
    "line_residuals",
]

_FAULT_WORDS = {
    1: "dead",
    2: "stuck",
    3: "noisy",
    4: "drifting",
    5: "dropouts",
    6: "no crossing",
    7: "inconsistent",
    8: "marked faulty",
    9: "bump too long",
    10: "set aside (within unlearned lags)",
}
#: reason code of a probe whose bump, at the fitted speed, is longer than any joint's
#: (:class:`~maglev_spd.shortstator.speed_lsq.LsqSpeedEstimator`; the pair rule never sets it)
BUMP_TOO_LONG = 9
#: reason code of a probe left out of a fit as out of line, by no more than the probes'
#: lags not yet learned allow (:class:`~maglev_spd.shortstator.speed_lsq.LsqSpeedEstimator`):
#: no evidence of a fault, so not named inconsistent
SET_ASIDE = 10
EVENT_FIELDS = (
    "t",
    "joint",
    "speed_mps",
    "width_mm",
    "step_mm",
    "probes",
    "status",
    "direction",
    "n_crossings",
    "accel_mps2",
    "t_emit",
)
_STEP_BUF = 64
#: A passage's crossings while it is open, as Python floats (``grp`` of the state):
#: one row per probe, ``[t_cross, peak_mm, area_mm_s, code, duration_s]``, NaN = none yet.
Group = list[list[float]]
_NO_ROW = [math.nan] * 5


@dataclass
class _Block:
    """The estimator's state as Python objects while one block is processed (the work per
    crossing is scalar, and a numpy scalar costs ~1 µs an operation against ~50 ns for a
    float); read from ``_state`` at the block's start and written back at its end."""

    grp: Group  # the open passage, one row per probe (see ``Group``)
    steps: list[list[float]]  # ring buffer of height steps: t, probe a, probe b, step_mm
    step_i: int  # height steps seen so far (next ring slot = step_i % _STEP_BUF)
    mask: int  # fault mask of the passage's last crossing
    count: list[int]  # joints emitted, last direction + 1 (1 = unknown), passages closed
    last_emit: float  # emission time of the last crossing [s]


def np_sum(values: list[float]) -> float:
    """``Σ values`` rounded as ``np.sum`` rounds it: numpy adds fewer than 8 terms in order
    (its pairwise summation starts at 8), so the built-in ``sum`` gives the same bits.

    Examples
    --------
    >>> np_sum([0.1, 0.2, 0.3]) == float(np.sum([0.1, 0.2, 0.3]))
    True
    """
    return sum(values, 0.0) if len(values) < 8 else float(np.sum(values))


def choose_pair(faulty: set[int], n_probes: int = 4) -> tuple[tuple[int, int] | None, str]:
    """Paper B's pair rule on *logical* probes 1..4; returns (pair or None, rule note).

    Examples
    --------
    >>> choose_pair(set()), choose_pair({2}), choose_pair({1, 3})[0]
    (((1, 3), 'ok'), ((3, 4), 'degraded'), None)
    >>> choose_pair({1, 4})
    ((2, 3), 'degraded (open case)')
    """
    if n_probes != 4:
        healthy = [k for k in range(1, n_probes + 1) if k not in faulty]
        if len(healthy) < 2:
            return None, "alarm"
        return (healthy[0], healthy[-1]), "ok" if not faulty else "degraded"
    f = frozenset(faulty)
    if not f:
        return (1, 3), "ok"
    if len(f) >= 3 or f == {1, 3}:
        return None, "alarm"
    if f <= {1, 2}:
        return (3, 4), "degraded"
    if f <= {3, 4}:
        return (1, 2), "degraded"
    open_cases = {frozenset({1, 4}): (2, 3), frozenset({2, 3}): (1, 4), frozenset({2, 4}): (1, 3)}
    return open_cases[f], "degraded (open case)"


class PairSpeedEstimator(Stage):
    """Group crossings into joint passages; choose the pair; V = L/t; width and step.

    Parameters
    ----------
    probe_offsets_mm
        Probe positions along the rail, probe 1 first [mm] (default 0, 80, 160, 240).
    footprint_mm
        Effective probe footprint (diameter + 2 fringe) of the bump model [mm].
    sample_rate_hz
        Sample rate [Hz] (for the consistency tolerance).
    off_mm
        The crossing detector's bump threshold [mm] (for the width model).
    max_group_s
        Longest time a lone crossing waits for the next probe [s] (sensor length at
        0.3 km/h).
    t0_s
        Time of the stream's first sample [s], when known: the first passage is dropped as
        cut by the start only if its missing leading probes could have crossed before it.

    Inputs: the outputs of :class:`~maglev_spd.shortstator.joints.CrossingDetector` in
    order ``probe, t_cross, peak_mm, area_mm_s, duration_s, code, fault_mask, t_emit,
    step_t, step_a, step_b, step_mm``. Outputs one event per passage: ``t`` (when probe 1
    was over the joint centre, extrapolated along the pair when probe 1 is faulty) [s],
    ``joint`` (running number), ``speed_mps`` (NaN with an alarm), ``width_mm``,
    ``step_mm``, ``probes`` (e.g. ``"1-3"``, physical numbers), ``status``, ``direction``
    (+1 forward, −1 reverse, 0 unknown), ``n_crossings``. Latency: an event is emitted
    with the crossing that closes it (the last healthy probe's bump end).
    """

    latency_samples = 0

    def __init__(
        self,
        probe_offsets_mm: tuple[float, ...] = (0.0, 80.0, 160.0, 240.0),
        footprint_mm: float = 40.0,
        sample_rate_hz: float = 5000.0,
        off_mm: float = 1.5,
        max_group_s: float = 3.0,
        t0_s: float | None = None,
    ) -> None:
        offs = np.asarray(probe_offsets_mm, dtype=np.float64)
        ol = offs.tolist()  # (checked in floats: 30 levitation points build 30 of these)
        if offs.ndim != 1 or len(ol) < 2 or not all(b > a for a, b in itertools.pairwise(ol)):
            raise InputError(
                f"probe_offsets_mm={probe_offsets_mm!r} must be >= 2 strictly "
                "increasing positions [mm]"
            )
        self.probe_offsets_mm = tuple(ol)
        self.footprint_mm = footprint_mm
        self.sample_rate_hz = sample_rate_hz
        self.off_mm = off_mm
        self.max_group_s = max_group_s
        self.t0_s = t0_s
        self._x = (offs - offs[0]) / 1000.0
        self._x.setflags(write=False)
        self._xl = self._x.tolist()  # the same positions as floats, for per-event Python
        self._p = len(offs)
        super().__init__()

    @property
    def n_probes(self) -> int:
        """Number of probes."""
        return len(self.probe_offsets_mm)

    def _reset(self) -> None:
        p = self.n_probes
        self._state = {
            "grp": np.full((p, 5), np.nan),  # t_cross, peak, area, code, duration
            "mask": np.zeros(1, dtype=np.int64),
            # joints emitted, last direction + 1 (1 = unknown), passages closed so far
            "count": np.array([0, 1, 0], dtype=np.int64),
            "steps": np.full((_STEP_BUF, 4), np.nan),
            "step_i": np.zeros(1, dtype=np.int64),
            "last_emit": np.full(1, np.nan),
            **self._extra_state(),
        }

    def _extra_state(self) -> dict[str, np.ndarray]:
        return {}

    def _load(self) -> _Block:
        st = self._state
        return _Block(
            grp=st["grp"].tolist(),
            steps=st["steps"].tolist(),
            step_i=int(st["step_i"][0]),
            mask=int(st["mask"][0]),
            count=st["count"].tolist(),
            last_emit=float(st["last_emit"][0]),
        )

    def _store(self, b: _Block) -> None:
        st = self._state
        st["grp"][:] = b.grp
        st["steps"][:] = b.steps
        st["step_i"][0] = b.step_i
        st["mask"][0] = b.mask
        st["count"][:] = b.count
        st["last_emit"][0] = b.last_emit

    # ------------------------------------------------------------------ helpers
    def _complete(self, g: Group, mask: int) -> bool:
        """Whether every probe not marked faulty in ``mask`` has crossed."""
        return all(mask >> j & 1 or math.isfinite(g[j][0]) for j in range(self._p))

    def _fits(self, g: Group, j: int, tc: float) -> bool:
        have = [i for i in range(self._p) if math.isfinite(g[i][0])]
        if not have:
            return True
        if math.isfinite(g[j][0]):
            return False
        x = self._xl
        if len(have) == 1:
            # the bump lasted about (footprint + width)·0.75..0.9 / |v|: bound the time the
            # next probe may take (generous ×2.5), far below the time to the next joint
            i = have[0]
            dx_mm = abs(x[j] - x[i]) * 1000.0
            window = 2.5 * dx_mm * g[i][4] / (0.75 * self.footprint_mm)
            window = min(window, self.max_group_s) + 3.0 / self.sample_rate_hz
            return abs(tc - g[i][0]) <= window
        a, b = have[0], have[-1]
        dt = g[b][0] - g[a][0]
        if dt == 0:
            return False
        rate = dt / (x[b] - x[a])  # s per m, signed by direction
        pred = g[a][0] + (x[j] - x[a]) * rate
        near = min(have, key=lambda i: abs(x[i] - x[j]))  # the first nearest, as argmin
        return abs(tc - pred) <= 0.5 * abs(pred - g[near][0]) + 3.0 / self.sample_rate_hz

    def _truncated(self, b: _Block, have: list[int], at_end: bool) -> bool:
        """Whether a passage is cut by the start (or end) of the stream, not by a fault.

        At the start the probes that lead in the direction of travel may have crossed before
        the first sample; at the end the trailing probes may not have crossed yet. Such a
        passage has its crossings on a contiguous run of probes that touches the trailing
        (start) or leading (end) end of the sensor, in the order that direction implies.
        """
        p = self._p
        g, mask = b.grp, b.mask
        missing = [j for j in range(p) if j not in have]
        if not missing or any(mask >> j & 1 for j in missing):
            return False
        order = sorted(have, key=lambda j: g[j][0])
        run = list(range(min(have), max(have) + 1))
        if sorted(have) != run:
            return False
        fwd_ok = order == sorted(have)
        rev_ok = order == sorted(have, reverse=True)
        # forward: probe 1 leads; start cuts the leading probes, end cuts the trailing ones
        if at_end:
            return (fwd_ok and run[0] == 0) or (rev_ok and run[-1] == p - 1)
        cut = (fwd_ok and run[-1] == p - 1) or (rev_ok and run[0] == 0)
        if not cut or self.t0_s is None:
            return cut
        # the missing leading probes must have crossed before t0: the nearest one did so at
        # most dx·duration/(0.75·footprint) before the first present crossing (|v| bound
        # from the bump's duration, as in _fits)
        i = order[0]
        x = self._xl
        dx_mm = min(abs(x[m] - x[i]) for m in missing) * 1000.0
        window = 2.5 * dx_mm * g[i][4] / (0.75 * self.footprint_mm) + 3.0 / self.sample_rate_hz
        return g[i][0] - window <= self.t0_s

    _used_word = "pair"

    def _estimate(
        self, g: Group, have: list[int], reason: dict[int, int], direction: int
    ) -> tuple[float, float, list[int], str, str | None, float]:
        """Paper B: consistency check, pair rule, ``V = L/t``.

        Returns speed [m/s] (NaN on alarm), event time [s], the physical probes used, their
        label, the rule note (``None`` = alarm) and the acceleration [m/s², NaN: not
        estimated]. Probes found inconsistent are added to ``reason`` (code 7).
        """
        p = self.n_probes
        # consistency: drop the worst crossing while it disagrees with a straight line
        healthy = [j for j in have if j not in reason]
        while len(healthy) >= 3:
            tt = [g[j][0] for j in healthy]
            res = line_residuals([self._xl[j] for j in healthy], tt)
            tol = 2.0 / self.sample_rate_hz + 0.1 * (max(tt) - min(tt))
            worst = max(range(len(res)), key=res.__getitem__)  # the first largest
            if res[worst] <= tol:
                break
            reason[healthy[worst]] = 7
            healthy.pop(worst)

        def logical(j: int) -> int:
            return j + 1 if direction >= 0 else p - j

        def physical(k: int) -> int:
            return k - 1 if direction >= 0 else p - k

        faulty_logical = {logical(j) for j in reason}
        pair, rule = choose_pair(faulty_logical, p) if direction != 0 else (None, "alarm")
        t_event = min(g[j][0] for j in have)
        if pair is None:
            return math.nan, t_event, [], "", None, math.nan
        a, b = sorted((physical(pair[0]), physical(pair[1])))
        dt = g[b][0] - g[a][0]
        if dt == 0:
            return math.nan, t_event, [], "", None, math.nan
        x = self._xl
        speed = (x[b] - x[a]) / dt
        t_event = g[a][0] - x[a] / speed
        return speed, t_event, [a, b], f"{a + 1}-{b + 1}", rule, math.nan

    def _close(
        self, b: _Block, out: dict[str, list[object]], at_end: bool = False, t_emit: float = np.nan
    ) -> None:
        g = b.grp
        p = self._p
        have = [j for j in range(p) if math.isfinite(g[j][0])]
        if not have:
            return
        count = b.count
        first = count[2] == 0
        count[2] += 1
        if (first or at_end) and self._truncated(b, have, at_end):
            # a passage cut by the stream's start/end: its missing probes are not faulty,
            # they crossed before the first sample (or will after the last); drop it
            _clear(g)
            b.mask = 0
            return
        mask = b.mask
        reason: dict[int, int] = {}
        for j in range(p):
            if mask >> j & 1:
                reason[j] = 8
            if math.isfinite(g[j][0]) and g[j][3] > 0:
                reason[j] = int(g[j][3])
            if not math.isfinite(g[j][0]):
                reason.setdefault(j, 6)
        # direction from the order of crossings of the probes present
        order = sorted(have, key=lambda j: g[j][0])
        trusted = [j for j in order if j not in reason]
        if not trusted:
            # only bumps of probes marked faulty: no evidence of a joint, drop them
            _clear(g)
            b.mask = 0
            return
        if len(trusted) >= 2:
            direction = 1 if trusted[-1] > trusted[0] else -1
        elif len(order) >= 2:
            direction = 1 if order[-1] > order[0] else -1
        else:
            direction = count[1] - 1

        speed, t_event, used, probes, rule, accel = self._estimate(g, have, reason, direction)
        width = self._width(g, used, speed, accel, t_event) if used else math.nan
        # height step from the widest healthy pair measured during this passage
        step = math.nan
        ok = [j for j in have if j not in reason]
        t_lo = min(g[j][0] for j in have) - 1e-9
        t_hi = max(g[j][0] for j in have) + 1e-9
        x = self._xl
        best = -1.0
        for row in b.steps:  # in buffer order; NaN rows (never written) fail the test
            if not t_lo <= row[0] <= t_hi:
                continue
            ia, ib = int(row[1]) - 1, int(row[2]) - 1
            if ia in ok and ib in ok and x[ib] - x[ia] > best:
                best = x[ib] - x[ia]
                step = row[3]
        if rule is None:
            status = self._alarm_status(reason, direction)
        elif not reason:
            status = "ok"
        else:
            status = f"{rule}: {fault_words(reason)}; {self._used_word} {probes}"
        note = self._speed_note() if rule is not None else ""
        if note:
            status = f"degraded: {note}" if status == "ok" else f"{status}; {note}"
        out["t"].append(t_event)
        out["joint"].append(int(count[0]))
        out["speed_mps"].append(speed)
        out["width_mm"].append(width)
        out["step_mm"].append(step)
        out["probes"].append(probes)
        out["status"].append(status)
        out["direction"].append(direction)
        out["n_crossings"].append(len(have))
        out["accel_mps2"].append(accel)
        out["t_emit"].append(t_emit)
        count[0] += 1
        if direction != 0:
            count[1] = direction + 1
        _clear(g)
        b.mask = 0

    def _speed_note(self) -> str:
        """A caveat on the speed just estimated, for its status ("" = none; paper B's pair
        rule has none)."""
        return ""

    def _alarm_status(self, reason: dict[int, int], direction: int) -> str:
        """``status`` of a passage without a speed: the faulty *logical* probes (paper B's
        rule) or the unknown direction."""
        if direction == 0:
            return "fault: direction unknown; speed stopped (alarm)"
        p = self._p

        def logical(j: int) -> int:
            return j + 1 if direction >= 0 else p - j

        names = ", ".join(f"{logical(j)}" for j in sorted(reason, key=logical))
        return f"fault: logical probes {names} faulty; speed stopped (alarm)"

    def _width(
        self,
        g: Group,
        used: list[int],
        speed: float,
        accel: float = math.nan,
        t_event: float = math.nan,
    ) -> float:
        """Joint width [mm] from the bumps of the probes used (module docstring):
        ``H = |V|·area / (A·(θ + sin θ)/π)``, ``θ = arccos(2·off/A − 1)``, width = 2H − footprint,
        averaged. With an acceleration fit (``accel`` finite, ``speed`` at ``t_event``) ``V``
        is each probe's own speed at its crossing, ``speed + accel·(t_j − t_event)``: a train
        starting from rest passes the last probe at twice the first one's speed, and one
        speed for all put the width off by up to 20 mm at 1–3 km/h. θ and sin θ through
        numpy (its vectorised arccos rounds differently from ``math.acos`` in the last bit),
        the rest in floats in numpy's order of operations."""
        peak = [g[j][1] for j in used]
        area = [g[j][2] for j in used]
        cos_arg = [2.0 * min(max(self.off_mm / a, 0.0), 1.0) - 1.0 for a in peak]
        theta_a = np.arccos(cos_arg)
        theta, sin_theta = theta_a.tolist(), np.sin(theta_a).tolist()
        if math.isfinite(accel):
            vs = [abs(speed + accel * (g[j][0] - t_event)) for j in used]
        else:
            vs = [abs(speed)] * len(used)
        half_m = [
            v * ar / (pk * (th + sn) / math.pi)
            for v, ar, pk, th, sn in zip(vs, area, peak, theta, sin_theta, strict=True)
        ]
        return np_sum([2000.0 * h - self.footprint_mm for h in half_m]) / len(half_m)

    # ------------------------------------------------------------------ process
    def process(self, *arrays: np.ndarray) -> Outputs:
        """Process one block of crossing and step events (see class docstring)."""
        if len(arrays) != 12:
            raise InputError(f"expected the 12 CrossingDetector outputs, got {len(arrays)}")
        if len(arrays[7]) == 0 and len(arrays[8]) == 0:  # no crossing, no height step
            return _as_arrays({"t": []})
        (probe, t_cross, peak, area, dur, code, fmask, t_emit, step_t, step_a, step_b, step_mm) = (
            np.asarray(a) for a in arrays
        )
        out: dict[str, list[object]] = {k: [] for k in EVENT_FIELDS}
        b = self._load()
        # crossing rows: t_cross, peak, area, code, duration (the order of ``grp``)
        rows = np.column_stack(
            [np.asarray(a, dtype=np.float64) for a in (t_cross, peak, area, code, dur)]
        ).tolist()
        probe_l, fmask_l, t_emit_l = probe.tolist(), fmask.tolist(), t_emit.tolist()
        step_rows = np.column_stack(
            [np.asarray(a, dtype=np.float64) for a in (step_t, step_a, step_b, step_mm)]
        ).tolist()
        # merge the two event streams in emission order (steps first on ties)
        items = [(row[0], 0, i) for i, row in enumerate(step_rows)]
        items += [(tk, 1, i) for i, tk in enumerate(t_emit_l)]
        items.sort()
        try:
            for _, kind, i in items:
                if kind == 0:
                    b.steps[b.step_i % _STEP_BUF] = step_rows[i]
                    b.step_i += 1
                    continue
                j = int(probe_l[i]) - 1
                if not 0 <= j < self._p:
                    raise InputError(f"crossing of probe {j + 1}: only {self._p} probes")
                row = rows[i]
                if not self._fits(b.grp, j, row[0]):
                    self._close(b, out, t_emit=t_emit_l[i])
                b.grp[j] = row
                b.mask = int(fmask_l[i])
                b.last_emit = t_emit_l[i]
                if self._complete(b.grp, b.mask):
                    self._close(b, out, t_emit=t_emit_l[i])
        finally:
            self._store(b)
        return _as_arrays(out)

    def flush(self) -> Outputs:
        """Close the open passage (end of a recording)."""
        out: dict[str, list[object]] = {k: [] for k in EVENT_FIELDS}
        b = self._load()
        self._close(b, out, at_end=True, t_emit=b.last_emit)
        self._store(b)
        return _as_arrays(out)


def fault_words(reason: dict[int, int]) -> str:
    """The probes' reasons in words, physical probe order (for an event's ``status``).

    Examples
    --------
    >>> fault_words({2: 8, 0: 7})
    'probe 1 inconsistent; probe 3 marked faulty'
    """
    return "; ".join(f"probe {j + 1} {_FAULT_WORDS[reason[j]]}" for j in sorted(reason))


def line_residuals(x: list[float], t: list[float]) -> list[float]:
    """Absolute residuals [s] of the least-squares line ``t = α + β·x`` through the points,
    in closed form about the means (the consistency check needs only these; a few points,
    so plain Python beats ``np.polyfit``'s ~30 µs a call).

    Examples
    --------
    >>> [round(r, 12) for r in line_residuals([0.0, 1.0, 2.0], [5.0, 6.0, 5.0])]
    [0.333333333333, 0.666666666667, 0.333333333333]
    """
    n = len(x)
    xm = sum(x) / n
    tm = sum(ti - t[0] for ti in t) / n + t[0]  # about the first: no cancellation at large t
    dx = [xi - xm for xi in x]
    dt = [ti - tm for ti in t]
    beta = sum(a * b for a, b in zip(dx, dt, strict=True)) / sum(a * a for a in dx)
    return [abs(b - beta * a) for a, b in zip(dx, dt, strict=True)]


def _clear(g: Group) -> None:
    g[:] = [list(_NO_ROW) for _ in g]


_FIELD_DTYPES = {
    **{k: np.dtype(np.float64) for k in EVENT_FIELDS},
    **{k: np.dtype(np.int64) for k in ("joint", "direction", "n_crossings")},
    # (192: a withheld speed names up to four probes with their reasons, and the fit's)
    **{k: np.dtype("<U192") for k in ("probes", "status")},
}


def _as_arrays(out: dict[str, list[object]]) -> Outputs:
    if not out["t"]:  # most blocks of a live stream: no passage closed
        return {k: np.empty(0, dtype=dt) for k, dt in _FIELD_DTYPES.items()}
    return {k: np.array(out[k], dtype=dt) for k, dt in _FIELD_DTYPES.items()}
