"""epslog: offline analysis of electric power steering testbed logs.

The pipeline, one subpackage a stage::

    io/ (read a log)  ->  align/ (one time base)  ->  observers/ (T_d, omega_t, F)
      ->  references/  ->  metrics/  ->  outputs/ (tables, .rrd, the viewer)

and one subpackage a command above it: estimation/ (``estimate``),
validation/ (``validate``), batch/, tune/, identify/ and sim/ (``simulate``).
Below them all the shared base: the log, the parameters, the plant model,
the quantities, units, errors and atomic files, with runtime/ (signals,
worker processes) and numerics/ (order statistics, fitters).  No module
imports one of a stage above its own (tests/test_codebase.py checks).

The library, from Python::

    import epslog

    log = epslog.read_log("sample_logs/paper.parquet")
    est = epslog.estimate(log)                          # the preset; estimate(log, load_params("mytestbed.toml"))
    result = epslog.validate(log, epslog.load_params(), settings=epslog.ValidationSettings(skip=1.0))
    print(result.format_table())

and one function per command, on files (:mod:`epslog.api`): :func:`estimate_file`,
:func:`validate_file`, :func:`compare_file`, :func:`run_batch`,
:func:`describe_file`, :func:`tune_files`, :func:`simulate_file`,
:func:`identify_files`.  Importing ``epslog`` is cheap: each name is
imported on first use, with the heavy libraries (numpy, pandas, pyarrow,
numba, rerun) behind it.
"""

from __future__ import annotations

from .runtime.lazy import exports
from .version import __version__

#: The public names, by the module that defines them.
_EXPORTS = {
    # a log, its parameters and the estimators
    "read_log": "epslog.io",
    "ReadOptions": "epslog.io",
    "Log": "epslog.log",
    "load_params": "epslog.params",
    "Params": "epslog.params",
    "estimate": "epslog.observers.run",
    "Estimates": "epslog.observers.run",
    "METHODS": "epslog.observers.methods",
    "Method": "epslog.observers.methods",
    # validation against the references
    "validate": "epslog.validation.validate",
    "ValidationResult": "epslog.validation.result",
    "ValidationSettings": "epslog.validation.settings",
    "BatchSettings": "epslog.batch.settings",
    "SearchSettings": "epslog.tune.settings",
    "BoundsSettings": "epslog.references.settings",
    "IdentifySettings": "epslog.identify.settings",
    # simulation
    "simulate": "epslog.sim.run",
    # one function per command, on files (epslog.api)
    "estimate_file": "epslog.estimation.estimate",
    "EstimateResult": "epslog.estimation.estimate",
    "simulate_file": "epslog.sim.files",
    "SimulateResult": "epslog.sim.files",
    "validate_file": "epslog.validation.validate",
    "compare_file": "epslog.validation.compare",
    "MethodComparison": "epslog.validation.compare",
    "run_batch": "epslog.batch.run",
    "BatchResult": "epslog.batch.run",
    "describe_file": "epslog.io.info",
    "LogInfo": "epslog.io.info",
    "tune_files": "epslog.tune.files",
    "TuneReport": "epslog.tune.files",
    "identify_files": "epslog.identify.plant",
    "IdentifyResult": "epslog.identify.plant",
    # errors
    "EpslogError": "epslog.errors",
}
#: Names that the defining module calls otherwise.
_ALIASES = {"validate": "validate_log"}

__all__ = ["__version__", *_EXPORTS]


__getattr__, __dir__ = exports(__name__, _EXPORTS, _ALIASES)
