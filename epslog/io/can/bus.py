"""Decoded CAN frames: each DBC message one clock, its signals ``MESSAGE.SIGNAL`` on it.

:class:`DecodedBus` is what a CAN trace and an MF4 file's bus logging share:
the frames grouped by (arbitration ID, extended flag, bus), the DBC message
of each group, the names of the signals, and their values decoded on
request with :mod:`.decode`, one message at a time over all its frames.
"""

from __future__ import annotations

import datetime
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...align.series import Clock
from ...errors import ChannelError
from ..source import Signal, missing
from .dbc import Dbc, frame_label
from .decode import decode_frames, layout_of

if TYPE_CHECKING:
    from cantools.database.can import Message

    from ..described import GroupInfo
    from .frames import Frames

#: More distinct frame keys than this: the frames are sorted by key once instead of scanned per key.
_SCAN_KEYS = 32


@dataclass(eq=False)
class _Group:
    """The frames of one arbitration ID on one bus."""

    frame_id: int
    extended: bool
    bus: str
    rows: np.ndarray
    message: Message | None


def _groups(frames: Frames, dbc: Dbc) -> list[_Group]:
    import pandas as pd

    key = (frames.extended.astype(np.int64) << 45) | (frames.ids.astype(np.int64) << 16) | frames.bus.astype(np.int64)
    codes, uniques = pd.factorize(key, sort=False)
    if len(uniques) > _SCAN_KEYS:
        order = np.argsort(codes, kind="stable")
        bounds = np.cumsum(np.bincount(codes, minlength=len(uniques)))
        rows = np.split(order, bounds[:-1])
    else:
        rows = [np.flatnonzero(codes == k) for k in range(len(uniques))]
    out = []
    for k, u in enumerate(np.asarray(uniques).tolist()):
        ext, fid, bus = bool(u >> 45), (u >> 16) & 0x1FFFFFFF, frames.buses[u & 0xFFFF]
        out.append(_Group(frame_id=fid, extended=ext, bus=bus, rows=rows[k], message=dbc.message(fid, ext)))
    return out


class DecodedBus:
    """The frames of a trace decoded with a DBC (see the module docstring).

    Parameters
    ----------
    frames : Frames
        The trace's data frames.
    dbc : Dbc
        The messages.
    path : Path
        The file, for messages.
    can_channel : int or str, optional
        Keep only the frames of this bus (as :attr:`Frames.buses` names it).
    notes : list of str
        Warnings for the user (frames shorter than their message).
    relative : bool
        Time counts from the first frame (a trace); else from ``time_ns = 0``
        (MF4, whose other data groups count from the file's start).

    Raises
    ------
    ChannelError
        ``can_channel`` is not one of the file's buses.
    """

    def __init__(self, frames: Frames, dbc: Dbc, *, path: Path, can_channel: int | str | None = None,
                 notes: list[str], relative: bool = True):  # fmt: skip
        self.path = path
        self.dbc = dbc
        self.notes = notes
        self.all_buses = list(frames.buses)
        self.can_channel = None if can_channel is None else str(can_channel)
        if self.can_channel is not None:
            if self.can_channel not in frames.buses:
                buses = ", ".join(frames.buses) or "none"
                raise ChannelError(f"{path}: no CAN bus {self.can_channel} in the file (its buses: {buses})")
            frames = frames.take(frames.bus == frames.buses.index(self.can_channel))
        self.frames = frames
        self.skipped = dict(frames.skipped)
        self.t0 = int(frames.time_ns.min()) if len(frames) and relative else 0
        self.groups_ = _groups(frames, dbc)
        self.known: dict[str, list[_Group]] = {}
        self.unknown: dict[tuple[int, bool], int] = {}
        for g in self.groups_:
            if g.message is None:
                self.unknown[(g.frame_id, g.extended)] = self.unknown.get((g.frame_id, g.extended), 0) + g.rows.size
            else:
                self.known.setdefault(g.message.name, []).append(g)
        owners: dict[str, list[str]] = {}
        for name, gs in self.known.items():
            for sig in gs[0].message.signals:
                owners.setdefault(sig.name, []).append(name)
        self.owners = owners
        self._clocks: dict[tuple, Clock] = {}
        self._decoded: dict[str, dict] = {}

    # names ---------------------------------------------------------------------------------

    def names(self) -> list[str]:
        """``MESSAGE.SIGNAL`` of every signal of the messages in the trace, and ``SIGNAL`` where unambiguous."""
        full = [f"{m}.{s.name}" for m, gs in self.known.items() for s in gs[0].message.signals]
        plain = [s for s, ms in self.owners.items() if len(ms) == 1 and s not in self.known]
        return full + plain

    def _resolve(self, name: str, context: dict[str, str] | None) -> tuple[str, str]:
        """``(message, signal)`` of a name, or the error that says why there is none."""
        head, dot, tail = name.partition(".")
        if dot and head in self.known:
            if tail in {s.name for s in self.known[head][0].message.signals}:
                return head, tail
            raise missing(self.path, f"signal in message '{head}'", tail,
                          [s.name for s in self.known[head][0].message.signals], context)  # fmt: skip
        if not dot:
            owners = self.owners.get(name, [])
            if len(owners) == 1:
                return owners[0], name
            if len(owners) > 1:
                spell = " or ".join(f"'{m}.{name}'" for m in owners)
                raise ChannelError(f"{self.path}: signal '{name}' is in messages {', '.join(owners)}; write {spell}")
        msg = self._dbc_message(head if dot else None, tail if dot else name)
        if msg is not None:
            raise ChannelError(f"{self.path}: message '{msg.name}' ({frame_label(msg.frame_id, msg.is_extended_frame)})"
                               f" of the DBC has no frames in the file{self._bus_note()}")  # fmt: skip
        return_names = self.names()
        raise missing(self.path, "signal", name, return_names, context)

    def _dbc_message(self, message: str | None, signal: str) -> Message | None:
        """The DBC message named (or holding ``signal``), when the trace has none of its frames."""
        for msg in self.dbc.messages.values():
            if (message is None or msg.name == message) and signal in {s.name for s in msg.signals}:
                return msg
        return None

    def _bus_note(self) -> str:
        if self.can_channel is not None and len(self.all_buses) > 1:
            return f" on bus {self.can_channel} (the file's buses: {', '.join(self.all_buses)})"
        return ""

    def _group(self, message: str) -> _Group:
        gs = self.known[message]
        if len(gs) > 1:
            g = gs[0]
            buses = " and ".join(x.bus for x in gs)
            raise ChannelError(
                f"{self.path}: message '{message}' ({frame_label(g.frame_id, g.extended)}) is on buses {buses}; "
                "pick one with --can-channel N"
            )
        return gs[0]

    # decoding ------------------------------------------------------------------------------

    def _decode(self, message: str) -> dict:
        """Every signal of ``message``: ``{signal: (rows of the message's frames or None, values)}``."""
        if message in self._decoded:
            return self._decoded[message]
        g = self._group(message)
        msg = g.message
        rows = g.rows
        short = self.frames.length[rows] < msg.length
        if short.any():
            self.notes.append(
                f"{self.path}: {int(short.sum())} of the {rows.size} frames of message '{message}' "
                f"({frame_label(g.frame_id, g.extended)}) are shorter than its {msg.length} bytes: left out"
            )
            rows = rows[~short]
        data = self.frames.data[rows]
        if data.shape[1] < msg.length:
            data = np.pad(data, ((0, 0), (0, msg.length - data.shape[1])))
        self._decoded[message] = {"rows": rows, "signals": decode_frames(msg, data)}
        return self._decoded[message]

    def _clock(self, message: str, signal: str, frames: np.ndarray, selected: np.ndarray | None) -> Clock:
        msg = self.known[message][0].message
        sig = msg.get_signal_by_name(signal)
        key = (message, sig.multiplexer_signal, tuple(sig.multiplexer_ids or ()))
        clock = self._clocks.get(key)
        if clock is None:
            rows = frames if selected is None else frames[selected]
            g = self.known[message][0]
            label = f"message '{message}' ({frame_label(g.frame_id, g.extended)})"
            if sig.multiplexer_signal is not None:
                label += f" when {sig.multiplexer_signal} is {' or '.join(str(i) for i in sig.multiplexer_ids)}"
            clock = Clock(time=(self.frames.time_ns[rows] - self.t0).astype(np.float64) / 1e9, label=label,
                          where=lambda i, m=message: f"frame {i + 1} of message '{m}'")  # fmt: skip
            self._clocks[key] = clock
        return clock

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        """The decoded signals ``names`` (``MESSAGE.SIGNAL`` or ``SIGNAL``), physical values, DBC units."""
        out = []
        for name in names:
            message, signal = self._resolve(name, context)
            decoded = self._decode(message)
            selected, values = decoded["signals"][signal]
            clock = self._clock(message, signal, decoded["rows"], selected)
            unit = self.known[message][0].message.get_signal_by_name(signal).unit
            out.append(Signal(name, np.ascontiguousarray(values, dtype=np.float64), clock, unit or None,
                              f"signal '{message}.{signal}'"))  # fmt: skip
        return out

    # description ---------------------------------------------------------------------------

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        """One group per message (and bus) with its signals, then one per ID the DBC does not know."""
        from ..described import FieldInfo, GroupInfo, clock_info

        several = len({g.bus for g in self.groups_}) > 1
        out = []
        for g in self.groups_:
            t = (self.frames.time_ns[g.rows] - self.t0).astype(np.float64) / 1e9
            where = f"bus {g.bus}, " if several else ""
            if g.message is None:
                clock = Clock(time=t, label=f"frames of ID {frame_label(g.frame_id, g.extended)}")
                out.append(GroupInfo(name=frame_label(g.frame_id, g.extended), kind="unknown ID",
                                     description=f"{where}not in the DBC: {g.rows.size} frames skipped",
                                     clock=clock_info(clock, gap_factor=gap_factor), fields=[]))  # fmt: skip
                continue
            msg = g.message
            clock = Clock(time=t, label=f"message '{msg.name}'", where=lambda i, m=msg.name: f"frame {i + 1} of '{m}'")
            mux = [s.name for s in msg.signals if s.is_multiplexer]
            desc = f"{frame_label(g.frame_id, g.extended)}, {where}{msg.length} bytes" + (
                f", multiplexed by {', '.join(mux)}" if mux else "")  # fmt: skip
            fields = [FieldInfo(name=f"{msg.name}.{s.name}", unit=s.unit or None, type=_type(s), numeric=True)
                      for s in msg.signals]  # fmt: skip
            out.append(GroupInfo(name=msg.name, kind="message", description=desc,
                                 clock=clock_info(clock, gap_factor=gap_factor), fields=fields))  # fmt: skip
        return out

    def details(self, origin_ns: int | None) -> dict:
        """The trace's frames, buses, messages and the unknown IDs with their frame counts."""
        d: dict = {
            "frames": len(self.frames),
            "buses": self.all_buses,
            "dbc": [str(p) for p in self.dbc.paths],
            "messages": {m: sum(g.rows.size for g in gs) for m, gs in self.known.items()},
            "unknown_ids": {frame_label(i, x): n for (i, x), n in sorted(self.unknown.items())},
        }
        if self.can_channel is not None:
            d["can_channel"] = self.can_channel
        if self.skipped:
            d["skipped"] = dict(self.skipped)
        if origin_ns is not None and len(self.frames):
            d["time_origin_ns"] = origin_ns + self.t0
            d["time_origin"] = datetime.datetime.fromtimestamp((origin_ns + self.t0) / 1e9,
                                                               tz=datetime.UTC).isoformat()  # fmt: skip
        return d


def _type(sig) -> str:
    """``int16 x 0.01``, ``float32``, ``uint8, StatMux = 1``: how a signal is stored."""
    lay = layout_of(sig)
    text = f"float{lay.length}" if lay.is_float else f"{'int' if lay.signed else 'uint'}{lay.length}"
    text += " big-endian" if lay.big_endian else ""
    if lay.scale != 1.0 or lay.offset != 0.0:
        text += f" x {lay.scale:g}" + (f" {lay.offset:+g}" if lay.offset else "")
    if sig.multiplexer_signal is not None:
        text += f", {sig.multiplexer_signal} = {' or '.join(str(i) for i in sig.multiplexer_ids)}"
    return text


def describe_frames(details: dict) -> str:
    """``4 messages, 9604 frames on bus 1; 2 unknown IDs skipped (0x7FF: 3000 frames)``, from the details."""
    msgs = details.get("messages", {})
    buses = details.get("buses", [])
    on = f"on bus {buses[0]}" if len(buses) == 1 else f"on {len(buses)} buses ({', '.join(buses)})"
    if details.get("can_channel") is not None:
        on += f", bus {details['can_channel']} read"
    text = f"{len(msgs)} messages of the DBC, {details.get('frames', 0)} frames {on}"
    unknown = details.get("unknown_ids", {})
    if unknown:
        listed = ", ".join(f"{k}: {v} frames" for k, v in list(unknown.items())[:6])
        more = ", ..." if len(unknown) > 6 else ""
        text += f"; {len(unknown)} IDs not in the DBC skipped ({listed}{more})"
    for kind, n in details.get("skipped", {}).items():
        text += f"; {n} {kind} skipped"
    return text


__all__ = ["DecodedBus", "describe_frames"]
