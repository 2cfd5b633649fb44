"""Error metrics of estimates against references: the metrics step of the pipeline.

Pure numpy; see :mod:`epslog.metrics.core` for the definitions and sign
conventions (``lag_s`` positive when the estimate lags behind the reference;
``convergence_s`` the time after which the error stays inside the band), and
:mod:`epslog.metrics.sums` for :class:`ErrorSums`, the mergeable sums each
metric is a formula of.  The names below are imported on first use, so that
:mod:`epslog.metrics.names` (the metric names, which the settings check
against) loads no numpy.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    "ErrorSums": "sums",
    "DEFAULT_MAX_LAG": "names", "HIGHER_IS_BETTER": "names", "METRICS": "names",
    **{name: "core" for name in (
        "LagGrid", "QuantityMetrics", "bias", "compute_metrics", "convergence_time", "cross_correlation",
        "in_band", "lag", "lag_grid", "lagged_pearson", "mae", "max_abs_error", "nrmse", "nrmse_peak", "pearson",
        "r2", "rmse",
    )},
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
