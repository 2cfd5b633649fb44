"""Writing column tables as Parquet or CSV, chosen by the output's suffix."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np

from ..errors import OutputError
from .files import atomic_path

TABLE_SUFFIXES = (".parquet", ".csv")
#: Rows per Parquet row group: small enough that the writer's buffers stay a
#: few MB (a hundred thousand rows of five columns), large enough to read fast.
ROW_GROUP_ROWS = 131_072


def write_table(
    path: str | Path,
    columns: Mapping[str, np.ndarray],
    *,
    inputs: Iterable[str | Path] = (),
    metadata: Mapping[str, str] | None = None,
) -> Path:
    """Write ``columns`` (float64 arrays of one length) to ``path``, atomically.

    Parameters
    ----------
    path : str or Path
        ``.parquet`` (snappy-compressed) or ``.csv`` (full float precision,
        values round-trip exactly).
    columns : mapping of str to ndarray
        Column name to values, in output order.
    inputs : iterable of paths
        Files the output must not overwrite.
    metadata : mapping of str to str, optional
        Key-value metadata stored in the Parquet schema (ignored for CSV).
    """
    import pyarrow as pa

    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in TABLE_SUFFIXES:
        raise OutputError(f"{path}: unknown output format '{path.suffix}' (use .parquet or .csv)")
    table = pa.table({name: pa.array(np.asarray(v, dtype=np.float64)) for name, v in columns.items()})
    if metadata:
        table = table.replace_schema_metadata({str(k): str(v) for k, v in metadata.items()})
    with atomic_path(path, inputs=inputs) as tmp:
        if suffix == ".parquet":
            import pyarrow.parquet as pq

            # no dictionary encoding: it does not pay on float columns and costs half the write time
            pq.write_table(table, tmp, compression="snappy", use_dictionary=False, write_statistics=False,
                           row_group_size=ROW_GROUP_ROWS)
        else:
            import pyarrow.csv as pacsv

            pacsv.write_csv(table, tmp, write_options=pacsv.WriteOptions(quoting_style="none", quoting_header="none"))
    return path
