"""The sums the error metrics are made of, and each metric's formula, once.

:class:`ErrorSums` accumulates, over the samples of an estimate and its
reference, the count, the sums of the error ``e = estimate - reference``, of
``|e|`` and of ``e^2``, the largest ``|e|``, the extremes of the reference,
the means of both signals with their sums of squared deviations and their
co-deviation, and the samples inside the tolerance band.  Each metric
(:attr:`ErrorSums.rmse`, :attr:`~ErrorSums.r2`, ...) is one function of these
sums; the functions of :mod:`epslog.metrics.core` (``rmse(estimate,
reference)``, ...) and :func:`~epslog.metrics.core.compute_metrics` both use
them.

The sums can be built block by block (:meth:`ErrorSums.add`) and merged
(:meth:`ErrorSums.merge`): the sums of a log are those of its blocks, in
order, so that a long log can be validated in bounded memory.  The second
moments are kept about the running means and merged by the pairwise
formulas of Chan, Golub and LeVeque, not as raw sums of squares: a signal
with a large offset (a rack force of several kN) keeps its digits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Samples per chunk of :meth:`ErrorSums.add`: a chunk and its temporaries stay in a core's own cache, so
#: that a pass reads the signals from memory once, not once per operation (two processes on two cores share
#: one memory bus).
CHUNK = 16_384


@dataclass(kw_only=True, eq=False)
class ErrorSums:
    """Mergeable sums of an estimate against a reference over a run of samples.

    Attributes
    ----------
    band : float
        Half-width of the tolerance band [unit] (``inf``: every finite error is inside).
    n : int
        Samples.
    sum_e, sum_abs, sum_e2 : float
        ``sum(e)`` [unit], ``sum(|e|)`` [unit], ``sum(e^2)`` [unit^2].
    max_abs : float
        ``max(|e|)`` [unit]; ``-inf`` while empty.
    ref_min, ref_max : float
        Extremes of the reference [unit]; ``inf`` and ``-inf`` while empty.
    mean_est, mean_ref : float
        Means of the estimate and of the reference [unit].
    m2_est, m2_ref : float
        Sums of squared deviations from those means [unit^2].
    c_er : float
        ``sum((estimate - mean_est) (reference - mean_ref))`` [unit^2].
    inside : int
        Samples with ``|e| <= band``.
    last_outside : int
        Position, counted from the first sample of these sums, of the last
        sample with ``|e| > band``; -1 if there is none.
    """

    band: float = math.inf
    n: int = 0
    sum_e: float = 0.0
    sum_abs: float = 0.0
    sum_e2: float = 0.0
    max_abs: float = -math.inf
    ref_min: float = math.inf
    ref_max: float = -math.inf
    mean_est: float = 0.0
    mean_ref: float = 0.0
    m2_est: float = 0.0
    m2_ref: float = 0.0
    c_er: float = 0.0
    inside: int = 0
    last_outside: int = -1

    @classmethod
    def of(cls, estimate: np.ndarray, reference: np.ndarray, *, band: float = math.inf) -> ErrorSums:
        """The sums of two arrays of shape (n,) (float64, one unit)."""
        return cls(band=float(band)).add(estimate, reference)

    def add(self, estimate: np.ndarray, reference: np.ndarray, *, error: np.ndarray | None = None,
            abs_error: np.ndarray | None = None) -> ErrorSums:  # fmt: skip
        """Add the samples that follow, arrays of one shape (m,); returns ``self``.

        The samples are taken :data:`CHUNK` at a time; within a chunk the
        moments are taken about the chunk's own means, then merged.
        ``error`` and ``abs_error``, ``estimate - reference`` and its
        magnitude where the caller has them already.
        """
        est = np.asarray(estimate, dtype=np.float64)
        ref = np.asarray(reference, dtype=np.float64)
        if est.ndim != 1 or est.shape != ref.shape:
            raise ValueError(f"estimate and reference must have one shape (n,), got {est.shape} and {ref.shape}")
        if error is None or abs_error is None:
            error = est - ref
            abs_error = np.abs(error)
        for c in range(0, est.size, CHUNK):
            d = slice(c, c + CHUNK)
            self._add_chunk(est[d], ref[d], error[d], abs_error[d])
        return self

    def _add_chunk(self, ec: np.ndarray, rc: np.ndarray, e: np.ndarray, a: np.ndarray) -> None:
        m = ec.size
        self.sum_e += float(e.sum())
        self.sum_e2 += float((e * e).sum())
        self.sum_abs += float(a.sum())
        self.max_abs = _larger(self.max_abs, float(a.max()))
        if self.band == math.inf and math.isfinite(self.sum_abs):  # every error is finite, and so inside
            self.inside += m
        else:
            self.inside += int(np.count_nonzero(a <= self.band))
            out = np.flatnonzero(a > self.band)
            if out.size:
                self.last_outside = self.n + int(out[-1])
        self.ref_min = _smaller(self.ref_min, float(rc.min()))
        self.ref_max = _larger(self.ref_max, float(rc.max()))
        m_est, m_ref = float(ec.sum()) / m, float(rc.sum()) / m
        da, db = ec - m_est, rc - m_ref
        self._merge_moments(m, m_est, m_ref, float((da * da).sum()), float((db * db).sum()), float((da * db).sum()))

    def _merge_moments(self, m: int, m_est: float, m_ref: float, m2_est: float, m2_ref: float, c_er: float) -> None:
        """Merge the count, means and second moments of ``m`` samples that follow (pairwise formulas)."""
        n = self.n + m
        if self.n == 0:
            self.mean_est, self.mean_ref, self.m2_est, self.m2_ref, self.c_er = m_est, m_ref, m2_est, m2_ref, c_er
        else:
            d_est, d_ref = m_est - self.mean_est, m_ref - self.mean_ref
            f = self.n * m / n
            self.m2_est += m2_est + d_est * d_est * f
            self.m2_ref += m2_ref + d_ref * d_ref * f
            self.c_er += c_er + d_est * d_ref * f
            self.mean_est += d_est * m / n
            self.mean_ref += d_ref * m / n
        self.n = n

    def merge(self, other: ErrorSums) -> ErrorSums:
        """Add the sums of the samples that follow these (``other``, same band); returns ``self``."""
        if other.band != self.band and not (math.isnan(other.band) and math.isnan(self.band)):
            raise ValueError(f"cannot merge sums with the bands {self.band} and {other.band}")
        if other.n == 0:
            return self
        if other.last_outside >= 0:
            self.last_outside = self.n + other.last_outside
        self.sum_e += other.sum_e
        self.sum_e2 += other.sum_e2
        self.sum_abs += other.sum_abs
        self.max_abs = _larger(self.max_abs, other.max_abs)
        self.inside += other.inside
        self.ref_min = _smaller(self.ref_min, other.ref_min)
        self.ref_max = _larger(self.ref_max, other.ref_max)
        self._merge_moments(other.n, other.mean_est, other.mean_ref, other.m2_est, other.m2_ref, other.c_er)
        return self

    # --- the metrics, each one formula of the sums ----------------------------------

    @property
    def rmse(self) -> float:
        """Root-mean-square error ``sqrt(mean(e^2))`` [unit]."""
        return math.sqrt(self.sum_e2 / self.n)

    @property
    def mae(self) -> float:
        """Mean absolute error ``mean(|e|)`` [unit]."""
        return self.sum_abs / self.n

    @property
    def bias(self) -> float:
        """Mean error ``mean(estimate - reference)`` [unit]."""
        return self.sum_e / self.n

    @property
    def range(self) -> float:
        """Peak-to-peak range of the reference ``max(ref) - min(ref)`` [unit]."""
        return self.ref_max - self.ref_min

    @property
    def peak(self) -> float:
        """Largest magnitude of the reference ``max(|ref|)`` [unit]."""
        return max(self.ref_max, -self.ref_min)

    @property
    def nrmse(self) -> float:
        """RMSE over :attr:`range` [-]; ``nan`` for a constant reference."""
        span = self.range
        return self.rmse / span if span > 0 else math.nan

    @property
    def nrmse_peak(self) -> float:
        """RMSE over :attr:`peak` [-]; ``nan`` for a zero reference."""
        peak = self.peak
        return self.rmse / peak if peak > 0 else math.nan

    @property
    def r2(self) -> float:
        """Coefficient of determination ``1 - sum(e^2) / sum((ref - mean(ref))^2)`` [-]; ``nan`` if ref is constant."""
        return 1.0 - self.sum_e2 / self.m2_ref if self.m2_ref > 0 else math.nan

    @property
    def pearson(self) -> float:
        """Pearson correlation of the estimate with the reference [-]; ``nan`` when either is constant."""
        den = math.sqrt(self.m2_est * self.m2_ref)
        return float(np.clip(self.c_er / den, -1.0, 1.0)) if den > 0 else math.nan

    @property
    def in_band(self) -> float:
        """Share of the samples with ``|e| <= band`` [-]."""
        return self.inside / self.n

    @property
    def gain(self) -> float:
        """Slope of the least-squares line ``estimate = gain * reference + offset`` [-]; ``nan`` if ref is constant.

        Far from 1 on the rack force, it points at a wrong ``r_t`` or ``J_t``
        rather than at noise: a scale error of the estimate.
        """
        return self.c_er / self.m2_ref if self.m2_ref > 0 else math.nan

    @property
    def offset(self) -> float:
        """Intercept of that line, ``mean(estimate) - gain * mean(reference)`` [unit]; ``nan`` if ref is constant."""
        g = self.gain
        return self.mean_est - g * self.mean_ref if g == g else math.nan


def _larger(a: float, b: float) -> float:
    """``max(a, b)``, but ``nan`` if either is: a nan sample makes the extreme undefined, as numpy's ``max``."""
    return b if b > a or b != b else a


def _smaller(a: float, b: float) -> float:
    """``min(a, b)``, ``nan`` if either is."""
    return b if b < a or b != b else a


@dataclass(kw_only=True, eq=False)
class ConvergenceScan:
    """The convergence time of an error, fed chunk by chunk in time order.

    The error has converged at the first sample from which ``|e| <= band``
    holds without a break for at least ``hold`` seconds (the time from that
    sample to the last one of the run inside the band); ``convergence_s`` is
    that sample's time less the span's first.  A span whose every error is
    inside the band converged at once (0, however short the span).  Where no
    run lasts ``hold``, the estimate never converged: ``nan``, not the time of
    a last excursion, which on a noisy error near the band lands anywhere,
    often at the log's end.

    Attributes
    ----------
    band : float
        Half-width of the band [unit].
    hold : float
        The time [s] the error must stay inside it.
    start : float
        Time of the span's first sample [s] (``nan`` until fed).
    run_start : float
        Start [s] of the run inside the band open at the last sample fed
        (``nan``: the last sample was outside).
    converged_at : float
        Start [s] of the first run that lasted ``hold`` (``nan`` while none did).
    all_inside : bool
        Whether every sample fed was inside the band.
    """

    band: float
    hold: float
    start: float = math.nan
    run_start: float = math.nan
    converged_at: float = math.nan
    all_inside: bool = True

    def add(self, time: np.ndarray, abs_error: np.ndarray) -> ConvergenceScan:
        """Feed the samples that follow: their times [s] and ``|e|``, shape (m,); returns ``self``."""
        t = np.asarray(time, dtype=np.float64)
        if t.size == 0:
            return self
        if math.isnan(self.start):
            self.start = float(t[0])
        if not math.isnan(self.converged_at):
            return self
        out = np.flatnonzero(~(np.asarray(abs_error) <= self.band))
        if out.size:
            self.all_inside = False
        # the runs inside the band: between the outside samples, the first one maybe continuing an open run
        starts = np.concatenate(([0], out + 1))
        ends = np.concatenate((out, [t.size]))
        full = ends > starts
        starts, ends = starts[full], ends[full]
        if starts.size == 0:
            self.run_start = math.nan
            return self
        first = t[starts]
        if starts[0] == 0 and not math.isnan(self.run_start):
            first[0] = self.run_start
        done = np.flatnonzero(t[ends - 1] - first >= self.hold)
        if done.size:
            self.converged_at = float(first[done[0]])
            return self
        self.run_start = float(first[-1]) if ends[-1] == t.size else math.nan
        return self

    @property
    def convergence_s(self) -> float:
        """The convergence time [s] of what was fed (see the class docstring)."""
        if self.all_inside:
            return 0.0 if not math.isnan(self.start) else math.nan
        return self.converged_at - self.start
