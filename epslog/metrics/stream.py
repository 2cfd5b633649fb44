"""The lag metric of a long log, fed block by block in bounded memory.

:func:`epslog.metrics.core.lag` resamples the estimate and the reference
onto a uniform grid and takes the peak of their lagged Pearson curve, whose
cross sums come from FFT blocks whose spectra add up.  :class:`LagSums` does
the same on samples that arrive in order, a block at a time: the grid points
of each block and their weights are worked out once for every signal of a
span (:class:`LagGridStream`) and the signals interpolated as they come (the
same points, weights and operations as
:class:`~epslog.metrics.core.LagGrid`), the cross-spectrum of
each FFT block of the reference is added once the estimate reaches ``max_lag``
past it, and only the first and last ``max_lag`` grid values are kept for the
end sums.  The signals' means are not known before the end, so the blocks are
correlated about provisional offsets (the first values' means) and the sums
corrected to the means at the end, by the bilinear identity
``sum((a - ma)(b - mb)) = sum((a - a0)(b - b0)) - db sum(a - a0) - da sum(b - b0)
+ m da db`` with ``da = ma - a0``, ``db = mb - b0``.  The result equals the
whole-signal one to round-off.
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
        k1 = min(self.m, int(np.floor((t[-1] - self.t0) / self.dt)) + 2)
        grid = self.t0 + self.dt * np.arange(self.next_k, max(k1, self.next_k))
        grid = grid[grid < t[-1]]  # a point on the last sample waits: the next samples may come after it
        self.next_k += grid.size
        cut = int(np.searchsorted(grid, t[0], "left"))  # the points before the block's first sample
        head = empty
        if cut:
            t_prev = self.last[-1]
            head = grid[:cut] - t_prev
            head /= t[0] - t_prev
        rest = grid[cut:]
        index = np.searchsorted(t, rest, "right") - 1
        weight = rest - t[index]
        weight /= t[1:][index] - t[index]
        self.last = np.concatenate((self.last, t[-2:]))[-2:]
        return GridPoints(head, index, weight)

    def finish(self) -> np.ndarray:
        """The weights of the points left once every sample was fed (on the last one), between the last two."""
        grid = self.t0 + self.dt * np.arange(self.next_k, self.m)
        if grid.size == 0 or self.uniform:
            return np.empty(0)
        weight = grid - self.last[0]
        weight /= self.last[1] - self.last[0]
        return weight


class LagSums:
    """Streaming :func:`~epslog.metrics.core.lag` of one signal pair over a span of ``n`` samples.

    Parameters
    ----------
    grid : LagGridStream
        The span's grid (shared by the signal pairs on it).
    max_lag_s : float
        Half-width of the lag search [s].
    offset : float, optional
        What both signals' sums are taken about, close to their means (the
        reference's mean over the span, say) [unit]; by default the means of
        the first grid values, which on a long signal may lie far from the
        whole one's means, and the correction to those then loses digits.
    """

    def __init__(self, grid: LagGridStream, *, max_lag_s: float, offset: float | None = None):
        self.grid = grid
        self.dt, self.m, self.n = grid.dt, grid.m, grid.n
        dt = grid.dt
        self.k = int(min((self.m - 1) // 2, max(1, round(max_lag_s / dt)))) if self.m >= 3 else 0
        k = self.k
        self.size = BLOCK_FFT if BLOCK_FFT - 2 * k >= BLOCK_FFT // 2 else _fft_size(4 * k)
        self.block = self.size - 2 * k
        self.spectrum = np.zeros(self.size // 2 + 1, dtype=np.complex128)
        self.last = (np.empty(0), np.empty(0))  # the last two samples of the estimate and the reference fed
        self.buf_a: list[np.ndarray] = []
        self.buf_b: list[np.ndarray] = []
        self.buf_start = 0  # grid index of the buffers' first value
        self.buf_len = 0
        self.j0 = 0  # the next FFT block of b starts here
        self.off: tuple[float, float] | None = None if offset is None else (float(offset), float(offset))
        self.s = [0.0, 0.0, 0.0, 0.0]  # sum(a - a0), sum((a - a0)^2), the same of b
        self.lo = [math.inf, math.inf]
        self.hi = [-math.inf, -math.inf]
        self.head: list[np.ndarray] = []
        self.head_b: list[np.ndarray] = []
        self.tail = (np.empty(0), np.empty(0))

    def add(self, points: GridPoints | None, estimate: np.ndarray, reference: np.ndarray) -> None:
        """Feed the span's samples that follow (arrays of one shape (m,)), with their ``points`` (:meth:`~LagGridStream.plan`)."""
        e = np.asarray(estimate, dtype=np.float64)
        r = np.asarray(reference, dtype=np.float64)
        if points is None:
            self._grid_values(e, r)
            return
        if e.size == 0:
            return
        values = []
        for x, prev in zip((e, r), self.last):
            parts = []
            if points.head.size:
                lo = prev[-1]
                out = np.full(points.head.size, x[0])
                out -= lo
                out *= points.head
                out += lo
                parts.append(out)
            lo = x[points.index]
            out = x[1:][points.index]  # x[index + 1] without a second index array
            out -= lo
            out *= points.weight
            out += lo
            parts.append(out)
            values.append(np.concatenate(parts) if len(parts) > 1 else parts[0])
        self.last = tuple(np.concatenate((prev, x[-2:]))[-2:] for x, prev in zip((e, r), self.last))
        self._grid_values(*values)

    def _grid_values(self, a: np.ndarray, b: np.ndarray) -> None:
        """Take grid values that follow; correlate every FFT block whose lags are all there."""
        if a.size == 0:
            return
        if self.off is None:
            self.off = (float(a.mean()), float(b.mean()))
        a0, b0 = self.off
        da, db = a - a0, b - b0
        self.s[0] += float(da.sum())
        self.s[1] += float((da * da).sum())
        self.s[2] += float(db.sum())
        self.s[3] += float((db * db).sum())
        self.lo = [min(self.lo[0], float(a.min())), min(self.lo[1], float(b.min()))]
        self.hi = [max(self.hi[0], float(a.max())), max(self.hi[1], float(b.max()))]
        have = sum(h.size for h in self.head)
        if have < self.k:
            self.head.append(a[: self.k - have].copy())
            self.head_b.append(b[: self.k - have].copy())
        if self.k:  # the last k values (copies, not views that would hold the block)
            k = self.k
            self.tail = (np.concatenate((self.tail[0], a[-k:]))[-k:].copy(),
                         np.concatenate((self.tail[1], b[-k:]))[-k:].copy())  # fmt: skip
        self.buf_a.append(da)
        self.buf_b.append(db)
        self.buf_len += a.size
        self._correlate(final=False)

    def _correlate(self, *, final: bool) -> None:
        k, block = self.k, self.block
        if k < 1:
            return
        end = self.buf_start + self.buf_len  # grid index after the last value buffered
        if self.j0 >= self.m or (end < min(self.j0 + block + k, self.m) and not final):
            return
        a = np.concatenate(self.buf_a) if len(self.buf_a) > 1 else self.buf_a[0]
        b = np.concatenate(self.buf_b) if len(self.buf_b) > 1 else self.buf_b[0]
        while self.j0 < self.m:
            j1 = min(self.j0 + block, self.m)
            if end < min(j1 + k, self.m) and not final:
                break
            # a[j0 - k : j1 + k] (zeros outside the signal) against b[j0 : j1]
            seg = np.zeros(self.size)
            lo, hi = max(self.j0 - k, 0), min(j1 + k, end)
            seg[lo - (self.j0 - k) : hi - (self.j0 - k)] = a[lo - self.buf_start : hi - self.buf_start]
            fb = np.fft.rfft(b[self.j0 - self.buf_start : j1 - self.buf_start], self.size)
            np.conjugate(fb, out=fb)
            fb *= np.fft.rfft(seg)
            self.spectrum += fb
            self.j0 = j1
        keep = max(0, self.j0 - k - self.buf_start)  # values before j0 - k are no longer needed
        self.buf_a, self.buf_b = [a[keep:].copy()], [b[keep:].copy()]  # copies: views would hold the whole block
        self.buf_start += keep
        self.buf_len = self.buf_a[0].size

    def result(self) -> float:
        """The lag [s] (as :func:`epslog.metrics.core.lag` gives it), once every sample was fed."""
        weight = self.grid.finish()
        if weight.size:  # the last grid points, on the span's last sample
            values = []
            for x in self.last:
                out = np.full(weight.size, x[1] - x[0])
                out *= weight
                out += x[0]
                values.append(out)
            self._grid_values(*values)
        if self.n < 3 or not (self.hi[0] > self.lo[0] and self.hi[1] > self.lo[1]) or self.k < 1:
            return math.nan
        self._correlate(final=True)
        m, k = self.m, self.k
        a0, b0 = self.off
        sa1, saa1, sb1, sbb1 = self.s
        ma, mb = a0 + sa1 / m, b0 + sb1 / m
        da, db = ma - a0, mb - b0
        s0 = np.fft.irfft(self.spectrum, self.size)[: 2 * k + 1]  # sum (a - a0)(b - b0) over each overlap
        # sums of a - a0 and b - b0 over each overlap: the whole less the |lag| values left out at one end
        a_ends = _end_sums(np.concatenate((*self.head, self.tail[0])), a0, k)
        b_ends = _end_sums(np.concatenate((*self.head_b, self.tail[1])), b0, k)
        ks = np.arange(-k, k + 1)
        j = np.abs(ks)
        later = ks >= 0
        sa_lag = sa1 - np.where(later, a_ends[0][j], a_ends[2][j])
        sb_lag = sb1 - np.where(later, b_ends[2][j], b_ends[0][j])
        sab = s0 - db * sa_lag - da * sb_lag + (m - j) * da * db
        a_sums = (sa1 - m * da, saa1 - 2 * da * sa1 + m * da * da,
                  *_end_sums(np.concatenate((*self.head, self.tail[0])), ma, k))  # fmt: skip
        b_sums = (sb1 - m * db, sbb1 - 2 * db * sb1 + m * db * db,
                  *_end_sums(np.concatenate((*self.head_b, self.tail[1])), mb, k))  # fmt: skip
        return peak_lag(pearson_curve(sab, m, k, a_sums, b_sums), k, self.dt)
