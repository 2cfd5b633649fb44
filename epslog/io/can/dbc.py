"""DBC files: the messages and signals that decode a CAN trace, loaded with cantools."""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ...errors import InputFileError
from ...files import EXCERPT_CHARS, excerpt, read_bounded

if TYPE_CHECKING:
    from cantools.database.can import Message


def frame_label(frame_id: int, extended: bool) -> str:
    """``0x101`` for a standard ID, ``0x18FF0A01 (extended)`` for a 29-bit one."""
    return f"0x{frame_id:X}" + (" (extended)" if extended else "")


@dataclass(kw_only=True)
class Dbc:
    """The messages of one or more DBC files.

    Attributes
    ----------
    paths : tuple of Path
        The files, in the order given.
    messages : dict of (int, bool) to Message
        ``(frame ID, extended)`` to the cantools message.
    origin : dict of str to Path
        Message name to the file that defines it.
    """

    paths: tuple[Path, ...]
    messages: dict[tuple[int, bool], Message] = field(default_factory=dict)
    origin: dict[str, Path] = field(default_factory=dict)

    def message(self, frame_id: int, extended: bool) -> Message | None:
        """The message of a frame ID, or ``None`` when the DBC files do not define it."""
        return self.messages.get((frame_id, extended))


#: The longest message a DBC may declare [bytes]: a CAN FD frame's payload, the most any frame of a trace
#: carries.  (cantools lays out a message bit by bit, in a time that grows with the square of its length:
#: a length of 100000 would keep it for minutes.)
MAX_MESSAGE_BYTES = 64

#: The statements a DBC file is made of (cantools' keywords): its first word is one of them.
DBC_KEYWORDS = frozenset((
    "VERSION", "NS_", "BS_", "BU_", "BO_", "SG_", "CM_", "BA_DEF_", "BA_DEF_DEF_", "BA_", "VAL_", "VAL_TABLE_",
    "SIG_VALTYPE_", "SIG_GROUP_", "BO_TX_BU_", "EV_", "ENVVAR_DATA_", "SGTYPE_", "SG_MUL_VAL_", "BA_DEF_REL_",
    "BA_DEF_DEF_REL_", "BA_REL_", "BU_SG_REL_", "BU_EV_REL_", "BU_BO_REL_", "CAT_DEF_", "CAT_", "FILTER",
    "NS_DESC_", "BA_DEF_SGTYPE_", "BA_SGTYPE_", "SIG_TYPE_REF_", "SIGTYPE_VALTYPE_", "SGTYPE_VAL_", "EV_DATA_",
))  # fmt: skip

_FIRST_WORD = re.compile(r"\A(?:\s|//[^\n]*(?:\n|\Z))*(\S+)")
_MESSAGE = re.compile(r"^[ \t]*BO_[ \t]+(\d+)[ \t]+(\S+?)[ \t]*:[ \t]*(\d+)", re.M)


def _check_text(path: Path, text: str) -> None:
    """Refuse, before cantools parses it, a text that does not begin like a DBC or declares a message too long."""
    first = _FIRST_WORD.match(text)
    if first is None or first.group(1) not in DBC_KEYWORDS:
        raise InputFileError(f"{path}: not a DBC file: it does not begin with a DBC statement "
                             "(VERSION, NS_, BU_, BO_, ...)")  # fmt: skip
    for m in _MESSAGE.finditer(text):
        digits = m.group(3).lstrip("0") or "0"
        if len(digits) > 3 or int(digits) > MAX_MESSAGE_BYTES:
            line = text.count("\n", 0, m.start()) + 1
            length = digits if len(digits) <= 12 else f"{digits[:12]}... ({len(digits)} digits)"
            raise InputFileError(f"{path}, line {line}: message {excerpt(m.group(2))} is {length} bytes long, "
                                 f"more than a CAN FD frame carries ({MAX_MESSAGE_BYTES})")  # fmt: skip


def _line_excerpt(text: str, line: int, column: int) -> str:
    """A few printable characters of ``line`` (1-based) from just before ``column``: what a parse error shows."""
    lines = text.splitlines()
    if not 1 <= line <= len(lines):
        return ""
    start = max(0, column - 1 - 8)
    return f": {excerpt(lines[line - 1][start:])}"


def _parse_failure(path: Path, text: str, exc: Exception) -> InputFileError:
    """The error of a text that begins like a DBC but that cantools does not load: where, and a short reason.

    cantools' own messages quote the file (a parse error the whole line, a
    check the entries it refuses, over several lines): they are not passed
    on whole.
    """
    cause = getattr(exc, "e_dbc", None) or exc
    line, column = getattr(cause, "line", None), getattr(cause, "column", None)
    if isinstance(line, int) and isinstance(column, int):
        return InputFileError(f"{path}: not a readable DBC file: invalid syntax at line {line}, column {column}"
                              f"{_line_excerpt(text, line, column)}")  # fmt: skip
    says = str(cause).strip().splitlines()
    reason = excerpt(says[0], width=2 * EXCERPT_CHARS)[1:-1] if says else type(cause).__name__
    return InputFileError(f"{path}: not a readable DBC file: {reason}")


def _load_one(path: Path):
    """One DBC file, read as one: a regular file of bounded size, checked before cantools parses it."""
    import cantools

    # cp1252 and bad bytes replaced, as cantools reads a DBC file itself
    data = read_bounded(path, kind="DBC file", error=InputFileError)
    text = data.removeprefix(b"\xef\xbb\xbf").decode("cp1252", errors="replace")
    _check_text(path, text)
    try:
        return cantools.database.load_string(text, database_format="dbc")
    except Exception as exc:  # noqa: BLE001  (cantools raises its ParseError, ValueError, ... with multi-line text)
        raise _parse_failure(path, text, exc) from None


def _check_floats(path: Path, msg: Message) -> None:
    """An IEEE float signal (``SIG_VALTYPE_``) is a single or a double: 32 or 64 bits."""
    for sig in msg.signals:
        if sig.is_float and sig.length not in (32, 64):
            raise InputFileError(f"{path}: signal '{msg.name}.{sig.name}' is an IEEE float (SIG_VALTYPE_) of "
                                 f"{sig.length} bits; a float has 32 or 64")  # fmt: skip


def load_dbc(paths: Sequence[str | Path]) -> Dbc:
    """Load and merge the DBC files ``paths``.

    Raises
    ------
    InputFileError
        A file is missing, no regular file, larger than
        ``SIZE_LIMITS["DBC file"]`` (:data:`epslog.files.SIZE_LIMITS`), does
        not begin with a DBC statement, declares a message longer than
        :data:`MAX_MESSAGE_BYTES`, or does not parse (the line and column
        named, with a short excerpt of that line); or two files define the
        same frame ID or message name.
    """
    dbc = Dbc(paths=tuple(Path(p) for p in paths))
    for path in dbc.paths:
        db = _load_one(path)
        for msg in db.messages:
            _check_floats(path, msg)
            key = (int(msg.frame_id), bool(msg.is_extended_frame))
            other = dbc.messages.get(key)
            if other is not None:
                raise InputFileError(
                    f"{path}: message {excerpt(msg.name)} has the frame ID {frame_label(*key)} of message "
                    f"{excerpt(other.name)} in {dbc.origin[other.name]}"
                )
            if msg.name in dbc.origin:
                raise InputFileError(f"{path}: message {excerpt(msg.name)} is defined in {dbc.origin[msg.name]} too")
            dbc.messages[key] = msg
            dbc.origin[msg.name] = path
    return dbc


__all__ = ["DBC_KEYWORDS", "MAX_MESSAGE_BYTES", "Dbc", "frame_label", "load_dbc"]
