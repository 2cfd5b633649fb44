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
