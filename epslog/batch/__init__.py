"""The batch stage: many logs validated in parallel, gated, compared with a baseline, reported.

:mod:`.settings` (how a batch runs), :mod:`.logs` (files, folders and globs
into logs), :mod:`.run` (the workers and the result), :mod:`.baseline` (the
regressions against an earlier report), :mod:`.reports` (JSON, Markdown,
JUnit, HTML).  The names below are imported on first use.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    "BatchSettings": "settings", "DEFAULT_COMPARE": "settings", "DEFAULT_REGRESSION_TOL": "settings",
    "collect_logs": "logs", "written_by_epslog": "logs",
    "BatchResult": "run", "run_batch": "run", "LogOutcome": "outcome",
    "BaselineComparison": "baseline", "Regression": "baseline", "compare_with_baseline": "baseline",
    "load_baseline": "baseline",
    "REPORT_SUFFIXES": "reports", "write_report": "reports", "write_reports": "reports",
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
