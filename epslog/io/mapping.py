"""Channel mappings: which of a file's signals is which canonical channel, in which unit.

A mapping file (``--map FILE``) is TOML with one table, ``[channels]``; each
key is a canonical channel name (:data:`epslog.log.CANONICAL`) and each value
either the source name alone (the signal is then in the channel's SI unit, or
in the unit the file itself states) or a table::

    [channels]
    time = { source = "Zeit", unit = "ms" }
    wheel_velocity = { source = "SWA_Speed", unit = "deg/s" }
    torsion_bar_torque = "TBT_Nm"                      # shorthand: source only
    motor_torque = { source = "/eps/motor.torque", unit = "mNm" }
    rack_force = { source = "RackForce", unit = "kN", scale = 1.0, offset = 0.0 }
    motor_torque = { source = "MotTrq", unit = "Nm", delay = "2 ms" }  # logged 2 ms late

For CAN traces and MF4 bus logging, a top-level ``dbc`` list names the DBC
files that decode the frames (merged with ``--dbc``), and a source is a
decoded signal, ``MESSAGE.SIGNAL``::

    dbc = ["eps.dbc"]
    [channels]
    wheel_velocity = { source = "EPS_1.SteerWhlVel", unit = "deg/s" }

A relative DBC path is relative to the folder the mapping file really is in
(its symbolic links resolved), not to the working folder.  A map may name a
DBC outside its folder (``../dbc/eps.dbc``, an absolute path): in a CI
checkout the maps often live in a configuration folder and the DBC files in a
shared one.  What a map names is read only as a DBC file
(:func:`epslog.io.can.dbc.load_dbc`): a regular file of at most
:data:`epslog.files.SIZE_LIMITS` ``["DBC file"]`` bytes that begins like a
DBC, and no error shows more of it than a line number and a short excerpt of
a line of a file that does; so naming ``/proc/self/environ`` or
``/etc/passwd`` is one error line that shows none of the file.

The mapping file itself is read the same way (:func:`epslog.files.read_bounded`:
a regular file of at most ``SIZE_LIMITS["mapping file"]`` bytes); a file that is
not TOML is named with the line and column where it stops parsing, and a
value a message quotes is cut to a few printable characters
(:func:`epslog.files.excerpt`).

``source`` is a column name (CSV, Parquet), a channel name (MDF4, where
``Name@G`` picks the channel of data group ``G`` when several groups hold a
channel of that name), a message path ``/topic.field.subfield`` (MCAP, where
``[i]`` indexes an array field) or a MAT file's signal (``VAR.FIELD``, a
Simulink ``VAR.LABEL``, a dSPACE ``Name``: :mod:`epslog.io.mat`, where the
``time`` entry names the time vector of plain variables).  The value used is
``(raw * scale + offset)`` in ``unit``, converted to SI.  Canonical channels
the mapping leaves out are looked up in the file under their own names.

``delay`` says how late a channel is logged (its sensor's or its bus's
latency): a number of seconds or a string with a time unit (``"2 ms"``,
:func:`epslog.units.parse_duration`).  The channel's time stamps are moved
back by it before the channels are aligned, so that each sample sits at the
instant it describes (the value logged at ``t`` is the one of ``t - delay``).
A ``[sensors.<channel>] delay`` of the parameter file says the same; where
both are given the map's is applied, with a warning where they differ
(:func:`epslog.io.read.read_log`).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import MappingError, UnitError, did_you_mean
from ..files import excerpt, read_bounded_text, toml_error
from ..log import CANONICAL
from ..units import is_blank, parse_duration, unit_for_channel

_ENTRY_KEYS = ("source", "unit", "scale", "offset", "delay")


@dataclass(frozen=True, kw_only=True)
class ChannelSource:
    """Where one canonical channel comes from.

    Attributes
    ----------
    channel : str
        The canonical channel name.
    source : str
        The file's name for it (column, MDF channel, or MCAP message path).
    unit : str or None
        The unit of ``raw * scale + offset``; ``None`` to use the unit the
        file states, or the channel's SI unit if it states none.
    scale, offset : float
        Linear calibration of the raw values, applied before the unit.
    delay : float or None
        How late the channel is logged [s]: its time stamps are moved back by
        it before alignment; ``None``: not given (the parameter file's
        ``[sensors.<channel>] delay`` applies, if any).
    """

    channel: str
    source: str
    unit: str | None = None
    scale: float = 1.0
    offset: float = 0.0
    delay: float | None = None

    def to_dict(self) -> dict:
        """JSON-serialisable form."""
        out = {"source": self.source, "unit": self.unit, "scale": self.scale, "offset": self.offset}
        if self.delay is not None:
            out["delay"] = self.delay
        return out


@dataclass(frozen=True, kw_only=True)
class ChannelMap:
    """A parsed mapping file.

    Attributes
    ----------
    channels : dict of str to ChannelSource
        By canonical channel name.
    path : str or None
        The file it was read from, for messages.
    dbc : tuple of Path
        The DBC files of its ``dbc`` list, relative paths resolved against
        the real folder of the mapping file (symbolic links resolved).
    """

    channels: dict[str, ChannelSource] = field(default_factory=dict)
    path: str | None = None
    dbc: tuple[Path, ...] = ()

    def get(self, channel: str) -> ChannelSource | None:
        """The source of ``channel``, or ``None`` if the mapping leaves it out."""
        return self.channels.get(channel)

    def delays(self) -> dict[str, float]:
        """The ``delay`` given for each channel [s], by channel (those given only)."""
        return {name: c.delay for name, c in self.channels.items() if c.delay is not None}

    def to_dict(self) -> dict:
        """JSON-serialisable form."""
        out = {"path": self.path, "channels": {k: v.to_dict() for k, v in self.channels.items()}}
        if self.dbc:
            out["dbc"] = [str(p) for p in self.dbc]
        return out


def _number(value: Any, *, where: str, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MappingError(f"{where}: '{key}' must be a finite number, got {excerpt(value)}")
    return float(value)


def parse_mapping(data: dict, *, path: str = "<mapping>") -> ChannelMap:
    """Check a mapping given as a dict (the parsed TOML) and return a :class:`ChannelMap`.

    Raises
    ------
    MappingError
        An unknown table or key, a channel that is not canonical, a missing
        or empty source, a scale that is zero or not a number.
    UnitError
        An unknown unit or one of the wrong dimension for its channel.
    """
    if not isinstance(data, dict):
        raise MappingError(f"{path}: a mapping is a table with a [channels] table")
    unknown = [k for k in data if k not in ("channels", "dbc")]
    if unknown:
        raise MappingError(f"{path}: unknown table {excerpt(unknown[0])} (a mapping has one table, [channels], "
                           "and optionally a dbc list)")  # fmt: skip
    dbc = _dbc_list(data.get("dbc", []), path=path)
    table = data.get("channels")
    if table is None:
        raise MappingError(f"{path}: no [channels] table")
    if not isinstance(table, dict):
        raise MappingError(f"{path}: 'channels' must be a table")
    channels: dict[str, ChannelSource] = {}
    for name, value in table.items():
        where = f"{path}, channel '{name}'"
        if name not in CANONICAL:
            raise MappingError(
                f"{path}: {excerpt(name)} is not a canonical channel{did_you_mean(name[:64], CANONICAL)} "
                f"(canonical: {', '.join(CANONICAL)})"
            )
        if isinstance(value, str):
            value = {"source": value}
        if not isinstance(value, dict):
            raise MappingError(f"{where}: expected a source name or a table with 'source', got {excerpt(value)}")
        bad = [k for k in value if k not in _ENTRY_KEYS]
        if bad:
            raise MappingError(f"{where}: unknown key {excerpt(bad[0])}{did_you_mean(bad[0], _ENTRY_KEYS)}")
        source = value.get("source")
        if not isinstance(source, str) or not source.strip():
            raise MappingError(f"{where}: 'source' must be a non-empty string, got {excerpt(source)}")
        unit = value.get("unit")
        if unit is not None:
            if not isinstance(unit, str):
                raise MappingError(f"{where}: 'unit' must be a string, got {excerpt(unit)}")
            if is_blank(unit):
                unit = None
            else:
                unit_for_channel(unit, name, where=where)
        scale = _number(value.get("scale", 1.0), where=where, key="scale")
        if scale == 0.0:
            raise MappingError(f"{where}: 'scale' must not be zero")
        offset = _number(value.get("offset", 0.0), where=where, key="offset")
        delay = None
        if "delay" in value:
            if name == "time":
                raise MappingError(f"{where}: the time column has no 'delay' (give it to the channels that are late)")
            try:
                delay = parse_duration(value["delay"], where=f"{where}, key 'delay'")
            except UnitError as exc:
                raise MappingError(str(exc)) from None
        channels[name] = ChannelSource(channel=name, source=source.strip(), unit=unit, scale=scale, offset=offset,
                                       delay=delay)  # fmt: skip
    return ChannelMap(channels=channels, path=path, dbc=dbc)


def _dbc_list(value: Any, *, path: str) -> tuple[Path, ...]:
    """The mapping's ``dbc`` list: relative paths against the mapping file's real folder (the working folder for
    a dict)."""
    if isinstance(value, str):
        value = [value]
    if not isinstance(value, list) or not all(isinstance(v, str) and v.strip() for v in value):
        raise MappingError(f"{path}: 'dbc' must be a list of DBC file paths, got {excerpt(value)}")
    base = Path(path).resolve().parent if path != "<mapping>" else None
    return tuple(Path(v) if base is None or Path(v).is_absolute() else base / v for v in value)


def load_mapping(path: str | Path) -> ChannelMap:
    """Read and check a mapping file (TOML).

    Raises
    ------
    MappingError
        The file is missing, no regular file, larger than
        ``SIZE_LIMITS["mapping file"]`` (:data:`epslog.files.SIZE_LIMITS`),
        not TOML (the line and column named), or not a valid mapping (the
        message names the file and the key).
    UnitError
        A unit is unknown or of the wrong dimension.
    """
    path = Path(path)
    text = read_bounded_text(path, kind="mapping file", error=MappingError)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise MappingError(f"{path}: not a valid TOML file: {toml_error(exc)}") from None
    return parse_mapping(data, path=str(path))


def mapping_inputs(mapping: ChannelMap | dict | str | Path | None, dbc=()) -> list[tuple[str, Path]]:
    """The files a mapping and ``--dbc`` have a command read, each with what it is: ``("mapping file", path)``,
    ``("DBC file", path)``, for :func:`epslog.files.check_outputs`.

    A mapping given as a path is loaded (and checked: a bad one raises as
    :func:`load_mapping` does), for the DBC files its ``dbc`` list names.
    """
    cmap = as_mapping(mapping)
    out: list[tuple[str, Path]] = []
    if cmap is not None and cmap.path not in (None, "<mapping>"):
        out.append(("mapping file", Path(cmap.path)))
    out += [("DBC file", Path(p)) for p in (*(cmap.dbc if cmap is not None else ()), *dbc)]
    return out


def as_mapping(mapping: ChannelMap | dict | str | Path | None) -> ChannelMap | None:
    """Accept a :class:`ChannelMap`, a dict as in the TOML file, a path, or ``None``."""
    if mapping is None or isinstance(mapping, ChannelMap):
        return mapping
    if isinstance(mapping, dict):
        return parse_mapping(mapping)
    if isinstance(mapping, (str, Path)):
        return load_mapping(mapping)
    raise TypeError(f"mapping must be a ChannelMap, a dict or a path, not {type(mapping).__name__}")


__all__ = ["ChannelMap", "ChannelSource", "UnitError", "as_mapping", "load_mapping", "mapping_inputs", "parse_mapping"]
