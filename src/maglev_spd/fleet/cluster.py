"""A batch of recordings on dask.distributed: plan, run, record (``docs/fleet.md``).

:func:`run_batch` compares the manifest with the dataset's status table, skips the
recordings already done with the same inputs and version, runs the others as one task
each (:func:`~maglev_spd.fleet.batch.process_recording`) on a cluster and writes the new
status table.

The default cluster is an in-process :class:`distributed.LocalCluster` of worker
*processes* with one thread each: the stages' numba kernels and Python loops hold the
GIL, so threads would run one recording at a time, and a worker process that dies (out
of memory, a crash in a native library) takes only its task with it — the recording is
reported ``failed`` and the others go on. With ``scheduler`` the same tasks go to an
existing cluster; its workers must see the recordings and the dataset at the same paths
(a shared file system) and run the same maglev-spd version.

Requires the ``cluster`` extra (``pip install 'maglev-spd[cluster]'``); a batch with
nothing to do starts no cluster.
"""

from __future__ import annotations

import contextlib
import contextvars
import importlib.util
import logging
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from maglev_spd.errors import ConfigError, RecordingError
from maglev_spd.fleet.batch import (
    STATUS_COLUMNS,
    STATUS_FILE,
    RecordingStatus,
    entry_fingerprint,
    failed_status,
    process_recording,
    recording_id,
)
from maglev_spd.fleet.manifest import ManifestEntry

__all__ = ["BatchSummary", "read_status", "run_batch", "write_status"]

#: how long to try to reach an existing scheduler [s]
CONNECT_TIMEOUT_S = 10.0
#: the status table is rewritten at most this often during a batch [s] (and at its end)
STATUS_EVERY_S = 5.0


@dataclass
class BatchSummary:
    """What a batch did: the status rows of the recordings it ran (``ran``), the ids it
    skipped as already done, the status table it wrote and the cluster's description."""

    ran: list[RecordingStatus] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    status: list[dict[str, Any]] = field(default_factory=list)
    cluster: str = ""
    dashboard: str = ""

    @property
    def failed(self) -> list[RecordingStatus]:
        """The recordings of this run that failed."""
        return [r for r in self.ran if r.status != "ok"]


def read_status(dataset: Path) -> dict[str, dict[str, Any]]:
    """The dataset's status table by recording id (empty for a new dataset)."""
    import pyarrow.parquet as pq

    path = Path(dataset) / STATUS_FILE
    if not path.exists():
        return {}
    try:
        with pq.ParquetFile(path) as f:
            rows = f.read().to_pylist()
    except Exception as exc:
        raise RecordingError(
            f"unreadable status table ({' '.join(str(exc).split())}); remove it to redo "
            "every recording",
            path=str(path),
        ) from None
    return {str(r["recording"]): r for r in rows}


def _done(row: dict[str, Any] | None, fingerprint: str, dataset: Path) -> bool:
    if row is None or row.get("status") != "ok" or row.get("fingerprint") != fingerprint:
        return False
    outputs = [p for p in str(row.get("outputs") or "").split(";") if p]
    return all((dataset / p).exists() for p in outputs)


def write_status(dataset: Path, rows: list[dict[str, Any]]) -> None:
    """Write the status table, at once and atomically (outside any output set: the
    recordings' files are committed as they finish, and their status with them)."""
    contextvars.Context().run(_write_status, dataset, rows)


def _write_status(dataset: Path, rows: list[dict[str, Any]]) -> None:
    import numpy as np
    import pyarrow as pa
    import pyarrow.parquet as pq

    from maglev_spd.outputs import atomic_path

    types = {"rows": pa.int64(), "duration_s": pa.float64(), "run_s": pa.float64()}
    table = pa.table(
        {
            k: pa.array(
                [r[k] for r in rows],
                type=types.get(k, pa.string()),
            )
            if rows
            else pa.array(np.zeros(0), type=types.get(k, pa.string()))
            for k in STATUS_COLUMNS
        }
    )
    with atomic_path(dataset / STATUS_FILE) as tmp:
        pq.write_table(table, tmp)


def _remove_stale(dataset: Path, old: dict[str, Any] | None, new: RecordingStatus) -> None:
    """Remove the files a recording's previous run wrote that this run did not (its train
    or date changed, or it failed this time): no stale rows under another partition."""
    if old is None:
        return
    keep = set(new.outputs.split(";")) if new.outputs else set()
    for rel in str(old.get("outputs") or "").split(";"):
        if rel and rel not in keep:
            path = dataset / rel
            if path.resolve().is_relative_to(dataset.resolve()):
                path.unlink(missing_ok=True)


def _dashboard_available() -> bool:
    return importlib.util.find_spec("bokeh") is not None


@contextlib.contextmanager
def _client(scheduler: str | None, workers: int) -> Iterator[Any]:
    if importlib.util.find_spec("distributed") is None:
        raise ConfigError(
            "batch needs dask.distributed: install maglev-spd's cluster extra "
            "(pip install dask distributed)"
        )
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            client = Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s")
        except (OSError, TimeoutError, ValueError) as exc:
            reason = " ".join(str(exc).split()) or type(exc).__name__
            raise ConfigError(f"--scheduler {scheduler}: cannot connect ({reason})") from None
        try:
            yield client
        finally:
            client.close()
        return
    # processes, one thread each: the kernels hold the GIL (see the module's docstring)
    with (
        LocalCluster(
            n_workers=workers,
            threads_per_worker=1,
            processes=True,
            dashboard_address=":0" if _dashboard_available() else None,
            silence_logs=logging.ERROR,
        ) as cluster,
        Client(cluster) as client,
    ):
        yield client


def run_batch(
    entries: Sequence[ManifestEntry],
    dataset: str | Path,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    force: bool = False,
    on_start: Callable[[int, str, str], None] | None = None,
    on_done: Callable[[RecordingStatus], None] | None = None,
) -> BatchSummary:
    """Process ``entries`` into ``dataset`` on a dask cluster.

    Parameters
    ----------
    entries
        The recordings (:func:`~maglev_spd.fleet.manifest.read_manifest`).
    dataset
        The dataset folder (created if missing).
    scheduler
        Address of an existing scheduler (``tcp://host:8786``); default: a
        :class:`~distributed.LocalCluster` of ``workers`` processes.
    workers
        Local worker processes (default: the number of cores, at most one per recording);
        ignored with ``scheduler``.
    force
        Redo every recording, done or not.
    on_start
        Called once with the number of recordings to run, the cluster's description and
        the dashboard link (``""`` without one).
    on_done
        Called with each recording's status row as it finishes.

    Returns
    -------
    BatchSummary
        The rows run, the ids skipped. The status table ``DATASET/status.parquet`` is
        written at once (atomically, outside any output set) every
        :data:`STATUS_EVERY_S` seconds, at the end, and when the batch is interrupted
        after a recording finished.
    """
    dataset = Path(dataset)
    if workers is not None and workers < 1:
        raise ConfigError(f"--workers {workers}: allowed an integer >= 1")
    old = read_status(dataset)
    todo: list[ManifestEntry] = []
    summary = BatchSummary()
    for e in entries:
        rid = recording_id(e.recording)
        if not force and _done(old.get(rid), entry_fingerprint(e), dataset):
            summary.skipped.append(rid)
        else:
            todo.append(e)
    results: dict[str, dict[str, Any]] = dict(old)
    try:
        if todo:
            n = workers or max(1, min(len(todo), os.cpu_count() or 1))
            with _client(scheduler, n) as client:
                _run_on(client, todo, dataset, old, results, summary, on_start, on_done)
        elif on_start is not None:
            on_start(0, "no cluster (nothing to do)", "")
    except BaseException:
        if summary.ran:  # what finished stays recorded, even when the batch is interrupted
            write_status(dataset, [results[k] for k in sorted(results)])
        raise
    summary.status = [results[k] for k in sorted(results)]
    if summary.ran or not (dataset / STATUS_FILE).exists():
        write_status(dataset, summary.status)
    return summary


def _run_on(
    client: Any,
    todo: list[ManifestEntry],
    dataset: Path,
    old: dict[str, dict[str, Any]],
    results: dict[str, dict[str, Any]],
    summary: BatchSummary,
    on_start: Callable[[int, str, str], None] | None,
    on_done: Callable[[RecordingStatus], None] | None,
) -> None:
    from distributed import as_completed

    info = client.scheduler_info()
    summary.cluster = f"{len(info.get('workers', {}))} worker(s) at {client.scheduler.address}"
    summary.dashboard = client.dashboard_link if _dashboard_available() else ""
    if on_start is not None:
        on_start(len(todo), summary.cluster, summary.dashboard)
    dataset.mkdir(parents=True, exist_ok=True)
    where = str(dataset.resolve())
    futures = {client.submit(process_recording, e, where, pure=False): e for e in todo}
    last_write = time.monotonic()
    for fut in as_completed(futures):
        entry = futures[fut]
        try:
            row = fut.result()
        except Exception as exc:  # the worker died (KilledWorker) or the task was lost
            reason = " ".join(str(exc).split()) or type(exc).__name__
            row = failed_status(entry, f"worker lost: {type(exc).__name__}: {reason}")
        _remove_stale(dataset, old.get(row.recording), row)
        results[row.recording] = row.as_dict()
        summary.ran.append(row)
        if on_done is not None:
            on_done(row)
        if time.monotonic() - last_write > STATUS_EVERY_S:
            write_status(dataset, [results[k] for k in sorted(results)])
            last_write = time.monotonic()
