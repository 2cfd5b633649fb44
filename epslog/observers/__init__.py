"""The estimators: the paper's three super-twisting observers (gains, compiled kernels) and the Kalman methods.

:mod:`.methods` declares every method; :mod:`.run` runs one over a log, whole
or block by block through the stream its entry opens (:mod:`.streams`);
:mod:`.estimates` is what every method returns.
The names below are imported on first use, so that importing
:mod:`epslog.observers.methods` (which the command line does to build its
options) loads no numpy.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    "DEFAULT_METHOD": "methods", "METHODS": "methods", "Method": "methods", "get_method": "methods",
    "Estimates": "estimates", "without_friction": "estimates",
    "estimate": "run", "iter_estimate": "run", "iter_observers": "run", "run_observers": "run",
    "BlockAccess": "streams", "EstimatorStream": "streams", "NotStreamable": "streams",
    "Gains": "gains", "observer_gains": "gains",
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
