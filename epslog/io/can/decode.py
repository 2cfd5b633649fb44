"""The vectorised DBC decoder: every signal of a message over all its frames at once.

The payloads of one message's frames are an ``(n, W)`` array of bytes
(``W`` = 8 for classic CAN, 64 for CAN FD, zero-padded).  A signal's bits lie
in a window of at most nine consecutive bytes; :func:`raw_values` gathers
that window column by column into unsigned 64-bit integers, shifts and masks
it (Intel little-endian and Motorola big-endian layouts as DBC files number
their bits), then sign-extends or reinterprets it as an IEEE float.
:func:`decode_signal` scales it, ``raw * factor + offset``, as cantools does,
so that the numbers equal :meth:`cantools.database.Database.decode_message`'s
to the last bit.

A multiplexed signal is present only in the frames whose multiplexer (itself
possibly multiplexed) has one of the signal's multiplexer values:
:func:`present` gives that mask, so that each multiplexed signal is decoded
from its own frames and gets its own clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from cantools.database.can import Message
    from cantools.database.can import Signal as DbcSignal

_U64 = np.uint64


@dataclass(frozen=True, kw_only=True)
class BitLayout:
    """Where a signal's bits are in a frame's payload, and how to read them.

    Attributes
    ----------
    first_byte : int
        The first byte of the window holding the signal.
    n_bytes : int
        The window's length [bytes], 1 to 9.
    shift : int
        Right shift of the window, read as one integer in the signal's byte
        order, that puts the signal's least significant bit at bit 0.
    length : int
        The signal's length [bits].
    big_endian : bool
        Motorola byte order (the first byte is the most significant).
    signed, is_float : bool
        Two's complement; IEEE 754 (32 or 64 bits).
    scale, offset : float
        ``physical = raw * scale + offset``.
    """

    first_byte: int
    n_bytes: int
    shift: int
    length: int
    big_endian: bool
    signed: bool
    is_float: bool
    scale: float
    offset: float

    @property
    def end_byte(self) -> int:
        """One past the last byte the signal needs: a shorter payload does not hold it."""
        return self.first_byte + self.n_bytes


def layout_of(signal: DbcSignal) -> BitLayout:
    """The :class:`BitLayout` of a cantools signal (DBC start bit numbering)."""
    length = int(signal.length)
    big = signal.byte_order == "big_endian"
    if big:
        # the DBC start bit of a Motorola signal is its most significant bit, numbered
        # within its byte from the least significant end; count from the first byte's MSB
        msb = 8 * (signal.start // 8) + (7 - signal.start % 8)
        first, within = divmod(msb, 8)
        n_bytes = (within + length + 7) // 8
        shift = 8 * n_bytes - within - length
    else:
        first, within = divmod(int(signal.start), 8)
        n_bytes = (within + length + 7) // 8
        shift = within
    return BitLayout(first_byte=first, n_bytes=n_bytes, shift=shift, length=length, big_endian=big,
                     signed=bool(signal.is_signed), is_float=bool(signal.is_float),
                     scale=float(signal.scale), offset=float(signal.offset))  # fmt: skip


def _window(data: np.ndarray, first: int, count: int, *, big_endian: bool) -> np.ndarray:
    """Bytes ``first .. first + count - 1`` (``count`` at most 8) of each row as one unsigned 64-bit integer."""
    acc = np.zeros(data.shape[0], dtype=_U64)
    for k in range(count):
        weight = (count - 1 - k) if big_endian else k
        acc |= data[:, first + k].astype(_U64) << _U64(8 * weight)
    return acc


def raw_values(data: np.ndarray, layout: BitLayout) -> np.ndarray:
    """The raw values of a signal in each row of ``data`` (``(n, W)`` uint8).

    Returns
    -------
    ndarray, shape (n,)
        int64 (signed), uint64 (unsigned) or float64 (IEEE float signals).
    """
    lay = layout
    if lay.end_byte > data.shape[1]:
        raise ValueError(f"the signal needs {lay.end_byte} bytes, the payloads have {data.shape[1]}")
    if lay.n_bytes <= 8:
        value = _window(data, lay.first_byte, lay.n_bytes, big_endian=lay.big_endian) >> _U64(lay.shift)
    elif lay.big_endian:
        # nine bytes: the first (most significant) byte's low bits go on top of the other eight
        low = _window(data, lay.first_byte + 1, 8, big_endian=True)
        value = (low >> _U64(lay.shift)) | (data[:, lay.first_byte].astype(_U64) << _U64(64 - lay.shift))
    else:
        low = _window(data, lay.first_byte, 8, big_endian=False)
        value = (low >> _U64(lay.shift)) | (data[:, lay.first_byte + 8].astype(_U64) << _U64(64 - lay.shift))
    if lay.length < 64:
        value &= _U64((1 << lay.length) - 1)
    if lay.is_float:
        if lay.length == 32:
            with np.errstate(invalid="ignore"):  # a payload may hold a signalling NaN: it stays a NaN
                return value.astype(np.uint32).view(np.float32).astype(np.float64)
        if lay.length == 64:
            return value.view(np.float64)
        raise ValueError(f"a float signal has 32 or 64 bits, not {lay.length}")
    if lay.signed:
        if lay.length == 64:
            return value.view(np.int64)
        sign = np.int64(1 << (lay.length - 1))
        return (value.astype(np.int64) ^ sign) - sign
    return value


def decode_signal(data: np.ndarray, signal: DbcSignal | BitLayout) -> np.ndarray:
    """The physical values of ``signal`` in each row of ``data``: ``raw * scale + offset``, float64."""
    lay = signal if isinstance(signal, BitLayout) else layout_of(signal)
    raw = raw_values(data, lay)
    with np.errstate(invalid="ignore", over="ignore"):  # NaN and infinite float payloads stay so
        return raw.astype(np.float64) * lay.scale + lay.offset


def present(message: Message, data: np.ndarray, name: str, *, _raw: dict | None = None) -> np.ndarray | None:
    """Which rows of ``data`` carry signal ``name`` of ``message``: ``None`` when every row does.

    A multiplexed signal is in a frame when its multiplexer is, and the
    multiplexer's raw value is one of the signal's multiplexer ids.
    """
    sig = message.get_signal_by_name(name)
    if sig.multiplexer_signal is None:
        return None
    cache = _raw if _raw is not None else {}
    mux = sig.multiplexer_signal
    if mux not in cache:
        cache[mux] = raw_values(data, layout_of(message.get_signal_by_name(mux)))
    mask = np.isin(cache[mux], np.asarray(sig.multiplexer_ids or [], dtype=cache[mux].dtype))
    above = present(message, data, mux, _raw=cache)
    return mask if above is None else mask & above


def decode_frames(message: Message, data: np.ndarray, names: list[str] | None = None) -> dict[str, tuple]:
    """Decode the signals ``names`` (all by default) of ``message`` from the payloads ``data``.

    Returns
    -------
    dict of str to (ndarray or None, ndarray)
        Signal name to ``(rows, values)``: the boolean mask of the rows that
        carry it (``None`` for all rows) and its physical values in those rows.
    """
    cache: dict[str, np.ndarray] = {}
    out = {}
    for name in names if names is not None else [s.name for s in message.signals]:
        rows = present(message, data, name, _raw=cache)
        values = decode_signal(data if rows is None else data[rows], message.get_signal_by_name(name))
        out[name] = (rows, values)
    return out




def encode_signal(data: np.ndarray, signal: DbcSignal | BitLayout, physical: np.ndarray) -> None:
    """Write ``physical`` values of a signal into the payloads ``data`` (``(n, W)`` uint8, in place).

    The inverse of :func:`decode_signal`: ``raw = round((physical - offset) / scale)``,
    clipped to the signal's range (IEEE float signals are stored as they are).
    """
    lay = signal if isinstance(signal, BitLayout) else layout_of(signal)
    phys = np.asarray(physical, dtype=np.float64)
    if lay.is_float:
        raw = (phys - lay.offset) / lay.scale
        bits = (raw.astype(np.float32).view(np.uint32).astype(_U64) if lay.length == 32
                else raw.astype(np.float64).view(_U64))  # fmt: skip
    else:
        lo, hi = (-(2 ** (lay.length - 1)), 2 ** (lay.length - 1) - 1) if lay.signed else (0, 2**lay.length - 1)
        raw = np.clip(np.round((phys - lay.offset) / lay.scale), lo, hi)
        bits = raw.astype(np.int64).view(_U64) if lay.signed else raw.astype(_U64)
        if lay.length < 64:
            bits = bits & _U64((1 << lay.length) - 1)
    # the window as one integer of up to 72 bits: its low 64 bits and the ninth byte
    low = bits << _U64(lay.shift)
    high = (bits >> _U64(64 - lay.shift)) if lay.shift else np.zeros_like(bits)
    field = np.uint64((1 << lay.length) - 1) if lay.length < 64 else np.uint64(2**64 - 1)
    field_low = int(field) << lay.shift & (2**64 - 1)
    field_high = int(field) >> (64 - lay.shift) if lay.shift else 0
    for k in range(lay.n_bytes):
        col = lay.first_byte + ((lay.n_bytes - 1 - k) if lay.big_endian else k)
        if k < 8:
            part, mask = (low >> _U64(8 * k)) & _U64(0xFF), (field_low >> (8 * k)) & 0xFF
        else:
            part, mask = high & _U64(0xFF), field_high & 0xFF
        data[:, col] = (data[:, col] & np.uint8(~mask & 0xFF)) | part.astype(np.uint8)


__all__ = ["BitLayout", "decode_frames", "decode_signal", "encode_signal", "layout_of", "present", "raw_values"]
