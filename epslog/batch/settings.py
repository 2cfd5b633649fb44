"""How ``epslog batch`` runs: one frozen :class:`BatchSettings`, which the workers take whole.

Standard library only: the command line makes it before it loads numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from ..errors import OptionError, did_you_mean
from ..metrics.names import METRICS
from ..observers.methods import DEFAULT_METHOD, get_method
from ..runtime.limits import MAX_JOBS, MAX_LOG_TIMEOUT_S, MIN_LOG_TIMEOUT_S
from ..validation.settings import DEFAULT_TRACE_POINTS, ValidationSettings

if TYPE_CHECKING:
    from ..io.options import ReadOptions
    from ..validation.gates import Gate


#: Metrics compared with a baseline by default: those that move smoothly with the estimates.  bias and
#: lag_s (which may rightly sit near zero with either sign) only when asked, and so convergence_s and
#: in_band, which hang on where the error crosses the tolerance band: a little noise moves them a lot.
DEFAULT_COMPARE = ("rmse", "mae", "max_abs", "nrmse", "nrmse_peak", "r2", "pearson")


#: Default relative worsening of a metric that counts as a regression.
DEFAULT_REGRESSION_TOL = 0.05

#: The default time limit of a log [s]: a floor, for the reader's and the kernels' first use in a worker on a
#: loaded machine, and a share per MB of the file, several times the slowest format's (a CSV's parsing) on a
#: loaded machine, so that only a log whose reader hangs or spins reaches it.
LOG_TIMEOUT_FLOOR = 60.0
LOG_TIMEOUT_PER_MB = 10.0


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
        Checked on each log (:func:`epslog.validation.gates.parse_gate`).
    jobs : int or None
        Worker processes; the number of cores by default (1 runs the logs
        one after the other, in one worker process).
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
    log_timeout : float or None
        The longest a log may take [s] before its worker is stopped and the
        log is an error; ``None`` (the default) derives it from the file's
        size (:meth:`limit_for`), 0 sets none.  Not applied on a cluster.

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
    log_timeout: float | None = None

    def __post_init__(self) -> None:
        get_method(self.method)
        if self.jobs is not None and not (isinstance(self.jobs, int) and 1 <= self.jobs <= MAX_JOBS):
            raise OptionError(f"jobs must be from 1 to {MAX_JOBS}, got {self.jobs}")
        if not (self.regression_tol >= 0 and math.isfinite(self.regression_tol)):
            raise OptionError(f"the regression tolerance must be a non-negative number, got {self.regression_tol}")
        if self.log_timeout is not None and not (isinstance(self.log_timeout, (int, float))
                                                  and not isinstance(self.log_timeout, bool)
                                                  and (self.log_timeout in (0, math.inf)
                                                       or MIN_LOG_TIMEOUT_S <= self.log_timeout <= MAX_LOG_TIMEOUT_S)):
            raise OptionError(f"the log timeout must be from {MIN_LOG_TIMEOUT_S:g} to {MAX_LOG_TIMEOUT_S:g} s "
                              f"(0 for none), got {self.log_timeout!r}")  # fmt: skip
        if not self.trace_points >= 10:
            raise OptionError(f"trace_points must be at least 10, got {self.trace_points}")
        unknown = [m for m in self.compare if m not in METRICS]
        if unknown:
            raise OptionError(f"unknown metric '{unknown[0]}' to compare{did_you_mean(unknown[0], METRICS)} "
                              f"(known: {', '.join(METRICS)})")  # fmt: skip
        from ..validation.gates import check_gate_segments

        object.__setattr__(self, "gates", tuple(self.gates))
        check_gate_segments(self.gates, [s.name for s in self.validation.segments])
        object.__setattr__(self, "compare", tuple(self.compare))
        if self.baseline is not None:
            object.__setattr__(self, "baseline", Path(self.baseline))

    def limit_for(self, path: str | Path) -> float | None:
        """The time limit of the log at ``path`` [s], ``None`` for none.

        :attr:`log_timeout` if set (0: none); otherwise :data:`LOG_TIMEOUT_FLOOR`
        plus :data:`LOG_TIMEOUT_PER_MB` per MB (10^6 bytes) of the file.
        """
        if self.log_timeout is not None:
            return None if self.log_timeout == 0 or math.isinf(self.log_timeout) else float(self.log_timeout)
        try:
            size = Path(path).stat().st_size
        except OSError:  # the reader will say what is wrong with it
            size = 0
        return LOG_TIMEOUT_FLOOR + LOG_TIMEOUT_PER_MB * size / 1e6
