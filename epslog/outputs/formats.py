"""The formats ``estimate -o`` writes, picked by the output's suffix: one :class:`OutputFormat` entry each.

Everything that depends on the output format reads :data:`OUTPUT_FORMATS`:
the check of ``-o`` before the log is read (:func:`output_format`), the
option's help (:func:`formats_help`), the messages that list the suffixes
(:func:`suffixes_text`), and the writer that is opened
(:meth:`OutputFormat.open`).  Every writer takes the same
:class:`OutputColumn` descriptions and is fed the same blocks of rows (a
mapping of column name to float64 array, ``time`` among them), so that the
estimate streams a long log block by block into any of them.

Standard library only: the command line builds its help from this module
without loading numpy or the writers' packages (pyarrow, asammdf, mcap),
which are imported when a file is written.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from ..errors import OptionError

#: The name of standard output as an output path.
STDOUT = "-"


@dataclass(frozen=True, kw_only=True)
class OutputColumn:
    """One column of the output: a channel of an MF4 file, a topic of an MCAP file.

    Attributes
    ----------
    name : str
        The column's name (``driver_torque_est``, ``wheel_velocity``; ``time``
        for the time base).
    unit : str
        Its SI unit (``"Nm"``).
    comment : str
        What it is, for the MF4 channel comment and the MCAP schema's
        description.
    group : str
        Where it came from: ``"estimates"`` (the estimator's outputs),
        ``"log"`` (a channel of the log copied beside them), or ``""`` for
        the time base; an MCAP topic is ``/<group>/<name>``.
    """

    name: str
    unit: str
    comment: str
    group: str


@dataclass(frozen=True, kw_only=True)
class OutputFormat:
    """One output format and how to write it.

    Attributes
    ----------
    suffix : str
        The suffix that selects it (lower case, with the dot).
    display : str
        Its name in messages (``"MF4"``).
    summary : str
        What the file holds, for the ``-o`` help.
    opener : str
        ``"module:function"`` of ``(path, columns, *, metadata, origin_ns,
        inputs, into)``: a context manager writing the file atomically,
        yielding a writer whose ``write(block)`` appends rows (a mapping of
        every column's name to float64 arrays of one length).
    holds_nan : bool
        Whether a NaN is a value of the format (a column the method does not
        compute is written all NaN); where not (JSON), such a column is left
        out and a non-finite sample is no message.
    stdout : bool
        Whether ``-o -`` writes it to standard output.
    """

    suffix: str
    display: str
    summary: str
    opener: str
    holds_nan: bool = True
    stdout: bool = False

    def open(self, path: str | Path, columns, *, metadata=None, origin_ns: int | None = None, inputs=(), into=None):
        """The writer of ``path`` (see :attr:`opener`); a context manager."""
        module, _, name = self.opener.partition(":")
        opener: Callable = getattr(importlib.import_module(module), name)
        return opener(path, columns, metadata=metadata, origin_ns=origin_ns, inputs=inputs, into=into)


#: Every output format, by suffix, in the order messages list them.
OUTPUT_FORMATS: dict[str, OutputFormat] = {
    f.suffix: f
    for f in (
        OutputFormat(suffix=".parquet", display="Parquet", opener="epslog.outputs.tables:open_columns",
                     summary="a column per estimate, units in the field metadata"),
        OutputFormat(suffix=".csv", display="CSV", opener="epslog.outputs.tables:open_columns", stdout=True,
                     summary="a column per estimate, full precision"),
        OutputFormat(suffix=".mf4", display="MF4", opener="epslog.outputs.mf4:open_mf4",
                     summary="ASAM MDF 4 for asammdf: one data group, a channel per estimate with its unit and "
                             "comment, the time master channel in s"),
        OutputFormat(suffix=".mcap", display="MCAP", opener="epslog.outputs.mcap:open_mcap", holds_nan=False,
                     summary="for Foxglove and PlotJuggler: a topic per estimate, JSON messages {timestamp, value} "
                             "with a JSON schema, log time in ns"),
    )
}  # fmt: skip


def suffixes_text() -> str:
    """The suffixes ``-o`` takes, for messages: ``.parquet, .csv, .mf4 or .mcap``."""
    names = list(OUTPUT_FORMATS)
    return ", ".join(names[:-1]) + " or " + names[-1] if len(names) > 1 else names[0]


def output_format(path: str | Path) -> OutputFormat:
    """The format of the output ``path``, by its suffix; ``-`` is standard output, CSV.

    Raises
    ------
    OptionError
        (exit code 2) An unknown suffix: one line naming it and the suffixes
        there are.
    """
    if str(path) == STDOUT:
        return next(f for f in OUTPUT_FORMATS.values() if f.stdout)
    suffix = Path(path).suffix
    found = OUTPUT_FORMATS.get(suffix.lower())
    if found is None:
        raise OptionError(f"{path}: unknown output format '{suffix}' (use {suffixes_text()})")
    return found


def formats_help() -> str:
    """The output formats for the ``-o`` help, one clause each."""
    dash = next((f.display for f in OUTPUT_FORMATS.values() if f.stdout), None)
    text = "; ".join(f"{f.suffix}: {f.summary}" for f in OUTPUT_FORMATS.values())
    return text + (f"; {STDOUT}: {dash} on standard output" if dash else "")


def time_origin_ns(reader: dict) -> int | None:
    """The instant of a log's time 0 [ns since 1970-01-01 UTC], from how it was read (``Log.metadata["reader"]``).

    An MCAP file, a ROS bag or a CAN trace counts the log's time from its
    first message (``time_origin_ns``); an MF4 file from its header's start
    time (``start_time``); a table of date-times from its first row
    (``time_origin_ns``).  ``None`` for a log whose time is no instant (a
    table of seconds).
    """
    from datetime import datetime

    if reader.get("time_origin_ns") is not None:
        return int(reader["time_origin_ns"])
    start = reader.get("start_time")
    if isinstance(start, str):
        try:
            when = datetime.fromisoformat(start)
        except ValueError:
            return None
        if when.tzinfo is None:
            return None
        epoch = datetime.fromisoformat("1970-01-01T00:00:00+00:00")
        delta = when - epoch
        return (delta.days * 86_400 + delta.seconds) * 1_000_000_000 + delta.microseconds * 1000
    return None
