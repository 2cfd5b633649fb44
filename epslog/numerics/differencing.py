"""The window a velocity was differenced over, from its values alone.

An ECU's wheel velocity is often its angle sensor's reading differenced over
``m`` of its samples, ``v_k = (phi_k - phi_(k-m)) / w``: its noise is the
difference of two rounding errors, ``(e_k - e_(k-m)) / w``, shaped by
``1 - z^-m`` (nulls at multiples of ``f_s / m``).  That shape shows in the
autocorrelation of the velocity's third differences (which cancel its smooth
content and leave the noise): with ``g`` the autocorrelation of the third
difference of white noise (``20, -15, 6, -1`` at lags 0 to 3), a velocity
differenced over ``m`` samples gives ``2 g(j) - g(j - m) - g(j + m)``, whose
value at lag ``m`` is minus a half of that at lag 0 (for ``m >= 4``), where
a velocity sensor's white noise gives 0.

:func:`difference_window` fits the normalised autocorrelation at lags 1 to
:data:`LAGS` as a mixture of the white pattern and the pattern of each
window ``m`` (1 to :data:`MAX_WINDOW`) by least squares, and takes the best
window where the fit is close, the differenced part carries most of the
noise, and no other window fits nearly as well.  On the simulated logs the
best window's misfit is below 0.01 and the next one's above 0.3; white
noise (ideal sensors, CAN messages) puts less than a sixth of the noise in
any window, and the 0.1 deg angle differenced over one sample (whose
rounding errors are correlated: the angle stays on one level for several
samples) fits one sample and three nearly alike, and is left to the test of
:func:`one_sample_ratios`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from .stats import median

#: Lags of the third differences' autocorrelation that are fitted.
LAGS = 20
#: The longest window looked for [samples].
MAX_WINDOW = 16
#: Fewest third differences (over all pieces) the window is found from.
MIN_DIFFERENCES = 2000
#: A window is found where the differenced part carries at least this share of the noise's variance ...
MIN_SHARE = 0.8
#: ... the fit's sum of squared misfits (over the :data:`LAGS` lags) is below this ...
MAX_MISFIT = 0.2
#: ... and below this share of that of the next best window.
MARGIN = 0.4

#: The autocorrelation of the third difference of white noise of unit variance, lags 0 to 3.
_THIRD = (20.0, -15.0, 6.0, -1.0)


def _g(j: int) -> float:
    j = abs(j)
    return _THIRD[j] if j < len(_THIRD) else 0.0


def tails(d: np.ndarray, share: float = 0.001) -> tuple[float, float]:
    """The values a ``share`` of ``d`` lies below and above (order statistics, by ``numpy.partition``: ``numpy.quantile``
    imports ``numpy.ma``, a start-up cost of every command that measures a channel)."""
    k = int(share * (d.size - 1))
    part = np.partition(d, [k, d.size - 1 - k])
    return float(part[k]), float(part[d.size - 1 - k])


def pattern(m: int) -> np.ndarray:
    """The normalised autocorrelation of the third differences of noise differenced over ``m`` samples (0: white
    noise), lags 1 to :data:`LAGS`, shape (LAGS,)."""
    if m == 0:
        r = np.array([_g(j) for j in range(LAGS + 1)])
    else:
        r = np.array([2.0 * _g(j) - _g(j - m) - _g(j + m) for j in range(LAGS + 1)])
    return r[1:] / r[0]


def third_difference_acf(pieces: Sequence[np.ndarray]) -> tuple[np.ndarray, int]:
    """The normalised autocorrelation of the third differences of each piece of consecutive samples, lags 1 to
    :data:`LAGS`, shape (LAGS,), pooled over the pieces, and how many differences it is from.

    The thousandth at either end of each piece's differences (glitches,
    the fastest transients) is clipped; a piece with a non-finite value is
    left out.
    """
    num = np.zeros(LAGS + 1)
    count = 0
    for v in pieces:
        v = np.asarray(v, dtype=np.float64)
        if v.size < 3 + 2 * LAGS or not np.all(np.isfinite(v)):
            continue
        d = v[3:] - 3.0 * v[2:-1] + 3.0 * v[1:-2] - v[:-3]
        lo, hi = tails(d)
        d = np.clip(d, lo, hi)
        d = d - d.mean()
        num += [float(np.dot(d[j:], d[: d.size - j])) for j in range(LAGS + 1)]
        count += d.size
    if not num[0] > 0:
        return np.full(LAGS, np.nan), count
    return num[1:] / num[0], count


@dataclass(frozen=True)
class WindowFit:
    """The window that fits a velocity's noise best.

    Attributes
    ----------
    window : int
        Samples the velocity looks differenced over (1 to :data:`MAX_WINDOW`).
    share : float
        Share of the noise's variance the differenced part carries (0 to 1; the rest white).
    misfit : float
        Sum of squared misfits of the autocorrelation over the :data:`LAGS` lags.
    runner_up : float
        The same for the next best window.
    """

    window: int
    share: float
    misfit: float
    runner_up: float

    @property
    def found(self) -> bool:
        """Whether the fit makes the velocity one differenced over :attr:`window` samples (see the module)."""
        return (self.share >= MIN_SHARE and self.misfit < MAX_MISFIT
                and self.misfit < MARGIN * self.runner_up)  # fmt: skip


def fit_window(pieces: Sequence[np.ndarray]) -> WindowFit | None:
    """The best :class:`WindowFit` of the third differences of ``pieces`` (consecutive samples each); ``None``
    where they are too few or constant."""
    r, count = third_difference_acf(pieces)
    if count < MIN_DIFFERENCES or not np.all(np.isfinite(r)):
        return None
    white = pattern(0)
    fits = []
    for m in range(1, MAX_WINDOW + 1):
        dp = pattern(m) - white
        share = float(np.clip(np.dot(r - white, dp) / np.dot(dp, dp), 0.0, 1.0))
        fits.append((float(np.sum((r - white - share * dp) ** 2)), m, share))
    fits.sort()
    (misfit, m, share), (runner_up, _, _) = fits[0], fits[1]
    return WindowFit(window=m, share=share, misfit=misfit, runner_up=runner_up)


#: Below this, the variance of a velocity's third differences over 2 (and 4) samples relative to that over 1
#: sample marks a difference over one sample (white noise: 1; the difference of two rounded angles: 4/7).
ONE_SAMPLE_RATIO = 0.75


def one_sample_ratios(pieces: Sequence[np.ndarray], *, least: int = MIN_DIFFERENCES // 2) -> tuple[float, float]:
    """The variance of the third differences over lags 2 and 4, each relative to that over lag 1, pooled over
    pieces of consecutive samples (``inf`` where there are not more than ``least`` differences at each lag,
    or a piece of 64 or more samples has none).

    White noise keeps both at 1 (the third difference of independent
    samples is the same whatever the lag), the noise of a velocity
    differenced over one sample, whose neighbours share a rounding error,
    brings them to ``40 / 70``; a smooth signal adds ``lag^6`` times its own
    share.  The thousandth of each piece's differences at either end is
    left out.  A channel's facts ask it of the channel's pieces, the Kalman
    methods of the velocity whole (``least=0``:
    :func:`epslog.observers.kalman_noise.differenced_angle`).
    """
    sums = np.zeros(3)
    counts = np.zeros(3)
    for v in pieces:
        v = np.asarray(v, dtype=np.float64)
        if v.size < 64 or not np.all(np.isfinite(v)):
            continue
        for i, lag in enumerate((1, 2, 4)):
            d = v[3 * lag :] - 3 * v[2 * lag : -lag] + 3 * v[lag : -2 * lag] - v[: -3 * lag]
            lo, hi = tails(d)
            d = d[(d >= lo) & (d <= hi)]
            sums[i] += float(np.sum((d - d.mean()) ** 2))
            counts[i] += d.size
    if not (np.all(counts > least) and sums[0] > 0):
        return math.inf, math.inf
    var = sums / counts
    return float(var[1] / var[0]), float(var[2] / var[0])


def difference_window(pieces: Sequence[np.ndarray]) -> int | None:
    """The window, in samples, that a velocity of consecutive samples ``pieces`` was differenced over from a
    rounded angle, where its noise says so (:attr:`WindowFit.found`); ``None`` where it does not.

    The caller asks first whether the values are quantised (a velocity
    differenced from an angle of step ``a`` over ``w`` moves in steps
    ``a / w``), and then has the angle's step: ``a = q m h`` for a velocity
    step ``q`` and sample step ``h``.
    """
    fit = fit_window(pieces)
    return fit.window if fit is not None and fit.found else None


def nominal_step(times: Sequence[np.ndarray]) -> float:
    """The nominal sample step of pieces of consecutive sample times [s]: the least-squares slope of the times
    against the sample index, pooled over the runs between gaps (steps off their median by more than a tenth);
    ``nan`` where there are no steps.

    A velocity's step is its angle's divided by the nominal window, so the
    angle's step is found from the nominal sample step, which the median of
    jittered steps misses by a share of the jitter; the slope's error is
    the instants' jitter times ``sqrt(12) / n^1.5`` over ``n`` samples.
    """
    runs = []
    for t in times:
        t = np.asarray(t, dtype=np.float64)
        if t.size > 1:
            runs.append(t)
    steps = np.concatenate([np.diff(t) for t in runs]) if runs else np.empty(0)
    steps = steps[np.isfinite(steps) & (steps > 0)]
    if steps.size == 0:
        return math.nan
    h = median(steps)
    sxy = sxx = 0.0
    for t in runs:
        cuts = np.flatnonzero(~(np.abs(np.diff(t) - h) <= 0.1 * h)) + 1
        for run in np.split(t, cuts):
            if run.size > 1:
                k = np.arange(run.size) - 0.5 * (run.size - 1)
                sxy += float(np.dot(k, run - run.mean()))
                sxx += float(np.dot(k, k))
    return sxy / sxx if sxx > 0 else h


def angle_step(velocity_step: float, window: int, sample_step: float) -> float:
    """The angle's step ``a = q m h`` [rad] of a velocity of step ``q`` [rad/s] differenced over ``m`` samples of
    ``h`` [s]."""
    return velocity_step * window * sample_step if math.isfinite(velocity_step) else math.nan
