"""What every format reader offers :func:`epslog.io.read_log`: named signals on clocks.

A *source* is an opened log file.  It lists its signals (:meth:`names`),
finds the one a canonical channel has under its own name (:meth:`lookup`)
and returns the requested ones as :class:`Signal` objects: values as stored,
on the :class:`~epslog.align.Clock` of their table, topic or data group, with
the unit the file states.  Unit conversion and alignment happen in
:func:`epslog.io.read_log`.  For ``epslog info`` a source also describes
itself: its signals group by group (:meth:`Source.groups`) and where its
time comes from (:meth:`Source.time_channel`).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..align.series import Clock
from ..errors import ChannelError, UnitError, did_you_mean
from ..log import CANONICAL
from ..mapping import ChannelSource
from ..units import is_blank, to_si, unit_for_channel
from .table import Table

if TYPE_CHECKING:
    from .info import GroupInfo
    from .options import ReadOptions


@dataclass(eq=False)
class Signal:
    """One signal of a file as stored.

    Attributes
    ----------
    name : str
        The file's name for it (column, MDF channel, MCAP message path).
    values : ndarray, shape (n,)
        float64 as stored (after the file's own conversion, for MDF).
    clock : Clock
        Its sample times [s].
    unit : str or None
        The unit the file states for it.
    label : str
        How messages name it: ``"column 'SWA_Speed'"``.
    """

    name: str
    values: np.ndarray
    clock: Clock
    unit: str | None
    label: str


class Source(ABC):
    """Base of the format readers' sources (see the module docstring).

    Attributes
    ----------
    path : Path
        The file.
    format : str
        The name of its format entry (:data:`epslog.io.registry.FORMATS`).
    """

    path: Path
    format: str = ""

    @abstractmethod
    def names(self) -> list[str]:
        """Every signal of the file that :meth:`signals` can return."""

    def lookup(self, channel: str) -> str | None:
        """The file's name of the canonical ``channel`` when no mapping names it, or ``None``."""
        return channel if channel in self.names() else None

    @abstractmethod
    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        """The signals ``names``, in order.

        ``context`` gives, per name, why it is asked for (``"the source of
        'wheel_velocity' in map.toml"``), for the error message when it is
        missing.
        """

    def extras(self, wanted: Sequence[str]) -> list[str]:
        """The signals besides ``wanted`` that a read without a mapping or a channel selection keeps.

        None by default; a table keeps its other numeric columns.
        """
        return []

    @abstractmethod
    def groups(self, gap_factor: float) -> list[GroupInfo]:
        """The file's signals by group (table, topic, data group), with their clocks, for ``epslog info``.

        ``gap_factor`` is the step, in median sample periods, that counts as a gap.
        """

    @abstractmethod
    def time_channel(self) -> tuple[str, str | None]:
        """Where the canonical ``time`` comes from (``"column 'Zeit'"``) and the unit it is read in."""

    def details(self) -> dict:
        """How the file was read, JSON-serialisable (dialect, encodings, time origin, ...)."""
        return {}

    def close(self) -> None:
        """Release the file."""


def missing(
    path: Path, what: str, name: str, candidates: Iterable[str], context: dict[str, str] | None
) -> ChannelError:
    """A :class:`ChannelError` for a missing signal: names the nearest ones."""
    why = f" ({context[name]})" if context and name in context else ""
    return ChannelError(f"{path}: no {what} '{name}'{why}{did_you_mean(name, candidates)}")


class TableSource(Source):
    """A CSV or Parquet table: every column on the one time column.

    Parameters
    ----------
    table : Table
        The columns read.
    fmt : str
        ``"csv"`` or ``"parquet"``.
    time : ChannelSource, optional
        The mapping's ``time`` entry: column, unit, scale and offset; the
        column ``time`` in seconds (or in the unit the file states) by default.
    map_path : str, optional
        The mapping file, for messages.
    """

    def __init__(self, table: Table, *, fmt: str, time: ChannelSource | None = None, map_path: str | None = None):
        self.table = table
        self.path = Path(table.source)
        self.format = fmt
        self.time_origin_ns: int | None = None
        name = time.source if time is not None else "time"
        if name not in table.columns:
            if time is None:
                raise ChannelError(f"{table.source}: missing time column 'time'{did_you_mean('time', table.columns)}")
            raise ChannelError(
                f"{table.source}: no time column '{name}' (the source of 'time' in {map_path or 'the mapping'})"
                f"{did_you_mean(name, table.columns)}"
            )
        self.time_column = name
        where = f"{table.source}, column '{name}' (time)"
        ns = table.datetime_ns(name)
        if ns is not None:
            if time is not None and (time.unit is not None or time.scale != 1.0 or time.offset != 0.0):
                raise UnitError(f"{where}: the column holds date-times; a unit, scale or offset does not apply to it")
            self.time_origin_ns = int(ns[0])
            seconds = (ns - ns[0]).astype(np.float64) / 1e9
            self.time_unit = "date-time"
        else:
            raw = table.float_column(name)
            text = time.unit if time is not None and time.unit else table.units.get(name)
            unit = unit_for_channel(text if not is_blank(text) else "s", "time", where=where)
            seconds = to_si(raw, unit, scale=time.scale if time else 1.0, offset=time.offset if time else 0.0)
            self.time_unit = unit.name
        self.clock = Clock(time=seconds, label=f"column '{name}'", where=table.where)

    def names(self) -> list[str]:
        return [n for n in self.table.columns if n != self.time_column]

    def lookup(self, channel: str) -> str | None:
        return channel if channel in self.table.columns and channel != self.time_column else None

    @classmethod
    def of(cls, table: Table, options: ReadOptions, *, fmt: str) -> TableSource:
        """The source of ``table`` read with ``options`` (its ``mapping`` a parsed ChannelMap or ``None``)."""
        cmap = options.mapping
        time = cmap.get("time") if cmap is not None else None
        return cls(table, fmt=fmt, time=time, map_path=cmap.path if cmap is not None else None)

    def is_numeric(self, name: str) -> bool:
        """Whether column ``name`` holds numbers."""
        return self.table.is_numeric(name)

    def extras(self, wanted: Sequence[str]) -> list[str]:
        return [n for n in self.names() if n not in CANONICAL and n not in wanted and self.is_numeric(n)]

    def time_channel(self) -> tuple[str, str | None]:
        return f"column '{self.time_column}'", self.time_unit

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        import pyarrow as pa

        from .info import FieldInfo, GroupInfo, clock_info

        table = self.table
        fields = []
        for name, col in table.columns.items():
            if isinstance(col, np.ndarray):
                typ, numeric = "double", True
            else:
                typ = str(col.type)
                numeric = name != self.time_column and self.is_numeric(name)
                if pa.types.is_timestamp(col.type):
                    typ = "date-time"
            unit = self.time_unit if name == self.time_column else table.units.get(name)
            fields.append(FieldInfo(name=name, unit=unit, type=typ, numeric=numeric))
        return [GroupInfo(name="table", kind="table", description=f"time column '{self.time_column}'",
                          clock=clock_info(self.clock, gap_factor=gap_factor), fields=fields)]  # fmt: skip

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        out = []
        for name in names:
            if name not in self.table.columns or name == self.time_column:
                raise missing(self.path, "column", name, self.names(), context)
            values = self.table.float_column(name)
            out.append(Signal(name, values, self.clock, self.table.units.get(name), f"column '{name}'"))
        return out

    def details(self) -> dict:
        d = {"rows": self.table.num_rows, "time_column": self.time_column, "time_unit": self.time_unit}
        d.update(self.table.details)
        if self.table.units:
            d["units"] = dict(self.table.units)
        return d
