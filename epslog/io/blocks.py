"""A log file read a block of rows at a time, each block read as the whole file would be.

A format whose files come in pieces (a Parquet file's row groups) may
declare a block reader in its registry entry
(:attr:`~epslog.io.registry.Format.block_reader`):
``open_blocks(path, options, *, min_rows, block, channels)`` returns a
:class:`BlockReader`, or ``None`` where the file is better read whole (it is
short, or one piece).  :func:`open_blocks` picks it by the file's format.
The validation of a long log then holds about one block of it in memory.

A block must give what reading the whole file gives for its rows; where it
cannot (empty or non-finite cells, which the whole-file reader reads around
or fills over the whole column; a note the reader would give, such as a
mapping unit over the file's own), the reader raises :class:`ReadWhole` and
the caller reads the file whole.  The table formats share
:class:`TableBlocks`: the first block goes through
:func:`~epslog.io.read.log_from_source` with every check of a whole read,
and the blocks after it through the conversions it found.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import EpslogWarning
from ..log import REQUIRED, Log
from ..units import UNITS as UNIT_TABLE
from ..units import Unit, to_si

if TYPE_CHECKING:
    from .options import ReadOptions
    from .table import Table


class ReadWhole(Exception):
    """This file, with these options, is to be read whole (the message says why)."""


class BlockReader:
    """A log file read in blocks of rows (see the module docstring).

    Attributes
    ----------
    path : Path
        The file.
    n : int
        Its rows.
    units : int
        Its natural pieces (row groups), which :meth:`unit` reads one at a time.
    """

    path: Path
    n: int
    units: int

    def time_blocks(self) -> Iterator[np.ndarray]:
        """The time column [s], block by block (read anew at each call)."""
        raise NotImplementedError

    def blocks(self) -> Iterator[Log]:
        """The log's blocks in order, each with the canonical channels in SI units (read anew at each call).

        Raises
        ------
        ReadWhole
            A block that the whole-file read would treat otherwise.
        """
        raise NotImplementedError

    def unit(self, i: int) -> Log:
        """The ``i``-th natural piece of the log, as :meth:`blocks` gives its rows."""
        raise NotImplementedError

    def rows(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The rows ``a:b`` of the time [s] and the three signals the estimators take."""
        raise NotImplementedError


@dataclass(frozen=True)
class Conversion:
    """How one canonical channel of a block is made of its column: ``to_si(column * scale + offset, unit)``."""

    channel: str
    column: str
    unit: Unit
    scale: float
    offset: float


class TableBlocks(BlockReader):
    """The blocks of a table file (CSV, Parquet), each a :class:`~epslog.io.table.Table` of its rows.

    Parameters
    ----------
    path : Path
        The file.
    n : int
        Its rows.
    pieces : sequence of int
        The rows of each natural piece, in order.
    batches : callable
        ``batches(columns, pieces)``: the tables of the consecutive blocks of
        the pieces ``pieces`` (all by default), of the columns ``columns``
        (all by default).
    fmt : str
        The name of its format entry.
    time_column : str
        The file's time column.
    options : ReadOptions
        How the file is read (its mapping parsed).
    channels : sequence of str
        The optional canonical channels to read besides the required ones.
    """

    def __init__(self, *, path: Path, n: int, pieces: Sequence[int], batches: Callable[..., Iterator[Table]],
                 fmt: str, time_column: str, options: ReadOptions, channels: Sequence[str]):  # fmt: skip
        self.path, self.n, self.units = Path(path), int(n), len(pieces)
        self.fmt = fmt
        self.pieces = [int(p) for p in pieces]
        self.batches = batches
        self.time_column = time_column
        self.options = options
        self.channels = tuple(channels)
        self.plan: list[Conversion] | None = None

    def _source(self, table: Table, notes: list[str]):
        from .source import TableSource

        return TableSource.of(table, self.options, fmt=self.fmt, notes=notes)

    def time_blocks(self) -> Iterator[np.ndarray]:
        for table in self.batches([self.time_column], None):
            yield self._source(table, []).clock.time

    def blocks(self, pieces: Sequence[int] | None = None) -> Iterator[Log]:
        for table in self.batches(None, pieces):
            yield self._block(table)

    def unit(self, i: int) -> Log:
        parts = list(self.blocks([i]))
        if len(parts) == 1:
            return parts[0]
        return Log(time=np.concatenate([p.time for p in parts]), source=str(self.path),
                   channels={k: np.concatenate([p.channels[k] for p in parts]) for k in parts[0].channels})  # fmt: skip

    def rows(self, a: int, b: int):
        starts = np.cumsum([0, *self.pieces])
        first = int(np.searchsorted(starts, a, "right")) - 1
        last = int(np.searchsorted(starts, b, "left"))
        parts = [self.unit(i) for i in range(first, last)]
        lo = a - int(starts[first])
        hi = lo + b - a
        log = parts[0] if len(parts) == 1 else Log(
            time=np.concatenate([p.time for p in parts]), source=str(self.path),
            channels={k: np.concatenate([p.channels[k] for p in parts]) for k in parts[0].channels})  # fmt: skip
        return tuple(np.ascontiguousarray(x[lo:hi], dtype=np.float64) for x in
                     (log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"]))  # fmt: skip

    def _block(self, table: Table) -> Log:
        for col in table.columns.values():
            if getattr(col, "null_count", 0):
                raise ReadWhole("empty cells")
        notes: list[str] = []
        src = self._source(table, notes)
        if self.plan is None:
            return self._first(src, table, notes)
        return self._converted(src, table)

    def _first(self, src, table: Table, notes: list[str]) -> Log:
        """The first block, read as the whole file is (every check, every note), and the conversions it used."""
        from .read import log_from_source

        for name in src.names():
            values = table.float_column(name) if src.is_numeric(name) else None
            if values is not None and not np.isfinite(values).all():
                raise ReadWhole("non-finite values")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", EpslogWarning)
            log = log_from_source(src, self.options, notes=notes, channels=self.channels)
        if notes or len(log) != table.num_rows:
            raise ReadWhole("; ".join(notes) or "rows dropped")
        self.plan = [_conversion(name, info) for name, info in log.metadata["channels"].items()]
        return log

    def _converted(self, src, table: Table) -> Log:
        channels = {}
        for c in self.plan:
            values = to_si(table.float_column(c.column), c.unit, scale=c.scale, offset=c.offset)
            if not np.isfinite(values).all():
                raise ReadWhole("non-finite values")
            channels[c.channel] = values
        return Log(time=src.clock.time, channels=channels, source=str(self.path))


def _conversion(channel: str, info: dict) -> Conversion:
    """The :class:`Conversion` of a channel from what :func:`~epslog.io.read.log_from_source` recorded of it."""
    return Conversion(channel=channel, column=info["name"], unit=UNIT_TABLE[info["unit"]], scale=float(info["scale"]),
                      offset=float(info["offset"]))  # fmt: skip


def open_blocks(path: str | Path, options: ReadOptions | None = None, *, min_rows: int, block: int,
                channels: Sequence[str]) -> BlockReader | None:  # fmt: skip
    """The :class:`BlockReader` of ``path``, or ``None`` where it is to be read whole.

    Whole: a format without a block reader, a file of fewer than
    ``min_rows`` rows (or one piece), or options that change the time base
    or the values over the whole log (``rate``, ``sort``, ``fill``, a
    channel's ``delay``, whose samples are interpolated onto the others'
    time stamps across the file's pieces).  The
    blocks are of at most ``block`` rows; ``channels``: the optional
    canonical channels to read besides the required ones.
    """
    from dataclasses import replace

    from .mapping import as_mapping
    from .options import read_options
    from .read import format_of

    options = read_options(options, {}, caller="open_blocks")
    options = replace(options, mapping=as_mapping(options.mapping))
    if options.rate is not None or options.sort or options.fill is not None:
        return None
    if options.delays or (options.mapping is not None and options.mapping.delays()):
        return None
    path = Path(path)
    fmt = format_of(path)
    if fmt.block_reader is None:
        return None
    fmt.check_options(path, options, options.mapping)
    wanted = tuple(c for c in channels if c not in REQUIRED)
    return fmt.open_blocks(path, options, min_rows=min_rows, block=block, channels=wanted)
