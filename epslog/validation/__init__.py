"""The validate stage: the estimates against a log's references, as ``epslog validate`` computes them.

:mod:`.settings` (how a log is validated), :mod:`.validate` (the run, on a
log in memory or on a file), :mod:`.blocks` (a log given block by block, in
memory that does not grow with its length), :mod:`.result` (what was
found, as tables, JSON and Markdown), :mod:`.gates` (``--fail-if``) and
:mod:`.compare` (every method side by side).  The names below are imported
on first use, so that the settings and gates load no numpy.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    **{name: "settings" for name in ("DEFAULT_BAND", "DEFAULT_SKIP", "DEFAULT_TRACE_POINTS", "Segment",
                                     "ValidationSettings", "parse_segment", "parse_tolerance")},
    **{name: "gates" for name in ("Gate", "GateError", "GateResult", "check_gate_segments", "evaluate_gate",
                                  "evaluate_gates", "parse_gate")},
    **{name: "result" for name in ("ReconstructionCheck", "SegmentResult", "Trace", "ValidationResult",
                                   "metrics_markdown")},
    **{name: "validate" for name in ("validate_file", "validate_log")},
    **{name: "compare" for name in ("MethodComparison", "compare_file", "compare_methods")},
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
