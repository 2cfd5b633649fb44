"""CSV reader (pyarrow's multithreaded parser) with dialect detection.

The dialect is read from the first lines of the file:

* the delimiter: ``,``, ``;`` or tab (the one the header and the first data
  lines have the same number of);
* a decimal comma (only with ``;`` or tab as delimiter), as in German exports;
* an optional units row under the header (``s;deg/s;Nm``): a second line in
  which no field is a number;
* the encoding: UTF-8 (with or without BOM), else Windows-1252.

A time column may hold numbers (seconds, or the unit of the units row or the
mapping) or ISO 8601 date-times.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import InputFileError
from .table import Table

if TYPE_CHECKING:
    from .options import ReadOptions
    from .source import TableSource

_HEAD_BYTES = 1 << 16
_DELIMITERS = ("\t", ";", ",")


def _number_pattern(decimal: str) -> re.Pattern:
    d = re.escape(decimal)
    return re.compile(rf"^[+-]?(\d+({d}\d*)?|{d}\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.IGNORECASE)


def _split(line: str, delimiter: str) -> list[str]:
    return [f.strip().strip('"').strip() for f in line.split(delimiter)]


def _sniff(lines: list[str]) -> tuple[str, str, bool]:
    """(delimiter, decimal point, has units row) from the first lines of a file."""
    header, data = lines[0], lines[1:6]
    delimiter = ","
    best = 0
    for d in _DELIMITERS:
        n = header.count(d)
        if n > best and all(line.count(d) == n for line in data[:3] if line.strip()):
            delimiter, best = d, n
    if best == 0 and data:
        # the header has no delimiter that the data lines agree with: take the
        # most frequent one of the header
        counts = {d: header.count(d) for d in _DELIMITERS}
        if max(counts.values()) > 0:
            delimiter = max(counts, key=counts.get)
    decimal = "."
    if delimiter != ",":
        comma = re.compile(r"^[+-]?\d*,\d+([eE][+-]?\d+)?$")
        dot = re.compile(r"^[+-]?\d*\.\d+([eE][+-]?\d+)?$")
        fields = [f for line in data for f in _split(line, delimiter)]
        if any(comma.match(f) for f in fields) and not any(dot.match(f) for f in fields):
            decimal = ","
    units = False
    if len(data) >= 1:
        num = _number_pattern(decimal)
        first = _split(data[0], delimiter)
        if any(first) and not any(num.match(f) for f in first if f):
            # a line without a single number: a units row, unless the lines
            # below are no numbers either (then it is data, and fails later)
            below = [f for line in data[1:3] for f in _split(line, delimiter) if f]
            units = not below or any(num.match(f) for f in below)
    return delimiter, decimal, units


def _encoding(head: bytes) -> str:
    body = head[3:] if head.startswith(b"\xef\xbb\xbf") else head
    try:
        body.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(body) - 4:  # not just a character cut at the end of the sample
            return "cp1252"
    return "utf8"


def _first_bad_line(path: Path, delimiter: str, ncols: int, encoding: str) -> tuple[int, int] | None:
    """(line number, fields) of the first line whose field count is not ``ncols``."""
    with open(path, encoding="utf-8-sig" if encoding == "utf8" else encoding, errors="replace", newline="") as fh:
        for number, line in enumerate(fh, start=1):
            line = line.rstrip("\r\n")
            if not line:
                continue
            n = line.count(delimiter) + 1
            if n != ncols:
                return number, n
    return None


def read_csv(path: Path) -> Table:
    """Read a delimited text file with a header row into a :class:`Table`.

    Raises
    ------
    InputFileError
        The file is empty, has no data rows, has rows of the wrong length
        (truncated or corrupt), or cannot be parsed.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEAD_BYTES)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not head.strip():
        raise InputFileError(f"{path}: empty file, no header row")
    zero = head.find(b"\x00")
    if zero >= 0:
        raise InputFileError(f"{path}: not a text file (a zero byte at byte {zero}); corrupt, or not CSV?")
    encoding = _encoding(head)
    text = head.decode("utf-8-sig" if encoding == "utf8" else encoding, errors="replace")
    lines = text.splitlines()
    if len(head) == _HEAD_BYTES and len(lines) > 1:
        lines = lines[:-1]  # the last line of the sample may be cut
    lines = [line for line in lines if line.strip()]
    delimiter, decimal, has_units = _sniff(lines)
    names = _split(lines[0], delimiter)
    units_row = _split(lines[1], delimiter) if has_units else []
    try:
        table = pacsv.read_csv(
            path,
            read_options=pacsv.ReadOptions(
                skip_rows_after_names=1 if has_units else 0,
                encoding=encoding,
                block_size=1 << 22,
            ),
            parse_options=pacsv.ParseOptions(delimiter=delimiter),
            convert_options=pacsv.ConvertOptions(strings_can_be_null=False, decimal_point=decimal),
        )
    except pa.ArrowInvalid as exc:
        msg = str(exc).splitlines()[0]
        if "Empty CSV file" in msg:
            raise InputFileError(f"{path}: empty file, no header row") from None
        if "Expected" in msg and "columns" in msg:
            bad = _first_bad_line(path, delimiter, len(names), encoding)
            if bad is not None:
                line, got = bad
                raise InputFileError(
                    f"{path}: line {line} has {got} field{'s' if got != 1 else ''}, the header has "
                    f"{len(names)} (truncated or corrupt file?)"
                ) from None
        raise InputFileError(f"{path}: not a readable CSV file: {msg}") from None
    except UnicodeDecodeError as exc:
        raise InputFileError(
            f"{path}: not a text file in {encoding} (byte {exc.start} of a block cannot be decoded); corrupt?"
        ) from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc}") from None
    if table.num_rows == 0:
        raise InputFileError(f"{path}: no data rows below the {'units row' if has_units else 'header'}")
    source = str(path)
    out = Table(columns={}, source=source, row_offset=2 if has_units else 1)
    out.details = {"delimiter": delimiter, "decimal": decimal, "units_row": has_units, "encoding": encoding}
    seen: set[str] = set()
    for i, name in enumerate(table.column_names):
        clean = name.strip()
        col = table.column(i)
        if not clean and col.null_count == len(col):
            continue  # the empty column a trailing delimiter makes
        if clean in seen:
            raise InputFileError(f"{path}: the header has column '{clean}' twice")
        seen.add(clean)
        out.columns[clean] = col
        if has_units and i < len(units_row) and units_row[i]:
            out.units[clean] = units_row[i]
    return out


def open_csv(path: Path, options: ReadOptions, *, notes: list[str]) -> TableSource:
    """The :class:`~epslog.io.source.TableSource` of a CSV file (its format entry's opener)."""
    from .source import TableSource

    return TableSource.of(read_csv(path), options, fmt="csv")


def describe_csv(details: dict) -> str:
    """``CSV (';' delimited, decimal ',', units row, utf8), 3001 rows``, from the source's details."""
    d = details
    delim = {"\t": "tab", ";": "';'", ",": "','"}.get(d.get("delimiter"), repr(d.get("delimiter")))
    extra = ", units row" if d.get("units_row") else ""
    return f"CSV ({delim} delimited, decimal '{d.get('decimal')}'{extra}, {d.get('encoding')}), {d.get('rows')} rows"
