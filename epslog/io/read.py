"""Reading a log: the file's format found, its reader opened, its channels in SI units on one time base.

:func:`read_log` picks the reader by the file's magic bytes, then by its
suffix (CSV, Parquet, MCAP, MDF 4: the entries of
:data:`epslog.io.registry.FORMATS`), finds the canonical channels (through a
channel mapping, or under their own names), converts them to SI units and
hands them to :func:`epslog.align.align`, which checks the timestamps and
the values and puts every channel onto one time base.  How to read a file is
one :class:`ReadOptions` value.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import ChannelError, EpslogError, EpslogWarning, InputFileError, OptionError, did_you_mean
from ..log import CANONICAL, REQUIRED, UNITS, Log
from .options import ReadOptions, read_options
from .registry import FORMATS, format_named
from .registry import detect_format as find_format
from .table import Table

if TYPE_CHECKING:
    from ..align.series import Series
    from .mapping import ChannelMap, ChannelSource
    from .source import Signal, Source

#: Suffix to format name of every log format (:data:`epslog.io.registry.FORMATS`).
SUFFIXES = {suffix: fmt.name for fmt in FORMATS for suffix in fmt.suffixes}


def detect_format(path: Path) -> str:
    """The format name of ``path``: from its first bytes, else from its suffix."""
    return find_format(Path(path)).name


def read_table(path: str | Path) -> Table:
    """Read the raw columns of a table file (CSV or Parquet)."""
    path = Path(path)
    return find_format(path).read_table(path)


def format_of(path: Path, name: str | None = None):
    """The :class:`~epslog.io.registry.Format` of ``path``: the one named ``name``, else found from the file.

    Raises
    ------
    OptionError
        ``name`` is no format's name (the nearest ones are suggested).
    InputFileError
        The file cannot be read or its format found (:func:`epslog.io.registry.detect_format`).
    """
    if name is None:
        return find_format(path)
    fmt = format_named(name)
    if fmt is None:
        names = [f.name for f in FORMATS]
        raise OptionError(f"unknown log format '{name}'{did_you_mean(name, names)} (formats: {', '.join(names)})")
    if not path.exists():
        raise InputFileError(f"{path}: no such file")
    return fmt


def open_source(
    path: str | Path, options: ReadOptions | None = None, *, notes: list[str] | None = None,
    format: str | None = None, **overrides,
) -> Source:
    """Open ``path`` with the reader of its format.

    Parameters
    ----------
    path : str or Path
        The log file.
    options : ReadOptions, optional
        How to read it; ``overrides`` replace any of its fields.
    notes : list of str, optional
        Warnings for the user are appended here (and given by the caller).
    format : str, optional
        The reader to use, by its format's name (``"csv"``, ``"mcap"``: the
        names of :data:`~epslog.io.registry.FORMATS`); by default the one the
        file's magic bytes, else its suffix, say.

    Returns
    -------
    Source
        See :mod:`epslog.io.source`; usable in a ``with`` block, which closes it.

    Raises
    ------
    MappingError, EpslogError
        The mapping has a ``time`` entry, or a time source is given, for a
        format that does not take it.
    """
    from .mapping import as_mapping

    path = Path(path)
    options = read_options(options, overrides, caller="open_source")
    fmt = format_of(path, format)
    cmap = as_mapping(options.mapping)
    fmt.check_options(path, options, cmap)
    return fmt.open(path, replace(options, mapping=cmap), notes=notes if notes is not None else [])


def _series(
    canonical: str, sig: Signal, entry: ChannelSource | None, *, source: str, map_path: str | None, notes: list[str],
    delay: tuple[float, str] = (0.0, ""),
):
    """The :class:`~epslog.align.Series` of ``canonical`` from the file's signal, in SI units.

    ``delay``: how late the signal is logged [s], and where that is said;
    its time stamps are moved back by it (on a clock of its own), so that the
    aligner puts each value at the instant it describes.
    """
    from ..align.series import Clock, Series
    from ..units import UNITS as UNIT_TABLE
    from ..units import is_blank, same_unit, to_si, unit_for_channel

    where = f"{source}, {sig.label}" + (f" (channel '{canonical}')" if sig.name != canonical else "")
    text = entry.unit if entry is not None and entry.unit else sig.unit
    if entry is not None and entry.unit and not is_blank(sig.unit) and not same_unit(entry.unit, sig.unit):
        message = (
            f"{where}: the unit '{entry.unit}' of the mapping {map_path} is used, not the unit "
            f"'{sig.unit}' the file states"
        )
        notes.append(message)
    unit = UNIT_TABLE[UNITS[canonical]] if is_blank(text) else unit_for_channel(text, canonical, where=where)
    values = to_si(
        sig.values,
        unit,
        scale=entry.scale if entry is not None else 1.0,
        offset=entry.offset if entry is not None else 0.0,
    )
    label = sig.label if sig.name != canonical else ""
    clock = sig.clock
    delay, delay_from = delay
    if delay:
        import numpy as np

        clock = Clock(time=np.asarray(clock.time, dtype=np.float64) - delay, where=clock.where,
                      label=f"{clock.label} moved back by the delay {delay:g} s of '{canonical}'")  # fmt: skip
    info = {
        "source": sig.label,
        "name": sig.name,
        "unit": unit.name,
        "si_unit": UNITS[canonical],
        "scale": entry.scale if entry is not None else 1.0,
        "offset": entry.offset if entry is not None else 0.0,
    }
    if delay:
        info["delay"], info["delay_from"] = delay, delay_from
    return Series(canonical, values, clock, label=label, required=canonical in REQUIRED), info


def _channel_delay(name: str, entry: ChannelSource | None, given: dict[str, float], *, map_path: str | None,
                   source: str, notes: list[str]) -> tuple[float, str]:  # fmt: skip
    """The delay of channel ``name`` [s] and where it is said: the map's where it gives one, else the parameter
    file's (``given``).

    The map describes the files read with it (their logger's timing), so its
    delay wins; where the parameter file gives another, a note says which
    one is applied.
    """
    mapped = entry.delay if entry is not None else None
    if mapped is None:
        return (given[name], f"[sensors.{name}] of the parameter file") if name in given else (0.0, "")
    if name in given and given[name] != mapped:
        notes.append(f"{source}: channel '{name}': the delay {mapped:g} s of the mapping {map_path} is applied, "
                     f"not the parameter file's [sensors.{name}] delay {given[name]:g} s")  # fmt: skip
    return mapped, f"the channel map {map_path}"


def _plan_channels(
    src: Source, cmap: ChannelMap | None, channels: Sequence[str] | None = None
) -> tuple[dict[str, str], dict[str, str]]:
    """Which file signal each canonical channel comes from.

    Returns
    -------
    found : dict of str to str
        Canonical channel to the file's name for it.
    why : dict of str to str
        The file's name to where it was asked for (for messages).

    Raises
    ------
    ChannelError
        A required channel is missing (the nearest names are listed).
    """
    found: dict[str, str] = {}
    why: dict[str, str] = {}
    for name in CANONICAL[1:]:
        if channels is not None and name not in channels and name not in REQUIRED:
            continue
        entry = cmap.get(name) if cmap is not None else None
        if entry is not None:
            found[name] = entry.source
            why.setdefault(entry.source, f"the source of '{name}' in {cmap.path}")
        elif cmap is None:
            own = src.lookup(name)
            if own is not None:
                found[name] = own
    absent = [name for name in REQUIRED if name not in found]
    if absent:
        first = absent[0]
        also = f" (also missing: {', '.join(absent[1:])})" if len(absent) > 1 else ""
        if cmap is None:
            hint = did_you_mean(first, src.names())
            raise ChannelError(f"{src.path}: missing required channel '{first}'{hint}{also}")
        raise ChannelError(
            f"{src.path}: required channel '{first}' is not in the mapping {cmap.path}; "
            f"add {first} = \"<name in the file>\" to its [channels]{also}"
        )
    return found, why


def read_log(
    path: str | Path,
    options: ReadOptions | None = None,
    *,
    channels: Sequence[str] | None = None,
    format: str | None = None,
    **overrides,
) -> Log:
    """Read a log file into a :class:`~epslog.log.Log` with canonical channels, SI units.

    Parameters
    ----------
    path : str or Path
        A log in any format of :data:`~epslog.io.registry.FORMATS`: CSV (``,``
        ``;`` or tab delimited, decimal point or comma, optional units row,
        comment lines and a metadata block above the header, see
        :mod:`epslog.io.csv`), Parquet, MCAP (JSON, protobuf or ROS 2
        messages), MDF 4 (bus logging too), a ROS 1 or ROS 2 bag, a CAN trace
        (BLF, ASC, candump, TRC) with its DBC files, a MATLAB MAT file (v4, v5,
        v7.3: :mod:`epslog.io.mat`).
    options : ReadOptions, optional
        How to read it (all defaults without it): the channel ``mapping``,
        a resampling ``rate`` [Hz], the MCAP ``time_source``, ``sort``,
        ``fill``, the ``gap_factor``, the channels' ``delays`` (the parameter
        file's) and the CSV ``comment`` marker; see :class:`ReadOptions`.  A
        channel with a delay (the map's ``delay``, else the one of
        ``delays``) has its time stamps moved back by it before alignment.
    **overrides
        Fields of :class:`ReadOptions` replacing those of ``options``
        (``read_log(path, mapping="map.toml")``).
    channels : sequence of str, optional
        Read only these canonical channels (the required ones always), and no
        other column: what a command that needs no reference asks for, so that
        the rest of a large file is neither decoded nor kept in memory.  By
        default every canonical channel the file has, and for tables without
        a mapping every other numeric column.
    format : str, optional
        Read it with the reader of this format (a name of
        :data:`~epslog.io.registry.FORMATS`: ``"csv"``, ``"parquet"``,
        ``"mcap"``, ``"mdf"``, ``"rosbag1"``, ``"blf"``, ...), not the one its
        magic bytes or suffix pick.

    Returns
    -------
    Log
        With ``Log.restarts`` after each gap and the alignment facts in
        ``Log.metadata``: ``format``, ``reader``, ``channels`` (source and
        unit of each), ``time_base``, ``span``, ``gaps``, ``sample_rates``,
        ``filled``, ``sorted``, ``warnings``.

    Raises
    ------
    InputFileError, ChannelError, DataError, MappingError, UnitError
        With a one-line message that names the file and, where it applies,
        the channel and the first bad row.
    EpslogError
        An option the file's format does not take (a time source for a table).
    TypeError
        A keyword that is not a field of :class:`ReadOptions`.

    Warns
    -----
    EpslogWarning
        A truncated MCAP file read up to the damage, samples sorted on
        request, a mapping unit that overrides the file's own, a mapping
        delay that overrides another one of the parameter file.
    PlausibilityWarning
        Values that look like another unit than the one they are read in
        (:mod:`epslog.io.plausible`), with the map entry that fixes it.
    """
    from .mapping import as_mapping

    options = read_options(options, overrides, caller="read_log")
    options = replace(options, mapping=as_mapping(options.mapping))
    notes: list[str] = []
    src = open_source(path, options, notes=notes, format=format)
    try:
        return log_from_source(src, options, notes=notes, channels=channels)
    finally:
        src.close()


def log_from_source(
    src: Source, options: ReadOptions, *, notes: list[str], channels: Sequence[str] | None = None
) -> Log:
    """The :class:`~epslog.log.Log` of an opened source (see :func:`read_log` for the options).

    ``notes`` holds the warnings the source gave so far; they are issued as
    :class:`~epslog.errors.EpslogWarning` and kept in ``Log.metadata``.
    """
    from ..align.series import DEFAULT_GAP_FACTOR, align
    from .mapping import as_mapping

    cmap = as_mapping(options.mapping)
    found, signals, extras = _read_signals(src, cmap, channels, notes=notes)
    series = []
    sources = {}
    given = dict(options.delays)
    map_path = cmap.path if cmap else None
    for name, own in found.items():
        entry = cmap.get(name) if cmap else None
        delay = _channel_delay(name, entry, given, map_path=map_path, source=str(src.path), notes=notes)
        s, info = _series(name, signals[own], entry, source=str(src.path), map_path=map_path, notes=notes,
                          delay=delay)  # fmt: skip
        series.append(s)
        sources[name] = info
    for name in extras:
        series_, sources[name] = _extra_series(signals[name])
        series.append(series_)
    details = src.details()
    for message in notes:
        warnings.warn(message, EpslogWarning, stacklevel=3)
    log = align(
        series,
        source=str(src.path),
        rate=options.rate,
        sort=options.sort,
        fill=options.fill,
        gap_factor=DEFAULT_GAP_FACTOR if options.gap_factor is None else options.gap_factor,
        notes=notes,
    )
    meta = {"format": src.format, "reader": details, "channels": sources, "time": _time_source(src, cmap)}
    if cmap is not None:
        meta["mapping"] = cmap.path
    meta.update(log.metadata)
    log.metadata = meta
    from .plausible import check_log, issue

    issue(check_log(log), log)
    return log


def _time_source(src: Source, cmap: ChannelMap | None) -> dict:
    """Where the log's time comes from: ``label``, the table's ``column`` (``None`` for formats that time their
    samples themselves), the ``unit`` it is read in and the mapping's ``scale`` and ``offset``."""
    label, unit = src.time_channel()
    entry = cmap.get("time") if cmap is not None else None
    return {"label": label, "column": src.time_column, "unit": unit,
            "scale": entry.scale if entry is not None else 1.0, "offset": entry.offset if entry is not None else 0.0}


def _read_signals(
    src: Source, cmap: ChannelMap | None, channels: Sequence[str] | None, *, notes: list[str]
) -> tuple[dict[str, str], dict[str, Signal], list[str]]:
    """Which file signal each canonical channel comes from, the signals read, and which of them are extras.

    The extras are the signals the source keeps besides the canonical ones
    (:meth:`Source.extras`), read only without a mapping and a channel selection.
    """
    try:
        found, why = _plan_channels(src, cmap, channels)
        wanted = list(dict.fromkeys(found.values()))
        extras = src.extras(wanted) if cmap is None and channels is None else []
        return found, dict(zip(wanted + extras, src.signals(wanted + extras, context=why))), extras
    except EpslogError as exc:
        # an error says it all: what the reader noticed on the way (a truncated
        # file) goes into its message instead of a warning line of its own
        damage = [m for m in notes if "truncated" in m]
        if damage and "truncated" not in str(exc):
            raise type(exc)(f"{exc} ({damage[0][len(str(src.path)) + 2 :]})") from None
        raise


def _extra_series(sig: Signal) -> tuple[Series, dict]:
    """A signal kept under its own name: in SI units if the file states a unit epslog knows, else as stored."""
    from ..align.series import Series
    from ..units import UNITS as UNIT_TABLE
    from ..units import is_blank, parse_unit, to_si

    unit = None
    if not is_blank(sig.unit):
        try:
            unit = parse_unit(sig.unit)
        except EpslogError:
            unit = None  # an extra column in a unit we do not know: kept as stored
    values = to_si(sig.values, unit) if unit is not None else sig.values
    si = sig.unit
    if unit is not None:
        si = next(u.name for u in UNIT_TABLE.values() if u.dimension == unit.dimension and u.scale == 1.0)
    return Series(sig.name, values, sig.clock, label=sig.label), {"source": sig.label, "unit": sig.unit, "si_unit": si}

