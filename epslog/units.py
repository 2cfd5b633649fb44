"""Units of the logged signals and their conversion to SI.

Every channel of a :class:`~epslog.log.Log` is in SI units (see
:data:`epslog.log.UNITS`); a file or a channel mapping may state other units.
:func:`parse_unit` reads a unit's spelling, :func:`unit_for_channel` also
checks that it measures what the channel measures, and :func:`to_si`
converts values.

=================  ===================================================
dimension          units (SI unit first)
=================  ===================================================
time               s, ms, us (µs), ns, min, h
angle              rad, mrad, deg (°), rev
angular velocity   rad/s, deg/s (°/s), rpm (rev/min, 1/min, U/min), rev/s
torque             Nm (N.m, N*m, N m), mNm, Ncm, kNm
force              N, mN, daN, kN
=================  ===================================================

Brackets around a unit (``[deg/s]``, ``(Nm)``) are ignored, as is
surrounding white space.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass

import numpy as np

from .errors import UnitError, did_you_mean


@dataclass(frozen=True)
class Unit:
    """A unit: its canonical spelling, what it measures and its size in SI units.

    Attributes
    ----------
    name : str
        Canonical spelling (``"deg/s"``).
    dimension : str
        What it measures: ``time``, ``angle``, ``angular velocity``,
        ``torque`` or ``force``.
    scale : float
        Value of one unit in the SI unit of its dimension (``deg`` is
        ``pi/180`` rad).
    divisor : int
        For decimal submultiples (``ms``, ``mNm``): the SI unit in these units,
        so that conversion divides by an exact integer instead of multiplying
        by an inexact ``1e-3`` (``974.443 ms`` is then the double nearest
        ``0.974443 s`` whenever that is representable); 0 otherwise.
    """

    name: str
    dimension: str
    scale: float
    divisor: int = 0

    @property
    def is_si(self) -> bool:
        """Whether values in this unit need no conversion."""
        return self.scale == 1.0


_DEG = math.pi / 180.0
_RPM = 2.0 * math.pi / 60.0

#: Canonical units: name -> (dimension, scale to SI).
_CANONICAL = {
    "s": ("time", 1.0),
    "ms": ("time", 1e-3),
    "us": ("time", 1e-6),
    "ns": ("time", 1e-9),
    "min": ("time", 60.0),
    "h": ("time", 3600.0),
    "rad": ("angle", 1.0),
    "mrad": ("angle", 1e-3),
    "deg": ("angle", _DEG),
    "rev": ("angle", 2.0 * math.pi),
    "rad/s": ("angular velocity", 1.0),
    "deg/s": ("angular velocity", _DEG),
    "rpm": ("angular velocity", _RPM),
    "rev/s": ("angular velocity", 2.0 * math.pi),
    "Nm": ("torque", 1.0),
    "mNm": ("torque", 1e-3),
    "Ncm": ("torque", 1e-2),
    "kNm": ("torque", 1e3),
    "N": ("force", 1.0),
    "mN": ("force", 1e-3),
    "daN": ("force", 10.0),
    "kN": ("force", 1e3),
}

#: Other spellings of the canonical units (matched exactly, after the
#: normalisation of :func:`_normalise`).
_ALIASES = {
    "sec": "s", "second": "s", "seconds": "s",
    "msec": "ms", "µs": "us", "μs": "us", "usec": "us", "nsec": "ns",
    "radian": "rad", "radians": "rad",
    "°": "deg", "degree": "deg", "degrees": "deg", "grd": "deg",
    "rad/sec": "rad/s", "°/s": "deg/s", "deg/sec": "deg/s", "grd/s": "deg/s",
    "RPM": "rpm", "rev/min": "rpm", "r/min": "rpm", "1/min": "rpm", "U/min": "rpm", "min^-1": "rpm",
    "rps": "rev/s",
    "N.m": "Nm", "N*m": "Nm", "N m": "Nm", "N·m": "Nm",
    "mN.m": "mNm", "mN*m": "mNm", "mN m": "mNm", "mN·m": "mNm",
    "N.cm": "Ncm", "N*cm": "Ncm", "N cm": "Ncm",
    "kN.m": "kNm", "kN*m": "kNm", "kN m": "kNm",
}  # fmt: skip

#: The dimension each canonical channel measures.
CHANNEL_DIMENSIONS = {
    "time": "time",
    "wheel_velocity": "angular velocity",
    "torsion_bar_torque": "torque",
    "motor_torque": "torque",
    "rack_force": "force",
    "motor_velocity": "angular velocity",
    "steering_angle": "angle",
    "driver_torque": "torque",
    "shaft_velocity": "angular velocity",
}

_DIVISORS = {"ms": 1000, "us": 1_000_000, "ns": 1_000_000_000, "mrad": 1000, "mNm": 1000, "Ncm": 100, "mN": 1000}
UNITS = {name: Unit(name, dim, scale, _DIVISORS.get(name, 0)) for name, (dim, scale) in _CANONICAL.items()}
#: Every accepted spelling, for the "did you mean" of an unknown unit.
SPELLINGS = tuple(UNITS) + tuple(_ALIASES)


def _normalise(text: str) -> str:
    text = text.strip()
    while len(text) >= 2 and text[0] + text[-1] in ("[]", "()", "{}"):
        text = text[1:-1].strip()
    return " ".join(text.split())


def is_blank(text: str | None) -> bool:
    """Whether ``text`` states no unit at all (missing, empty, ``-``, ``[]``)."""
    return text is None or _normalise(text) in ("", "-")


def parse_unit(text: str, *, where: str = "") -> Unit:
    """The :class:`Unit` spelt ``text``.

    Parameters
    ----------
    text : str
        A unit such as ``"deg/s"``, ``"[rpm]"`` or ``"N·m"``.
    where : str
        Where the unit was found, for the error message (``"map.toml,
        channel 'wheel_velocity'"``).

    Raises
    ------
    UnitError
        The unit is unknown; the message lists the nearest known spellings.
    """
    key = _normalise(text)
    name = key if key in UNITS else _ALIASES.get(key)
    if name is None:
        # unambiguous case-insensitive matches ("NM", "Deg/S"), never for
        # spellings where case carries meaning (mN vs MN, ms vs Ms)
        folded = [u for u in UNITS if u.lower() == key.lower()]
        if len(folded) == 1 and key.lower() not in ("mn", "ms", "mnm"):
            name = folded[0]
    if name is None:
        prefix = f"{where}: " if where else ""
        raise UnitError(f"{prefix}unknown unit '{text}'{did_you_mean(key, SPELLINGS)}")
    return UNITS[name]


def unit_for_channel(text: str, channel: str, *, where: str = "") -> Unit:
    """Parse ``text`` and check that it measures what the canonical ``channel`` measures.

    Raises
    ------
    UnitError
        Unknown unit, or one of the wrong dimension: the message names both
        the unit and the channel.
    """
    unit = parse_unit(text, where=where)
    want = CHANNEL_DIMENSIONS.get(channel)
    if want is not None and unit.dimension != want:
        prefix = f"{where}: " if where else ""
        si = next(u.name for u in UNITS.values() if u.dimension == want and u.scale == 1.0)
        raise UnitError(
            f"{prefix}unit '{text}' measures {unit.dimension}, but channel '{channel}' "
            f"is {want} (in {si} or a multiple of it)"
        )
    return unit


def to_si(values: np.ndarray, unit: Unit, *, scale: float = 1.0, offset: float = 0.0) -> np.ndarray:
    """Convert ``values`` in ``unit`` to SI: ``(values * scale + offset) * unit.scale``.

    Decimal submultiples divide by their :attr:`Unit.divisor` instead.

    Parameters
    ----------
    values : ndarray, shape (n,)
        Values as stored in the file.
    unit : Unit
        The unit of ``values * scale + offset``.
    scale, offset : float
        A linear calibration applied first (for example a raw CAN signal's
        factor and offset).

    Returns
    -------
    ndarray, shape (n,)
        float64 in the SI unit of ``unit.dimension``; ``values`` itself when
        nothing is to be done.
    """
    values = np.asarray(values, dtype=np.float64)
    if scale == 1.0 and offset == 0.0:  # one pass over the values
        if unit.divisor:
            return values / unit.divisor
        return values if unit.scale == 1.0 else values * unit.scale
    out = values * scale if scale != 1.0 else values.copy()
    if offset != 0.0:
        out += offset
    if unit.divisor:
        out /= unit.divisor
    elif unit.scale != 1.0:
        out *= unit.scale
    return out


def parse_duration(value: object, *, where: str = "") -> float:
    """A time span in seconds: a number (seconds) or a string of a number and a time unit (``"2 ms"``, ``"-0.5ms"``).

    Raises
    ------
    UnitError
        Not a finite number, no number at the start of the string, or a
        unit that is unknown or not a unit of time.
    """
    prefix = f"{where}: " if where else ""
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise UnitError(f"{prefix}expected a number of seconds or a string such as \"2 ms\", got {value!r}")
    if isinstance(value, str):
        match = re.match(r"^\s*([+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?)\s*(.*?)\s*$", value)
        if match is None:
            raise UnitError(f"{prefix}'{value}' is not a number with a time unit, such as \"2 ms\"")
        number, text = float(match.group(1)), match.group(2)
        if text:
            unit = parse_unit(text, where=where)
            if unit.dimension != "time":
                raise UnitError(f"{prefix}unit '{text}' measures {unit.dimension}, not time (s, ms, us)")
            number = number / unit.divisor if unit.divisor else number * unit.scale
    else:
        number = float(value)
    if not math.isfinite(number):
        raise UnitError(f"{prefix}a time span must be finite, got {value!r}")
    return number


def same_unit(a: str | None, b: str | None) -> bool:
    """Whether two spellings denote the same unit (both blank counts as the same)."""
    if is_blank(a) or is_blank(b):
        return is_blank(a) and is_blank(b)
    try:
        return parse_unit(a) == parse_unit(b)
    except UnitError:
        return _normalise(a) == _normalise(b)


def from_si(values: np.ndarray, unit: Unit | str) -> np.ndarray:
    """Convert SI ``values`` into ``unit`` (the inverse of :func:`to_si` without calibration)."""
    unit = parse_unit(unit) if isinstance(unit, str) else unit
    values = np.asarray(values, dtype=np.float64)
    if unit.divisor:
        return values * unit.divisor
    return values if unit.scale == 1.0 else values / unit.scale


def unit_of_size(dimension: str, scale: float, *, tolerance: float) -> Unit | None:
    """The unit of ``dimension`` whose size in SI units is ``scale`` within ``tolerance`` (relative), or ``None``.

    What a unit mistake is told by: values ``g`` times too large in the unit
    they are read in are in the unit of size ``read.scale / g``
    (``unit_of_size("angular velocity", 1 / 57.3, ...)`` is ``deg/s``).
    """
    if not (scale > 0 and math.isfinite(scale)):
        return None
    best = min((u for u in UNITS.values() if u.dimension == dimension),
               key=lambda u: abs(math.log(u.scale / scale)), default=None)  # fmt: skip
    if best is None or abs(math.log(best.scale / scale)) > math.log1p(tolerance):
        return None
    return best
