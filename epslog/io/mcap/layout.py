"""The record scanner: what a pass over an MCAP file's record headers tells about it.

:func:`read_layout` reads the footer and the summary section when there are
both (a complete file), and otherwise walks the data section record by
record, skipping their bodies: so that a file without a summary, or cut
short, is known before a decoder sees it (how many chunks, whether each has
its message indexes, which record the file ends inside of).
:func:`loss_warning` says what a truncated file lost.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ...errors import InputFileError

if TYPE_CHECKING:
    import mmap

    #: The file's bytes: read whole, or memory-mapped.
    Buffer = bytes | memoryview | mmap.mmap

#: The bytes an MCAP file starts and ends with.
MAGIC = b"\x89MCAP0\r\n"
#: Record kinds by opcode (the names of the MCAP specification).
OPCODES = {
    0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message", 0x06: "chunk",
    0x07: "message index", 0x08: "chunk index", 0x09: "attachment", 0x0A: "attachment index",
    0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index", 0x0E: "summary offset", 0x0F: "data end",
}  # fmt: skip
#: Footer record: opcode, length, summary start and summary offset start, CRC [bytes].
_FOOTER_LEN = 1 + 8 + 20


@dataclass
class Layout:
    """What a cheap pass over the record headers tells about an MCAP file.

    Attributes
    ----------
    size : int
        File size [bytes].
    complete : bool
        The file ends with a footer and the closing magic.
    summary : bool
        The footer points to a summary section.
    chunk_indexes : int
        Chunk index records in the summary.
    channel_counts : dict of int to int, or None
        Messages per channel id, from the statistics record (complete files)
        or from the message indexes (scanned files).
    scanned : bool
        Whether the data section was scanned (files without a usable summary).
    chunks, indexed_chunks, loose_messages : int
        Complete chunk records, those followed by message indexes, and
        message records outside chunks (scanned files).
    valid_end : int
        End of the last complete record of the data section [byte].
    partial : dict or None
        The record the file ends inside of (truncated files): its kind,
        offset, declared and present length, and for a chunk the time span
        of its messages [ns].
    last_time_ns : int or None
        Log time of the last message in a complete chunk (scanned files).
    """

    size: int
    complete: bool = False
    summary: bool = False
    chunk_indexes: int = 0
    channel_counts: dict[int, int] | None = None
    scanned: bool = False
    chunks: int = 0
    indexed_chunks: int = 0
    loose_messages: int = 0
    valid_end: int = 0
    partial: dict | None = None
    last_time_ns: int | None = None
    compression: set[str] = field(default_factory=set)


def read_layout(path: Path, data: Buffer) -> Layout:
    """The :class:`Layout` of the MCAP file ``path`` whose bytes are ``data`` (a memory map)."""
    size = len(data)
    lay = Layout(size=size)
    if size < len(MAGIC) or bytes(data[: len(MAGIC)]) != MAGIC:
        raise InputFileError(f"{path}: not an MCAP file (no MCAP magic bytes at the start)")
    footer_at = size - len(MAGIC) - _FOOTER_LEN
    if footer_at >= len(MAGIC) and bytes(data[-len(MAGIC) :]) == MAGIC and data[footer_at] == 0x02:
        (length,) = struct.unpack_from("<Q", data, footer_at + 1)
        if length == 20:
            lay.complete = True
            summary_start, _ = struct.unpack_from("<QQ", data, footer_at + 9)
            if 0 < summary_start < footer_at:
                lay.summary = True
                _read_summary(data, summary_start, footer_at, lay)
    if not (lay.complete and lay.summary and lay.chunk_indexes):
        _scan(data, lay)
    return lay


def _read_summary(data: Buffer, start: int, end: int, lay: Layout) -> None:
    at = start
    while at + 9 <= end:
        op, length = struct.unpack_from("<BQ", data, at)
        body = at + 9
        if body + length > end:
            break
        if op == 0x08:
            lay.chunk_indexes += 1
            # chunk index: times, offset, length, message index offsets, lengths, then compression
            (map_len,) = struct.unpack_from("<I", data, body + 32)
            c_at = body + 36 + map_len + 8
            (n,) = struct.unpack_from("<I", data, c_at)
            lay.compression.add(bytes(data[c_at + 4 : c_at + 4 + n]).decode("utf-8", "replace") or "none")
        elif op == 0x0B:
            # statistics: counts, times, then the channel message counts
            (count_len,) = struct.unpack_from("<I", data, body + 42)
            counts = {}
            for k in range(count_len // 10):
                cid, n = struct.unpack_from("<HQ", data, body + 46 + 10 * k)
                counts[cid] = n
            lay.channel_counts = counts
        at = body + length


def _scan(data: Buffer, lay: Layout) -> None:
    """Walk the data section record by record (skipping their bodies)."""
    lay.scanned = True
    size = lay.size
    at = len(MAGIC)
    counts: dict[int, int] = {}
    after_chunk = False
    while True:
        if at + 9 > size:
            if at < size:
                lay.partial = {"kind": "record header", "offset": at, "length": None, "present": size - at}
            break
        op, length = struct.unpack_from("<BQ", data, at)
        body = at + 9
        if op not in OPCODES:
            lay.partial = {"kind": f"unknown record (opcode 0x{op:02x})", "offset": at, "length": length,
                           "present": size - body, "corrupt": True}  # fmt: skip
            break
        if body + length > size:
            lay.partial = {"kind": OPCODES[op], "offset": at, "length": length, "present": size - body}
            if op == 0x06 and size - body >= 16:
                lay.partial["start_ns"], lay.partial["end_ns"] = struct.unpack_from("<QQ", data, body)
            break
        if op == 0x06:
            lay.chunks += 1
            after_chunk = True
            end_ns = struct.unpack_from("<Q", data, body + 8)[0]
            lay.last_time_ns = end_ns if lay.last_time_ns is None else max(lay.last_time_ns, end_ns)
            (n,) = struct.unpack_from("<I", data, body + 28)
            lay.compression.add(bytes(data[body + 32 : body + 32 + n]).decode("utf-8", "replace") or "none")
        elif op == 0x07:
            if after_chunk:
                lay.indexed_chunks += 1
                after_chunk = False
            cid, n_bytes = struct.unpack_from("<HI", data, body)
            counts[cid] = counts.get(cid, 0) + n_bytes // 16
        elif op == 0x05:
            lay.loose_messages += 1
            after_chunk = False
            (cid,) = struct.unpack_from("<H", data, body)
            counts[cid] = counts.get(cid, 0) + 1
            t = struct.unpack_from("<Q", data, body + 6)[0]
            lay.last_time_ns = t if lay.last_time_ns is None else max(lay.last_time_ns, t)
        else:
            after_chunk = False
        at = body + length
        lay.valid_end = at
        if op in (0x0F, 0x02):  # data end, footer
            break
    if lay.indexed_chunks == lay.chunks or lay.loose_messages:
        lay.channel_counts = counts


def loss_warning(path: Path, lay: Layout, read: int, last_ns: int | None, origin_ns: int | None) -> str:
    p = lay.partial or {}
    lost = lay.size - lay.valid_end
    what = f"it ends inside a {p.get('kind', 'record')} at byte {p.get('offset', lay.valid_end)} of {lay.size}"
    msg = f"{path}: truncated MCAP file ({what}); read {read} messages"
    if last_ns is not None and origin_ns is not None:
        msg += f" up to t = {(last_ns - origin_ns) / 1e9:.6g} s"
    msg += f"; lost the last {lost} bytes"
    if "start_ns" in p and origin_ns is not None:
        a, b = (p["start_ns"] - origin_ns) / 1e9, (p["end_ns"] - origin_ns) / 1e9
        msg += f", a chunk of messages from t = {a:.6g} s to {b:.6g} s ({b - a:.6g} s)"
    return msg + ", and anything recorded after it"

