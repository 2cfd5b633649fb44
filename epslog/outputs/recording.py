"""Writing a recording whose channels have clocks of their own: MCAP (JSON messages) or MF4, by suffix.

A table (Parquet, CSV) has one time column; a recording of CAN messages,
each on its own schedule, has one clock per message.  These formats keep
them: each :class:`ClockGroup` is one MCAP topic (one JSON message per
sample, its log time the sample's) or one MF4 data group (its master
channel the sample times), with the channels under their canonical names
and, in MF4, their SI units.  epslog's readers (:mod:`epslog.io.mcap`,
:mod:`epslog.io.mdf`) read such a file back without a mapping, each channel
on its own clock.  Written atomically, never over an input.
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from xml.sax.saxutils import escape, quoteattr

import numpy as np

from ..errors import OptionError
from ..files import atomic_path

RECORDING_SUFFIXES = (".mcap", ".mf4")


@dataclass(frozen=True, kw_only=True)
class ClockGroup:
    """Channels sampled together: one MCAP topic, one MF4 data group.

    Attributes
    ----------
    name : str
        The topic (``/sensors/wheel_velocity``); the MF4 group's comment.
    time : ndarray, shape (n,)
        Sample times [s], increasing, from the recording's start (``>= 0``).
    channels : mapping of str to ndarray, each shape (n,)
        Channel name to values (float64).
    """

    name: str
    time: np.ndarray
    channels: Mapping[str, np.ndarray]


def write_recording(
    path: str | Path,
    groups: Sequence[ClockGroup],
    *,
    units: Mapping[str, str],
    metadata: Mapping[str, str] | None = None,
    inputs: Iterable[str | Path] = (),
) -> Path:
    """Write ``groups`` to ``path`` (``.mcap`` or ``.mf4``), atomically, never over one of ``inputs``.

    Parameters
    ----------
    path : str or Path
        ``.mcap``: zstd-chunked, with summary; a JSON schema per topic and
        one JSON object per message, ``{"channel": value, ...}``, log and
        publish time the sample's time in whole nanoseconds.  ``.mf4``: ASAM
        MDF 4.10 (asammdf), one data group per clock.
    groups : sequence of ClockGroup
        The clocks and their channels.
    units : mapping of str to str
        Each channel's unit (stored in MF4; an MCAP message has no units, its
        readers take the canonical channels as SI).
    metadata : mapping of str to str, optional
        Stored as the MCAP metadata record ``epslog``; in MF4 as the
        ``common_properties`` of the header's comment (``<e name="...">``).
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in RECORDING_SUFFIXES:
        raise OptionError(f"{path}: unknown recording format '{path.suffix}' (use .mcap or .mf4)")
    for g in groups:
        if g.time.size and not (g.time[0] >= 0 and np.all(np.diff(g.time) > 0)):
            raise ValueError(f"clock '{g.name}': times must be >= 0 and increasing")
    with atomic_path(path, inputs=inputs) as tmp:
        if suffix == ".mcap":
            _write_mcap(tmp, groups, dict(metadata or {}))
        else:
            _write_mf4(tmp, groups, units, dict(metadata or {}))
    return path


def _write_mcap(tmp: Path, groups: Sequence[ClockGroup], metadata: dict[str, str]) -> None:
    from mcap.writer import CompressionType, Writer

    with open(tmp, "wb") as fh:
        writer = Writer(fh, compression=CompressionType.ZSTD)
        writer.start(profile="", library="epslog")
        ids, payloads, times = [], [], []
        for g in groups:
            props = {name: {"type": "number"} for name in g.channels}
            schema = json.dumps({"title": g.name, "type": "object", "properties": props}).encode()
            sid = writer.register_schema(name=g.name.strip("/").replace("/", "."), encoding="jsonschema", data=schema)
            ids.append(writer.register_channel(topic=g.name, message_encoding="json", schema_id=sid))
            fmt = "{" + ",".join(f'"{name}":%r' for name in g.channels) + "}"
            rows = zip(*(np.asarray(v, dtype=np.float64).tolist() for v in g.channels.values()))
            payloads.append([(fmt % row).encode() for row in rows])
            times.append(np.round(np.asarray(g.time, dtype=np.float64) * 1e9).astype(np.int64))
        which = np.concatenate([np.full(t.size, k) for k, t in enumerate(times)])
        row = np.concatenate([np.arange(t.size) for t in times])
        stamps = np.concatenate(times)
        order = np.argsort(stamps, kind="stable")  # log-time order, as recorders write
        for k, i, ns in zip(which[order].tolist(), row[order].tolist(), stamps[order].tolist()):
            writer.add_message(ids[k], log_time=ns, publish_time=ns, data=payloads[k][i], sequence=i)
        if metadata:
            writer.add_metadata("epslog", metadata)
        writer.finish()


def _write_mf4(tmp: Path, groups: Sequence[ClockGroup], units: Mapping[str, str], metadata: dict[str, str]) -> None:
    from asammdf import MDF, Signal

    mdf = MDF(version="4.10")
    try:
        for g in groups:
            time = np.asarray(g.time, dtype=np.float64)
            mdf.append([Signal(np.asarray(v, dtype=np.float64), time, name=name, unit=units.get(name, ""))
                        for name, v in g.channels.items()], comment=g.name)  # fmt: skip
        mdf.header.start_time = datetime.fromtimestamp(0, tz=UTC)  # the recording's time 0, as in the MCAP file
        props = "".join(f"<e name={quoteattr(k)}>{escape(v)}</e>" for k, v in metadata.items())
        mdf.header.comment = (f"<HDcomment><TX>recorded by epslog, one data group per clock</TX>"
                              f"<common_properties>{props}</common_properties></HDcomment>")  # fmt: skip
        with open(tmp, "r+b") as fh:
            mdf.save(fh, overwrite=True)
    finally:
        mdf.close()
