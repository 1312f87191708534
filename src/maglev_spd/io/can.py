"""CAN frames of the maglev sensors and of the SPD results, through the shipped DBC.

Everything about the wire format lives in ``maglev_spd.dbc`` (beside this module, in the
wheel): message IDs, bit layout, units and scaling. This module only maps recording columns
(design.md §2) to DBC signal names and calls cantools to encode and decode; python-can moves
the frames (a bus such as ``virtual:test`` or ``socketcan:can0``, or a ``.blf``/``.asc`` log).

Frames (11-bit IDs):

=============  ======  =====================================================================
message        ID      signals
=============  ======  =====================================================================
PosSensor1/2   0x080+  ``phase`` [deg, 0.001], ``count`` [32 bit], ``seq`` (8 bit), ``status``
GapPoint01..   0x101+  ``gap1..gap4`` [mm, 0.01, 0–40.95], ``seq`` (8 bit), ``status`` (4 bit)
SwitchResult   0x300   ``phase_deg``, ``count``, ``active``, ``alarm``, ``input_missing``,
                       ``resync``, ``seq``
JointResultA   0x310   ``point``, ``joint``, ``speed_mps`` [0.001 m/s], ``status``, ``seq``
JointResultB   0x311   ``point``, ``position_m`` [mm], ``width_mm``, ``step_mm``, ``seq``
LiveStatus     0x320   ``frames_lost``, ``frames_reordered``, ``frames_late``, ``resyncs``,
                       ``bus_quiet``
=============  ======  =====================================================================

Every sensor frame carries the sample's sequence counter (+1 per sample, mod 256): the
receiver rebuilds the sample clock from it and detects lost and reordered frames.

Examples
--------
>>> codec = FrameCodec.for_longstator()
>>> msg = codec.encode_sample({"s1_phase": 12.5, "s1_count": 7, "s2_phase": 12.5,
...                            "s2_count": 4}, seq=3, timestamp=0.0)[0]
>>> hex(msg.arbitration_id), codec.decode(msg)
('0x80', (1, 3, 0, (12.5, 7.0)))
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from maglev_spd.errors import InputError, RecordingError
from maglev_spd.outputs import atomic_path

__all__ = [
    "DBC_PATH",
    "SEQ_MODULUS",
    "FrameCodec",
    "asc_junk_lines",
    "load_database",
    "open_bus",
    "read_log",
    "recording_frames",
    "send_paced",
    "write_log",
]

SEQ_MODULUS = 256
DBC_PATH = Path(str(resources.files("maglev_spd.io") / "maglev_spd.dbc"))
LOG_SUFFIXES = (".blf", ".asc")


def _need_can() -> Any:
    try:
        import can
    except ImportError:  # pragma: no cover - depends on the installed extras
        raise InputError(
            "CAN support needs the 'can' extra: pip install 'maglev-spd[can]'"
        ) from None
    return can


def load_database(path: str | Path | None = None) -> Any:
    """The cantools database of the shipped DBC (or of ``path``)."""
    try:
        import cantools
    except ImportError:  # pragma: no cover
        raise InputError(
            "CAN support needs the 'can' extra: pip install 'maglev-spd[can]'"
        ) from None
    p = Path(path) if path is not None else DBC_PATH
    if not p.exists():
        raise RecordingError("DBC file does not exist", path=str(p))
    try:
        return cantools.database.load_file(str(p))
    except Exception as exc:  # cantools raises its own parse errors
        raise RecordingError(f"unreadable DBC ({str(exc).splitlines()[0]})", path=str(p)) from None


@dataclass
class FrameCodec:
    """Map recording samples to sensor frames and decoded frames back to sources.

    Parameters
    ----------
    db
        cantools database (see :func:`load_database`).
    kind
        ``"longstator"`` (sources are sensors 1, 2) or ``"shortstator"`` (sources are
        levitation points).
    sources
        Sensor numbers or levitation point numbers, in order.
    """

    db: Any
    kind: str
    sources: tuple[int, ...]

    def __post_init__(self) -> None:
        can = _need_can()
        self._can = can
        self._msgs = {}
        for s in self.sources:
            name = f"PosSensor{s}" if self.kind == "longstator" else f"GapPoint{s:02d}"
            try:
                self._msgs[s] = self.db.get_message_by_name(name)
            except KeyError:
                raise InputError(
                    f"the DBC has no message {name} for source {s} ({self.kind})"
                ) from None
        self._by_id = {m.frame_id: (s, m) for s, m in self._msgs.items()}
        self.channel_names = {
            s: (
                (f"s{s}_phase", f"s{s}_count")
                if self.kind == "longstator"
                else tuple(f"point{s}_gap{j}" for j in range(1, 5))
            )
            for s in self.sources
        }
        self._signals = (
            ("phase", "count") if self.kind == "longstator" else ("gap1", "gap2", "gap3", "gap4")
        )

    @classmethod
    def for_longstator(cls, db: Any = None) -> FrameCodec:
        """Codec of the two positioning sensors."""
        return cls(db if db is not None else load_database(), "longstator", (1, 2))

    @classmethod
    def for_shortstator(cls, points: Sequence[int], db: Any = None) -> FrameCodec:
        """Codec of the given levitation points' gap sensors."""
        return cls(db if db is not None else load_database(), "shortstator", tuple(points))

    @property
    def frame_ids(self) -> list[int]:
        """Arbitration IDs of the sensor frames, in source order."""
        return [self._msgs[s].frame_id for s in self.sources]

    def encode_sample(
        self, values: Mapping[str, float], seq: int, timestamp: float, status: int = 0
    ) -> list[Any]:
        """One frame per source for one sample (``values`` keyed by recording column)."""
        out = []
        for s in self.sources:
            m = self._msgs[s]
            sig = {n: values[c] for n, c in zip(self._signals, self.channel_names[s], strict=True)}
            sig["seq"] = seq % SEQ_MODULUS
            sig["status"] = status
            out.append(
                self._can.Message(
                    arbitration_id=m.frame_id,
                    is_extended_id=False,
                    data=m.encode(sig),
                    timestamp=timestamp,
                )
            )
        return out

    def decode(self, msg: Any) -> tuple[int, int, int, tuple[float, ...]] | None:
        """``(source, seq, status, values)`` of a sensor frame; ``None`` for other frames
        and for a malformed one (wrong length, undecodable): its sample then counts as lost
        by the sequence check, as on a bus that corrupted it."""
        hit = self._by_id.get(msg.arbitration_id)
        if hit is None or msg.is_extended_id:
            return None
        s, m = hit
        data = bytes(msg.data)
        if len(data) != m.length:
            return None
        try:
            d = m.decode(data, decode_choices=False)
        except Exception:  # cantools' DecodeError and friends: a corrupted frame
            return None
        return s, int(d["seq"]), int(d["status"]), tuple(float(d[n]) for n in self._signals)

    def quantize(self, columns: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
        """The recording's channels as they arrive after one encode/decode (the DBC scaling)."""
        out = {"t": np.asarray(columns["t"], np.float64)}
        for s in self.sources:
            m = self._msgs[s]
            for n, c in zip(self._signals, self.channel_names[s], strict=True):
                sig = m.get_signal_by_name(n)
                raw = np.round((np.asarray(columns[c], np.float64) - sig.offset) / sig.scale)
                v = raw * sig.scale + sig.offset
                out[c] = v.astype(np.int64) if n == "count" else v
        return out


def recording_frames(
    columns: Mapping[str, np.ndarray], codec: FrameCodec, drop: set[tuple[int, int]] | None = None
) -> Iterator[tuple[float, Any]]:
    """``(t, frame)`` of every sample of a recording, sample by sample, source by source.

    ``drop`` holds ``(sample index, source)`` pairs to leave out (tests of loss detection).
    """
    t = np.asarray(columns["t"], np.float64)
    cols = {c: np.asarray(columns[c]) for names in codec.channel_names.values() for c in names}
    missing = [c for c in cols if c not in columns]
    if missing:
        raise RecordingError(f"missing column(s) {', '.join(missing)}")
    for k in range(len(t)):
        values = {c: float(a[k]) for c, a in cols.items()}
        frames = codec.encode_sample(values, k, float(t[k]))
        for s, f in zip(codec.sources, frames, strict=True):
            if drop and (k, s) in drop:
                continue
            yield float(t[k]), f


def parse_bus_spec(spec: str) -> tuple[str, str]:
    """``INTERFACE:CHANNEL`` → ``(interface, channel)`` (e.g. ``virtual:test``)."""
    interface, sep, channel = spec.partition(":")
    if not sep or not interface or not channel:
        raise InputError(
            f"--bus {spec!r}: expected INTERFACE:CHANNEL, e.g. virtual:test or socketcan:can0"
        )
    return interface, channel


@contextlib.contextmanager
def open_bus(spec: str, **kwargs: Any) -> Iterator[Any]:
    """A python-can bus from ``INTERFACE:CHANNEL``, shut down on exit."""
    can = _need_can()
    interface, channel = parse_bus_spec(spec)
    try:
        bus = can.Bus(interface=interface, channel=channel, ignore_config=True, **kwargs)
    except (can.CanError, ValueError, ImportError, OSError, NotImplementedError) as exc:
        reason = str(exc) or type(exc).__name__
        raise InputError(f"--bus {spec!r}: cannot open ({reason})") from None
    try:
        yield bus
    finally:
        bus.shutdown()


def _check_log_suffix(path: Path) -> None:
    if path.suffix.lower() not in LOG_SUFFIXES:
        raise RecordingError(
            f"unknown CAN log format {path.suffix!r} (expected .blf or .asc)", path=str(path)
        )


def write_log(
    frames: Iterator[tuple[float, Any]] | Sequence[tuple[float, Any]], path: str | Path
) -> int:
    """Write ``(t, frame)`` pairs to a ``.blf``/``.asc`` log; returns the frame count.

    Written safely (:func:`maglev_spd.outputs.atomic_path`)."""
    can = _need_can()
    path = Path(path)
    _check_log_suffix(path)
    n = 0
    with atomic_path(path) as tmp, can.Logger(str(tmp)) as log:
        for t, f in frames:
            f.timestamp = t
            log.on_message_received(f)
            n += 1
    return n


def log_truncation(path: str | Path, frames_read: int) -> str | None:
    """Why a ``.blf``/``.asc`` log that read ``frames_read`` frames looks cut short, or ``None``.

    A BLF header records the file size and the object count its writer closed it with; an
    ASC log ends with ``End TriggerBlock``. A log whose tail is missing (a logger that lost
    power, a copy cut off) reads without an error up to the cut: this says so.
    """
    path = Path(path)
    if path.suffix.lower() == ".blf":
        can = _need_can()
        try:
            reader = can.BLFReader(str(path))
        except Exception:  # unreadable headers are reported by read_log itself
            return None
        try:
            size = path.stat().st_size
            want_size = int(getattr(reader, "file_size", 0) or 0)
            want_objects = int(getattr(reader, "object_count", 0) or 0)
        finally:
            with contextlib.suppress(Exception):
                reader.stop()
        if want_size and size < want_size:
            return (
                f"truncated: {size} of the {want_size} bytes its header records "
                f"({frames_read} frames read)"
            )
        if want_objects and frames_read < want_objects:
            return f"truncated: {frames_read} of the {want_objects} frames its header records"
        return None
    with path.open("rb") as fh:
        fh.seek(max(path.stat().st_size - 256, 0))
        tail = fh.read()
    if b"end triggerblock" not in tail.lower():
        return f"truncated: no 'End TriggerBlock' at its end ({frames_read} frames read)"
    return None


#: the lines of an ASC log that carry no frame and are not junk (lower case, stripped)
_ASC_MARKERS = (
    "date ",
    "base ",
    "internal events logged",
    "no internal events logged",
    "begin triggerblock",
    "end triggerblock",
    "//",
)


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def asc_junk_lines(path: str | Path, frames_read: int) -> tuple[int, int | None]:
    """``(count, first line number)`` of the lines of an ASC log that are neither a header
    or marker line nor a frame that was read: python-can's reader skips such a line
    without a word (a line cut in half, a text editor's stray line, a foreign event).

    A line is counted as a frame line when its first field is a time stamp and its second
    a channel number or ``CANFD``; the frame lines beyond the ``frames_read`` frames the
    reader returned did not decode. ``Start of measurement`` and error-frame lines are not
    junk.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "x.asc"
    >>> _ = p.write_text("date Mon\\nbase hex timestamps absolute\\nBegin TriggerBlock\\n"
    ...     "0.1 1 123 Rx d 1 00\\nhello\\nEnd TriggerBlock\\n")
    >>> asc_junk_lines(p, 1)
    (1, 5)
    """
    junk, first, frame_lines, first_frame = 0, None, 0, None
    with Path(path).open("r", encoding="utf-8", errors="replace") as fh:
        for number, line in enumerate(fh, start=1):
            text = line.strip()
            low = text.lower()
            if not text or low.startswith(_ASC_MARKERS):
                continue
            fields = text.split()
            if _is_number(fields[0]):
                rest = " ".join(fields[1:]).lower()
                if rest.startswith("start of measurement") or "errorframe" in rest:
                    continue
                if len(fields) > 2 and (fields[1].isdigit() or fields[1].upper() == "CANFD"):
                    frame_lines += 1
                    first_frame = first_frame or number
                    continue
            junk += 1
            first = first or number
    undecoded = max(frame_lines - frames_read, 0)
    if undecoded and first is None:
        first = first_frame
    return junk + undecoded, first


def read_log(
    path: str | Path,
    on_truncated: Callable[[str], None] | None = None,
    on_junk: Callable[[str], None] | None = None,
) -> Iterator[Any]:
    """The frames of a ``.blf``/``.asc`` log, in file order.

    A log that cannot be decoded is a :class:`~maglev_spd.errors.RecordingError` naming the
    file and the number of frames read before the fault. A log cut short
    (:func:`log_truncation`) is one too, unless ``on_truncated`` is given: then it is called
    with the reason once the readable frames have been yielded. Lines of an ASC log that
    are skipped as not understood (:func:`asc_junk_lines`) are reported through
    ``on_junk`` (else through ``on_truncated``; with neither they are an error too).
    """
    can = _need_can()
    path = Path(path)
    _check_log_suffix(path)
    if not path.exists():
        raise RecordingError("file does not exist", path=str(path))
    n = 0
    try:
        for msg in can.LogReader(str(path)):
            n += 1
            yield msg
    except Exception as exc:  # a truncated or foreign file: python-can raises many types
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise RecordingError(
            f"unreadable or truncated CAN log after {n} frames ({type(exc).__name__}: {reason})",
            path=str(path),
        ) from None
    if path.suffix.lower() == ".asc":
        junk, line = asc_junk_lines(path, n)
        if junk:
            skipped = f"{junk} line(s) not understood and skipped (first at line {line})"
            report = on_junk or on_truncated
            if report is None:
                raise RecordingError(skipped, path=str(path))
            report(f"{path}: {skipped}")
    why = log_truncation(path, n)
    if why is not None:
        if on_truncated is None:
            raise RecordingError(why, path=str(path))
        on_truncated(f"{path}: {why}")


def send_paced(bus: Any, frames: Iterator[tuple[float, Any]], speed: float = 1.0) -> int:
    """Send ``(t, frame)`` at their original timing divided by ``speed`` (0 = flat out).

    Frames keep the sample time of the recording in ``t`` only for pacing; each frame is
    stamped with the wall clock when it is sent (as a real sensor node's bus would).
    """
    if speed < 0:
        raise InputError(f"--speed {speed}: must be >= 0 (0 = as fast as possible)")
    n = 0
    wall0 = time.perf_counter()
    t0: float | None = None
    for t, f in frames:
        if t0 is None:
            t0 = t
        if speed > 0:
            due = wall0 + (t - t0) / speed
            lag = due - time.perf_counter()
            if lag > 0.0005:
                time.sleep(lag)
        f.timestamp = time.time()
        bus.send(f)
        n += 1
    return n
