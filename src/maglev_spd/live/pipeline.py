"""Live block pipeline: sensor frames → samples → streaming stages → results.

Frames arrive one by one, possibly late, out of order or not at all. :class:`SampleAssembler`
rebuilds the sample grid from each frame's sequence counter; :class:`LiveProcessor` feeds
complete 10–20 ms blocks to the same streaming stages that batch processing uses (so a
lossless stream gives exactly the batch result) and flags every sample or event that was
built from a filled-in value.

Clock. The algorithms run on the *sensor's sample clock*: sample ``k`` has time
``t_k = t_anchor + k·T_s`` where ``k`` is the unwrapped sequence counter and ``T_s`` the
configured sample period; ``t_anchor`` comes from the first frame's timestamp (the
interface's hardware timestamp where it has one, else the host's receive time). Bus and
host jitter therefore never enter a speed: speeds come from sample counts between
crossings. Frame timestamps are used only to re-anchor the counter after the bus was quiet
for longer than half a counter cycle, to detect quiet and to measure latency.

Rules (all counted in :class:`LiveCounters`):

- a sequence jump of ``d > 1`` marks ``d - 1`` frames *lost* (provisionally);
- a frame older than the newest of its source is *reordered* and still used if its sample
  has not been processed yet (it then stops counting as lost), else it is *late* and
  dropped; a repeated sequence is a *duplicate* and dropped;
- a sample is processed when every source has moved past it, or when it is ``hold_s`` older
  than the newest sample seen (a silent source never stalls the pipeline), or when the bus
  is quiet; a missing value is held from the source's previous sample and the output flags
  it (``input_missing``, status bit 16);
- a frame is placed by its counter relative to the newest sample of any source, so a frame
  later than half a counter cycle (128 samples: 64 ms long-stator, 25.6 ms short-stator)
  would alias to a future sample; one whose timestamp contradicts that is counted late and
  dropped; after the whole bus was silent for ``reanchor_s`` the timestamp places the next
  frame (a silence between half a cycle and ``reanchor_s`` is the one case the 8-bit
  counter cannot place: it shows as lost frames, loud, not as a silent shift);
- timestamps place a frame after a silence only while they run on the sample clock: frames
  sent faster than real time (a log replayed flat out) are placed by the counter alone, a
  silence then being a stalled sender (*sender_stalls*); and where the frame's counter
  contradicts the timestamp's sample estimate by more than ``16 + 1 %`` of the samples
  elapsed (*clock_conflicts*), a counter that reads as the next few samples places it (a
  stalled sender going on) and the stages restart there, flagged (a resync) — a loud
  restart rather than a silent shift by whole counter cycles; any other counter value is
  placed by the clock, after the skipped silence (a resync as well);
- a hole longer than ``max_fill_s`` is not filled: the stages restart after it (*resync*,
  status bit 32) — the long-stator count stays absolute, the short-stator position is
  extrapolated from the last event and flagged.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from maglev_spd.config import LineConfig, VehicleConfig
from maglev_spd.errors import InputError
from maglev_spd.io.can import SEQ_MODULUS, FrameCodec
from maglev_spd.live.adapters import (
    LiveResult,
    LongStatorAdapter,
    ShortStatorAdapter,
    SystemAdapter,
    status_code,
)
from maglev_spd.shortstator.start import DEFAULT_INITIAL_POSITION_M

__all__ = ["LiveCounters", "LiveProcessor", "LiveResult", "SampleAssembler", "status_code"]

# A stream whose timestamps advance at least this fast against the sample clock runs on
# it [-] (a live sensor: 1; a slow, loaded sender: above 1, its silences still checked
# against the counter; a log sent flat out: far below).
_MIN_TIME_RATE = 0.5
_SPAN_SAMPLES = 64  # long enough to average out a paced sender's bursts


def _wrap(d: int) -> int:
    """A counter difference folded into [-128, 128)."""
    d %= SEQ_MODULUS
    return d - SEQ_MODULUS if d >= SEQ_MODULUS // 2 else d


@dataclass
class LiveCounters:
    """What the sequence counters tell about the stream (cumulative)."""

    frames_received: int = 0
    frames_lost: int = 0
    frames_reordered: int = 0
    frames_late: int = 0
    frames_duplicate: int = 0
    frames_foreign: int = 0
    samples_processed: int = 0
    samples_filled: int = 0
    resyncs: int = 0
    sender_stalls: int = 0
    clock_conflicts: int = 0

    def as_dict(self) -> dict[str, int]:
        """Plain dict (for JSON and the display)."""
        return asdict(self)


class SampleAssembler:
    """Rebuild the sample grid from per-source frames and their 8-bit sequence counters.

    Parameters
    ----------
    sources
        Source numbers (sensors or levitation points).
    n_values
        Values per frame.
    sample_period_s
        Sensor sample period ``T_s`` [s].
    hold_s
        A sample this much older than the newest one is processed even if incomplete [s].
    max_fill_s
        Holes longer than this are skipped (resync) instead of filled [s].
    reanchor_s
        After the whole bus was silent this long the frame timestamp, not the counter
        alone, places the next frame [s].

    Examples
    --------
    >>> a = SampleAssembler((1, 2), 1, 0.001, hold_s=0.002, max_fill_s=0.1)
    >>> for seq in (0, 1, 3):
    ...     for s in (1, 2):
    ...         a.add(s, seq, 0, (float(seq),), ts=seq * 0.001)
    >>> a.counters.frames_lost
    2
    >>> k, v, missing, resync = a.take(a.ready_until(quiet=True))
    >>> k.tolist(), missing[:, 0].tolist()
    ([0, 1, 2, 3], [False, False, True, False])
    """

    def __init__(
        self,
        sources: Sequence[int],
        n_values: int,
        sample_period_s: float,
        *,
        hold_s: float = 0.02,
        max_fill_s: float = 0.1,
        reanchor_s: float = 0.2,
    ) -> None:
        self.sources = tuple(sources)
        self.n_values = n_values
        self.sample_period_s = sample_period_s
        self.hold_samples = max(round(hold_s / sample_period_s), 1)
        self.max_fill_samples = max(round(max_fill_s / sample_period_s), 1)
        self.reanchor_s = reanchor_s
        self._silence = (0, 0)
        self._index = {s: i for i, s in enumerate(self.sources)}
        self.counters = LiveCounters()
        self._k_last: dict[int, int] = {}
        self._ts_last: dict[int, float] = {}
        self._k_max: int | None = None
        self._ts_max = 0.0
        self._pending: dict[int, list[Any]] = {}
        self.k_next: int | None = None
        self.anchor_ts: float | None = None
        # Timestamp spans of the last 16 stretches of _SPAN_SAMPLES samples: their median,
        # over the sample period, is the stream's speed against real time (robust to frames
        # delivered in bursts and to a stall or two).
        self._spans: deque[float] = deque(maxlen=16)
        self._span_mark: tuple[int, float] | None = None
        self._resync_at: set[int] = set()
        self._last_values = np.zeros((len(self.sources), n_values))
        self._have_last = np.zeros(len(self.sources), bool)
        self.last_frame_ts = 0.0

    def sample_time(self, k: np.ndarray) -> np.ndarray:
        """``t_anchor + k·T_s`` [s]."""
        return float(self.anchor_ts or 0.0) + np.asarray(k) * self.sample_period_s

    def _unwrap(self, seq: int, ts: float) -> tuple[int, bool]:
        """Unwrapped sample index of a frame, and whether its timestamp placed it."""
        # Relative to the newest sample of *any* source: all sources send sample k at about
        # the same time, so a source that lost a long run of frames still lands right.
        assert self._k_max is not None
        k_counter = self._k_max + _wrap(seq - self._k_max)
        dt = ts - self._ts_max
        if dt <= self.reanchor_s:
            return k_counter, False
        if not self._on_sample_clock():
            # Frames arrive faster than the sensor samples them: the timestamps do
            # not measure the sample clock, and the silence is the sender's, not the bus's.
            self.counters.sender_stalls += 1
            return k_counter, False
        # The whole bus was silent: the clock says how many samples passed (the 8-bit
        # counter alone cannot tell a silence longer than half its cycle).
        elapsed = round(dt / self.sample_period_s)
        est = self._k_max + elapsed
        d = _wrap(seq - est)
        if abs(d) > 16 + 0.01 * elapsed:
            # The counter contradicts the clock. If it reads as the next few samples, the
            # sender stalled and goes on (a paced replay that fell behind): place by the
            # counter and restart the stages there, flagged. Else the clock places it (the
            # counter's nearest sample to it), after the skipped silence (a resync too).
            self.counters.clock_conflicts += 1
            if 0 < k_counter - self._k_max <= 16:
                self._resync_at.add(k_counter)
                return k_counter, False
        return est + d, True

    def time_rate(self) -> float | None:
        """Median timestamp span per sample over the sample period (1 for a live sensor,
        below 1 for frames sent faster than real time); None before 4 spans were seen
        (256 samples: until then the stream is taken to run on the sample clock)."""
        if len(self._spans) < 4:
            return None
        return float(np.median(self._spans)) / self.sample_period_s

    def _on_sample_clock(self) -> bool:
        rate = self.time_rate()
        return rate is None or rate >= _MIN_TIME_RATE

    def _note_span(self, k: int, ts: float) -> None:
        mark = self._span_mark
        if mark is None:
            self._span_mark = (k, ts)
        elif k - mark[0] >= _SPAN_SAMPLES:
            self._spans.append((ts - mark[1]) / (k - mark[0]))
            self._span_mark = (k, ts)

    def add(self, source: int, seq: int, status: int, values: Sequence[float], ts: float) -> None:
        """Take one decoded frame (``ts`` = its timestamp [s])."""
        c = self.counters
        c.frames_received += 1
        i = self._index.get(source)
        if i is None:
            c.frames_foreign += 1
            return
        if self._k_max is None:
            k = seq
            self._k_max = k
            self.k_next = k
            self.anchor_ts = ts - k * self.sample_period_s
        else:
            k_before = self._k_max
            k, by_time = self._unwrap(seq, ts)
            if by_time:
                self._silence = (k_before, k)
                self._span_mark = None  # a span across the silence measures nothing
            elif ts - self._ts_max > self.reanchor_s:
                self._span_mark = None
            if (
                k > self._k_max + 32
                and ts < self._ts_max + 0.5 * (k - self._k_max) * self.sample_period_s
                and self._on_sample_clock()
            ):
                # Claims to be far ahead but its timestamp is not: a frame late by more
                # than half a counter cycle (aliased); drop it rather than jump. (Frames
                # sent faster than real time have no such timestamps to tell.)
                c.frames_late += 1
                return
        last = self._k_last.get(source)
        self.last_frame_ts = max(self.last_frame_ts, ts)
        if last is not None and k <= last:
            assert self.k_next is not None
            slot = self._pending.get(k)
            if k < self.k_next:
                c.frames_late += 1
                return
            if k == last or (slot is not None and slot[i] is not None):
                c.frames_duplicate += 1
                return
            c.frames_reordered += 1
            c.frames_lost -= 1
        else:
            if last is not None and k - last > 1:
                hole = k - last - 1
                a, b = self._silence
                if last <= a and k >= b:
                    # Samples while the whole bus was silent are skipped (resync), not lost.
                    hole -= b - a - 1
                c.frames_lost += hole
            self._k_last[source] = k
            self._ts_last[source] = ts
        if k > self._k_max:
            self._k_max = k
            self._ts_max = ts
            self._note_span(k, ts)
        elif k == self._k_max:
            self._ts_max = max(self._ts_max, ts)
        slot = self._pending.setdefault(k, [None] * len(self.sources))
        slot[i] = (tuple(values), status)

    def ready_until(self, quiet: bool = False) -> int:
        """Samples below this index may be processed now."""
        if self._k_max is None or self.k_next is None:
            return 0
        if quiet:
            return self._k_max + 1
        lows = [self._k_last[s] for s in self.sources if s in self._k_last]
        complete = min(lows) + 1 if len(lows) == len(self.sources) else -(2**62)
        return max(complete, self._k_max + 1 - self.hold_samples, self.k_next)

    @property
    def pending_samples(self) -> int:
        """Samples seen but not processed yet."""
        if self._k_max is None or self.k_next is None:
            return 0
        return self._k_max + 1 - self.k_next

    def take(self, k_end: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, bool]:
        """Samples ``k_next .. k_end - 1``: ``(k, values[n, S, V], missing[n, S], resync)``.

        ``resync`` is True when a hole longer than ``max_fill_s`` was skipped before them.
        """
        resync = False
        assert self.k_next is not None or k_end == 0
        if self.k_next is not None and self._resync_at:
            if self.k_next in self._resync_at:
                self._resync_at.discard(self.k_next)
                resync = True
                self.counters.resyncs += 1
            # A restart mark ends the samples taken before it.
            k_end = min([k_end] + [m for m in self._resync_at if m > self.k_next])
            self._resync_at = {m for m in self._resync_at if m >= self.k_next}
        if self.k_next is None or k_end <= self.k_next:
            return (
                np.zeros(0, np.int64),
                np.zeros((0, len(self.sources), self.n_values)),
                np.zeros((0, len(self.sources)), bool),
                resync,
            )
        if self.k_next not in self._pending:
            later = [k for k in self._pending if k >= self.k_next]
            first = min(later) if later else k_end
            if first - self.k_next > self.max_fill_samples:
                self.k_next = first
                resync = True
                self.counters.resyncs += 1
                if k_end <= first:
                    return (*self.take(k_end)[:3], True)
        ks = np.arange(self.k_next, k_end, dtype=np.int64)
        n = len(ks)
        vals = np.empty((n, len(self.sources), self.n_values))
        missing = np.zeros((n, len(self.sources)), bool)
        pending = self._pending
        for r, k in enumerate(range(self.k_next, k_end)):
            slot = pending.pop(k, None)
            for i in range(len(self.sources)):
                item = None if slot is None else slot[i]
                if item is None:
                    missing[r, i] = True
                    vals[r, i] = self._last_values[i]
                else:
                    vals[r, i] = item[0]
                    self._last_values[i] = item[0]
                    if not self._have_last[i]:
                        # Values before a source's first frame: its first value.
                        vals[:r, i] = item[0]
                        self._have_last[i] = True
        # Frames from the "future" side of a skipped hole that were counted lost are not.
        self.k_next = k_end
        self.counters.samples_processed += n
        self.counters.samples_filled += int(missing.any(axis=1).sum())
        return ks, vals, missing, resync


class LiveProcessor:
    """Decode frames, assemble samples, run the streaming stages block by block.

    Parameters
    ----------
    codec
        Frame codec (long-stator sensors or short-stator points).
    vehicle, line
        Configuration.
    block_s
        Block length fed to the stages [s] (10–20 ms live).
    hold_s, max_fill_s
        See :class:`SampleAssembler`.
    algorithm
        Long-stator switcher (default: the config's).
    initial_position_m, initial_speed_mps, joint_map
        Short-stator start of run and line map (as in ``maglev-spd gaps``); the start
        defaults to :data:`~maglev_spd.shortstator.start.DEFAULT_INITIAL_POSITION_M`, and
        ``None`` is an unknown start, found on ``joint_map``.

    Examples
    --------
    >>> codec = FrameCodec.for_longstator()
    >>> proc = LiveProcessor(codec, VehicleConfig(), LineConfig())
    >>> for k in range(40):
    ...     for f in codec.encode_sample({"s1_phase": k % 60, "s1_count": 3 + k // 60,
    ...             "s2_phase": k % 60, "s2_count": k // 60}, seq=k, timestamp=k * 5e-4):
    ...         proc.feed(f)
    >>> out = proc.finish()
    >>> len(out.samples["t"]), proc.counters.frames_lost
    (40, 0)
    """

    def __init__(
        self,
        codec: FrameCodec,
        vehicle: VehicleConfig,
        line: LineConfig,
        *,
        block_s: float = 0.01,
        hold_s: float = 0.02,
        max_fill_s: float = 0.1,
        algorithm: str | None = None,
        initial_position_m: float | None = DEFAULT_INITIAL_POSITION_M,
        initial_speed_mps: float | None = None,
        joint_map: dict[str, np.ndarray] | None = None,
    ) -> None:
        if not 0.001 <= block_s <= 1.0:
            raise InputError(f"block_s={block_s}: allowed 0.001..1 s (10-20 ms live)")
        self.codec = codec
        self.vehicle = vehicle
        self.line = line
        self.kind = codec.kind
        self.adapter: SystemAdapter
        if codec.kind == "longstator":
            self.adapter = LongStatorAdapter(vehicle, algorithm)
        else:
            self.adapter = ShortStatorAdapter(
                vehicle,
                line,
                codec.sources,
                initial_position_m=initial_position_m,
                initial_speed_mps=initial_speed_mps,
                joint_map=joint_map,
            )
        period = self.adapter.sample_period_s
        self.sample_period_s = period
        self.block_samples = max(round(block_s / period), 1)
        self.assembler = SampleAssembler(
            codec.sources, self.adapter.n_values, period, hold_s=hold_s, max_fill_s=max_fill_s
        )

    @property
    def counters(self) -> LiveCounters:
        """Frame and sample counters."""
        return self.assembler.counters

    def feed(self, msg: Any) -> None:
        """Take one CAN frame (other IDs are counted as foreign and ignored)."""
        d = self.codec.decode(msg)
        if d is None:
            self.assembler.counters.frames_foreign += 1
            self.assembler.counters.frames_received += 1
            return
        self.assembler.add(d[0], d[1], d[2], d[3], float(msg.timestamp))

    def feed_decoded(
        self, source: int, seq: int, status: int, values: Sequence[float], ts: float
    ) -> None:
        """Take one already decoded frame."""
        self.assembler.add(source, seq, status, values, ts)

    def _process(self, k_end: int, final: bool = False) -> LiveResult:
        a = self.assembler
        ks, vals, missing, resync = a.take(k_end)
        if resync:
            self.adapter.restart()
        if not len(ks) and not final:
            return LiveResult(resync=resync, frame_ts=a.last_frame_ts)
        t = a.sample_time(ks)
        if not self.adapter.started and len(t):
            self.adapter.start(float(t[0]))
        if not self.adapter.started:
            return LiveResult(resync=resync, frame_ts=a.last_frame_ts)
        res = self.adapter.run_block(t, vals, missing, final)
        res.resync = resync
        res.frame_ts = a.last_frame_ts
        return res

    def step(self, quiet: bool = False) -> list[LiveResult]:
        """Process every whole block that is ready (all that is pending when ``quiet``)."""
        a = self.assembler
        out = []
        end = a.ready_until(quiet)
        while a.k_next is not None:
            avail = end - a.k_next
            if avail >= self.block_samples:
                out.append(self._process(a.k_next + self.block_samples))
            elif quiet and avail > 0:
                out.append(self._process(end))
            else:
                break
        return out

    def finish(self) -> LiveResult:
        """End of stream: process everything pending and close open joint passages."""
        parts = self.step(quiet=True)
        if self.adapter.started:
            # closes open joint passages (the long-stator switcher has none)
            parts.append(self._process(self.assembler.k_next or 0, final=True))
        return merge_results(parts)


def merge_results(parts: Sequence[LiveResult]) -> LiveResult:
    """Concatenate the results of consecutive steps."""
    out = LiveResult()
    sample_parts = [p.samples for p in parts if p.samples and len(p.samples.get("t", ()))]
    if sample_parts:
        keys = list(sample_parts[0])
        out.samples = {k: np.concatenate([s[k] for s in sample_parts]) for k in keys}
    event_parts = [p.events for p in parts if p.events]
    if event_parts:
        keys = list(event_parts[0])
        out.events = {k: np.concatenate([e[k] for e in event_parts]) for k in keys}
    out.resync = any(p.resync for p in parts)
    out.frame_ts = max((p.frame_ts for p in parts), default=0.0)
    return out
