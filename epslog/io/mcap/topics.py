"""The topics of an MCAP file and their decoded messages, as both engines return them."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

#: The supported message encodings and the rerun decoder of each.
ENCODINGS = {"json": "raw", "protobuf": "protobuf", "cdr": "ros2_reflection"}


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



def in_log_time_order(data: TopicData) -> TopicData:
    """``data`` with its messages sorted by log time (stable: equal times keep their order)."""
    if data.log_ns.size > 1 and np.any(np.diff(data.log_ns) < 0):
        import pyarrow as pa

        order = np.argsort(data.log_ns, kind="stable")
        return TopicData(data.log_ns[order], data.publish_ns[order], data.messages.take(pa.array(order)))
    return data

