"""One linear equation of the plant over several logs: least squares, or two-stage least squares with the
regressors lagged past the filter window as instruments, each with block-sum standard errors
(``docs/identification.md``).

:func:`solve` fits the rows an equation's builder of :mod:`.plant` gathered
(:class:`Rows`: the regressand, the regressors by parameter and one
intercept per log), :func:`instrumented` gives them their instruments.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import DataError
from ..references.residuals import RESIDUAL_UNITS
from .settings import IdentifySettings

#: Blocks of this many filter windows carry the scores of the standard errors.
BLOCK_WINDOWS = 10


@dataclass(frozen=True, kw_only=True)
class EquationFit:
    """How well one equation fits the logs.

    Attributes
    ----------
    equation : str
        ``13``, ``1b`` or ``1a``.
    samples : int
        Samples used, over all logs.
    logs : tuple of str
        The logs that took part.
    r2 : float
        Coefficient of determination of the filtered equation [-].
    residual_rms : float
        RMS of its residual [:data:`RESIDUAL_UNITS`].
    condition : float
        Condition number of the column-scaled regressors [-].
    offsets : dict of str to float
        Each log's intercept [residual unit]: the sensors' offsets as the
        equation sees them.
    offset_stderr : dict of str to float
        The standard error of each log's intercept [residual unit].
    estimator : {'least squares', 'instrumental variables'}
        How the coefficients were fitted.
    """

    equation: str
    samples: int
    logs: tuple[str, ...]
    r2: float
    residual_rms: float
    condition: float
    offsets: dict[str, float] = field(default_factory=dict)
    offset_stderr: dict[str, float] = field(default_factory=dict)
    estimator: str = "least squares"

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"equation": self.equation, "samples": self.samples, "logs": list(self.logs), "r2": self.r2,
                "residual_rms": self.residual_rms, "unit": RESIDUAL_UNITS[self.equation],
                "condition": self.condition, "offsets": self.offsets, "offset_stderr": self.offset_stderr,
                "estimator": self.estimator}  # fmt: skip




@dataclass(kw_only=True, eq=False)
class Rows:
    """An equation's rows over all logs: ``y = X coef`` plus one intercept per log.

    ``lags``, where given, holds per log the lags [samples] of the regressors
    that instrument them (:func:`instrumented`).
    """

    y: list[np.ndarray] = field(default_factory=list)
    columns: dict[str, list[np.ndarray]] = field(default_factory=dict)
    logs: list[str] = field(default_factory=list)
    sizes: list[int] = field(default_factory=list)
    blocks: list[int] = field(default_factory=list)
    windows: list[int] = field(default_factory=list)
    lags: list[range] | None = None

    def add(self, name: str, y: np.ndarray, columns: Mapping[str, np.ndarray], window: int) -> None:
        """A log's rows; ``window``, the samples of the filter its columns passed."""
        self.y.append(y)
        for key, values in columns.items():
            self.columns.setdefault(key, []).append(values)
        self.logs.append(name)
        self.sizes.append(y.size)
        self.blocks.append(BLOCK_WINDOWS * window)
        self.windows.append(window)


@dataclass(frozen=True, kw_only=True)
class Solution:
    """An equation's fit: its coefficients by parameter key, their covariance (without the intercepts; in the
    order of ``names``) and how well the equation fits (:class:`EquationFit`)."""

    coef: dict[str, float]
    cov: np.ndarray
    names: tuple[str, ...]
    fit: EquationFit


def solve(equation: str, rows: Rows, settings: IdentifySettings) -> Solution:
    """Least squares of the rows of eq. ``equation`` (``13``, ``1b``, ``1a``), or two-stage least squares where
    they carry instruments (:func:`instrumented`), with block-sum (autocorrelation-robust) covariance.

    Raises
    ------
    DataError
        Too few samples for the terms, a constant regressor, or regressors the
        logs do not separate (the condition number above
        ``settings.max_condition``).
    """
    from ..numerics.fit import linear_least_squares

    names = tuple(rows.columns)
    y = np.concatenate(rows.y)
    n = y.size
    X = np.empty((n, len(names) + len(rows.logs)))
    for j, key in enumerate(names):
        X[:, j] = np.concatenate(rows.columns[key])
    X[:, len(names):] = 0.0
    starts = np.concatenate([[0], np.cumsum(rows.sizes)])
    for i in range(len(rows.logs)):
        X[starts[i]:starts[i + 1], len(names) + i] = 1.0
    label = f"eq. ({equation})"
    if n < 10 * X.shape[1]:
        raise DataError(f"{label}: {n} samples cannot determine {X.shape[1]} terms")
    for j, key in enumerate(names):
        if not np.ptp(X[:, j]) > 0:
            raise DataError(f"{label}: the regressor of {key} is constant in {', '.join(rows.logs)}: no excitation")
    # two-stage least squares is least squares on the regressors' projection on the instruments, its residual
    # taken with the regressors themselves
    fitted = X if rows.lags is None else projected(X, rows, starts, label)
    fit = linear_least_squares(fitted, y)
    if fit.rank < X.shape[1] or not fit.condition <= settings.max_condition:
        through = "" if rows.lags is None else " through its instruments, the regressors lagged"
        raise DataError(f"{label}: the logs do not separate {', '.join(names)}{through} (condition number "
                        f"{fit.condition:.3g} > {settings.max_condition:.3g}): too little excitation")  # fmt: skip
    resid = y - X @ fit.coef
    cov = block_covariance(fitted, resid, starts, rows.blocks)
    ss_tot = float(np.sum((y - y.mean()) ** 2))
    r2 = 1.0 - float(resid @ resid) / ss_tot if ss_tot > 0 else math.nan
    offsets = {log: float(fit.coef[len(names) + i]) for i, log in enumerate(rows.logs)}
    stderr = {log: float(np.sqrt(max(cov[len(names) + i, len(names) + i], 0.0))) for i, log in enumerate(rows.logs)}
    result = EquationFit(equation=equation, samples=n, logs=tuple(rows.logs), r2=r2,
                         residual_rms=float(np.sqrt(np.mean(resid**2))), condition=float(fit.condition),
                         offsets=offsets, offset_stderr=stderr,
                         estimator="least squares" if rows.lags is None else "instrumental variables")  # fmt: skip
    coef = {key: float(fit.coef[j]) for j, key in enumerate(names)}
    return Solution(coef=coef, cov=cov[: len(names), : len(names)], names=names, fit=result)


def block_covariance(X: np.ndarray, resid: np.ndarray, starts: np.ndarray, blocks: Sequence[int]) -> np.ndarray:
    """``(X'X)^-1 S (X'X)^-1`` with ``S`` the sum over blocks of each block's score ``X_b' r_b`` squared.

    The residuals of filtered signals are correlated over about a filter
    window; blocks many windows long make the block scores nearly
    independent, which the ordinary formula (independent samples) is not.
    """
    p = X.shape[1]
    S = np.zeros((p, p))
    for i in range(len(blocks)):
        a, b = int(starts[i]), int(starts[i + 1])
        step = max(int(blocks[i]), 1)
        for lo in range(a, b, step):
            hi = min(lo + step, b)
            g = X[lo:hi].T @ resid[lo:hi]
            S += np.outer(g, g)
    inv = np.linalg.pinv(X.T @ X)
    return inv @ S @ inv


#: Eq. (13)'s instruments: its regressors lagged by a filter window and a sample up to this many windows...
LAST_LAG_WINDOWS = 3
#: ... every this share of a window.
LAG_STEP_WINDOWS = 0.25
#: Rows of the instruments built at a time (their normal equations are summed over such chunks).
CHUNK_ROWS = 1 << 16


def instrumented(rows: Rows) -> Rows:
    """``rows`` with its regressors instrumented by themselves lagged (the lags of each log in ``lags``).

    A filtered sample's noise spans half the filter window either side of it
    and a central difference of filtered samples one sample more, so a
    regressor lagged by a window and a sample shares no white noise with the
    regressors and the regressand of the sample it instruments; nor does the
    torque sensor's noise that the assist feeds back into the velocities
    reach back to it.
    Several lags, up to :data:`LAST_LAG_WINDOWS` windows, predict the
    torsion rate better than one: it rings at the column's resonance, and a
    single lag can fall where its correlation is small.
    """
    lags = [range(w + 1, LAST_LAG_WINDOWS * w + 1, max(1, round(LAG_STEP_WINDOWS * w))) for w in rows.windows]
    return replace(rows, lags=lags)


def instrument_chunks(rows: Rows, starts: np.ndarray):
    """``(a, b, Z)``: the instruments of the stacked rows ``a:b``, one log's at a time, in chunks of
    :data:`CHUNK_ROWS`: each regressor at each lag (zero where the lag reaches before the log's start), then one
    intercept per log."""
    names = list(rows.columns)
    k = len(rows.logs)
    width = len(names) * max(len(lags) for lags in rows.lags) + k
    for i, lags in enumerate(rows.lags):
        n = rows.sizes[i]
        for lo in range(0, n, CHUNK_ROWS):
            hi = min(lo + CHUNK_ROWS, n)
            Z = np.zeros((hi - lo, width))
            for j, (lag, key) in enumerate((lag, key) for lag in lags for key in names):
                x = rows.columns[key][i]
                a = max(lo, lag)  # rows before ``lag`` have no lagged sample: their instrument is zero
                if a < hi:
                    Z[a - lo:, j] = x[a - lag:hi - lag]
            Z[:, width - k + i] = 1.0
            yield int(starts[i]) + lo, int(starts[i]) + hi, Z


def projected(X: np.ndarray, rows: Rows, starts: np.ndarray, label: str) -> np.ndarray:
    """The columns of ``X`` projected on the instruments of ``rows`` (the first stage of two-stage least squares).

    Any function of the instruments is a valid instrument, so the first stage's
    precision moves the estimate's variance, never its consistency.

    Raises
    ------
    DataError
        The logs too short for the lags.
    """
    lagged = sum(max(0, n - lags.start) for n, lags in zip(rows.sizes, rows.lags))
    if lagged < 10 * X.shape[1]:
        raise DataError(f"{label}: {lagged} samples past the instruments' first lag cannot determine "
                        f"{X.shape[1]} terms")  # fmt: skip
    # each regressor's instruments scaled by its largest value, for the precision of the normal equations
    names = list(rows.columns)
    peak = {key: max(float(np.max(np.abs(x))) for x in rows.columns[key]) or 1.0 for key in names}
    width = len(names) * max(len(lags) for lags in rows.lags)
    scale = np.ones(width + len(rows.logs))
    scale[:width] = np.tile([peak[key] for key in names], width // len(names))
    zz = np.zeros((scale.size, scale.size))
    zx = np.zeros((scale.size, X.shape[1]))
    for a, b, Z in instrument_chunks(rows, starts):
        Z /= scale
        zz += Z.T @ Z
        zx += Z.T @ X[a:b]
    coef = np.linalg.lstsq(zz, zx, rcond=None)[0]
    out = np.empty_like(X)
    for a, b, Z in instrument_chunks(rows, starts):
        out[a:b] = (Z / scale) @ coef
    return out
