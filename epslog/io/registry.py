"""The log formats the readers take: one :class:`Format` entry each.

Everything that depends on the format loops over :data:`FORMATS`: picking
the reader by magic bytes or suffix (:func:`detect_format`), opening the file
(:meth:`Format.open`), reading a raw table (:meth:`Format.read_table`),
refusing an option the format does not take (:meth:`Format.check_options`),
the one-line description ``epslog info`` prints (:meth:`Format.describe`) and
the suffixes ``epslog batch`` looks for in a folder (:func:`suffixes`).
What the file holds, group by group, is the opened source's own
(:meth:`epslog.io.source.Source.groups`).

The options only some formats take (a time source, a comment marker, DBC
files, a CAN channel) are declared in :data:`epslog.io.options.FORMAT_OPTIONS`,
beside the :class:`~epslog.io.options.ReadOptions` built from them; an entry
here names those it takes and why it refuses the others.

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
from .options import FORMAT_OPTIONS

if TYPE_CHECKING:
    from .mapping import ChannelMap
    from .options import ReadOptions
    from .source import Source
    from .table import Table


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
        The names of the format-specific options that apply to the format
        (:data:`epslog.io.options.FORMAT_OPTIONS`).
    refusals : mapping of str to str
        For options it does not take, why (how its samples are timed
        instead): the end of the message that refuses them; the option's
        own reason for the others.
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
        unknown = sorted((set(self.takes) | set(self.refusals)) - {o.name for o in FORMAT_OPTIONS})
        if unknown:
            raise ValueError(f"format '{self.name}': unknown reading option '{unknown[0]}'")
        both = sorted(set(self.takes) & set(self.refusals))
        if both:
            raise ValueError(f"format '{self.name}': option '{both[0]}' is both taken and refused")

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
        """Refuse a format-specific option the format does not take, given by ``options`` or the mapping.

        The options are those of :data:`epslog.io.options.FORMAT_OPTIONS`, checked in their order.

        Raises
        ------
        MappingError
            The mapping has a ``time`` entry or a ``dbc`` list and the format
            does not take it.
        EpslogError
            A time source, another comment marker than the default, a DBC
            or a CAN channel is given and the format does not take it.
        """
        for option in FORMAT_OPTIONS:
            if option.name in self.takes:
                continue
            why = self.refusals.get(option.name, option.refused.format(display=self.display))
            if cmap is not None and option.in_mapping is not None and option.in_mapping(cmap):
                raise MappingError(f"{cmap.path}: " + option.mapping_text.format(display=self.display, why=why))
            if option.field and option.given(getattr(options, option.name)):
                raise EpslogError(f"{path}: {option.text} applies to {_takers(option.name)} files; {why}")


def _takers(option: str) -> str:
    """The formats that take ``option``, for messages: ``"MCAP, ROS 2 bag and ROS 1 bag"``."""
    names = [f.display for f in FORMATS if option in f.takes]
    return ", ".join(names[:-1]) + " and " + names[-1] if len(names) > 1 else "".join(names)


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
    Format(
        name="tdms",
        display="TDMS",
        suffixes=(".tdms",),
        magic=b"TDSm",
        no_magic="not a TDMS file (no 'TDSm' segment lead-in at the start); empty or corrupt?",
        opener="epslog.io.tdms:open_tdms",
        describer="epslog.io.tdms:describe_tdms",
        takes=frozenset({"time"}),  # the time channel of a group without waveform properties
        refusals={
            "time_source": "TDMS channels are timed by their waveform properties or their group's time channel",
            **_no_frames("TDMS"),
        },
    ),
    Format(
        name="mat",
        display="MAT",
        suffixes=(".mat",),
        # no magic: v5 and v7.3 begin with a text header, v4 with nothing; the reader finds the version
        opener="epslog.io.mat:open_mat",
        describer="epslog.io.mat:describe_mat",
        takes=frozenset({"time"}),  # the time vector of plain variables
        refusals={"time_source": "MAT files are timed by their time vectors", **_no_frames("MAT")},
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
_UNTAKEN = [o.name for o in FORMAT_OPTIONS if not any(o.name in f.takes for f in FORMATS)]
if _UNTAKEN:
    raise ValueError(f"no log format takes the reading option '{_UNTAKEN[0]}'")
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


__all__ = ["FORMATS", "Format", "detect_format", "directory_format", "format_named", "resolve", "suffixes"]
