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
        self.add_columns(start, t, [v[:, j] for j in range(self.width)])

    def add_columns(self, start: int, time: np.ndarray, columns: Sequence[np.ndarray]) -> None:
        """:meth:`add` with the series as ``width`` arrays of shape (b,), not stacked into one.

        Each series goes through the buckets whole in the block with one
        ``argmin`` and one ``argmax`` over a (buckets, size) view, and the
        one or two it shares with its neighbours by a comparison with what
        they hold; a series with a NaN in the block (which ``argmin``
        returns) takes the NaN-aware path instead.
        """
        t = np.asarray(time, dtype=np.float64)
        cols = [np.asarray(c, dtype=np.float64) for c in columns]
        m = t.size
        if m == 0:
            return
        for i in (0, m - 1):
            if start + i in (0, self.n - 1):
                self._ends[start + i] = (float(t[i]), np.array([c[i] for c in cols]))
        size = self.size
        k0, k1 = start // size, (start + m - 1) // size
        first = k0 if start % size == 0 else k0 + 1  # the buckets whole in this block: first .. last
        last = k1 if (start + m) % size == 0 or start + m == self.n else k1 - 1
        inner = range(first, max(last + 1, first))
        edges = [k for k in sorted({k0, k1}) if k not in inner]
        for j, col in enumerate(cols):
            picks = [(k, *self._pick(col, max(k * size - start, 0), min((k + 1) * size - start, m))) for k in edges]
            whole = self._pick_inner(col, inner, inner.start * size - start, m) if len(inner) else None
            if any(np.isnan(col[i]) for _, lo, hi in picks for i in (lo, hi)) or (
                    whole is not None and np.isnan(col[whole]).any()):  # fmt: skip
                self._add_with_nan(start, t, cols, j)
                continue
            for k, *at in picks:
                for side, i in enumerate(at):
                    if self._index[side, k, j] < 0 or (col[i] < self._best[side, k, j] if side == 0
                                                        else col[i] > self._best[side, k, j]):  # fmt: skip
                        self._keep(side, np.array([k]), j, np.array([i]), start, t, cols)
            if whole is not None:
                ks = np.arange(inner.start, inner.stop)
                for side in (0, 1):
                    self._keep(side, ks, j, whole[side], start, t, cols)

    @staticmethod
    def _pick(col: np.ndarray, lo: int, hi: int) -> tuple[int, int]:
        """The first smallest and the first largest sample of ``col[lo:hi]``, as indices into ``col``."""
        part = col[lo:hi]
        return lo + int(np.argmin(part)), lo + int(np.argmax(part))

    def _pick_inner(self, col: np.ndarray, ks: range, lo: int, m: int) -> np.ndarray:
        """The first smallest and largest sample of each bucket of ``ks`` (whole in the block, from ``lo``),
        shape (2, len(ks)), as indices into ``col``."""
        size, count = self.size, len(ks)
        if lo + count * size <= m:
            part = col[lo : lo + count * size].reshape(count, size)
            base = lo + np.arange(count) * size
            return np.stack([base + np.argmin(part, axis=1), base + np.argmax(part, axis=1)])
        # the last bucket is the signal's short one
        return np.array([self._pick(col, lo + q * size, min(lo + (q + 1) * size, m)) for q in range(count)]).T

    def _keep(self, side: int, ks: np.ndarray, j: int, at: np.ndarray, start: int, t: np.ndarray, cols) -> None:
        """Series ``j``'s extreme (``side`` 0 the smallest, 1 the largest) of the buckets ``ks`` is at the
        block's samples ``at``: keep them, with every series there."""
        self._best[side, ks, j] = cols[j][at]
        self._index[side, ks, j] = start + at
        self._time[side, ks, j] = t[at]
        self._rows[side, ks, j] = np.column_stack([c[at] for c in cols])

    def _add_with_nan(self, start: int, t: np.ndarray, cols, j: int) -> None:
        """Series ``j`` of a block where it has a NaN: its extremes over the other samples (a bucket NaN
        throughout keeps none)."""
        ids = (start + np.arange(t.size)) // self.size
        seg = np.flatnonzero(np.r_[True, ids[1:] != ids[:-1]])  # first sample of each bucket in the block
        seg_of = np.repeat(np.arange(seg.size), np.diff(np.r_[seg, t.size]))
        col = cols[j]
        for side, reduce, better in ((0, np.fmin, np.less), (1, np.fmax, np.greater)):
            ext = reduce.reduceat(col, seg)
            hit = np.flatnonzero(col == ext[seg_of])  # NaN never equals: an all-NaN bucket has no hit
            if hit.size == 0:
                continue
            first = hit[np.r_[True, seg_of[hit[1:]] != seg_of[hit[:-1]]]]
            k = ids[first]
            take = better(col[first], self._best[side, k, j])
            self._keep(side, k[take], j, first[take], start, t, cols)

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
        acc.add_columns(a, t[a:b], [s[a:b] for s in series])
    return acc.result()
