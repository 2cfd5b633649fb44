"""How a log is validated: one frozen, keyword-only :class:`ValidationSettings`, and its segments.

The command line builds it from its options and hands it to the library,
which hands it on, whole, to the batch's workers; the JSON reports write it
under the same names (``settings`` of a validation result).  It checks its
values when it is made, so that a bad value is one clear error before any
log is read.  The reading options are :class:`epslog.io.ReadOptions`; each
command's other settings live beside its code (``epslog.batch.settings``,
``epslog.tune.settings``, ``epslog.identify.settings``).

Standard library only: the command line makes them before it loads numpy.

=================  ===================  =========================================
option             field                meaning
=================  ===================  =========================================
``--skip``         ``skip``             start-up transient left out [s]
``--segment``      ``segments``         extra spans of the log's time [s]
``--tolerance``    ``tolerances``       band half-width per quantity [SI unit]
``--band``         ``band``             default band, share of max abs reference
``--deriv-window`` ``deriv_window``     Savitzky-Golay window of T_d_ref [s]
``--deriv-order``  ``deriv_order``      its polynomial degree
``--hands-off``    ``sensors``          windows of the torque sensor's offset
=================  ===================  =========================================
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field

from ..errors import OptionError, did_you_mean
from ..metrics.names import DEFAULT_MAX_LAG, DEFAULT_SKIP
from ..quantities import BESIDE, QUANTITIES
from ..references.settings import DEFAULT_DERIV_ORDER, DEFAULT_DERIV_WINDOW, SensorSettings
from ..runtime.limits import MAX_DERIV_ORDER, MAX_DERIV_WINDOW_S

#: Default half-width of the tolerance band, as a share of max |reference|.
DEFAULT_BAND = 0.05
#: Samples kept per trace for the reports' plots.
DEFAULT_TRACE_POINTS = 1000


@dataclass(frozen=True, kw_only=True)
class Segment:
    """A named span of the log's time axis to compute the metrics on.

    Attributes
    ----------
    name : str
        How it is reported (``"11:14"`` unless named ``hold=11:14``).
    start, end : float
        Times [s] in the log's time column, inclusive; ``-inf`` / ``inf`` for
        an open end.
    """

    name: str
    start: float
    end: float

    def to_dict(self) -> dict:
        """JSON-ready form (an open end is ``None``)."""
        return {"name": self.name, "start": _finite(self.start), "end": _finite(self.end)}


_SEGMENT = re.compile(r"^\s*(?:(?P<name>[A-Za-z_][\w.-]*)\s*=\s*)?(?P<start>[^:=]*):(?P<end>[^:=]*)$")


def parse_segment(text: str) -> Segment:
    """Parse ``START:END`` or ``NAME=START:END`` (seconds; an empty end is open).

    Raises
    ------
    OptionError
        Not of that form, a bound is not a number, or ``END <= START``.
    """
    m = _SEGMENT.match(text)
    if not m:
        raise OptionError(f"segment '{text}' is not START:END or NAME=START:END (seconds, e.g. 11:14)")
    bounds = []
    for key, default in (("start", -math.inf), ("end", math.inf)):
        raw = m.group(key).strip()
        if not raw:
            bounds.append(default)
            continue
        try:
            value = float(raw)
        except ValueError:
            raise OptionError(f"segment '{text}': {key} '{raw}' is not a number of seconds") from None
        if math.isnan(value):
            raise OptionError(f"segment '{text}': {key} is NaN")
        bounds.append(value)
    start, end = bounds
    if not end > start:
        raise OptionError(f"segment '{text}': the end must come after the start")
    return Segment(name=m.group("name") or text.strip(), start=start, end=end)


def parse_tolerance(text: str) -> tuple[str, float]:
    """Parse ``QUANTITY=VALUE`` (the band's half-width in the quantity's SI unit).

    Raises
    ------
    OptionError
        Not of that form, an unknown quantity, or a value that is not positive.
    """
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep:
        raise OptionError(f"tolerance '{text}' is not QUANTITY=VALUE (e.g. rack_force=50)")
    try:
        value = float(raw)
    except ValueError:
        _check_quantity(name, f"tolerance '{text}'")
        raise OptionError(f"tolerance '{text}': '{raw.strip()}' is not a number") from None
    _check_quantity(name, f"tolerance '{text}'")
    _check_band(value, f"tolerance '{text}'")
    return name, value


def _check_quantity(name: str, where: str) -> None:
    if name not in QUANTITIES:
        raise OptionError(f"{where}: unknown quantity '{name}'{did_you_mean(name, QUANTITIES)}"
                          f" (known: {', '.join(QUANTITIES)})")  # fmt: skip


def _check_band(value: float, where: str) -> None:
    if not (isinstance(value, (int, float)) and value > 0 and math.isfinite(value)):
        raise OptionError(f"{where}: the band must be positive and finite")


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


@dataclass(frozen=True, kw_only=True)
class ValidationSettings:
    """How a log is validated (:func:`epslog.validation.validate_log`).

    Attributes
    ----------
    skip : float
        Start-up transient [s] left out of the evaluation window, which runs
        from ``skip`` seconds after the first sample to the last.
    segments : tuple of Segment
        Extra spans to compute the metrics on; strings (``"11:14"``,
        ``"hold=11:14"``) are parsed.
    tolerances : tuple of (str, float)
        Band half-width per quantity [its SI unit] of ``in_band`` and
        ``convergence_s``; a mapping is accepted.  A quantity reported beside
        ground truth (``rack_force_sensor``) takes the band of its estimated
        quantity unless given its own.
    band : float
        The band of the other quantities, as a share of the reference's
        largest magnitude over the window [-].
    deriv_window : float
        Window of the zero-phase Savitzky-Golay filter behind ``T_d_ref`` of
        eq. (1a) [s].
    deriv_order : int
        Degree of its polynomial.
    max_lag : float
        Half-width of the lag search of ``lag_s`` [s].
    sensors : SensorSettings
        The hands-off windows where the torque sensor's offset is measured,
        and the widest delay searched (:mod:`epslog.references.sensors`).

    Raises
    ------
    OptionError
        A value out of range, an unknown quantity, a segment name given twice.
    """

    skip: float = DEFAULT_SKIP
    segments: tuple[Segment, ...] = ()
    tolerances: tuple[tuple[str, float], ...] = ()
    band: float = DEFAULT_BAND
    deriv_window: float = DEFAULT_DERIV_WINDOW
    deriv_order: int = DEFAULT_DERIV_ORDER
    max_lag: float = DEFAULT_MAX_LAG
    sensors: SensorSettings = field(default_factory=SensorSettings)

    def __post_init__(self) -> None:
        if not isinstance(self.sensors, SensorSettings):
            raise OptionError(f"sensors must be a SensorSettings, got {type(self.sensors).__name__}")
        if not (isinstance(self.skip, (int, float)) and math.isfinite(self.skip) and self.skip >= 0):
            raise OptionError(f"skip must be a non-negative number of seconds, got {self.skip}")
        if not (isinstance(self.band, (int, float)) and self.band > 0 and math.isfinite(self.band)):
            raise OptionError(f"the band fraction must be positive, got {self.band}")
        if not (0 < self.deriv_window <= MAX_DERIV_WINDOW_S):
            raise OptionError(f"the derivative window must be a positive number of seconds up to "
                              f"{MAX_DERIV_WINDOW_S:g}, got {self.deriv_window}")  # fmt: skip
        if not (isinstance(self.deriv_order, int) and 1 <= self.deriv_order <= MAX_DERIV_ORDER):
            raise OptionError(f"the derivative order must be a whole number from 1 to {MAX_DERIV_ORDER}, "
                              f"got {self.deriv_order}")  # fmt: skip
        if not (self.max_lag > 0 and math.isfinite(self.max_lag)):
            raise OptionError(f"the lag search must be a positive number of seconds, got {self.max_lag}")
        segs = tuple(parse_segment(s) if isinstance(s, str) else s for s in self.segments)
        names = [s.name for s in segs]
        dup = sorted({n for n in names if names.count(n) > 1})
        if dup:
            raise OptionError(f"segment name '{dup[0]}' is given twice")
        pairs = self.tolerances.items() if isinstance(self.tolerances, Mapping) else self.tolerances
        tolerances = {}
        for q, value in pairs:
            _check_quantity(q, "the tolerances")
            _check_band(value, f"the tolerance of {q}")
            tolerances[q] = float(value)
        object.__setattr__(self, "skip", float(self.skip))
        object.__setattr__(self, "segments", segs)
        object.__setattr__(self, "tolerances", tuple(sorted(tolerances.items())))

    def tolerance(self, quantity: str) -> float | None:
        """The band given for ``quantity`` (or for the estimate it is reported beside), ``None`` if none."""
        given = dict(self.tolerances)
        if quantity in given:
            return given[quantity]
        return given.get(BESIDE[quantity]) if quantity in BESIDE else None

    def to_dict(self) -> dict:
        """JSON-ready form, under the field names."""
        return {
            "skip": self.skip,
            "segments": [s.to_dict() for s in self.segments],
            "tolerances": dict(self.tolerances),
            "band": self.band,
            "deriv_window": self.deriv_window,
            "deriv_order": self.deriv_order,
            "max_lag": self.max_lag,
            "sensors": self.sensors.to_dict(),
        }


