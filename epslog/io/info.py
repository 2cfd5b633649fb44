"""What a log file holds: the library function behind ``epslog info``.

:func:`describe_file` lists the file's signals by group (the table's
columns, each MCAP topic and its fields, each MDF data group and its
channels) with their units, sample counts, rates, spans and gaps; says which
canonical channels are found (and where) or missing; and, when the required
channels are there, what :func:`epslog.io.read_log` would make of the file
(time base, common span, gaps and restarts).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import EpslogError
from ..files import json_text
from ..log import CANONICAL, REQUIRED, UNITS
from .can import DbcNeeded
from .described import ClockInfo, FieldInfo, GroupInfo, strip_path
from .options import ReadOptions, read_options
from .registry import format_named
from .source import NoTimeColumn
from .table import header_unit, timelike

if TYPE_CHECKING:
    from ..align.facts import ChannelFacts
    from .mapping import ChannelMap
    from .source import Source
    from .table import Table


@dataclass(kw_only=True)
class ChannelStatus:
    """Whether a canonical channel was found, and where.

    Attributes
    ----------
    channel : str
        Canonical name.
    required : bool
        Whether the observers need it.
    found : bool
        Whether the file has it.
    source : str or None
        The file's name for it.
    unit : str or None
        The unit it is read in (converted to ``si_unit``).
    si_unit : str
        The channel's SI unit.
    note : str
        Why it is missing, or how it was found.
    candidates : list of (str, str)
        For a missing channel of :data:`CANDIDATE_CHANNELS`, the file's
        signals (name, unit) whose unit measures what it measures (``deg/s``
        for ``wheel_velocity``), those not taken by another channel: what a
        map might name.
    """

    channel: str
    required: bool
    found: bool
    source: str | None
    unit: str | None
    si_unit: str
    note: str = ""
    candidates: list[tuple[str, str]] = field(default_factory=list)


@dataclass(kw_only=True)
class LogInfo:
    """What :func:`describe_file` found out.

    Attributes
    ----------
    path : str
        The file.
    format : str
        ``csv``, ``parquet``, ``mcap`` or ``mdf``.
    details : dict
        How the file was read (dialect, engine, compression, time origin).
    groups : list of GroupInfo
        The signals, by group.
    channels : list of ChannelStatus
        Each canonical channel.
    alignment : dict or None
        The time base, span, gaps and restarts :func:`~epslog.io.read_log`
        gives, when the required channels are found and readable.
    problem : str or None
        Why the file could not be read as a log, if it cannot.
    warnings : list of str
        What reading it warned about.
    channel_facts : dict of str to ChannelFacts
        What was measured of each canonical channel read (rate, jitter,
        quantisation step: :mod:`epslog.align.facts`), when it reads as a log.
    """

    path: str
    format: str
    details: dict
    groups: list[GroupInfo]
    channels: list[ChannelStatus]
    alignment: dict | None = None
    problem: str | None = None
    warnings: list[str] = field(default_factory=list)
    channel_facts: dict[str, ChannelFacts] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-serialisable form."""
        out = asdict(replace(self, channel_facts={}))
        out["channel_facts"] = {c: f.to_dict() for c, f in self.channel_facts.items()}
        return out

    def to_json(self) -> str:
        """The report as indented JSON."""
        return json_text(self.to_dict(), default=str).rstrip("\n")

    def to_text(self) -> str:
        """The report as text for a terminal."""
        fmt = format_named(self.format)
        out = [f"{self.path}: {fmt.describe(self.details) if fmt is not None else self.format}"]
        out.extend(_metadata_lines(self.details))
        for g in self.groups:
            out.append("")
            head = f"{g.kind} {g.name}" if g.kind != "table" else "columns"
            out.append(f"{head} ({g.description})" if g.description else head)
            if g.clock is not None:
                out.append(f"  {_clock_line(g.clock)}")
            elif g.kind != "table":  # a table without a time column says its rows in its description
                out.append("  no samples")
            width = max((len(f.name) for f in g.fields), default=0)
            for f in g.fields:
                unit = f"[{f.unit}]" if f.unit else ""
                kind = "" if f.numeric else f"  ({f.type}, not a signal)"
                empty = f"  {f.note}" if f.note else ""
                out.append(f"    {f.name:<{width}}  {unit}{kind}{empty}".rstrip())
        out.append("")
        out.append("canonical channels")
        width = max(len(c.channel) for c in self.channels)
        for c in self.channels:
            if c.found:
                unit = f" [{c.unit}]" if c.unit else ""
                conv = f" -> {c.si_unit}" if c.unit and c.unit != c.si_unit else ""
                note = f" ({c.note})" if c.note else ""
                out.append(f"  {c.channel:<{width}}  found: {c.source}{unit}{conv}{note}")
            else:
                need = "required" if c.required else "optional"
                out.append(f"  {c.channel:<{width}}  missing ({need})" + (f": {c.note}" if c.note else ""))
                if c.candidates:
                    out.append(f"  {'':<{width}}  in a unit of its kind: "
                               + ", ".join(f"{n} [{u}]" for n, u in c.candidates))  # fmt: skip
        out.append("")
        if self.alignment is not None:
            a = self.alignment
            base = a["time_base"]
            if base["mode"] == "shared":
                how = f"the samples of {base['clock']}"
            elif base["mode"] == "channel":
                how = f"the samples of {base['channel']}"
            else:
                how = f"a {base['rate_hz']:g} Hz grid"
            span = a["span"]
            out.append(f"read as a log: {base['samples']} samples on {how}, "
                       f"common span {span['start']:.6g} to {span['end']:.6g} s")  # fmt: skip
            for name, (before, after) in span.get("trimmed_samples", {}).items():
                out.append(f"  {name}: {before} samples before and {after} after the common span left out")
            if a["gaps"]:
                for gap in a["gaps"]:
                    out.append(f"  gap {gap['start']:.6g} to {gap['end']:.6g} s ({gap['duration']:.6g} s) "
                               f"in {', '.join(gap['channels'])}: the observers restart after it")  # fmt: skip
            else:
                out.append("  no gaps")
            for w in a.get("warnings", []):
                out.append(f"  warning: {w}")
            out.extend(_facts_lines(self.channel_facts))
        else:
            out.append(f"cannot be read as a log: {self.problem}")
        for w in self.warnings:
            if self.alignment is None or w not in self.alignment.get("warnings", []):
                out.append(f"warning: {w}")
        return "\n".join(out)


def suggest_time_columns(table: Table) -> list[str]:
    """The columns of ``table`` that may be its time, likeliest first.

    A candidate holds strictly increasing finite numbers (or date-times);
    one named like a time (:func:`timelike`) comes before one that is only
    increasing.  A column that is not increasing is no candidate, whatever
    its name.
    """
    named, increasing = [], []
    for name in table.columns:
        try:
            ns = table.datetime_ns(name)
            if ns is not None:
                values = ns.astype(np.float64)
            else:
                values = table.float_column(name) if table.is_numeric(name) else None
        except EpslogError:
            values = None
        if values is None or values.size < 2 or not np.all(np.isfinite(values)) or not np.all(np.diff(values) > 0):
            continue
        (named if timelike(name) else increasing).append(name)
    return named + increasing


def _describe_table(path: Path, fmt: str, table: Table, *, problem: str, warnings: list[str]) -> LogInfo:
    """The report of a table without the time column it is read with: every column, and the likely time."""
    fields = []
    for name in table.columns:
        numeric, empty = table.is_numeric(name), None
        if numeric:
            try:
                empty = int(np.count_nonzero(~np.isfinite(table.float_column(name))))
            except EpslogError:
                numeric = False
        typ = "double" if isinstance(table.columns[name], np.ndarray) else str(table.columns[name].type)
        fields.append(FieldInfo(name=name, unit=table.units.get(name) or header_unit(name)[1], type=typ,
                                numeric=numeric, empty=empty, note=f"{empty} empty" if empty else ""))  # fmt: skip
    candidates = suggest_time_columns(table)
    if candidates:
        best = candidates[0]
        why = "strictly increasing, named like a time" if timelike(best) else "strictly increasing"
        hint = f"the time is probably column '{best}' ({why}): name it in a --map file, [channels] time = {json.dumps(best)}"
        if len(candidates) > 1:
            hint += f" (also increasing: {', '.join(repr(c) for c in candidates[1:4])})"
    else:
        hint = "no column holds strictly increasing numbers, as a time column must"
    channels = []
    for name in CANONICAL:
        found = name in table.columns and name != "time"
        channels.append(ChannelStatus(channel=name, required=name in REQUIRED or name == "time", found=found,
                                      source=name if found else None, unit=table.units.get(name) if found else None,
                                      si_unit=UNITS[name], note=hint if name == "time" else ""))  # fmt: skip
    rows = table.num_rows
    group = GroupInfo(name="table", kind="table", description=f"{rows} rows, no time column", clock=None, fields=fields)
    note_unit_candidates(channels, [group])
    details = {"rows": rows, "time_column": None, "time_candidates": candidates, **table.details}
    if table.units:
        details["units"] = dict(table.units)
    return LogInfo(path=str(path), format=fmt, details=details, groups=[group], channels=channels,
                   problem=f"{problem}; {hint}", warnings=list(warnings))  # fmt: skip


#: The channels whose candidates ``info`` lists when they are missing: the observers' inputs, and the rack
#: force sensor that ``validate`` compares with.
CANDIDATE_CHANNELS = (*REQUIRED, "rack_force")


def note_unit_candidates(channels: list[ChannelStatus], groups: list[GroupInfo]) -> None:
    """Give each missing channel the signals whose unit measures what it measures (see
    :attr:`ChannelStatus.candidates`): a file of the rig's own names says its units, not which is which."""
    from ..units import CHANNEL_DIMENSIONS, UnitError, parse_unit

    taken = {c.source for c in channels if c.found}
    kinds: dict[str, list[tuple[str, str]]] = {}
    for g in groups:
        for f in g.fields:
            if not f.unit or not f.numeric or f.name in taken:
                continue
            try:
                kinds.setdefault(parse_unit(f.unit).dimension, []).append((f.name, f.unit))
            except UnitError:
                continue  # a unit epslog does not know measures nothing it reads
    for c in channels:
        if not c.found and c.channel in CANDIDATE_CHANNELS:
            c.candidates = list(dict.fromkeys(kinds.get(CHANNEL_DIMENSIONS[c.channel], [])))


def _describe_frames(path: Path, exc, *, gap_factor: float, warnings: list[str]) -> LogInfo:
    """The report of a CAN trace read without a DBC: each ID's frames (on each bus), their rate, span and length."""
    from ..align.series import Clock
    from .can import read_frames
    from .described import clock_info

    frames = read_frames(path, exc.format, warnings)
    key = (frames.bus.astype(np.int64) << 32) | frames.ids.astype(np.int64)
    ids, inverse, counts = np.unique(key, return_inverse=True, return_counts=True)
    rows = np.split(np.argsort(inverse, kind="stable"), np.cumsum(counts)[:-1])
    several = len(frames.buses) > 1
    groups = []
    for k, at in zip(ids.tolist(), rows):
        ident, bus = k & 0xFFFFFFFF, frames.buses[k >> 32]
        name = f"0x{ident:X}" + (f" on bus {bus}" if several else "")
        ext = ", extended ID" if frames.extended[at[0]] else ""
        clock = Clock(time=frames.time_ns[at] / 1e9, label=f"frames of {name}", where=lambda i: f"frame {i + 1}")
        groups.append(GroupInfo(name=name, kind="frames", description=f"{at.size} frames, "
                                f"{int(frames.length[at].max())} bytes{ext}", clock=clock_info(clock, gap_factor=gap_factor),
                                fields=[]))  # fmt: skip
    details = {"format": exc.format, "undecoded": True, "frames": len(frames), "ids": len(groups),
               "buses": list(frames.buses), "skipped": dict(frames.skipped)}  # fmt: skip
    channels = [ChannelStatus(channel=name, required=name in REQUIRED or name == "time", found=False, source=None,
                              unit=None, si_unit=UNITS[name], note="the frames are not decoded (no DBC)" if name == "time"
                              else "") for name in CANONICAL]  # fmt: skip
    return LogInfo(path=str(path), format=exc.format, details=details, groups=groups, channels=channels,
                   problem=str(exc), warnings=list(warnings))  # fmt: skip


def _facts_lines(facts: dict[str, ChannelFacts]) -> list[str]:
    """The section of what was measured of each channel read."""
    if not facts:
        return []
    width = max(len(c) for c in facts)
    return ["", "measured (rate and jitter of each channel's own samples, quantisation step of its values)",
            *(f"  {c + ':':<{width + 1}}  {f.describe()}" for c, f in facts.items())]  # fmt: skip


def _metadata_lines(details: dict) -> list[str]:
    """The file's own metadata (a CSV preamble): its lines as written (the JSON has them as ``key: value`` pairs
    too), else its pairs and other lines."""
    pairs, others = details.get("metadata") or {}, details.get("notes") or []
    written = [line.rstrip() for line in details.get("preamble") or [] if line.strip()]
    if not pairs and not others and not written:
        return []
    out = ["", "metadata" + (f" (the lines above the header on line {details['header_line']})"
                             if details.get("header_line") else "")]  # fmt: skip
    if written:
        return out + [f"  {line}" for line in written]
    out.extend(f"  {key}: {value}" for key, value in pairs.items())
    out.extend(f"  {line}" for line in others)
    return out


def _note_empty_cells(channels: list[ChannelStatus], groups: list[GroupInfo]) -> None:
    """Say, for each channel found, how many of its values are empty or not finite."""
    fields = {f.name: f for g in groups for f in g.fields}
    for c in channels:
        f = fields.get(c.source) if c.found and c.source else None
        if f is not None and f.empty:
            c.note = f"{c.note}; {f.note}" if c.note else f.note


def _clock_line(c: ClockInfo) -> str:
    rate = f"{c.rate_hz:.6g} Hz" if c.rate_hz else "rate n/a"
    gaps = "no gaps"
    if c.gaps:
        longest = max(b - a for a, b in c.gaps)
        gaps = f"{len(c.gaps)} gap{'s' if len(c.gaps) > 1 else ''} (longest {longest:.6g} s)"
    line = f"{c.samples} samples, {c.start:.6g} to {c.end:.6g} s, {rate}, {gaps}  [{c.label}]"
    return line + (f"; {c.problem}" if c.problem else "")


def describe_file(path: str | Path, options: ReadOptions | None = None, **overrides) -> LogInfo:
    """Describe the log file ``path`` (see the module docstring).

    Takes the options of :func:`epslog.io.read_log` (a :class:`ReadOptions`,
    and any of its fields as keywords), so that the report shows what reading
    with them gives.

    Raises
    ------
    InputFileError, MappingError, UnitError
        The file (or the mapping) cannot be read at all.  Missing channels
        and bad samples do not raise: they are reported.
    TypeError
        A keyword that is not a field of :class:`ReadOptions`.
    """
    from ..align.facts import measure_channels
    from ..align.series import DEFAULT_GAP_FACTOR
    from .mapping import as_mapping
    from .read import log_from_source, open_source

    options = read_options(options, overrides, caller="describe_file")
    gap_factor = DEFAULT_GAP_FACTOR if options.gap_factor is None else options.gap_factor
    path = Path(path)
    cmap = as_mapping(options.mapping)
    options = replace(options, mapping=cmap, gap_factor=gap_factor)
    notes: list[str] = []
    try:
        src = open_source(path, options, notes=notes)
    except NoTimeColumn as exc:  # what one runs info for: to write the map that names the time column
        return _describe_table(path, exc.format, exc.table, problem=str(exc), warnings=notes)
    except DbcNeeded as exc:  # or to see which frames a trace holds, and so which DBC decodes it
        return _describe_frames(path, exc, gap_factor=gap_factor, warnings=notes)
    try:
        groups = src.groups(gap_factor)
        channels = _channel_status(src, cmap)
        _note_empty_cells(channels, groups)
        note_unit_candidates(channels, groups)
        alignment, problem, facts = None, None, {}
        try:
            log = log_from_source(src, options, notes=notes)
        except EpslogError as exc:
            problem = str(exc)
        else:
            keys = ("time_base", "span", "gaps", "restarts", "sample_rates", "filled", "sorted", "warnings")
            alignment = {k: log.metadata[k] for k in keys}
            facts = measure_channels(log)
            for c in channels:
                info = log.metadata["channels"].get(c.channel)
                if info is not None:
                    c.unit = info["unit"]
        details = src.details()
    finally:
        src.close()
    return LogInfo(path=str(path), format=src.format, details=details, groups=groups, channels=channels,
                   alignment=alignment, problem=problem, warnings=list(notes), channel_facts=facts)  # fmt: skip


def _channel_status(src: Source, cmap: ChannelMap | None) -> list[ChannelStatus]:
    out = []
    for name in CANONICAL:
        required = name in REQUIRED
        entry = cmap.get(name) if cmap is not None else None
        si = UNITS[name]
        if name == "time":
            source, unit = src.time_channel()
            out.append(ChannelStatus(channel=name, required=True, found=True, source=source, unit=unit, si_unit=si))
            continue
        if entry is not None:
            try:
                src.signals([entry.source])
            except EpslogError as exc:
                out.append(ChannelStatus(channel=name, required=required, found=False, source=entry.source,
                                         unit=entry.unit, si_unit=si, note=strip_path(str(exc), src.path)))  # fmt: skip
            else:
                out.append(ChannelStatus(channel=name, required=required, found=True, source=entry.source,
                                         unit=entry.unit, si_unit=si, note=f"mapped in {cmap.path}"))  # fmt: skip
            continue
        if cmap is not None:
            out.append(ChannelStatus(channel=name, required=required, found=False, source=None, unit=None,
                                     si_unit=si, note=f"not in the mapping {cmap.path}"))  # fmt: skip
            continue
        try:
            own = src.lookup(name)
        except EpslogError as exc:
            out.append(ChannelStatus(channel=name, required=required, found=False, source=None, unit=None,
                                     si_unit=si, note=strip_path(str(exc), src.path)))  # fmt: skip
            continue
        out.append(ChannelStatus(channel=name, required=required, found=own is not None, source=own, unit=None,
                                 si_unit=si, note="" if own is not None else "not in the file"))  # fmt: skip
    return out


