"""The library face of the commands: one function per command, on files, each returning a result object.

=====================  ======================  ===============================================
function               result                  command
=====================  ======================  ===============================================
:func:`estimate_file`  :class:`EstimateResult`  ``epslog estimate``, ``epslog view``
:func:`validate_file`  :class:`ValidationResult` ``epslog validate``
:func:`compare_file`   :class:`MethodComparison` ``epslog validate --method all``
:func:`run_batch`      :class:`BatchResult`     ``epslog batch``
:func:`describe_file`  :class:`LogInfo`         ``epslog info``
:func:`tune_files`     :class:`TuneReport`      ``epslog tune``
:func:`identify_files` :class:`IdentifyResult`  ``epslog identify``
:func:`simulate_file`  :class:`SimulateResult`  ``epslog simulate``
=====================  ======================  ===============================================

Each takes paths and keyword-only options (the frozen settings objects of
its stage: :class:`~epslog.validation.settings.ValidationSettings`,
:class:`~epslog.batch.settings.BatchSettings`, ...) and lives in its stage's
package; this module hands them on, as ``xarray.backends.api`` does, and
imports each on first use.
"""

from __future__ import annotations

from .runtime.lazy import exports

#: Each function and result type, by the module that defines it.
_EXPORTS = {
    "estimate_file": "epslog.estimation.estimate", "EstimateResult": "epslog.estimation.estimate",
    "validate_file": "epslog.validation.validate", "ValidationResult": "epslog.validation.result",
    "compare_file": "epslog.validation.compare", "MethodComparison": "epslog.validation.compare",
    "run_batch": "epslog.batch.run", "BatchResult": "epslog.batch.run",
    "describe_file": "epslog.io.info", "LogInfo": "epslog.io.info",
    "tune_files": "epslog.tune.files", "TuneReport": "epslog.tune.files",
    "identify_files": "epslog.identify.plant", "IdentifyResult": "epslog.identify.plant",
    "simulate_file": "epslog.sim.files", "SimulateResult": "epslog.sim.files",
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, _EXPORTS)
