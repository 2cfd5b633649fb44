"""Parquet reader.

The time column may be float seconds (or another unit given by the mapping)
or an Arrow timestamp.  A unit stored in a field's metadata under ``unit``
(or ``units``) is used for conversion like a CSV units row.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputFileError
from ..log import REQUIRED
from .table import Table

if TYPE_CHECKING:
    from .options import ReadOptions
    from .source import TableSource


class LazyColumns(dict):
    """The columns of a Parquet file, each read and decoded the first time it is used.

    A log file often holds more columns than a command needs (ground truth,
    extra sensors): reading only the ones asked for saves their decoding time
    and memory.  Keys are known from the schema at once.
    """

    def __init__(self, parquet_file, names: Sequence[str], *, path: Path):
        super().__init__((name, None) for name in names)
        self._file = parquet_file
        self._path = path

    def __getitem__(self, name: str):
        value = super().__getitem__(name)
        if value is None:
            import pyarrow as pa

            try:
                value = self._file.read(columns=[name], use_threads=True).column(0)
            except (pa.ArrowInvalid, OSError) as exc:
                msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise InputFileError(
                    f"{self._path}: not a readable Parquet file (truncated or corrupt?): column '{name}': {msg}"
                ) from None
            super().__setitem__(name, value)
        return value

    def get(self, name: str, default=None):
        return self[name] if name in self else default

    def values(self):
        return [self[name] for name in self]

    def items(self):
        return [(name, self[name]) for name in self]


def read_parquet(path: Path) -> Table:
    """Open a Parquet file as a :class:`Table` whose columns are read on first use.

    Uses ``pyarrow.parquet.ParquetFile`` rather than ``read_table``, whose
    dataset layer imports pandas (a third of a second).
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        pf = pq.ParquetFile(path)
        schema = pf.schema_arrow
        rows = pf.metadata.num_rows
    except (pa.ArrowInvalid, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputFileError(f"{path}: not a readable Parquet file (truncated or corrupt?): {msg}") from None
    if rows == 0:
        raise InputFileError(f"{path}: the table has no rows")
    names = schema.names
    dup = [n for i, n in enumerate(names) if n in names[:i]]
    if dup:
        raise InputFileError(f"{path}: the table has column '{dup[0]}' twice")
    out = Table(columns=LazyColumns(pf, names, path=path), source=str(path), rows=rows)
    for i, name in enumerate(names):
        meta = schema.field(i).metadata or {}
        for key in (b"unit", b"units"):
            if key in meta:
                out.units[name] = meta[key].decode("utf-8", errors="replace")
                break
    return out


def open_parquet(path: Path, options: ReadOptions, *, notes: list[str]) -> TableSource:
    """The :class:`~epslog.io.source.TableSource` of a Parquet file (its format entry's opener)."""
    from .source import TableSource

    return TableSource.of(read_parquet(path), options, fmt="parquet", notes=notes)


def describe_parquet(details: dict) -> str:
    """``Parquet, 3001 rows``, from the source's details."""
    return f"Parquet, {details.get('rows')} rows"


def open_blocks(path: Path, options: ReadOptions, *, min_rows: int, block: int, channels: Sequence[str]):
    """The :class:`~epslog.io.blocks.TableBlocks` of a Parquet file, its row groups cut into batches of at most
    ``block`` rows; ``None`` for a file of fewer than ``min_rows`` rows or with date-time stamps (its format
    entry's block reader).  A file written as one row group is read in one piece: its blocks bound nothing.

    Only the schema and the first row group are read here: the whole-file
    source would decode the whole time column to say its unit.  Each row
    group is read on its own, as pyarrow's ``iter_batches`` over the whole
    file keeps the buffers of the row groups it has read (its peak grew with
    the log's length, by each column read).
    """
    import pyarrow.parquet as pq

    from .blocks import TableBlocks
    from .source import TableSource

    table = read_parquet(path)
    if table.rows is None or table.rows < min_rows:
        return None
    pf = pq.ParquetFile(path)
    if pf.num_row_groups == 0:
        return None
    units = dict(table.units)
    probe = _batch_table(pf.read_row_group(0).slice(0, 2).to_batches()[0], str(path), units)
    src = TableSource.of(probe, options, fmt="parquet", notes=[])
    if src.time_unit == "date-time":
        return None
    cmap = options.mapping
    wanted = {src.time_column}
    for name in (*REQUIRED, *channels):
        entry = cmap.get(name) if cmap is not None else None
        own = entry.source if entry is not None else (name if cmap is None else None)
        if own is not None and own in table.columns:
            wanted.add(own)
    columns = [n for n in pf.schema_arrow.names if n in wanted]

    def batches(only=None, groups=None):
        for i in range(pf.num_row_groups) if groups is None else groups:
            for batch in pf.read_row_group(i, columns=only or columns, use_threads=True).to_batches(max_chunksize=block):
                yield _batch_table(batch, str(path), units)

    pieces = [pf.metadata.row_group(i).num_rows for i in range(pf.num_row_groups)]
    return TableBlocks(path=path, n=table.rows, pieces=pieces, batches=batches, fmt="parquet",
                       time_column=src.time_column, options=options, channels=channels)  # fmt: skip


def _batch_table(batch, source: str, units: dict) -> Table:
    """One record batch as a :class:`Table` of its columns."""
    return Table(columns={name: batch.column(i) for i, name in enumerate(batch.schema.names)}, source=source,
                 units=units, rows=batch.num_rows)  # fmt: skip
