"""How to read a log: the options of :func:`epslog.io.read_log` as one value.

A :class:`ReadOptions` is frozen and picklable, so that one value can be
handed to every batch worker and stored with a result.  Its values are
checked when it is made: a bad option fails before any file is opened.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import EpslogError

if TYPE_CHECKING:
    from .mapping import ChannelMap

#: The comment marker of CSV files by default (:attr:`ReadOptions.comment`).
DEFAULT_COMMENT = "#"


@dataclass(frozen=True, kw_only=True)
class ReadOptions:
    """How a log file is read (see :func:`epslog.io.read_log`).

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
    time_source : str or None
        MCAP and ROS bags only: ``log`` (the default), ``publish`` (MCAP),
        ``header`` or a field path such as ``header.stamp``.
    sort : bool
        Sort samples that are out of time order and drop duplicate
        timestamps, with a warning, instead of failing.
    fill : {None, 'interpolate', 'hold'}
        Fill NaN or infinite values instead of failing on them.
    gap_factor : float or None
        A step longer than this many median sample periods [-] is a gap
        (default :data:`epslog.align.DEFAULT_GAP_FACTOR`); greater than 1.
    comment : str or None
        CSV only: the marker that starts a comment line (``#``), left out
        wherever it is (those above the header are the file's metadata);
        ``None``: no line is a comment.  Another value than the default is
        refused for the other formats.
    dbc : tuple of Path
        CAN traces and MF4 bus logging: the DBC files that decode the
        frames (``--dbc FILE``), besides those the mapping's ``dbc`` names;
        a single path is taken as one file.
    can_channel : int, str or None
        CAN traces and MF4 bus logging: read the frames of this bus only
        (``--can-channel N``), as the file numbers or names it (``1``, ``can0``).

    Raises
    ------
    EpslogError
        An unknown fill policy, a rate that is not a positive number of Hz,
        a gap factor not greater than 1, a comment marker that is empty,
        spans lines, has blanks at its ends or starts like a number, a DBC
        that is not a path, an empty CAN channel.
    """

    mapping: ChannelMap | dict | str | Path | None = None
    rate: float | None = None
    time_source: str | None = None
    sort: bool = False
    fill: str | None = None
    gap_factor: float | None = None
    comment: str | None = DEFAULT_COMMENT
    dbc: tuple[Path, ...] = ()
    can_channel: int | str | None = None

    def __post_init__(self) -> None:
        # the messages are those of epslog.align.align, which checks the same values
        from ..align.series import FILL_POLICIES

        if self.fill is not None and self.fill not in FILL_POLICIES:
            raise EpslogError(f"unknown fill policy '{self.fill}' (choose from {', '.join(FILL_POLICIES)})")
        if self.rate is not None and not _above(self.rate, 0.0, finite=True):
            raise EpslogError(f"the rate must be a positive number of Hz, got {self.rate}")
        if self.gap_factor is not None and not _above(self.gap_factor, 1.0, finite=False):
            raise EpslogError(f"the gap factor must be greater than 1, got {self.gap_factor}")
        if self.comment is not None:
            _check_comment(self.comment)
        dbc = (self.dbc,) if isinstance(self.dbc, (str, Path)) else self.dbc
        if not isinstance(dbc, (tuple, list)) or not all(isinstance(p, (str, Path)) and str(p) for p in dbc):
            raise EpslogError(f"dbc must be DBC file paths, got {self.dbc!r}")
        object.__setattr__(self, "dbc", tuple(Path(p) for p in dbc))  # frozen: normalised once, here
        ch = self.can_channel
        if isinstance(ch, str):
            ch = ch.strip()
            ch = int(ch) if ch.isdigit() else ch
        if ch is not None and (isinstance(ch, bool) or not isinstance(ch, (int, str)) or ch == "" or
                               (isinstance(ch, int) and ch < 0)):  # fmt: skip
            raise EpslogError(f"the CAN channel must be a bus number or name, got {self.can_channel!r}")
        object.__setattr__(self, "can_channel", ch)


def _check_comment(marker) -> None:
    """Refuse a comment marker that would make blank or data lines comments."""
    if not isinstance(marker, str) or not marker or marker.strip() != marker or "\n" in marker or "\r" in marker:
        raise EpslogError(
            f"the comment marker must be one or more characters without blanks at its ends, got {marker!r}"
        )
    if marker[0] in "0123456789+-.,":
        raise EpslogError(f"the comment marker must not start like a number, got {marker!r}")


def _above(value, bound: float, *, finite: bool) -> bool:
    """Whether ``value`` is a number greater than ``bound`` (and finite, if asked)."""
    try:
        return bool(value > bound) and (math.isfinite(value) or not finite)
    except TypeError:
        return False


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


__all__ = ["DEFAULT_COMMENT", "OPTION_NAMES", "ReadOptions", "read_options"]
