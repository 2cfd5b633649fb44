"""Parquet reader."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputFileError
from ._numeric import column_to_float
from .table import Table


def read_parquet(path: Path) -> Table:
    """Read a Parquet file into a :class:`Table` (every column)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        table = pq.read_table(path)
    except (pa.ArrowInvalid, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise InputFileError(f"{path}: not a readable Parquet file (truncated or corrupt?): {msg}") from None
    if table.num_rows == 0:
        raise InputFileError(f"{path}: the table has no rows")
    source = str(path)
    out = Table(columns={}, source=source)
    for name in table.column_names:
        out.columns[name] = column_to_float(table[name], name=name, source=source, where=out.where)
    return out
