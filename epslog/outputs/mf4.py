"""Writing the estimates as an ASAM MDF 4 file (asammdf), block by block: one data group, a channel per column.

The file is what asammdf's GUI and other MDF tools open: one data group
whose master channel ``time`` [s] is the log's time as read (not shifted to
start at 0), a float64 channel per estimate (and per log channel copied
beside them) with its unit and a comment saying what it is, and the
header's start time the instant of the log's time 0 where the log has one
(a wall-clock origin, to the microsecond the MDF header keeps), else
1970-01-01.  epslog's MF4 reader reads it back as a log.

The first block is the data group's first samples (``MDF.append``), each
further one is appended to it (``MDF.extend``): asammdf keeps the samples
in a temporary file beside the output, not in memory, and copies them into
the output when it is saved, so a long log costs the disk twice its
estimates for the time of the write, and memory one block.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterable, Iterator, Mapping, Sequence
from datetime import UTC, datetime, timedelta
from pathlib import Path
from typing import TYPE_CHECKING
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from ..files import atomic_path

if TYPE_CHECKING:
    from .formats import OutputColumn

#: The MDF version written: 4.10, what every MDF 4 tool reads.
MDF_VERSION = "4.10"


class Mf4Writer:
    """An open MF4 output: :meth:`write` appends rows to its one data group (see :func:`open_mf4`)."""

    def __init__(self, mdf, columns: Sequence[OutputColumn]):
        self._mdf = mdf
        self._columns = [c for c in columns if c.name != "time"]
        self.names = tuple(c.name for c in columns)
        self.rows = 0
        self._group: int | None = None

    def write(self, block: Mapping[str, np.ndarray]) -> None:
        """Append rows: float64 arrays of one length under every column's name, ``time`` [s] among them."""
        from asammdf import Signal

        if set(block) != set(self.names):
            raise ValueError(f"columns {sorted(block)} do not match the file's {sorted(self.names)}")
        time = np.ascontiguousarray(block["time"], dtype=np.float64)
        values = [np.ascontiguousarray(block[c.name], dtype=np.float64) for c in self._columns]
        if self._group is None:
            signals = [Signal(v, time, name=c.name, unit=c.unit, comment=c.comment)
                       for c, v in zip(self._columns, values)]  # fmt: skip
            self._mdf.append(signals, comment="epslog estimates", acq_name="epslog estimate")
            self._group = len(self._mdf.groups) - 1
        elif time.size:
            self._mdf.extend(self._group, [(time, None), *((v, None) for v in values)])
        self.rows += time.size


@contextlib.contextmanager
def open_mf4(
    path: str | Path,
    columns: Sequence[OutputColumn],
    *,
    metadata: Mapping[str, str] | None = None,
    origin_ns: int | None = None,
    inputs: Iterable[str | Path] = (),
    into: str | Path | None = None,
) -> Iterator[Mf4Writer]:
    """Open ``path`` for writing ``columns`` as an MF4 file, block by block, atomically.

    Parameters
    ----------
    path : str or Path
        The ``.mf4`` file.
    columns : sequence of OutputColumn
        ``time`` (the master channel, in s) and the channels, in order.
    metadata : mapping of str to str, optional
        Stored in the header's comment as ``common_properties``
        (``<e name="...">``), where asammdf's GUI shows them.
    origin_ns : int, optional
        The instant of the log's time 0 [ns since 1970-01-01 UTC]: the
        header's start time (to the microsecond).
    inputs : iterable of paths
        Files the output must not overwrite.
    into : path, optional
        A temporary file to write instead, renamed by the caller
        (:func:`epslog.files.atomic_paths`).

    Yields
    ------
    Mf4Writer
        Call :meth:`Mf4Writer.write` with each block of rows.
    """
    from asammdf import MDF

    path = Path(path)
    with atomic_path(path, inputs=inputs, into=into) as tmp:
        folder = Path(tmp).parent
        mdf = MDF(version=MDF_VERSION, temporary_folder=str(folder))  # its sample store beside the output
        try:
            writer = Mf4Writer(mdf, columns)
            yield writer
            if writer._group is None:  # no block written: the channels, without samples
                writer.write({name: np.empty(0) for name in writer.names})
            mdf.header.start_time = _start_time(origin_ns)
            mdf.header.comment = _header_comment(metadata or {})
            with open(tmp, "r+b") as fh:
                mdf.save(fh, overwrite=True)
        finally:
            mdf.close()


def _start_time(origin_ns: int | None) -> datetime:
    """The header's start time: ``origin_ns`` to the microsecond, else 1970-01-01 UTC."""
    epoch = datetime(1970, 1, 1, tzinfo=UTC)
    return epoch if origin_ns is None else epoch + timedelta(microseconds=round(int(origin_ns) / 1000))


def _header_comment(metadata: Mapping[str, str]) -> str:
    """The header's XML comment: what wrote the file, and ``metadata`` as its common properties."""
    props = "".join(f"<e name={quoteattr(str(k))}>{escape(str(v))}</e>" for k, v in metadata.items())
    return (f"<HDcomment><TX>estimates written by epslog, one data group</TX>"
            f"<common_properties>{props}</common_properties></HDcomment>")  # fmt: skip
