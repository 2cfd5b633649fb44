"""What happened to one log of a batch: :class:`LogOutcome`.

Used by the run, the search for logs (an argument that names none is an
error outcome) and the comparison with a baseline.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from ..errors import EXIT_INPUT, EpslogError

if TYPE_CHECKING:
    from ..validation.gates import GateResult
    from ..validation.result import ValidationResult


@dataclass(kw_only=True, eq=False)
class LogOutcome:
    """What happened to one log of a batch.

    Attributes
    ----------
    path : str
        The log, as found.
    status : {'passed', 'failed', 'error'}
        ``failed``: a gate failed; ``error``: the log could not be processed.
    exit_code : int
        0, 1 (a gate failed) or the error's code (3 for bad input).
    result : ValidationResult or None
        The validation (traces decimated for plots); ``None`` on error.
    gates : list of GateResult
        The gates checked, in order.
    error : str or None
        The error message, on error.
    seconds : float
        Wall time spent on the log [s].
    warnings : list of str
        Warnings raised while reading or validating the log (for example
        from the reader), one line each.
    """

    path: str
    status: str
    exit_code: int
    result: ValidationResult | None = None
    gates: list[GateResult] = field(default_factory=list)
    error: str | None = None
    seconds: float = 0.0
    warnings: list[str] = field(default_factory=list)

    @property
    def failed_gates(self) -> list[GateResult]:
        """The gates that failed."""
        return [g for g in self.gates if g.failed]

    def to_dict(self) -> dict:
        """JSON-ready form (the validation in :meth:`ValidationResult.to_dict` form)."""
        return {
            "log": self.path,
            "status": self.status,
            "exit_code": self.exit_code,
            "error": self.error,
            "seconds": round(self.seconds, 6),
            "warnings": list(self.warnings),
            "gates": [g.to_dict() for g in self.gates],
            "result": None if self.result is None else self.result.to_dict(),
        }


def error_outcome(path: str, exc: BaseException, seconds: float = 0.0) -> LogOutcome:
    if isinstance(exc, EpslogError):
        return LogOutcome(path=path, status="error", exit_code=exc.exit_code, error=str(exc), seconds=seconds)
    return LogOutcome(path=path, status="error", exit_code=EXIT_INPUT, seconds=seconds,
                      error=f"{path}: internal error: {type(exc).__name__}: {exc}")  # fmt: skip
