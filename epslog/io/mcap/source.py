"""The :class:`McapSource`: an MCAP file's topics as signals on one clock per topic."""

from __future__ import annotations

import mmap
import re
from collections.abc import Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ...align.series import Clock
from ...errors import ChannelError, DataError, EpslogError, InputFileError, did_you_mean
from ..source import Signal, TopicSource
from . import engine_python, engine_rerun
from .fields import is_number_type, is_numeric_type_name, leaves, tokens
from .layout import loss_warning, read_layout
from .topics import ENCODINGS, Topic, TopicData

if TYPE_CHECKING:
    from ..described import GroupInfo

_STAMP_CANDIDATES = ("header.stamp", "timestamp", "header.timestamp", "stamp")
_SEC = ("sec", "secs", "seconds")
_NSEC = ("nanosec", "nsec", "nanos", "nanoseconds", "nsecs")


class McapSource(TopicSource):
    """An MCAP file (see :mod:`epslog.io.mcap`).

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
                self.layout = read_layout(path, data)
        except ValueError:  # mmap of an empty file
            raise InputFileError(f"{path}: empty file, not an MCAP file") from None
        except OSError as exc:
            raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
        lay = self.layout
        if lay.partial and lay.partial.get("corrupt"):
            raise InputFileError(
                f"{path}: corrupt MCAP file: no valid record at byte {lay.partial['offset']} of {lay.size}"
            )
        if lay.corrupt is not None:
            raise InputFileError(f"{path}: corrupt MCAP file ({lay.corrupt.what}, at byte {lay.corrupt.offset})")
        if lay.index_damage is not None:
            d = lay.index_damage
            self.notes.append(f"{path}: corrupt MCAP index ({d.what}, at byte {d.offset}); its records are sound "
                              "and read one by one without the indexes")  # fmt: skip
        fast = lay.complete and lay.summary and lay.chunk_indexes > 0 and lay.index_damage is None
        # rerun recovers a file without summary (or cut short) chunk by chunk, but drops a
        # chunk whose message indexes are missing: such files are read the slow, strict way
        recover = not fast and lay.chunks > 0 and not lay.loose_messages and lay.indexed_chunks == lay.chunks
        # the compiled reader reads the footer's summary whatever it is told: not after a corrupt one
        recover = recover and lay.index_damage is None
        self.engine = "rerun" if (fast or recover) else "python"
        self.recover = recover
        self._data: dict[str, TopicData] = {}
        self._partial: set[str] = set()
        self._damage: dict | None = None
        self._clocks: dict[str, Clock] = {}
        self.origin_ns: int | None = None
        self.file_start_ns: int | None = None
        self.topics: dict[str, Topic]
        if self.engine == "rerun":
            self.topics, self.file_start_ns = engine_rerun.read_topics(path, recover=recover, counts=lay.channel_counts)
        else:
            self.topics, data, damage = engine_python.read_python(path, None, lay)
            self._data.update(data)
            self._damage = damage
            firsts = [int(d.log_ns.min()) for d in data.values() if len(d.log_ns)]
            self.file_start_ns = min(firsts) if firsts else None
            if lay.complete and damage.get("error"):
                raise InputFileError(f"{path}: corrupt MCAP file: {damage['error']}")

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
                got = engine_rerun.read_rerun(self.path, todo, recover=self.recover, fields=fields)
            except ValueError as exc:
                says = str(exc).splitlines()[0]
                raise InputFileError(f"{self.path}: corrupt MCAP file (the reader says: {says})") from None
            short = [n for n, t in todo.items()
                     if t.count is not None and (len(got[n].log_ns) if n in got else 0) < t.count]  # fmt: skip
            if short and not self.recover:
                # rerun returned fewer messages than the file declares: read it the slow, strict way
                self.engine = "python"
                self.topics, data, self._damage = engine_python.read_python(self.path, None, self.layout)
                self._data.update(data)
                firsts = [int(d.log_ns.min()) for d in data.values() if len(d.log_ns)]
                self.file_start_ns = min(firsts) if firsts else None
                return
            self._data.update(got)
            if fields:
                self._partial.update(n for n in got if n in fields and self.topics[n].encoding == "json")
        else:
            _, data, self._damage = engine_python.read_python(self.path, set(todo), self.layout)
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
        self.notes.append(loss_warning(self.path, self.layout, read, last, origin))

    def message_count(self, topic: str) -> int:
        """Messages of ``topic`` decoded so far (0 before :meth:`load`)."""
        data = self._data.get(topic)
        return len(data.log_ns) if data is not None else 0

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
            damage = ""
            if not self.layout.complete:
                damage = "; the file is truncated, and what it holds before the damage has no such topic"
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
            for path, _ in self.fields(topic):
                if not path.endswith("[]"):
                    out.append(f"{topic}.{path}")
        return out

    def numeric_fields(self, topic: str) -> list[str]:
        return [p for p, typ in self.fields(topic) if not p.endswith("[]") and is_numeric_type_name(typ)]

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
        for tok in tokens(path):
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

    def file_origin_ns(self) -> int | None:
        return int(self.file_start_ns) if self.time_source in ("log", "publish") and self.file_start_ns is not None \
            else None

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
                numeric = self.numeric_fields(topic)
                if len(numeric) != 1:
                    raise ChannelError(
                        f"{self.path}: '{name}' is a topic, not a field; name one of "
                        + ", ".join(f"{topic}.{p}" for p in numeric[:8])
                    )
                path = numeric[0]
            arr = self._field(topic, path)
            if not is_number_type(arr.type):
                raise DataError(f"{self.path}: signal '{name}' is of type {arr.type}, not a number")
            values = arr.cast(pa.float64()).to_numpy()
            out.append(Signal(name, np.ascontiguousarray(values, dtype=np.float64), clocks[topic], None,
                              f"signal '{topic}.{path}'"))  # fmt: skip
        return out

    def time_channel(self) -> tuple[str, str | None]:
        return f"MCAP {self.time_source} time of each topic", "s"

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        from ..described import FieldInfo, GroupInfo, clock_info, strip_path

        self.load()
        with_data = [t for t in self.topics if self.message_count(t)]
        errors: dict[str, str] = {}
        clocks = self.clocks(with_data, errors=errors)
        self.warn_damage()  # a truncated file says so, whatever else can be read
        groups = []
        for topic, t in self.topics.items():
            fields = [FieldInfo(name=f"{topic}.{p}", unit=None, type=typ,
                                numeric=is_numeric_type_name(typ) and not p.endswith("[]"))
                      for p, typ in (self.fields(topic) if topic in with_data else [])]  # fmt: skip
            desc = f"{t.encoding}, {t.schema or 'no schema'}, {self.message_count(topic)} messages"
            clock = clock_info(clocks[topic], gap_factor=gap_factor) if topic in clocks else None
            if topic in errors:
                desc += f"; {strip_path(errors[topic], self.path)}"
            groups.append(GroupInfo(name=topic, kind="topic", description=desc, clock=clock, fields=fields))
        return groups

    def details(self) -> dict:
        lay = self.layout
        d = {
            "engine": self.engine + (" (recovering)" if self.recover else ""),
            "complete": lay.complete,
            "summary": lay.summary,
            "compression": sorted(lay.compression),
            "time_source": self.time_source,
            "topics": {t.name: {"encoding": t.encoding, "schema": t.schema, "messages": t.count}
                       for t in self.topics.values()},  # fmt: skip
        }
        if self.origin_ns is not None:
            d["time_origin_ns"] = self.origin_ns
            if self.origin_ns > 946_684_800 * 10**9:  # after 2000-01-01: a wall-clock time
                d["time_origin"] = datetime.fromtimestamp(self.origin_ns / 1e9, tz=UTC).isoformat()
        return d

