"""DBC files: the messages and signals that decode a CAN trace, loaded with cantools."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ...errors import InputFileError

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


def _load_one(path: Path):
    import cantools

    if not path.is_file():
        raise InputFileError(f"{path}: no such DBC file" if not path.exists() else f"{path}: is not a DBC file")
    try:
        return cantools.database.load_file(str(path), database_format="dbc")
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except Exception as exc:  # noqa: BLE001  (cantools raises its ParseError, ValueError, ... with multi-line text)
        says = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputFileError(f"{path}: not a readable DBC file: {says}") from None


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
        A file is missing or does not parse, or two files define the same
        frame ID or message name.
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
                    f"{path}: message '{msg.name}' has the frame ID {frame_label(*key)} of message "
                    f"'{other.name}' in {dbc.origin[other.name]}"
                )
            if msg.name in dbc.origin:
                raise InputFileError(f"{path}: message '{msg.name}' is defined in {dbc.origin[msg.name]} too")
            dbc.messages[key] = msg
            dbc.origin[msg.name] = path
    return dbc


__all__ = ["Dbc", "frame_label", "load_dbc"]
