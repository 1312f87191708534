"""Read a recording in batches and write a table incrementally: bounded memory.

The offline commands read a Parquet recording one batch of row groups at a time
(:meth:`pyarrow.parquet.ParquetFile.iter_batches`), a CSV one in chunks
(:func:`pyarrow.csv.open_csv`), and feed the same streaming stages a live system does;
their result goes out batch by batch through :class:`TableWriter` (a
:class:`pyarrow.parquet.ParquetWriter` writing row groups, or a CSV writer) to the
temporary file of the safe-write path (:func:`maglev_spd.outputs.atomic_path`): nothing
half-written ever takes the output's name. Peak memory is one batch and its outputs,
whatever the recording's length. Other formats (MDF4) are read whole and handed out in
batches.

Every batch is checked as :func:`~maglev_spd.recording.read_table` and
:func:`~maglev_spd.recording.check_time` check a whole file, with the rows counted in the
whole file: the same one-line errors, naming the file, the column and the first bad row.

Examples
--------
>>> import tempfile, pathlib
>>> from maglev_spd.recording import Recording, write_recording
>>> path = pathlib.Path(tempfile.mkdtemp()) / "r.parquet"
>>> write_recording(Recording({"t": np.arange(5) * 1e-3, "x": np.arange(5.0)}), path)
>>> stream = RecordingStream(path, batch_rows=2)
>>> [b["x"].tolist() for b in stream.batches()]
[[0.0, 1.0], [2.0, 3.0], [4.0]]
>>> with TableWriter(path.with_name("o.parquet")) as w:
...     for b in RecordingStream(path, batch_rows=2).batches(["t"]):
...         w.write({"t": b["t"] * 2})
>>> from maglev_spd.recording import read_table
>>> read_table(path.with_name("o.parquet"))[0]["t"].tolist()
[0.0, 0.002, 0.004, 0.006, 0.008]
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from maglev_spd.errors import RecordingError
from maglev_spd.outputs import atomic_path
from maglev_spd.recording import Recording

__all__ = [
    "DEFAULT_BATCH_ROWS",
    "RecordingStream",
    "TableWriter",
    "aligned_batches",
    "read_columns",
    "rows_offset",
]

#: rows read per batch: 65536 rows of a 2 kHz recording are 33 s
DEFAULT_BATCH_ROWS = 1 << 16
_META_VEHICLE = b"maglev_spd.vehicle_toml"
_META_LINE = b"maglev_spd.line_toml"
_META_KIND = b"maglev_spd.kind"


def _not_text(path: Path) -> RecordingError:
    """The error for column names or metadata that are not UTF-8 text."""
    return RecordingError(
        "unreadable file (column names or metadata are not UTF-8 text)", path=str(path)
    )


def _unreadable(path: Path, exc: BaseException) -> RecordingError:
    text = str(exc).strip()
    first = text.splitlines()[0] if text else type(exc).__name__
    return RecordingError(f"unreadable or truncated file ({first})", path=str(path))


@contextlib.contextmanager
def rows_offset(row0: int) -> Iterator[None]:
    """Re-raise a :class:`~maglev_spd.errors.RecordingError` of a check run on one batch
    with its row counted in the whole file (``row0``: the batch's first row).

    Examples
    --------
    >>> try:
    ...     with rows_offset(100):
    ...         raise RecordingError("bad", path="r.csv", column="x", row=3)
    ... except RecordingError as exc:
    ...     print(exc)
    r.csv, column 'x', row 103: bad
    """
    try:
        yield
    except RecordingError as exc:
        if exc.row is None or row0 == 0:
            raise
        prefix = str(RecordingError("", path=exc.path, column=exc.column, row=exc.row))
        message = str(exc)[len(prefix) :]
        raise RecordingError(
            message, path=exc.path, column=exc.column, row=exc.row + row0
        ) from None


class RecordingStream:
    """A recording opened for reading in batches of ``batch_rows`` rows.

    Parameters
    ----------
    path
        ``.parquet``, ``.csv`` or a registered format (``.mf4``, read whole).
    batch_rows
        Rows per batch (default :data:`DEFAULT_BATCH_ROWS`).

    Attributes
    ----------
    columns
        The column names.
    num_rows
        The row count when the file says it (Parquet, MDF4), else ``None`` (CSV).
    vehicle_toml, line_toml, kind
        The embedded configuration text and kind (Parquet metadata), as in
        :class:`~maglev_spd.recording.Recording`.
    """

    def __init__(self, path: str | Path, batch_rows: int | None = None) -> None:
        from maglev_spd.io.formats import reader_for

        self.path = Path(path)
        self.batch_rows = max(int(batch_rows or DEFAULT_BATCH_ROWS), 1)
        self._whole: Recording | None = None
        self.vehicle_toml = self.line_toml = self.kind = ""
        if not self.path.exists():
            raise RecordingError("file does not exist", path=str(self.path))
        suffix = self.path.suffix.lower()
        reader = reader_for(self.path)
        if reader is not None:
            self._whole = reader(self.path)
            self.columns = list(self._whole.columns)
            self.num_rows: int | None = len(self._whole)
            self.vehicle_toml = self._whole.vehicle_toml
            self.line_toml = self._whole.line_toml
            self.kind = self._whole.kind
        elif suffix == ".parquet":
            try:
                with pq.ParquetFile(self.path) as f:
                    schema = f.schema_arrow
                    self.num_rows = f.metadata.num_rows
            except (pa.ArrowInvalid, pa.ArrowTypeError, OSError) as exc:
                raise _unreadable(self.path, exc) from None
            try:
                self.columns = list(schema.names)
                meta = dict(schema.metadata or {})
                self.vehicle_toml = meta.get(_META_VEHICLE, b"").decode()
                self.line_toml = meta.get(_META_LINE, b"").decode()
                self.kind = meta.get(_META_KIND, b"").decode()
            except UnicodeDecodeError:
                raise _not_text(self.path) from None
        elif suffix == ".csv":
            self.num_rows = None
            try:
                reader_csv = pacsv.open_csv(self.path)
            except (pa.ArrowInvalid, pa.ArrowTypeError, OSError) as exc:
                raise _unreadable(self.path, exc) from None
            try:
                self.columns = list(reader_csv.schema.names)
            except UnicodeDecodeError:
                raise _not_text(self.path) from None
            finally:
                reader_csv.close()
        else:
            raise RecordingError(
                f"unknown format {suffix!r} (expected .parquet or .csv)", path=str(self.path)
            )
        if not self.kind:
            from maglev_spd.recording import LONGSTATOR_CHANNELS, shortstator_channels

            if all(c in self.columns for c in LONGSTATOR_CHANNELS):
                self.kind = "longstator"
            elif shortstator_channels(Recording({c: np.zeros(0) for c in self.columns})):
                self.kind = "shortstator"

    def _arrow_batches(self, columns: Sequence[str] | None) -> Iterator[pa.RecordBatch]:
        suffix = self.path.suffix.lower()
        if suffix == ".parquet":
            # without pre-buffering: pre-buffered column chunks stay in arrow's memory pool
            # until the iterator ends (the whole file, read once through)
            with pq.ParquetFile(self.path, pre_buffer=False) as f:
                yield from f.iter_batches(batch_size=self.batch_rows, columns=columns)
            return
        opts = pacsv.ConvertOptions(include_columns=list(columns) if columns else None)
        # the first chunk decides the column types: a chunk of at least a batch's rows
        reader = pacsv.open_csv(
            self.path,
            read_options=pacsv.ReadOptions(block_size=max(1 << 20, 64 * self.batch_rows)),
            convert_options=opts,
        )
        try:
            pending: list[pa.RecordBatch] = []
            rows = 0
            for batch in reader:
                pending.append(batch)
                rows += batch.num_rows
                while rows >= self.batch_rows:
                    table = pa.Table.from_batches(pending)
                    head, rest = table.slice(0, self.batch_rows), table.slice(self.batch_rows)
                    yield from head.combine_chunks().to_batches()
                    pending = rest.to_batches()
                    rows = rest.num_rows
            if rows:
                yield from pa.Table.from_batches(pending).combine_chunks().to_batches()
        finally:
            reader.close()

    def batches(
        self,
        columns: Sequence[str] | None = None,
        *,
        allow_nan: bool = False,
        check_t: bool = True,
        allow_text: bool = False,
    ) -> Iterator[dict[str, np.ndarray]]:
        """The recording's batches as numpy columns (``columns``: only these, in this
        order; default all), checked (no empty values unless ``allow_nan`` for float
        columns, numbers only unless ``allow_text`` (an events table's ``kind``), ``t``
        finite and strictly increasing across batches)."""
        if columns is not None:
            missing = [c for c in columns if c not in self.columns]
            if missing:
                have = ", ".join(self.columns) or "none"
                raise RecordingError(
                    f"missing column(s) {', '.join(missing)} (have: {have})", path=str(self.path)
                )
        row0 = 0
        last_t: float | None = None
        if self._whole is not None:
            names = list(columns) if columns is not None else self.columns
            n = len(self._whole)
            for lo in range(0, n, self.batch_rows):
                cols = {c: self._whole.columns[c][lo : lo + self.batch_rows] for c in names}
                yield cols
            if n == 0:
                raise RecordingError("recording has no rows", path=str(self.path))
            return
        it = self._arrow_batches(columns)
        while True:
            try:
                batch = next(it)
            except StopIteration:
                break
            except (pa.ArrowInvalid, pa.ArrowTypeError, OSError) as exc:
                raise _unreadable(self.path, exc) from None
            if batch.num_rows == 0:
                continue
            cols = self._to_numpy(batch, row0, allow_nan, allow_text)
            if check_t and "t" in cols:
                last_t = self._check_t(cols["t"], row0, last_t)
            yield cols
            row0 += batch.num_rows
        if row0 == 0:
            raise RecordingError("recording has no rows", path=str(self.path))

    def _to_numpy(
        self, batch: pa.RecordBatch, row0: int, allow_nan: bool, allow_text: bool = False
    ) -> dict[str, np.ndarray]:
        cols: dict[str, np.ndarray] = {}
        for name, col in zip(batch.schema.names, batch.columns, strict=True):
            if col.null_count and not (allow_nan and pa.types.is_floating(col.type)):
                row = int(np.flatnonzero(col.is_null().to_numpy(zero_copy_only=False))[0])
                raise RecordingError(
                    "empty or NaN value", path=str(self.path), column=name, row=row0 + row
                )
            if not (
                pa.types.is_integer(col.type)
                or pa.types.is_floating(col.type)
                or pa.types.is_boolean(col.type)
                or (allow_text and pa.types.is_string(col.type))
                or (allow_text and pa.types.is_large_string(col.type))
            ):
                raise RecordingError(
                    f"expected numbers, got type {col.type}", path=str(self.path), column=name
                )
            cols[name] = col.to_numpy(zero_copy_only=False)
        return cols

    def _check_t(self, t: np.ndarray, row0: int, last_t: float | None) -> float:
        if not np.issubdtype(t.dtype, np.number):
            raise RecordingError(
                f"expected float seconds, got {t.dtype}", path=str(self.path), column="t"
            )
        t = t.astype(np.float64)
        bad = ~np.isfinite(t)
        if bad.any():
            raise RecordingError(
                "not finite", path=str(self.path), column="t", row=row0 + int(np.argmax(bad))
            )
        full = np.r_[last_t, t] if last_t is not None else t
        dt = np.diff(full)
        if (dt <= 0).any():
            k = int(np.argmax(dt <= 0))
            what = "duplicated" if dt[k] == 0 else "goes backwards"
            row = row0 + k + (0 if last_t is not None else 1)
            raise RecordingError(
                f"time {what} (t must be strictly increasing)",
                path=str(self.path),
                column="t",
                row=row,
            )
        return float(t[-1])

    def head(self, columns: Sequence[str] | None = None) -> Recording:
        """The first batch as a :class:`~maglev_spd.recording.Recording` with the embedded
        configuration (for the configuration, the kind and the sample-rate check)."""
        cols = next(iter(self.batches(columns)))
        return Recording(
            cols,
            vehicle_toml=self.vehicle_toml,
            line_toml=self.line_toml,
            kind=self.kind,
            path=str(self.path),
        )


def read_columns(
    path: str | Path, columns: Sequence[str], batch_rows: int | None = None
) -> tuple[Recording, list[str]]:
    """Only ``columns`` of a recording, read batch by batch and joined, and the names of
    all its columns.

    Memory is those columns, not the whole file: a scorer that needs the truth columns
    of a recording whose bulk is sensor channels reads a fraction of it. The batches are
    checked as :meth:`RecordingStream.batches` checks them; the result carries the
    embedded configuration and kind.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from maglev_spd.recording import write_recording
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "r.parquet"
    >>> write_recording(Recording({"t": np.arange(3.0), "a": np.ones(3)}), path)
    >>> rec, names = read_columns(path, ["t"], batch_rows=2)
    >>> list(rec.columns), names, len(rec)
    (['t'], ['t', 'a'], 3)
    """
    stream = RecordingStream(path, batch_rows)
    parts: dict[str, list[np.ndarray]] = {c: [] for c in columns}
    for batch in stream.batches(columns):
        for c in columns:
            parts[c].append(batch[c])
    rec = Recording(
        {c: np.concatenate(parts[c]) for c in columns},
        vehicle_toml=stream.vehicle_toml,
        line_toml=stream.line_toml,
        kind=stream.kind,
        path=str(stream.path),
    )
    return rec, list(stream.columns)


class TableWriter:
    """Write a table batch by batch to ``.parquet`` (row groups) or ``.csv``, through the
    safe-write path: the file takes its name only when the writer closes without an
    error (inside :func:`~maglev_spd.outputs.output_set`: when the set commits).

    Every batch must have the first one's columns; its types are cast to the first's.
    ``metadata`` goes into the Parquet schema.
    """

    def __init__(self, path: str | Path, metadata: Mapping[bytes, bytes] | None = None) -> None:
        self.path = Path(path)
        suffix = self.path.suffix.lower()
        if suffix not in (".csv", ".parquet"):
            raise RecordingError(
                f"unknown table format {suffix!r} (expected .parquet or .csv)",
                path=str(self.path),
            )
        self.csv = suffix == ".csv"
        self.metadata = dict(metadata or {})
        self.rows = 0
        self._atomic: contextlib.AbstractContextManager[Path] | None = None
        self._tmp: Path | None = None
        self._writer: Any = None
        self._schema: pa.Schema | None = None

    def __enter__(self) -> TableWriter:
        self._atomic = atomic_path(self.path)
        self._tmp = self._atomic.__enter__()
        return self

    def write(self, columns: Mapping[str, np.ndarray]) -> None:
        """Append one batch of rows."""
        assert self._tmp is not None, "use TableWriter as a context manager"
        table = pa.table({k: pa.array(np.asarray(v)) for k, v in columns.items()})
        if self._schema is None:
            schema = table.schema
            if self.metadata and not self.csv:
                schema = schema.with_metadata(self.metadata)
            self._schema = schema
            if self.csv:
                self._writer = pacsv.CSVWriter(str(self._tmp), schema)
            else:
                self._writer = pq.ParquetWriter(str(self._tmp), schema)
        if table.schema.names != self._schema.names:
            raise RecordingError(
                f"a batch has columns {table.schema.names}, the first had {self._schema.names}",
                path=str(self.path),
            )
        table = table.cast(self._schema)
        if self.csv:
            self._writer.write_table(table)
        else:
            self._writer.write_table(table, row_group_size=max(table.num_rows, 1))
        self.rows += table.num_rows

    def write_empty(self, columns: Mapping[str, np.ndarray]) -> None:
        """Write ``columns`` (zero rows, for their types) if no batch was written."""
        if self._schema is None:
            self.write(columns)

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> bool | None:
        assert self._atomic is not None
        try:
            if self._writer is not None:
                self._writer.close()
        except BaseException as close_exc:
            if exc is None:
                return self._atomic.__exit__(type(close_exc), close_exc, close_exc.__traceback__)
        return self._atomic.__exit__(exc_type, exc, tb)


def aligned_batches(
    first: RecordingStream,
    first_columns: Sequence[str],
    second: RecordingStream,
    second_columns: Sequence[str],
    *,
    allow_nan: bool = False,
) -> Iterator[tuple[dict[str, np.ndarray], dict[str, np.ndarray]]]:
    """Batches of two tables row by row: pairs of equally long batches of
    ``first_columns`` of ``first`` and ``second_columns`` of ``second``, whatever their
    row groups; a :class:`~maglev_spd.errors.RecordingError` naming both row counts when
    one table ends before the other.

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from maglev_spd.recording import write_recording
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> write_recording(Recording({"t": np.arange(5.0)}), d / "a.parquet")
    >>> write_recording(Recording({"t": np.arange(5.0), "x": np.ones(5)}), d / "b.parquet")
    >>> pairs = aligned_batches(RecordingStream(d / "a.parquet", 2), ["t"],
    ...                         RecordingStream(d / "b.parquet", 3), ["x"])
    >>> [(len(a["t"]), len(b["x"])) for a, b in pairs]
    [(2, 2), (1, 1), (1, 1), (1, 1)]
    """
    it_a = first.batches(first_columns, allow_nan=allow_nan)
    it_b = second.batches(second_columns, allow_nan=allow_nan)
    rows = [0, 0]
    rest: list[dict[str, np.ndarray] | None] = [None, None]
    while True:
        for side, it in ((0, it_a), (1, it_b)):
            if rest[side] is None or len(next(iter(rest[side].values()))) == 0:  # type: ignore[union-attr]
                got = next(it, None)
                if got is not None:
                    rows[side] += len(next(iter(got.values())))
                rest[side] = got
        a, b = rest
        if a is None or b is None:
            break
        m = min(len(next(iter(a.values()))), len(next(iter(b.values()))))
        yield {k: v[:m] for k, v in a.items()}, {k: v[:m] for k, v in b.items()}
        rest = [{k: v[m:] for k, v in a.items()}, {k: v[m:] for k, v in b.items()}]
    for side, it in ((0, it_a), (1, it_b)):
        left = rest[side]
        if left is not None:
            rows[side] += sum(len(next(iter(x.values()))) for x in it)
    if rows[0] != rows[1]:
        raise RecordingError(
            f"{first.path} has {rows[0]} rows but {second.path} has {rows[1]}",
            path=str(second.path),
        )
