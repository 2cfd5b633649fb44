"""Writing the estimates as an MCAP file for Foxglove and PlotJuggler, block by block: a topic per column.

Each column but ``time`` is one topic, ``/estimates/<name>`` for an
estimate and ``/log/<name>`` for a channel of the log copied beside them,
with a JSON schema of its own (``jsonschema``, what Foxglove and
PlotJuggler decode without a plug-in) and JSON messages::

    {"timestamp": {"sec": 1700000000, "nsec": 1000000}, "value": 1.25}

one per sample, its log and publish time the sample's instant [ns]: the
log's time origin (where the file it was read from has one, an MCAP file's
first log time say) plus the log's time as read, so that the estimates of
an MCAP log overlay its own topics at the same instants.  ``timestamp`` is
that instant again in Foxglove's time layout; the unit is in the schema (the
``value``'s ``description`` and ``unit``) and in the channel's metadata
(``unit``, ``description``).  A value that is not finite is no message
(JSON has no NaN).

The messages go out as they are made (zstd chunks), in log-time order, so a
long log costs memory one block.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Iterable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataError
from ..files import atomic_path

if TYPE_CHECKING:
    from .formats import OutputColumn

_NS = 1_000_000_000
#: Rows whose messages are made at once: a few MB of message texts.
BATCH_ROWS = 16_384


def topic_of(column: OutputColumn) -> str:
    """The topic of ``column``: ``/estimates/driver_torque_est``, ``/log/wheel_velocity``."""
    return f"/{column.group}/{column.name}" if column.group else f"/{column.name}"


def schema_of(column: OutputColumn) -> dict:
    """The JSON schema of ``column``'s messages: a ``timestamp`` ``{sec, nsec}`` and a ``value`` with its unit."""
    unit = f" [{column.unit}]" if column.unit else ""
    stamp = {"type": "object", "title": "time", "description": "the sample's instant, as the message's log time",
             "properties": {"sec": {"type": "integer", "minimum": 0},
                            "nsec": {"type": "integer", "minimum": 0, "maximum": _NS - 1}},
             "required": ["sec", "nsec"]}  # fmt: skip
    value = {"type": "number", "description": f"{column.comment}{unit}", "unit": column.unit}
    return {"title": column.name, "description": f"{column.comment}{unit}", "type": "object",
            "properties": {"timestamp": stamp, "value": value}, "required": ["timestamp", "value"]}  # fmt: skip


class McapWriter:
    """An open MCAP output: :meth:`write` sends rows as messages (see :func:`open_mcap`)."""

    def __init__(self, writer, columns: Sequence[OutputColumn], channel_ids: Sequence[int], origin_ns: int,
                 path: Path):  # fmt: skip
        self._writer = writer
        self._columns = [c for c in columns if c.name != "time"]
        self._ids = list(channel_ids)
        self._sequence = [0] * len(self._ids)
        self._origin = int(origin_ns)
        self._path = path
        self.names = tuple(c.name for c in columns)
        self.rows = 0

    def write(self, block: Mapping[str, np.ndarray]) -> None:
        """Send rows: float64 arrays of one length under every column's name, ``time`` [s] among them.

        A long block goes out :data:`BATCH_ROWS` rows at a time: the messages
        of those rows are what memory holds beside the arrays.
        """
        if set(block) != set(self.names):
            raise ValueError(f"columns {sorted(block)} do not match the file's {sorted(self.names)}")
        n = np.asarray(block["time"]).size
        for a in range(0, n, BATCH_ROWS):
            self._send({name: np.asarray(v, dtype=np.float64)[a:a + BATCH_ROWS] for name, v in block.items()})

    def _send(self, block: Mapping[str, np.ndarray]) -> None:
        import pyarrow as pa
        import pyarrow.compute as pc

        time = block["time"]
        ns = self._instants(time)
        stamps = pc.binary_join_element_wise('{"timestamp":{"sec":', pa.array(ns // _NS).cast(pa.string()),
                                             ',"nsec":', pa.array(ns % _NS).cast(pa.string()), '},"value":', "")
        payloads, kept = [], []
        for c in self._columns:  # the JSON text of every message, made by arrow (shortest round-trip floats)
            values = block[c.name]
            finite = np.isfinite(values)
            text = pc.binary_join_element_wise(stamps, pa.array(np.where(finite, values, 0.0)).cast(pa.string()),
                                               "}", "")  # fmt: skip
            payloads.append(text.cast(pa.binary()).to_pylist())
            kept.append(finite.tolist())
        add, ids, seq = self._writer.add_message, self._ids, self._sequence
        for i, t in enumerate(ns.tolist()):  # log-time order: every topic's message of a sample, then the next
            for k, cid in enumerate(ids):
                if kept[k][i]:
                    add(cid, log_time=t, publish_time=t, data=payloads[k][i], sequence=seq[k])
                    seq[k] += 1
        self.rows += time.size

    def _instants(self, time: np.ndarray) -> np.ndarray:
        """The samples' instants [ns]: the origin plus the log's time, refused before 1970 (MCAP's time 0)."""
        ns = self._origin + np.round(time * 1e9).astype(np.int64)
        if ns.size and ns.min() < 0:
            first = float(time[int(np.argmin(ns))])
            raise DataError(f"{self._path}: the log's time {first:.9g} s comes before MCAP's time 0 (an MCAP log "
                            "time counts ns from 0): write .mf4, .parquet or .csv, or read the log with a "
                            "time offset in its map")  # fmt: skip
        return ns


@contextlib.contextmanager
def open_mcap(
    path: str | Path,
    columns: Sequence[OutputColumn],
    *,
    metadata: Mapping[str, str] | None = None,
    origin_ns: int | None = None,
    inputs: Iterable[str | Path] = (),
    into: str | Path | None = None,
) -> Iterator[McapWriter]:
    """Open ``path`` for writing ``columns`` as MCAP topics, block by block, atomically.

    Parameters
    ----------
    path : str or Path
        The ``.mcap`` file.
    columns : sequence of OutputColumn
        ``time`` [s] and the columns, each a topic (:func:`topic_of`).
    metadata : mapping of str to str, optional
        Stored as the metadata record ``epslog``.
    origin_ns : int, optional
        The instant of the log's time 0 [ns]; 0 without one (the log's
        time as read is then the log time).
    inputs : iterable of paths
        Files the output must not overwrite.
    into : path, optional
        A temporary file to write instead, renamed by the caller
        (:func:`epslog.files.atomic_paths`).

    Yields
    ------
    McapWriter
        Call :meth:`McapWriter.write` with each block of rows.
    """
    from mcap.writer import CompressionType, Writer

    path = Path(path)
    with atomic_path(path, inputs=inputs, into=into) as tmp, open(tmp, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD)
        writer.start(profile="", library="epslog")
        ids = []
        for c in columns:
            if c.name == "time":
                continue
            sid = writer.register_schema(name=f"epslog.{c.group or 'log'}.{c.name}", encoding="jsonschema",
                                         data=json.dumps(schema_of(c)).encode())  # fmt: skip
            ids.append(writer.register_channel(topic=topic_of(c), message_encoding="json", schema_id=sid,
                                               metadata={"unit": c.unit, "description": c.comment}))  # fmt: skip
        out = McapWriter(writer, columns, ids, 0 if origin_ns is None else origin_ns, path)
        yield out
        if metadata:
            writer.add_metadata("epslog", {str(k): str(v) for k, v in metadata.items()})
        writer.finish()
