"""CAN traces decoded with DBC files: Vector BLF and ASC, candump ``.log``, PEAK TRC.

A trace holds raw frames; one or more DBC files (``--dbc FILE``, or
``dbc = [...]`` at the top of the mapping, paths relative to it) say what
they carry.  Every message of the DBC the trace has frames of is one clock
(its frames' time stamps, relative to the trace's first frame; the absolute
origin, where the file states one, is in the details), and each of its
signals is a signal named ``MESSAGE.SIGNAL``, also plain ``SIGNAL`` where
no other message has a signal of that name.  Values are physical (the DBC's
factor and offset), in the DBC's unit.  A multiplexed signal is decoded from
the frames whose multiplexer selects it only, on a clock of its own.

Frames of IDs the DBC does not know are counted per ID and skipped; error
and remote frames are skipped.  A trace of several buses is read whole; a
message seen on more than one bus is then ambiguous, and ``--can-channel N``
reads one bus.

BLF files are parsed with numpy (:mod:`.blf`), and so are the text formats
(:mod:`.text`: :mod:`.asc`, :mod:`.candump`, :mod:`.trc`), in chunks of
lines, not a Python object per frame; python-can's readers
(:func:`.frames.read_with_python_can`) are the reference the tests compare
them with.  Decoding is vectorised over all the frames of a message
(:mod:`.decode`), the same for MF4 bus logging (:mod:`epslog.io.mdf`).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ...errors import EpslogError, InputFileError, a_or_an
from ..source import Signal, Source
from .bus import DecodedBus, describe_frames
from .dbc import Dbc, load_dbc

if TYPE_CHECKING:
    from ..described import GroupInfo
    from ..options import ReadOptions
    from .frames import Frames

#: Format name to how messages name it.
DISPLAY = {"blf": "BLF", "asc": "ASC", "candump": "candump", "trc": "TRC"}


def dbc_files(options: ReadOptions) -> tuple[Path, ...]:
    """The DBC files of ``options``: ``--dbc`` and the mapping's ``dbc`` list, each once, in that order."""
    cmap = options.mapping
    paths = list(options.dbc) + list(getattr(cmap, "dbc", ()) or ())
    out: dict[Path, Path] = {}
    for p in paths:
        out.setdefault(Path(p).resolve(), Path(p))
    return tuple(out.values())


def needs_dbc(path: Path, what: str) -> EpslogError:
    """The error for CAN frames to decode without a DBC."""
    return EpslogError(f"{path}: {what} needs a DBC to decode its frames: give --dbc FILE or dbc = [...] in the map")


class DbcNeeded(EpslogError):
    """A CAN trace opened without a DBC; ``format``: the trace's (``blf``, ``asc``...), for ``info``, which
    describes its frames instead (:func:`epslog.io.info.describe_file`)."""

    def __init__(self, message: str, *, fmt: str) -> None:
        super().__init__(message)
        self.format = fmt


def describe_undecoded(details: dict) -> str:
    """``BLF, 9604 frames of 4 IDs on bus 1, not decoded (no DBC)``, from the details of a trace read without one."""
    buses = details.get("buses", [])
    on = f"on bus {buses[0]}" if len(buses) == 1 else f"on {len(buses)} buses ({', '.join(buses)})"
    skipped = "".join(f"; {n} {kind} skipped" for kind, n in (details.get("skipped") or {}).items())
    return (f"{DISPLAY.get(details.get('format'), details.get('format'))}, {details.get('frames', 0)} frames of "
            f"{details.get('ids', 0)} IDs {on}, not decoded (no DBC){skipped}")


class CanSource(Source):
    """A CAN trace decoded with DBC files (see the module docstring)."""

    def __init__(self, path: Path, frames: Frames, dbc: Dbc, *, fmt: str, can_channel=None, notes: list[str]):
        self.path = path
        self.format = fmt
        if len(frames) == 0:
            skipped = ", ".join(f"{n} {k}" for k, n in frames.skipped.items())
            raise InputFileError(f"{path}: no CAN data frames in the {DISPLAY[fmt]} file"
                                 + (f" (only {skipped})" if skipped else ""))  # fmt: skip
        self.origin_ns = frames.origin_ns
        self.bus = DecodedBus(frames, dbc, path=path, can_channel=can_channel, notes=notes)

    def names(self) -> list[str]:
        return self.bus.names()

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        return self.bus.signals(names, context=context)

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        return self.bus.groups(gap_factor)

    def time_channel(self) -> tuple[str, str | None]:
        return "the time stamp of each message's frames", "s"

    def details(self) -> dict:
        return {"format": self.format, **self.bus.details(self.origin_ns)}


def _open(path: Path, options: ReadOptions, notes: list[str], fmt: str) -> CanSource:
    dbcs = dbc_files(options)
    if not dbcs:
        raise DbcNeeded(str(needs_dbc(path, f"{a_or_an(DISPLAY[fmt])} trace")), fmt=fmt)
    dbc = load_dbc(dbcs)
    frames = read_frames(path, fmt, notes)
    return CanSource(path, frames, dbc, fmt=fmt, can_channel=options.can_channel, notes=notes)


def read_frames(path: Path, fmt: str, notes: list[str]) -> Frames:
    """The frames of the trace ``path`` of format ``fmt`` (``blf``, ``asc``, ``candump``, ``trc``)."""
    if fmt == "blf":
        from .blf import read_blf

        return read_blf(path, notes)
    from . import text

    if fmt == "asc":
        from .asc import AscParser as parser
    elif fmt == "candump":
        from .candump import CandumpParser as parser
    else:
        from .trc import TrcParser as parser
    try:
        return text.read_text(path, fmt, notes, parser)
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None


def open_blf(path: Path, options: ReadOptions, *, notes: list[str]) -> CanSource:
    """The :class:`CanSource` of a BLF file (its format entry's opener)."""
    return _open(path, options, notes, "blf")


def open_asc(path: Path, options: ReadOptions, *, notes: list[str]) -> CanSource:
    """The :class:`CanSource` of an ASC file."""
    return _open(path, options, notes, "asc")


def open_candump(path: Path, options: ReadOptions, *, notes: list[str]) -> CanSource:
    """The :class:`CanSource` of a candump log."""
    return _open(path, options, notes, "candump")


def open_trc(path: Path, options: ReadOptions, *, notes: list[str]) -> CanSource:
    """The :class:`CanSource` of a PEAK TRC file."""
    return _open(path, options, notes, "trc")


def describe_can(details: dict) -> str:
    """``BLF, 4 messages of the DBC, 9604 frames on bus 1, starts ...``, from the source's details."""
    if details.get("undecoded"):
        return describe_undecoded(details)
    start = f", starts {details['time_origin']}" if details.get("time_origin") else ""
    return f"{DISPLAY.get(details.get('format'), details.get('format'))}, {describe_frames(details)}{start}"


__all__ = ["CanSource", "DbcNeeded", "DecodedBus", "dbc_files", "describe_can", "load_dbc", "needs_dbc", "open_asc", "open_blf",
           "open_candump", "open_trc", "read_frames"]  # fmt: skip
