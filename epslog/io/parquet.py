"""Parquet reader.

The time column may be float seconds (or another unit given by the mapping)
or an Arrow timestamp.  A unit stored in a field's metadata under ``unit``
(or ``units``) is used for conversion like a CSV units row.
"""

from __future__ import annotations

from pathlib import Path

from ..errors import InputFileError
from .table import Table


def read_parquet(path: Path) -> Table:
    """Read a Parquet file into a :class:`Table` (every column, converted on use)."""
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
    for i, name in enumerate(table.column_names):
        if name in out.columns:
            raise InputFileError(f"{path}: the table has column '{name}' twice")
        out.columns[name] = table.column(i)
        meta = table.schema.field(i).metadata or {}
        for key in (b"unit", b"units"):
            if key in meta:
                out.units[name] = meta[key].decode("utf-8", errors="replace")
                break
    return out
