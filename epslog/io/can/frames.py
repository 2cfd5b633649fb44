"""CAN frames as arrays, and reading them with python-can's readers (the reference of the numpy parsers).

A trace's data and remote frames become one :class:`Frames` value: time
stamps, arbitration IDs, the extended-ID flag, the bus, the payload length
and the payloads as an ``(n, 8)`` (classic CAN) or ``(n, 64)`` (CAN FD)
byte array.  Error frames and remote frames carry no signals: they are
counted and left out.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...errors import InputFileError


@dataclass(kw_only=True)
class Frames:
    """The data frames of a trace, in file order.

    Attributes
    ----------
    time_ns : ndarray of int64, shape (n,)
        Time stamps [ns], from ``origin_ns`` when it is known.
    ids : ndarray of uint32, shape (n,)
        Arbitration IDs (11 or 29 bits).
    extended : ndarray of bool, shape (n,)
        29-bit IDs.
    bus : ndarray of int16, shape (n,)
        Index into ``buses`` of each frame's bus.
    buses : list of str
        The buses as the file numbers or names them (``"1"``, ``"can0"``).
    length : ndarray of uint8, shape (n,)
        Payload bytes of each frame.
    data : ndarray of uint8, shape (n, 8) or (n, 64)
        Payloads, zero-padded.
    origin_ns : int or None
        Absolute time of ``time_ns = 0`` [ns since 1970], if the file says.
    skipped : dict of str to int
        Frames left out by kind (``"error frames"``, ``"remote frames"``).
    """

    time_ns: np.ndarray
    ids: np.ndarray
    extended: np.ndarray
    bus: np.ndarray
    buses: list[str]
    length: np.ndarray
    data: np.ndarray
    origin_ns: int | None = None
    skipped: dict[str, int] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.time_ns.size)

    def take(self, rows: np.ndarray) -> Frames:
        """The frames ``rows`` (a mask or indices), same buses and origin."""
        return Frames(time_ns=self.time_ns[rows], ids=self.ids[rows], extended=self.extended[rows],
                      bus=self.bus[rows], buses=self.buses, length=self.length[rows], data=self.data[rows],
                      origin_ns=self.origin_ns, skipped=dict(self.skipped))  # fmt: skip


def bus_codes(channels: list) -> tuple[np.ndarray, list[str]]:
    """The bus index of each frame and the bus names, from python-can's channel of each frame."""
    names: dict[str, int] = {}
    codes = np.fromiter((names.setdefault(str(c), len(names)) for c in channels), dtype=np.int16,
                        count=len(channels))  # fmt: skip
    ordered = sorted(names, key=lambda n: (not n.isdigit(), int(n) if n.isdigit() else 0, n))  # 1, 2, 10, can0
    remap = np.asarray([ordered.index(n) for n in names], dtype=np.int16)
    return (remap[codes] if codes.size else codes), ordered


def payloads(chunks: list[bytes]) -> tuple[np.ndarray, np.ndarray]:
    """The ``(n, W)`` zero-padded payload array and the payload lengths of ``chunks``."""
    lengths = np.fromiter((len(c) for c in chunks), dtype=np.uint8, count=len(chunks))
    width = 64 if lengths.size and int(lengths.max()) > 8 else 8
    if lengths.size and bool(np.all(lengths == width)):
        raw = b"".join(chunks)
    else:
        raw = b"".join(c.ljust(width, b"\0") for c in chunks)
    return np.frombuffer(raw, dtype=np.uint8).reshape(-1, width), lengths


def read_with_python_can(path: Path, kind: str) -> Frames:
    """The frames of ``path`` read by python-can's reader of ``kind`` (``asc``, ``candump``, ``trc``, ``blf``).

    Bus numbers are the file's own: ASC and BLF channels count from 1 (as
    the file writes them), candump names its interfaces (``can0``).

    Raises
    ------
    InputFileError
        The reader fails on the file (the message names the frame).
    """
    import can

    readers = {"asc": can.ASCReader, "candump": can.CanutilsLogReader, "trc": can.TRCReader, "blf": can.BLFReader}
    one_based = kind in ("asc", "blf")  # python-can counts these channels from 0, the files from 1
    times: list[float] = []
    ids: list[int] = []
    ext: list[bool] = []
    chans: list = []
    chunks: list[bytes] = []
    skipped = {"error frames": 0, "remote frames": 0}
    n = 0
    try:
        reader = readers[kind](str(path))
        with reader:
            for msg in reader:
                n += 1
                if msg.is_error_frame:
                    skipped["error frames"] += 1
                    continue
                if msg.is_remote_frame:
                    skipped["remote frames"] += 1
                    continue
                times.append(msg.timestamp)
                ids.append(msg.arbitration_id)
                ext.append(msg.is_extended_id)
                ch = msg.channel
                chans.append(ch + 1 if one_based and isinstance(ch, int) else (1 if ch is None else ch))
                chunks.append(bytes(msg.data))
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except Exception as exc:  # noqa: BLE001  (the readers raise ValueError, struct.error, their own parse errors)
        says = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise InputFileError(f"{path}: not a readable {kind} trace: after frame {n}: {says}") from None
    data, lengths = payloads(chunks)
    t = np.asarray(times, dtype=np.float64)
    # candump stamps are absolute seconds to the microsecond; ASC and TRC count from the start
    step = 1e6 if kind == "candump" else 1e9
    time_ns = np.round(t * step).astype(np.int64) * int(1e9 / step)
    bus, buses = bus_codes(chans)
    return Frames(time_ns=time_ns, ids=np.asarray(ids, dtype=np.uint32), extended=np.asarray(ext, dtype=bool),
                  bus=bus, buses=buses, length=lengths, data=data,
                  origin_ns=0 if kind == "candump" else None,
                  skipped={k: v for k, v in skipped.items() if v})  # fmt: skip


__all__ = ["Frames", "bus_codes", "payloads", "read_with_python_can"]
