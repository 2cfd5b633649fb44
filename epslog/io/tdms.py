"""NI TDMS reader (``.tdms``, as LabVIEW and DAQmx logging write it), through npTDMS.

A signal is ``GROUP/CHANNEL``, or ``CHANNEL`` alone where no other group
has a channel of that name.  The unit is the channel's ``unit_string``
property.  Each group is timed on its own, so groups written at different
rates are separate clocks that :func:`epslog.align.align` puts on one time
base, as it does MDF data groups:

* a waveform channel (the ``wf_increment`` property) is sampled at
  ``wf_start_time + wf_start_offset + i * wf_increment``;
* a group without waveform properties is timed by a channel of its own: the
  one the map's ``time`` entry names (``time = "Log/Time"``), else its
  channel named ``time`` (``Time``, any case), else its one time-stamp
  channel.  A time-stamp channel counts from the file's origin; a numeric one
  is read in its ``unit_string`` (seconds by default) as seconds from it.
  The map's ``time`` entry times its own group only: the other groups keep
  their waveform properties.

``wf_start_time`` is an absolute time, and a LabVIEW DAQ writes one per task,
so groups started apart carry different ones: the time base counts seconds
from the earliest start of any channel of the file (and of a time-stamp time
channel's first sample), so that the groups keep their offsets to each other
and two reads of one file agree whatever channels they take.  A
``wf_start_time`` of zero (1904-01-01, LabVIEW's unset time stamp) is no
start: such a waveform starts at the origin, offset by ``wf_start_offset``.
``wf_samples`` is the length of one written waveform, not of the channel:
a channel holds every value written to it, across segments.

A file written by a logging loop is many segments, each appending to the
channels; npTDMS reads them in order.  The segment lead-ins are checked
first: a file cut short (a logger stopped mid-write, a copy interrupted)
is read up to the end of its last whole segment, with a warning, and a
damaged lead-in or metadata is one error naming the file and what is wrong.
The ``.tdms_index`` file LabVIEW writes beside a ``.tdms`` repeats its
metadata to speed up reading; it is not read (the ``.tdms`` holds
everything, and a stale index would misplace the data), and it is no log.

Before any channel's values are read, the number of values each channel
claims is checked against the bytes the file holds, so that a corrupt
length is an error rather than a huge allocation.
"""

from __future__ import annotations

import contextlib
import mmap
import re
import struct
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..align.series import Clock
from ..errors import ChannelError, DataError, EpslogError, InputFileError, UnitError
from ..files import excerpt
from .source import Signal, Source, missing

if TYPE_CHECKING:
    from .described import GroupInfo
    from .mapping import ChannelSource
    from .options import ReadOptions

TDMS_MAGIC = b"TDSm"
_LEAD_IN = 28
_INCOMPLETE = 0xFFFF_FFFF_FFFF_FFFF  # the next-segment offset of a segment LabVIEW never finished
_BIG_ENDIAN = 1 << 6  # kTocBigEndian
#: TDMS version numbers of the lead-in and the file format they are.
VERSIONS = {4712: "1.0", 4713: "2.0"}
#: Seconds from the TDMS epoch (1904-01-01 UTC) to the Unix epoch.
_EPOCH_1904 = 2_082_844_800
#: Channel names a group's own time channel goes by (compared without case).
TIME_NAMES = ("time", "timestamp")


@dataclass(frozen=True)
class Segments:
    """What the segment lead-ins of a file say.

    Attributes
    ----------
    whole : int
        Segments that lie wholly in the file.
    end : int
        The byte after the last whole segment [bytes].
    size : int
        The file's size [bytes].
    cut : str or None
        What is cut short (``"the segment at byte 1024 ..."``); ``None`` for
        a whole file.
    version : int
        The version number of the first lead-in (4712 or 4713).
    """

    whole: int
    end: int
    size: int
    cut: str | None
    version: int


def scan_segments(path: Path, data) -> Segments:
    """Walk the segment lead-ins of ``data`` (the file's bytes) and find its last whole segment.

    Raises
    ------
    InputFileError
        A lead-in that is damaged (no ``TDSm`` tag, an unknown version, a raw
        data offset past its segment), or no whole segment at all.
    """
    size = len(data)
    pos, whole, cut, version = 0, 0, None, 0
    while pos < size:
        if size - pos < _LEAD_IN:
            cut = f"the segment at byte {pos} is cut short in its lead-in"
            break
        tag = bytes(data[pos : pos + 4])
        if tag != TDMS_MAGIC:
            raise InputFileError(f"{path}: corrupt TDMS file: no segment lead-in ('TDSm') at byte {pos}, "
                                 f"where segment {whole + 1} should start")  # fmt: skip
        (toc,) = struct.unpack_from("<I", data, pos + 4)
        order = ">" if toc & _BIG_ENDIAN else "<"
        seg_version, next_offset, raw_offset = struct.unpack_from(order + "IQQ", data, pos + 8)
        if seg_version not in VERSIONS:
            raise InputFileError(f"{path}: corrupt TDMS file: the segment at byte {pos} has version number "
                                 f"{seg_version}, not one of {', '.join(map(str, VERSIONS))}")  # fmt: skip
        version = version or seg_version
        if next_offset == _INCOMPLETE:
            cut = f"the segment at byte {pos} was never finished (its length is unset)"
            break
        if raw_offset > next_offset:
            raise InputFileError(f"{path}: corrupt TDMS file: the segment at byte {pos} puts its data "
                                 f"{raw_offset} bytes in, past its end ({next_offset} bytes)")  # fmt: skip
        end = pos + _LEAD_IN + next_offset
        if end > size:
            cut = f"the segment at byte {pos} needs {end - pos} bytes, the file ends {size - pos} bytes after its start"
            break
        pos, whole = end, whole + 1
    if whole == 0:
        raise InputFileError(f"{path}: truncated TDMS file ({size} bytes): {cut or 'no segment'}; no whole segment "
                             "to read")  # fmt: skip
    return Segments(whole=whole, end=pos, size=size, cut=cut, version=version)


class _Window(mmap.mmap):
    """A read-only map of the file's whole segments, read by npTDMS as a file.

    Reads stop at the end of the map, so a corrupt length in the metadata
    asks for no more bytes than there are.
    """

    def readinto(self, buffer) -> int:
        view = memoryview(buffer).cast("B")
        at = self.tell()
        n = max(0, min(len(view), len(self) - at))
        with memoryview(self) as whole:  # copied once, and released before the map may be closed
            view[:n] = whole[at : at + n]
        self.seek(at + n)
        return n


@contextlib.contextmanager
def _npTDMS_log(messages: list[str]) -> Iterator[None]:
    """Keep npTDMS's log messages (it prints its warnings on stderr) in ``messages`` instead."""
    import logging

    from nptdms.log import log_manager

    class Keep(logging.Filter):
        def filter(self, record: logging.LogRecord) -> bool:
            if record.levelno >= logging.WARNING:
                messages.append(record.getMessage())
            return False

    keep = Keep()
    loggers = list(log_manager.loggers.values())
    for logger in loggers:
        logger.addFilter(keep)
    try:
        yield
    finally:
        for logger in loggers:
            logger.removeFilter(keep)


def _said(exc: BaseException) -> str:
    """What a library exception says, as an error may show it."""
    if isinstance(exc, KeyError) and len(exc.args) == 1 and isinstance(exc.args[0], int):
        return f"unknown data type code {exc.args[0]}"  # npTDMS looks type codes up in a dict
    text = exc.args[0] if isinstance(exc, KeyError) and exc.args and isinstance(exc.args[0], str) else str(exc)
    text = text.splitlines()[0] if text else type(exc).__name__
    return excerpt(text, width=80)


_CHUNKS = re.compile(r"Data size (\d+) is not a multiple of the chunk size (\d+)")


def _npTDMS_note(message: str) -> str:
    """npTDMS's warning in this reader's words (it reads on after it)."""
    m = _CHUNKS.match(message)
    if m:
        return (f"corrupt TDMS file: a segment's data ({m[1]} bytes) is not a whole number of chunks ({m[2]} bytes "
                "each); its last chunk read as far as it goes")  # fmt: skip
    if message.startswith("Error decoding string"):
        return "corrupt TDMS file? a name or text property is not UTF-8; read with replacement characters"
    return f"npTDMS: {excerpt(message, width=120)}"


def timestamp_ns(ts) -> int:
    """A TDMS time stamp (npTDMS's ``TdmsTimestamp``) as nanoseconds since 1970, rounded."""
    fraction_ns = (int(ts.second_fractions) * 1_000_000_000 + (1 << 63)) >> 64
    return (int(ts.seconds) - _EPOCH_1904) * 1_000_000_000 + fraction_ns


def _timestamps_ns(values) -> np.ndarray:
    """A time-stamp channel's values (npTDMS's raw ``TimestampArray``) as int64 ns since 1970, rounded."""
    rec = np.asarray(values)
    seconds = rec["seconds"].astype(np.int64) - _EPOCH_1904
    # the 2^-64 s fractions to ns in integers: hi * 2^32 + lo, each times 1e9 fits in 64 bits
    frac = rec["second_fractions"].astype(np.uint64)
    hi, lo = frac >> np.uint64(32), frac & np.uint64(0xFFFF_FFFF)
    giga, half = np.uint64(1_000_000_000), np.uint64(1 << 31)
    ns = (hi * giga + ((lo * giga + half) >> np.uint64(32)) + half) >> np.uint64(32)
    return seconds * 1_000_000_000 + ns.astype(np.int64)


@dataclass(frozen=True)
class Waveform:
    """The waveform timing of a channel: its start [ns since 1970] or ``None``, ``wf_start_offset`` and
    ``wf_increment`` [s]."""

    start_ns: int | None
    offset: float
    increment: float


def _number(value) -> float | None:
    """``value`` as a float if it is a real number (not a bool), else ``None``."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        return None
    return float(value)


class TdmsSource(Source):
    """A TDMS file opened with npTDMS (see the module docstring)."""

    format = "tdms"

    def __init__(self, path: Path, options: ReadOptions | None = None, *, notes: list[str] | None = None):
        self.path = path
        self.notes = notes if notes is not None else []
        self._map: _Window | None = None
        self.segments = self._open_map()
        from nptdms import TdmsFile

        said: list[str] = []
        error = None
        with _npTDMS_log(said):
            try:
                self.tdms = TdmsFile.open(self._map, raw_timestamps=True)
            except Exception as exc:  # noqa: BLE001  (npTDMS raises anything from struct.error to KeyError)
                error = _said(exc)
        if error is not None:
            self.close()
            raise InputFileError(f"{path}: corrupt TDMS file: its metadata do not parse (npTDMS: {error})")
        try:
            self._keep_notes(said)
            self._channels = {f"{g.name}/{c.name}": c for g in self.tdms.groups() for c in g.channels()}
            self._by_name: dict[str, list[str]] = {}
            for full, ch in self._channels.items():
                self._by_name.setdefault(ch.name, []).append(full)
            self._check_lengths()
            cmap = options.mapping if options is not None else None
            self._time_entry: ChannelSource | None = cmap.get("time") if cmap is not None else None
            self._map_path = cmap.path if cmap is not None else None
            self._clocks: dict[tuple, Clock] = {}
            self._time_of: dict[str, str] = self._time_channels()
            self.origin_ns = self._origin_ns()
        except BaseException:
            self.close()
            raise

    def _open_map(self) -> Segments:
        """Map the file's whole segments (:func:`scan_segments`); a note if it is cut short."""
        path = self.path
        try:
            with open(path, "rb") as fh:
                size = fh.seek(0, 2)
                if size < _LEAD_IN:
                    raise InputFileError(f"{path}: truncated TDMS file ({size} bytes, not even a segment lead-in)")
                with mmap.mmap(fh.fileno(), 0, access=mmap.ACCESS_READ) as data:
                    segments = scan_segments(path, data)
                self._map = _Window(fh.fileno(), segments.end, access=mmap.ACCESS_READ)
        except OSError as exc:
            raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
        if segments.cut is not None:
            self.notes.append(f"{path}: truncated TDMS file ({segments.size} bytes): {segments.cut}; read the "
                              f"{segments.whole} whole segments before it ({segments.end} bytes)")  # fmt: skip
        return segments

    def _keep_notes(self, said: list[str]) -> None:
        for message in dict.fromkeys(said):
            note = f"{self.path}: {_npTDMS_note(message)}"
            if note not in self.notes:
                self.notes.append(note)

    def _check_lengths(self) -> None:
        """Refuse a channel that claims more values than the file's bytes could hold."""
        room = self.segments.end
        for full, ch in self._channels.items():
            size = getattr(ch.data_type, "size", None) or 1
            if len(ch) * size > room:
                raise InputFileError(f"{self.path}: corrupt TDMS file: channel {excerpt(full)} claims {len(ch)} "
                                     f"values, more than the file's {room} bytes hold")  # fmt: skip

    # --- names ------------------------------------------------------------------------------------

    def names(self) -> list[str]:
        times = set(self._time_of.values())
        return [n for n, ch in self._channels.items() if n not in times and self._numeric(ch)]

    @staticmethod
    def _numeric(ch) -> bool:
        try:
            return ch.data_type is not None and np.dtype(ch.dtype).kind in "fiub"
        except Exception:  # noqa: BLE001  (a scaling npTDMS cannot type)
            return False

    def _resolve(self, name: str, context: dict[str, str] | None = None, *, among: Sequence[str] | None = None) -> str:
        """The full ``GROUP/CHANNEL`` name of signal ``name``; ``among``: the names a message suggests (the signals)."""
        if name in self._channels:
            return name
        fulls = self._by_name.get(name, [])
        if len(fulls) > 1:
            options = " or ".join(f"'{f}'" for f in fulls)
            raise ChannelError(f"{self.path}: channel '{name}' is in {len(fulls)} groups; write {options}")
        if not fulls:
            raise missing(self.path, "channel", name, self.names() if among is None else among, context)
        return fulls[0]

    def lookup(self, channel: str) -> str | None:
        cands = [n for n in self.names() if n == channel or self._channels[n].name == channel]
        if len(cands) > 1:
            raise ChannelError(f"{self.path}: channel '{channel}' could be any of {', '.join(cands)}; name one "
                               "with --map")  # fmt: skip
        return cands[0] if cands else None

    # --- time -------------------------------------------------------------------------------------

    def _time_channels(self) -> dict[str, str]:
        """Group name to its time channel's full name, for the groups timed by a channel of their own."""
        out = {}
        entry = self._time_entry
        self._time_error: ChannelError | None = None
        if entry is not None:
            context = {entry.source: f"the source of 'time' in {self._map_path or 'the mapping'}"}
            try:
                full = self._resolve(entry.source, context, among=list(self._channels))
            except ChannelError as exc:  # raised when a signal is read: info still lists the file
                self._time_error = exc
            else:
                out[self._channels[full].group_name] = full
        for group in self.tdms.groups():
            if group.name in out or any("wf_increment" in c.properties for c in group.channels()):
                continue
            named = [c for c in group.channels()
                     if c.name.lower() in TIME_NAMES and (self._numeric(c) or _is_timestamp(c))]
            stamps = [c for c in group.channels() if _is_timestamp(c)]
            pick = named if len(named) == 1 else stamps if len(stamps) == 1 else []
            if pick:
                out[group.name] = f"{group.name}/{pick[0].name}"
        return out

    def waveform(self, ch) -> Waveform | None:
        """The waveform timing of channel ``ch`` (npTDMS's), ``None`` without a ``wf_increment``.

        Raises
        ------
        DataError
            A ``wf_increment`` that is not a positive number of seconds, a
            ``wf_start_offset`` that is not a finite one, a ``wf_start_time``
            that is not a time stamp.
        """
        props = ch.properties
        if "wf_increment" not in props:
            return None
        where = f"{self.path}: channel '{ch.group_name}/{ch.name}'"
        inc = _number(props["wf_increment"])
        if inc is None or not np.isfinite(inc) or inc <= 0:
            raise DataError(f"{where}: wf_increment {excerpt(props['wf_increment'])} is not a positive number of "
                            "seconds")  # fmt: skip
        offset = _number(props.get("wf_start_offset", 0.0))
        if offset is None or not np.isfinite(offset):
            raise DataError(f"{where}: wf_start_offset {excerpt(props['wf_start_offset'])} is not a finite number of "
                            "seconds")  # fmt: skip
        start = props.get("wf_start_time")
        if start is not None and not hasattr(start, "second_fractions"):
            raise DataError(f"{where}: wf_start_time {excerpt(start)} is not a time stamp")
        start_ns = timestamp_ns(start) if start is not None and (start.seconds or start.second_fractions) else None
        return Waveform(start_ns=start_ns, offset=offset, increment=inc)

    def _origin_ns(self) -> int | None:
        """The absolute time of ``t = 0`` [ns since 1970]: the earliest start in the file; ``None`` if none is
        absolute."""
        starts = []
        for ch in self._channels.values():
            try:
                wf = self.waveform(ch)
            except DataError:  # said when the channel is read; its start is none
                continue
            if wf is not None and wf.start_ns is not None:
                starts.append(wf.start_ns)
        for full in self._time_of.values():
            ch = self._channels[full]
            if _is_timestamp(ch) and len(ch):
                starts.append(int(self._time_stamps(full)[0]))
        return min(starts) if starts else None

    def _time_stamps(self, full: str) -> np.ndarray:
        ch = self._channels[full]
        raw = self._read(full, ch)
        return _timestamps_ns(raw)

    def clock_of(self, full: str) -> Clock:
        """The clock of channel ``full`` (its group's time channel, else its waveform timing).

        Raises
        ------
        DataError
            The channel has no time, or another number of values than its time channel.
        """
        ch = self._channels[full]
        group = ch.group_name
        if group in self._time_of:
            clock = self._channel_clock(self._time_of[group])
            if len(ch) != len(clock.time):
                raise DataError(f"{self.path}: channel '{full}' has {len(ch)} values, its group's time channel "
                                f"'{self._time_of[group]}' {len(clock.time)}")  # fmt: skip
            return clock
        wf = self.waveform(ch)
        if wf is None:
            if self._time_error is not None:
                raise self._time_error
            hint = f'; name its time channel in the map (time = "{group}/<channel>")'
            raise DataError(f"{self.path}: channel '{full}' has no time: no waveform properties (wf_increment), "
                            f"and its group '{group}' no time channel{hint}")  # fmt: skip
        key = ("wf", group, wf, len(ch))
        clock = self._clocks.get(key)
        if clock is None:
            start = 0.0 if wf.start_ns is None or self.origin_ns is None else (wf.start_ns - self.origin_ns) / 1e9
            time = (start + wf.offset) + np.arange(len(ch), dtype=np.float64) * wf.increment
            clock = Clock(time=time, label=f"group '{group}' (waveform, wf_increment {wf.increment:g} s)",
                          where=lambda i, g=group: f"sample {i + 1} of group '{g}'")  # fmt: skip
            self._clocks[key] = clock
        return clock

    def _channel_clock(self, full: str) -> Clock:
        """The clock a time channel makes: time stamps from the origin, or numbers in its unit."""
        key = ("channel", full)
        clock = self._clocks.get(key)
        if clock is not None:
            return clock
        from ..units import is_blank, to_si, unit_for_channel

        ch = self._channels[full]
        entry = self._time_entry if self._time_entry is not None and self._resolve(self._time_entry.source) == full \
            else None  # fmt: skip
        where = f"{self.path}, channel '{full}' (time)"
        if _is_timestamp(ch):
            if entry is not None and (entry.unit is not None or entry.scale != 1.0 or entry.offset != 0.0):
                raise UnitError(f"{where}: the channel holds time stamps; a unit, scale or offset does not apply to it")
            ns = self._time_stamps(full)
            seconds = (ns - (self.origin_ns or 0)).astype(np.float64) / 1e9
        elif self._numeric(ch):
            text = entry.unit if entry is not None and entry.unit else ch.properties.get("unit_string")
            unit = unit_for_channel(text if isinstance(text, str) and not is_blank(text) else "s", "time", where=where)
            seconds = to_si(self._read(full, ch), unit, scale=entry.scale if entry else 1.0,
                            offset=entry.offset if entry else 0.0)  # fmt: skip
        else:
            raise DataError(f"{where}: holds {_type_name(ch)} values, not times")
        clock = Clock(time=seconds, label=f"channel '{full}'",
                      where=lambda i, f=full: f"sample {i + 1} of channel '{f}'")  # fmt: skip
        self._clocks[key] = clock
        return clock

    def time_channel(self) -> tuple[str, str | None]:
        channels = ", ".join(f"channel '{f}'" for f in self._time_of.values())
        waveforms = "each group's waveform properties (wf_start_time, wf_start_offset, wf_increment)"
        if not channels:
            return waveforms, "s"
        rest = any(g.name not in self._time_of for g in self.tdms.groups())
        return (f"{channels}" + (f"; for the other groups {waveforms}" if rest else ""),
                "date-time" if all(_is_timestamp(self._channels[f]) for f in self._time_of.values()) else "s")

    # --- values -----------------------------------------------------------------------------------

    def _read(self, full: str, ch) -> np.ndarray:
        said: list[str] = []
        error = None
        with _npTDMS_log(said):
            try:
                values = ch.read_data()
            except Exception as exc:  # noqa: BLE001  (a damaged data section surfaces here)
                error = _said(exc)
        if error is not None:
            raise InputFileError(f"{self.path}: corrupt TDMS file: channel '{full}' cannot be read (npTDMS: {error})")
        self._keep_notes(said)
        if len(values) != len(ch):
            raise InputFileError(f"{self.path}: corrupt TDMS file: channel '{full}' holds {len(values)} of the "
                                 f"{len(ch)} values its metadata claim")  # fmt: skip
        return values

    def signals(self, names: Sequence[str], *, context: dict[str, str] | None = None) -> list[Signal]:
        if self._time_error is not None:
            raise self._time_error
        out = []
        for name in names:
            full = self._resolve(name, context)
            ch = self._channels[full]
            if not self._numeric(ch):
                raise DataError(f"{self.path}: channel '{full}' holds {_type_name(ch)} values, not numbers")
            clock = self.clock_of(full)
            values = np.asarray(self._read(full, ch), dtype=np.float64)
            unit = ch.properties.get("unit_string")
            out.append(Signal(name, values, clock, unit if isinstance(unit, str) and unit else None,
                              f"channel '{full}'"))  # fmt: skip
        return out

    # --- info -------------------------------------------------------------------------------------

    def groups(self, gap_factor: float) -> list[GroupInfo]:
        from .described import FieldInfo, GroupInfo, clock_info

        times = set(self._time_of.values())
        out = []
        for group in self.tdms.groups():
            buckets: dict = {}  # one per clock of the group's signals (several where their timing differs)
            others = []
            for ch in group.channels():
                full = f"{group.name}/{ch.name}"
                if not self._numeric(ch) or full in times:
                    others.append(ch)
                    continue
                clock, problem = self._info_clock(full)
                key = id(clock) if clock is not None else problem
                buckets.setdefault(key, (clock, problem, []))[2].append(ch)
            if not buckets:
                buckets[None] = (None, "no signals", [])
            first = next(iter(buckets))
            buckets[first] = (buckets[first][0], buckets[first][1], others + buckets[first][2])
            for clock, problem, chans in buckets.values():
                fields = [FieldInfo(name=f"{group.name}/{c.name}", unit=_unit(c), type=_type_name(c),
                                    numeric=self._numeric(c) and f"{group.name}/{c.name}" not in times)
                          for c in chans]  # fmt: skip
                out.append(GroupInfo(name=group.name, kind="group", description=problem or self._timing(group, chans),
                                     clock=clock_info(clock, gap_factor=gap_factor) if clock is not None else None,
                                     fields=fields))  # fmt: skip
        return out

    def _info_clock(self, full: str) -> tuple[Clock | None, str]:
        """The clock of channel ``full`` for ``info``, or ``None`` and why it has none (the group's description)."""
        from .described import strip_path

        try:
            return self.clock_of(full), ""
        except EpslogError as exc:  # said as the group's description: info lists the file all the same
            ch = self._channels[full]
            group = ch.group_name
            if self._time_error is None and group not in self._time_of and "wf_increment" not in ch.properties:
                return None, (f"no time: no waveform properties (wf_increment) and no time channel; name one in the "
                              f'map (time = "{group}/<channel>")')  # fmt: skip
            return None, strip_path(str(exc), self.path)

    def _timing(self, group, chans: list) -> str:
        """How the channels ``chans`` of ``group`` are timed, for ``info``."""
        if group.name in self._time_of:
            return f"timed by channel '{self._time_of[group.name]}'"
        wf = next(w for w in (self.waveform(c) for c in chans) if w is not None)
        start = f", wf_start_time {_iso(wf.start_ns)}" if wf.start_ns is not None else ""
        offset = f", wf_start_offset {wf.offset:g} s" if wf.offset else ""
        return f"waveforms at {1.0 / wf.increment:.6g} Hz{start}{offset}"

    def details(self) -> dict:
        root = self.tdms.properties
        d = {
            "version": self.segments.version,
            "tdms_version": VERSIONS.get(self.segments.version, "?"),
            "segments": self.segments.whole,
            "groups": len(self.tdms.groups()),
            "channels": len(self._channels),
            "start_time": _iso(self.origin_ns) if self.origin_ns is not None else None,
        }
        if isinstance(root.get("name"), str) and root["name"]:
            d["name"] = excerpt(root["name"], width=60)[1:-1]
        if self.segments.cut is not None:
            d["truncated"] = {"file_bytes": self.segments.size, "bytes_read": self.segments.end,
                              "damage": self.segments.cut}  # fmt: skip
        return d

    def close(self) -> None:
        tdms = getattr(self, "tdms", None)
        if tdms is not None:
            tdms.close()
        if self._map is not None:
            self._map.close()
            self._map = None


def _is_timestamp(ch) -> bool:
    from nptdms import types

    return ch.data_type is types.TimeStamp


def _type_name(ch) -> str:
    """``float64``, ``int16``, ``date-time``, ``string``, ``no data``: a channel's type for messages and ``info``."""
    if ch.data_type is None:
        return "no data"
    if _is_timestamp(ch):
        return "date-time"
    try:
        dtype = np.dtype(ch.dtype)
    except Exception:  # noqa: BLE001
        return getattr(ch.data_type, "__name__", "unknown")
    return "string" if dtype.kind == "O" else str(dtype)


def _unit(ch) -> str | None:
    unit = ch.properties.get("unit_string")
    return unit if isinstance(unit, str) and unit.strip() else None


def _iso(ns: int) -> str:
    """``2026-01-01T00:00:00.005Z``: an absolute time [ns since 1970] in UTC."""
    text = str(np.datetime64(int(ns), "ns"))
    head, _, frac = text.partition(".")
    frac = frac.rstrip("0")
    return f"{head}.{frac}Z" if frac else f"{head}Z"


def open_tdms(path: Path, options: ReadOptions, *, notes: list[str]) -> TdmsSource:
    """The :class:`TdmsSource` of ``path`` (its format entry's opener)."""
    return TdmsSource(path, options, notes=notes)


def describe_tdms(details: dict) -> str:
    """``TDMS 2.0, 2 groups, 9 channels in 30 segments, starts ...``, from the source's details."""
    name = f" '{details['name']}'" if details.get("name") else ""
    start = f", starts {details['start_time']}" if details.get("start_time") else ""
    cut = details.get("truncated")
    truncated = f"; truncated, read {cut['bytes_read']} of {cut['file_bytes']} bytes" if cut else ""
    counts = ", ".join(_count(details.get(k), k[:-1]) for k in ("groups", "channels"))
    return (f"TDMS {details.get('tdms_version')}{name}, {counts} in {_count(details.get('segments'), 'segment')}"
            f"{start}{truncated}")


def _count(n, what: str) -> str:
    """``1 group``, ``2 groups``."""
    return f"{n} {what}{'' if n == 1 else 's'}"
