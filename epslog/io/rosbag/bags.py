"""Opening a bag with rosbags: a ROS 2 bag directory, a lone ``.db3`` storage file, a ROS 1 bag.

:class:`Bag` hides which of rosbags' readers reads the file: the topics with
their message types and counts, the raw messages of some topics in storage
order, their deserialiser and the typestore, and what ``epslog info`` says of
the file.  Every error rosbags (or the sqlite library under it) raises comes
out as one :class:`~epslog.errors.InputFileError` line naming the file.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ...errors import EpslogError, InputFileError
from .types import build_typestore

#: The bag kinds: the name of their format entry to how messages name them.
KINDS = {"rosbag2": "ROS 2 bag", "db3": "ROS 2 db3 file", "rosbag1": "ROS 1 bag"}


@dataclass
class BagTopic:
    """A topic of a bag.

    Attributes
    ----------
    name : str
        ``/eps/column``.
    msgtype : str
        ``geometry_msgs/msg/TwistStamped`` (ROS 1 names too are in this form).
    count : int
        Messages the bag declares for it.
    defined : str
        Where its type's definition comes from: ``"bag"`` or ``"standard"``; ``""`` if nowhere.
    connections : list
        rosbags' connections of the topic.
    """

    name: str
    msgtype: str
    count: int
    defined: str
    connections: list = field(default_factory=list)


def _library_errors() -> tuple[type[BaseException], ...]:
    """The exceptions rosbags and apsw raise on a file they cannot read.

    Besides their own: the decompressors' (lz4 raises ``RuntimeError``, zstd
    its ``ZstdError``, either a ``MemoryError`` for a size no file can hold),
    ``struct.error`` and ``IndexError`` of a record cut short, and the
    ``AssertionError`` of rosbags' checks of a chunk's records against the
    bag's index.
    """
    import struct

    import apsw
    from rosbags.rosbag1 import ReaderError as Ros1Error
    from rosbags.rosbag2 import ReaderError as Ros2Error
    from rosbags.serde import SerdeError

    try:
        from compression.zstd import ZstdError
    except ImportError:
        from backports.zstd import ZstdError

    return (Ros1Error, Ros2Error, SerdeError, apsw.Error, OSError, KeyError, ValueError, EOFError, RuntimeError,
            AssertionError, struct.error, IndexError, ZstdError, MemoryError)  # fmt: skip


def library_message(exc: BaseException) -> str:
    """The first line of what a library's exception says."""
    text = str(exc).strip()
    if not text and isinstance(exc, AssertionError):
        return "a record does not match the bag's index"
    if isinstance(exc, MemoryError):
        return "a record declares more bytes than memory holds"
    return text.splitlines()[0] if text else type(exc).__name__


@contextlib.contextmanager
def translated(path: Path, what: str) -> Iterator[None]:
    """Turn what the readers raise into one :class:`InputFileError` line: ``<path>: corrupt or truncated ...``."""
    try:
        yield
    except EpslogError:
        raise
    except _library_errors() as exc:
        says = library_message(exc)
        raise InputFileError(f"{path}: corrupt or truncated {what} (rosbags says: {says}){_hint(says)}") from None


def _hint(says: str) -> str:
    """What to do about the damage rosbags reports, where there is something to do."""
    if "index looks damaged" in says or "not indexed" in says:
        return "; a ROS 1 bag cut short has no index: 'rosbag reindex' rebuilds it"
    if "end magic" in says or "Truncated record" in says:
        return "; its MCAP storage file alone is read up to the damage"
    return ""


class Bag:
    """An opened bag (see the module docstring).

    Parameters
    ----------
    path : Path
        The bag directory (with ``metadata.yaml``), ``.db3`` file or ROS 1 ``.bag`` file.
    kind : {'rosbag2', 'db3', 'rosbag1'}
        Which of them.

    Raises
    ------
    InputFileError
        The bag cannot be opened: corrupt, truncated, an unsupported storage or compression.
    """

    def __init__(self, path: Path, kind: str):
        self.path = path
        self.kind = kind
        self.ros1 = kind == "rosbag1"
        what = KINDS[kind]
        with translated(path, what):
            if self.ros1:
                from rosbags.rosbag1 import Reader
            elif kind == "db3":
                # the storage reader itself: rosbags' Reader picks it by the suffix, which may be another
                from rosbags.rosbag2.storage_sqlite3 import Sqlite3Reader as Reader
            else:
                from rosbags.rosbag2 import Reader
            self.reader = Reader(path)
            self.reader.open()
        try:
            with translated(path, what):
                self._describe()
            self.typestore, self.unknown = build_typestore(path, self.reader.connections, ros1=self.ros1)
            self._definitions()
        except BaseException:
            self.close()
            raise
        self.deserialize = self.typestore.deserialize_ros1 if self.ros1 else self.typestore.deserialize_cdr

    def _describe(self) -> None:
        reader = self.reader
        self.topics: dict[str, BagTopic] = {}
        for conn in reader.connections:
            t = self.topics.get(conn.topic)
            if t is None:
                t = self.topics[conn.topic] = BagTopic(conn.topic, conn.msgtype, 0, "")
            t.count += conn.msgcount
            t.connections.append(conn)
        meta = reader if self.ros1 else getattr(reader, "storage", reader).metadata
        self.message_count = int(meta.message_count)
        self.start_ns = int(meta.start_time) if self.message_count else None
        self.end_ns = int(meta.end_time) - 1 if self.message_count else None
        if self.ros1:
            self.storage = "rosbag1"
            self.files = [self.path.name]
            self.compression = []
            self.chunks = len(reader.chunk_infos)
            self.ros_distro = None
        else:
            if self.kind == "db3":
                self.storage, self.files = "sqlite3", [self.path.name]
            else:
                storages = reader.storage.storages
                self.storage = "mcap" if storages and type(storages[0]).__name__ == "McapReader" else "sqlite3"
                self.files = [Path(getattr(s, "path", "")).name for s in storages]
            mode = meta.compression_mode
            self.compression = [f"{meta.compression_format} per {mode}"] if mode else []
            self.chunks = None
            self.ros_distro = meta.ros_distro

    def _definitions(self) -> None:
        """Say for each topic where its type's definition comes from (once the typestore is built)."""
        from rosbags.interfaces import MessageDefinitionFormat

        for t in self.topics.values():
            if t.msgtype in self.unknown:
                t.defined = ""
            elif any(c.msgdef.format != MessageDefinitionFormat.NONE for c in t.connections):
                t.defined = "bag"
            else:
                t.defined = "standard"

    def messages(self, topics: Sequence[str]) -> Iterator[tuple[str, int, bytes]]:
        """``(topic, receive time [ns], raw message)`` of ``topics``, in storage order."""
        conns = [c for name in topics for c in self.topics[name].connections]
        with translated(self.path, KINDS[self.kind]):
            for conn, stamp, raw in self.reader.messages(conns):
                yield conn.topic, stamp, raw

    def close(self) -> None:
        """Release the bag's files."""
        reader, self.reader = getattr(self, "reader", None), None
        if reader is not None:
            with contextlib.suppress(Exception):
                reader.close()
