"""Writing NI TDMS files (npTDMS) as LabVIEW and a DAQ write them, for the tests and the shipped examples.

:func:`write_tdms_log` writes one group per :class:`TdmsGroupData`: waveform
channels (``wf_start_time``, ``wf_start_offset``, ``wf_increment``,
``wf_samples``) or channels timed by a time channel of their group, units in
``unit_string``, in one segment or many (a logging loop appending the next
samples of every channel each iteration; the properties in the first
segment only, as LabVIEW writes them), optionally with the ``.tdms_index``
file LabVIEW writes beside it.  :func:`write_tdms_examples` writes the
shipped examples: one recording as waveforms in two groups at two rates, and
as a logging loop's channels with a time channel, each with its map.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import EpslogError
from ..files import atomic_paths

#: Seconds from the TDMS epoch (1904-01-01 UTC) to the Unix epoch.
TDMS_EPOCH_OFFSET = 2_082_844_800


@dataclass(kw_only=True)
class TdmsGroupData:
    """One group of a TDMS file.

    Attributes
    ----------
    name : str
        The group's name.
    channels : dict of str to (ndarray, str or None)
        Channel name to (values, ``unit_string``; ``None``: no unit property).
    increment : float or None
        ``wf_increment`` [s] of every channel: waveforms; ``None``: no
        waveform properties (the group needs a ``time`` channel).
    start_ns : int or None
        ``wf_start_time`` [ns since 1970]; ``None``: not written.
    offset : float
        ``wf_start_offset`` [s].
    time : (str, ndarray, str or None) or None
        A time channel written first: name, values (float, or ``datetime64``
        written as TDMS time stamps) and unit.
    properties : dict
        More properties of the group.
    """

    name: str
    channels: dict[str, tuple[np.ndarray, str | None]] = field(default_factory=dict)
    increment: float | None = None
    start_ns: int | None = None
    offset: float = 0.0
    time: tuple[str, np.ndarray, str | None] | None = None
    properties: dict = field(default_factory=dict)


def tdms_timestamp(ns: int):
    """npTDMS's ``TdmsTimestamp`` of ``ns`` nanoseconds since 1970 (exact: npTDMS's own converts through µs)."""
    from nptdms.timestamp import TdmsTimestamp

    seconds, rest = divmod(int(ns), 1_000_000_000)
    return TdmsTimestamp(seconds + TDMS_EPOCH_OFFSET, (rest << 64) // 1_000_000_000)


def _timestamp_array(values: np.ndarray):
    """``datetime64`` values as npTDMS's raw time-stamp array (seconds since 1904, 2^-64 s fractions)."""
    from nptdms.timestamp import TimestampArray

    ns = np.asarray(values).astype("datetime64[ns]").astype(np.int64)
    seconds, rest = np.divmod(ns, 1_000_000_000)
    rec = np.zeros(len(ns), dtype=[("second_fractions", "<u8"), ("seconds", "<i8")])
    rec["seconds"] = seconds + TDMS_EPOCH_OFFSET
    # in Python's integers: rest * 2^64 overflows 64 bits
    rec["second_fractions"] = [(int(r) << 64) // 1_000_000_000 for r in rest]
    return TimestampArray(rec)


def _group_objects(g: TdmsGroupData, rows: np.ndarray, first: bool) -> list:
    """The npTDMS objects of group ``g``'s samples ``rows`` in one segment (properties in the first only)."""
    from nptdms import ChannelObject, GroupObject

    out = [GroupObject(g.name, properties=g.properties if first else None)]
    if g.time is not None:
        name, values, unit = g.time
        data = _timestamp_array(values[rows]) if np.asarray(values).dtype.kind == "M" else np.asarray(values)[rows]
        props = {"unit_string": unit} if unit and first else None
        out.append(ChannelObject(g.name, name, data, properties=props))
    for name, (values, unit) in g.channels.items():
        props = None
        if first:
            props = {"unit_string": unit} if unit else {}
            if g.increment is not None:
                if g.start_ns is not None:
                    props["wf_start_time"] = tdms_timestamp(g.start_ns)
                props.update(wf_start_offset=float(g.offset), wf_increment=float(g.increment),
                             wf_samples=int(len(rows)))  # fmt: skip
        out.append(ChannelObject(g.name, name, np.asarray(values)[rows], properties=props))
    return out


def write_tdms_log(path: str | Path, groups: Sequence[TdmsGroupData], *, segments: int = 1, version: int = 4713,
                   index: bool = False, properties: Mapping | None = None) -> Path:  # fmt: skip
    """Write ``groups`` as a TDMS file with npTDMS, in ``segments`` segments.

    Each segment holds the next part of every channel (of each group, an
    equal share of its samples), as a logging loop writes them; the
    properties are written with the first.  ``index``: write the
    ``.tdms_index`` file beside it too.  ``properties``: the file's own
    (``name``, ``author``).  Written atomically, with its index.
    """
    from nptdms import RootObject, TdmsWriter

    path = Path(path)
    if segments < 1:
        raise EpslogError(f"segments must be at least 1, got {segments}")
    parts = []
    for g in groups:
        lengths = {len(v) for v, _ in g.channels.values()} | ({len(g.time[1])} if g.time is not None else set())
        if len(lengths) != 1:
            raise EpslogError(f"group '{g.name}': its channels have different lengths {sorted(lengths)}")
        parts.append(np.array_split(np.arange(lengths.pop()), segments))
    outs = [path, path.with_name(path.name + "_index")] if index else [path]
    with atomic_paths(outs) as tmps, open(tmps[0], "wb") as fh:
        ih = open(tmps[1], "wb") if index else None
        try:
            with TdmsWriter(fh, version=version, index_file=ih if ih is not None else False) as writer:
                for k in range(segments):
                    objects = [RootObject(properties=dict(properties or {}))] if k == 0 else []
                    for g, rows in zip(groups, parts):
                        objects.extend(_group_objects(g, rows[k], k == 0))
                    writer.write_segment(objects)
        finally:
            if ih is not None:
                ih.close()
    return path


# --- the shipped examples ------------------------------------------------------------------------

#: The DAQ's fast group (1 kHz) and slow, CAN-like group, with their canonical channels.
FAST = ("wheel_velocity", "torsion_bar_torque", "motor_torque", "steering_angle")
SLOW = ("rack_force", "motor_velocity")


def write_tdms_examples(folder: str | Path, channels: Mapping[str, np.ndarray], *, start_ns: int, rate: float,
                        loop_channels: Mapping[str, np.ndarray], time: np.ndarray, every: int = 10, skew: int = 5,
                        wave_segments: int = 3, loop_segments: int = 30) -> dict[str, tuple[Path, Path]]:  # fmt: skip
    """The TDMS examples: ``daq_waveforms.tdms`` and ``loop_segments.tdms``, with their maps.

    Parameters
    ----------
    folder : str or Path
        Where to write.
    channels : mapping of str to ndarray, shape (n,)
        The DAQ's measured canonical channels (``epslog.testing.writers.MEASURED``),
        SI units, sampled at ``rate`` on a regular grid.
    start_ns : int
        The slow group's ``wf_start_time`` [ns since 1970].
    rate : float
        The DAQ's sample rate [Hz].
    loop_channels : mapping of str to ndarray, shape (m,)
        The logging loop's measured canonical channels, SI units.
    time : ndarray, shape (m,)
        Their sample times [s], written as the loop's ``Time`` channel
        (jittered, as a software loop's clock is).
    every, skew : int
        The slow group keeps every ``every``-th sample from the first; the
        fast group starts ``skew`` samples later (its own ``wf_start_time``,
        as two DAQ tasks started apart), so that it ends on a slow sample
        when ``n - 1`` is a multiple of ``every`` and ``skew`` less than it.
    wave_segments, loop_segments : int
        Segments the DAQ and the logging loop write.

    Returns
    -------
    dict of str to (Path, Path)
        ``"tdms_waveforms"`` and ``"tdms_loop"`` to (log file, mapping file).
    """
    from ..units import from_si
    from .writers import TESTBED_NAMES, _toml_mapping, _write_text

    folder = Path(folder)
    testbed = {c: from_si(np.asarray(channels[c], dtype=np.float64), TESTBED_NAMES[c][1]) for c in (*FAST, *SLOW)}
    step_ns = round(1e9 / rate)
    fast = TdmsGroupData(name="DAQ", increment=1.0 / rate, start_ns=start_ns + skew * step_ns,
                         channels={TESTBED_NAMES[c][0]: (testbed[c][skew:], TESTBED_NAMES[c][1]) for c in FAST})
    slow = TdmsGroupData(name="CAN", increment=every / rate, start_ns=start_ns,
                         channels={TESTBED_NAMES[c][0]: (testbed[c][::every], TESTBED_NAMES[c][1]) for c in SLOW})
    wave = write_tdms_log(folder / "daq_waveforms.tdms", [fast, slow], segments=wave_segments, index=True,
                          properties={"name": "EPS testbed, lane change"})  # fmt: skip
    wave_map = _write_text(folder / "daq_waveforms.toml", _toml_mapping({
        c: (f"{'DAQ' if c in FAST else 'CAN'}/{TESTBED_NAMES[c][0]}" if c in ("wheel_velocity", "rack_force")
            else TESTBED_NAMES[c][0], None) for c in (*FAST, *SLOW)},
        "TDMS waveforms: GROUP/CHANNEL (or CHANNEL alone where unique), the units stored in the file"))  # fmt: skip
    looped = {c: from_si(np.asarray(loop_channels[c], dtype=np.float64), TESTBED_NAMES[c][1]) for c in (*FAST, *SLOW)}
    loop = TdmsGroupData(name="Log", time=("Time", np.asarray(time, dtype=np.float64), "s"),
                         channels={TESTBED_NAMES[c][0]: (looped[c], TESTBED_NAMES[c][1]) for c in (*FAST, *SLOW)})
    seg = write_tdms_log(folder / "loop_segments.tdms", [loop], segments=loop_segments)
    seg_map = _write_text(folder / "loop_segments.toml", _toml_mapping({
        "time": ("Log/Time", None), **{c: (f"Log/{TESTBED_NAMES[c][0]}", None) for c in (*FAST, *SLOW)}},
        "TDMS logging loop: a time channel, written in many segments, the units stored in the file"))  # fmt: skip
    return {"tdms_waveforms": (wave, wave_map), "tdms_loop": (seg, seg_map)}
