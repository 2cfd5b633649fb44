"""ROS bag readers: a ROS 2 bag directory, a lone ``.db3`` storage file, a ROS 1 ``.bag``; one clock per topic.

What ``ros2 bag record`` leaves is a directory: ``metadata.yaml`` and its
storage files, sqlite3 (``.db3``, the default before Jazzy) or MCAP.  A ROS 1
recorder writes one ``.bag`` file (``#ROSBAG V2.0``).  All three are read with
the pure-Python rosbags library: its ``rosbag2.Reader`` opens the directory
(its storage files in order, either storage, message or file compression) or
a lone ``.db3`` file, its ``rosbag1.Reader`` a ROS 1 bag.

A signal is addressed as in MCAP files (:mod:`epslog.io.mcap`):
``/topic.field.subfield``, ``velocity[0]`` for an array element, so that one
mapping serves an MCAP file and a bag of the same recording; a topic with a
single number (``std_msgs/msg/Float64``) can be named by the topic alone.
Its time is the receive time the bag stores for each message (``log``, the
default), the message's ``header.stamp`` (``header``) or any time field
(a ``{sec, nanosec}`` struct, integer nanoseconds or float seconds).  Times
count from the bag's first message (header stamps from the first stamp read);
the absolute origin is kept in the metadata.

Message types come from the definitions the bag stores (ROS 2 metadata and
``message_definitions`` table, ROS 1 connection headers), so a custom message
reads without its package; a type the bag does not define is taken from
rosbags' standard types of the bag's ROS version (std_msgs, sensor_msgs,
geometry_msgs, ...).  Each file gets its own typestore.

Decoding is per message (rosbags' deserialisers are); the fields are then
collected into one numpy array per topic and field by C-level iteration
(``np.fromiter`` over ``map(attrgetter(...))``), batch by batch, so that the
message objects of a long recording are not all held at once.

A ROS 2 bag directory with MCAP storage goes through rosbags too, not the
MCAP reader of :mod:`epslog.io.mcap`: a bag may be split over several
storage files, compressed file by file, and its topics and types are
declared in ``metadata.yaml``; one reader for both storages keeps one clock
per topic across the files and the same signals, time sources and messages
for sqlite3 and MCAP bags.  A ``.mcap`` file given on its own is read by the
MCAP reader, which is faster.

The package's parts: :mod:`.bags` (opening, errors), :mod:`.types` (the
typestore, field paths) and :mod:`.source` (the :class:`RosbagSource`).
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from .source import RosbagSource

if TYPE_CHECKING:
    from ..options import ReadOptions


def open_rosbag2(path: Path, options: ReadOptions, *, notes: list[str]) -> RosbagSource:
    """The :class:`RosbagSource` of the ROS 2 bag directory ``path`` (its format entry's opener)."""
    return RosbagSource(path, "rosbag2", time_source=options.time_source, notes=notes)


def open_db3(path: Path, options: ReadOptions, *, notes: list[str]) -> RosbagSource:
    """The :class:`RosbagSource` of the lone sqlite3 storage file ``path``."""
    return RosbagSource(path, "db3", time_source=options.time_source, notes=notes)


def open_rosbag1(path: Path, options: ReadOptions, *, notes: list[str]) -> RosbagSource:
    """The :class:`RosbagSource` of the ROS 1 bag ``path``."""
    return RosbagSource(path, "rosbag1", time_source=options.time_source, notes=notes)


def _topics_and_origin(d: dict) -> str:
    n = len(d.get("topics", {}))
    origin = f", starts {d['time_origin']}" if d.get("time_origin") else ""
    return f"{n} topic{'s' if n != 1 else ''}, {d.get('messages', 0)} messages{origin}"


def describe_rosbag2(details: dict) -> str:
    """``ROS 2 bag (sqlite3 storage, 1 file: rec_0.db3), 3 topics, 6600 messages, starts ...``."""
    d = details
    files = d.get("files", [])
    comp = f", {', '.join(d['compression'])} compression" if d.get("compression") else ""
    distro = f", {d['ros_distro']}" if d.get("ros_distro") else ""
    listed = ", ".join(files[:3]) + (", ..." if len(files) > 3 else "")
    return (f"ROS 2 bag ({d.get('storage')} storage, {len(files)} file{'s' if len(files) != 1 else ''}: {listed}"
            f"{comp}{distro}), {_topics_and_origin(d)}")  # fmt: skip


def describe_db3(details: dict) -> str:
    """``ROS 2 db3 file (sqlite3 storage, read without its bag directory), 3 topics, ...``."""
    return f"ROS 2 db3 file (sqlite3 storage, read without its bag directory), {_topics_and_origin(details)}"


def describe_rosbag1(details: dict) -> str:
    """``ROS 1 bag (V2.0, 4 chunks), 3 topics, ...``."""
    return f"ROS 1 bag (V2.0, {details.get('chunks', 0)} chunks), {_topics_and_origin(details)}"


__all__ = [
    "RosbagSource",
    "describe_db3",
    "describe_rosbag1",
    "describe_rosbag2",
    "open_db3",
    "open_rosbag1",
    "open_rosbag2",
]
