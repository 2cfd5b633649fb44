"""The estimators: the paper's three super-twisting observers (gains, compiled kernels) and the Kalman methods.

:mod:`.methods` declares every method; :mod:`.run` runs one over a log.
The names below are imported on first use, so that importing
:mod:`epslog.observers.methods` (which the command line does to build its
options) loads no numpy.
"""

from __future__ import annotations

import importlib

_EXPORTS = {
    "DEFAULT_METHOD": "methods", "METHODS": "methods", "Method": "methods", "get_method": "methods",
    "Estimates": "run", "estimate": "run", "iter_estimate": "run", "iter_observers": "run", "run_observers": "run",
    "Gains": "gains", "observer_gains": "gains",
}  # fmt: skip

__all__ = sorted(_EXPORTS)


def __getattr__(name: str):
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted([*globals(), *_EXPORTS])
