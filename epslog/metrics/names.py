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
    "convergence_s": "time after which |error| stays inside the band [s]",
    "in_band": "share of samples with |error| <= band [-]",
}

#: Metrics for which a larger value is better (the rest: smaller is better).
HIGHER_IS_BETTER = frozenset({"r2", "pearson", "in_band"})

#: Default half-width of the cross-correlation search of ``lag_s`` [s].
DEFAULT_MAX_LAG = 0.5
