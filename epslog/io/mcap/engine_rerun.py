"""The fast engine: rerun-sdk's compiled MCAP reader (:class:`rerun.chunk.McapReader`).

It decodes protobuf and ROS 2 messages into Arrow itself; JSON messages come
as raw bytes, which :func:`~epslog.io.mcap.json_messages.parse_json` reads in
bulk.  It takes chunked files, with or without a summary section, and
recovers a file cut short chunk by chunk.
"""

from __future__ import annotations

import contextlib
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

from ...errors import InputFileError
from ...runtime.interrupts import native_call
from .json_messages import parse_json
from .topics import ENCODINGS, Topic, TopicData, in_log_time_order


def _escape_re2(text: str) -> str:
    return "".join("\\" + c if (c.isascii() and not c.isalnum() and c not in "_ ") else c for c in text)


@contextlib.contextmanager
def stderr_to_void():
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


#: Decode files of more messages than this in two time slices at once (rerun's
#: reader runs on one core; two readers of half the time span each use two).
PARALLEL_MESSAGES = 200_000


def read_topics(path: Path, *, recover: bool, counts: dict[int, int] | None) -> tuple[dict[str, Topic], int | None]:
    """The topics of the file from the reader's summary (or its recovery pass), and its first message time [ns].

    ``counts`` are the messages per channel id the layout scan found; the
    reader's own counts are used without them.
    """
    from rerun.chunk import McapReader

    try:
        with native_call(), stderr_to_void() if recover else contextlib.nullcontext():
            info = McapReader(str(path), timeline_type="duration_ns", recover=recover).info()
    except ValueError as exc:
        raise InputFileError(f"{path}: corrupt MCAP file (the reader says: {str(exc).splitlines()[0]})") from None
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
    return topics, info.message_start_time_ns


def read_rerun(
    path: Path, topics: dict[str, Topic], *, recover: bool, fields: dict[str, list[str]] | None = None
) -> dict[str, TopicData]:
    """Decode ``topics`` with rerun's compiled MCAP reader.

    ``fields`` names, per JSON topic, the only fields needed (see
    :func:`parse_json`); all are parsed for topics it leaves out.
    """
    out: dict[str, TopicData] = {}
    # the signals end the process even while the main thread waits, GIL held, on the reader's spinning threads
    with native_call(), stderr_to_void() if recover else contextlib.nullcontext():
        for names in _passes(topics):
            heavy = sum(topics[n].count or 0 for n in names)
            if heavy > PARALLEL_MESSAGES and not recover:
                parts = _scan_in_two_halves(path, names)
            else:
                parts = _scan(path, names, None, recover=recover)
            for name, chunks in parts.items():
                if chunks:
                    out[name] = _topic_data(path, name, chunks, fields.get(name) if fields else None)
    return out


def _entity_path(topic: str) -> str:
    """The rerun entity path the reader files a topic's messages under."""
    from rerun_bindings import escape_entity_path_part

    return "/" + "/".join(escape_entity_path_part(p) for p in topic.split("/") if p)


def _passes(topics: dict[str, Topic]) -> list[list[str]]:
    """The topics in groups the reader can read together: one pass for all, unless entity paths coincide."""
    by_entity: dict[str, list[str]] = {}
    for name in topics:
        by_entity.setdefault(_entity_path(name), []).append(name)
    # topics whose entity paths coincide ("/a" and "a/") are read one at a time
    passes = [[names[0] for names in by_entity.values() if len(names) == 1]]
    passes += [[n] for names in by_entity.values() if len(names) > 1 for n in names]
    return [names for names in passes if names]


def _reader(path: Path, names: list[str], *, recover: bool):
    from rerun.chunk import McapReader

    return McapReader(
        str(path),
        timeline_type="duration_ns",
        decoders=sorted(set(ENCODINGS.values())),
        include_topic_regex=[f"^{_escape_re2(n)}$" for n in names],
        recover=recover,
    )


def _scan_in_two_halves(path: Path, names: list[str]) -> dict[str, list]:
    """:func:`_scan` of the first and the second half of the time span, on two threads."""
    from concurrent.futures import ThreadPoolExecutor

    lo, hi = _reader(path, names, recover=False).time_bounds()
    mid = lo + (hi + 1 - lo) // 2
    with ThreadPoolExecutor(2) as pool:
        halves = list(pool.map(lambda b: _scan(path, names, b, recover=False), [(lo, mid), (mid, hi + 1)]))
    return {n: halves[0][n] + halves[1][n] for n in names}


def _scan(path: Path, names: list[str], bounds: tuple[int, int] | None, *, recover: bool) -> dict[str, list]:
    """The chunks the reader returns for each topic of ``names``, within ``bounds`` [ns] if given.

    Each chunk is ``(log_ns, publish_ns, messages, raw)``: ``raw`` for JSON
    messages handed over as bytes.
    """
    import pyarrow as pa

    wanted = {_entity_path(n): n for n in names}
    parts: dict[str, list] = {n: [] for n in names}
    reader = _reader(path, names, recover=recover)
    stream = reader.stream(start_time_ns=bounds[0], end_time_ns=bounds[1]) if bounds else reader.stream()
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
            raise InputFileError(
                f"{path}: topic '{name}': the reader returned {len(flat)} messages for {len(msgs)} rows"
            )
        log = rb.column("message_log_time").view(pa.int64()).to_numpy(zero_copy_only=False)
        pub = rb.column("message_publish_time").view(pa.int64()).to_numpy(zero_copy_only=False) \
            if "message_publish_time" in cols else log  # fmt: skip
        parts[name].append((log, pub, flat, comp[0] == "McapMessage:data"))
    return parts


def _topic_data(path: Path, name: str, chunks: list, fields: list[str] | None) -> TopicData:
    """One topic's chunks as :class:`TopicData` (JSON parsed, only ``fields`` if given), in log-time order."""
    import pyarrow as pa

    log = np.concatenate([c[0] for c in chunks]).astype(np.int64, copy=False)
    pub = np.concatenate([c[1] for c in chunks]).astype(np.int64, copy=False)
    if chunks[0][3]:
        messages = parse_json(path, name, [_binary_view(c[2]) for c in chunks], fields)
    else:
        messages = pa.chunked_array([c[2] for c in chunks])
    return in_log_time_order(TopicData(log, pub, messages))
