"""The log formats the readers take: one :class:`Format` entry each.

Everything that depends on the format loops over :data:`FORMATS`: picking
the reader by magic bytes or suffix (:func:`detect_format`), opening the file
(:meth:`Format.open`), reading a raw table (:meth:`Format.read_table`),
refusing an option the format does not take (:meth:`Format.check_options`),
the one-line description ``epslog info`` prints (:meth:`Format.describe`) and
the suffixes ``epslog batch`` looks for in a folder (:func:`suffixes`).
What the file holds, group by group, is the opened source's own
(:meth:`epslog.io.source.Source.groups`).

Adding a format is its reader module and one entry here.  An entry names its
functions as ``"module:function"`` strings, imported on first use: the
readers pull in pyarrow, asammdf, mcap or rerun, which ``epslog --help`` and
``epslog info`` must not pay for at start-up.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import EpslogError, InputFileError, MappingError
from .options import DEFAULT_COMMENT

if TYPE_CHECKING:
    from .mapping import ChannelMap
    from .options import ReadOptions
    from .source import Source
    from .table import Table

#: The reading options only some formats take: the mapping's ``time`` entry,
#: :attr:`ReadOptions.time_source`, :attr:`ReadOptions.comment` (another
#: marker than the default), the DBC files (:attr:`ReadOptions.dbc` and the
#: mapping's ``dbc``) and :attr:`ReadOptions.can_channel`, checked in this order.
SPECIFIC_OPTIONS = ("time", "time_source", "comment", "dbc", "can_channel")
#: How messages name the options of :data:`SPECIFIC_OPTIONS` given as values of ReadOptions.
_OPTION_TEXT = {"time_source": "a time source", "dbc": "a DBC", "can_channel": "a CAN channel"}


@dataclass(frozen=True, kw_only=True)
class Format:
    """One log format and how to read it.

    Attributes
    ----------
    name : str
        The format's name in metadata and JSON (``"mcap"``).
    display : str
        Its name in messages (``"MCAP"``).
    suffixes : tuple of str
        The file suffixes that select it (lower case, with the dot).
    magic : bytes or None
        The bytes every file of the format starts with; ``None`` for text.
    no_magic : str
        The message for a file with one of the suffixes whose first bytes are
        not ``magic`` (after ``"<path>: "``).
    opener : str
        ``"module:function"`` of ``(path, options, *, notes) -> Source``.
    describer : str
        ``"module:function"`` of ``(details) -> str``: the one-line
        description of a file from its :meth:`Source.details`.
    table_reader : str or None
        ``"module:function"`` of ``(path) -> Table`` for table formats (their
        raw columns, :func:`epslog.io.read_table`); ``None`` otherwise.
    block_reader : str or None
        ``"module:function"`` of ``(path, options, *, min_rows, block,
        channels) -> BlockReader or None``: the file read a block of rows at a
        time (:mod:`epslog.io.blocks`), so that a long log is validated in
        bounded memory; ``None`` for formats read whole.
    directory_marker : str or None
        For a format whose log is a directory (a ROS 2 bag): the file every
        such directory holds (``metadata.yaml``); ``None`` for file formats.
    takes : frozenset of str
        Which of :data:`SPECIFIC_OPTIONS` apply to the format.
    refusals : mapping of str to str
        For the options of :data:`SPECIFIC_OPTIONS` it does not take, how its
        samples are timed instead: the end of the message that refuses them.
    """

    name: str
    display: str
    suffixes: tuple[str, ...]
    magic: bytes | None = None
    no_magic: str = ""
    opener: str
    describer: str
    table_reader: str | None = None
    block_reader: str | None = None
    directory_marker: str | None = None
    takes: frozenset[str] = frozenset()
    refusals: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        bad = [s for s in self.suffixes if not s.startswith(".") or s != s.lower()]
        if bad:
            raise ValueError(f"format '{self.name}': suffix '{bad[0]}' is not lower case with a leading dot")
        if self.magic is not None and not self.no_magic:
            raise ValueError(f"format '{self.name}': magic bytes need the message for a file without them")
        unknown = sorted((set(self.takes) | set(self.refusals)) - set(SPECIFIC_OPTIONS))
        if unknown:
            raise ValueError(f"format '{self.name}': unknown reading option '{unknown[0]}'")

    def open(self, path: Path, options: ReadOptions, *, notes: list[str]) -> Source:
        """Open ``path`` (of this format) with ``options`` (its mapping parsed); warnings go to ``notes``."""
        return resolve(self.opener)(path, options, notes=notes)

    def read_table(self, path: Path) -> Table:
        """The raw columns of ``path``.

        Raises
        ------
        InputFileError
            The format is not a table.
        """
        if self.table_reader is None:
            raise InputFileError(f"{path}: an {self.display} file is not a table; use read_log")
        return resolve(self.table_reader)(path)

    def open_blocks(self, path: Path, options: ReadOptions, *, min_rows: int, block: int, channels):
        """The block reader of ``path`` (:attr:`block_reader`), or ``None`` where it is to be read whole."""
        if self.block_reader is None:
            return None
        return resolve(self.block_reader)(path, options, min_rows=min_rows, block=block, channels=channels)

    def describe(self, details: dict) -> str:
        """The one-line description of a file of this format (``epslog info``'s first line)."""
        return resolve(self.describer)(details)

    def check_options(self, path: Path, options: ReadOptions, cmap: ChannelMap | None) -> None:
        """Refuse an option of :data:`SPECIFIC_OPTIONS` the format does not take.

        Raises
        ------
        MappingError
            The mapping has a ``time`` entry and the format does not take one.
        EpslogError
            A time source, another comment marker than the default, a DBC
            or a CAN channel is given and the format does not take it.
        """
        for option in SPECIFIC_OPTIONS:
            if option in self.takes:
                continue
            default = f"{self.display} files have no comment lines" if option == "comment" else None
            why = self.refusals.get(option, default or f"{self.display} files do not take it")
            if option == "time" and cmap is not None and cmap.get("time") is not None:
                raise MappingError(
                    f"{cmap.path}: a 'time' entry does not apply to {self.display} files, whose time is {why}"
                )
            if option == "dbc" and cmap is not None and getattr(cmap, "dbc", ()):
                raise MappingError(f"{cmap.path}: a 'dbc' list does not apply to {self.display} files; {why}")
            if option == "comment" and options.comment != DEFAULT_COMMENT:
                takers = " and ".join(f.display for f in FORMATS if option in f.takes)
                raise EpslogError(f"{path}: a comment marker applies to {takers} files; {why}")
            given = {"time_source": options.time_source, "dbc": options.dbc or None,
                     "can_channel": options.can_channel}  # fmt: skip
            if option in given and given[option] is not None:
                takers = [f.display for f in FORMATS if option in f.takes]
                takers = ", ".join(takers[:-1]) + " and " + takers[-1] if len(takers) > 1 else takers[0]
                raise EpslogError(f"{path}: {_OPTION_TEXT[option]} applies to {takers} files; {why}")


def resolve(target: str) -> Callable:
    """The function a ``"module:function"`` string names (importing its module)."""
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


_TABLE_TIME = "the time of a table is its 'time' column, or the column the mapping's 'time' entry names"
_TOPIC_TIME = "the time of each topic's messages (see --time-source)"


def _no_frames(display: str) -> dict[str, str]:
    """The refusals of the CAN options by a format of decoded signals."""
    why = f"{display} files hold decoded signals, not CAN frames"
    return {"dbc": why, "can_channel": why}


_BAG = {"time": _TOPIC_TIME, **_no_frames("ROS bag")}
_CAN_TIME = {"time": "the time stamp of each frame", "time_source": "CAN frames are timed by their time stamps"}


def _rosbag(name: str, display: str, suffixes: tuple[str, ...], **where) -> Format:
    """The entry of a ROS bag format, read by :mod:`epslog.io.rosbag`, timed as MCAP topics are."""
    return Format(name=name, display=display, suffixes=suffixes, opener=f"epslog.io.rosbag:open_{name}",
                  describer=f"epslog.io.rosbag:describe_{name}", takes=frozenset({"time_source"}), refusals=_BAG,
                  **where)  # fmt: skip


def _can_trace(name: str, display: str, suffixes: tuple[str, ...], **magic) -> Format:
    """The entry of a CAN trace format, read by :mod:`epslog.io.can` with DBC files."""
    return Format(name=name, display=display, suffixes=suffixes, opener=f"epslog.io.can:open_{name}",
                  describer="epslog.io.can:describe_can", takes=frozenset({"dbc", "can_channel"}),
                  refusals=_CAN_TIME, **magic)  # fmt: skip


#: Every format, in the order their magic bytes are tried.
FORMATS: tuple[Format, ...] = (
    Format(
        name="csv",
        display="CSV",
        suffixes=(".csv", ".tsv", ".txt"),
        opener="epslog.io.csv:open_csv",
        describer="epslog.io.csv:describe_csv",
        table_reader="epslog.io.csv:read_csv",
        takes=frozenset({"time", "comment"}),
        refusals={"time_source": _TABLE_TIME, **_no_frames("CSV")},
    ),
    Format(
        name="parquet",
        display="Parquet",
        suffixes=(".parquet", ".pq"),
        magic=b"PAR1",
        no_magic="not a Parquet file (no PAR1 magic bytes); truncated or corrupt?",
        opener="epslog.io.parquet:open_parquet",
        describer="epslog.io.parquet:describe_parquet",
        table_reader="epslog.io.parquet:read_parquet",
        block_reader="epslog.io.parquet:open_blocks",
        takes=frozenset({"time"}),
        refusals={"time_source": _TABLE_TIME, **_no_frames("Parquet")},
    ),
    Format(
        name="mcap",
        display="MCAP",
        suffixes=(".mcap",),
        magic=b"\x89MCAP0\r\n",
        no_magic="not an MCAP file (no MCAP magic bytes at the start); empty or corrupt?",
        opener="epslog.io.mcap:open_mcap",
        describer="epslog.io.mcap:describe_mcap",
        takes=frozenset({"time_source"}),
        refusals={"time": _TOPIC_TIME, **_no_frames("MCAP")},
    ),
    Format(
        name="mdf",
        display="MDF",
        suffixes=(".mf4", ".mdf"),
        magic=b"MDF     ",
        no_magic="not an MDF file (no 'MDF' identification block); empty or corrupt?",
        opener="epslog.io.mdf:open_mdf",
        describer="epslog.io.mdf:describe_mdf",
        takes=frozenset({"dbc", "can_channel"}),  # for its bus logging
        refusals={
            "time": "the master channel of each data group",
            "time_source": "MDF data groups are timed by their master channels",
        },
    ),
    _rosbag("rosbag2", "ROS 2 bag", (), directory_marker="metadata.yaml"),
    _rosbag("db3", "ROS 2 db3", (".db3",), magic=b"SQLite format 3\x00",
            no_magic="not an SQLite database (no 'SQLite format 3' header); empty or corrupt?"),
    _rosbag("rosbag1", "ROS 1 bag", (".bag",), magic=b"#ROSBAG V2.0",
            no_magic="not a ROS 1 bag (no '#ROSBAG V2.0' line at the start); empty or corrupt?"),
    _can_trace("blf", "BLF", (".blf",), magic=b"LOGG", no_magic="not a BLF file (no LOGG header); empty or corrupt?"),
    _can_trace("asc", "ASC", (".asc",)),
    _can_trace("candump", "candump", (".log",)),
    _can_trace("trc", "TRC", (".trc",)),
)

_BY_NAME = {f.name: f for f in FORMATS}
_BY_SUFFIX = {s: f for f in FORMATS for s in f.suffixes}
if len(_BY_NAME) != len(FORMATS) or len(_BY_SUFFIX) != sum(len(f.suffixes) for f in FORMATS):
    raise ValueError("two log formats share a name or a suffix")
_HEAD = max(len(f.magic) for f in FORMATS if f.magic is not None)


def suffixes() -> tuple[str, ...]:
    """Every log file suffix, sorted (``.csv``, ``.mcap``, ...)."""
    return tuple(sorted(_BY_SUFFIX))


def format_named(name: str) -> Format | None:
    """The entry of format ``name`` (``"csv"``), or ``None``."""
    return _BY_NAME.get(name)


def directory_format(path: Path) -> Format | None:
    """The format of a directory that is one log (it holds its format's marker file), else ``None``."""
    for fmt in FORMATS:
        if fmt.directory_marker is not None and (path / fmt.directory_marker).is_file():
            return fmt
    return None


def detect_format(path: Path) -> Format:
    """The format of ``path``: from its first bytes, else from its suffix.

    Raises
    ------
    InputFileError
        The file cannot be read, its suffix is unknown, or it lacks the magic
        bytes its suffix promises.
    """
    try:
        with open(path, "rb") as fh:
            head = fh.read(_HEAD)
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        fmt = directory_format(path)
        if fmt is not None:
            return fmt
        raise InputFileError(f"{path}: is a directory, not a log file") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    for fmt in FORMATS:
        if fmt.magic is not None and head.startswith(fmt.magic):
            return fmt
    fmt = _BY_SUFFIX.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(suffixes())
        raise InputFileError(f"{path}: unknown log format '{path.suffix or '(no suffix)'}' (known: {known})")
    if fmt.magic is not None:
        raise InputFileError(f"{path}: {fmt.no_magic}")
    return fmt


__all__ = [
    "FORMATS", "SPECIFIC_OPTIONS", "Format", "detect_format", "directory_format", "format_named", "resolve", "suffixes",
]  # fmt: skip
