"""The estimate stage: a log file read, the estimator run over it, the estimates written (``epslog estimate``).

The estimators themselves are :mod:`epslog.observers`; this stage is their
use on files (:mod:`.estimate`).  The names below are imported on first use.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {"EstimateResult": "estimate", "estimate_file": "estimate"}

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
