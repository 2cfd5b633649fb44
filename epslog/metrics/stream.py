"""The lag metric of a long log, fed block by block in bounded memory.

:func:`epslog.metrics.core.lag` resamples the estimate and the reference
onto a uniform grid and takes the peak of their lagged Pearson curve, whose
cross sums come from FFT blocks whose spectra add up.  :class:`LagGroup` does
the same for several pairs of signals on one span (an estimate against each
of its references) on samples that arrive in order, a block at a time: the
grid points of each block and their weights are worked out once for every
signal of the span (:class:`LagGridStream`); each signal is interpolated as
it comes (the same points, weights and operations as
:class:`~epslog.metrics.core.LagGrid`) and transformed once per FFT block,
whichever pairs it is in; each pair's cross-spectrum adds up once the
estimate reaches ``max_lag`` past the block; only the first and last
``max_lag`` grid values are kept for the end sums.

The signals' means are not known before the end, so the sums are kept about
provisional offsets (the first values' means) and corrected to the means at
the end, by the bilinear identity ``sum((a - ma)(b - mb)) = sum((a - a0)(b -
b0)) - db sum(a - a0) - da sum(b - b0) + m da db`` with ``da = ma - a0``,
``db = mb - b0``; and each FFT block is transformed about its own means,
what they add to each lag's sum being added directly, so that the
transforms' round-off is that of the signals' local variation.  The result
equals the whole-signal one to round-off (tested to 1e-9 of a sample step).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .core import BLOCK_FFT, _end_sums, _fft_size, peak_lag, pearson_curve


@dataclass(frozen=True, eq=False)
class GridPoints:
    """The grid points of one block of a span's samples, as :class:`LagGridStream` planned them.

    Attributes
    ----------
    head : ndarray, shape (h,)
        Weights of the points between the last sample before the block and
        its first one (interpolated between those two samples).
    index, weight : ndarray, shape (p,)
        For the points from the block's first sample to before its last:
        the sample ``j`` of the block with ``t[j] <= grid < t[j + 1]``, and
        ``(grid - t[j]) / (t[j + 1] - t[j])``.
    """

    head: np.ndarray
    index: np.ndarray
    weight: np.ndarray


class LagGridStream:
    """The uniform grid of :func:`~epslog.metrics.core.lag_grid` over a span fed block by block.

    The points and weights of each block are worked out once (:meth:`plan`)
    and used for every signal on the span (:meth:`LagSums.add`): the same
    points, weights and operations as :class:`~epslog.metrics.core.LagGrid`.

    Parameters
    ----------
    t0, t_end : float
        Times of the span's first and last samples [s].
    dt : float
        The grid step [s]: the median sample step of the span.
    uniform : bool
        Whether the span's steps are all within ``1e-9 dt`` of ``dt`` (the
        samples are then used as they are).
    n : int
        Samples in the span.
    """

    def __init__(self, *, t0: float, t_end: float, dt: float, uniform: bool, n: int):
        self.t0, self.t_end, self.dt, self.uniform, self.n = float(t0), float(t_end), float(dt), uniform, n
        self.m = n if uniform else int(np.floor((t_end - t0) / dt)) + 1
        self.next_k = 0  # the next grid point to plan
        self.last = np.empty(0)  # the span's last two times fed

    def plan(self, time: np.ndarray) -> GridPoints | None:
        """The points of the span's samples that follow (``time``, shape (m,) [s]); ``None`` if uniform."""
        if self.uniform:
            return None
        t = np.asarray(time, dtype=np.float64)
        empty = np.empty(0)
        if t.size == 0:
            return GridPoints(empty, np.empty(0, np.intp), empty)
        from .aot import kernel

        k1 = max(min(self.m, int(np.floor((t[-1] - self.t0) / self.dt)) + 2), self.next_k)
        # a point on the last sample waits: the next samples may come after it
        size = k1 - self.next_k
        head, index, weight = np.empty(size), np.empty(size, dtype=np.int64), np.empty(size)
        counts = np.zeros(2, dtype=np.int64)
        t_prev = float(self.last[-1]) if self.last.size else float("nan")
        kernel("plan_grid")(np.ascontiguousarray(t), self.t0, self.dt, self.next_k, k1, t_prev, head, index, weight,
                            counts)  # fmt: skip
        cut, rest = int(counts[0]), int(counts[1])
        self.next_k += cut + rest
        self.last = np.concatenate((self.last, t[-2:]))[-2:]
        return GridPoints(head[:cut], index[:rest], weight[:rest])

    def finish(self) -> np.ndarray:
        """The weights of the points left once every sample was fed (on the last one), between the last two."""
        grid = self.t0 + self.dt * np.arange(self.next_k, self.m)
        if grid.size == 0 or self.uniform:
            return np.empty(0)
        weight = grid - self.last[0]
        weight /= self.last[1] - self.last[0]
        return weight


class _Series:
    """One signal's grid values on a span: its sums about a provisional offset, its first and last ``k`` values,
    and the values its FFT blocks still need."""

    def __init__(self, k: int):
        self.k = k
        self.off: float | None = None
        self.s = 0.0  # sum(x - x0)
        self.ss = 0.0  # sum((x - x0)^2)
        self.lo, self.hi = math.inf, -math.inf
        self.head: list[np.ndarray] = []
        self.tail = np.empty(0)
        self.last = np.empty(0)  # the last two samples fed (for the points between blocks)
        self.buf: list[tuple[int, np.ndarray]] = []  # (grid index of the first value, the values), in order
        self.fed = 0  # grid values taken

    def interpolate(self, points: GridPoints | None, x: np.ndarray) -> np.ndarray:
        """The grid values of the samples ``x`` that follow (as :class:`~epslog.metrics.core.LagGrid` resamples)."""
        if points is None:
            return x
        parts = []
        if points.head.size:
            lo = self.last[-1]
            out = np.full(points.head.size, x[0])
            out -= lo
            out *= points.head
            out += lo
            parts.append(out)
        from .aot import kernel

        out = np.empty(points.index.size)
        kernel("interpolate")(np.ascontiguousarray(x), points.index, points.weight, out)
        parts.append(out)
        self.last = np.concatenate((self.last, x[-2:]))[-2:]
        return np.concatenate(parts) if len(parts) > 1 else parts[0]

    def take(self, g: np.ndarray) -> None:
        """Take grid values that follow."""
        if self.off is None:
            self.off = float(g.mean())
        d = g - self.off
        self.s += float(d.sum())
        self.ss += float(np.dot(d, d))
        self.lo, self.hi = min(self.lo, float(g.min())), max(self.hi, float(g.max()))
        k = self.k
        have = sum(h.size for h in self.head)
        if have < k:
            self.head.append(g[: k - have].copy())
        if k:  # the last k values (a copy, not a view that would hold the block)
            self.tail = np.concatenate((self.tail, g[-k:]))[-k:].copy()
        self.buf.append((self.fed, g))  # as they are: each FFT block takes them about its own mean
        self.fed += g.size

    def ends(self) -> np.ndarray:
        """The first and last ``k`` grid values, one after the other."""
        return np.concatenate((*self.head, self.tail))

    def copy_to(self, out: np.ndarray, start: int) -> None:
        """Copy the grid values from index ``start`` on into ``out`` (as many as it holds), from the buffer."""
        stop = start + out.size
        for first, g in self.buf:
            lo, hi = max(start, first), min(stop, first + g.size)
            if hi > lo:
                out[lo - start : hi - start] = g[lo - first : hi - first]

    def drop_before(self, index: int) -> None:
        """Forget the buffered values before grid index ``index`` (whole pieces: no copy)."""
        self.buf = [(first, g) for first, g in self.buf if first + g.size > index]


class LagGroup:
    """Streaming :func:`~epslog.metrics.core.lag` of several signal pairs over one span of ``n`` samples.

    Parameters
    ----------
    grid : LagGridStream
        The span's grid.
    max_lag_s : float
        Half-width of the lag search [s].
    pairs : mapping of str to (str, str)
        Each pair's name and the keys of its estimate and its reference
        among the signals :meth:`add` is given.
    """

    def __init__(self, grid: LagGridStream, *, max_lag_s: float, pairs: dict[str, tuple[str, str]]):
        self.grid = grid
        self.dt, self.m, self.n = grid.dt, grid.m, grid.n
        self.k = int(min((self.m - 1) // 2, max(1, round(max_lag_s / grid.dt)))) if self.m >= 3 else 0
        k = self.k
        self.size = BLOCK_FFT if BLOCK_FFT - 2 * k >= BLOCK_FFT // 2 else _fft_size(4 * k)
        self.block = self.size - 2 * k
        self.pairs = dict(pairs)
        self.estimates = sorted({a for a, _ in self.pairs.values()})
        self.references = sorted({b for _, b in self.pairs.values()})
        self.series = {key: _Series(k) for key in dict.fromkeys((*self.estimates, *self.references))}
        self.spectrum = {name: np.zeros(self.size // 2 + 1, dtype=np.complex128) for name in self.pairs}
        # what the blocks' own means add, by lag (the first and last blocks), alike for every lag, and varying with
        # the lag but small; the first two kept in extended precision (see _result)
        self.direct = {name: np.zeros(2 * k + 1, dtype=np.longdouble) for name in self.pairs}
        self.constant = {name: np.longdouble(0.0) for name in self.pairs}
        self.varying = {name: np.zeros(2 * k + 1) for name in self.pairs}
        self.end = 0  # grid index after the last value taken
        self.j0 = 0  # the next FFT block of the references starts here

    def add(self, points: GridPoints | None, signals: dict[str, np.ndarray]) -> None:
        """Feed the span's samples that follow, every signal of the pairs by key (arrays of one shape (m,)),
        with their ``points`` (:meth:`LagGridStream.plan`)."""
        first = next(iter(signals.values()))
        if points is not None and first.size == 0:
            return
        grid_values = {key: self.series[key].interpolate(points, np.asarray(signals[key], dtype=np.float64))
                       for key in self.series}  # fmt: skip
        self._take(grid_values)

    def _take(self, values: dict[str, np.ndarray]) -> None:
        count = next(iter(values.values())).size
        if count == 0:
            return
        for key, g in values.items():
            self.series[key].take(g)
        self.end += count
        self._correlate(final=False)

    def _correlate(self, *, final: bool) -> None:
        k, block = self.k, self.block
        if k < 1:
            return
        end = self.end
        if self.j0 >= self.m or (end < min(self.j0 + block + k, self.m) and not final):
            return
        while self.j0 < self.m:
            j1 = min(self.j0 + block, self.m)
            if end < min(j1 + k, self.m) and not final:
                break
            self._correlate_block(max(self.j0 - k, 0), min(j1 + k, end), j1)
            self.j0 = j1
        for s in self.series.values():  # values before j0 - k are no longer needed
            s.drop_before(self.j0 - k)

    def _correlate_block(self, lo: int, hi: int, j1: int) -> None:
        """Add each pair's cross sums of the references' block ``[j0, j1)`` with the estimates over ``[lo, hi)``.

        Each signal is taken about its own mean over the block (``c``), so
        that the transforms' round-off is that of its local variation; the
        rest of ``sum (u + ca)(v + cb)`` over each lag's overlap (``ca``,
        ``cb`` the block means less the signals' offsets), ``ca sum v + cb sum
        u + n ca cb``, is added directly from prefix sums.
        """
        k, j0 = self.k, self.j0
        lags = np.arange(-k, k + 1)
        n0 = np.maximum(j0, lo - lags)  # lag L: n over [j0, j1) with n + L in [lo, hi)
        n1 = np.maximum(np.minimum(j1, hi - lags), n0)
        ne = len(self.estimates)
        segs = np.zeros((ne + len(self.references), self.size))
        ua = segs[:ne, lo - (j0 - k) : hi - (j0 - k)]  # the estimates over [lo, hi), the references over [j0, j1)
        vb = segs[ne:, : j1 - j0]
        for row, key in enumerate(self.estimates):
            self.series[key].copy_to(ua[row], lo)
        for row, key in enumerate(self.references):
            self.series[key].copy_to(vb[row], j0)
        ca, cb = ua.mean(axis=1), vb.mean(axis=1)
        ua -= ca[:, None]
        vb -= cb[:, None]
        su = _window_sums(ua, n0 + lags - lo, n1 + lags - lo)
        sv = _window_sums(vb, n0 - j0, n1 - j0)
        offsets = np.array([self.series[key].off for key in (*self.estimates, *self.references)], dtype=np.longdouble)
        means = np.concatenate((ca, cb)).astype(np.longdouble) - offsets  # about the signals' offsets
        spectra = np.fft.rfft(segs, axis=1)
        row_a = {key: i for i, key in enumerate(self.estimates)}
        row_b = {key: i for i, key in enumerate(self.references)}
        inner = lo == j0 - k and hi == j1 + k  # every lag's overlap the whole block: n and sum v alike for all
        count = (n1 - n0).astype(np.longdouble)
        for name, (ka, kb) in self.pairs.items():
            ia, ib = row_a[ka], row_b[kb]
            fb = np.conjugate(spectra[ne + ib])
            fb *= spectra[ia]
            self.spectrum[name] += fb
            ma, mb = means[ia], means[ne + ib]
            if inner:  # the large terms, alike for every lag, apart: a rounding of them would differ by lag
                self.constant[name] += ma * np.longdouble(sv[ib, 0]) + count[0] * (ma * mb)
                self.varying[name] += float(mb) * su[ia]
            else:
                self.direct[name] += ma * sv[ib].astype(np.longdouble) + mb * su[ia].astype(np.longdouble) + count * (
                    ma * mb)

    def results(self) -> dict[str, float]:
        """Each pair's lag [s] (as :func:`epslog.metrics.core.lag` gives it), once every sample was fed."""
        weight = self.grid.finish()
        if weight.size:  # the last grid points, on the span's last sample
            last = {}
            for key, s in self.series.items():
                out = np.full(weight.size, s.last[1] - s.last[0])
                out *= weight
                out += s.last[0]
                last[key] = out
            self._take(last)
        if self.k >= 1 and self.n >= 3:
            self._correlate(final=True)
        return {name: self._result(name, ka, kb) for name, (ka, kb) in self.pairs.items()}

    def _result(self, name: str, ka: str, kb: str) -> float:
        a, b = self.series[ka], self.series[kb]
        if self.n < 3 or not (a.hi > a.lo and b.hi > b.lo) or self.k < 1:
            return math.nan
        m, k = self.m, self.k
        ma, mb = a.off + a.s / m, b.off + b.s / m
        da, db = ma - a.off, mb - b.off
        # sum (a - a0)(b - b0) over each overlap
        s0 = (np.fft.irfft(self.spectrum[name], self.size)[: 2 * k + 1] + self.varying[name]).astype(np.longdouble)
        s0 += self.direct[name] + self.constant[name]
        # sums of a - a0 and b - b0 over each overlap: the whole less the |lag| values left out at one end
        a_ends = _end_sums(a.ends(), a.off, k)
        b_ends = _end_sums(b.ends(), b.off, k)
        j = np.abs(np.arange(-k, k + 1))
        later = np.arange(-k, k + 1) >= 0
        sa_lag = a.s - np.where(later, a_ends[0][j], a_ends[2][j])
        sb_lag = b.s - np.where(later, b_ends[2][j], b_ends[0][j])
        # about the means: terms of the size m da db cancel here, each lag's rounding of them would be noise from
        # lag to lag on the flat top of the curve, which moves its peak: extended precision for these few values
        lda, ldb = np.longdouble(da), np.longdouble(db)
        sab = (s0 - ldb * sa_lag.astype(np.longdouble) - lda * sb_lag.astype(np.longdouble)
               + (m - j).astype(np.longdouble) * lda * ldb).astype(np.float64)  # fmt: skip
        a_sums = (a.s - m * da, a.ss - 2 * da * a.s + m * da * da, *_end_sums(a.ends(), ma, k))
        b_sums = (b.s - m * db, b.ss - 2 * db * b.s + m * db * db, *_end_sums(b.ends(), mb, k))
        return peak_lag(pearson_curve(sab, m, k, a_sums, b_sums), k, self.dt)


def _window_sums(x: np.ndarray, start: np.ndarray, stop: np.ndarray) -> np.ndarray:
    """``sum(x[r, start[i]:stop[i]])`` for each row ``r`` of ``x`` and each ``i``, shape (rows, windows).

    The windows of a block's lags all start near the rows' start and end
    near their end: their sums need the prefix sums of those two ends only,
    the last ones as the total less the suffix sums.
    """
    size = x.shape[1]
    head_n = int(start.max()) + 1
    tail_n = int(size - stop.min()) + 1
    zero = np.zeros((x.shape[0], 1))
    if head_n + tail_n >= size:
        prefix = np.concatenate((zero, np.cumsum(x, axis=1)), axis=1)
        return prefix[:, stop] - prefix[:, start]
    head = np.concatenate((zero, np.cumsum(x[:, :head_n], axis=1)), axis=1)
    tail = np.concatenate((zero, np.cumsum(x[:, ::-1][:, :tail_n], axis=1)), axis=1)  # the sums of the last j
    return (x.sum(axis=1)[:, None] - tail[:, size - stop]) - head[:, start]
