"""The metrics' names and conventions, without numpy: what settings, gates and reports need to know of them."""

from __future__ import annotations

#: Metric names, in output order, and what a user reads from them.
METRICS: dict[str, str] = {
    "rmse": "root-mean-square error [unit]",
    "mae": "mean absolute error [unit]",
    "max_abs": "maximum absolute error [unit]",
    "bias": "mean error, estimate - reference [unit]",
    "nrmse": "RMSE / peak-to-peak range of the reference [-]",
    "nrmse_peak": "RMSE / max |reference| [-]",
    "r2": "coefficient of determination R^2 [-]",
    "pearson": "Pearson correlation [-]",
    "lag_s": "lag by cross-correlation [s], positive: the estimate lags behind",
    "gain": "slope of the least-squares line estimate = gain * reference + offset [-]",
    "offset": "intercept of that line [unit]",
    "convergence_s": "time until |error| first stays inside the band for CONVERGENCE_HOLD_S (1 s) [s]; "
                     "undefined if it never does",
    "in_band": "share of samples with |error| <= band [-]",
}

#: Metrics for which a larger value is better (the rest: smaller is better).
HIGHER_IS_BETTER = frozenset({"r2", "pearson", "in_band"})

#: How long the error must stay inside the band for ``convergence_s`` to count it as converged [s].
CONVERGENCE_HOLD_S = 1.0

#: Default start-up transient left out before the evaluation window of the metrics (``--skip``) [s].
DEFAULT_SKIP = 1.0

#: Default half-width of the cross-correlation search of ``lag_s`` [s].
DEFAULT_MAX_LAG = 0.5
