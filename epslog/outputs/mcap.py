"""Writing the estimates as an MCAP file for Foxglove and PlotJuggler, block by block: a topic per column.

Each column but ``time`` is one topic, ``/estimates/<name>`` for an
estimate and ``/log/<name>`` for a channel of the log copied beside them,
with a JSON schema of its own (``jsonschema``, what Foxglove and
PlotJuggler decode without a plug-in) and JSON messages::

    {"timestamp": {"sec": 1700000000, "nsec": 1000000}, "value": 1.25}

one per sample, its log and publish time the sample's instant [ns]: the
log's time origin (where the file it was read from has one, an MCAP file's
first log time say) plus the log's time as read, so that the estimates of
an MCAP log overlay its own topics at the same instants.  ``timestamp`` is
that instant again in Foxglove's time layout; the unit is in the schema (the
``value``'s ``description`` and ``unit``) and in the channel's metadata
(``unit``, ``description``).  A value that is not finite is no message
(JSON has no NaN).

The messages go out as they are made, in log-time order (every topic's
message of a sample, then the next sample's), in zstd chunks of about
:data:`CHUNK_BYTES` of records, so a long log costs memory one block.  The
records are laid out as the ``mcap`` package's ``Writer`` lays them out (the
schemas and channels at the head of the first chunk, a message index per
channel after each chunk, a summary with the schemas, channels, statistics,
chunk indexes and the metadata index, summary offsets, CRCs), but a block's
message records are made at once by arrow and numpy, not one Python call a
message: a Message record is a fixed 31-byte head (:data:`MESSAGE_HEAD`)
followed by the JSON text.  A closed chunk is compressed and written by a
thread of its own while the next rows' records are made.
"""

from __future__ import annotations

import contextlib
import json
import struct
import zlib
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from concurrent.futures import Future, ThreadPoolExecutor
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np

from ..errors import DataError
from ..files import atomic_path

if TYPE_CHECKING:
    from .formats import OutputColumn

_NS = 1_000_000_000
#: Rows whose messages are made at once: a few MB of message records.
BATCH_ROWS = 8_192
#: A chunk is closed with the message that takes its records past this size [bytes] (the mcap Writer's default).
CHUNK_BYTES = 1024 * 1024
#: The chunks' zstd level: on these JSON records level 1 is both faster and smaller than the mcap Writer's 3.
ZSTD_LEVEL = 1
#: The magic bytes that open and close an MCAP file.
MAGIC = b"\x89MCAP0\r\n"
#: A Message record's fields before its data: opcode 0x05, record length, channel id, sequence, log and
#: publish time [ns], little endian and packed (31 bytes).
MESSAGE_HEAD = np.dtype([("opcode", "u1"), ("length", "<u8"), ("channel", "<u2"), ("sequence", "<u4"),
                         ("log_time", "<u8"), ("publish_time", "<u8")])  # fmt: skip
_MESSAGE, _MESSAGE_INDEX, _FOOTER = 0x05, 0x07, 0x02
_INDEX_ENTRY = np.dtype([("log_time", "<u8"), ("offset", "<u8")])


def topic_of(column: OutputColumn) -> str:
    """The topic of ``column``: ``/estimates/driver_torque_est``, ``/log/wheel_velocity``."""
    return f"/{column.group}/{column.name}" if column.group else f"/{column.name}"


def schema_of(column: OutputColumn) -> dict:
    """The JSON schema of ``column``'s messages: a ``timestamp`` ``{sec, nsec}`` and a ``value`` with its unit."""
    unit = f" [{column.unit}]" if column.unit else ""
    stamp = {"type": "object", "title": "time", "description": "the sample's instant, as the message's log time",
             "properties": {"sec": {"type": "integer", "minimum": 0},
                            "nsec": {"type": "integer", "minimum": 0, "maximum": _NS - 1}},
             "required": ["sec", "nsec"]}  # fmt: skip
    value = {"type": "number", "description": f"{column.comment}{unit}", "unit": column.unit}
    return {"title": column.name, "description": f"{column.comment}{unit}", "type": "object",
            "properties": {"timestamp": stamp, "value": value}, "required": ["timestamp", "value"]}  # fmt: skip


def _record(*records) -> bytes:
    """The bytes of ``records`` (the ``mcap`` package's record classes), back to back."""
    from mcap.data_stream import RecordBuilder

    builder = RecordBuilder()
    for r in records:
        r.write(builder)
    return builder.end()


class _DataSection:
    """The file up to its summary: records written at their offsets, messages gathered into zstd chunks.

    ``head`` (the schema and channel records) opens the first chunk's records,
    as the mcap Writer has them.  ``crc`` is the CRC-32 of every byte written
    (the Data End record's data section CRC), ``chunk_indexes`` the summary's
    ChunkIndex records.  A closed chunk is compressed, checked and written by
    one thread of its own (zstd, CRC-32 and the file's write release the GIL)
    while the next batch's records are made: :meth:`add` returns once the
    chunks of the batch before are written, so memory holds two batches'
    records at most.  Between the first chunk and :meth:`drain` only that
    thread writes.
    """

    def __init__(self, fh: BinaryIO, head: bytes):
        import zstandard

        self._fh = fh
        self._head = head
        self._zstd = zstandard.ZstdCompressor(level=ZSTD_LEVEL)
        self._parts: list[tuple[memoryview | bytes, np.ndarray, np.ndarray, np.ndarray]] = []
        self._size = 0
        self._pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="epslog-mcap")
        self._pending: deque[Future] = deque()
        self.at = 0
        self.crc = 0
        self.chunk_indexes: list = []

    def write(self, data: bytes | memoryview) -> int:
        """Write ``data``; its offset in the file [bytes]."""
        at = self.at
        self._fh.write(data)
        self.crc = zlib.crc32(data, self.crc)
        self.at += len(data)
        return at

    def add(self, records: memoryview, ends: np.ndarray, log: np.ndarray, channel: np.ndarray) -> None:
        """Add message records in file order: ``records`` back to back, ``ends`` each one's end in it [bytes].

        ``log`` [ns] and ``channel`` are each message's log time and channel id
        (for the chunk's time span and its message indexes).  A chunk is
        closed after the message that takes it past :data:`CHUNK_BYTES`.
        """
        starts = np.concatenate(([0], ends[:-1]))
        n, i, before = ends.size, 0, len(self._pending)
        while i < n:
            if not self._parts and self._head:
                self._parts.append((self._head, log[:0], channel[:0], ends[:0]))
                self._size, self._head = len(self._head), b""
            base = int(starts[i])
            over = int(np.searchsorted(ends, CHUNK_BYTES - self._size + base, side="right"))
            stop = min(over + 1, n)
            self._parts.append((records[base:int(ends[stop - 1])], log[i:stop], channel[i:stop],
                                starts[i:stop] - base + self._size))  # fmt: skip
            self._size += int(ends[stop - 1]) - base
            i = stop
            if over < n:
                self.close_chunk()
        for _ in range(before):  # the chunks of the batch before
            self._pending.popleft().result()

    def close_chunk(self) -> None:
        """Hand the open chunk, if it has messages, to the writing thread."""
        parts, self._parts, self._size = self._parts, [], 0
        if any(p[1].size for p in parts):
            self._pending.append(self._pool.submit(self._write_chunk, parts))

    def drain(self) -> None:
        """Close the open chunk and wait until every chunk is written (raising what failed in the thread)."""
        self.close_chunk()
        while self._pending:
            self._pending.popleft().result()

    def close(self) -> None:
        """Stop the writing thread, dropping the chunks it has not begun (after an error)."""
        self._pool.shutdown(wait=True, cancel_futures=True)

    def _write_chunk(self, parts: list[tuple[memoryview | bytes, np.ndarray, np.ndarray, np.ndarray]]) -> None:
        """Write a chunk of ``parts`` (records, log times, channels, offsets in the chunk) and its message indexes."""
        from mcap.records import Chunk, ChunkIndex

        log = np.concatenate([p[1] for p in parts])
        channel = np.concatenate([p[2] for p in parts])
        offset = np.concatenate([p[3] for p in parts])
        data = b"".join(p[0] for p in parts)
        packed = self._zstd.compress(data)
        chunk = Chunk(message_start_time=int(log.min()), message_end_time=int(log.max()), uncompressed_size=len(data),
                      uncompressed_crc=zlib.crc32(data), compression="zstd", data=packed)  # fmt: skip
        record = _record(chunk)
        start = self.write(record)
        indexes, offsets = _message_indexes(log, channel, offset)
        at = self.write(indexes)
        self.chunk_indexes.append(ChunkIndex(
            message_start_time=chunk.message_start_time, message_end_time=chunk.message_end_time,
            chunk_start_offset=start, chunk_length=len(record),
            message_index_offsets={cid: at + o for cid, o in offsets.items()}, message_index_length=len(indexes),
            compression="zstd", compressed_size=len(packed), uncompressed_size=len(data)))  # fmt: skip


def _message_indexes(log: np.ndarray, channel: np.ndarray, offset: np.ndarray) -> tuple[bytes, dict[int, int]]:
    """A chunk's MessageIndex records, one per channel in it, and each one's offset in those bytes.

    Each record holds its channel's messages as ``(log time [ns], offset of the
    record in the chunk's records [bytes])``, in file order.
    """
    order = np.argsort(channel, kind="stable")
    ids, counts = np.unique(channel, return_counts=True)
    entries = np.empty(order.size, dtype=_INDEX_ENTRY)
    entries["log_time"], entries["offset"] = log[order], offset[order]
    out, offsets, at = [], {}, 0
    for cid, a, b in zip(ids.tolist(), (np.cumsum(counts) - counts).tolist(), np.cumsum(counts).tolist()):
        body = entries[a:b].tobytes()
        out.append(struct.pack("<BQHI", _MESSAGE_INDEX, 6 + len(body), cid, len(body)) + body)
        offsets[cid] = at
        at += len(out[-1])
    return b"".join(out), offsets


class McapWriter:
    """An open MCAP output: :meth:`write` sends rows as messages (see :func:`open_mcap`)."""

    def __init__(self, section: _DataSection, columns: Sequence[OutputColumn], channel_ids: Sequence[int],
                 origin_ns: int, path: Path):  # fmt: skip
        self._section = section
        self._columns = [c for c in columns if c.name != "time"]
        self._ids = np.asarray(channel_ids, dtype=np.uint16)
        self._sequence = np.zeros(len(self._ids), dtype=np.int64)
        self._origin = int(origin_ns)
        self._path = path
        self._span: tuple[int, int] | None = None
        self.names = tuple(c.name for c in columns)
        self.rows = 0

    def write(self, block: Mapping[str, np.ndarray]) -> None:
        """Send rows: float64 arrays of one length under every column's name, ``time`` [s] among them.

        A long block goes out :data:`BATCH_ROWS` rows at a time: the messages
        of those rows are what memory holds beside the arrays.
        """
        if set(block) != set(self.names):
            raise ValueError(f"columns {sorted(block)} do not match the file's {sorted(self.names)}")
        n = np.asarray(block["time"]).size
        for a in range(0, n, BATCH_ROWS):
            self._send({name: np.asarray(v, dtype=np.float64)[a:a + BATCH_ROWS] for name, v in block.items()})

    @property
    def messages(self) -> int:
        """The messages sent, all channels."""
        return int(self._sequence.sum())

    def counts(self) -> dict[int, int]:
        """The messages sent on each channel that has any, by channel id."""
        return {int(c): int(n) for c, n in zip(self._ids, self._sequence) if n}

    @property
    def span(self) -> tuple[int, int]:
        """The first and last log time sent [ns]; ``(0, 0)`` before any message."""
        return self._span or (0, 0)

    def _send(self, block: Mapping[str, np.ndarray]) -> None:
        time = block["time"]
        ns = self._instants(time)
        finite = np.column_stack([np.isfinite(block[c.name]) for c in self._columns]).reshape(time.size, -1)
        rows, topic = np.nonzero(finite)  # by row, then by topic: log-time order, a sample's topics in column order
        self.rows += time.size
        if not rows.size:
            return
        sent = np.cumsum(finite, axis=0)
        records = _Records(self._records(block, ns, finite, sent).take(topic * time.size + rows))
        self._sequence += sent[-1]
        log = ns[rows].astype(np.uint64)
        lo, hi = int(log.min()), int(log.max())
        self._span = (lo, hi) if self._span is None else (min(self._span[0], lo), max(self._span[1], hi))
        self._section.add(records.data, records.ends, log, self._ids[topic])

    def _records(self, block: Mapping[str, np.ndarray], ns: np.ndarray, finite: np.ndarray, sent: np.ndarray):
        """Every column's Message records of the rows, topic after topic (arrow binary array, ``K * n``).

        A record is its :data:`MESSAGE_HEAD` fields, then the JSON text
        (shortest round-trip floats, by arrow); the rows of a value that is not
        finite get one too, with a placeholder value, for the caller to leave out.
        ``sent`` is the running count of each column's finite values, shape ``(n, K)``.
        """
        import pyarrow as pa
        import pyarrow.compute as pc

        stamps = pc.binary_join_element_wise('{"timestamp":{"sec":', pa.array(ns // _NS).cast(pa.string()),
                                             ',"nsec":', pa.array(ns % _NS).cast(pa.string()), '},"value":', "")
        stamps = stamps.cast(pa.binary())
        stamp_bytes = np.diff(_offsets(stamps))
        head = np.empty((len(self._columns), ns.size), dtype=MESSAGE_HEAD)
        head["opcode"] = _MESSAGE
        head["channel"] = self._ids[:, None]
        head["sequence"] = (self._sequence[:, None] + sent.T - 1).astype(np.uint32)  # u32: wraps
        head["log_time"] = head["publish_time"] = ns
        out = []
        for k, c in enumerate(self._columns):
            text = pa.array(np.where(finite[:, k], block[c.name], 0.0)).cast(pa.string()).cast(pa.binary())
            head["length"][k] = 22 + stamp_bytes + np.diff(_offsets(text)) + 1  # the fields, the JSON text and "}"
            width = head.dtype.itemsize
            heads = pa.Array.from_buffers(pa.binary(), ns.size, [
                None, pa.py_buffer(np.arange(ns.size + 1, dtype=np.int32) * width), pa.py_buffer(head[k].tobytes())])
            out.append(pc.binary_join_element_wise(heads, stamps, text, b"}", b""))
        return pa.concat_arrays(out)

    def _instants(self, time: np.ndarray) -> np.ndarray:
        """The samples' instants [ns]: the origin plus the log's time, refused before 1970 (MCAP's time 0)."""
        ns = self._origin + np.round(time * 1e9).astype(np.int64)
        if ns.size and ns.min() < 0:
            first = float(time[int(np.argmin(ns))])
            raise DataError(f"{self._path}: the log's time {first:.9g} s comes before MCAP's time 0 (an MCAP log "
                            "time counts ns from 0): write .mf4, .parquet or .csv, or read the log with a "
                            "time offset in its map")  # fmt: skip
        return ns


def _offsets(array) -> np.ndarray:
    """The ``len + 1`` offsets of an arrow binary array's items in its data buffer [bytes]."""
    return np.frombuffer(array.buffers()[1], dtype=np.int32, count=len(array) + 1, offset=4 * array.offset)


class _Records:
    """Message records made by arrow: ``data`` their bytes back to back, ``ends`` each one's end in it [bytes]."""

    def __init__(self, array):
        offsets = _offsets(array)
        self.data = memoryview(array.buffers()[2])[int(offsets[0]):int(offsets[-1])]
        self.ends = (offsets[1:] - offsets[0]).astype(np.int64)


def _finish(section: _DataSection, writer: McapWriter, schemas: list, channels: list, meta: list) -> None:
    """Write the Data End record, the summary (with its offsets), the footer and the closing magic.

    The summary holds the schemas, the channels, the Statistics, the chunk
    indexes and the metadata indexes, each group listed by a SummaryOffset;
    the footer's CRC covers the summary and the footer's fields before it.
    """
    from mcap.opcode import Opcode
    from mcap.records import DataEnd, Footer, Statistics, SummaryOffset

    section.write(_record(DataEnd(data_section_crc=section.crc)))
    start, end = writer.span
    stats = Statistics(message_count=writer.messages, schema_count=len(schemas),
                       channel_count=len(channels), attachment_count=0, metadata_count=len(meta),
                       chunk_count=len(section.chunk_indexes), message_start_time=start, message_end_time=end,
                       channel_message_counts=writer.counts())  # fmt: skip
    summary_start = section.at
    groups, offsets, at = [], [], summary_start
    for opcode, records in ((Opcode.SCHEMA, schemas), (Opcode.CHANNEL, channels), (Opcode.STATISTICS, [stats]),
                            (Opcode.CHUNK_INDEX, section.chunk_indexes), (Opcode.METADATA_INDEX, meta)):  # fmt: skip
        if records:
            groups.append(_record(*records))
            offsets.append(SummaryOffset(group_opcode=opcode, group_start=at, group_length=len(groups[-1])))
            at += len(groups[-1])
    summary = b"".join(groups) + _record(*offsets)
    crc = zlib.crc32(struct.pack("<BQQQ", _FOOTER, 20, summary_start, at), zlib.crc32(summary))
    section.write(summary)
    section.write(_record(Footer(summary_start=summary_start, summary_offset_start=at, summary_crc=crc)))
    section.write(MAGIC)


@contextlib.contextmanager
def open_mcap(
    path: str | Path,
    columns: Sequence[OutputColumn],
    *,
    metadata: Mapping[str, str] | None = None,
    origin_ns: int | None = None,
    inputs: Iterable[str | Path] = (),
    into: str | Path | None = None,
) -> Iterator[McapWriter]:
    """Open ``path`` for writing ``columns`` as MCAP topics, block by block, atomically.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.
    columns : sequence of OutputColumn
        ``time`` [s] and the columns, each a topic (:func:`topic_of`).
    metadata : mapping of str to str, optional
        Stored as the metadata record ``epslog``.
    origin_ns : int, optional
        The instant of the log's time 0 [ns]; 0 without one (the log's
        time as read is then the log time).
    inputs : iterable of paths
        Files the output must not overwrite.
    into : path, optional
        A temporary file to write instead, renamed by the caller
        (:func:`epslog.files.atomic_paths`).

    Yields
    ------
    McapWriter
        Call :meth:`McapWriter.write` with each block of rows.
    """
    from mcap.records import Channel, Header, Metadata, MetadataIndex, Schema

    path = Path(path)
    schemas, channels = [], []
    for c in columns:
        if c.name == "time":
            continue
        k = len(schemas) + 1
        schemas.append(Schema(id=k, name=f"epslog.{c.group or 'log'}.{c.name}", encoding="jsonschema",
                              data=json.dumps(schema_of(c)).encode()))  # fmt: skip
        channels.append(Channel(id=k, topic=topic_of(c), message_encoding="json", schema_id=k,
                                metadata={"unit": c.unit, "description": c.comment}))  # fmt: skip
    with atomic_path(path, inputs=inputs, into=into) as tmp, open(tmp, "wb") as fh:
        section = _DataSection(fh, b"".join(_record(s, c) for s, c in zip(schemas, channels)))
        try:
            section.write(MAGIC)
            section.write(_record(Header(profile="", library="epslog")))
            out = McapWriter(section, columns, [c.id for c in channels], 0 if origin_ns is None else origin_ns, path)
            yield out
            section.drain()
            meta = []
            if metadata:
                record = _record(Metadata(name="epslog", metadata={str(k): str(v) for k, v in metadata.items()}))
                meta.append(MetadataIndex(offset=section.write(record), length=len(record), name="epslog"))
            _finish(section, out, schemas, channels, meta)
        finally:
            section.close()
