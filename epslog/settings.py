"""The settings of a validation, a batch and a tuning run: frozen, keyword-only, one name per concept.

The command line builds them from its options and hands them to the
library, which hands them on, whole, to the batch's workers; the JSON
reports write them under the same names (``settings`` of a validation
result).  Each checks its values when it is made, so that a bad value is one
clear error before any log is read.  The reading options are
:class:`epslog.io.ReadOptions`.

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
=================  ===================  =========================================
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from .errors import OptionError, did_you_mean
from .metrics.names import DEFAULT_MAX_LAG, METRICS
from .observers.methods import DEFAULT_METHOD, get_method
from .quantities import BESIDE, QUANTITIES

if TYPE_CHECKING:
    from .gates import Gate
    from .io.options import ReadOptions

#: Default start-up transient skipped before the evaluation window [s].
DEFAULT_SKIP = 1.0
#: Default half-width of the tolerance band, as a share of max |reference|.
DEFAULT_BAND = 0.05
#: Default length of the Savitzky-Golay window behind T_d_ref [s] (41 samples at 1 kHz).
DEFAULT_DERIV_WINDOW = 0.04
#: Default degree of its polynomial.
DEFAULT_DERIV_ORDER = 3
#: Metrics compared with a baseline by default: those that move smoothly with the estimates.  bias and
#: lag_s (which may rightly sit near zero with either sign) only when asked, and so convergence_s and
#: in_band, which hang on where the error crosses the tolerance band: a little noise moves them a lot.
DEFAULT_COMPARE = ("rmse", "mae", "max_abs", "nrmse", "nrmse_peak", "r2", "pearson")
#: Default relative worsening of a metric that counts as a regression.
DEFAULT_REGRESSION_TOL = 0.05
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

    def __post_init__(self) -> None:
        if not (isinstance(self.skip, (int, float)) and math.isfinite(self.skip) and self.skip >= 0):
            raise OptionError(f"skip must be a non-negative number of seconds, got {self.skip}")
        if not (isinstance(self.band, (int, float)) and self.band > 0 and math.isfinite(self.band)):
            raise OptionError(f"the band fraction must be positive, got {self.band}")
        if not (self.deriv_window > 0 and math.isfinite(self.deriv_window)):
            raise OptionError(f"the derivative window must be a positive number of seconds, got {self.deriv_window}")
        if not (isinstance(self.deriv_order, int) and self.deriv_order >= 1):
            raise OptionError(f"the derivative order must be a whole number of at least 1, got {self.deriv_order}")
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
        }


@dataclass(frozen=True, kw_only=True)
class BatchSettings:
    """How :func:`epslog.batch.run_batch` validates its logs and compares them with a baseline.

    Attributes
    ----------
    method : str
        The estimator (:data:`epslog.observers.methods.METHODS`).
    validation : ValidationSettings
        How each log is validated.
    read : ReadOptions or None
        How each log is read (:class:`epslog.io.ReadOptions`).
    gates : tuple of Gate
        Checked on each log (:func:`epslog.gates.parse_gate`).
    jobs : int or None
        Worker processes; the number of cores by default; 1 runs in this process.
    baseline : Path or None
        An earlier JSON report (``batch``, or ``validate --json``) to compare with.
    regression_tol : float
        Relative worsening of a metric against the baseline that counts as a
        regression [-].
    compare : tuple of str
        The metrics compared with the baseline.
    trace_points : int
        Samples kept per trace for the reports' plots.
    cluster : str or None
        Address of a Dask distributed scheduler (``tcp://host:8786``) to run
        the logs on instead of local processes.
    cluster_timeout : float
        How long to try to reach the scheduler [s].

    Raises
    ------
    OptionError
        A value out of range, an unknown metric to compare, a gate on a
        segment that ``validation`` does not have.
    """

    method: str = DEFAULT_METHOD
    validation: ValidationSettings = field(default_factory=ValidationSettings)
    read: ReadOptions | None = None
    gates: tuple[Gate, ...] = ()
    jobs: int | None = None
    baseline: Path | None = None
    regression_tol: float = DEFAULT_REGRESSION_TOL
    compare: tuple[str, ...] = DEFAULT_COMPARE
    trace_points: int = DEFAULT_TRACE_POINTS
    cluster: str | None = None
    cluster_timeout: float = 10.0

    def __post_init__(self) -> None:
        get_method(self.method)
        if self.jobs is not None and not (isinstance(self.jobs, int) and self.jobs >= 1):
            raise OptionError(f"jobs must be at least 1, got {self.jobs}")
        if not (self.regression_tol >= 0 and math.isfinite(self.regression_tol)):
            raise OptionError(f"the regression tolerance must be a non-negative number, got {self.regression_tol}")
        if not self.trace_points >= 10:
            raise OptionError(f"trace_points must be at least 10, got {self.trace_points}")
        unknown = [m for m in self.compare if m not in METRICS]
        if unknown:
            raise OptionError(f"unknown metric '{unknown[0]}' to compare{did_you_mean(unknown[0], METRICS)} "
                              f"(known: {', '.join(METRICS)})")  # fmt: skip
        from .gates import check_gate_segments

        object.__setattr__(self, "gates", tuple(self.gates))
        check_gate_segments(self.gates, [s.name for s in self.validation.segments])
        object.__setattr__(self, "compare", tuple(self.compare))
        if self.baseline is not None:
            object.__setattr__(self, "baseline", Path(self.baseline))


@dataclass(frozen=True, kw_only=True)
class BoundsSettings:
    """How ``tune --bounds`` measures the bounds L1 and L2 (:func:`epslog.tune.estimate_bounds`).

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
        if not self.margin >= 1.0:
            raise OptionError(f"the margin must be at least 1, got {self.margin}")
        if not 0 < self.percentile <= 100:
            raise OptionError(f"the percentile must be in (0, 100], got {self.percentile}")
        if not self.window > 0:
            raise OptionError(f"the derivative window must be positive, got {self.window}")


@dataclass(frozen=True, kw_only=True)
class SearchSettings:
    """How ``tune --search`` searches (:func:`epslog.tune.search`).

    Attributes
    ----------
    vary : tuple of str or None
        Keys of the method's tuning table to vary (:attr:`Method.tunable`);
        ``None`` for the method's default (:attr:`Method.default_vary`).
    budget : int
        Most objective evaluations, the start included.
    time_limit : float or None
        Stop starting new rounds after this many seconds.
    holdout : float
        Share of each log's evaluation window held out, in [0, 0.5] (every
        k-th block of 2 s, k = round(1/holdout)); ignored with held-out logs.
    skip : float
        Start-up transient left out of every window [s].
    population : int
        Candidates per round of the evolution strategy (lambda): with
        ``seed``, what decides the result.
    jobs : int
        How many of a round's candidates are evaluated at once (processes);
        it changes the wall time, never the result.
    seed : int
        Seed of the ``numpy.random.Generator`` behind the perturbations.
    sigma : float
        Initial step, a standard deviation of the log of each parameter.
    below_bounds : bool
        After ``tune --bounds``, let ``L1`` and ``L2`` go below the measured
        bounds (by default they are kept at or above them).
    """

    vary: tuple[str, ...] | None = None
    budget: int = 64
    time_limit: float | None = None
    holdout: float = 0.3
    skip: float = DEFAULT_SKIP
    population: int = 4
    jobs: int = 1
    seed: int = 0
    sigma: float = 0.5
    below_bounds: bool = False

    def __post_init__(self) -> None:
        if self.vary is not None:
            object.__setattr__(self, "vary", tuple(self.vary))
            if not self.vary:
                raise OptionError("nothing to tune: --vary is empty")
        if not (isinstance(self.budget, int) and self.budget >= 1):
            raise OptionError(f"the budget must be at least 1 evaluation, got {self.budget}")
        if not 0 <= self.holdout <= 0.5:
            raise OptionError(f"the held-out share must be between 0 and 0.5, got {self.holdout}")
        if self.time_limit is not None and not self.time_limit > 0:
            raise OptionError(f"the time limit must be positive, got {self.time_limit}")
        if not (isinstance(self.jobs, int) and self.jobs >= 1):
            raise OptionError(f"jobs must be at least 1, got {self.jobs}")
        if not (isinstance(self.population, int) and self.population >= 1):
            raise OptionError(f"the population must be at least 1 candidate a round, got {self.population}")
        if not (math.isfinite(self.skip) and self.skip >= 0):
            raise OptionError(f"skip must be a non-negative number of seconds, got {self.skip}")
        if not self.sigma > 0:
            raise OptionError(f"the initial step must be positive, got {self.sigma}")

    def keys_for(self, method: str) -> tuple[str, ...]:
        """The keys varied for ``method``: ``vary``, checked against what it may vary, or its default.

        Raises
        ------
        OptionError
            A key the method does not read, or a method with nothing to vary.
        """
        entry = get_method(method)
        if not entry.tunable:
            raise OptionError(f"method '{entry.name}' has no parameter that tune --search can vary")
        keys = self.vary if self.vary is not None else entry.default_vary
        for k in keys:
            if k not in entry.tunable:
                raise OptionError(
                    f"cannot tune '{k}'{did_you_mean(k, entry.tunable)} (method '{entry.name}' varies keys of "
                    f"[{entry.tune_table}]: {', '.join(entry.tunable)})"
                )
        return tuple(keys)


#: Largest relative standard error of an identified parameter; above it the start value is kept.
DEFAULT_MAX_REL_SE = 0.05
#: Largest condition number of an equation's (column-scaled) regressors; above it the equation is refused.
DEFAULT_MAX_CONDITION = 1e6
#: The plant keys ``epslog identify`` fits, and so may hold with ``--fix``.
IDENTIFIABLE = ("k_s", "r_m", "J_t", "d_m", "r_t", "F_c", "J_s", "d_s")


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


def parse_fix(text: str) -> tuple[str, float]:
    """``KEY=VALUE`` of ``--fix`` into a pair; the key one of :data:`IDENTIFIABLE`.

    Raises
    ------
    OptionError
        Not ``KEY=VALUE``, an unknown key (with the nearest names), or a value
        that is not a finite number (``F_c`` may be 0, the others must be positive).
    """
    key, sep, value = text.partition("=")
    key = key.strip()
    if not sep:
        raise OptionError(f"--fix '{text}': expected KEY=VALUE, e.g. r_m=18")
    if key not in IDENTIFIABLE:
        raise OptionError(f"--fix: unknown key '{key}'{did_you_mean(key, IDENTIFIABLE)} "
                          f"(identify fits {', '.join(IDENTIFIABLE)})")  # fmt: skip
    try:
        number = float(value)
    except ValueError:
        raise OptionError(f"--fix {key}: '{value}' is not a number") from None
    if not math.isfinite(number) or number < 0 or (number == 0 and key != "F_c"):
        raise OptionError(f"--fix {key}: must be a positive finite number, got {value}")
    return key, number


@dataclass(frozen=True, kw_only=True)
class IdentifySettings:
    """How ``epslog identify`` fits the plant.

    Attributes
    ----------
    hands_off : tuple of HandsOff
        Release-test windows, where eq. (1a) holds with ``T_d = 0``.
    fix : mapping of str to float
        Plant keys held at a known value (``--fix r_m=18``).
    deriv_window : float
        Savitzky-Golay window of every derivative and every smoothed regressor [s].
    deriv_order : int
        Its polynomial degree.
    friction : bool
        Fit the rack's Coulomb friction ``F_c`` in eq. (1b).
    max_rel_se : float
        Largest relative standard error of an identified value; above it the
        start value is kept, with a warning.
    max_condition : float
        Largest condition number of an equation's scaled regressors; above
        it the equation is not fitted (its parameters cannot be separated).
    """

    hands_off: tuple[HandsOff, ...] = ()
    fix: Mapping[str, float] = field(default_factory=dict)
    deriv_window: float = DEFAULT_DERIV_WINDOW
    deriv_order: int = DEFAULT_DERIV_ORDER
    friction: bool = True
    max_rel_se: float = DEFAULT_MAX_REL_SE
    max_condition: float = DEFAULT_MAX_CONDITION

    def __post_init__(self) -> None:
        for key in self.fix:
            if key not in IDENTIFIABLE:
                raise OptionError(f"--fix: unknown key '{key}'{did_you_mean(key, IDENTIFIABLE)}")
        if not (self.deriv_window > 0 and math.isfinite(self.deriv_window)):
            raise OptionError(f"the derivative window must be a positive number of seconds, got {self.deriv_window}")
        if self.deriv_order < 1:
            raise OptionError(f"the derivative's polynomial degree must be at least 1, got {self.deriv_order}")
        if not self.max_rel_se > 0:
            raise OptionError(f"the largest relative standard error must be positive, got {self.max_rel_se}")
