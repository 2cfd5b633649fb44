"""Writing column tables as Parquet or CSV, chosen by the output's suffix, whole or block by block.

A CSV table may go to standard output (the path ``-``), written as it is
made: nothing else is written there then.
"""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import OptionError
from ..files import atomic_path

if TYPE_CHECKING:
    from .formats import OutputColumn

TABLE_SUFFIXES = (".parquet", ".csv")
#: Rows per Parquet row group: small enough that the writer's buffers stay a
#: few MB (a hundred thousand rows of five columns), large enough to read fast.
ROW_GROUP_ROWS = 131_072


class TableWriter:
    """An open output table: :meth:`write` appends rows (see :func:`open_table`)."""

    def __init__(self, writer, names: Sequence[str], suffix: str, schema):
        self._writer = writer
        self.names = tuple(names)
        self._suffix = suffix
        self._schema = schema
        self.rows = 0

    def write(self, columns: Mapping[str, np.ndarray]) -> None:
        """Append rows: float64 arrays of one length under the table's column names, in any order."""
        import pyarrow as pa

        from ..io.arrow import float64_array

        if set(columns) != set(self.names):
            raise ValueError(f"columns {sorted(columns)} do not match the table's {sorted(self.names)}")
        table = pa.Table.from_arrays([float64_array(columns[n]) for n in self.names], schema=self._schema)
        if self._suffix == ".parquet":
            self._writer.write_table(table, row_group_size=ROW_GROUP_ROWS)
        else:
            self._writer.write_table(table)
        self.rows += table.num_rows


@contextlib.contextmanager
def open_table(
    path: str | Path,
    names: Sequence[str],
    *,
    inputs: Iterable[str | Path] = (),
    metadata: Mapping[str, str] | None = None,
    units: Mapping[str, str] | None = None,
    into: str | Path | None = None,
) -> Iterator[TableWriter]:
    """Open ``path`` for writing a table of float64 columns ``names``, block by block, atomically.

    The rows written go to a temporary file beside ``path``, which replaces
    ``path`` when the block ends without an exception; on an exception it is
    removed and ``path`` is untouched.

    Parameters
    ----------
    path : str or Path
        ``.parquet`` (snappy-compressed, row groups of :data:`ROW_GROUP_ROWS`)
        or ``.csv`` (full float precision, values round-trip exactly); ``-``:
        CSV to standard output, unbuffered by any temporary file (``inputs``
        and ``into`` do not apply).
    names : sequence of str
        The column names, in output order.
    inputs : iterable of paths
        Files the output must not overwrite.
    metadata : mapping of str to str, optional
        Key-value metadata stored in the Parquet schema (ignored for CSV).
    units : mapping of str to str, optional
        The unit of each column named, stored in its Parquet field metadata
        as ``{"unit": ...}``, where epslog's Parquet reader (and others) find
        it (ignored for CSV).

    into : path, optional
        A temporary file to write instead (the format still that of
        ``path``'s suffix), which the caller renames to ``path`` with its
        other outputs (:func:`epslog.files.atomic_paths`).

    Yields
    ------
    TableWriter
        Call :meth:`TableWriter.write` with each block of rows.
    """
    import pyarrow as pa

    to_stdout = str(path) == "-"
    path = Path(path)
    suffix = ".csv" if to_stdout else path.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise OptionError(f"{path}: unknown output format '{path.suffix}' (use .parquet or .csv)")
    units = units if units and suffix == ".parquet" else {}
    schema = pa.schema([pa.field(str(n), pa.float64(), metadata={"unit": units[n]} if n in units else None)
                        for n in names])  # fmt: skip
    if metadata and suffix == ".parquet":
        schema = schema.with_metadata({str(k): str(v) for k, v in metadata.items()})
    if to_stdout:
        sys.stdout.flush()
        with _opened(sys.stdout.buffer, suffix, schema) as writer:
            yield TableWriter(writer, names, suffix, schema)
        sys.stdout.buffer.flush()
        return
    with atomic_path(path, inputs=inputs, into=into) as tmp, _opened(tmp, suffix, schema) as writer:
        yield TableWriter(writer, names, suffix, schema)


@contextlib.contextmanager
def _opened(sink, suffix: str, schema):
    """The pyarrow writer of ``suffix`` on ``sink`` (a path or a binary file), closed when the block ends."""
    if suffix == ".parquet":
        import pyarrow.parquet as pq

        # no dictionary encoding: it does not pay on float columns and costs half the write time
        writer = pq.ParquetWriter(sink, schema, compression="snappy", use_dictionary=False,
                                  write_statistics=False)  # fmt: skip
    else:
        import pyarrow.csv as pacsv

        options = pacsv.WriteOptions(quoting_style="none", quoting_header="none")
        writer = pacsv.CSVWriter(sink, schema, write_options=options)
    try:
        yield writer
    finally:
        writer.close()


@contextlib.contextmanager
def open_columns(
    path: str | Path,
    columns: Sequence[OutputColumn],
    *,
    metadata: Mapping[str, str] | None = None,
    origin_ns: int | None = None,
    inputs: Iterable[str | Path] = (),
    into: str | Path | None = None,
) -> Iterator[TableWriter]:
    """:func:`open_table` as an output format's opener (:mod:`epslog.outputs.formats`).

    The columns' units go to the Parquet field metadata; ``origin_ns`` (the
    instant of the log's time 0 [ns since 1970], where the log has one) to
    the Parquet metadata as ``epslog.time_origin_ns``; the ``time`` column
    stays the log's time [s].
    """
    meta = dict(metadata or {})
    if origin_ns is not None:
        meta["epslog.time_origin_ns"] = str(int(origin_ns))
    with open_table(path, [c.name for c in columns], inputs=inputs, metadata=meta,
                    units={c.name: c.unit for c in columns}, into=into) as table:  # fmt: skip
        yield table


def write_table(
    path: str | Path,
    columns: Mapping[str, np.ndarray],
    *,
    inputs: Iterable[str | Path] = (),
    metadata: Mapping[str, str] | None = None,
    units: Mapping[str, str] | None = None,
    into: str | Path | None = None,
) -> Path:
    """Write ``columns`` (float64 arrays of one length) to ``path``, atomically.

    Parameters
    ----------
    path : str or Path
        ``.parquet`` or ``.csv`` (see :func:`open_table`).
    columns : mapping of str to ndarray
        Column name to values, in output order.
    inputs : iterable of paths
        Files the output must not overwrite.
    metadata : mapping of str to str, optional
        Key-value metadata stored in the Parquet schema (ignored for CSV).
    units : mapping of str to str, optional
        Column units, in the Parquet field metadata (see :func:`open_table`).
    into : path, optional
        A temporary file to write instead, renamed by the caller (see :func:`open_table`).
    """
    with open_table(path, list(columns), inputs=inputs, metadata=metadata, units=units, into=into) as table:
        table.write(columns)
    return Path(path)
