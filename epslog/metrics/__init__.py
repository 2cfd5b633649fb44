"""Error metrics of estimates against references: the metrics step of the pipeline.

Pure numpy; see :mod:`epslog.metrics.core` for the definitions and sign
conventions (``lag_s`` positive when the estimate lags behind the reference;
``convergence_s`` the time after which the error stays inside the band), and
:mod:`epslog.metrics.sums` for :class:`ErrorSums`, the mergeable sums each
metric is a formula of.
"""

from .core import (
    DEFAULT_MAX_LAG_S,
    HIGHER_IS_BETTER,
    METRICS,
    LagGrid,
    QuantityMetrics,
    bias,
    compute_metrics,
    convergence_time,
    cross_correlation,
    in_band,
    lag,
    lag_grid,
    lagged_pearson,
    mae,
    max_abs_error,
    nrmse,
    nrmse_peak,
    pearson,
    r2,
    rmse,
)
from .sums import ErrorSums

__all__ = [
    "DEFAULT_MAX_LAG_S",
    "ErrorSums",
    "HIGHER_IS_BETTER",
    "METRICS",
    "LagGrid",
    "QuantityMetrics",
    "bias",
    "compute_metrics",
    "convergence_time",
    "cross_correlation",
    "in_band",
    "lag",
    "lag_grid",
    "lagged_pearson",
    "mae",
    "max_abs_error",
    "nrmse",
    "nrmse_peak",
    "pearson",
    "r2",
    "rmse",
]
