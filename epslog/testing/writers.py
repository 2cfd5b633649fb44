"""Writing a recording in each input format the readers take.

These are the files a testbed, a CAN logger, a ROS 2 or Foxglove recorder or
ControlDesk would write; the tests, the shipped examples in
``sample_logs/formats/`` and ``benchmarks/bench_load.py`` make theirs here.
Every writer writes atomically (:func:`epslog.files.atomic_path`).

* :func:`write_csv_log`: ``comma`` dialect (``,`` and decimal point) or
  ``semicolon`` dialect (``;`` and decimal comma), with an optional units row;
  the time column as numbers or as ISO 8601 date-times.
* :func:`write_parquet_log`: float seconds or a timestamp column, units in
  the field metadata.
* :func:`write_mcap_log`: one topic per :class:`McapTopic`, messages in JSON,
  protobuf or ROS 2 CDR, each with a header stamp; zstd, lz4 or no chunk
  compression; with or without chunks, message indexes and summary.
* :func:`write_mf4_log`: one data group per :class:`Mf4Group`, channel units
  stored in the file.
* :func:`write_rosbag2_log`: a ROS 2 bag directory (``metadata.yaml`` and a
  sqlite3 or MCAP storage file), one topic per :class:`McapTopic`, custom or
  standard message types, header stamps; :func:`write_rosbag1_log`: a ROS 1 bag.

:func:`write_examples` writes one recording in all of them, with the mapping
file each needs.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import EpslogError
from ..files import atomic_path
from ..io.arrow import float64_array

#: The MCAP message encodings :func:`write_mcap_log` writes.
MCAP_ENCODINGS = ("json", "protobuf", "ros2")
#: Default absolute time of the first sample of written MCAP files [ns since 1970].
DEFAULT_ORIGIN_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z


def _float_text(values: np.ndarray, decimal: str):
    """Shortest round-trip decimal text of each value (an Arrow string array)."""
    import pyarrow as pa
    import pyarrow.compute as pc

    arr = pa.array(np.asarray(values, dtype=np.float64), from_pandas=True)
    text = arr.cast(pa.string())
    if decimal == ",":
        text = pc.replace_substring(text, ".", ",")
    return pc.fill_null(text, "")


def write_csv_log(
    path: str | Path,
    columns: Mapping[str, np.ndarray],
    *,
    dialect: str = "comma",
    units: Mapping[str, str] | None = None,
    time_column: str | None = None,
    origin_ns: int | None = None,
    preamble: Sequence[str] | None = None,
    every: Mapping[str, int] | None = None,
) -> Path:
    """Write ``columns`` as a delimited text file.

    Parameters
    ----------
    path : str or Path
        The file.
    columns : mapping of str to ndarray, shape (n,)
        Column name to values, in order, as they are to appear in the file.
    dialect : {'comma', 'semicolon'}
        ``,`` with a decimal point, or ``;`` with a decimal comma.
    units : mapping of str to str, optional
        Write a units row under the header (empty for columns not listed).
    time_column : str, optional
        With ``origin_ns``: write this column (seconds) as ISO 8601 UTC
        date-times ``origin_ns + time``, to the nanosecond.
    origin_ns : int, optional
        Absolute time of ``time = 0`` [ns since 1970].
    preamble : sequence of str, optional
        Lines written above the header as they are: a DAQ's metadata block
        (``Sample rate: 1000 Hz``), comment lines (``# ...``).
    every : mapping of str to int, optional
        Keep only every ``k``-th value of the columns named (from the first
        row on), the other cells empty: a slower channel merged into the
        table (``{"RackForce": 5}``).  NaN values are written as empty cells
        anyway.
    """
    import pyarrow as pa
    import pyarrow.csv as pacsv

    if dialect not in ("comma", "semicolon"):
        raise EpslogError(f"unknown CSV dialect '{dialect}' (comma or semicolon)")
    if every:
        columns = dict(columns)
        for name, k in every.items():
            sparse = np.full(len(columns[name]), np.nan)
            sparse[::k] = np.asarray(columns[name], dtype=np.float64)[::k]
            columns[name] = sparse
    delimiter, decimal = ("," , ".") if dialect == "comma" else (";", ",")
    path = Path(path)
    cols = {}
    for name, values in columns.items():
        if name == time_column and origin_ns is not None:
            ns = origin_ns + np.round(np.asarray(values, dtype=np.float64) * 1e9).astype(np.int64)
            iso = pa.array(ns, type=pa.timestamp("ns")).cast(pa.string())
            cols[name] = iso
        else:
            cols[name] = _float_text(values, decimal)
    table = pa.table(cols)
    header = "".join(f"{line}\n" for line in preamble or ()) + delimiter.join(columns) + "\n"
    if units is not None:
        header += delimiter.join(units.get(name, "") for name in columns) + "\n"
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as fh:
            fh.write(header.encode("utf-8"))
            pacsv.write_csv(
                table,
                fh,
                write_options=pacsv.WriteOptions(
                    include_header=False, delimiter=delimiter, quoting_style="none"
                ),
            )
    return path


def write_parquet_log(
    path: str | Path,
    columns: Mapping[str, np.ndarray],
    *,
    units: Mapping[str, str] | None = None,
    time_column: str | None = None,
    origin_ns: int | None = None,
) -> Path:
    """Write ``columns`` as Parquet (zstd), units in each field's metadata under ``unit``.

    With ``time_column`` and ``origin_ns``, that column (seconds) is written
    as a ``timestamp[ns, UTC]`` column ``origin_ns + time``.
    """
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    fields, arrays = [], []
    for name, values in columns.items():
        meta = {"unit": units[name]} if units and name in units else None
        if name == time_column and origin_ns is not None:
            ns = origin_ns + np.round(np.asarray(values, dtype=np.float64) * 1e9).astype(np.int64)
            arrays.append(pa.array(ns, type=pa.timestamp("ns", "UTC")))
            fields.append(pa.field(name, pa.timestamp("ns", "UTC"), metadata=meta))
        else:
            arrays.append(float64_array(values))
            fields.append(pa.field(name, pa.float64(), metadata=meta))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    with atomic_path(path) as tmp:
        pq.write_table(table, tmp, compression="zstd")
    return path


# --- MCAP ---------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class McapTopic:
    """One topic of an MCAP file or a ROS bag: a message type with float64 fields and a header stamp.

    Attributes
    ----------
    topic : str
        ``/eps/column``.
    type_name : str
        Message type name, ``Column``.
    time : ndarray, shape (n,)
        Message times [s] from the file's origin: log time, publish time and
        header stamp alike (unless ``stamp`` is given).
    fields : dict of str to ndarray, shape (n,)
        Field name to values.
    stamp : ndarray, shape (n,), optional
        Header stamps [s] when they differ from the log times.
    """

    topic: str
    type_name: str
    time: np.ndarray
    fields: dict[str, np.ndarray] = field(default_factory=dict)
    stamp: np.ndarray | None = None


def _ns(origin_ns: int, seconds: np.ndarray) -> np.ndarray:
    return origin_ns + np.round(np.asarray(seconds, dtype=np.float64) * 1e9).astype(np.int64)


def _json_payloads(t: McapTopic, stamp_ns: np.ndarray) -> list[bytes]:
    names = list(t.fields)
    cols = [np.asarray(t.fields[n], dtype=np.float64) for n in names]
    sec = (stamp_ns // 1_000_000_000).tolist()
    nsec = (stamp_ns % 1_000_000_000).tolist()
    values = [[(repr(v) if np.isfinite(v) else "null") for v in c.tolist()] for c in cols]
    head = '{"header":{"stamp":{"sec":%d,"nanosec":%d},"frame_id":"eps"}'
    body = "".join(f',"{n}":%s' for n in names) + "}"
    fmt = head + body
    return [(fmt % (s, ns, *row)).encode() for s, ns, *row in zip(sec, nsec, *values)]


def _json_schema(t: McapTopic) -> bytes:
    stamp = {"type": "object", "properties": {"sec": {"type": "integer"}, "nanosec": {"type": "integer"}}}
    props = {"header": {"type": "object", "properties": {"stamp": stamp, "frame_id": {"type": "string"}}}}
    props.update({n: {"type": ["number", "null"]} for n in t.fields})
    return json.dumps({"title": t.type_name, "type": "object", "properties": props}).encode()


def _protobuf_schema(t: McapTopic) -> tuple[str, bytes]:
    """The FileDescriptorSet of ``eps.<type>``: header {stamp {sfixed64 sec, fixed32 nanosec}}, doubles."""
    from google.protobuf import descriptor_pb2

    fd = descriptor_pb2.FileDescriptorProto(name=f"eps/{t.type_name}.proto", package="eps", syntax="proto3")
    F = descriptor_pb2.FieldDescriptorProto
    time = fd.message_type.add(name="Time")
    time.field.add(name="sec", number=1, type=F.TYPE_SFIXED64, label=F.LABEL_OPTIONAL)
    time.field.add(name="nanosec", number=2, type=F.TYPE_FIXED32, label=F.LABEL_OPTIONAL)
    header = fd.message_type.add(name="Header")
    header.field.add(name="stamp", number=1, type=F.TYPE_MESSAGE, type_name=".eps.Time", label=F.LABEL_OPTIONAL)
    msg = fd.message_type.add(name=t.type_name)
    msg.field.add(name="header", number=1, type=F.TYPE_MESSAGE, type_name=".eps.Header", label=F.LABEL_OPTIONAL)
    if len(t.fields) > 14:
        raise EpslogError("the protobuf writer takes at most 14 fields a topic")
    for k, name in enumerate(t.fields, start=2):
        msg.field.add(name=name, number=k, type=F.TYPE_DOUBLE, label=F.LABEL_OPTIONAL)
    fds = descriptor_pb2.FileDescriptorSet(file=[fd])
    return f"eps.{t.type_name}", fds.SerializeToString()


def _protobuf_payloads(t: McapTopic, stamp_ns: np.ndarray) -> tuple[bytes, int]:
    """Protobuf wire format of every message, fixed layout (every field present), back to back."""
    names = list(t.fields)
    nf = len(names)
    formats = ["u1", "u1", "u1", "u1", "u1", "<i8", "u1", "<u4"] + ["u1", "<f8"] * nf
    offsets = [0, 1, 2, 3, 4, 5, 13, 14] + [o for k in range(nf) for o in (18 + 9 * k, 19 + 9 * k)]
    dt = np.dtype({"names": [f"f{i}" for i in range(len(formats))], "formats": formats,
                   "offsets": offsets, "itemsize": 18 + 9 * nf})  # fmt: skip
    n = len(stamp_ns)
    rec = np.zeros(n, dtype=dt)
    rec["f0"], rec["f1"] = 0x0A, 16  # header: field 1, length-delimited, 16 bytes
    rec["f2"], rec["f3"] = 0x0A, 14  # stamp: field 1, length-delimited, 14 bytes
    rec["f4"] = 0x09  # sec: field 1, 64-bit
    rec["f5"] = stamp_ns // 1_000_000_000
    rec["f6"] = 0x15  # nanosec: field 2, 32-bit
    rec["f7"] = stamp_ns % 1_000_000_000
    for k, name in enumerate(names):
        rec[f"f{8 + 2 * k}"] = ((k + 2) << 3) | 1
        rec[f"f{9 + 2 * k}"] = np.asarray(t.fields[name], dtype=np.float64)
    return rec.tobytes(), dt.itemsize


_ROS2_DEPS = (
    "================================================================================\n"
    "MSG: std_msgs/Header\n"
    "builtin_interfaces/Time stamp\n"
    "string frame_id\n"
    "================================================================================\n"
    "MSG: builtin_interfaces/Time\n"
    "int32 sec\n"
    "uint32 nanosec\n"
)


def _ros2_schema(t: McapTopic) -> tuple[str, bytes]:
    text = "std_msgs/Header header\n" + "".join(f"float64 {n}\n" for n in t.fields) + _ROS2_DEPS
    return f"eps_msgs/msg/{t.type_name}", text.encode()


def _ros2_payloads(t: McapTopic, stamp_ns: np.ndarray) -> tuple[bytes, int]:
    """CDR (little endian) of every message: header {stamp, frame_id ''}, then the doubles."""
    names = list(t.fields)
    fields = [("encapsulation", "<u4"), ("sec", "<i4"), ("nanosec", "<u4"), ("frame_len", "<u4"),
              ("frame", "u1"), ("pad", "u1", (3,))] + [(f"v{k}", "<f8") for k in range(len(names))]  # fmt: skip
    dt = np.dtype(fields)
    rec = np.zeros(len(stamp_ns), dtype=dt)
    rec["encapsulation"] = 0x0100  # bytes 00 01 00 00: CDR, little endian
    rec["sec"] = stamp_ns // 1_000_000_000
    rec["nanosec"] = stamp_ns % 1_000_000_000
    rec["frame_len"] = 1  # the empty string and its terminating zero
    for k, name in enumerate(names):
        rec[f"v{k}"] = np.asarray(t.fields[name], dtype=np.float64)
    return rec.tobytes(), dt.itemsize


def write_mcap_log(
    path: str | Path,
    topics: Sequence[McapTopic],
    *,
    encoding: str,
    compression: str = "zstd",
    chunked: bool = True,
    message_indexes: bool = True,
    summary: bool = True,
    origin_ns: int = DEFAULT_ORIGIN_NS,
    chunk_size: int = 1 << 20,
    empty_topics: Sequence[str] = (),
) -> Path:
    """Write ``topics`` as an MCAP file, messages in log-time order.

    Parameters
    ----------
    path : str or Path
        The file.
    topics : sequence of McapTopic
        The topics and their messages.
    encoding : {'json', 'protobuf', 'ros2'}
        Message encoding (``ros2`` is CDR with ``ros2msg`` schemas).
    compression : {'zstd', 'lz4', 'none'}
        Chunk compression.
    chunked, message_indexes, summary : bool
        Group messages in chunks; write message indexes after each chunk;
        write the summary section (schemas, channels, statistics, chunk
        indexes).  Streaming recorders that were killed write no summary.
    origin_ns : int
        Absolute time of ``time = 0`` [ns since 1970].
    chunk_size : int
        Target uncompressed chunk size [bytes].
    empty_topics : sequence of str
        Topics declared (with the first topic's schema) but without messages.
    """
    from mcap.writer import Writer

    if encoding not in MCAP_ENCODINGS:
        raise EpslogError(f"unknown MCAP encoding '{encoding}' (choose from {', '.join(MCAP_ENCODINGS)})")
    options = _writer_options(compression, chunked=chunked, message_indexes=message_indexes, summary=summary,
                              chunk_size=chunk_size)  # fmt: skip
    path = Path(path)
    payloads, ids, times = [], [], []
    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        writer = Writer(fh, **options)
        writer.start(profile="ros2" if encoding == "ros2" else "", library="epslog")
        for k, t in enumerate(topics):
            log_ns = _ns(origin_ns, t.time)
            stamp_ns = _ns(origin_ns, t.stamp) if t.stamp is not None else log_ns
            sid, cid = _register_topic(writer, t, encoding)
            payloads.append(_payloads(t, encoding, stamp_ns))
            ids.append(cid)
            times.append(log_ns)
            if k == 0:
                for extra in empty_topics:
                    writer.register_channel(topic=extra, message_encoding=writer_encoding(encoding), schema_id=sid)
        _add_in_log_time_order(writer, ids, payloads, times)
        writer.finish()
    return path


def _writer_options(compression: str, *, chunked: bool, message_indexes: bool, summary: bool, chunk_size: int) -> dict:
    """The keywords of ``mcap.writer.Writer`` for the layout :func:`write_mcap_log` is asked for."""
    from mcap.writer import CompressionType, IndexType

    kinds = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE}
    if compression not in kinds:
        raise EpslogError(f"unknown MCAP compression '{compression}' (zstd, lz4 or none)")
    index = IndexType.ALL if summary else IndexType.NONE
    if message_indexes:
        index |= IndexType.MESSAGE
    else:
        index &= ~IndexType.MESSAGE
    options = dict(chunk_size=chunk_size, compression=kinds[compression], use_chunking=chunked, index_types=index)
    if not summary:
        options.update(repeat_channels=False, repeat_schemas=False, use_statistics=False, use_summary_offsets=False)
    return options


def _register_topic(writer, t: McapTopic, encoding: str) -> tuple[int, int]:
    """Register the schema and the channel of ``t``: their ids."""
    if encoding == "json":
        sid = writer.register_schema(name=f"eps.{t.type_name}", encoding="jsonschema", data=_json_schema(t))
        return sid, writer.register_channel(topic=t.topic, message_encoding="json", schema_id=sid)
    name, data = _protobuf_schema(t) if encoding == "protobuf" else _ros2_schema(t)
    sid = writer.register_schema(name=name, encoding="protobuf" if encoding == "protobuf" else "ros2msg", data=data)
    return sid, writer.register_channel(topic=t.topic, message_encoding=writer_encoding(encoding), schema_id=sid)


def _payloads(t: McapTopic, encoding: str, stamp_ns: np.ndarray) -> list[bytes]:
    """The encoded messages of ``t``, one per time."""
    if encoding == "json":
        return _json_payloads(t, stamp_ns)
    raw, size = (_protobuf_payloads if encoding == "protobuf" else _ros2_payloads)(t, stamp_ns)
    return [raw[i * size : (i + 1) * size] for i in range(len(stamp_ns))]


def _add_in_log_time_order(writer, ids: list[int], payloads: list[list[bytes]], times: list[np.ndarray]) -> None:
    """Add every topic's messages, merged in log-time order (a topic's own order kept for equal times)."""
    which = np.concatenate([np.full(len(ts), k) for k, ts in enumerate(times)]) if times else np.empty(0, int)
    row = np.concatenate([np.arange(len(ts)) for ts in times]) if times else np.empty(0, int)
    all_t = np.concatenate(times) if times else np.empty(0, np.int64)
    order = np.argsort(all_t, kind="stable")
    add = writer.add_message
    for k, i, t_ns in zip(which[order].tolist(), row[order].tolist(), all_t[order].tolist()):
        add(ids[k], log_time=t_ns, publish_time=t_ns, data=payloads[k][i], sequence=i)


def writer_encoding(encoding: str) -> str:
    """The MCAP message encoding of a writer encoding name."""
    return {"json": "json", "protobuf": "protobuf", "ros2": "cdr"}[encoding]


# --- ROS bags -----------------------------------------------------------------------------------

#: The storages :func:`write_rosbag2_log` writes.
ROSBAG2_STORAGES = ("sqlite3", "mcap")
_NUMPY_OF_ROS = {"float64": "f8", "float32": "f4", "int8": "i1", "uint8": "u1", "byte": "u1", "char": "u1",
                 "int16": "i2", "uint16": "u2", "int32": "i4", "uint32": "u4", "int64": "i8", "uint64": "u8",
                 "bool": "?"}  # fmt: skip


def _custom_type(t: McapTopic) -> str | None:
    """The message type name of a topic with float64 fields (``eps_msgs/msg/<type_name>``), or ``None``."""
    return None if "/" in t.type_name else f"eps_msgs/msg/{t.type_name}"


def _bag_typestore(topics: Sequence[McapTopic], *, ros1: bool):
    """The standard types of the bag's ROS version, with the custom float64 types of ``topics`` registered."""
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if ros1 else Stores.LATEST)
    typs: dict = {}
    for t in topics:
        name = _custom_type(t)
        if name is not None:
            typs.update(get_types_from_msg("std_msgs/Header header\n" + "".join(f"float64 {f}\n" for f in t.fields),
                                           name))  # fmt: skip
    store.register(typs)
    return store


def _ros1_payloads(t: McapTopic, stamp_ns: np.ndarray) -> list[bytes]:
    """ROS 1 serialisation of every message of a custom type: header {seq, stamp, frame_id ''}, the doubles."""
    fields = [("seq", "<u4"), ("sec", "<u4"), ("nsec", "<u4"), ("frame_len", "<u4")]
    fields += [(f"v{k}", "<f8") for k in range(len(t.fields))]
    rec = np.zeros(len(stamp_ns), dtype=np.dtype(fields))
    rec["seq"] = np.arange(len(stamp_ns))
    rec["sec"] = stamp_ns // 1_000_000_000
    rec["nsec"] = stamp_ns % 1_000_000_000
    for k, values in enumerate(t.fields.values()):
        rec[f"v{k}"] = np.asarray(values, dtype=np.float64)
    data, size = rec.tobytes(), rec.dtype.itemsize
    return [data[i : i + size] for i in range(0, len(data), size)]


def _build_message(store, desc, prefix: str, values: dict):
    """A message (or field) of type ``desc`` whose field paths in ``values`` are set, the rest zero or empty."""
    from rosbags.typesys.base import normalize_fieldname

    kind = desc[0]
    if kind == 2:  # a message
        return store.types[desc[1]](**{
            normalize_fieldname(n): _build_message(store, d, f"{prefix}.{n}" if prefix else n, values)
            for n, d in store.fielddefs[desc[1]][1]})  # fmt: skip
    if kind == 1:  # a primitive
        typ = desc[1][0]
        value = values.get(prefix)
        if typ == "string":
            return "" if value is None else str(value)
        return np.dtype(_NUMPY_OF_ROS[typ]).type(0 if value is None else value).item()
    elem, length = desc[1]
    if kind == 4:  # a sequence: as long as the highest element set
        keys = [k for k in values if k.startswith(prefix + "[")]
        length = 1 + max((int(k[len(prefix) + 1 :].split("]")[0]) for k in keys), default=-1)
    items = [_build_message(store, elem, f"{prefix}[{k}]", values) for k in range(length)]
    if elem[0] == 1 and elem[1][0] != "string":
        return np.array(items, dtype=_NUMPY_OF_ROS[elem[1][0]])
    return items


def _bag_payloads(store, t: McapTopic, stamp_ns: np.ndarray, *, ros1: bool) -> tuple[str, list]:
    """The message type of ``t`` and its serialised messages (CDR for ROS 2, ROS 1 otherwise)."""
    name = _custom_type(t)
    if name is not None:
        if ros1:
            return name, _ros1_payloads(t, stamp_ns)
        data, size = _ros2_payloads(t, stamp_ns)
        return name, [data[i : i + size] for i in range(0, len(data), size)]
    name = t.type_name
    if name not in store.fielddefs:
        raise EpslogError(f"unknown ROS message type '{name}'")
    has_header = dict(store.fielddefs[name][1]).get("header") == (2, "std_msgs/msg/Header")
    paths = list(t.fields)
    cols = [np.asarray(t.fields[p], dtype=np.float64).tolist() for p in paths]
    serialize = store.serialize_ros1 if ros1 else store.serialize_cdr
    out = []
    for i, row in enumerate(zip(*cols) if cols else ((),) * len(stamp_ns)):
        values = dict(zip(paths, row))
        if has_header:
            values.update({"header.stamp.sec": int(stamp_ns[i] // 1_000_000_000),
                           "header.stamp.nanosec": int(stamp_ns[i] % 1_000_000_000), "header.frame_id": "eps"})
        out.append(bytes(serialize(_build_message(store, (2, name), "", values), name)))
    return name, out


def _bag_messages(topics: Sequence[McapTopic], store, origin_ns: int, *, ros1: bool):
    """``(types, [(log time [ns], topic index, payload)] in log-time order)`` of ``topics``."""
    types, rows = [], []
    for k, t in enumerate(topics):
        log_ns = _ns(origin_ns, t.time)
        stamp_ns = _ns(origin_ns, t.stamp) if t.stamp is not None else log_ns
        name, payloads = _bag_payloads(store, t, stamp_ns, ros1=ros1)
        types.append(name)
        rows.extend(zip(log_ns.tolist(), [k] * len(payloads), payloads))
    rows.sort(key=lambda r: (r[0], r[1]))
    return types, rows


def write_rosbag2_log(
    path: str | Path, topics: Sequence[McapTopic], *, storage: str = "sqlite3", origin_ns: int = DEFAULT_ORIGIN_NS
) -> Path:
    """Write ``topics`` as a ROS 2 bag directory: ``metadata.yaml`` and one storage file, as ``ros2 bag record`` does.

    Parameters
    ----------
    path : str or Path
        The bag directory (replaced if it exists).
    topics : sequence of McapTopic
        A ``type_name`` without ``/`` (``Column``) is a custom ``eps_msgs/msg/<type_name>``
        of a ``std_msgs/Header header`` and its float64 fields, its definition stored in the
        bag; one with ``/`` is a standard type (``geometry_msgs/msg/TwistStamped``) whose
        ``fields`` are field paths (``twist.angular.z``, ``velocity[0]``), its header stamped.
    storage : {'sqlite3', 'mcap'}
        The storage plugin (MCAP with zstd chunks).
    origin_ns : int
        Absolute time of ``time = 0`` [ns since 1970].
    """
    import shutil
    import tempfile

    from rosbags.rosbag2 import (
        CompressionFormat,
        CompressionMode,
        StoragePlugin,
        Writer,
    )

    if storage not in ROSBAG2_STORAGES:
        raise EpslogError(f"unknown ROS 2 bag storage '{storage}' (choose from {', '.join(ROSBAG2_STORAGES)})")
    path = Path(path)
    store = _bag_typestore(topics, ros1=False)
    types, rows = _bag_messages(topics, store, origin_ns, ros1=False)
    # written beside the target and moved into place, so that a reader never sees half a bag
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
        writer = Writer(tmp / path.name, version=Writer.VERSION_LATEST, storage_plugin=plugin)
        if storage == "mcap":
            writer.set_compression(CompressionMode.STORAGE, CompressionFormat.ZSTD)
        with writer:
            conns = [writer.add_connection(t.topic, name, typestore=store) for t, name in zip(topics, types)]
            for stamp, k, payload in rows:
                writer.write(conns[k], stamp, payload)
        if path.exists():
            shutil.rmtree(path)
        os.replace(tmp / path.name, path)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return path


def write_rosbag1_log(path: str | Path, topics: Sequence[McapTopic], *, origin_ns: int = DEFAULT_ORIGIN_NS,
                      compression: str = "lz4") -> Path:  # fmt: skip
    """Write ``topics`` as a ROS 1 bag (``#ROSBAG V2.0``), chunks ``lz4``, ``bz2`` or ``none``.

    The topics are those of :func:`write_rosbag2_log`, with the types of ROS 1 (a
    header with a sequence number); the definitions are stored in the bag.
    """
    from rosbags.rosbag1 import Writer

    path = Path(path)
    store = _bag_typestore(topics, ros1=True)
    types, rows = _bag_messages(topics, store, origin_ns, ros1=True)
    with atomic_path(path) as tmp:
        tmp.unlink()  # the writer creates the file itself
        writer = Writer(tmp)
        if compression != "none":
            writer.set_compression(Writer.CompressionFormat[compression.upper()])
        with writer:
            conns = [writer.add_connection(t.topic, name, typestore=store) for t, name in zip(topics, types)]
            for stamp, k, payload in rows:
                writer.write(conns[k], stamp, payload)
    return path


# --- MDF ----------------------------------------------------------------------------------------


@dataclass(kw_only=True)
class Mf4Group:
    """One data group of an MF4 file: channels sampled together.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s] (the master channel).
    channels : dict of str to (ndarray, str)
        Channel name to (values, unit).
    comment : str
        The group's comment (``"1 kHz"``).
    """

    time: np.ndarray
    channels: dict[str, tuple[np.ndarray, str]] = field(default_factory=dict)
    comment: str = ""


def write_mf4_log(path: str | Path, groups: Sequence[Mf4Group]) -> Path:
    """Write ``groups`` as an ASAM MDF 4.10 file (asammdf), one data group each."""
    from asammdf import MDF, Signal

    path = Path(path)
    mdf = MDF(version="4.10")
    try:
        for g in groups:
            time = np.asarray(g.time, dtype=np.float64)
            sigs = [Signal(np.asarray(v, dtype=np.float64), time, name=name, unit=unit)
                    for name, (v, unit) in g.channels.items()]  # fmt: skip
            mdf.append(sigs, comment=g.comment or "data group")
        with atomic_path(path) as tmp, open(tmp, "r+b") as fh:
            mdf.save(fh, overwrite=True)
    finally:
        mdf.close()
    return path


# --- one recording in every format --------------------------------------------------------------

#: How a testbed export names the measured channels, and the units it uses.
TESTBED_NAMES = {
    "wheel_velocity": ("SWA_Speed", "deg/s"),
    "torsion_bar_torque": ("TBT_Nm", "Nm"),
    "motor_torque": ("MotTrq", "mNm"),
    "rack_force": ("RackForce", "kN"),
    "motor_velocity": ("MotSpd", "rpm"),
    "steering_angle": ("SWA", "deg"),
}
#: The MCAP topics of the examples: topic, type, {field: canonical channel}.
MCAP_TOPICS = (
    ("/eps/column", "Column", {"wheel_velocity": "wheel_velocity", "steering_angle": "steering_angle",
                                "torsion_bar_torque": "torsion_bar_torque"}),
    ("/eps/motor", "Motor", {"torque": "motor_torque", "velocity": "motor_velocity"}),
    ("/testbed/rack", "Rack", {"force": "rack_force"}),
)  # fmt: skip
MEASURED = tuple(TESTBED_NAMES)


def quantized_time(time: np.ndarray) -> np.ndarray:
    """``time`` [s] rounded to whole nanoseconds, as every MCAP (and most logger) clock stores it."""
    return np.round(np.asarray(time, dtype=np.float64) * 1e9) / 1e9


def _toml_mapping(entries: dict[str, tuple[str, str | None]], comment: str) -> str:
    lines = [f"# {comment}", "[channels]"]
    for name, (source, unit) in entries.items():
        lines.append(f'{name} = {{ source = "{source}", unit = "{unit}" }}' if unit else f'{name} = "{source}"')
    return "\n".join(lines) + "\n"


def _write_text(path: Path, text: str) -> Path:
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return path


#: The example formats of :func:`write_examples`, in the order they are written.
EXAMPLE_FORMATS = ("canonical_csv", "comma_csv", "semicolon_csv", "parquet", "mcap_json", "mcap_protobuf", "mcap_ros2",
                   "mf4", "rosbag2_db3", "rosbag2_mcap", "rosbag1")  # fmt: skip
#: The ROS bag examples: format to (file or bag directory, storage).
BAG_EXAMPLES = {"rosbag2_db3": ("ros2_sqlite3", "sqlite3"), "rosbag2_mcap": ("ros2_mcap", "mcap"),
                "rosbag1": ("ros1.bag", None)}  # fmt: skip
#: The CAN examples :func:`write_examples` writes when asked: frames of :data:`SAMPLE_DBC`, which
#: quantises the channels (they are not the same samples to the last bit as the other formats').
CAN_EXAMPLE_FORMATS = ("can_blf", "can_asc", "can_candump", "can_trc", "mf4_bus")


def write_examples(
    folder: str | Path,
    channels: Mapping[str, np.ndarray],
    *,
    time: np.ndarray,
    rates: Mapping[str, int] | None = None,
    formats: Sequence[str] | None = None,
    origin_ns: int = DEFAULT_ORIGIN_NS,
) -> dict[str, tuple[Path, Path | None]]:
    """Write one recording in every format, with the mapping file each needs.

    Parameters
    ----------
    folder : str or Path
        Where to write (it must exist).
    channels : mapping of str to ndarray, shape (n,)
        The measured canonical channels (:data:`MEASURED`), SI units.
    time : ndarray, shape (n,)
        Sample times [s] (whole nanoseconds, see :func:`quantized_time`).
    rates : mapping of str to int, optional
        Keep only every ``k``-th sample of the MCAP topic or MF4 group named
        (``{"/testbed/rack": 5, "mf4_slow": 2}``) to make them multi-rate;
        the tables are always written at the full rate.
    formats : sequence of str, optional
        A subset of ``canonical_csv``, ``comma_csv``, ``semicolon_csv``,
        ``parquet``, ``mcap_json``, ``mcap_protobuf``, ``mcap_ros2``,
        ``mf4``, ``rosbag2_db3``, ``rosbag2_mcap`` (ROS 2 bag directories),
        ``rosbag1`` (all of them by default) and of the CAN examples
        ``can_blf``, ``can_asc``, ``can_candump``, ``can_trc``, ``mf4_bus``
        (:data:`CAN_EXAMPLE_FORMATS`, written only when asked for: the
        frames of :data:`SAMPLE_DBC`, shipped as ``eps.dbc`` with the mapping
        ``can.toml``).
    origin_ns : int
        Absolute time of ``time = 0``, for the date-time and MCAP clocks.

    Returns
    -------
    dict of str to (Path, Path or None)
        Format to (log file, mapping file or ``None`` when none is needed).

    Notes
    -----
    The testbed files store the channels in their own units (deg/s, mNm,
    kN, rpm, deg); the SI files store what reading those gives, so every file
    yields the same SI samples to the last bit.  The times agree to the last
    bit too when they are multiples of 1/512 s (whole nanoseconds, exact in
    binary and in ms); otherwise the millisecond CSV may differ from the
    others by one unit in the last place.
    """
    from ..units import from_si, parse_unit, to_si

    folder = Path(folder)
    rates = dict(rates or {})
    formats = list(EXAMPLE_FORMATS if formats is None else formats)
    known = EXAMPLE_FORMATS + CAN_EXAMPLE_FORMATS
    unknown = [f for f in formats if f not in known]
    if unknown:
        raise EpslogError(f"unknown example format '{unknown[0]}' (choose from {', '.join(known)})")
    time = np.asarray(time, dtype=np.float64)
    testbed = {TESTBED_NAMES[c][0]: from_si(channels[c], TESTBED_NAMES[c][1]) for c in MEASURED}
    # the SI values a reader makes of the testbed files: the SI formats store
    # exactly these, so that every file yields the same samples bit for bit
    si = {c: to_si(testbed[TESTBED_NAMES[c][0]], parse_unit(TESTBED_NAMES[c][1])) for c in MEASURED}
    out = _write_table_examples(folder, formats, time=time, si=si, testbed=testbed, origin_ns=origin_ns)
    out.update(_write_mcap_examples(folder, formats, time=time, si=si, rates=rates, origin_ns=origin_ns))
    if "mf4" in formats:
        out["mf4"] = _write_mf4_example(folder, time=time, testbed=testbed, slow_every=rates.get("mf4_slow", 1))
    out.update(_write_bag_examples(folder, formats, time=time, si=si, rates=rates, origin_ns=origin_ns))
    if any(f in CAN_EXAMPLE_FORMATS for f in formats):
        out.update(_write_can_examples(folder, formats, time=time, si=si, origin_ns=origin_ns))
    return out


def _write_can_examples(
    folder: Path, formats: Sequence[str], *, time: np.ndarray, si: dict, origin_ns: int
) -> dict[str, tuple[Path, Path | None]]:
    """The CAN examples of ``formats``: :data:`SAMPLE_DBC` as ``eps.dbc``, the mapping ``can.toml`` they share."""
    frames = encode_recording(si, time=time, origin_ns=origin_ns)
    _write_text(folder / "eps.dbc", SAMPLE_DBC)
    entries = "\n".join(f'{c} = {{ source = "{src}", unit = "{unit}" }}' for c, (src, unit) in CAN_SIGNALS.items())
    mapping = _write_text(folder / "can.toml", "# CAN traces and MF4 bus logging: signals MESSAGE.SIGNAL of the DBC\n"
                          f'dbc = ["eps.dbc"]\n[channels]\n{entries}\n')  # fmt: skip
    out: dict[str, tuple[Path, Path | None]] = {}
    for key, name in (("can_blf", "can.blf"), ("can_asc", "can.asc"), ("can_candump", "can.log"),
                      ("can_trc", "can.trc")):
        if key in formats:
            out[key] = (write_can_log(folder / name, frames), mapping)
    if "mf4_bus" in formats:
        out["mf4_bus"] = (write_mf4_bus_log(folder / "can_bus.mf4", frames), mapping)
    return out


def _write_table_examples(
    folder: Path, formats: Sequence[str], *, time: np.ndarray, si: dict, testbed: dict, origin_ns: int
) -> dict[str, tuple[Path, Path | None]]:
    """The CSV and Parquet examples of ``formats`` (see :func:`write_examples`), at the full rate."""
    testbed_units = {TESTBED_NAMES[c][0]: TESTBED_NAMES[c][1] for c in MEASURED}
    out: dict[str, tuple[Path, Path | None]] = {}
    if "canonical_csv" in formats:
        p = write_csv_log(folder / "canonical.csv", {"time": time, **{c: si[c] for c in MEASURED}})
        out["canonical_csv"] = (p, None)
    if "comma_csv" in formats:
        # a CAN logger export: date-time stamps, no units row, units in the mapping
        p = write_csv_log(folder / "can_export.csv", {"Timestamp": time, **testbed}, dialect="comma",
                          time_column="Timestamp", origin_ns=origin_ns)  # fmt: skip
        m = _write_text(folder / "can_export.toml", _toml_mapping(
            {"time": ("Timestamp", None), **{c: TESTBED_NAMES[c] for c in MEASURED}},
            "CAN logger export: ISO 8601 time stamps, units given here"))  # fmt: skip
        out["comma_csv"] = (p, m)
    if "semicolon_csv" in formats:
        # a dSPACE export: ';' and decimal commas, a units row, time in ms
        p = write_csv_log(folder / "dspace_export.csv", {"Zeit": time * 1e3, **testbed}, dialect="semicolon",
                          units={"Zeit": "ms", **testbed_units})  # fmt: skip
        m = _write_text(folder / "dspace_export.toml", _toml_mapping(
            {"time": ("Zeit", "ms"), **{c: TESTBED_NAMES[c] for c in MEASURED}},
            "dSPACE export: semicolons, decimal commas, a units row, time in ms"))  # fmt: skip
        out["semicolon_csv"] = (p, m)
    if "parquet" in formats:
        p = write_parquet_log(folder / "testbed.parquet", {"t": time, **testbed}, units={"t": "s", **testbed_units})
        m = _write_text(folder / "testbed_parquet.toml", _toml_mapping(
            {"time": ("t", None), **{c: (TESTBED_NAMES[c][0], None) for c in MEASURED}},
            "Parquet with the units in the field metadata"))  # fmt: skip
        out["parquet"] = (p, m)
    return out


#: The metadata block of :func:`write_daq_example` (comment lines, then the DAQ's own lines).
DAQ_PREAMBLE = (
    "# EPS testbed rig 3, lane change (3 s)",
    "# exported by the DAQ with its metadata block below",
    "DAQ export",
    "Device: EPS-HIL rack 3",
    "Sample rate: 1000 Hz",
    "Rack force sample rate: 200 Hz",
    "Start: 2026-01-01T00:00:00Z",
)


def write_daq_example(
    folder: str | Path, channels: Mapping[str, np.ndarray], *, time: np.ndarray, every: int = 5
) -> tuple[Path, Path]:
    """A DAQ's CSV export of one recording: a metadata block, a units row, a slower rack force merged in.

    ``daq_export.csv`` holds the measured channels (:data:`MEASURED`, SI) in
    the testbed's names and units (:data:`TESTBED_NAMES`) under the lines of
    :data:`DAQ_PREAMBLE`, with the rack force in every ``every``-th row only
    (the cells between empty), as a DAQ merges a slower channel into its
    table; ``daq_export.toml`` maps the names (the units are in the file).
    Reading it gives the samples of the MCAP examples written with
    ``rates={"/testbed/rack": every}``.

    Returns
    -------
    (Path, Path)
        The log file and its mapping file.
    """
    from ..units import from_si

    folder = Path(folder)
    testbed = {TESTBED_NAMES[c][0]: from_si(channels[c], TESTBED_NAMES[c][1]) for c in MEASURED}
    units = {"time": "s", **{TESTBED_NAMES[c][0]: TESTBED_NAMES[c][1] for c in MEASURED}}
    p = write_csv_log(folder / "daq_export.csv", {"time": time, **testbed}, units=units, preamble=DAQ_PREAMBLE,
                      every={TESTBED_NAMES["rack_force"][0]: every})  # fmt: skip
    m = _write_text(folder / "daq_export.toml", _toml_mapping(
        {c: (TESTBED_NAMES[c][0], None) for c in MEASURED},
        f"DAQ export: a metadata block above the header, a units row, the rack force at 1/{every} of the rate",
    ))  # fmt: skip
    return p, m


def _write_mcap_examples(
    folder: Path, formats: Sequence[str], *, time: np.ndarray, si: dict, rates: dict, origin_ns: int
) -> dict[str, tuple[Path, Path | None]]:
    """The MCAP examples of ``formats``, topics thinned by ``rates``, and the one mapping they share."""
    out: dict[str, tuple[Path, Path | None]] = {}
    mcap_map = None
    for enc, compression in (("json", "zstd"), ("protobuf", "lz4"), ("ros2", "zstd")):
        key = f"mcap_{enc}"
        if key not in formats:
            continue
        topics = []
        for topic, type_name, fields in MCAP_TOPICS:
            k = rates.get(topic, 1)
            topics.append(McapTopic(topic=topic, type_name=type_name, time=time[::k],
                                    fields={f: si[c][::k] for f, c in fields.items()}))  # fmt: skip
        p = write_mcap_log(folder / f"{enc}.mcap", topics, encoding=enc, compression=compression, origin_ns=origin_ns)
        mcap_map = mcap_map or _write_mcap_map(folder)
        out[key] = (p, mcap_map)
    return out


def _write_mcap_map(folder: Path) -> Path:
    """The mapping of the MCAP and ROS bag examples' topics (:data:`MCAP_TOPICS`)."""
    entries = {c: (f"{topic}.{f}", None) for topic, _, fields in MCAP_TOPICS for f, c in fields.items()}
    return _write_text(folder / "mcap.toml", _toml_mapping(
        {c: entries[c] for c in MEASURED}, "MCAP topics (any encoding): message paths, SI units"))  # fmt: skip


def _write_bag_examples(
    folder: Path, formats: Sequence[str], *, time: np.ndarray, si: dict, rates: dict, origin_ns: int
) -> dict[str, tuple[Path, Path | None]]:
    """The ROS bag examples of ``formats``: the topics and custom types of the MCAP examples, their mapping."""
    out: dict[str, tuple[Path, Path | None]] = {}
    topics = [McapTopic(topic=topic, type_name=type_name, time=time[:: rates.get(topic, 1)],
                        fields={f: si[c][:: rates.get(topic, 1)] for f, c in fields.items()})
              for topic, type_name, fields in MCAP_TOPICS]  # fmt: skip
    for key, (name, storage) in BAG_EXAMPLES.items():
        if key not in formats:
            continue
        if storage is None:
            p = write_rosbag1_log(folder / name, topics, origin_ns=origin_ns)
        else:
            p = write_rosbag2_log(folder / name, topics, storage=storage, origin_ns=origin_ns)
        out[key] = (p, _write_mcap_map(folder))
    return out


def _write_mf4_example(folder: Path, *, time: np.ndarray, testbed: dict, slow_every: int) -> tuple[Path, Path]:
    """The MF4 example: a fast and a slow data group (every ``slow_every``-th sample), and its mapping."""
    k = slow_every
    fast = ("wheel_velocity", "torsion_bar_torque", "motor_torque", "steering_angle")
    slow = ("rack_force", "motor_velocity")
    groups = [
        Mf4Group(time=time, comment="column and motor torque",
                 channels={TESTBED_NAMES[c][0]: (testbed[TESTBED_NAMES[c][0]], TESTBED_NAMES[c][1]) for c in fast}),
        Mf4Group(time=time[::k], comment="rack force and motor speed",
                 channels={TESTBED_NAMES[c][0]: (testbed[TESTBED_NAMES[c][0]][::k], TESTBED_NAMES[c][1])
                           for c in slow}),
    ]  # fmt: skip
    p = write_mf4_log(folder / "testbed.mf4", groups)
    m = _write_text(folder / "testbed_mf4.toml", _toml_mapping(
        {c: (TESTBED_NAMES[c][0], None) for c in MEASURED},
        "MF4: channel names, the units stored in the file"))  # fmt: skip
    return p, m


# --- CAN traces and MF4 bus logging -------------------------------------------------------------

#: The DBC of the CAN examples: the EPS column and motor at 1 kHz, a multiplexed status message,
#: the testbed's rack force and motor speed on an extended ID at 200 Hz.
SAMPLE_DBC = '''VERSION ""


NS_ :
	CM_
	BA_DEF_
	BA_
	SIG_VALTYPE_

BS_:

BU_: EPS TESTBED

BO_ 257 EPS_1: 8 EPS
 SG_ SteerWhlVel : 0|16@1- (0.01,0) [-327.68|327.67] "deg/s" TESTBED
 SG_ TorsionBarTrq : 23|16@0- (0.001,0) [-32.768|32.767] "Nm" TESTBED
 SG_ EPS1_Counter : 56|4@1+ (1,0) [0|15] "" TESTBED

BO_ 258 EPS_2: 8 EPS
 SG_ MotorTrq : 0|16@1- (1,0) [-32768|32767] "mNm" TESTBED
 SG_ MotorTrqF : 16|32@1- (1,0) [-1000|1000] "Nm" TESTBED

BO_ 259 EPS_STAT: 8 EPS
 SG_ StatMux M : 0|8@1+ (1,0) [0|255] "" TESTBED
 SG_ SteerAngle m0 : 8|32@1- (1,0) [-1000|1000] "deg" TESTBED
 SG_ ColumnTemp m1 : 8|8@1+ (1,-40) [-40|215] "degC" TESTBED
 SG_ MotorCurrent m1 : 23|16@0- (0.01,0) [-327.68|327.67] "A" TESTBED

BO_ 2566851073 RACK: 8 TESTBED
 SG_ RackForce : 0|16@1- (0.001,0) [-32.768|32.767] "kN" EPS
 SG_ MotorSpd : 31|16@0- (0.1,0) [-3276.8|3276.7] "rpm" EPS

CM_ BO_ 257 "Column: steering wheel velocity (Intel, signed) and torsion bar torque (Motorola, signed)";
CM_ BO_ 258 "Motor torque, as an integer in mNm and as an IEEE float in Nm";
CM_ BO_ 259 "Status, multiplexed: steering angle (float) when StatMux is 0, temperature and current when 1";
CM_ BO_ 2566851073 "Testbed (extended ID): rack force and motor speed (Motorola), every 5th sample";
SIG_VALTYPE_ 258 MotorTrqF : 1;
SIG_VALTYPE_ 259 SteerAngle : 1;
'''
#: Where :data:`SAMPLE_DBC` carries each measured channel: ``MESSAGE.SIGNAL`` and its DBC unit.
CAN_SIGNALS = {
    "wheel_velocity": ("EPS_1.SteerWhlVel", "deg/s"),
    "torsion_bar_torque": ("EPS_1.TorsionBarTrq", "Nm"),
    "motor_torque": ("EPS_2.MotorTrq", "mNm"),
    "rack_force": ("RACK.RackForce", "kN"),
    "motor_velocity": ("RACK.MotorSpd", "rpm"),
    "steering_angle": ("EPS_STAT.SteerAngle", "deg"),
}
#: The CAN trace kinds :func:`write_can_log` writes, and their suffixes.
CAN_KINDS = {"blf": ".blf", "asc": ".asc", "candump": ".log", "trc": ".trc"}


def sample_dbc():
    """:data:`SAMPLE_DBC` as a cantools database."""
    import cantools

    return cantools.database.load_string(SAMPLE_DBC, database_format="dbc")


def encode_recording(channels: Mapping[str, np.ndarray], *, time: np.ndarray, rack_every: int = 5,
                     status_every: int = 4, bus: int = 1, origin_ns: int = DEFAULT_ORIGIN_NS):  # fmt: skip
    """The frames of :data:`SAMPLE_DBC` that carry a recording, in time order.

    ``EPS_1`` and ``EPS_2`` at every sample, ``EPS_STAT`` (its multiplexer
    alternating 0, 1) at every ``status_every``-th and ``RACK`` at every
    ``rack_every``-th; the measured
    channels (SI, :data:`MEASURED`) in the DBC's units and resolution.

    Returns
    -------
    epslog.io.can.frames.Frames
        On bus ``bus``, ``time_ns`` from ``origin_ns``.
    """
    from ..io.can.decode import encode_signal
    from ..io.can.frames import Frames
    from ..units import from_si

    db = sample_dbc()
    time = np.asarray(time, dtype=np.float64)
    n = time.size
    values = {c: from_si(np.asarray(channels[c], dtype=np.float64), unit) for c, (_, unit) in CAN_SIGNALS.items()}
    by_signal = {CAN_SIGNALS[c][0]: v for c, v in values.items()}
    by_signal["EPS_1.EPS1_Counter"] = np.arange(n) % 16
    by_signal["EPS_2.MotorTrqF"] = values["motor_torque"] / 1000.0
    by_signal["EPS_STAT.StatMux"] = (np.arange(n) // status_every) % 2
    by_signal["EPS_STAT.ColumnTemp"] = 25.0 + 0.001 * np.arange(n) // 1000
    by_signal["EPS_STAT.MotorCurrent"] = values["motor_torque"] / 1000.0 / 0.05  # torque constant 0.05 Nm/A
    rows = {"EPS_1": np.arange(n), "EPS_2": np.arange(n), "EPS_STAT": np.arange(0, n, status_every),
            "RACK": np.arange(0, n, rack_every)}
    parts = []
    for order, (name, at) in enumerate(rows.items()):
        msg = db.get_message_by_name(name)
        data = np.zeros((at.size, 8), dtype=np.uint8)
        for sig in msg.signals:
            sel = np.ones(at.size, dtype=bool)
            if sig.multiplexer_signal is not None:
                sel = np.isin(by_signal[f"{name}.{sig.multiplexer_signal}"][at], sig.multiplexer_ids)
            sub = data[sel]
            encode_signal(sub, sig, by_signal[f"{name}.{sig.name}"][at][sel])
            data[sel] = sub
        parts.append((at, order, msg, data))
    t_ns = np.concatenate([np.round(time[at] * 1e9).astype(np.int64) for at, _, _, _ in parts])
    rank = np.concatenate([np.full(at.size, order) for at, order, _, _ in parts])
    sort = np.lexsort((rank, t_ns))
    ids = np.concatenate([np.full(at.size, m.frame_id, dtype=np.uint32) for at, _, m, _ in parts])[sort]
    ext = np.concatenate([np.full(at.size, m.is_extended_frame) for at, _, m, _ in parts])[sort]
    return Frames(time_ns=t_ns[sort], ids=ids, extended=ext, bus=np.zeros(ids.size, dtype=np.int16),
                  buses=[str(bus)], length=np.full(ids.size, 8, dtype=np.uint8),
                  data=np.concatenate([d for _, _, _, d in parts])[sort], origin_ns=origin_ns)  # fmt: skip


def _messages(frames):
    """python-can messages of ``frames`` (absolute time stamps; channels as python-can counts them)."""
    import can

    origin = frames.origin_ns or 0
    stamps = ((frames.time_ns + origin) / 1e9).tolist()
    buses = [int(b) - 1 if b.isdigit() else b for b in frames.buses]  # python-can counts BLF and ASC channels from 0
    chans = [buses[b] for b in frames.bus.tolist()]
    lengths = frames.length.tolist()
    for t, i, x, ch, n, row in zip(stamps, frames.ids.tolist(), frames.extended.tolist(), chans, lengths, frames.data):
        yield can.Message(timestamp=t, arbitration_id=i, is_extended_id=x, channel=ch, dlc=n, data=row[:n].tobytes(),
                          is_fd=n > 8, check=False)  # fmt: skip


def write_can_log(path: str | Path, frames, *, kind: str | None = None) -> Path:
    """Write ``frames`` as a CAN trace with python-can's writer of ``kind``.

    Parameters
    ----------
    path : str or Path
        The file.
    frames : epslog.io.can.frames.Frames
        The frames (:func:`encode_recording`); buses ``"1"``, ``"2"``, ...
        (candump writes them as ``can0``, ``can1``, ...).
    kind : {'blf', 'asc', 'candump', 'trc'}, optional
        By default from the suffix (:data:`CAN_KINDS`).
    """
    import can

    path = Path(path)
    if kind is None:
        kind = next((k for k, s in CAN_KINDS.items() if s == path.suffix.lower()), None)
    writers = {"blf": can.BLFWriter, "asc": can.ASCWriter, "candump": can.CanutilsLogWriter, "trc": can.TRCWriter}
    if kind not in writers:
        raise EpslogError(f"unknown CAN trace kind '{kind}' (choose from {', '.join(writers)})")
    with atomic_path(path) as tmp:
        writer = writers[kind](str(tmp))
        try:
            for msg in _messages(frames):
                writer.on_message_received(msg)
        finally:
            writer.stop()
        if kind == "asc":
            _asc_date(tmp)
        if kind == "trc":  # python-can's writer names the file it writes in the header: the temporary one
            tmp.write_text(tmp.read_text(encoding="utf-8").replace(f";   {tmp}\n", f";   {path.name}\n", 1),
                           encoding="utf-8")  # fmt: skip
    return path


def _asc_date(path: Path) -> None:
    """Date the ASC header as its trigger block (python-can's writer dates it with the wall clock)."""
    text = path.read_text(encoding="utf-8")
    head, _, rest = text.partition("\n")
    begin = next((line for line in rest.splitlines() if line.startswith("Begin Triggerblock ")), None)
    if head.startswith("date ") and begin is not None:
        path.write_text("date " + begin[len("Begin Triggerblock ") :] + "\n" + rest, encoding="utf-8")


def write_mf4_bus_log(path: str | Path, frames, *, groups: Sequence[Mf4Group] = ()) -> Path:
    """Write ``frames`` as MF4 bus logging (a ``CAN_DataFrame`` channel group), with ``groups`` of signals besides.

    The layout CANedge, CANape and python-can's ``MF4Writer`` write: one
    structure channel ``CAN_DataFrame`` with ``BusChannel``, ``ID``, ``IDE``,
    ``DLC``, ``DataLength``, ``DataBytes`` (64 bytes), ``Dir``, ``EDL``,
    ``BRS`` and ``ESI`` fields, its source a CAN bus; times in seconds from
    the recording's start (the header's start time, ``frames.origin_ns``).
    """
    import datetime

    from asammdf import MDF, Signal, Source
    from asammdf.blocks.v4_constants import BUS_TYPE_CAN, SOURCE_BUS

    fields = ["BusChannel", "ID", "IDE", "DLC", "DataLength", "DataBytes", "Dir", "EDL", "BRS", "ESI"]
    types = ["<u1", "<u4", "<u1", "<u1", "<u1", "(64,)u1", "<u1", "<u1", "<u1", "<u1"]
    dtype = np.dtype([(f"CAN_DataFrame.{f}", t) for f, t in zip(fields, types)])
    rec = np.zeros(len(frames), dtype=dtype)
    rec["CAN_DataFrame.BusChannel"] = np.asarray([int(b) for b in frames.buses], dtype=np.uint8)[frames.bus]
    rec["CAN_DataFrame.ID"] = frames.ids
    rec["CAN_DataFrame.IDE"] = frames.extended
    rec["CAN_DataFrame.DataLength"] = frames.length
    rec["CAN_DataFrame.DLC"] = np.minimum(frames.length, 8)  # classic CAN: the DLC is the length
    rec["CAN_DataFrame.DataBytes"][:, : frames.data.shape[1]] = frames.data
    t0 = int(frames.time_ns.min()) if len(frames) else 0
    path = Path(path)
    mdf = MDF(version="4.10")
    try:
        mdf.header.start_time = datetime.datetime.fromtimestamp(((frames.origin_ns or 0) + t0) / 1e9,
                                                                tz=datetime.UTC)  # fmt: skip
        for g in groups:
            time = np.asarray(g.time, dtype=np.float64)
            mdf.append([Signal(np.asarray(v, dtype=np.float64), time, name=name, unit=unit)
                        for name, (v, unit) in g.channels.items()], comment=g.comment or "data group")  # fmt: skip
        source = Source(name="CAN", path="CAN", comment="", source_type=SOURCE_BUS, bus_type=BUS_TYPE_CAN)
        mdf.append(Signal(rec, (frames.time_ns - t0) / 1e9, name="CAN_DataFrame", source=source),
                   comment="CAN bus logging")  # fmt: skip
        with atomic_path(path) as tmp, open(tmp, "r+b") as fh:
            mdf.save(fh, overwrite=True, compression=2)
    finally:
        mdf.close()
    return path
