"""MCAP reader: JSON, protobuf and ROS 2 (CDR) messages, one clock per topic.

A signal is addressed by its message path, ``/topic.field.subfield`` (the
form Foxglove users know; ``[i]`` indexes an array field).  Its time is the
message log time by default; ``time_source`` picks the publish time, the
message's header stamp (``header``: ``header.stamp`` of ROS 2 messages,
``timestamp`` of Foxglove schemas) or any time field of the message
(``header.stamp``, ``stamp``, ...).  A time field is a ``{sec, nanosec}``
(also ``secs``/``seconds`` and ``nsec``/``nanos``) struct, an integer count
of nanoseconds or a float in seconds.  Times are made relative to the first
message of the topics read; the absolute origin is kept in the metadata.

Messages are read in log-time order, as MCAP readers do (a file may store
them out of order).  Two messages of a topic with the same time are an
error, unless ``sort`` drops the later ones.

Two engines decode the file:

* the compiled MCAP reader of rerun-sdk (:class:`rerun.chunk.McapReader`),
  which decodes protobuf and ROS 2 messages into Arrow, and hands over JSON
  messages as raw bytes that pyarrow's JSON parser reads in bulk: this is
  the fast path, for chunked files (what ROS 2, Foxglove and the ``mcap``
  libraries write), with or without a summary section;
* the pure-Python ``mcap`` reader with the ``mcap-protobuf-support`` and
  ``mcap-ros2-support`` decoders, for files rerun cannot read (messages
  outside chunks, chunks without message indexes and no summary) and as a
  check when rerun returns fewer messages than the file declares.

A truncated file (no footer) is read up to the damage, with a warning that
says how many bytes, and which span of messages, were lost.
"""

from __future__ import annotations

import contextlib
import json
import mmap
import os
import re
import struct
import sys
import tempfile
from collections.abc import Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path

import numpy as np

from ..align.series import Clock
from ..errors import ChannelError, DataError, EpslogError, InputFileError, did_you_mean
from .source import Signal, Source

MAGIC = b"\x89MCAP0\r\n"
_OP = {
    0x01: "header", 0x02: "footer", 0x03: "schema", 0x04: "channel", 0x05: "message", 0x06: "chunk",
    0x07: "message index", 0x08: "chunk index", 0x09: "attachment", 0x0A: "attachment index",
    0x0B: "statistics", 0x0C: "metadata", 0x0D: "metadata index", 0x0E: "summary offset", 0x0F: "data end",
}  # fmt: skip
_FOOTER_LEN = 1 + 8 + 20
#: The supported message encodings and the rerun decoder of each.
ENCODINGS = {"json": "raw", "protobuf": "protobuf", "cdr": "ros2_reflection"}
TIME_SOURCES = ("log", "publish", "header")
_STAMP_CANDIDATES = ("header.stamp", "timestamp", "header.timestamp", "stamp")
_SEC = ("sec", "secs", "seconds")
_NSEC = ("nanosec", "nsec", "nanos", "nanoseconds", "nsecs")


# --- file layout --------------------------------------------------------------------------------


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


def _read_layout(path: Path, data) -> Layout:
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


def _read_summary(data, start: int, end: int, lay: Layout) -> None:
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


def _scan(data, lay: Layout) -> None:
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
        if op not in _OP:
            lay.partial = {"kind": f"unknown record (opcode 0x{op:02x})", "offset": at, "length": length,
                           "present": size - body, "corrupt": True}  # fmt: skip
            break
        if body + length > size:
            lay.partial = {"kind": _OP[op], "offset": at, "length": length, "present": size - body}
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


def _loss_warning(path: Path, lay: Layout, read: int, last_ns: int | None, origin_ns: int | None) -> str:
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


# --- decoded topics -----------------------------------------------------------------------------


@dataclass
class Topic:
    """A topic of the file.

    Attributes
    ----------
    name : str
        The topic.
    encoding : str
        Message encoding (``json``, ``protobuf``, ``cdr``, ...).
    schema : str
        Schema name.
    count : int or None
        Messages the file declares for it.
    """

    name: str
    encoding: str
    schema: str
    count: int | None = None
    ids: list[int] = field(default_factory=list)


@dataclass(eq=False)
class TopicData:
    """The decoded messages of one topic, in log-time order.

    Attributes
    ----------
    log_ns, publish_ns : ndarray of int64, shape (n,)
        Log and publish times [ns].
    messages : pyarrow.ChunkedArray
        One struct per message.
    """

    log_ns: np.ndarray
    publish_ns: np.ndarray
    messages: object


def _escape_re2(text: str) -> str:
    return "".join("\\" + c if (c.isascii() and not c.isalnum() and c not in "_ ") else c for c in text)


@contextlib.contextmanager
def _stderr_to_void():
    """Silence what the compiled reader logs on fd 2 (its own warnings on recovery)."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    with tempfile.TemporaryFile() as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield
        finally:
            os.dup2(saved, 2)
            os.close(saved)


def _binary_view(arr):
    """A list<uint8> array as a binary array (no copy)."""
    import pyarrow as pa

    values = arr.values
    offsets = arr.offsets
    return pa.Array.from_buffers(
        pa.binary(),
        len(arr),
        [None, offsets.buffers()[1].slice(offsets.offset * 4), values.buffers()[1].slice(values.offset)],
    )


def _json_schema_for(paths: Sequence[str]):
    """An Arrow schema with just the fields ``paths`` name (numbers as float64)."""
    import pyarrow as pa

    tree: dict = {}
    for path in paths:
        node = tree
        toks = _tokens(path)
        for k, tok in enumerate(toks):
            key = ("[]",) if isinstance(tok, int) else tok
            if k == len(toks) - 1:
                if node.get(key) is not None:
                    return None  # a field both a number and a container: let the parser infer
                node[key] = None
            else:
                child = node.get(key, {})
                if child is None:
                    return None
                node[key] = child
                node = child
    def build(node):
        if node is None:
            return pa.float64()
        if ("[]",) in node:
            if len(node) > 1:
                raise ValueError
            return pa.list_(build(node[("[]",)]))
        return pa.struct([pa.field(k, build(v)) for k, v in node.items()])

    try:
        typ = build(tree)
    except ValueError:
        return None
    return pa.schema(list(typ)) if pa.types.is_struct(typ) else None


def _parse_json(path: Path, topic: str, blobs: list, fields: Sequence[str] | None = None) -> object:
    """JSON messages (binary arrays, one message each) into one struct per message.

    With ``fields`` (field paths), only those are parsed into columns (the
    others are skipped, which is faster); a field missing from every message
    then makes the parser infer the whole schema, so that the error about it
    can list the fields there are.
    """
    import pyarrow as pa
    import pyarrow.json as pj

    pieces = []
    biggest = 1
    count = 0
    for arr in blobs:
        if len(arr) == 0:
            continue
        offs = np.frombuffer(arr.buffers()[1], dtype=np.int32, count=len(arr) + 1, offset=4 * arr.offset)
        lengths = np.diff(offs)
        if np.any(lengths == 0):
            i = count + int(np.flatnonzero(lengths == 0)[0])
            raise DataError(f"{path}: topic '{topic}', message {i + 1}: empty message, not JSON")
        start, stop = int(offs[0]), int(offs[-1])
        body = np.frombuffer(arr.buffers()[2], dtype=np.uint8, count=stop - start, offset=start)
        if body.size and (body.max() >= 0x0A) and (np.count_nonzero(body == 10) or np.count_nonzero(body == 13)):
            # JSON allows white space anywhere outside strings, and newlines only there
            body = body.copy()
            body[(body == 10) | (body == 13)] = 32
        pieces.append(body)
        pieces.append(np.frombuffer(b"\n", dtype=np.uint8))
        biggest = max(biggest, body.size + 1)
        count += len(arr)
    if not count:
        return pa.chunked_array([], type=pa.struct([]))
    buf = pa.py_buffer(np.concatenate(pieces))
    # Each piece is the messages of one chunk back to back ("{..}{..}"): pyarrow's
    # parser reads consecutive values in a block, blocks end at newlines.
    options = pj.ReadOptions(block_size=max(biggest, 1 << 20))
    schema = _json_schema_for(fields) if fields else None
    table = None
    if schema is not None:
        try:
            table = pj.read_json(pa.BufferReader(buf), read_options=options,
                                 parse_options=pj.ParseOptions(explicit_schema=schema, unexpected_field_behavior="ignore"))  # fmt: skip
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            table = None
        if table is not None and any(_all_null(table.column(i)) for i in range(table.num_columns)):
            table = None  # a field no message has: infer, to say which there are
    if table is None:
        try:
            table = pj.read_json(pa.BufferReader(buf), read_options=options)
        except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
            table = None
    if table is None or table.num_rows != count:
        _find_bad_json(path, topic, blobs)
        raise DataError(f"{path}: topic '{topic}': the JSON messages could not be read as one table")
    return table.to_struct_array()


def _all_null(col) -> bool:
    import pyarrow as pa
    import pyarrow.compute as pc

    if col.null_count == len(col):
        return True
    if pa.types.is_struct(col.type):
        return any(_all_null(pc.struct_field(col, [f.name])) for f in col.type)
    return False


def _find_bad_json(path: Path, topic: str, blobs: list) -> None:
    i = 0
    for arr in blobs:
        for value in arr.to_pylist():
            try:
                obj = json.loads(value)
            except (ValueError, UnicodeDecodeError) as exc:
                raise DataError(f"{path}: topic '{topic}', message {i + 1}: not valid JSON ({exc})") from None
            if not isinstance(obj, dict):
                raise DataError(f"{path}: topic '{topic}', message {i + 1}: a JSON {type(obj).__name__}, not an object")
            i += 1


def _sorted(data: TopicData) -> TopicData:
    if data.log_ns.size > 1 and np.any(np.diff(data.log_ns) < 0):
        import pyarrow as pa

        order = np.argsort(data.log_ns, kind="stable")
        return TopicData(data.log_ns[order], data.publish_ns[order], data.messages.take(pa.array(order)))
    return data


#: Decode files of more messages than this in two time slices at once (rerun's
#: reader runs on one core; two readers of half the time span each use two).
_PARALLEL_MESSAGES = 200_000


def _read_rerun(
    path: Path, topics: dict[str, Topic], *, recover: bool, fields: dict[str, list[str]] | None = None
) -> dict[str, TopicData]:
    """Decode ``topics`` with rerun's compiled MCAP reader.

    ``fields`` names, per JSON topic, the only fields needed (see
    :func:`_parse_json`); all are parsed for topics it leaves out.
    """
    from concurrent.futures import ThreadPoolExecutor

    import pyarrow as pa
    from rerun.chunk import McapReader
    from rerun_bindings import escape_entity_path_part

    def entity(topic: str) -> str:
        return "/" + "/".join(escape_entity_path_part(p) for p in topic.split("/") if p)

    def reader(names):
        return McapReader(
            str(path),
            timeline_type="duration_ns",
            decoders=sorted(set(ENCODINGS.values())),
            include_topic_regex=[f"^{_escape_re2(n)}$" for n in names],
            recover=recover,
        )

    def scan(names, bounds):
        wanted = {entity(n): n for n in names}
        parts: dict[str, list] = {n: [] for n in names}
        stream = reader(names).stream(start_time_ns=bounds[0], end_time_ns=bounds[1]) if bounds else reader(names).stream()
        for chunk in stream:
            if chunk.is_static or chunk.num_rows == 0:
                continue
            name = wanted.get(chunk.entity_path)
            if name is None:
                continue
            rb = chunk.to_record_batch()
            cols = rb.schema.names
            comp = [c for c in cols if c.endswith(":message") or c == "McapMessage:data"]
            if "message_log_time" not in cols or len(comp) != 1:
                continue
            msgs = rb.column(comp[0])
            flat = msgs.flatten()
            if len(flat) != len(msgs):
                raise InputFileError(f"{path}: topic '{name}': the reader returned {len(flat)} messages for {len(msgs)} rows")
            log = rb.column("message_log_time").view(pa.int64()).to_numpy(zero_copy_only=False)
            pub = rb.column("message_publish_time").view(pa.int64()).to_numpy(zero_copy_only=False) \
                if "message_publish_time" in cols else log  # fmt: skip
            parts[name].append((log, pub, flat, comp[0] == "McapMessage:data"))
        return parts

    by_entity: dict[str, list[str]] = {}
    for name in topics:
        by_entity.setdefault(entity(name), []).append(name)
    # topics whose entity paths coincide ("/a" and "a/") are read one at a time
    passes = [[names[0] for names in by_entity.values() if len(names) == 1]]
    passes += [[n] for names in by_entity.values() if len(names) > 1 for n in names]
    out: dict[str, TopicData] = {}
    ctx = _stderr_to_void() if recover else contextlib.nullcontext()
    with ctx:
        for names in passes:
            if not names:
                continue
            heavy = sum(topics[n].count or 0 for n in names)
            if heavy > _PARALLEL_MESSAGES and not recover:
                lo, hi = reader(names).time_bounds()
                mid = lo + (hi + 1 - lo) // 2
                with ThreadPoolExecutor(2) as pool:
                    halves = list(pool.map(lambda b: scan(names, b), [(lo, mid), (mid, hi + 1)]))
                parts = {n: halves[0][n] + halves[1][n] for n in names}
            else:
                parts = scan(names, None)
            for name, chunks in parts.items():
                if not chunks:
                    continue
                log = np.concatenate([c[0] for c in chunks]).astype(np.int64, copy=False)
                pub = np.concatenate([c[1] for c in chunks]).astype(np.int64, copy=False)
                if chunks[0][3]:
                    want = fields.get(name) if fields else None
                    messages = _parse_json(path, name, [_binary_view(c[2]) for c in chunks], want)
                else:
                    messages = pa.chunked_array([c[2] for c in chunks])
                out[name] = _sorted(TopicData(log, pub, messages))
    return out


def _proto_to_dict(msg) -> dict:
    out = {}
    for f in msg.DESCRIPTOR.fields:
        value = getattr(msg, f.name)
        repeated = f.is_repeated if hasattr(f, "is_repeated") else f.label == f.LABEL_REPEATED
        if f.message_type is not None and f.message_type.GetOptions().map_entry:
            out[f.name] = None  # maps have no column form; not signals
        elif f.message_type is not None:
            out[f.name] = [_proto_to_dict(v) for v in value] if repeated else _proto_to_dict(value)
        else:
            out[f.name] = list(value) if repeated else value
    return out


def _ros_to_dict(obj):
    if hasattr(obj, "__slots__"):
        return {k: _ros_to_dict(getattr(obj, k)) for k in obj.__slots__}
    if isinstance(obj, (list, tuple)):
        return [_ros_to_dict(v) for v in obj]
    return obj


def _read_python(path: Path, wanted: set[str] | None, lay: Layout) -> tuple[dict[str, Topic], dict[str, TopicData], dict]:
    """Decode with the pure-Python ``mcap`` reader, up to any damage.

    Returns the topics, the decoded messages of those in ``wanted`` (all if
    ``None``) and what went wrong, if anything: ``{"error": ..., "read": n,
    "last_ns": t}``.
    """
    import pyarrow as pa
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import StreamReader
    from mcap_protobuf.decoder import DecoderFactory as ProtobufDecoders
    from mcap_ros2.decoder import DecoderFactory as Ros2Decoders

    factories = [ProtobufDecoders(), Ros2Decoders()]
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    decoders: dict[int, object] = {}
    rows: dict[str, tuple[list, list, list]] = {}
    topics: dict[str, Topic] = {}
    damage: dict = {}
    read = 0
    last_ns = None
    with open(path, "rb") as fh:
        try:
            for record in StreamReader(fh, skip_magic=False).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record
                elif isinstance(record, Channel):
                    channels[record.id] = record
                    schema = schemas.get(record.schema_id)
                    t = topics.setdefault(record.topic, Topic(record.topic, record.message_encoding,
                                                              schema.name if schema else "", 0))  # fmt: skip
                    t.ids.append(record.id)
                elif isinstance(record, Message):
                    ch = channels.get(record.channel_id)
                    if ch is None:
                        raise InputFileError(f"{path}: a message refers to channel {record.channel_id}, never declared")
                    topics[ch.topic].count += 1
                    read += 1
                    last_ns = record.log_time if last_ns is None else max(last_ns, record.log_time)
                    if wanted is not None and ch.topic not in wanted:
                        continue
                    dec = decoders.get(ch.id)
                    if dec is None:
                        dec = _python_decoder(path, ch, schemas.get(ch.schema_id), factories)
                        decoders[ch.id] = dec
                    bucket = rows.setdefault(ch.topic, ([], [], []))
                    bucket[0].append(record.log_time)
                    bucket[1].append(record.publish_time)
                    try:
                        bucket[2].append(dec(record.data))
                    except EpslogError:
                        raise
                    except Exception as exc:  # the decoders raise many kinds
                        n = len(bucket[2]) + 1
                        raise DataError(f"{path}: topic '{ch.topic}', message {n}: cannot decode it: {exc}") from None
        except EpslogError:
            raise
        except Exception as exc:  # truncated or corrupt: keep what was read
            damage = {"error": str(exc).splitlines()[0] if str(exc) else type(exc).__name__}
    damage.update(read=read, last_ns=last_ns)
    out = {}
    for name, (log, pub, msgs) in rows.items():
        try:
            arr = pa.chunked_array([pa.array(msgs)])
        except (pa.ArrowInvalid, pa.ArrowTypeError) as exc:
            raise DataError(f"{path}: topic '{name}': its messages are not all of one type ({exc})") from None
        out[name] = _sorted(TopicData(np.array(log, dtype=np.int64), np.array(pub, dtype=np.int64), arr))
    return topics, out, damage


def _python_decoder(path: Path, ch, schema, factories):
    enc = ch.message_encoding
    if enc == "json":

        def decode(data: bytes) -> dict:
            obj = json.loads(data)
            if not isinstance(obj, dict):
                raise ValueError(f"a JSON {type(obj).__name__}, not an object")
            return obj

        return decode
    for factory in factories:
        dec = factory.decoder_for(enc, schema)
        if dec is not None:
            return (lambda data: _proto_to_dict(dec(data))) if enc == "protobuf" else (lambda data: _ros_to_dict(dec(data)))
    raise InputFileError(
        f"{path}: topic '{ch.topic}': message encoding '{enc}' with schema encoding "
        f"'{schema.encoding if schema else 'none'}' is not supported (json, protobuf, cdr with ros2msg schemas)"
    )


# --- fields -------------------------------------------------------------------------------------

_TOKEN = re.compile(r"\.?([^.\[\]]+)|\[(\d+)\]")


def _tokens(path: str) -> list[str | int]:
    out: list[str | int] = []
    pos = 0
    while pos < len(path):
        m = _TOKEN.match(path, pos)
        if not m:
            raise ChannelError(f"'{path}' is not a field path (name.name[index])")
        out.append(m.group(1) if m.group(1) is not None else int(m.group(2)))
        pos = m.end()
    return out


def _is_number_type(typ) -> bool:
    import pyarrow as pa

    return pa.types.is_integer(typ) or pa.types.is_floating(typ) or pa.types.is_boolean(typ)


def leaves(typ, prefix: str = "") -> list[tuple[str, str]]:
    """``(path, type)`` of every field of a struct type; arrays are listed as ``field[]``."""
    import pyarrow as pa

    out = []
    for f in typ:
        path = f"{prefix}.{f.name}"
        if pa.types.is_struct(f.type):
            out.extend(leaves(f.type, path))
        elif pa.types.is_list(f.type) or pa.types.is_large_list(f.type) or pa.types.is_fixed_size_list(f.type):
            out.append((path + "[]", str(f.type.value_type)))
        else:
            out.append((path, str(f.type)))
    return out


# --- the source ---------------------------------------------------------------------------------


class McapSource(Source):
    """An MCAP file (see the module docstring).

    Parameters
    ----------
    path : Path
        The file.
    time_source : str, optional
        ``log`` (default), ``publish``, ``header`` or a field path.
    notes : list of str
        Warnings for the user are appended here (and given by the caller).
    """

    format = "mcap"

    def __init__(self, path: Path, *, time_source: str | None = None, notes: list[str] | None = None):
        self.path = path
        self.time_source = (time_source or "log").strip()
        if self.time_source.startswith("."):
            self.time_source = self.time_source[1:]
        if not self.time_source:
            raise EpslogError("the time source must be log, publish, header or a field path")
        self.notes = notes if notes is not None else []
        try:
            with open(path, "rb") as fh, mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
                self.layout = _read_layout(path, data)
        except ValueError:  # mmap of an empty file
            raise InputFileError(f"{path}: empty file, not an MCAP file") from None
        except OSError as exc:
            raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
        lay = self.layout
        if lay.partial and lay.partial.get("corrupt"):
            raise InputFileError(
                f"{path}: corrupt MCAP file: no valid record at byte {lay.partial['offset']} of {lay.size}"
            )
        fast = lay.complete and lay.summary and lay.chunk_indexes > 0
        # rerun recovers a file without summary (or cut short) chunk by chunk, but drops a
        # chunk whose message indexes are missing: such files are read the slow, strict way
        recover = not fast and lay.chunks > 0 and not lay.loose_messages and lay.indexed_chunks == lay.chunks
        self.engine = "rerun" if (fast or recover) else "python"
        self.recover = recover
        self._data: dict[str, TopicData] = {}
        self._partial: set[str] = set()
        self._damage: dict | None = None
        self._clocks: dict[str, Clock] = {}
        self.origin_ns: int | None = None
        self.file_start_ns: int | None = None
        if self.engine == "rerun":
            self.topics = self._rerun_topics()
        else:
            self.topics, data, damage = _read_python(path, None, lay)
            self._data.update(data)
            self._damage = damage
            firsts = [int(d.log_ns.min()) for d in data.values() if len(d.log_ns)]
            self.file_start_ns = min(firsts) if firsts else None
            if lay.complete and damage.get("error"):
                raise InputFileError(f"{path}: corrupt MCAP file: {damage['error']}")

    def _rerun_topics(self) -> dict[str, Topic]:
        from rerun.chunk import McapReader

        try:
            ctx = _stderr_to_void() if self.recover else contextlib.nullcontext()
            with ctx:
                info = McapReader(str(self.path), timeline_type="duration_ns", recover=self.recover).info()
        except ValueError as exc:
            raise InputFileError(f"{self.path}: corrupt MCAP file (the reader says: {str(exc).splitlines()[0]})") from None
        self.file_start_ns = info.message_start_time_ns
        counts = self.layout.channel_counts
        topics: dict[str, Topic] = {}
        for ch in info.channels:
            n = counts.get(ch.id, 0) if counts is not None else ch.message_count
            schema = ch.schema.name if ch.schema is not None else ""
            t = topics.get(ch.topic)
            if t is None:
                topics[ch.topic] = Topic(ch.topic, ch.message_encoding, schema, n, [ch.id])
            else:
                t.ids.append(ch.id)
                t.count = None if t.count is None or n is None else t.count + n
        return topics

    # loading -------------------------------------------------------------------------------

    def load(self, names: Sequence[str] | None = None, *, fields: dict[str, list[str]] | None = None) -> None:
        """Decode the topics ``names`` (all if ``None``) that are not decoded yet.

        ``fields`` limits, per JSON topic, the fields parsed (faster); a topic
        decoded so is decoded again in full when it is later asked for
        without.
        """
        every = names is None
        names = list(self.topics) if every else list(names)
        for n in names:
            if n in self._partial and not (fields and n in fields):
                self._data.pop(n, None)
                self._partial.discard(n)
        todo = {n: self.topics[n] for n in names if n not in self._data and self.topics[n].count != 0}
        if every:  # all that can be decoded; a topic asked for by name must be
            todo = {n: t for n, t in todo.items() if t.encoding in ENCODINGS}
        for t in todo.values():
            if t.encoding not in ENCODINGS:
                raise InputFileError(
                    f"{self.path}: topic '{t.name}': message encoding '{t.encoding}' is not supported "
                    f"(supported: {', '.join(ENCODINGS)})"
                )
        if not todo:
            return
        if self.engine == "rerun":
            try:
                got = _read_rerun(self.path, todo, recover=self.recover, fields=fields)
            except ValueError as exc:
                raise InputFileError(f"{self.path}: corrupt MCAP file (the reader says: {str(exc).splitlines()[0]})") from None
            short = [n for n, t in todo.items() if t.count is not None and (len(got[n].log_ns) if n in got else 0) < t.count]
            if short and not self.recover:
                # rerun returned fewer messages than the file declares: read it the slow, strict way
                self.engine = "python"
                self.topics, data, self._damage = _read_python(self.path, None, self.layout)
                self._data.update(data)
                firsts = [int(d.log_ns.min()) for d in data.values() if len(d.log_ns)]
                self.file_start_ns = min(firsts) if firsts else None
                return
            self._data.update(got)
            if fields:
                self._partial.update(n for n in got if n in fields and self.topics[n].encoding == "json")
        else:
            _, data, self._damage = _read_python(self.path, set(todo), self.layout)
            self._data.update(data)

    def warn_damage(self) -> None:
        """Append the warning about a truncated file to the notes (once), if it is truncated."""
        if self.layout.complete or getattr(self, "_warned", False):
            return
        self._warned = True
        read = sum(len(d.log_ns) for d in self._data.values())
        last = self.layout.last_time_ns
        if last is None:
            last = max((int(d.log_ns[-1]) for d in self._data.values() if len(d.log_ns)), default=None)
        if self.engine == "rerun" and self.layout.channel_counts is not None:
            read = sum(self.layout.channel_counts.values())
        elif self._damage:
            read = self._damage.get("read", read)
            last = self._damage.get("last_ns", last)
        origin = self.origin_ns if self.origin_ns is not None else self.file_start_ns
        if origin is None:
            firsts = [int(d.log_ns[0]) for d in self._data.values() if len(d.log_ns)]
            origin = min(firsts) if firsts else None
        self.notes.append(_loss_warning(self.path, self.layout, read, last, origin))

    # names ---------------------------------------------------------------------------------

    def _split(self, name: str, context: dict[str, str] | None = None) -> tuple[str, str]:
        """``(topic, field path)`` of a message path ``/topic.field``."""
        best = None
        for topic in self.topics:
            if name == topic or name.startswith(topic + ".") or name.startswith(topic + "["):
                if best is None or len(topic) > len(best):
                    best = topic
        if best is None:
            why = f" ({context[name]})" if context and name in context else ""
            guess = re.split(r"[.\[]", name[1:] if name.startswith("/") else name, maxsplit=1)[0]
            guess = ("/" if name.startswith("/") else "") + guess
            damage = "" if self.layout.complete else "; the file is truncated, and what it holds before the damage has no such topic"
            raise ChannelError(f"{self.path}: no topic for '{name}'{why}{did_you_mean(guess, self.topics)}{damage}")
        return best, name[len(best) :].lstrip(".")

    def fields(self, topic: str) -> list[tuple[str, str]]:
        """``(field path, type)`` of the messages of ``topic`` (decodes it)."""
        self.load([topic])
        data = self._data.get(topic)
        if data is None:
            return []
        return [(p.lstrip("."), t) for p, t in leaves(data.messages.type)]

    def names(self) -> list[str]:
        self.load()
        out = []
        for topic in self.topics:
            for path, typ in self.fields(topic):
                if not path.endswith("[]"):
                    out.append(f"{topic}.{path}")
        return out

    def lookup(self, channel: str) -> str | None:
        names = self.names()
        cands = [n for n in names if self._split(n)[1].split(".")[-1] == channel]
        for topic in self.topics:
            if topic.rstrip("/").rsplit("/", 1)[-1] == channel:
                numeric = [f"{topic}.{p}" for p, t in self.fields(topic) if not p.endswith("[]") and _numeric_name(t)]
                if len(numeric) == 1 and numeric[0] not in cands:
                    cands.append(numeric[0])
        if len(cands) > 1:
            raise ChannelError(
                f"{self.path}: channel '{channel}' could be any of {', '.join(cands)}; name one with --map"
            )
        return cands[0] if cands else None

    # signals -------------------------------------------------------------------------------

    def _time_ns(self, topic: str) -> tuple[np.ndarray, str]:
        data = self._data[topic]
        ts = self.time_source
        if ts == "log":
            return data.log_ns, "log time"
        if ts == "publish":
            return data.publish_ns, "publish time"
        paths = _STAMP_CANDIDATES if ts == "header" else (ts,)
        names = {p for p, _ in self.fields(topic)}
        for p in paths:
            try:
                arr = self._field(topic, p)
            except ChannelError:
                continue
            return self._stamp(topic, p, arr), f"stamp '{p}'"
        if ts == "header":
            raise ChannelError(
                f"{self.path}: topic '{topic}' has no header stamp (looked for "
                f"{', '.join(_STAMP_CANDIDATES)}); its fields: {', '.join(sorted(names)) or 'none'}"
            )
        raise ChannelError(f"{self.path}: topic '{topic}' has no time field '{ts}'{did_you_mean(ts, names)}")

    def _stamp(self, topic: str, path: str, arr) -> np.ndarray:
        import pyarrow as pa
        import pyarrow.compute as pc

        typ = arr.type
        where = f"{self.path}: topic '{topic}', time field '{path}'"
        if pa.types.is_struct(typ):
            names = [f.name for f in typ]
            sec = next((n for n in _SEC if n in names), None)
            nsec = next((n for n in _NSEC if n in names), None)
            if sec is None or nsec is None:
                raise DataError(f"{where}: a struct of {', '.join(names)}, not {{sec, nanosec}}")
            s = pc.struct_field(arr, [sec])
            n = pc.struct_field(arr, [nsec])
            if s.null_count or n.null_count:
                raise DataError(f"{where}: some messages have no stamp")
            ns = s.cast(pa.int64()).to_numpy() * 1_000_000_000 + n.cast(pa.int64()).to_numpy()
        elif pa.types.is_integer(typ):
            ns = arr.cast(pa.int64()).to_numpy(zero_copy_only=False)
        elif pa.types.is_floating(typ):
            ns = np.round(arr.cast(pa.float64()).to_numpy(zero_copy_only=False) * 1e9).astype(np.int64)
        else:
            raise DataError(f"{where}: of type {typ}, not a time")
        if arr.null_count:
            raise DataError(f"{where}: some messages have no stamp")
        return np.ascontiguousarray(ns, dtype=np.int64)

    def _field(self, topic: str, path: str):
        import pyarrow as pa
        import pyarrow.compute as pc

        cur = self._data[topic].messages
        done = topic
        for tok in _tokens(path):
            typ = cur.type
            if isinstance(tok, str):
                if not pa.types.is_struct(typ):
                    raise ChannelError(f"{self.path}: '{done}' is a {typ}, it has no field '{tok}'")
                names = [f.name for f in typ]
                if tok not in names:
                    raise ChannelError(f"{self.path}: '{done}' has no field '{tok}'{did_you_mean(tok, names)}")
                cur = pc.struct_field(cur, [tok])
                done += f".{tok}"
            else:
                if not (pa.types.is_list(typ) or pa.types.is_large_list(typ) or pa.types.is_fixed_size_list(typ)):
                    raise ChannelError(f"{self.path}: '{done}' is a {typ}, not an array; it has no element [{tok}]")
                lengths = pc.list_value_length(cur)
                short = pc.less_equal(lengths, tok)
                if pc.any(short).as_py():
                    raise DataError(f"{self.path}: '{done}' has no element [{tok}] in some messages")
                cur = pc.list_element(cur, tok)
                done += f"[{tok}]"
        return cur

    def clocks(self, topics: Sequence[str], *, errors: dict[str, str] | None = None) -> dict[str, Clock]:
        """The clock of each of ``topics`` (decoded, with messages), on one origin.

        With ``errors``, a topic whose time cannot be taken (no header stamp,
        ...) is left out and its message stored there instead of raising.
        """
        times = {}
        for topic in topics:
            if topic in self._clocks:
                continue
            try:
                times[topic] = self._time_ns(topic)
            except EpslogError as exc:
                if errors is None:
                    raise
                errors[topic] = str(exc)
        if self.origin_ns is None and times:
            # log and publish times count from the file's first message, whichever
            # topics are read; header stamps (another clock) from the first stamp read
            if self.time_source in ("log", "publish") and self.file_start_ns is not None:
                self.origin_ns = int(self.file_start_ns)
            else:
                self.origin_ns = min(int(ns.min()) for ns, _ in times.values())
        for topic, (ns, what) in times.items():
            self._clocks[topic] = Clock(
                time=(ns - self.origin_ns).astype(np.float64) / 1e9,
                label=f"topic '{topic}' ({what})",
                where=lambda i, t=topic: f"message {i + 1} of topic '{t}'",
            )
        return {t: self._clocks[t] for t in topics if t in self._clocks}

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        import pyarrow as pa

        parts = [self._split(n, context) for n in names]
        used = list(dict.fromkeys(t for t, _ in parts))
        for topic in used:
            t = self.topics[topic]
            if t.count == 0:
                raise ChannelError(f"{self.path}: topic '{topic}' has no messages")
        hint = None
        if self.time_source in ("log", "publish") and all(path for _, path in parts):
            hint = {}
            for topic, path in parts:
                hint.setdefault(topic, []).append(path)
        self.load(used, fields=hint)
        for topic in used:
            if topic not in self._data or len(self._data[topic].log_ns) == 0:
                raise ChannelError(f"{self.path}: topic '{topic}' has no messages")
        clocks = self.clocks(used)
        self.warn_damage()
        out = []
        for name, (topic, path) in zip(names, parts):
            if not path:
                numeric = [p for p, typ in self.fields(topic) if not p.endswith("[]") and _numeric_name(typ)]
                if len(numeric) != 1:
                    raise ChannelError(
                        f"{self.path}: '{name}' is a topic, not a field; name one of "
                        + ", ".join(f"{topic}.{p}" for p in numeric[:8])
                    )
                path = numeric[0]
            arr = self._field(topic, path)
            if not _is_number_type(arr.type):
                raise DataError(f"{self.path}: signal '{name}' is of type {arr.type}, not a number")
            values = arr.cast(pa.float64()).to_numpy()
            out.append(Signal(name, np.ascontiguousarray(values, dtype=np.float64), clocks[topic], None,
                              f"signal '{topic}.{path}'"))  # fmt: skip
        return out

    def details(self) -> dict:
        lay = self.layout
        d = {
            "engine": self.engine + (" (recovering)" if self.recover else ""),
            "complete": lay.complete,
            "summary": lay.summary,
            "compression": sorted(lay.compression),
            "time_source": self.time_source,
            "topics": {t.name: {"encoding": t.encoding, "schema": t.schema, "messages": t.count} for t in self.topics.values()},
        }
        if self.origin_ns is not None:
            d["time_origin_ns"] = self.origin_ns
            if self.origin_ns > 946_684_800 * 10**9:  # after 2000-01-01: a wall-clock time
                d["time_origin"] = datetime.fromtimestamp(self.origin_ns / 1e9, tz=timezone.utc).isoformat()
        return d


def _numeric_name(typ: str) -> bool:
    return typ.startswith(("int", "uint", "float", "double", "bool", "halffloat"))
