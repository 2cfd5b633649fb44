"""The :class:`RosbagSource`: a bag's topics as signals on one clock per topic."""

from __future__ import annotations

import gc
import re
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...align.series import Clock
from ...errors import ChannelError, DataError, EpslogError, InputFileError, did_you_mean
from ..source import Signal, TopicSource
from .bags import KINDS, Bag, library_message
from .types import NUMBER_TYPES, FieldPath, field_path, is_number, leaves, stamp_fields

if TYPE_CHECKING:
    from ..described import GroupInfo

_STAMP_CANDIDATES = ("header.stamp", "stamp")
#: Messages of a topic deserialised before their fields are collected into arrays: few enough that
#: the objects held at once stay in the processor's caches and out of the garbage collector's way.
BATCH = 4096


class RosbagSource(TopicSource):
    """A ROS 2 bag directory, a ``.db3`` storage file or a ROS 1 bag (see :mod:`epslog.io.rosbag`).

    Parameters
    ----------
    path : Path
        The bag.
    kind : {'rosbag2', 'db3', 'rosbag1'}
        Its format entry.
    time_source : str, optional
        ``log`` (the receive time the bag stores; default), ``header`` or a field path.
    notes : list of str
        Warnings for the user are appended here.
    """

    def __init__(self, path: Path, kind: str, *, time_source: str | None = None, notes: list[str] | None = None):
        self.path = path
        self.format = kind
        ts = (time_source or "log").strip()
        self.time_source = ts.removeprefix(".")
        if not self.time_source:
            raise EpslogError("the time source must be log, header or a field path")
        if self.time_source == "publish":
            raise EpslogError(
                f"{path}: a {KINDS[kind]} stores one time per message, when it was received: "
                "use --time-source log, header or a field path"
            )
        self.notes = notes if notes is not None else []
        self.bag = Bag(path, kind)
        self.topics = self.bag.topics
        self._values: dict[str, dict[str, np.ndarray]] = {}
        self._log_ns: dict[str, np.ndarray] = {}
        self._clocks: dict[str, Clock] = {}
        self.origin_ns: int | None = None

    def close(self) -> None:
        self.bag.close()

    # fields --------------------------------------------------------------------------------

    def decodable(self, topic: str) -> bool:
        """Whether the type of ``topic``'s messages is known (stored in the bag or standard)."""
        return self.topics[topic].msgtype not in self.bag.unknown

    def fields(self, topic: str) -> list[tuple[str, str]]:
        """``(field path, ROS type)`` of the messages of ``topic``, from its type's definition."""
        return leaves(self.bag.typestore, self.topics[topic].msgtype) if self.decodable(topic) else []

    def _scalars(self, topic: str) -> list[FieldPath]:
        """The numeric fields outside arrays: collected whenever the topic is decoded."""
        return [FieldPath(path=p, type=t, steps=tuple(p.split(".")), indexed=False)
                for p, t in self.fields(topic) if _scalar(p, t)]  # fmt: skip

    def names(self) -> list[str]:
        return [f"{topic}.{p}" for topic in self.topics for p, _ in self.fields(topic) if not p.endswith("[]")]

    def numeric_fields(self, topic: str) -> list[str]:
        return [p for p, t in self.fields(topic) if _scalar(p, t)]

    def _split(self, name: str, context: dict[str, str] | None = None) -> tuple[str, str]:
        """``(topic, field path)`` of a message path ``/topic.field``."""
        best = None
        for topic in self.topics:
            within = name == topic or name.startswith((topic + ".", topic + "["))
            if within and (best is None or len(topic) > len(best)):
                best = topic
        if best is None:
            why = f" ({context[name]})" if context and name in context else ""
            guess = re.split(r"[.\[]", name.removeprefix("/"), maxsplit=1)[0]
            guess = ("/" if name.startswith("/") else "") + guess
            raise ChannelError(f"{self.path}: no topic for '{name}'{why}{did_you_mean(guess, self.topics)}")
        return best, name[len(best) :].lstrip(".")

    def _check_type(self, topic: str) -> None:
        if not self.decodable(topic):
            t = self.topics[topic]
            raise InputFileError(f"{self.path}: topic '{topic}': message type '{t.msgtype}' is "
                                 f"{self.bag.unknown[t.msgtype]}")  # fmt: skip

    def _resolve(self, name: str, topic: str, path: str) -> FieldPath:
        """The field a signal name addresses: ``path``, or a topic's only numeric field."""
        self._check_type(topic)
        store, msgtype = self.bag.typestore, self.topics[topic].msgtype
        if not path:
            numeric = self.numeric_fields(topic)
            if len(numeric) != 1:
                raise ChannelError(f"{self.path}: '{name}' is a topic, not a field; name one of "
                                   + ", ".join(f"{topic}.{p}" for p in numeric[:8]))  # fmt: skip
            path = numeric[0]
        fp = field_path(store, f"{self.path}: '{topic}'", msgtype, path)
        if not is_number(fp.type):
            raise DataError(f"{self.path}: signal '{topic}.{path}' is of type {fp.type}, not a number")
        return fp

    # decoding ------------------------------------------------------------------------------

    def load(self, wanted: dict[str, list[FieldPath]] | None = None) -> None:
        """Decode the topics of ``wanted`` (every decodable topic if ``None``) that lack one of its fields.

        A topic decoded collects its numeric fields outside arrays and the fields asked for.
        """
        if wanted is None:
            wanted = {t: [] for t in self.topics if self.decodable(t) and self.topics[t].count}
        need: dict[str, list[FieldPath]] = {}
        for topic, fps in wanted.items():
            have = self._values.get(topic)
            fps = list(self._scalars(topic) if have is None else []) + list(fps)
            todo = {fp.path: fp for fp in reversed(fps) if have is None or fp.path not in have}
            if todo:
                need[topic] = list(todo.values())
        if need:
            self._decode(need)

    def _decode(self, need: dict[str, list[FieldPath]]) -> None:
        """One pass over the bag's messages of the topics of ``need``, collecting those fields."""
        # the message objects are acyclic and dropped batch by batch: the cycle collector,
        # which their millions of allocations would wake again and again, has nothing to find
        enabled = gc.isenabled()
        gc.disable()
        try:
            self._decode_pass(need)
        finally:
            if enabled:
                gc.enable()

    def _decode_pass(self, need: dict[str, list[FieldPath]]) -> None:
        from rosbags.serde import SerdeError

        deserialize = self.bag.deserialize
        batches: dict[str, tuple[list, list[int], str]] = {t: ([], [], self.topics[t].msgtype) for t in need}
        chunks: dict[str, dict[str, list[np.ndarray]]] = {t: {fp.path: [] for fp in fps} for t, fps in need.items()}
        getters = {t: [(fp.path, fp.getter(), NUMBER_TYPES[fp.type], fp) for fp in fps] for t, fps in need.items()}
        counts = dict.fromkeys(need, 0)
        for topic, stamp, raw in self.bag.messages(list(need)):
            msgs, stamps, msgtype = batches[topic]
            try:
                msgs.append(deserialize(raw, msgtype))
            except SerdeError as exc:
                n = counts[topic] + len(msgs) + 1
                raise InputFileError(f"{self.path}: topic '{topic}', message {n}: cannot decode it as {msgtype} "
                                     f"(rosbags says: {library_message(exc)})") from None  # fmt: skip
            stamps.append(stamp)
            if len(msgs) >= BATCH:
                self._collect(topic, msgs, getters[topic], chunks[topic], counts[topic])
                counts[topic] += len(msgs)
                msgs.clear()
        for topic, (msgs, _, _) in batches.items():
            if msgs:
                self._collect(topic, msgs, getters[topic], chunks[topic], counts[topic])
        for topic, (_, stamps, _) in batches.items():
            log_ns = np.array(stamps, dtype=np.int64)
            order = None
            if log_ns.size > 1 and np.any(np.diff(log_ns) < 0):
                order = np.argsort(log_ns, kind="stable")  # files of a bag, or chunks, out of time order
            if topic not in self._log_ns:
                self._log_ns[topic] = log_ns if order is None else log_ns[order]
            values = self._values.setdefault(topic, {})
            for path, parts in chunks[topic].items():
                arr = np.concatenate(parts) if parts else np.empty(0, dtype=np.float64)
                values[path] = arr if order is None else arr[order]

    def _collect(self, topic: str, msgs: list, getters: list, chunks: dict[str, list[np.ndarray]], done: int) -> None:
        """Append each field's values in the messages ``msgs`` (after ``done`` of the topic) to ``chunks``."""
        n = len(msgs)
        for path, get, dtype, fp in getters:
            try:
                chunks[path].append(np.fromiter(get(msgs), dtype=dtype, count=n))
            except IndexError:
                short = next(i for i, m in enumerate(msgs) if not _has(fp, m))
                raise DataError(f"{self.path}: '{topic}.{path}' has no such element in message "
                                f"{done + short + 1} of the topic") from None  # fmt: skip

    # clocks --------------------------------------------------------------------------------

    def _time_ns(self, topic: str) -> tuple[np.ndarray, str]:
        ts = self.time_source
        if ts == "log":
            return self._log_ns[topic], "receive time"
        store, msgtype = self.bag.typestore, self.topics[topic].msgtype
        for path in _STAMP_CANDIDATES if ts == "header" else (ts,):
            pair = stamp_fields(store, msgtype, path)
            if pair is not None:
                values = self._values[topic]
                return values[pair[0]].astype(np.int64) * 1_000_000_000 + values[pair[1]].astype(np.int64), \
                    f"stamp '{path}'"
        if ts == "header":
            raise ChannelError(f"{self.path}: topic '{topic}' ({msgtype}) has no header stamp (looked for "
                               f"{', '.join(_STAMP_CANDIDATES)})")  # fmt: skip
        try:
            fp = field_path(store, f"{self.path}: '{topic}'", msgtype, ts)
        except ChannelError:
            fields = [p for p, _ in self.fields(topic)]
            raise ChannelError(f"{self.path}: topic '{topic}' ({msgtype}) has no time field '{ts}'"
                               f"{did_you_mean(ts, fields)}") from None  # fmt: skip
        if not is_number(fp.type):
            raise DataError(f"{self.path}: topic '{topic}', time field '{ts}': of type {fp.type}, not a time")
        self.load({topic: [fp]})
        arr = self._values[topic][fp.path]
        if arr.dtype.kind == "f":
            return np.round(arr * 1e9).astype(np.int64), f"time field '{ts}'"
        return arr.astype(np.int64), f"time field '{ts}'"

    def file_origin_ns(self) -> int | None:
        return self.bag.start_ns if self.time_source == "log" else None

    # Source --------------------------------------------------------------------------------

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        parts = [self._split(n, context) for n in names]
        fps = [self._resolve(n, t, p) for n, (t, p) in zip(names, parts)]
        wanted: dict[str, list[FieldPath]] = {}
        for (topic, _), fp in zip(parts, fps):
            if self.topics[topic].count == 0:
                raise ChannelError(f"{self.path}: topic '{topic}' has no messages")
            wanted.setdefault(topic, []).append(fp)
        self.load(wanted)
        clocks = self.clocks(list(wanted))
        out = []
        for name, (topic, _), fp in zip(names, parts, fps):
            values = np.ascontiguousarray(self._values[topic][fp.path], dtype=np.float64)
            out.append(Signal(name, values, clocks[topic], None, f"signal '{topic}.{fp.path}'"))
        return out

    def time_channel(self) -> tuple[str, str | None]:
        what = "receive" if self.time_source == "log" else self.time_source
        return f"{KINDS[self.format]} {what} time of each topic", "s"

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        from ..described import FieldInfo, GroupInfo, clock_info, strip_path

        self.load()
        with_data = [t for t in self._values if self._log_ns[t].size]
        errors: dict[str, str] = {}
        clocks = self.clocks(with_data, errors=errors)
        groups = []
        for topic, t in self.topics.items():
            fields = [FieldInfo(name=f"{topic}.{p}", unit=None, type=typ, numeric=_scalar(p, typ))
                      for p, typ in self.fields(topic)]  # fmt: skip
            where = {"bag": "definition stored in the bag", "standard": "standard type"}.get(
                t.defined, self.bag.unknown.get(t.msgtype, ""))
            desc = f"{t.msgtype} ({where}), {t.count} messages"
            if topic in errors:
                desc += f"; {strip_path(errors[topic], self.path)}"
            clock = clock_info(clocks[topic], gap_factor=gap_factor) if topic in clocks else None
            groups.append(GroupInfo(name=topic, kind="topic", description=desc, clock=clock, fields=fields))
        return groups

    def details(self) -> dict:
        bag = self.bag
        d = {
            "kind": bag.kind,
            "storage": bag.storage,
            "files": list(bag.files),
            "messages": bag.message_count,
            "compression": list(bag.compression),
            "time_source": self.time_source,
            "topics": {
                t.name: {"type": t.msgtype, "messages": t.count, "definition": t.defined or None}
                for t in self.topics.values()
            },
        }
        if bag.chunks is not None:
            d["chunks"] = bag.chunks
        if bag.ros_distro:
            d["ros_distro"] = bag.ros_distro
        origin = self.origin_ns if self.origin_ns is not None else bag.start_ns
        if origin is not None:
            d["time_origin_ns"] = origin
            if origin > 946_684_800 * 10**9:  # after 2000-01-01: a wall-clock time
                d["time_origin"] = datetime.fromtimestamp(origin / 1e9, tz=UTC).isoformat()
        return d


def _scalar(path: str, typ: str) -> bool:
    """Whether the field :func:`~epslog.io.rosbag.types.leaves` lists is a number outside an array: a signal."""
    return is_number(typ) and not path.endswith("[]")


def _has(fp: FieldPath, message) -> bool:
    """Whether ``message`` has the array element ``fp`` names."""
    try:
        next(iter(fp.getter()([message])))
    except IndexError:
        return False
    return True
