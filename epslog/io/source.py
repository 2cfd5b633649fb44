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

from ..align.series import DEFAULT_GAP_FACTOR, Clock
from ..errors import ChannelError, EpslogError, UnitError, did_you_mean
from ..log import CANONICAL, REQUIRED
from ..units import is_blank, to_si, unit_for_channel
from .mapping import ChannelSource
from .sparse import Sparsity, sparsity, table_period
from .table import Table, header_unit, timelike

if TYPE_CHECKING:
    from .described import GroupInfo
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
    #: The table column the time is read from; ``None`` for a format that times its samples itself.
    time_column: str | None = None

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

    def close(self) -> None:  # noqa: B027  (most sources hold nothing to release; those that do override it)
        """Release the file."""

    def __enter__(self) -> Source:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class TopicSource(Source):
    """A source of topics (MCAP files, ROS bags): one clock per topic, every clock on one origin.

    Subclasses keep ``self._clocks`` (a dict), ``self.origin_ns`` (``None``
    until the first clock is made) and ``self.time_source``, and say how a
    topic is timed (:meth:`_time_ns`) and where the file's own clock starts
    (:meth:`file_origin_ns`).
    """

    _clocks: dict[str, Clock]
    origin_ns: int | None

    @abstractmethod
    def _time_ns(self, topic: str) -> tuple[np.ndarray, str]:
        """The time of each message of ``topic`` [ns] and how it was taken (``"log time"``)."""

    @abstractmethod
    def file_origin_ns(self) -> int | None:
        """The start of the file's own clock [ns] where the time source is that clock, else ``None``."""

    @abstractmethod
    def numeric_fields(self, topic: str) -> list[str]:
        """The field paths of ``topic`` that hold one number per message (decodes it)."""

    @abstractmethod
    def _split(self, name: str, context: dict[str, str] | None = None) -> tuple[str, str]:
        """``(topic, field path)`` of a signal name ``/topic.field``."""

    def lookup(self, channel: str) -> str | None:
        """The signal named like ``channel``: a field of that name, or the one number of a topic of that name.

        Raises
        ------
        ChannelError
            More than one signal could be it.
        """
        cands = [n for n in self.names() if self._split(n)[1].split(".")[-1] == channel]
        for topic in self.topics:
            if topic.rstrip("/").rsplit("/", 1)[-1] == channel:
                numeric = [f"{topic}.{p}" for p in self.numeric_fields(topic)]
                if len(numeric) == 1 and numeric[0] not in cands:
                    cands.append(numeric[0])
        if len(cands) > 1:
            raise ChannelError(
                f"{self.path}: channel '{channel}' could be any of {', '.join(cands)}; name one with --map"
            )
        return cands[0] if cands else None

    def clocks(self, topics: Sequence[str], *, errors: dict[str, str] | None = None) -> dict[str, Clock]:
        """The clock of each of ``topics`` (decoded, with messages), on one origin.

        The file's own times (log, publish, receive) count from the file's
        first message, whichever topics are read, so that two reads of one
        file agree; header stamps (another clock) count from the first stamp
        read.  With ``errors``, a topic whose time cannot be taken (no header
        stamp, ...) is left out and its message stored there instead of
        raising.
        """
        times = {}
        for topic in topics:
            if topic in self._clocks:
                continue
            try:
                times[topic] = self._time_ns(topic)
            except EpslogError as exc:
                if errors is None:
                    raise
                errors[topic] = str(exc)
        if self.origin_ns is None and times:
            own = self.file_origin_ns()
            self.origin_ns = int(own) if own is not None else min(int(ns.min()) for ns, _ in times.values() if ns.size)
        for topic, (ns, what) in times.items():
            self._clocks[topic] = Clock(time=(ns - self.origin_ns).astype(np.float64) / 1e9,
                                        label=f"topic '{topic}' ({what})",
                                        where=lambda i, t=topic: f"message {i + 1} of topic '{t}'")  # fmt: skip
        return {t: self._clocks[t] for t in topics if t in self._clocks}


def missing(
    path: Path, what: str, name: str, candidates: Iterable[str], context: dict[str, str] | None
) -> ChannelError:
    """A :class:`ChannelError` for a missing signal: names the nearest ones."""
    why = f" ({context[name]})" if context and name in context else ""
    return ChannelError(f"{path}: no {what} '{name}'{why}{did_you_mean(name, candidates)}")


class NoTimeColumn(ChannelError):
    """A table (CSV, Parquet) has no column of the time name; ``table`` and ``format``: what was read, for ``info``."""

    def __init__(self, message: str, *, table: Table, fmt: str) -> None:
        super().__init__(message)
        self.table = table
        self.format = fmt


def _header_units(table: Table) -> dict[str, str]:
    """The columns whose header holds a unit (``name [unit]``, ``name (unit)``, ``name/unit``), by bare name.

    Their units go into ``table.units`` where the file gives none otherwise
    (a units row); a bare name two headers share, or that is itself a
    column, is left to the mapping.
    """
    bare: dict[str, list[str]] = {}
    for column in table.columns:
        name, unit = header_unit(column)
        if unit is not None:
            bare.setdefault(name, []).append(column)
            table.units.setdefault(column, unit)
    return {name: cols[0] for name, cols in bare.items() if len(cols) == 1 and name not in table.columns}


class TableSource(Source):
    """A CSV or Parquet table: every column on the one time column.

    A column with empty (or NaN, or infinite) cells on a regular pattern, a
    slower channel merged into the table, is read on its finite samples, on
    a clock of its own, and so is an optional channel whose empty cells leave
    only short gaps (see :mod:`epslog.io.sparse`); a note says so.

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
    required : collection of str, optional
        The file's names of the required channels (their empty cells become
        a clock of their own only on a regular pattern); the canonical names
        by default.
    gap_factor : float, optional
        A step longer than this many median periods is a gap
        (:data:`epslog.align.DEFAULT_GAP_FACTOR` by default).
    notes : list of str, optional
        Where the notes about columns read on their own clocks go.
    """

    def __init__(self, table: Table, *, fmt: str, time: ChannelSource | None = None, map_path: str | None = None,
                 required: Iterable[str] = REQUIRED, gap_factor: float | None = None,
                 notes: list[str] | None = None):  # fmt: skip
        self.table = table
        self.required = frozenset(required)
        self.gap_factor = DEFAULT_GAP_FACTOR if gap_factor is None else gap_factor
        self.notes = notes if notes is not None else []
        self._sparse: dict[str, tuple[Sparsity, np.ndarray] | None] = {}
        self._clocks: dict[bytes, Clock] = {}
        self._period: list[float | None] = []  # the table's median period, once asked for
        self.path = Path(table.source)
        self.format = fmt
        self.time_origin_ns: int | None = None
        self._bare = _header_units(table)
        name = time.source if time is not None else self._bare.get("time", "time")
        if name not in table.columns:
            if time is None:
                raise NoTimeColumn(f"{table.source}: missing time column 'time'"
                                   f"{did_you_mean('time', [c for c in table.columns if timelike(c)])}",
                                   table=table, fmt=fmt)  # fmt: skip
            raise NoTimeColumn(
                f"{table.source}: no time column '{name}' (the source of 'time' in {map_path or 'the mapping'})"
                f"{did_you_mean(name, table.columns)}", table=table, fmt=fmt,
            )  # fmt: skip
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
        """The column of ``channel``: of its name, or of its name with a unit (``wheel_velocity [deg/s]``)."""
        name = channel if channel in self.table.columns else self._bare.get(channel)
        return name if name is not None and name != self.time_column else None

    @classmethod
    def of(cls, table: Table, options: ReadOptions, *, fmt: str, notes: list[str] | None = None) -> TableSource:
        """The source of ``table`` read with ``options`` (its ``mapping`` a parsed ChannelMap or ``None``)."""
        cmap = options.mapping
        time = cmap.get("time") if cmap is not None else None
        required: Iterable[str] = REQUIRED
        if cmap is not None:
            required = [e.source for e in (cmap.get(name) for name in REQUIRED) if e is not None]
        return cls(table, fmt=fmt, time=time, map_path=cmap.path if cmap is not None else None, required=required,
                   gap_factor=options.gap_factor, notes=notes)  # fmt: skip

    def sparsity(self, name: str) -> tuple[Sparsity, np.ndarray] | None:
        """How column ``name`` is empty, and the rows of its finite cells (``None``: every cell is finite)."""
        if name not in self._sparse:
            if not self._period:
                self._period.append(table_period(self.clock.time))
            self._sparse[name] = sparsity(self.clock.time, self.table.float_column(name), period=self._period[0],
                                          gap_factor=self.gap_factor, required=name in self.required)  # fmt: skip
        return self._sparse[name]

    def _own_clock(self, name: str, rows: np.ndarray, how: Sparsity) -> Clock:
        """The clock of the finite samples ``rows`` of column ``name`` (shared by columns with the same rows)."""
        key = rows.tobytes()
        clock = self._clocks.get(key)
        if clock is None:
            where = self.table.where
            clock = Clock(time=self.clock.time[rows], label=f"the finite samples of column '{name}'",
                          where=lambda i: where(int(rows[i])))  # fmt: skip
            self._clocks[key] = clock
        message = f"{self.path}: column '{name}': {how.describe()}"
        if message not in self.notes:
            self.notes.append(message)
        return clock

    def is_numeric(self, name: str) -> bool:
        """Whether column ``name`` holds numbers."""
        return self.table.is_numeric(name)

    def extras(self, wanted: Sequence[str]) -> list[str]:
        return [n for n in self.names() if n not in CANONICAL and n not in wanted and self.is_numeric(n)]

    def time_channel(self) -> tuple[str, str | None]:
        return f"column '{self.time_column}'", self.time_unit

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        import pyarrow as pa

        from .described import FieldInfo, GroupInfo, clock_info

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
            sparse = self.sparsity(name) if numeric else None
            fields.append(FieldInfo(name=name, unit=unit, type=typ, numeric=numeric,
                                    empty=sparse[0].empty if sparse else (0 if numeric else None),
                                    note=sparse[0].describe() if sparse else ""))  # fmt: skip
        return [GroupInfo(name="table", kind="table", description=f"time column '{self.time_column}'",
                          clock=clock_info(self.clock, gap_factor=gap_factor), fields=fields)]  # fmt: skip

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        out = []
        for name in names:
            if name not in self.table.columns or name == self.time_column:
                raise missing(self.path, "column", name, self.names(), context)
            values, clock = self.table.float_column(name), self.clock
            sparse = self.sparsity(name)
            if sparse is not None and sparse[0].own_clock:
                how, rows = sparse
                values, clock = values[rows], self._own_clock(name, rows, how)
            out.append(Signal(name, values, clock, self.table.units.get(name), f"column '{name}'"))
        return out

    def details(self) -> dict:
        d = {"rows": self.table.num_rows, "time_column": self.time_column, "time_unit": self.time_unit}
        if self.time_origin_ns is not None:  # date-times: the instant of time 0, the first row's
            d["time_origin_ns"] = self.time_origin_ns
        d.update(self.table.details)
        if self.table.units:
            d["units"] = dict(self.table.units)
        empty = {name: s[0] for name, s in self._sparse.items() if s is not None}
        if empty:
            d["empty_cells"] = {name: {"empty": s.empty, "pattern": s.pattern, "own_clock": s.own_clock,
                                       "rate_hz": s.rate_hz} for name, s in empty.items()}  # fmt: skip
        return d
