"""How to read a log: the options of :func:`epslog.io.read_log` as one value.

A :class:`ReadOptions` is frozen and picklable, so that one value can be
handed to every batch worker and stored with a result.  Its values are
checked when it is made: a bad option fails before any file is opened.

Its fields are those every format takes (:class:`CommonOptions`) and one per
format-specific option of :data:`FORMAT_OPTIONS`.  A :class:`FormatOption`
says everything about one of these: its field and default, how its value is
checked, its command-line flag, how messages name it.  The format entries of
:data:`epslog.io.registry.FORMATS` name which they take, and
:meth:`epslog.io.registry.Format.check_options` refuses the others; the
command line builds its flags from them.  Adding such an option is one entry
of :data:`FORMAT_OPTIONS` and the names of the formats that take it.

Standard library only: the command line reads the declarations to build its
options, before it loads numpy.
"""

from __future__ import annotations

import math
import textwrap
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, fields, make_dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

from ..errors import EpslogError, OptionError
from ..runtime.limits import rate_problem

if TYPE_CHECKING:
    from .mapping import ChannelMap

#: The comment marker of CSV files by default (:attr:`ReadOptions.comment`).
DEFAULT_COMMENT = "#"


@dataclass(frozen=True, kw_only=True)
class FormatOption:
    """One reading option that only some formats take, declared once.

    An option is given when its value is not its default (an empty tuple of
    DBC files, the default comment marker: not given); a format that does not
    take it refuses it given, with the reason its entry states.  An option
    may also be given by the channel mapping (its ``dbc`` list), or only
    there (its ``time`` entry: not a field, no flag).

    Attributes
    ----------
    name : str
        The field of :class:`ReadOptions` (and the keyword of
        :func:`epslog.io.read_log`); the name the format entries' ``takes``
        and ``refusals`` use.
    default : object
        The field's default; hashable, as a frozen field's must be.
    annotation : str
        The field's type, as written in its annotation and documentation.
    doc : str
        What the field means, for the documentation of :class:`ReadOptions`.
    check : callable or None
        ``(value) -> value``: the value normalised (``"1"`` -> ``1``), or an
        :class:`~epslog.errors.EpslogError` saying what is wrong with it;
        ``None``: taken as given.  It must take its own result back
        unchanged: :func:`dataclasses.replace` checks every field again.
    text : str
        How messages name a given value: ``"a DBC"`` in ``"a DBC applies
        to BLF, ... files; <why>"``.
    refused : str
        The reason given by a format entry that names none of its own
        (``{display}``: its name in messages).
    in_mapping : callable or None
        ``(ChannelMap) -> bool``: whether the channel mapping gives the
        option; ``None``: a mapping cannot.
    mapping_text : str
        The message refusing the mapping's part, after ``"<mapping path>: "``
        (``{display}`` and ``{why}``: the format and its reason).
    field : bool
        Whether the option is a field of :class:`ReadOptions` (the mapping's
        ``time`` entry is not).
    flag : str or None
        The command-line option (``"--dbc"``); ``None``: none.
    metavar : str or None
        The flag's placeholder in the help (``"FILE"``).
    help : str
        The flag's help text.
    multiple : bool
        Whether the flag repeats, each one adding a value to a tuple.
    file : bool
        Whether the flag's values are file paths (the command line refuses a
        directory).
    from_flag : callable or None
        ``(flag value) -> field value`` where they differ (``--comment ''``:
        no comment lines, ``None``); a flag left out leaves the default.
    """

    name: str
    default: Any = None
    annotation: str = ""
    doc: str = ""
    check: Callable[[Any], Any] | None = None
    text: str = ""
    refused: str = "{display} files do not take it"
    in_mapping: Callable[[ChannelMap], bool] | None = None
    mapping_text: str = ""
    field: bool = True
    flag: str | None = None
    metavar: str | None = None
    help: str = ""
    multiple: bool = False
    file: bool = False
    from_flag: Callable[[Any], Any] | None = None

    def __post_init__(self) -> None:
        if not self.name.isidentifier():
            raise ValueError(f"format option '{self.name}': the name must be an identifier")
        if self.field and not (self.annotation and self.doc and self.text):
            raise ValueError(f"format option '{self.name}': a field needs its annotation, doc and text")
        if not self.field and (self.flag is not None or self.in_mapping is None):
            raise ValueError(f"format option '{self.name}': an option that is no field is the mapping's, with no flag")
        if self.in_mapping is not None and not self.mapping_text:
            raise ValueError(f"format option '{self.name}': the mapping's part needs its message")
        if self.flag is not None and not (self.flag.startswith("--") and self.help):
            raise ValueError(f"format option '{self.name}': the flag must start with '--' and have a help text")

    def given(self, value: Any) -> bool:
        """Whether ``value`` (of the field, normalised) gives the option: anything but its default."""
        return value != self.default

    def field_value(self, flag_value: Any) -> Any:
        """The field's value for a value of the flag."""
        return flag_value if self.from_flag is None else self.from_flag(flag_value)


def _check_comment(marker: str | None) -> str | None:
    """The marker; refused if it would make blank or data lines comments."""
    if marker is None:
        return None
    if not isinstance(marker, str) or not marker or marker.strip() != marker or "\n" in marker or "\r" in marker:
        raise EpslogError(
            f"the comment marker must be one or more characters without blanks at its ends, got {marker!r}"
        )
    if marker[0] in "0123456789+-.,":
        raise EpslogError(f"the comment marker must not start like a number, got {marker!r}")
    return marker


def _dbc_paths(value) -> tuple[Path, ...]:
    """The DBC files as paths; a single path is one file."""
    dbc = (value,) if isinstance(value, (str, Path)) else value
    if not isinstance(dbc, (tuple, list)) or not all(isinstance(p, (str, Path)) and str(p) for p in dbc):
        raise EpslogError(f"dbc must be DBC file paths, got {value!r}")
    return tuple(Path(p) for p in dbc)


def _can_channel(value) -> int | str | None:
    """A bus number as an int (``"1"`` -> ``1``), a bus name as its text."""
    ch = value
    if isinstance(ch, str):
        ch = ch.strip()
        ch = int(ch) if ch.isdigit() else ch
    if ch is not None and (isinstance(ch, bool) or not isinstance(ch, (int, str)) or ch == "" or
                           (isinstance(ch, int) and ch < 0)):  # fmt: skip
        raise EpslogError(f"the CAN channel must be a bus number or name, got {value!r}")
    return ch


def _mapping_time(cmap: ChannelMap) -> bool:
    return cmap.get("time") is not None


def _mapping_dbc(cmap: ChannelMap) -> bool:
    return bool(getattr(cmap, "dbc", ()))


_CAN = "CAN traces and MF4 bus logging"

#: The reading options only some formats take, in the order
#: :meth:`epslog.io.registry.Format.check_options` checks them.
FORMAT_OPTIONS: tuple[FormatOption, ...] = (
    FormatOption(
        name="time", field=False, in_mapping=_mapping_time,
        mapping_text="a 'time' entry does not apply to {display} files, whose time is {why}",
    ),
    FormatOption(
        name="time_source", annotation="str | None", text="a time source",
        doc="MCAP and ROS bags only: ``log`` (the default), ``publish`` (MCAP), ``header`` or a field path such as "
            "``header.stamp``.",
        flag="--time-source", metavar="SOURCE",
        help="MCAP and ROS bags: log (default), publish (MCAP), header (the header stamp), or a field path "
             "such as header.stamp.",
    ),
    FormatOption(
        name="comment", default=DEFAULT_COMMENT, annotation="str | None", check=_check_comment,
        text="a comment marker", refused="{display} files have no comment lines",
        doc="CSV only: the marker that starts a comment line (``#``), left out wherever it is (those above the "
            "header are the file's metadata); ``None``: no line is a comment.  Another value than the default is "
            "refused for the other formats.",
        flag="--comment", metavar="CHAR", from_flag=lambda text: text or None,
        help="CSV: lines starting with CHAR are comments (default '#'; '' for none); "
             "those above the header are the file's metadata.",
    ),
    FormatOption(
        name="dbc", default=(), annotation="tuple[Path, ...]", check=_dbc_paths, text="a DBC",
        in_mapping=_mapping_dbc, mapping_text="a 'dbc' list does not apply to {display} files; {why}",
        doc=f"{_CAN}: the DBC files that decode the frames (``--dbc FILE``), besides those the mapping's ``dbc`` "
            "names; a single path is taken as one file.",
        flag="--dbc", metavar="FILE", multiple=True, file=True,
        help="CAN traces (BLF, ASC, candump, TRC) and MF4 bus logging: a DBC file decoding the frames "
             "(repeatable; besides the map's dbc list).",
    ),
    FormatOption(
        name="can_channel", annotation="int | str | None", check=_can_channel, text="a CAN channel",
        doc=f"{_CAN}: read the frames of this bus only (``--can-channel N``), as the file numbers or names it "
            "(``1``, ``can0``).",
        flag="--can-channel", metavar="N",
        help=f"{_CAN}: read the frames of this bus only (1, 2, ... or can0).",
    ),
)  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class CommonOptions:
    """The reading options every format takes: the first fields of :class:`ReadOptions`.

    Attributes
    ----------
    mapping : ChannelMap, dict, str, Path or None
        The channel mapping (``--map FILE``): which of the file's signals is
        which canonical channel, in which unit (see :mod:`epslog.io.mapping`).
        Without one, the canonical names are looked up in the file directly,
        and for tables every other numeric column is kept under its own name.
    rate : float or None
        Resample every channel onto a regular grid at this rate [Hz]; by
        default the timestamps of ``wheel_velocity`` are the time base (for a
        table, its time column).
    sort : bool
        Sort samples that are out of time order and drop duplicate
        timestamps, with a warning, instead of failing.
    fill : {None, 'interpolate', 'hold'}
        Fill NaN or infinite values instead of failing on them.
    gap_factor : float or None
        A step longer than this many median sample periods [-] is a gap
        (default :data:`epslog.align.DEFAULT_GAP_FACTOR`); greater than 1.
    delays : tuple of (str, float)
        How late each of these channels is logged [s], from the parameter
        file's ``[sensors.<channel>] delay`` (:func:`with_sensor_delays`; a
        mapping is accepted): its time stamps are moved back by it before
        alignment.  A ``delay`` in the channel map wins over it (with a
        warning where they differ).

    Raises
    ------
    EpslogError
        An unknown fill policy, a rate that is not a positive number of Hz,
        a gap factor not greater than 1, a delay of an unknown channel or not
        a finite number of seconds, or a value the check of its
        :class:`FormatOption` refuses (a comment marker that is empty, spans
        lines, has blanks at its ends or starts like a number, a DBC that is
        not a path, an empty CAN channel).
    """

    #: The declarations of the format-specific fields (see :func:`options_class`).
    format_options: ClassVar[tuple[FormatOption, ...]] = ()

    mapping: ChannelMap | dict | str | Path | None = None
    rate: float | None = None
    sort: bool = False
    fill: str | None = None
    gap_factor: float | None = None
    delays: tuple[tuple[str, float], ...] = ()

    def __post_init__(self) -> None:
        # the messages are those of epslog.align.align, which checks the same values
        from ..align.policies import FILL_POLICIES

        if self.fill is not None and self.fill not in FILL_POLICIES:
            raise EpslogError(f"unknown fill policy '{self.fill}' (choose from {', '.join(FILL_POLICIES)})")
        if self.rate is not None and rate_problem(self.rate) is not None:
            raise OptionError(rate_problem(self.rate))
        if self.gap_factor is not None and not _above(self.gap_factor, 1.0, finite=False):
            raise EpslogError(f"the gap factor must be greater than 1, got {self.gap_factor}")
        object.__setattr__(self, "delays", _delays(self.delays))
        for option in self.format_options:
            if option.field and option.check is not None:  # frozen: normalised once, here
                object.__setattr__(self, option.name, option.check(getattr(self, option.name)))


def _delays(value) -> tuple[tuple[str, float], ...]:
    """The channels' delays as sorted ``(channel, seconds)`` pairs, each checked."""
    from ..log import CANONICAL

    pairs = value.items() if isinstance(value, dict) else value
    out = {}
    for channel, delay in pairs:
        if channel not in CANONICAL[1:]:
            raise EpslogError(f"a delay for an unknown channel '{channel}' (channels: {', '.join(CANONICAL[1:])})")
        if isinstance(delay, bool) or not isinstance(delay, (int, float)) or not math.isfinite(delay):
            raise EpslogError(f"the delay of {channel} must be a finite number of seconds, got {delay!r}")
        if delay != 0.0:
            out[channel] = float(delay)
    return tuple(sorted(out.items()))


def with_sensor_delays(options: ReadOptions | None, params) -> ReadOptions:
    """``options`` with the delays of the parameter set's ``[sensors.<channel>]`` tables (``params``: a Params)."""
    options = options if options is not None else ReadOptions()
    delays = {name: s.delay for name, s in params.sensors.items() if s.delay != 0.0}
    return options if dict(options.delays) == delays else replace(options, delays=delays)


def _above(value, bound: float, *, finite: bool) -> bool:
    """Whether ``value`` is a number greater than ``bound`` (and finite, if asked)."""
    try:
        return bool(value > bound) and (math.isfinite(value) or not finite)
    except TypeError:
        return False


def options_class(declarations: Sequence[FormatOption], name: str = "ReadOptions") -> type[CommonOptions]:
    """A frozen dataclass of the fields of :class:`CommonOptions` and one per field of ``declarations``.

    Parameters
    ----------
    declarations : sequence of FormatOption
        The format-specific options, in the order of their fields.
    name : str
        The class's name; it is pickled by name, as an attribute of this module.

    Raises
    ------
    ValueError
        Two declarations share a name, or one is named as a common field.
    """
    names = [o.name for o in declarations]
    common = {f.name for f in fields(CommonOptions)}
    twice = sorted({n for n in names if names.count(n) > 1 or n in common})
    if twice:
        raise ValueError(f"format option '{twice[0]}' is declared twice")
    own = [o for o in declarations if o.field]
    cls = make_dataclass(name, [(o.name, o.annotation, field(default=o.default)) for o in own],
                         bases=(CommonOptions,), frozen=True, kw_only=True,
                         namespace={"format_options": tuple(declarations), "__module__": __name__,
                                    "__doc__": _class_doc(own)})  # fmt: skip
    return cls


def _class_doc(own: Sequence[FormatOption]) -> str:
    """The docstring of :class:`CommonOptions` with an entry for each format-specific field after the common ones."""
    lines = (CommonOptions.__doc__ or "").splitlines()
    lines[0] = "How a log file is read (see :func:`epslog.io.read_log`)."
    at = lines.index("    Raises")
    entries = []
    for option in own:
        entries.append(f"    {option.name} : {option.annotation}")
        entries += textwrap.wrap(option.doc, width=78, initial_indent=" " * 8, subsequent_indent=" " * 8)
    return "\n".join(lines[: at - 1] + entries + lines[at - 1 :])


#: How a log file is read (see :func:`epslog.io.read_log`): the fields of
#: :class:`CommonOptions` and those :data:`FORMAT_OPTIONS` declares.
ReadOptions = options_class(FORMAT_OPTIONS)

#: The field names of :class:`ReadOptions`.
OPTION_NAMES = tuple(f.name for f in fields(ReadOptions))


def read_options(options: ReadOptions | None = None, overrides: dict | None = None, *, caller: str) -> ReadOptions:
    """``options`` (default: all defaults) with the fields in ``overrides`` replaced.

    Parameters
    ----------
    options : ReadOptions, optional
        The base options.
    overrides : dict, optional
        Field names of :class:`ReadOptions` to their values.
    caller : str
        The function taking them, for the message about an unknown keyword.

    Raises
    ------
    TypeError
        ``options`` is not a :class:`ReadOptions`, or a keyword is not one of its fields.
    """
    if options is None:
        options = ReadOptions()
    elif not isinstance(options, ReadOptions):
        raise TypeError(f"{caller}() options must be a ReadOptions, not {type(options).__name__}")
    if not overrides:
        return options
    unknown = [name for name in overrides if name not in OPTION_NAMES]
    if unknown:
        raise TypeError(
            f"{caller}() got an unexpected keyword argument '{unknown[0]}' (reading options: {', '.join(OPTION_NAMES)})"
        )
    return replace(options, **overrides)


__all__ = [
    "DEFAULT_COMMENT", "FORMAT_OPTIONS", "OPTION_NAMES", "CommonOptions", "FormatOption", "ReadOptions", "options_class",
    "read_options", "with_sensor_delays",
]  # fmt: skip
