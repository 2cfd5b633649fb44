"""CSV reader (pyarrow's multithreaded parser) with dialect detection.

The dialect is read from the first 64 kB of the file:

* comment lines: lines that start with the marker ``comment`` (``#`` by
  default, :attr:`epslog.io.ReadOptions.comment`, ``--comment``) are left
  out wherever they are; those before the header are the file's metadata;
* a preamble: the data lines' field count is the most common one among the
  last lines of the sample; the header is the first line with that many
  fields that are names (at most one empty, not all numbers), and the lines
  above it (a vendor's metadata block: ``Device: EPS
  rig 3``, ``Sample rate;1000 Hz``, a title line) are metadata too, read as
  ``key: value`` pairs where they have that form (``key = value`` and two
  fields also count);
* the delimiter: ``,``, ``;`` or tab (of those that give the data lines two
  fields or more, the one whose header comes first);
* a decimal comma (only with ``;`` or tab as delimiter), as in German exports;
* an optional units row under the header (``s;deg/s;Nm``): a second line in
  which no field is a number;
* the encoding: UTF-8 (with or without BOM), UTF-16 (with a BOM, or ASCII
  text without one, as some Windows DAQ exports write), else Windows-1252.

pyarrow reads from the header on (a byte offset into the file, so a preamble
costs nothing); comment lines inside the data are dropped by its handler of
rows with the wrong field count (a comment line with as many fields as the
header, by one vectorised test of the first column when it is text), so that
a file without them is read at full speed.  A metadata line that happens to
have as many fields as the data is taken for the header: mark such lines as
comments.

A time column may hold numbers (seconds, or the unit of the units row or the
mapping) or ISO 8601 date-times.
"""

from __future__ import annotations

import contextlib
import csv as _csv
import re
import sys
from array import array
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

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


def _fields(line: str, delimiter: str) -> int:
    """Number of fields of ``line`` (a delimiter inside double quotes does not count)."""
    if '"' not in line:
        return line.count(delimiter) + 1
    return len(next(_csv.reader([line], delimiter=delimiter), [""]))


def _data_fields(counts: list[int], last_is_end: bool) -> int:
    """The field count of the data lines: the most common one among the last lines of the head.

    The last line of a file may be truncated, so it does not vote (unless it
    is the only line); ties go to the larger count.
    """
    voters = counts[:-1] if last_is_end and len(counts) > 1 else counts
    voters = voters[-8:]
    return max(set(voters), key=lambda n: (voters.count(n), n))


_NUMBER = re.compile(r"^[+-]?(\d+([.,]\d*)?|[.,]\d+)([eE][+-]?\d+)?$|^[+-]?(nan|inf|infinity)$", re.IGNORECASE)


def _names(fields: list[str]) -> bool:
    """Whether ``fields`` can be a header: names, all but one non-empty, not all of them numbers.

    A metadata line padded with delimiters to the width of the table
    (``Sample rate;1000 Hz;;``) is no header; one empty name is (a trailing
    delimiter, an index column); a data line is none either.
    """
    named = [f for f in fields if f]
    return len(named) >= len(fields) - 1 and not all(_NUMBER.match(f) for f in named)


def _layout(texts: list[str], last_is_end: bool) -> tuple[str, int]:
    """(delimiter, index of the header) among the non-comment lines of a file's head.

    The header is the first line with as many fields as the data lines that
    can be a header (:func:`_names`); the lines before it are a preamble.  Of the delimiters that give the data
    lines two fields or more, the one whose header comes first wins, then the
    one with more fields, then tab, ``;``, ``,`` in that order.
    """
    best: tuple[tuple[int, int, int], str] | None = None
    for order, d in enumerate(_DELIMITERS):
        counts = [_fields(t, d) for t in texts]
        n = _data_fields(counts, last_is_end)
        if n < 2:
            continue
        at = next((i for i, t in enumerate(texts) if counts[i] == n and _names(_split(t, d))), None)
        if at is None:
            continue
        key = (at, -n, order)
        if best is None or key < best[0]:
            best = (key, d)
    if best is not None:
        return best[1], best[0][0]
    # a single column, or no delimiter the lines agree on: the first line is
    # the header, with the delimiter it has most of
    counts = {d: texts[0].count(d) for d in _DELIMITERS}
    return (max(counts, key=counts.get) if max(counts.values()) > 0 else ","), 0


def _sniff(texts: list[str], last_is_end: bool = True) -> tuple[str, int, str, bool]:
    """(delimiter, index of the header, decimal point, has units row) from the non-comment lines of a head."""
    delimiter, at = _layout(texts, last_is_end)
    data = texts[at + 1 : at + 6]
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
    return delimiter, at, decimal, units


def is_comment(line: str, comment: str | None) -> bool:
    """Whether ``line`` is a comment line: it starts with the marker ``comment`` (after blanks)."""
    return comment is not None and line.lstrip().startswith(comment)


_KEY_VALUE = re.compile(r"^([^:=]{1,80}?)\s*[:=]\s*(.*)$")


def preamble_metadata(lines: list[str], delimiter: str, comment: str | None) -> tuple[dict[str, str], list[str]]:
    """The ``key: value`` pairs of the lines before the header, and the lines that are not of that form.

    A line is a pair when it reads ``key: value`` or ``key = value`` (after
    its comment marker), or when it has two non-empty fields (``Sample
    rate;1000 Hz``); a key given twice keeps its first value, the repeats go
    with the other lines.
    """
    pairs: dict[str, str] = {}
    others: list[str] = []
    for line in lines:
        body = line.strip()
        if is_comment(body, comment):
            body = body[len(comment):].strip()
        body = body.rstrip(delimiter + " \t")
        if not body:
            continue
        m = _KEY_VALUE.match(body)
        fields = [f for f in _split(body, delimiter) if f] if not m else []
        key, value = (m.group(1).strip(), m.group(2).strip()) if m else (fields + ["", ""])[:2]
        if (m or len(fields) == 2) and key and key not in pairs:
            pairs[key] = value
        else:
            others.append(body)
    return pairs, others


def _utf16(head: bytes) -> str | None:
    """``"utf-16"`` for a head with a UTF-16 byte-order mark, ``"utf-16-le"``/``"-be"`` for one without whose
    every other byte is zero (ASCII text in UTF-16), else ``None``."""
    if head.startswith((b"\xff\xfe", b"\xfe\xff")):
        return "utf-16"
    even, odd = head[0::2], head[1::2]
    if len(head) >= 8 and b"\x00" in head:
        if odd.count(0) > 0.9 * len(odd) and even.count(0) < 0.1 * len(even):
            return "utf-16-le"
        if even.count(0) > 0.9 * len(even) and odd.count(0) < 0.1 * len(odd):
            return "utf-16-be"
    return None


def _encoding(head: bytes) -> str:
    body = head[3:] if head.startswith(b"\xef\xbb\xbf") else head
    try:
        body.decode("utf-8")
    except UnicodeDecodeError as exc:
        if exc.start < len(body) - 4:  # not just a character cut at the end of the sample
            return "cp1252"
    return "utf8"


@dataclass(eq=False)
class _Layout:
    """How a CSV file is laid out, from its first bytes (see the module docstring)."""

    encoding: str
    delimiter: str
    decimal: str
    units: bool
    names: list[str]
    units_row: list[str]
    header_line: int  # 1-based line number of the header
    header_offset: int  # byte offset of the header
    preamble: list[str] = field(default_factory=list)  # the non-blank lines before the header


def _head_lines(head: bytes, codec: str, complete: bool) -> list[tuple[int, int, str]]:
    """(line number, byte offset, text) of each line of ``head``; a line the sample may cut is left out."""
    newline = b"\n" if b"\n" in head or b"\r" not in head else b"\r"
    pos = 3 if head.startswith(b"\xef\xbb\xbf") else 0
    out = []
    for number, piece in enumerate(head[pos:].split(newline), start=1):
        out.append((number, pos, piece.rstrip(b"\r").decode(codec, errors="replace")))
        pos += len(piece) + 1
    if not complete and len(out) > 1:
        out.pop()
    return out


def _read_layout(path: Path, comment: str | None) -> _Layout:
    """The layout of ``path`` from its first 64 kB.

    Raises
    ------
    InputFileError
        The file cannot be read, is empty, holds a zero byte or only comments.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEAD_BYTES)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    if not head.strip():
        raise InputFileError(f"{path}: empty file, no header row")
    complete = len(head) < _HEAD_BYTES
    wide = _utf16(head)
    if wide is not None:  # sniffed as UTF-8 text; pyarrow decodes the file itself
        head = head.decode(wide, errors="replace").lstrip("\ufeff").encode("utf-8")
    zero = head.find(b"\x00")
    if zero >= 0:
        raise InputFileError(f"{path}: not a text file (a zero byte at byte {zero}); corrupt, or not CSV?")
    encoding = wide or _encoding(head)
    codec = "utf-8" if encoding == "utf8" or wide else encoding
    lines = [ln for ln in _head_lines(head, codec, complete) if ln[2].strip()]
    body = [ln for ln in lines if not is_comment(ln[2], comment)]
    if not body:
        raise InputFileError(f"{path}: no header row, only comment lines ('{comment}')")
    delimiter, at, decimal, units = _sniff([ln[2] for ln in body], complete)
    number, offset, header = body[at]
    return _Layout(
        encoding=encoding,
        delimiter=delimiter,
        decimal=decimal,
        units=units,
        names=_split(header, delimiter),
        units_row=_split(body[at + 1][2], delimiter) if units else [],
        header_line=number,
        header_offset=offset,
        preamble=[ln[2] for ln in lines if ln[0] < number],
    )


def _first_bad_line(path: Path, lay: _Layout, comment: str | None) -> tuple[int, int, bool, str] | None:
    """(line number, fields, whether it is the last line, text) of the first data line of the wrong length."""
    ncols = len(lay.names)
    codec = "utf-8-sig" if lay.encoding == "utf8" else lay.encoding
    with open(path, encoding=codec, errors="replace", newline="") as fh:
        bad = None  # (line number, fields, text) of the first line of the wrong length
        for number, line in enumerate(fh, start=1):
            if bad is not None:
                if line.strip():
                    return bad[0], bad[1], False, bad[2]
                continue
            text = line.rstrip("\r\n")
            if number < lay.header_line or not text.strip() or is_comment(text, comment):
                continue
            n = _fields(text, lay.delimiter)
            if n != ncols:
                bad = (number, n, text)
    return (bad[0], bad[1], True, bad[2]) if bad is not None else None


def _parse(path: Path, lay: _Layout, comment: str | None, *, cut: str | None = None):
    """The Arrow table of the data below the header, and how many comment lines in it were left out.

    pyarrow reads from the header's byte offset (after a preamble) and hands
    the rows whose field count is not the header's to a handler that drops
    comment and blank lines, and the last line ``cut`` short where it is
    given; the other rows stay errors.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    skipped: list[int] = []

    def skip_comments(row) -> str:
        text = row.text.strip()
        if cut is not None and text == cut:
            return "skip"
        if not text or is_comment(text, comment):
            if text:
                skipped.append(1)
            return "skip"
        return "error"

    handle, skip = None, 0
    if lay.header_line > 1 and lay.encoding.startswith("utf-16"):
        skip = lay.header_line - 1  # the header's offset is of the text as UTF-8: count lines instead
    elif lay.header_line > 1:
        handle = pa.OSFile(str(path))
        handle.seek(lay.header_offset)
    try:
        with _undecodable_rows_unreported():
            table = pacsv.read_csv(
                handle if handle is not None else path,
                read_options=pacsv.ReadOptions(skip_rows=skip, skip_rows_after_names=1 if lay.units else 0,
                                               encoding=lay.encoding, block_size=1 << 22),  # fmt: skip
                parse_options=pacsv.ParseOptions(delimiter=lay.delimiter, invalid_row_handler=skip_comments),
                convert_options=pacsv.ConvertOptions(strings_can_be_null=False, decimal_point=lay.decimal),
            )
    finally:
        if handle is not None:
            handle.close()
    if comment is not None and table.num_rows and table.num_columns:
        first = table.column(0)
        if pa.types.is_string(first.type) or pa.types.is_large_string(first.type):
            # comment lines with as many fields as the header: their first field starts with the marker
            import pyarrow.compute as pc

            marked = pc.starts_with(pc.utf8_ltrim_whitespace(first), comment)
            n = pc.sum(marked).as_py() or 0
            if n:
                table = table.filter(pc.invert(marked))
                skipped.extend([1] * n)
    return table, len(skipped)


@contextlib.contextmanager
def _undecodable_rows_unreported() -> Iterator[None]:
    """Keep quiet the ``UnicodeDecodeError`` pyarrow meets decoding an invalid row for its handler.

    pyarrow decodes the row's text before it calls the handler, and prints
    an error it meets there as "Exception ignored"; the row is refused all
    the same, and the error that follows names its line.
    """
    previous = sys.unraisablehook

    def hook(unraisable) -> None:
        if not isinstance(unraisable.exc_value, UnicodeDecodeError):
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        yield
    finally:
        sys.unraisablehook = previous


def _read_arrow(path: Path, lay: _Layout, comment: str | None):
    """:func:`_parse` with pyarrow's errors as one-line :class:`InputFileError`.

    Returns the table, the count of comment lines left out, and the note on
    a last line cut short (a file still being written), read without it, or
    ``None``.
    """
    import pyarrow as pa

    try:
        return (*_parse(path, lay, comment), None)
    except pa.ArrowInvalid as exc:
        msg = str(exc).splitlines()[0]
        if "Empty CSV file" in msg:
            raise InputFileError(f"{path}: empty file, no header row") from None
        if "Expected" in msg and "columns" in msg:
            bad = _first_bad_line(path, lay, comment)
            if bad is not None and bad[2] and bad[1] < len(lay.names):
                line, got, _, text = bad
                note = (f"{path}: line {line}, the last, has {got} field{'s' if got != 1 else ''} of the header's "
                        f"{len(lay.names)}: cut short (a file still being written?); read without it")  # fmt: skip
                return (*_parse(path, lay, comment, cut=text.strip()), note)
            if bad is not None:
                line, got, last, text = bad
                why = "truncated or corrupt file?"
                if not last and got < len(lay.names) and not _NUMBER.match(_split(text, lay.delimiter)[0]):
                    # a short line in the data that does not start with a number: maybe a comment
                    marker = f"the marker '{comment}'" if comment is not None else "a comment marker"
                    why = f"truncated or corrupt file, or a comment line without {marker}?"
                raise InputFileError(
                    f"{path}: line {line} has {got} field{'s' if got != 1 else ''}, the header has "
                    f"{len(lay.names)} ({why})"
                ) from None
        raise InputFileError(f"{path}: not a readable CSV file: {msg}") from None
    except UnicodeDecodeError as exc:
        raise InputFileError(
            f"{path}: not a text file in {lay.encoding} (byte {exc.start} of a block cannot be decoded); corrupt?"
        ) from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc}") from None


def _line_numbers(path: Path, lay: _Layout, comment: str | None) -> Callable[[int], int]:
    """``line_of(row)``: the file line of data row ``row``, for a file with comment lines in its data.

    The lines are counted (one pass over the file) on first use: only an
    error message needs them.
    """
    found: list[np.ndarray] = []

    def line_of(row: int) -> int:
        if not found:
            first = lay.header_line + (2 if lay.units else 1)
            numbers = array("q")
            codec = "utf-8-sig" if lay.encoding == "utf8" else lay.encoding
            with open(path, encoding=codec, errors="replace", newline="") as fh:
                for number, line in enumerate(fh, start=1):
                    if number >= first and line.strip() and not is_comment(line, comment):
                        numbers.append(number)
            found.append(np.frombuffer(numbers, dtype=np.int64))
        numbers = found[0]
        return int(numbers[row]) if 0 <= row < numbers.size else row + 1 + lay.header_line

    return line_of


def read_csv(path: Path, *, comment: str | None = "#") -> Table:
    """Read a delimited text file with a header row into a :class:`Table`.

    Parameters
    ----------
    path : Path
        The file.
    comment : str or None
        The marker that starts a comment line (``#``); ``None``: no comment lines.

    Raises
    ------
    InputFileError
        The file is empty, has no data rows, has rows of the wrong length
        (truncated or corrupt), or cannot be parsed.
    """
    lay = _read_layout(path, comment)
    table, comments, cut = _read_arrow(path, lay, comment)
    if table.num_rows == 0:
        raise InputFileError(f"{path}: no data rows below the {'units row' if lay.units else 'header'}")
    out = Table(columns={}, source=str(path), row_offset=lay.header_line + (1 if lay.units else 0))
    out.details = {"delimiter": lay.delimiter, "decimal": lay.decimal, "units_row": lay.units,
                   "encoding": lay.encoding, "comment": comment}  # fmt: skip
    if lay.preamble:
        pairs, others = preamble_metadata(lay.preamble, lay.delimiter, comment)
        out.details.update(header_line=lay.header_line, preamble=lay.preamble, metadata=pairs, notes=others)
    if cut is not None:
        out.details["cut"] = cut
    if comments:
        out.details["comment_lines"] = comments
        out.line_of = _line_numbers(path, lay, comment)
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
        if lay.units and i < len(lay.units_row) and lay.units_row[i]:
            out.units[clean] = lay.units_row[i]
    return out


def open_csv(path: Path, options: ReadOptions, *, notes: list[str]) -> TableSource:
    """The :class:`~epslog.io.source.TableSource` of a CSV file (its format entry's opener)."""
    from .source import TableSource

    table = read_csv(path, comment=options.comment)
    if table.details.get("cut"):
        notes.append(table.details["cut"])
    return TableSource.of(table, options, fmt="csv", notes=notes)


def describe_csv(details: dict) -> str:
    """``CSV (';' delimited, decimal ',', units row, utf8), 3001 rows``, from the source's details.

    A preamble and comment lines in the data are counted:
    ``CSV (',' delimited, decimal '.', utf8, header on line 7, 2 comment lines), 3001 rows``.
    """
    d = details
    delim = {"\t": "tab", ";": "';'", ",": "','"}.get(d.get("delimiter"), repr(d.get("delimiter")))
    extra = ", units row" if d.get("units_row") else ""
    extra += f", {d.get('encoding')}"
    if d.get("header_line", 1) > 1:
        extra += f", header on line {d['header_line']}"
    if d.get("comment_lines"):
        n = d["comment_lines"]
        extra += f", {n} comment line{'s' if n != 1 else ''} in the data"
    return f"CSV ({delim} delimited, decimal '{d.get('decimal')}'{extra}), {d.get('rows')} rows"
