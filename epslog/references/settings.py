"""The settings of the references' differentiators, how the bounds are measured, and what is known of the sensors.

Standard library only: the settings of ``validate`` and ``identify`` read
these defaults, ``tune --bounds`` makes a :class:`BoundsSettings`, and every
command that runs the estimators parses ``--hands-off`` into
:class:`HandsOff` windows of a :class:`SensorSettings`, while the command
line builds its options, before numpy is loaded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import OptionError
from ..runtime.limits import MAX_DERIV_WINDOW_S, MAX_MARGIN

#: Default length of the Savitzky-Golay window behind T_d_ref [s] (41 samples at 1 kHz).
DEFAULT_DERIV_WINDOW = 0.04


#: Default degree of its polynomial.
DEFAULT_DERIV_ORDER = 3


@dataclass(frozen=True, kw_only=True)
class BoundsSettings:
    """How ``tune --bounds`` measures the bounds L1 and L2 (:func:`epslog.references.bounds.estimate_bounds`).

    Attributes
    ----------
    margin : float
        The bound used is the measured one times this (at least 1).
    percentile : float
        Percentile of the absolute derivative taken as the measured bound, in (0, 100].
    window : float
        Window of the Savitzky-Golay differentiator [s].
    """

    margin: float = 1.5
    percentile: float = 99.9
    window: float = 0.02

    def __post_init__(self) -> None:
        if not 1.0 <= self.margin <= MAX_MARGIN:
            raise OptionError(f"the margin must be from 1 to {MAX_MARGIN:g}, got {self.margin}")
        if not 0 < self.percentile <= 100:
            raise OptionError(f"the percentile must be in (0, 100], got {self.percentile}")
        if not 0 < self.window <= MAX_DERIV_WINDOW_S:
            raise OptionError(f"the derivative window must be positive, up to {MAX_DERIV_WINDOW_S:g} s, got {self.window}")


#: Widest delay searched for each input, either way [s] (:class:`SensorSettings`).
DEFAULT_MAX_DELAY = 0.01


@dataclass(frozen=True, kw_only=True)
class HandsOff:
    """A window of a log where the driver's hands are off the wheel (``T_d = 0``).

    Attributes
    ----------
    start, end : float
        The window, in the log's time [s].
    log : str or None
        The log it belongs to (a path as given or its file name); ``None``: every log.
    """

    start: float
    end: float
    log: str | None = None

    @property
    def label(self) -> str:
        """The window as the command line writes it."""
        return (f"{self.log}:" if self.log else "") + f"{self.start:g}:{self.end:g}"

    def applies_to(self, name: str) -> bool:
        """Whether the window belongs to the log ``name`` (a path; the window names it or its file name)."""
        from pathlib import Path

        return self.log is None or self.log in (name, Path(name).name)


def parse_hands_off(text: str) -> HandsOff:
    """``START:END`` or ``LOG:START:END`` (seconds) into a :class:`HandsOff`.

    Raises
    ------
    OptionError
        Not of that form, or ``END <= START``.
    """
    parts = text.rsplit(":", 2)
    if len(parts) < 2:
        raise OptionError(f"--hands-off '{text}': expected START:END or LOG:START:END in seconds")
    log = parts[0] if len(parts) == 3 else None
    try:
        start, end = float(parts[-2]), float(parts[-1])
    except ValueError:
        raise OptionError(f"--hands-off '{text}': expected START:END or LOG:START:END in seconds") from None
    if not (math.isfinite(start) and math.isfinite(end) and end > start):
        raise OptionError(f"--hands-off '{text}': END must be after START")
    return HandsOff(start=start, end=end, log=log or None)


@dataclass(frozen=True, kw_only=True)
class SensorSettings:
    """What a run is told of the sensors of its log, beyond the parameter file (``--hands-off``).

    The offsets and delays themselves come from the parameter file's
    ``[sensors.<channel>]`` tables and the channel map; these settings say
    where the log lets the torque sensor's offset be measured
    (:mod:`epslog.references.sensors`).

    Attributes
    ----------
    hands_off : tuple of HandsOff
        Windows where the driver's hands are off the wheel: the torque
        sensor's offset is measured there (eq. (1a) with ``T_d = 0``).
    max_delay : float
        Widest delay of an input searched either way by the delay estimate [s].
    """

    hands_off: tuple[HandsOff, ...] = ()
    max_delay: float = DEFAULT_MAX_DELAY

    def __post_init__(self) -> None:
        object.__setattr__(self, "hands_off", tuple(self.hands_off))
        for w in self.hands_off:
            if not isinstance(w, HandsOff):
                raise OptionError(f"a hands-off window must be a HandsOff, got {w!r}")
        if not (self.max_delay > 0 and math.isfinite(self.max_delay)):
            raise OptionError(f"the widest delay searched must be a positive number of seconds, got {self.max_delay}")

    def for_log(self, name: str) -> tuple[HandsOff, ...]:
        """The windows that belong to the log ``name``."""
        return tuple(w for w in self.hands_off if w.applies_to(name))

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"hands_off": [w.label for w in self.hands_off], "max_delay": self.max_delay}
