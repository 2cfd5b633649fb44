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
says how many bytes, and which span of messages, were lost.  Before either
engine reads it, every file is checked (:func:`.layout.verify`): a chunk or
record that is corrupt is one error naming its byte, and a message index or
summary that does not match the records it indexes is a warning, the file
then read by the pure-Python engine without them.

The package's parts: :mod:`.layout` (the record scanner, its opcode table,
truncation), :mod:`.engine_rerun` and :mod:`.json_messages` (the fast
engine), :mod:`.engine_python` (the strict one), :mod:`.topics` (what both
return), :mod:`.fields` (field paths) and :mod:`.source` (the
:class:`McapSource` that :func:`epslog.io.read_log` reads).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .layout import MAGIC, Layout, read_layout
from .source import McapSource
from .topics import ENCODINGS, Topic, TopicData

if TYPE_CHECKING:
    from ..options import ReadOptions


def open_mcap(path: Path, options: ReadOptions, *, notes: list[str]) -> McapSource:
    """The :class:`McapSource` of ``path`` read with ``options`` (its format entry's opener)."""
    return McapSource(path, time_source=options.time_source, notes=notes)


def describe_mcap(details: dict) -> str:
    """``MCAP (complete, with summary, chunks zstd; read by rerun), 3 topics``, from the source's details."""
    d = details
    state = "complete" if d.get("complete") else "TRUNCATED"
    summary = "with summary" if d.get("summary") else "no summary"
    comp = ", ".join(d.get("compression") or []) or "not chunked"
    origin = f", starts {d['time_origin']}" if d.get("time_origin") else ""
    topics = len(d.get("topics", {}))
    return f"MCAP ({state}, {summary}, chunks {comp}; read by {d.get('engine')}), {topics} topics{origin}"


__all__ = [
    "ENCODINGS",
    "MAGIC",
    "Layout",
    "McapSource",
    "Topic",
    "TopicData",
    "describe_mcap",
    "open_mcap",
    "read_layout",
]
