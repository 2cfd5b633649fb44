"""CSV reader (pyarrow's multithreaded parser)."""

from __future__ import annotations

from pathlib import Path

from ..errors import InputFileError
from ._numeric import column_to_float
from .table import Table


def read_csv(path: Path) -> Table:
    """Read a comma-separated file with a header row into a :class:`Table`."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    delimiter = "\t" if path.suffix.lower() == ".tsv" else ","
    try:
        table = pacsv.read_csv(
            path,
            parse_options=pacsv.ParseOptions(delimiter=delimiter),
            convert_options=pacsv.ConvertOptions(strings_can_be_null=False),
        )
    except pa.ArrowInvalid as exc:
        msg = str(exc).splitlines()[0]
        if "Empty CSV file" in msg:
            raise InputFileError(f"{path}: empty file, no header row") from None
        raise InputFileError(f"{path}: not a readable CSV file: {msg}") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc}") from None
    if table.num_rows == 0:
        raise InputFileError(f"{path}: no data rows below the header")
    source = str(path)
    out = Table(columns={}, source=source, row_offset=1)
    for name in table.column_names:
        out.columns[name] = column_to_float(table[name], name=name, source=source, where=out.where)
    return out
