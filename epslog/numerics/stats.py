"""Order statistics shared by the pipeline steps, in plain numpy.

``numpy.median`` imports ``numpy.ma`` the first time it runs (its check for
NaN asks whether the data is a masked array), a start-up cost that every
command reading a log paid, since the aligner takes the median sample step.  The
function here gives the same value for the float arrays epslog uses.
"""

from __future__ import annotations

import math

import numpy as np


def median(values: np.ndarray, *, overwrite_input: bool = False) -> float:
    """The median of ``values`` (any shape, flattened, as float64), as ``numpy.median`` gives it.

    Parameters
    ----------
    values : array_like
        The data.
    overwrite_input : bool
        As in ``numpy.median``: the data may be reordered in place, which
        saves a copy of a temporary the caller no longer needs.

    Returns
    -------
    float
        The middle value, or the mean of the two middle values for an even
        count; ``nan`` if any value is NaN or there is none.
    """
    x = np.asarray(values, dtype=np.float64).ravel()
    n = x.size
    if n == 0:
        return math.nan
    k = n // 2
    odd = n % 2 == 1
    kth = [k, n - 1] if odd else [k - 1, k, n - 1]  # NaN sorts last
    if overwrite_input:
        x.partition(kth)
        part = x
    else:
        part = np.partition(x, kth)
    if math.isnan(part[-1]):
        return math.nan
    return float(part[k]) if odd else float((part[k - 1] + part[k]) / 2.0)


class Moments:
    """Count, mean and sum of squared deviations of values fed block by block, merged exactly.

    A block's mean and squared deviations are those numpy gives over the
    block (``numpy.mean``, and the sum of squares about it); blocks are
    merged by the pairwise formulas of Chan, Golub and LeVeque, so that one
    block (a whole signal) gives numpy's figures bit for bit and many give
    them to round-off, however large the mean is against the spread.
    """

    def __init__(self) -> None:
        self.n = 0
        self.mean = 0.0
        self.m2 = 0.0

    def add(self, values: np.ndarray) -> Moments:
        """Add the values that follow (shape (m,)); returns ``self``."""
        x = np.asarray(values, dtype=np.float64)
        m = x.size
        if m == 0:
            return self
        mean = float(np.mean(x))
        m2 = float(np.sum((x - mean) ** 2))
        if self.n == 0:
            self.n, self.mean, self.m2 = m, mean, m2
            return self
        n = self.n + m
        d = mean - self.mean
        self.m2 += m2 + d * d * self.n * m / n
        self.mean += d * m / n
        self.n = n
        return self

    def merge(self, other: Moments) -> Moments:
        """Add the values ``other`` was fed (as if they followed); returns ``self``."""
        if other.n == 0:
            return self
        if self.n == 0:
            self.n, self.mean, self.m2 = other.n, other.mean, other.m2
            return self
        n = self.n + other.n
        d = other.mean - self.mean
        self.m2 += other.m2 + d * d * self.n * other.n / n
        self.mean += d * other.n / n
        self.n = n
        return self

    @property
    def std(self) -> float:
        """The population standard deviation, ``sqrt(m2 / n)``; ``nan`` while empty."""
        return float(np.sqrt(self.m2 / self.n)) if self.n else math.nan
