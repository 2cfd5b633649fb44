"""Error metrics of an estimate against a reference signal, plain numpy.

Every function takes an ``estimate`` and a ``reference`` of one shape ``(n,)``
(float64, the same SI unit) and works on the error ``e = estimate - reference``.
A metric that is undefined for the data (for example R^2 of a constant
reference) is ``nan``; :meth:`QuantityMetrics.to_dict` turns it into ``None``
(JSON ``null``).

Sign conventions
----------------
``bias``
    Mean error ``mean(estimate - reference)``: positive when the estimate is
    too large on average.
``lag_s``
    The delay [s] that best aligns the two by cross-correlation: positive when
    the estimate *lags behind* the reference, i.e. ``estimate(t) ~
    reference(t - lag_s)``.
``convergence_s``
    The time [s], counted from the first sample of the span it is computed on,
    to the first sample from which ``|e|`` stays inside the tolerance band
    ``band`` for at least :data:`~epslog.metrics.names.CONVERGENCE_HOLD_S`
    (1 s) without a break (:class:`~epslog.metrics.sums.ConvergenceScan`).
    ``0`` when the error never leaves the band, ``nan`` (never converged)
    when it never stays inside that long.  A later excursion does not move
    it (``max_abs`` and ``in_band`` show those): counting to the last
    excursion instead made it jump to the log's end wherever the noise
    reaches the band.
``gain``, ``offset``
    The least-squares line ``estimate = gain * reference + offset``: a gain
    away from 1 is a scale error (on the rack force, a wrong ``r_t`` or
    ``J_t``), an offset a constant one.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields

import numpy as np

from ..numerics.stats import median
from .names import CONVERGENCE_HOLD_S, DEFAULT_MAX_LAG
from .sums import CHUNK, ConvergenceScan, ErrorSums


def _pair(estimate: np.ndarray, reference: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    est = np.asarray(estimate, dtype=np.float64)
    ref = np.asarray(reference, dtype=np.float64)
    if est.ndim != 1 or est.shape != ref.shape:
        raise ValueError(f"estimate and reference must have one shape (n,), got {est.shape} and {ref.shape}")
    if est.size == 0:
        raise ValueError("no samples to compute a metric on")
    return est, ref


def _sums(estimate: np.ndarray, reference: np.ndarray, *, band: float = math.inf) -> ErrorSums:
    return ErrorSums.of(*_pair(estimate, reference), band=band)


def rmse(estimate: np.ndarray, reference: np.ndarray) -> float:
    """Root-mean-square error ``sqrt(mean(e^2))``, in the signals' unit."""
    return _sums(estimate, reference).rmse


def mae(estimate: np.ndarray, reference: np.ndarray) -> float:
    """Mean absolute error ``mean(|e|)``, in the signals' unit."""
    return _sums(estimate, reference).mae


def max_abs_error(estimate: np.ndarray, reference: np.ndarray) -> float:
    """Largest absolute error ``max(|e|)``, in the signals' unit."""
    return _sums(estimate, reference).max_abs


def bias(estimate: np.ndarray, reference: np.ndarray) -> float:
    """Mean error ``mean(estimate - reference)`` (positive: the estimate is too large)."""
    return _sums(estimate, reference).bias


def nrmse(estimate: np.ndarray, reference: np.ndarray) -> float:
    """RMSE over the reference's peak-to-peak range ``max(ref) - min(ref)`` [-]; ``nan`` for a constant reference."""
    return _sums(estimate, reference).nrmse


def nrmse_peak(estimate: np.ndarray, reference: np.ndarray) -> float:
    """RMSE over the reference's peak magnitude ``max(|ref|)`` [-]; ``nan`` for a zero reference.

    This is the normalisation of the accuracy targets ("RMSE within 3 % of
    max |T_d|").
    """
    return _sums(estimate, reference).nrmse_peak


def r2(estimate: np.ndarray, reference: np.ndarray) -> float:
    """Coefficient of determination ``1 - sum(e^2) / sum((ref - mean(ref))^2)``; ``nan`` for a constant reference."""
    return _sums(estimate, reference).r2


def pearson(estimate: np.ndarray, reference: np.ndarray) -> float:
    """Pearson correlation coefficient; ``nan`` when either signal is constant."""
    return _sums(estimate, reference).pearson


def in_band(estimate: np.ndarray, reference: np.ndarray, *, band: float) -> float:
    """Share of samples with ``|e| <= band`` [-], between 0 and 1."""
    return _sums(estimate, reference, band=band).in_band


def convergence_time(time: np.ndarray, estimate: np.ndarray, reference: np.ndarray, *, band: float,
                     hold: float = CONVERGENCE_HOLD_S) -> float:  # fmt: skip
    """Time [s] from ``time[0]`` until ``|e| <= band`` first holds for ``hold`` seconds without a break.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Sample times [s], increasing.
    estimate, reference : ndarray, shape (n,)
        The signals.
    band : float
        Half-width of the tolerance band, in the signals' unit.
    hold : float
        How long the error must stay inside it [s].

    Returns
    -------
    float
        ``time[k] - time[0]`` for the first sample ``k`` from which the
        error stays inside the band until at least ``time[k] + hold``;
        ``0.0`` if every error is inside; ``nan`` if no such run exists (the
        estimate never converged).
    """
    est, ref = _pair(estimate, reference)
    t = np.asarray(time, dtype=np.float64)
    if t.shape != est.shape:
        raise ValueError(f"time has shape {t.shape}, the signals {est.shape}")
    return _scan(t, est, ref, 0, est.size, band=band, hold=hold).convergence_s


def _scan(t: np.ndarray, est: np.ndarray, ref: np.ndarray, i0: int, i1: int, *, band: float,
          hold: float = CONVERGENCE_HOLD_S) -> ConvergenceScan:  # fmt: skip
    """The :class:`ConvergenceScan` of samples ``i0:i1``, a chunk at a time (it stops once converged)."""
    scan = ConvergenceScan(band=float(band), hold=hold)
    for c in range(i0, i1, CHUNK):
        d = min(c + CHUNK, i1)
        scan.add(t[c:d], np.abs(est[c:d] - ref[c:d]))
        if not math.isnan(scan.converged_at):
            break
    return scan


@dataclass(frozen=True, kw_only=True, eq=False)
class LagGrid:
    """The uniform grid that :func:`lag` resamples signals of one time base onto.

    Made by :func:`lag_grid` once for a time base and used for every signal
    on it: the median step and the interpolation weights are worked out
    once rather than once per signal.

    Attributes
    ----------
    dt : float
        Grid step [s]: the median sample step of the time base.
    n : int
        Samples of the time base it was made for.
    index : ndarray of intp, shape (m,), or None
        For grid point ``k``, the sample ``j`` with ``time[j] <= grid[k] <
        time[j + 1]`` (``j = n - 2`` for a last point on ``time[-1]``);
        ``None`` where the time base is uniform already (the signals are
        used as they are).
    weight : ndarray, shape (m,), or None
        ``(grid[k] - time[j]) / (time[j + 1] - time[j])``.
    """

    dt: float
    n: int
    index: np.ndarray | None = None
    weight: np.ndarray | None = None

    def resample(self, x: np.ndarray) -> np.ndarray:
        """``x`` (shape ``(n,)``) linearly interpolated onto the grid (as ``numpy.interp``, to round-off)."""
        x = np.asarray(x, dtype=np.float64)
        if x.shape != (self.n,):
            raise ValueError(f"the grid was made for {self.n} samples, the signal has shape {x.shape}")
        if self.index is None:
            return x
        lo = x[self.index]
        out = x[1:][self.index]  # x[index + 1] without a second index array
        out -= lo
        out *= self.weight
        out += lo
        return out


def lag_grid(time: np.ndarray, *, closed: np.ndarray | None = None) -> LagGrid:
    """The :class:`LagGrid` of ``time`` (shape ``(n,)``, increasing, ``n >= 2``) [s].

    ``closed``: the same samples' times with the log's gaps closed (shape
    ``(n,)``), which the grid then spans: its step is still the median of
    ``time``'s, its points bounded by the samples rather than by the time
    the clock jumped over.
    """
    t = np.asarray(time, dtype=np.float64)
    steps = np.diff(t)
    lo, hi = float(steps.min()), float(steps.max())
    dt = median(steps, overwrite_input=True)
    if hi - dt <= 1e-9 * dt and dt - lo <= 1e-9 * dt:
        return LagGrid(dt=dt, n=t.size)
    if closed is not None:
        t = np.asarray(closed, dtype=np.float64)
    grid = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1)
    index = np.searchsorted(t, grid, "right") - 1
    np.clip(index, 0, t.size - 2, out=index)  # the last grid point may sit on time[-1]
    weight = grid - t[index]
    weight /= t[1:][index] - t[index]
    return LagGrid(dt=dt, n=t.size, index=index, weight=weight)


def _fft_size(m: int) -> int:
    """The smallest ``2**i * 3**j * 5**k >= m``."""
    best = 1 << max(0, int(m - 1).bit_length())
    p5 = 1
    while p5 < best:
        p35 = p5
        while p35 < best:
            q = p35
            while q < m:
                q *= 2
            best = min(best, q)
            p35 *= 3
        p5 *= 5
    return best


#: Transform length of the blocks of :func:`cross_correlation`: a block's
#: transforms stay in a core's cache (two processes on two cores share one
#: last-level cache; one long transform per signal does not fit in it).
BLOCK_FFT = 16_384


def cross_correlation(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """``c[k + max_lag] = sum_n a[n + k] * b[n]`` for ``k = -max_lag .. max_lag`` (FFT).

    The same as ``numpy.correlate(a, b, 'full')`` restricted to those lags,
    in O(n log n).  ``b`` is cut into blocks of ``L = BLOCK_FFT - 2 max_lag``
    samples; each block is correlated with the ``L + 2 max_lag`` samples of
    ``a`` around it by transforms of :data:`BLOCK_FFT` points, long enough
    that the circular correlation does not wrap around within the lags, and
    the blocks' cross-spectra add up (one inverse transform at the end).
    Where ``max_lag`` is too long for such blocks, or the signals short, one
    pair of transforms of ``n + max_lag`` points (rounded up to a size with
    no prime factor above 5) does it.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    return _correlate(a, b, max_lag, 0.0, 0.0)


def _correlate(a: np.ndarray, b: np.ndarray, max_lag: int, a_off: float, b_off: float) -> np.ndarray:
    """:func:`cross_correlation` of ``a - a_off`` with ``b - b_off``, each block shifted as it is transformed."""
    n = a.size
    block = BLOCK_FFT - 2 * max_lag
    if block < BLOCK_FFT // 2 or n <= 2 * BLOCK_FFT:
        size = _fft_size(n + max_lag)
        full = np.fft.irfft(np.fft.rfft(a - a_off, size) * np.conj(np.fft.rfft(b - b_off, size)), size)
        return full[np.arange(-max_lag, max_lag + 1) % size]  # full[k mod size] = sum_n a[n+k] b[n]
    # block j: b[j0 : j0 + L] and a[j0 - K : j0 + L + K] (zeros outside the signal); in the
    # circular correlation of the two, index d holds sum_m a[j0 - K + m + d] b[j0 + m]: lag d - K.
    spectrum = np.zeros(BLOCK_FFT // 2 + 1, dtype=np.complex128)
    seg = np.zeros(BLOCK_FFT)
    for j0 in range(0, n, block):
        j1 = min(j0 + block, n)
        lo, hi = max(j0 - max_lag, 0), min(j1 + max_lag, n)
        seg[:] = 0.0
        np.subtract(a[lo:hi], a_off, out=seg[lo - (j0 - max_lag) : hi - (j0 - max_lag)])
        fb = np.fft.rfft(b[j0:j1] - b_off, BLOCK_FFT)
        np.conjugate(fb, out=fb)
        fb *= np.fft.rfft(seg)
        spectrum += fb
    return np.fft.irfft(spectrum, BLOCK_FFT)[: 2 * max_lag + 1]


def _deviation_sums(x: np.ndarray, m: float) -> tuple[float, float]:
    """``sum(x - m)`` and ``sum((x - m)**2)``, chunk by chunk."""
    s = ss = 0.0
    for i in range(0, x.size, CHUNK):
        d = x[i : i + CHUNK] - m
        s += float(d.sum())
        ss += float((d * d).sum())
    return s, ss


def _end_sums(x: np.ndarray, m: float, count: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Sums of ``x - m`` and of its square over the first and over the last ``j`` samples, ``j = 0 .. count``."""
    head = x[:count] - m
    tail = x[::-1][:count] - m
    zero = np.zeros(1)
    return (np.concatenate((zero, np.cumsum(head))), np.concatenate((zero, np.cumsum(head * head))),
            np.concatenate((zero, np.cumsum(tail))), np.concatenate((zero, np.cumsum(tail * tail))))  # fmt: skip


def lagged_pearson(a: np.ndarray, b: np.ndarray, max_lag: int) -> np.ndarray:
    """Pearson correlation of ``a[n + k]`` with ``b[n]`` over their overlap, ``k = -max_lag .. max_lag``.

    The cross sums over each overlap come from :func:`cross_correlation`
    (of the signals less their means, for round-off), the sums of each
    signal and of its square from the whole signal's less those of the
    ``|k|`` samples the overlap leaves out at one end, so the whole curve
    costs O(n log n).  A lag whose overlap is constant in either signal
    gets ``-inf``.
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    n = a.size
    if not 0 <= max_lag < n or b.size != n:
        raise ValueError(f"need two signals of one length above max_lag, got {a.size}, {b.size} and {max_lag}")
    ma, mb = float(np.mean(a)), float(np.mean(b))
    sab = _correlate(a, b, max_lag, ma, mb)
    sa_all, saa_all = _deviation_sums(a, ma)
    sb_all, sbb_all = _deviation_sums(b, mb)
    return pearson_curve(sab, n, max_lag, (sa_all, saa_all, *_end_sums(a, ma, max_lag)),
                         (sb_all, sbb_all, *_end_sums(b, mb, max_lag)))  # fmt: skip


def pearson_curve(sab: np.ndarray, n: int, max_lag: int, a_sums, b_sums) -> np.ndarray:
    """The lagged Pearson curve of :func:`lagged_pearson` from its sums.

    ``sab`` holds the cross sums of the two signals less their means over
    each lag's overlap; ``a_sums`` and ``b_sums`` are each ``(s, ss, head,
    head2, tail, tail2)``: the sum of the signal less its mean and of its
    square over all ``n`` samples, and those over the first and the last
    ``j`` samples, ``j = 0 .. max_lag`` (:func:`_end_sums`).
    """
    sa_all, saa_all, a_head, a2_head, a_tail, a2_tail = a_sums
    sb_all, sbb_all, b_head, b2_head, b_tail, b2_tail = b_sums
    ks = np.arange(-max_lag, max_lag + 1)
    j = np.abs(ks)
    later = ks >= 0  # lag k >= 0: a[k:] against b[:n - k]; k < 0: a[:n + k] against b[-k:]
    sa = sa_all - np.where(later, a_head[j], a_tail[j])
    saa = saa_all - np.where(later, a2_head[j], a2_tail[j])
    sb = sb_all - np.where(later, b_tail[j], b_head[j])
    sbb = sbb_all - np.where(later, b2_tail[j], b2_head[j])
    m = (n - j).astype(np.float64)
    cov = sab - sa * sb / m
    var = (saa - sa * sa / m) * (sbb - sb * sb / m)
    ok = var > 1e-24 * np.maximum(saa * sbb, 1e-300)
    out = np.full(ks.size, -np.inf)
    out[ok] = cov[ok] / np.sqrt(var[ok])
    return out


def lag(
    time: np.ndarray,
    estimate: np.ndarray,
    reference: np.ndarray,
    *,
    max_lag_s: float = DEFAULT_MAX_LAG,
    grid: LagGrid | None = None,
) -> float:
    """Delay [s] of the estimate behind the reference, by cross-correlation.

    The signals are resampled onto a uniform grid with the median sample
    step if the time base is not regular.  For each lag within
    ``+-max_lag_s`` (and at most half the samples, so that the two always
    overlap by half), the Pearson correlation of the overlapping parts is
    computed (:func:`lagged_pearson`: a normalised cross-correlation, free
    of the bias of a plain sum towards short overlaps and zero lag); the lag
    is its peak (the smallest lag among equal peaks), refined to a fraction
    of a sample by a parabola through the peak and its neighbours.

    ``grid``, the :func:`lag_grid` of ``time``, saves working it out again
    for each pair of signals on one time base.

    Returns
    -------
    float
        Positive when the estimate lags behind the reference
        (``estimate(t) ~ reference(t - lag)``), negative when it leads;
        ``nan`` when either signal is constant or there are fewer than 3
        samples.
    """
    est, ref = _pair(estimate, reference)
    t = np.asarray(time, dtype=np.float64)
    if t.shape != est.shape:
        raise ValueError(f"time has shape {t.shape}, the signals {est.shape}")
    if est.size < 3:
        return math.nan
    if grid is None:
        grid = lag_grid(t)
    elif grid.n != t.size:
        raise ValueError(f"the grid was made for {grid.n} samples, time has {t.size}")
    dt, e, r = grid.dt, grid.resample(est), grid.resample(ref)
    if not (e.max() > e.min() and r.max() > r.min()):
        return math.nan
    k_max = int(min((e.size - 1) // 2, max(1, round(max_lag_s / dt))))
    if k_max < 1:
        return math.nan
    return peak_lag(lagged_pearson(e, r, k_max), k_max, dt)


def peak_lag(c: np.ndarray, k_max: int, dt: float) -> float:
    """The lag [s] of the peak of a lagged Pearson curve ``c`` (lags ``-k_max .. k_max`` of step ``dt``), refined.

    The smallest lag among equal peaks, moved by a parabola through the peak
    and its neighbours; ``nan`` if no lag has a correlation.
    """
    best = float(np.max(c))
    if not np.isfinite(best):
        return math.nan
    ks = np.arange(-k_max, k_max + 1)
    ties = np.flatnonzero(c >= best - 1e-9)  # round-off of the FFT sums is about 1e-12 to 1e-10
    i = int(ties[np.argmin(np.abs(ks[ties]))])
    shift = float(ks[i])
    if 0 < i < c.size - 1 and np.isfinite(c[i - 1]) and np.isfinite(c[i + 1]):
        y0, y1, y2 = c[i - 1], c[i], c[i + 1]
        den = y0 - 2.0 * y1 + y2
        if den < 0:
            shift += float(np.clip(0.5 * (y0 - y2) / den, -0.5, 0.5))
    return shift * dt


@dataclass(frozen=True, kw_only=True)
class QuantityMetrics:
    """The error metrics of one estimated quantity over one evaluation window.

    Attributes
    ----------
    rmse, mae, max_abs, bias : float
        In the quantity's SI unit (see :data:`epslog.metrics.names.METRICS`).
    nrmse : float
        RMSE over the reference's peak-to-peak range [-].
    nrmse_peak : float
        RMSE over the reference's largest magnitude [-].
    r2, pearson : float
        [-]; ``nan`` for a constant reference.
    lag_s : float
        [s], positive when the estimate lags behind the reference.
    gain : float
        Slope of the least-squares line ``estimate = gain * reference + offset`` [-].
    offset : float
        Its intercept [unit].
    convergence_s : float
        [s] from the start of the span; ``nan`` if never converged.
    in_band : float
        Share of the window's samples inside the band [-].
    band : float
        Half-width of the tolerance band used [unit].
    n : int
        Number of samples in the window.
    peak : float
        ``max |reference|`` over the window [unit].
    range : float
        Peak-to-peak range of the reference over the window [unit].
    """

    rmse: float
    mae: float
    max_abs: float
    bias: float
    nrmse: float
    nrmse_peak: float
    r2: float
    pearson: float
    lag_s: float
    gain: float = math.nan
    offset: float = math.nan
    convergence_s: float
    in_band: float
    band: float
    n: int
    peak: float
    range: float

    def value(self, metric: str) -> float | None:
        """The value of ``metric``, ``None`` if undefined (``nan``)."""
        v = getattr(self, metric)
        return None if isinstance(v, float) and math.isnan(v) else v

    def to_dict(self) -> dict[str, float | int | None]:
        """JSON-ready: the metrics first, ``nan`` as ``None``."""
        out = {}
        for key, v in asdict(self).items():
            out[key] = None if isinstance(v, float) and not math.isfinite(v) else v
        return out

    @classmethod
    def from_dict(cls, data: dict) -> QuantityMetrics:
        """Inverse of :meth:`to_dict` (``None`` back to ``nan``)."""
        values = {}
        for f in fields(cls):
            v = data.get(f.name)
            values[f.name] = int(v) if f.name == "n" else (math.nan if v is None else float(v))
        return cls(**values)


def compute_metrics(
    time: np.ndarray,
    estimate: np.ndarray,
    reference: np.ndarray,
    *,
    band: float,
    window: tuple[float, float] | None = None,
    max_lag_s: float = DEFAULT_MAX_LAG,
    grid: LagGrid | None = None,
) -> QuantityMetrics:
    """All metrics of ``estimate`` against ``reference``.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Sample times [s], increasing.
    estimate, reference : ndarray, shape (n,)
        The signals, one SI unit.
    band : float
        Half-width of the tolerance band [unit] (``in_band``, ``convergence_s``).
    window : (float, float), optional
        ``(t0, t1)`` [s], inclusive: the samples the metrics are computed on.
        The convergence time is computed from ``time[0]`` to ``t1`` (the
        span before ``t0`` is the transient it measures).  All samples if
        omitted.
    max_lag_s : float
        Half-width of the lag search [s].
    grid : LagGrid, optional
        The :func:`lag_grid` of the window's sample times, where several
        signals share them (worked out here if omitted).

    Returns
    -------
    QuantityMetrics
    """
    t = np.asarray(time, dtype=np.float64)
    est, ref = _pair(estimate, reference)
    if t.shape != est.shape:
        raise ValueError(f"time has shape {t.shape}, the signals {est.shape}")
    i0, i1 = _window_indices(t, window)
    ew, rw = est[i0:i1], ref[i0:i1]
    sums = ErrorSums.of(ew, rw, band=band)
    return QuantityMetrics(
        rmse=sums.rmse,
        mae=sums.mae,
        max_abs=sums.max_abs,
        bias=sums.bias,
        nrmse=sums.nrmse,
        nrmse_peak=sums.nrmse_peak,
        r2=sums.r2,
        pearson=sums.pearson,
        lag_s=lag(t[i0:i1], ew, rw, max_lag_s=max_lag_s, grid=grid),
        gain=sums.gain,
        offset=sums.offset,
        convergence_s=_scan(t, est, ref, 0, i1, band=band).convergence_s,  # counted from time[0]: the transient
        in_band=sums.in_band,
        band=float(band),
        n=sums.n,
        peak=sums.peak,
        range=sums.range,
    )


def _window_indices(t: np.ndarray, window: tuple[float, float] | None) -> tuple[int, int]:
    """``(i0, i1)``: the samples ``t[i0:i1]`` within ``window`` (inclusive), all of them for ``None``."""
    if window is None:
        i0, i1 = 0, t.size
    else:  # time increases: the window is one run of samples
        i0, i1 = int(np.searchsorted(t, window[0], "left")), int(np.searchsorted(t, window[1], "right"))
    if i1 <= i0:
        raise ValueError(f"no samples in the window {window}")
    return i0, i1
