"""epslog: offline analysis of electric power steering testbed logs.

The pipeline, one subpackage a stage::

    io/ (read a log)  ->  align/ (one time base)  ->  observers/ (T_d, omega_t, F)
      ->  references/  ->  metrics/  ->  outputs/ (tables, reports, .rrd)

and sim/ to simulate scenarios with known ground truth.

The library, from Python::

    import epslog

    log = epslog.read_log("sample_logs/paper.parquet")
    params = epslog.load_params()                      # or load_params("mytestbed.toml")
    est = epslog.estimate(log, params, method="implicit")
    result = epslog.validate(log, params, settings=epslog.ValidationSettings(skip=1.0))
    print(result.format_table())

and one function per command, on files: :func:`estimate_file`,
:func:`validate_file`, :func:`run_batch`, :func:`describe_file`,
:func:`tune_files`, :func:`simulate_file`, :func:`identify_files`.  Importing ``epslog`` is cheap:
each name is imported on first use, with the heavy libraries (numpy,
pandas, pyarrow, numba, rerun) behind it.
"""

from __future__ import annotations

from .lazy import exports

__version__ = "0.1.0"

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
    "validate": "epslog.validation",
    "ValidationResult": "epslog.validation",
    "ValidationSettings": "epslog.settings",
    "BatchSettings": "epslog.settings",
    "SearchSettings": "epslog.settings",
    "BoundsSettings": "epslog.settings",
    # simulation
    "simulate": "epslog.sim",
    # one function per command, on files
    "estimate_file": "epslog.api",
    "EstimateResult": "epslog.api",
    "simulate_file": "epslog.api",
    "SimulateResult": "epslog.api",
    "validate_file": "epslog.validation",
    "run_batch": "epslog.batch",
    "BatchResult": "epslog.batch",
    "describe_file": "epslog.io.info",
    "LogInfo": "epslog.io.info",
    "tune_files": "epslog.tune",
    "TuneReport": "epslog.tune",
    "identify_files": "epslog.identify",
    "IdentifyResult": "epslog.identify",
    "IdentifySettings": "epslog.settings",
    # errors
    "EpslogError": "epslog.errors",
}
#: Names that the defining module calls otherwise.
_ALIASES = {"validate": "validate_log"}

__all__ = ["__version__", *_EXPORTS]


__getattr__, __dir__ = exports(__name__, _EXPORTS, _ALIASES)
