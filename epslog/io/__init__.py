"""Reading logs: one module per format, one :class:`~epslog.log.Log` out.

:func:`read_log` picks the reader by the file's magic bytes, then by its
suffix (CSV, Parquet, MCAP, MDF 4), finds the canonical channels (through a
channel mapping, or under their own names), converts them to SI units and
hands them to :func:`epslog.align.align`, which checks the timestamps and
the values and puts every channel onto one time base.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from pathlib import Path

from ..errors import ChannelError, EpslogError, EpslogWarning, InputFileError, MappingError, did_you_mean
from ..log import CANONICAL, REQUIRED, UNITS, Log
from .table import Table

#: Reader modules by format name, and the suffixes that select them.
SUFFIXES = {
    ".csv": "csv",
    ".tsv": "csv",
    ".txt": "csv",
    ".parquet": "parquet",
    ".pq": "parquet",
    ".mcap": "mcap",
    ".mf4": "mdf",
    ".mdf": "mdf",
}
_MAGIC = {b"PAR1": "parquet", b"\x89MCAP0\r\n": "mcap", b"MDF     ": "mdf"}
_FORMAT_NAMES = {"csv": "CSV", "parquet": "Parquet", "mcap": "MCAP", "mdf": "MDF"}


def detect_format(path: Path) -> str:
    """The format name of ``path``: from its first bytes, else from its suffix."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(8)
    except FileNotFoundError:
        raise InputFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise InputFileError(f"{path}: is a directory, not a log file") from None
    except OSError as exc:
        raise InputFileError(f"{path}: cannot read: {exc.strerror or exc}") from None
    for magic, fmt in _MAGIC.items():
        if head.startswith(magic):
            return fmt
    fmt = SUFFIXES.get(path.suffix.lower())
    if fmt is None:
        known = ", ".join(sorted(SUFFIXES))
        raise InputFileError(f"{path}: unknown log format '{path.suffix or '(no suffix)'}' (known: {known})")
    if fmt == "parquet":
        raise InputFileError(f"{path}: not a Parquet file (no PAR1 magic bytes); truncated or corrupt?")
    if fmt == "mcap":
        raise InputFileError(f"{path}: not an MCAP file (no MCAP magic bytes at the start); empty or corrupt?")
    if fmt == "mdf":
        raise InputFileError(f"{path}: not an MDF file (no 'MDF' identification block); empty or corrupt?")
    return fmt


def read_table(path: str | Path) -> Table:
    """Read the raw columns of a table file (CSV or Parquet)."""
    path = Path(path)
    fmt = detect_format(path)
    if fmt == "csv":
        from .csv import read_csv

        return read_csv(path)
    if fmt == "parquet":
        from .parquet import read_parquet

        return read_parquet(path)
    raise InputFileError(f"{path}: an {_FORMAT_NAMES[fmt]} file is not a table; use read_log")


def open_source(path: str | Path, *, mapping=None, time_source: str | None = None, notes: list[str] | None = None):
    """Open ``path`` with the reader of its format.

    Returns
    -------
    Source
        See :mod:`epslog.io.source`.
    """
    from ..mapping import as_mapping

    path = Path(path)
    fmt = detect_format(path)
    cmap = as_mapping(mapping)
    time_entry = cmap.get("time") if cmap is not None else None
    if fmt in ("csv", "parquet"):
        from .source import TableSource

        if time_source is not None:
            raise EpslogError(
                f"{path}: a time source applies to MCAP files; the time of a table is its "
                "'time' column, or the column the mapping's 'time' entry names"
            )
        return TableSource(read_table(path), fmt=fmt, time=time_entry, map_path=cmap.path if cmap else None)
    if time_entry is not None:
        how = "the time of each topic's messages (see --time-source)" if fmt == "mcap" else "the master channel of each data group"
        raise MappingError(
            f"{cmap.path}: a 'time' entry does not apply to {_FORMAT_NAMES[fmt]} files, whose time is {how}"
        )
    if fmt == "mcap":
        from .mcap import McapSource

        return McapSource(path, time_source=time_source, notes=notes)
    from .mdf import MdfSource

    if time_source is not None:
        raise EpslogError(f"{path}: a time source applies to MCAP files; MDF data groups are timed by their master channels")
    return MdfSource(path)


def _series(canonical: str, sig, entry, *, source: str, map_path: str | None, notes: list[str]):
    """The :class:`~epslog.align.Series` of ``canonical`` from the file's signal, in SI units."""
    from ..align.series import Series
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
    return Series(canonical, values, sig.clock, label=label, required=canonical in REQUIRED), {
        "source": sig.label,
        "unit": unit.name,
        "si_unit": UNITS[canonical],
        "scale": entry.scale if entry is not None else 1.0,
        "offset": entry.offset if entry is not None else 0.0,
    }


def _plan_channels(src, cmap, channels=None) -> tuple[dict[str, str], dict[str, str]]:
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
            raise ChannelError(f"{src.path}: missing required channel '{first}'{did_you_mean(first, src.names())}{also}")
        raise ChannelError(
            f"{src.path}: required channel '{first}' is not in the mapping {cmap.path}; "
            f"add {first} = \"<name in the file>\" to its [channels]{also}"
        )
    return found, why


def read_log(
    path: str | Path,
    *,
    mapping=None,
    rate: float | None = None,
    time_source: str | None = None,
    sort: bool = False,
    fill: str | None = None,
    gap_factor: float | None = None,
    channels: Sequence[str] | None = None,
) -> Log:
    """Read a log file into a :class:`~epslog.log.Log` with canonical channels, SI units.

    Parameters
    ----------
    path : str or Path
        A CSV (``,`` ``;`` or tab delimited, decimal point or comma, optional
        units row), Parquet, MCAP (JSON, protobuf or ROS 2 messages) or MDF 4
        file.
    mapping : ChannelMap, dict or path, optional
        Which of the file's signals is which canonical channel, in which unit
        (see :mod:`epslog.mapping`).  Without one, the canonical names are
        looked up in the file directly, and for tables every other numeric
        column is kept under its own name.
    rate : float, optional
        Resample every channel onto a regular grid at this rate [Hz]; by
        default the timestamps of ``wheel_velocity`` are the time base (for a
        table, its time column).
    time_source : str, optional
        MCAP only: ``log`` (the default), ``publish``, ``header`` or a field
        path such as ``header.stamp``.
    sort : bool
        Sort samples that are out of time order and drop duplicate timestamps,
        with a warning, instead of failing.
    fill : {None, 'interpolate', 'hold'}
        Fill NaN or infinite values instead of failing on them.
    gap_factor : float, optional
        A step longer than this many median sample periods is a gap
        (default :data:`epslog.align.DEFAULT_GAP_FACTOR`).
    channels : sequence of str, optional
        Read only these canonical channels (the required ones always), and no
        other column: what a command that needs no reference asks for, so that
        the rest of a large file is neither decoded nor kept in memory.  By
        default every canonical channel the file has, and for tables without
        a mapping every other numeric column.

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

    Warns
    -----
    EpslogWarning
        A truncated MCAP file read up to the damage, samples sorted on
        request, a mapping unit that overrides the file's own.
    """
    from ..mapping import as_mapping

    path = Path(path)
    cmap = as_mapping(mapping)
    notes: list[str] = []
    src = open_source(path, mapping=cmap, time_source=time_source, notes=notes)
    try:
        return log_from_source(src, cmap, notes=notes, rate=rate, sort=sort, fill=fill, gap_factor=gap_factor,
                               channels=channels)  # fmt: skip
    finally:
        src.close()


def log_from_source(
    src,
    cmap,
    *,
    notes: list[str],
    rate: float | None = None,
    sort: bool = False,
    fill: str | None = None,
    gap_factor: float | None = None,
    channels: Sequence[str] | None = None,
) -> Log:
    """The :class:`~epslog.log.Log` of an opened source (see :func:`read_log` for the options).

    ``notes`` holds the warnings the source gave so far; they are issued as
    :class:`~epslog.errors.EpslogWarning` and kept in ``Log.metadata``.
    """
    from ..align.series import DEFAULT_GAP_FACTOR, Series, align
    from ..units import UNITS as UNIT_TABLE
    from ..units import is_blank, parse_unit, to_si

    path = src.path
    try:
        found, why = _plan_channels(src, cmap, channels)
        wanted = list(dict.fromkeys(found.values()))
        extras: list[str] = []
        if cmap is None and channels is None and src.format in ("csv", "parquet"):
            extras = [n for n in src.names() if n not in CANONICAL and n not in wanted and src.is_numeric(n)]
        signals = dict(zip(wanted + extras, src.signals(wanted + extras, context=why)))
    except EpslogError as exc:
        # an error says it all: what the reader noticed on the way (a truncated
        # file) goes into its message instead of a warning line of its own
        damage = [m for m in notes if "truncated" in m]
        if damage and "truncated" not in str(exc):
            raise type(exc)(f"{exc} ({damage[0][len(str(path)) + 2 :]})") from None
        raise
    series = []
    sources = {}
    for name, own in found.items():
        s, info = _series(name, signals[own], cmap.get(name) if cmap else None, source=str(path),
                          map_path=cmap.path if cmap else None, notes=notes)  # fmt: skip
        series.append(s)
        sources[name] = info
    for name in extras:
        sig = signals[name]
        unit = None
        if not is_blank(sig.unit):
            try:
                unit = parse_unit(sig.unit)
            except EpslogError:
                unit = None  # an extra column in a unit we do not know: kept as stored
        values = to_si(sig.values, unit) if unit is not None else sig.values
        series.append(Series(name, values, sig.clock, label=sig.label))
        si = sig.unit
        if unit is not None:
            si = next(u.name for u in UNIT_TABLE.values() if u.dimension == unit.dimension and u.scale == 1.0)
        sources[name] = {"source": sig.label, "unit": sig.unit, "si_unit": si}
    details = src.details()
    for message in notes:
        warnings.warn(message, EpslogWarning, stacklevel=3)
    log = align(
        series,
        source=str(path),
        rate=rate,
        sort=sort,
        fill=fill,
        gap_factor=DEFAULT_GAP_FACTOR if gap_factor is None else gap_factor,
        notes=notes,
    )
    meta = {"format": src.format, "reader": details, "channels": sources}
    if cmap is not None:
        meta["mapping"] = cmap.path
    meta.update(log.metadata)
    log.metadata = meta
    return log


__all__ = ["SUFFIXES", "detect_format", "log_from_source", "open_source", "read_log", "read_table"]
