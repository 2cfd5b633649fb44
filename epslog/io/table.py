"""The raw columns a table reader (CSV, Parquet) returns, before the time base is checked."""

from __future__ import annotations

import re
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import DataError, UnitError
from ..units import parse_unit
from .arrow import arrow_to_numpy

_BRACKETED = re.compile(r"\s*(.*?)\s*[\[(]\s*([^\])]*?)\s*[\])]\s*")
_SLASHED = re.compile(r"\s*([^/]*?)\s*/\s*([^/\s]+)\s*")


def header_unit(name: str) -> tuple[str, str | None]:
    """A column header's name and the unit written in it: ``('time', 's')`` of ``'time [s]'``, ``'time (s)'``
    and ``'time/s'``; ``(name, None)`` where it holds none.

    A unit after a slash counts only where it is one epslog knows (``rack_force/kN``, not ``a/b``), since a
    slash is also a separator within names.
    """
    m = _BRACKETED.fullmatch(name)
    if m and m.group(1):
        return m.group(1), m.group(2) or None
    m = _SLASHED.fullmatch(name)
    if m and m.group(1):
        try:
            parse_unit(m.group(2))
        except UnitError:
            return name.strip(), None
        return m.group(1), m.group(2)
    return name.strip(), None


#: Names a time column goes by (compared without case, unit and punctuation).
TIME_NAMES = ("time", "t", "timestamp", "times", "zeit", "sec", "seconds", "secs", "elapsed", "elapsed_time",
              "time_s", "timestamps", "stamp", "ts", "abs_time", "rel_time")  # fmt: skip


def timelike(name: str) -> bool:
    """Whether a column's name is one a time goes by (:data:`TIME_NAMES`, ``..._time``, ``time_...``, any unit)."""
    bare = re.sub(r"[^a-z0-9]+", "_", header_unit(name)[0].lower()).strip("_")
    return bare in TIME_NAMES or bare.endswith(("_time", "_t", "_sec", "zeit")) or bare.startswith("time_")


@dataclass(eq=False)
class Table:
    """Columns of one file, all of one length.

    Attributes
    ----------
    columns : dict of str to ndarray or Arrow array
        The file's columns under their names in the file: float64 arrays, or
        Arrow (chunked) arrays that :meth:`float_column` converts on first use
        (so that a text column nobody asks for costs nothing).
    source : str
        The file's path.
    row_offset : int
        Line number of the first data row in the file, minus one (for CSV,
        where error messages give lines as well as rows); 0 where lines mean
        nothing.
    units : dict of str to str
        Units stored in the file (a CSV units row, Parquet field metadata).
    details : dict
        How the file was read (CSV dialect, ...), JSON-serialisable.
    rows : int or None
        Number of rows, where the reader knows it without reading a column.
    line_of : callable or None
        ``line_of(row)``: the file line of data row ``row`` (0-based), where
        ``row_offset`` alone does not give it (comment lines in a CSV file's
        data).
    """

    columns: dict[str, Any]
    source: str
    row_offset: int = 0
    units: dict[str, str] = field(default_factory=dict)
    details: dict = field(default_factory=dict)
    rows: int | None = None
    line_of: Callable[[int], int] | None = field(default=None, repr=False)

    def where(self, row: int) -> str:
        """``row N`` (1-based data row) and, for text files, the file line."""
        if self.line_of is not None:
            return f"row {row + 1} (line {self.line_of(row)})"
        if self.row_offset:
            return f"row {row + 1} (line {row + 1 + self.row_offset})"
        return f"row {row + 1}"

    @property
    def num_rows(self) -> int:
        """Number of data rows."""
        if self.rows is not None:
            return self.rows
        for col in self.columns.values():
            return len(col)
        return 0

    def float_column(self, name: str) -> np.ndarray:
        """Column ``name`` as float64 (nulls are NaN).

        Raises
        ------
        DataError
            A value is not a number (the message names the column and row).
        """
        from .arrow import column_to_float

        col = self.columns[name]
        if not isinstance(col, np.ndarray):
            col = column_to_float(col, name=name, source=self.source, where=self.where)
            self.columns[name] = col
        return col

    def is_numeric(self, name: str) -> bool:
        """Whether column ``name`` holds numbers (or can be converted without error)."""
        col = self.columns[name]
        if isinstance(col, np.ndarray):
            return True
        import pyarrow as pa

        typ = col.type
        if pa.types.is_floating(typ) or pa.types.is_integer(typ) or pa.types.is_boolean(typ) or pa.types.is_null(typ):
            return True
        if pa.types.is_string(typ) or pa.types.is_large_string(typ):
            try:
                self.float_column(name)
            except DataError:
                return False
            return True
        return False

    def datetime_ns(self, name: str) -> np.ndarray | None:
        """Column ``name`` as int64 nanoseconds if it holds date-times (or times of day), else ``None``.

        Arrow timestamp, date and time-of-day columns convert directly; a text
        column converts if every value is an ISO 8601 date-time (a decimal
        comma before the fraction of a second is accepted).

        Raises
        ------
        DataError
            A date-time column has an empty value.
        """
        import pyarrow as pa

        col = self.columns[name]
        if isinstance(col, np.ndarray):
            return None
        typ = col.type
        if pa.types.is_floating(typ) or pa.types.is_integer(typ):
            return None  # numbers, not date-times (and no pyarrow.compute import for them)
        import pyarrow.compute as pc

        if pa.types.is_timestamp(typ):
            ns = col.cast(pa.timestamp("ns", typ.tz))  # stored as UTC when a time zone is given
        elif pa.types.is_date(typ):
            ns = col.cast(pa.timestamp("ns"))
        elif pa.types.is_time(typ):
            ns = col.cast(pa.time64("ns"))
        elif pa.types.is_string(typ) or pa.types.is_large_string(typ):
            text = pc.utf8_trim_whitespace(col)
            sample = text.slice(0, 1).to_pylist()
            if not sample or not sample[0] or not any(c in sample[0] for c in "-:"):
                return None
            if self.details.get("decimal") == ",":
                text = pc.replace_substring_regex(text, r"(\d{2}:\d{2}:\d{2}),(\d)", r"\1.\2")
            for typ in (pa.timestamp("ns"), pa.timestamp("ns", "UTC")):
                try:
                    ns = pc.cast(text, typ)
                    break
                except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
                    continue
            else:
                return None
        else:
            return None
        if ns.null_count:
            mask = ns.is_null()
            row = int(np.flatnonzero(np.asarray(arrow_to_numpy(mask)))[0])
            raise DataError(f"{self.source}: column '{name}', {self.where(row)}: missing date-time")
        return np.ascontiguousarray(arrow_to_numpy(ns.cast(pa.int64())), dtype=np.int64)
