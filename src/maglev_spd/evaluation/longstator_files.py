"""Score a long-stator switching result file against its truth recording, in batches.

The result (``switch``'s table), its events table and the recording are read batch by
batch (:class:`~maglev_spd.streaming.RecordingStream`), the result and the recording row
by row together (:func:`~maglev_spd.streaming.aligned_batches`), and scored by the
streaming scorers: :class:`~maglev_spd.evaluation.longstator.SwitchingScorer` when the
recording has the simulator's truth (``truth_count``), else
:class:`~maglev_spd.evaluation.longstator_contract.ContractSwitchingScorer` from the
contract's truth alone. Only the columns a scorer reads are read; memory is a batch of
them and the scorers' bounded state, whatever the recordings' length.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import numpy as np

from maglev_spd.errors import InputError, RecordingError
from maglev_spd.evaluation.longstator import (
    SENSOR_CHANNELS,
    SIM_TRUTH,
    SwitchingMetrics,
    SwitchingScorer,
)
from maglev_spd.evaluation.longstator_contract import (
    OUTPUT_COLUMNS,
    RECORDING_COLUMNS,
    ContractSwitchingMetrics,
    ContractSwitchingScorer,
)
from maglev_spd.streaming import RecordingStream, aligned_batches

__all__ = ["EVENT_COLUMNS", "has_simulator_truth", "score_switching_files"]

#: the events table's columns the scorer reads (``value`` when present)
EVENT_COLUMNS = ("index", "kind", "sensor")


def has_simulator_truth(truth: RecordingStream) -> bool:
    """Whether the recording has the simulator's truth (else only the contract's)."""
    return "truth_count" in truth.columns


def _need(stream: RecordingStream, columns: tuple[str, ...], what: str) -> None:
    missing = [c for c in columns if c not in stream.columns]
    if missing:
        raise RecordingError(
            f"{what} column(s) {', '.join(missing)} missing: cannot evaluate", path=str(stream.path)
        )


def _event_batches(path: Path, batch_rows: int | None) -> Iterator[dict[str, np.ndarray]]:
    stream = RecordingStream(path, batch_rows)
    _need(stream, EVENT_COLUMNS, "events")
    cols = [*EVENT_COLUMNS, *(["value"] if "value" in stream.columns else [])]
    try:
        yield from stream.batches(cols, check_t=False, allow_text=True)
    except RecordingError as exc:
        if "has no rows" not in str(exc):
            raise


def score_switching_files(
    result: str | Path,
    truth: str | Path,
    *,
    events: str | Path | None = None,
    spacing_periods: int = 3,
    count_modulus: int = 65536,
    tooth_slot_period_mm: float = 86.0,
    batch_rows: int | None = None,
) -> SwitchingMetrics | ContractSwitchingMetrics:
    """Score the switching result ``result`` against the recording ``truth``.

    Parameters
    ----------
    result, truth
        The result table (``phase_unwrapped_deg``, ``active``, ``alarm``) and the
        recording with truth columns, row for row.
    events
        The result's events table: needed with the simulator's truth.
    spacing_periods, count_modulus, tooth_slot_period_mm
        The sensor geometry (the recording's vehicle config).
    batch_rows
        Rows per batch (default :data:`~maglev_spd.streaming.DEFAULT_BATCH_ROWS`).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from maglev_spd.recording import Recording, write_recording
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> k = np.arange(4000); x = 0.002 * k; ideal = 60.0 * x / 0.086
    >>> ones = np.ones(4000, bool)
    >>> write_recording(Recording({"t": 5e-4 * k, "s1_phase": np.mod(ideal, 60.0),
    ...     "s2_phase": np.mod(ideal, 60.0), "truth_position_m": x,
    ...     "truth_s1_valid": ones, "truth_s2_valid": ones}), d / "rec.parquet")
    >>> write_recording(Recording({"t": 5e-4 * k, "phase_unwrapped_deg": ideal,
    ...     "alarm": ~ones}), d / "out.parquet")
    >>> m = score_switching_files(d / "out.parquet", d / "rec.parquet", batch_rows=1000)
    >>> m.samples, m.count_slips
    (4000, 0)
    """
    out_stream = RecordingStream(result, batch_rows)
    rec_stream = RecordingStream(truth, batch_rows)
    if "phase_unwrapped_deg" not in out_stream.columns:
        raise RecordingError(
            "not a switching result (no phase_unwrapped_deg column)", path=str(out_stream.path)
        )
    if not has_simulator_truth(rec_stream):
        _need(out_stream, OUTPUT_COLUMNS, "result")
        _need(rec_stream, RECORDING_COLUMNS, "truth")
        contract = ContractSwitchingScorer(tooth_slot_period_mm=tooth_slot_period_mm)
        pairs = aligned_batches(out_stream, OUTPUT_COLUMNS, rec_stream, RECORDING_COLUMNS)
        for out_b, rec_b in pairs:
            contract.process(out_b, rec_b)
        return contract.finish()
    if events is None:
        raise RecordingError("events table needed to score against the simulator's truth")
    out_cols = ("phase_unwrapped_deg", "active", "alarm")
    emi = tuple(c for c in ("truth_s1_emi", "truth_s2_emi") if c in rec_stream.columns)
    rec_cols = (*SENSOR_CHANNELS, *SIM_TRUTH, *emi)
    _need(out_stream, out_cols, "result")
    _need(rec_stream, rec_cols, "truth")
    scorer = SwitchingScorer(spacing_periods=spacing_periods, count_modulus=count_modulus)
    ev_iter = _event_batches(Path(events), batch_rows)
    ev_last = -1
    ev_done = False
    k = 0
    for out_b, rec_b in aligned_batches(out_stream, out_cols, rec_stream, rec_cols):
        k += len(out_b["alarm"])
        got = []
        while not ev_done and ev_last < k:
            batch = next(ev_iter, None)
            if batch is None:
                ev_done = True
            elif len(batch["index"]):
                got.append(batch)
                ev_last = max(ev_last, int(np.max(batch["index"])))
        block_events = {c: np.concatenate([g[c] for g in got]) for c in got[0]} if got else None
        try:
            scorer.process(out_b, rec_b, block_events)
        except InputError as exc:  # events out of index order
            raise RecordingError(str(exc), path=str(events)) from None
    return scorer.finish()
