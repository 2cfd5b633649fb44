"""The strict engine: the pure-Python ``mcap`` reader, with the protobuf and ROS 2 decoders of its support packages.

It reads any valid file record by record (messages outside chunks, chunks
without message indexes), and a damaged one up to the damage; it is the
check when the fast engine returns fewer messages than the file declares.
"""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np

from ...errors import DataError, EpslogError, InputFileError
from .layout import Layout
from .topics import Topic, TopicData, in_log_time_order


class _Bounded(io.RawIOBase):
    """The first ``limit`` bytes of a file: what :func:`~.layout.verify` checked (the data section), nothing after."""

    def __init__(self, raw, limit: int):
        self._raw, self._left = raw, limit

    def readable(self) -> bool:
        return True

    def readinto(self, buf) -> int:
        n = min(len(buf), self._left)
        if n <= 0:
            return 0
        got = self._raw.readinto(memoryview(buf)[:n])
        self._left -= got
        return got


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


def read_python(
    path: Path, wanted: set[str] | None, lay: Layout
) -> tuple[dict[str, Topic], dict[str, TopicData], dict]:
    """Decode with the pure-Python ``mcap`` reader, up to any damage.

    Returns the topics, the decoded messages of those in ``wanted`` (all if
    ``None``) and what went wrong, if anything: ``{"error": ..., "read": n,
    "last_ns": t}``.
    """
    import pyarrow as pa
    from mcap.records import Channel, DataEnd, Message, Schema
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
    with open(path, "rb") as raw:
        fh = io.BufferedReader(_Bounded(raw, lay.data_end or lay.size))
        try:
            for record in StreamReader(fh, skip_magic=False, record_size_limit=lay.size).records:
                if isinstance(record, DataEnd):
                    break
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
        out[name] = in_log_time_order(TopicData(np.array(log, dtype=np.int64), np.array(pub, dtype=np.int64), arr))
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
            if enc == "protobuf":
                return lambda data: _proto_to_dict(dec(data))
            return lambda data: _ros_to_dict(dec(data))
    raise InputFileError(
        f"{path}: topic '{ch.topic}': message encoding '{enc}' with schema encoding "
        f"'{schema.encoding if schema else 'none'}' is not supported (json, protobuf, cdr with ros2msg schemas)"
    )

