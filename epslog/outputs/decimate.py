"""Min/max-per-bucket decimation: short series for plots and overviews that keep every extreme.

A plot of a long signal can show only a few thousand points, and a report
or a recording must stay small.  Picking every k-th sample (or averaging)
loses the peaks; here the samples are cut into buckets of equal length and
each bucket keeps the samples where each series has its smallest and its
largest value.  The series are kept on one common set of samples: where one
series has an extreme, the others are kept at that sample too.  So:

- every series' extreme over the whole signal (and over each bucket) is a
  kept sample, with its exact value: a plot's range equals the table's;
- a difference of two kept series (an error, estimate minus reference) is
  exact at the kept samples, and its extremes are kept when it is one of
  the series decimated.

:class:`MinMaxBuckets` accumulates block by block (a long log is read in
pieces; its length is known before), :func:`decimate` does it in one call.
The HTML report's plots and traces (:meth:`epslog.validation.result.Trace.decimated`)
and the overview of a long Rerun recording (:mod:`epslog.outputs.rrd`) use it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True, kw_only=True, eq=False)
class Decimated:
    """The samples a decimation kept.

    Attributes
    ----------
    index : ndarray of int64, shape (m,)
        Their indices in the whole signal, increasing.
    time : ndarray, shape (m,)
        Their times.
    values : ndarray, shape (m, k)
        The value of each of the k series at each kept sample.
    bucket : int
        Samples per bucket (1: nothing was left out).
    """

    index: np.ndarray
    time: np.ndarray
    values: np.ndarray
    bucket: int


def buckets_for(max_points: int, width: int) -> int:
    """How many buckets keep at most ``max_points`` samples of ``width`` series (two a series a bucket, plus the ends)."""
    return max(1, (int(max_points) - 2) // (2 * max(1, int(width))))


class MinMaxBuckets:
    """Min/max-per-bucket decimation of ``width`` series of ``n`` samples, fed block by block.

    Parameters
    ----------
    n : int
        Samples in the whole signal.
    buckets : int
        Buckets to cut it into (each ``ceil(n / buckets)`` samples, the last
        one shorter).
    width : int
        Number of series.

    Notes
    -----
    Blocks may come in any size but must cover ``0 .. n-1`` in order.  Ties
    keep the earliest sample; NaN values are passed over (a bucket where a
    series is NaN throughout keeps no sample for it).  The memory held is
    ``O(buckets * width**2)``, not ``O(n)``.
    """

    def __init__(self, n: int, *, buckets: int, width: int):
        self.n = int(n)
        self.width = int(width)
        self.size = max(1, -(-self.n // max(1, int(buckets))))  # samples per bucket
        count = max(1, -(-self.n // self.size))
        shape = (2, count, self.width)  # [min, max] x bucket x series
        self._best = np.full(shape, np.inf)
        self._best[1] = -np.inf
        self._index = np.full(shape, -1, dtype=np.int64)
        self._time = np.zeros(shape)
        self._rows = np.zeros((*shape, self.width))
        self._ends: dict[int, tuple[float, np.ndarray]] = {}

    def add(self, start: int, time: np.ndarray, values: np.ndarray) -> None:
        """Take the samples ``start .. start + len(time) - 1``: ``time`` (b,), ``values`` (b, width)."""
        t = np.asarray(time, dtype=np.float64)
        v = np.asarray(values, dtype=np.float64).reshape(t.size, self.width)
        if t.size == 0:
            return
        for i in (0, t.size - 1):
            if start + i in (0, self.n - 1):
                self._ends[start + i] = (float(t[i]), v[i].copy())
        ids = (start + np.arange(t.size)) // self.size
        seg = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])  # first sample of each bucket in the block
        seg_of = np.repeat(np.arange(seg.size), np.diff(np.r_[seg, t.size]))
        for j in range(self.width):
            col = v[:, j]
            for side, reduce, better in ((0, np.fmin, np.less), (1, np.fmax, np.greater)):
                ext = reduce.reduceat(col, seg)
                hit = np.flatnonzero(col == ext[seg_of])  # NaN never equals: an all-NaN bucket has no hit
                if hit.size == 0:
                    continue
                first = hit[np.r_[True, seg_of[hit[1:]] != seg_of[hit[:-1]]]]
                k = ids[first]
                take = better(col[first], self._best[side, k, j])
                first, k = first[take], k[take]
                self._best[side, k, j] = col[first]
                self._index[side, k, j] = start + first
                self._time[side, k, j] = t[first]
                self._rows[side, k, j] = v[first]

    def result(self) -> Decimated:
        """The kept samples, in time order (each once)."""
        ok = self._index >= 0
        index = np.concatenate([self._index[ok], np.fromiter(self._ends, dtype=np.int64, count=len(self._ends))])
        time = np.concatenate([self._time[ok], [e[0] for e in self._ends.values()]])
        rows = np.concatenate([self._rows[ok].reshape(-1, self.width),
                               np.array([e[1] for e in self._ends.values()]).reshape(-1, self.width)])  # fmt: skip
        index, first = np.unique(index, return_index=True)
        return Decimated(index=index, time=time[first], values=rows[first], bucket=self.size)


def decimate(time: np.ndarray, series: Sequence[np.ndarray], *, max_points: int, block: int = 1 << 20) -> Decimated:
    """Min/max-per-bucket decimation of ``series`` (each shape (n,)) over ``time`` (n,) in one call.

    At most ``max_points`` samples are kept (every sample when there are no
    more than that); see :class:`MinMaxBuckets`.  The work goes ``block``
    samples at a time, so that its temporaries stay small on a long signal.
    """
    t = np.asarray(time, dtype=np.float64)
    n, width = t.size, len(series)
    if n <= max_points:
        values = np.column_stack([np.asarray(s, dtype=np.float64) for s in series]) if width else np.empty((n, 0))
        return Decimated(index=np.arange(n, dtype=np.int64), time=t, values=values, bucket=1)
    acc = MinMaxBuckets(n, buckets=buckets_for(max_points, width), width=width)
    for a in range(0, n, block):
        b = min(a + block, n)
        acc.add(a, t[a:b], np.column_stack([np.asarray(s[a:b], dtype=np.float64) for s in series]))
    return acc.result()
