"""``--fail-if`` gates: conditions on validation metrics that fail a CI run.

A gate is ``QUANTITY.METRIC[@SEGMENT] OP NUMBER``, for example
``rack_force.nrmse > 0.05`` or ``driver_torque.rmse@hold >= 0.2``, with
``OP`` one of ``<  <=  >  >=  ==  !=``.  The gate *fails* when its condition
is true for a log.  It also fails when the log has no reference for the
quantity, or the metric is undefined for it (``nan``, e.g. a convergence
time of an estimate that never converged): a gate that cannot be checked
does not pass silently.

Quantities: see :data:`epslog.quantities.QUANTITIES`; metrics: those of
:class:`epslog.metrics.QuantityMetrics`.
"""

from __future__ import annotations

import math
import operator
import re
from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import TYPE_CHECKING

from ..errors import OptionError, did_you_mean
from ..metrics import QuantityMetrics
from ..quantities import BESIDE, QUANTITIES

if TYPE_CHECKING:
    from .result import ValidationResult

_OPS = {
    "<=": operator.le,
    ">=": operator.ge,
    "==": operator.eq,
    "!=": operator.ne,
    "<": operator.lt,
    ">": operator.gt,
}
METRIC_NAMES = tuple(f.name for f in fields(QuantityMetrics))
_GATE = re.compile(
    r"^\s*(?P<quantity>[A-Za-z_]\w*)\s*\.\s*(?P<metric>[A-Za-z_]\w*)"
    r"(?:\s*@\s*(?P<segment>[^\s<>=!]+))?\s*(?P<op><=|>=|==|!=|<|>)\s*(?P<number>\S+)\s*$"
)


class GateError(OptionError):
    """A ``--fail-if`` expression that cannot be parsed (a usage error, exit code 2)."""


@dataclass(frozen=True, kw_only=True)
class Gate:
    """One parsed ``--fail-if`` condition.

    Attributes
    ----------
    text : str
        As written.
    quantity, metric : str
        What it looks at.
    op : str
        The comparison.
    threshold : float
        The number compared with, in the metric's unit.
    segment : str or None
        A segment name (``@hold``), or ``None`` for the evaluation window.
    """

    text: str
    quantity: str
    metric: str
    op: str
    threshold: float
    segment: str | None = None

    @property
    def key(self) -> str:
        """``quantity.metric`` or ``quantity.metric@segment``."""
        return f"{self.quantity}.{self.metric}" + (f"@{self.segment}" if self.segment else "")

    def __str__(self) -> str:
        return f"{self.key} {self.op} {self.threshold:g}"


def parse_gate(text: str) -> Gate:
    """Parse a ``--fail-if`` expression.

    Raises
    ------
    GateError
        A malformed expression, an unknown quantity or metric (with the
        nearest names), or a threshold that is not a number.
    """
    m = _GATE.match(text)
    if not m:
        raise GateError(
            f"cannot parse gate '{text}': expected QUANTITY.METRIC OP NUMBER, e.g. 'rack_force.nrmse > 0.05' "
            f"(OP one of {' '.join(sorted(_OPS, key=len))})"
        )
    quantity, metric = m.group("quantity"), m.group("metric")
    if quantity not in QUANTITIES:
        raise GateError(
            f"gate '{text}': unknown quantity '{quantity}'{did_you_mean(quantity, QUANTITIES)}"
            f" (known: {', '.join(QUANTITIES)})"
        )
    if metric not in METRIC_NAMES:
        raise GateError(
            f"gate '{text}': unknown metric '{metric}'{did_you_mean(metric, METRIC_NAMES)}"
            f" (known: {', '.join(METRIC_NAMES)})"
        )
    raw = m.group("number")
    try:
        threshold = float(raw)
    except ValueError:
        raise GateError(f"gate '{text}': '{raw}' is not a number") from None
    if math.isnan(threshold):
        raise GateError(f"gate '{text}': the threshold is NaN")
    return Gate(text=text.strip(), quantity=quantity, metric=metric, op=m.group("op"), threshold=threshold,
                segment=m.group("segment"))  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class GateResult:
    """A gate evaluated on one log.

    Attributes
    ----------
    gate : Gate
        The gate.
    value : float or None
        The metric's value; ``None`` if it could not be had.
    failed : bool
        ``True`` when the condition holds or could not be checked.
    message : str
        One line for the user: the gate, the value and the verdict.
    """

    gate: Gate
    value: float | None
    failed: bool
    message: str

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"gate": self.gate.text, "key": self.gate.key, "op": self.gate.op, "threshold": self.gate.threshold,
                "value": self.value, "failed": self.failed, "message": self.message}  # fmt: skip


def evaluate_gate(gate: Gate, result: ValidationResult) -> GateResult:
    """Check one gate on one validation result."""
    if gate.segment is not None and gate.segment not in result.segments:
        known = ", ".join(result.segments) or "none"
        why = f"no segment '{gate.segment}'{did_you_mean(gate.segment, result.segments)} (segments: {known})"
        return GateResult(gate=gate, value=None, failed=True, message=f"{gate.text}: cannot check, {why}")
    table = result.quantities if gate.segment is None else result.segments[gate.segment].quantities
    if gate.quantity not in table:
        why = result.missing.get(gate.quantity)
        if why is None:
            why = (f"the log has no ground truth of {BESIDE[gate.quantity]} to report it beside"
                   if gate.quantity in BESIDE else "no reference")  # fmt: skip
        return GateResult(gate=gate, value=None, failed=True, message=f"{gate.text}: cannot check, {why}")
    value = table[gate.quantity].value(gate.metric)
    if value is None:
        why = "never converged" if gate.metric == "convergence_s" else "undefined for this log"
        return GateResult(gate=gate, value=None, failed=True, message=f"{gate.text}: cannot check, {gate.key} is {why}")
    value = float(value)
    failed = bool(_OPS[gate.op](value, gate.threshold))
    verdict = "FAILED" if failed else "ok"
    return GateResult(gate=gate, value=value, failed=failed, message=f"{gate.text}: {gate.key} = {value:.6g}, {verdict}")


def check_gate_segments(gates: Sequence[Gate], segments: Sequence[str]) -> None:
    """Raise :class:`GateError` for a gate on a segment not among ``segments`` (their names).

    Found before any log is read: such a gate could never be checked, and
    would fail on every log after all the work.
    """
    for g in gates:
        if g.segment is not None and g.segment not in segments:
            known = ", ".join(repr(s) for s in segments) or "none; give one with --segment"
            raise GateError(f"gate '{g.text}': no segment '{g.segment}'{did_you_mean(g.segment, segments)} "
                            f"(segments: {known})")


def evaluate_gates(gates: Sequence[Gate], result: ValidationResult) -> list[GateResult]:
    """Check every gate on one validation result, in order."""
    return [evaluate_gate(g, result) for g in gates]
