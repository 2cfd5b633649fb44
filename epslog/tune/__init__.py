"""The tune stage: the observer parameters chosen from logs (``epslog tune``).

:mod:`.settings` (how the search runs), :mod:`.search` (the evolution
strategy over a method's free parameters, scored on held-out data),
:mod:`.files` (the command on log files: bounds, search or both).  The
bounds themselves are measured by :mod:`epslog.references.bounds`.  The
names below are imported on first use.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    "SearchSettings": "settings", "TuneResult": "run", "search": "run", "evaluate": "run",
    "TuneReport": "files", "tune_files": "files",
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
