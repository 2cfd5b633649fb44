"""The record scanner and the check: what a pass over an MCAP file's records tells about it, before a reader sees it.

:func:`read_layout` reads the footer and the summary section when there are
both (a complete file), and otherwise walks the data section record by
record, skipping their bodies: so that a file without a summary, or cut
short, is known before a decoder sees it (how many chunks, whether each has
its message indexes, which record the file ends inside of).
:func:`loss_warning` says what a truncated file lost.

:func:`verify` checks, before either engine reads a byte, everything the
compiled reader trusts: it allocates what a length says and loops on a
chunk it cannot decompress, so one wrong byte could abort the process or
spin it for ever.  Every record of the data section must fit its fields and
the file; every chunk must decompress (to at most its declared size, which
must be sane) to exactly that size and match its CRC where the writer set
one; the records of a chunk without a CRC are walked and must tile it; the
message indexes must point at message records of the chunk, in its time
span (and, in a chunk without CRC, of their channel and log time); the
summary must match its CRC and its records name the chunks and records they
point at.  The cost is one decompression of each chunk, two at a time.

What a damaged file gets, case by case:

* **bytes that are there but wrong** in the data section (an unknown record,
  a length past its record or the file, a chunk that does not decompress or
  does not match its CRC, a record inside a chunk that does not fit it):
  one error, ``corrupt MCAP file (what, at byte N)``: which of its messages
  are right cannot be told;
* **an index that does not match its sound records** (a message index, the
  summary section, the footer's pointer to it): a warning, and the data
  section read record by record by the pure-Python engine without the
  indexes (every message is there);
* **a file cut short** (no footer): read up to the last complete record,
  with a warning saying what was lost (as :func:`loss_warning`); a length
  in the record the file ends inside of is never read.

The pure-Python engine reads only what the check walked: the data section
up to its end (or the last complete record), so no length it reads is
larger than the file.
"""

from __future__ import annotations

import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...errors import InputFileError, a_or_an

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
    summary_start : int
        Where the footer says the summary section starts [byte] (0: none).
    data_end : int
        End of the data section: of its data end record, or of the last
        complete record of a truncated file [byte].
    corrupt : Corrupt or None
        What :func:`verify` found wrong in the data section.
    index_damage : IndexDamage or None
        What it found wrong in the message indexes or the summary section,
        whose records are sound (the file is then read without them).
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
    summary_start: int = 0
    data_end: int = 0
    corrupt: Corrupt | None = None
    index_damage: Corrupt | None = None


def read_layout(path: Path, data: Buffer) -> Layout:
    """The :class:`Layout` of the MCAP file ``path`` whose bytes are ``data`` (a memory map), checked by :func:`verify`."""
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
            if summary_start:
                lay.summary = True
                lay.summary_start = summary_start
    if not lay.complete:
        _scan(data, lay)
        if lay.partial and lay.partial.get("corrupt"):
            return lay
    try:
        verify(data, lay)
    except Corrupt as exc:
        lay.corrupt = Corrupt(exc.what, exc.offset)  # without the traceback: its frames hold views of ``data``
        return lay
    if lay.index_damage is not None:
        lay.summary = False
    elif lay.summary:
        _read_summary(data, lay.summary_start, footer_at, lay)
    if lay.complete and not (lay.summary and lay.chunk_indexes):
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


#: The shortest body of the records whose fields the scan reads [bytes].
_SHORTEST = {0x05: 22, 0x06: 40, 0x07: 6}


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
        if length < _SHORTEST.get(op, 0):
            lay.partial = {"kind": f"{OPCODES[op]} record of {length} bytes", "offset": at, "length": length,
                           "present": size - body, "corrupt": True}  # fmt: skip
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


# the check -----------------------------------------------------------------------------------

#: Most bytes a chunk may declare it decompresses to [bytes] (writers use a few MB).
MAX_CHUNK = 1 << 31
#: The fields of each record kind, in order: fixed-size integers (``B H I Q``), ``s`` a string and ``m`` a
#: map (a uint32 byte count, then the bytes), ``b`` bytes with a uint32 count, ``B8`` with a uint64 count,
#: ``*`` the rest of the record.
_FIELDS = {
    0x01: "s s", 0x02: "Q Q I", 0x03: "H s s b", 0x04: "H H s s m", 0x05: "H I Q Q *", 0x06: "Q Q Q I s B8",
    0x07: "H b", 0x08: "Q Q Q Q m Q s Q Q", 0x09: "Q Q s s B8 I", 0x0A: "Q Q Q Q Q s s",
    0x0B: "Q H I I I I Q Q m", 0x0C: "s m", 0x0D: "Q Q s", 0x0E: "B Q Q", 0x0F: "I",
}  # fmt: skip
_SIZES = {"B": 1, "H": 2, "I": 4, "Q": 8}


class Corrupt(Exception):
    """A record of an MCAP file that cannot be what it says: what is wrong, and the byte it starts at."""

    def __init__(self, what: str, offset: int):
        super().__init__(what)
        self.what, self.offset = what, offset


class IndexDamage(Corrupt):
    """A message index or summary record that does not match the records it indexes (which are sound)."""


def _fields(data: Buffer, op: int, body: int, end: int, at: int) -> list[int]:
    """The fixed-size fields and the offsets of the variable ones of the record at ``at``; raises :class:`Corrupt`."""
    out = []
    p = body
    for f in _FIELDS[op].split():
        if f == "*":
            out.append(p)
            p = end
            continue
        if f in _SIZES:
            n = _SIZES[f]
            if p + n > end:
                raise Corrupt(f"{a_or_an(OPCODES[op])} record too short for its fields", at)
            out.append(int.from_bytes(data[p : p + n], "little"))
            p += n
            continue
        width = 8 if f == "B8" else 4
        if p + width > end:
            raise Corrupt(f"{a_or_an(OPCODES[op])} record too short for its fields", at)
        n = int.from_bytes(data[p : p + width], "little")
        if p + width + n > end:
            raise Corrupt(f"{a_or_an(OPCODES[op])} record whose field of {n} bytes runs past its end", at)
        if f == "m":
            _map(data, p + width, p + width + n, at, op)
        out.append(p + width)
        out.append(n)
        p += width + n
    if p > end:
        raise Corrupt(f"{a_or_an(OPCODES[op])} record too short for its fields", at)
    return out


def _map(data: Buffer, start: int, end: int, at: int, op: int) -> None:
    """Check the entries of a map field: ``uint16 -> uint64`` (10 bytes each) or ``string -> string``."""
    if op in (0x08, 0x0B):
        if (end - start) % 10:
            raise Corrupt(f"{a_or_an(OPCODES[op])} record whose map is not of 10-byte entries", at)
        return
    p = start
    while p < end:
        for _ in range(2):
            if p + 4 > end:
                raise Corrupt(f"{a_or_an(OPCODES[op])} record whose map is cut short", at)
            n = int.from_bytes(data[p : p + 4], "little")
            p += 4 + n
            if p > end:
                raise Corrupt(f"{a_or_an(OPCODES[op])} record whose map entry runs past the map", at)


def _walk(
    data: Buffer, start: int, stop: int, ops: tuple[int, ...], where: str, until: int | None = None
) -> list[tuple[int, int, int, list]]:
    """The records tiling ``data[start:stop]`` exactly (or up to one of kind ``until``), each ``(offset, opcode,
    end, fields)``; only ``ops`` allowed."""
    out = []
    at = start
    while at < stop and not (out and out[-1][1] == until):
        if at + 9 > stop:
            raise Corrupt(f"a record header cut short {where}", at)
        op, length = struct.unpack_from("<BQ", data, at)
        if op not in ops:
            name = OPCODES.get(op, f"opcode 0x{op:02x}")
            raise Corrupt(f"a record of kind '{name}' where none can be {where}", at)
        end = at + 9 + length
        if end > stop:
            raise Corrupt(f"{a_or_an(OPCODES[op])} record of {length} bytes that runs past its end {where}", at)
        if op == 0x05:  # the commonest record, fixed fields only: its length is all there is to check
            if length < 22:
                raise Corrupt("a message record too short for its fields", at)
            out.append((at, op, end, None))
        else:
            out.append((at, op, end, _fields(data, op, at + 9, end, at)))
        at = end
    return out


def verify(data: Buffer, lay: Layout) -> None:
    """Check what the compiled reader trusts before it sees the file; fills ``lay.data_end``, ``lay.index_damage``.

    Every record of the data section must fit its fields and the file;
    every chunk must decompress to the size it declares, match its CRC
    (where the writer set one) and hold records that tile it exactly, with
    its message indexes pointing at messages of their channel and time;
    the summary's records must fit the summary, and its chunk indexes and
    offsets point at the records they name.

    Raises
    ------
    Corrupt
        Bytes of the data section that are there but wrong.
    """
    footer_at = lay.size - len(MAGIC) - _FOOTER_LEN
    stop = footer_at if lay.complete else lay.valid_end
    records = _walk(data, len(MAGIC), stop, tuple(op for op in OPCODES if op != 0x02), "in the data section", 0x0F)
    if not records and not lay.complete:
        lay.data_end = len(MAGIC)
        return  # cut inside its first record: nothing but the truncation to tell
    if not records or records[0][1] != 0x01:
        raise Corrupt("no header record at the start", len(MAGIC))
    if lay.complete and records[-1][1] != 0x0F:
        raise Corrupt("a data section without its data end record", records[-1][0])
    chunks: dict[int, tuple] = {}
    indexes: dict[int, list] = {}
    last_chunk = None
    damage = None
    for at, op, end, f in records:
        lay.data_end = end
        if op == 0x06:
            chunks[at] = (end, f)
            indexes[at] = []
            last_chunk = at
        elif op == 0x07:
            if f[2] % 16 or last_chunk is None:
                damage = damage or IndexDamage("a message index of entries not of 16 bytes, or of no chunk", at)
                continue
            entries = np.frombuffer(data, "<u8", count=f[2] // 8, offset=f[1]).reshape(-1, 2)
            indexes[last_chunk].append((at, f[0], entries))
        else:
            last_chunk = None
    damage = _check_chunks(data, chunks, indexes) or damage
    if lay.complete and lay.summary and damage is None and lay.summary_start != lay.data_end:
        damage = IndexDamage(f"a footer whose summary start (byte {lay.summary_start}) is not where the data "
                             "section ends", lay.size - len(MAGIC) - _FOOTER_LEN)  # fmt: skip
    if lay.complete and lay.summary and damage is None:
        try:
            _check_summary(data, lay, footer_at, chunks, indexes, {at: (op, end) for at, op, end, _ in records})
        except Corrupt as exc:
            damage = IndexDamage(exc.what, exc.offset)
    lay.index_damage = damage


def _check_chunks(data: Buffer, chunks: dict[int, tuple], indexes: dict[int, list]) -> IndexDamage | None:
    """:func:`_check_chunk` of every chunk, two at a time (the decompressors release the GIL).

    Raises the first :class:`Corrupt` chunk; returns the first damaged message index of a sound chunk.
    """
    if not chunks:
        return None
    from concurrent.futures import ThreadPoolExecutor

    def one(at: int) -> Corrupt | None:
        try:
            try:
                _check_chunk(data, at, chunks[at][1], indexes[at])
            except IndexDamage as exc:
                found = IndexDamage(exc.what, exc.offset)
                _check_chunk(data, at, chunks[at][1], [])  # the chunk itself, record by record
                return found
        except Corrupt as exc:
            return Corrupt(exc.what, exc.offset)
        return None

    if len(chunks) == 1:
        bad = [one(at) for at in chunks]
    else:
        with ThreadPoolExecutor(2) as pool:
            bad = list(pool.map(one, chunks))
    first = next((exc for exc in bad if exc is not None and not isinstance(exc, IndexDamage)), None)
    if first is not None:
        raise Corrupt(first.what, first.offset)  # a new one: raising ``first`` would tie it to this frame
    return next((exc for exc in bad if exc is not None), None)


def _decompress(data: Buffer, at: int, f: list) -> tuple[Buffer, bool]:
    """The records of the chunk at ``at`` (fields ``f``), decompressed and checked against its size and CRC (and
    whether there was one)."""
    _, _, usize, crc, c_at, c_n, r_at, r_n = f
    comp = bytes(data[c_at : c_at + c_n])
    raw = data[r_at : r_at + r_n]
    if usize > MAX_CHUNK:
        raise Corrupt(f"a chunk that declares {usize} uncompressed bytes", at)
    try:
        if comp == b"":
            out = raw
        elif comp == b"zstd":
            import zstandard

            out = zstandard.ZstdDecompressor().decompress(raw, max_output_size=usize)
        elif comp == b"lz4":
            import lz4.frame

            out = lz4.frame.LZ4FrameDecompressor().decompress(raw, max_length=usize + 1)
        else:
            shown = comp[:16].decode("ascii", "replace").encode("unicode_escape").decode("ascii")
            raise Corrupt(f"a chunk compressed with unknown '{shown}'", at)
    except Corrupt:
        raise
    except Exception as exc:  # the decompressors raise their own kinds (zstd.ZstdError, RuntimeError)
        raise Corrupt(f"a {comp.decode()} chunk that does not decompress ({str(exc)[:80]})", at) from None
    if len(out) != usize:
        raise Corrupt(f"a chunk of {len(out)} uncompressed bytes that declares {usize}", at)
    if crc and zlib.crc32(out) != crc:
        raise Corrupt("a chunk whose records do not match its CRC", at)
    return out, bool(crc)


def _u(buf: np.ndarray, pos: np.ndarray, width: int) -> np.ndarray:
    """The little-endian unsigned integers of ``width`` bytes at ``pos`` in ``buf``."""
    return np.ascontiguousarray(buf[pos[:, None] + np.arange(width)]).view(f"<u{width}")[:, 0]


def _check_chunk(data: Buffer, at: int, f: list, indexes: list) -> None:
    """A chunk's records: they tile it; its message indexes point at messages of their channel and time span.

    Records that match the chunk's CRC are the writer's: of those only the
    message indexes are checked, that each points at a message record
    within the chunk, in its time span.
    """
    out, vouched = _decompress(data, at, f)
    buf = np.frombuffer(out, dtype=np.uint8)
    n = buf.size
    if not indexes or not sum(len(e) for _, _, e in indexes):
        if not vouched:
            _inner(out, 0, n, at)
        return
    offs = np.concatenate([e[:, 1] for _, _, e in indexes])
    times = np.concatenate([e[:, 0] for _, _, e in indexes])
    if int(times.min()) < f[0] or int(times.max()) > f[1]:
        raise IndexDamage(f"messages outside the time span of the chunk at byte {at}", indexes[0][0])
    if vouched:
        if int(offs.max()) > n - 31 or bool((buf[offs.astype(np.int64)] != 0x05).any()):
            raise IndexDamage(f"a message index that does not match the messages of the chunk at byte {at}",
                              indexes[0][0])  # fmt: skip
        return
    chans = np.concatenate([np.full(len(e), cid, dtype=np.uint64) for _, cid, e in indexes])
    if int(offs.max()) > n - 31:
        raise IndexDamage(f"a message index pointing past the end of the chunk at byte {at}", indexes[0][0])
    order = np.argsort(offs, kind="stable")
    offs, times, chans = offs[order].astype(np.int64), times[order], chans[order]
    lengths = _u(buf, offs + 1, 8)
    bad = (buf[offs] != 0x05) | (lengths < 22) | (lengths > np.uint64(n)) | (_u(buf, offs + 9, 2) != chans)
    bad |= _u(buf, offs + 15, 8) != times
    if bad.any() or (len(offs) > 1 and not np.all(np.diff(offs) > 0)):
        raise IndexDamage(f"a message index that does not match the messages of the chunk at byte {at}",
                          indexes[0][0])
    ends = offs + 9 + lengths.astype(np.int64)
    if int(ends[-1]) > n or np.any(ends[:-1] > offs[1:]):
        raise Corrupt("a message record that runs past its end in the chunk", at)
    gaps = np.flatnonzero(ends[:-1] < offs[1:])
    spans = [(0, int(offs[0]))] + [(int(ends[i]), int(offs[i + 1])) for i in gaps] + [(int(ends[-1]), n)]
    for a, b in spans:
        if a < b:
            _inner(out, a, b, at)


def _inner(out: Buffer, start: int, stop: int, at: int) -> None:
    """:func:`_walk` of the records ``out[start:stop]`` of the chunk at ``at``: schemas, channels, messages."""
    try:
        _walk(out, start, stop, (0x03, 0x04, 0x05), "in the chunk")
    except Corrupt as exc:
        what = f"{exc.what} (byte {exc.offset} of its uncompressed records)"
    else:
        return
    raise Corrupt(what, at)


#: The record kinds a summary section may hold.
_SUMMARY_OPS = (0x03, 0x04, 0x08, 0x0A, 0x0B, 0x0D, 0x0E)


def _check_summary(data: Buffer, lay: Layout, footer_at: int, chunks: dict, indexes: dict, data_records: dict) -> None:
    """The summary's records fit it (and its CRC, where set); its indexes and offsets name the records they point at."""
    start = lay.summary_start
    summary_offsets, crc = struct.unpack_from("<QI", data, footer_at + 17)
    if crc and zlib.crc32(data[start : footer_at + 25]) != crc:
        raise Corrupt("a summary section that does not match its CRC", start)
    records = _walk(data, start, footer_at, _SUMMARY_OPS, "in the summary section")
    starts = {at: op for at, op, _, _ in records}
    if summary_offsets and starts.get(summary_offsets) != 0x0E:
        raise Corrupt(f"a footer whose summary offsets (byte {summary_offsets}) are no summary offset record", footer_at)
    for at, op, _, f in records:
        if op == 0x08:
            _check_chunk_index(data, at, f, chunks, indexes)
        elif op in (0x0A, 0x0D):
            target = data_records.get(f[0])
            if target is None or target[0] != (0x09 if op == 0x0A else 0x0C) or target[1] - f[0] != f[1]:
                raise Corrupt(f"an {OPCODES[op]} that points at no {OPCODES[op - 1]} record", at)
        elif op == 0x0E:
            group, g_start, g_len = f
            if (g_len and starts.get(g_start) != group) or g_start + g_len > footer_at:
                raise Corrupt("a summary offset that points at no group of its records", at)


def _check_chunk_index(data: Buffer, at: int, f: list, chunks: dict, indexes: dict) -> None:
    """A chunk index names a chunk of the data section: its offset, length, sizes, compression, message indexes."""
    _, _, c_start, c_len, m_at, m_n, _, c_at, c_n, comp_size, usize = f
    chunk = chunks.get(c_start)
    if chunk is None:
        raise Corrupt(f"a chunk index that points at no chunk (byte {c_start})", at)
    end, cf = chunk
    same = (end - c_start == c_len and cf[2] == usize and cf[7] == comp_size
            and bytes(data[c_at : c_at + c_n]) == bytes(data[cf[4] : cf[4] + cf[5]]))  # fmt: skip
    named = {int(o): int(cid) for cid, o in (struct.unpack_from("<HQ", data, m_at + 10 * k) for k in range(m_n // 10))}
    have = {mi_at: cid for mi_at, cid, _ in indexes[c_start]}
    if not same or any(have.get(o) != cid for o, cid in named.items()):
        raise Corrupt(f"a chunk index that does not match the chunk at byte {c_start}", at)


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

