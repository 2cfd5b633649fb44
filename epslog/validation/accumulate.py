"""The one accumulator of a validation: every metric of every estimate against its reference, fed block by block.

A validation feeds :class:`Accumulator` its log's blocks in order (a log in
memory is one block): each block's estimates, references, ``T_d_ref``
against a driver-torque channel, and the two sides of eqs. (13) and (1b).
Per reference and span (the evaluation window, each segment) it keeps:

- :class:`~epslog.metrics.sums.ErrorSums`, mergeable (the error metrics,
  gain and offset);
- the lag: computed at once (:func:`~epslog.metrics.core.lag`) where one
  block holds the whole span, else streamed (:class:`~epslog.metrics.stream.LagGroup`
  of every pair of the span, each signal interpolated onto the grid and
  transformed once, on the grid points :class:`~epslog.metrics.stream.LagGridStream`
  works out once a block);
- ``in_band`` and ``convergence_s`` (:class:`BandScan`), whose tolerance
  band is a share of the reference's peak over the whole window: known
  before the first block only where it is given or the log is one block.
  Otherwise the band so far (of the peak so far, which only grows) already
  decides most samples: those inside it are inside the final band too, and
  only the others, few where the estimate is any good, are kept to be
  decided once the band is known.  Where they would be too many (an
  estimator far off), :meth:`Accumulator.result` raises :class:`BandsNeeded`
  with the bands, and the caller runs the blocks again with them;
- the traces for the reports' plots (:class:`TraceSamples`: every sample,
  or decimated as they come, min and max per bucket);
- the residuals' moments (:class:`~epslog.references.residuals.ResidualSums`).

One block gives what the whole-log formulas give, bit for bit; many blocks
give it to round-off (tested to 1e-9).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..metrics.core import LagGrid, QuantityMetrics, lag, lag_grid
from ..metrics.names import CONVERGENCE_HOLD_S, METRICS
from ..metrics.stream import LagGridStream, LagGroup
from ..metrics.sums import ConvergenceScan, ErrorSums
from ..references.residuals import ResidualSums, fit_rows
from .blocks import Span, TimeFacts
from .settings import ValidationSettings

#: The name under which ``T_d_ref`` against the ``driver_torque`` channel is tracked beside the quantities.
RECONSTRUCTION = "reconstruction"
#: Most samples a :class:`BandScan` keeps undecided before it gives up (then the bands are needed first).
UNDECIDED_LIMIT = 1 << 17


class BandsNeeded(Exception):
    """Too many samples were left undecided: run the blocks again with these bands (``bands``, by reference)."""

    def __init__(self, bands: dict[str, float]):
        super().__init__("the tolerance bands are needed before the blocks")
        self.bands = bands


class BucketExtremes:
    """``width`` series of the window, every sample or decimated as :meth:`Trace.decimated
    <epslog.validation.result.Trace.decimated>` does (:class:`~epslog.outputs.decimate.MinMaxBuckets`, fed
    the series as they come, block by block).  ``max_points`` ``None`` keeps every sample.
    """

    def __init__(self, n: int, max_points: int | None, width: int):
        from ..outputs.decimate import MinMaxBuckets, buckets_for

        self.n, self.width = n, width
        self.whole: list[tuple[np.ndarray, ...]] | None = [] if max_points is None or n <= max_points else None
        points = max_points if max_points is not None else n
        self.buckets = None if self.whole is not None else MinMaxBuckets(
            n, buckets=buckets_for(max(points, 10), width), width=width)  # fmt: skip
        self.fed = 0

    def add(self, t: np.ndarray, series: tuple[np.ndarray, ...]) -> None:
        """Feed the window's samples that follow: their times and the ``width`` series, each shape (m,)."""
        if self.whole is not None:
            self.whole.append((t, *series))
        else:
            self.buckets.add_columns(self.fed, t, series)
        self.fed += t.size

    def result(self) -> tuple[np.ndarray, np.ndarray]:
        """``(time, values)`` of the kept samples in time order: shapes (k,) and (k, width)."""
        if self.whole is not None:
            if not self.whole:
                return np.empty(0), np.empty((0, self.width))
            parts = [np.concatenate([part[i] for part in self.whole]) for i in range(self.width + 1)]
            return parts[0], np.column_stack(parts[1:])
        kept = self.buckets.result()
        return kept.time, kept.values


class TraceSamples(BucketExtremes):
    """The window's estimate, reference and error (:class:`BucketExtremes` of the three)."""

    def __init__(self, n: int, max_points: int | None):
        super().__init__(n, max_points, 3)

    def add(self, t: np.ndarray, e: np.ndarray, r: np.ndarray, error: np.ndarray | None = None) -> None:
        """Feed the window's samples that follow (``error``: ``e - r``, where the caller has it)."""
        super().add(t, (e, r, e - r if error is None else error))

    def result(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(time, estimate, reference)`` of the kept samples, in time order."""
        if self.whole is not None and len(self.whole) == 1:
            return self.whole[0][:3]
        time, rows = super().result()
        return time, rows[:, 0], rows[:, 1]


class BandScan:
    """``in_band`` and ``convergence_s`` of one error over one span, its band known now or only at the end.

    With ``band`` given, every sample is decided as it comes (an
    :class:`~epslog.metrics.sums.ConvergenceScan` and a count).  Without, each
    block comes with the band so far, a lower bound of the final one: a
    sample inside it is inside for good; the others are kept (their index,
    ``|e|`` and the times of their neighbours, which bound the runs inside
    the band) until :meth:`in_band` and :meth:`convergence_s` get the final
    band.  Once a run of samples inside the band so far lasts ``hold``, the
    convergence is decided by the samples up to it, and later ones are no
    longer kept for it.
    """

    def __init__(self, *, band: float | None, hold: float = CONVERGENCE_HOLD_S, limit: int = UNDECIDED_LIMIT):
        self.band, self.hold, self.limit = band, hold, limit
        self.n_in = self.inside = 0
        self.undecided_in: list[np.ndarray] = []
        self.sure = ConvergenceScan(band=math.inf if band is None else band, hold=hold)
        self.first_index: int | None = None  # the convergence span's first sample
        self.t_first = math.nan
        self.t_last = math.nan  # the last sample fed to the convergence span
        self.last_index = -1
        self.kept: list[np.ndarray] = []  # rows (index, |e|, t_prev, t_next) of the samples left undecided
        self.pending_next = False  # the last kept row waits for the time of the sample after it
        self.count = 0
        self.overflow = False

    def add(self, a: int, t: np.ndarray, abs_error: np.ndarray, *, window: tuple[int, int], scan: tuple[int, int],
            band_now: float) -> None:  # fmt: skip
        """Feed a block (first sample ``a``; ``t`` and ``|e|`` of its samples), its rows ``window`` counted for
        ``in_band`` and ``scan`` for ``convergence_s`` (block-local ``lo, hi``), with the band so far."""
        lo, hi = window
        if hi > lo:
            x = abs_error[lo:hi]
            self.n_in += hi - lo
            bound = self.band if self.band is not None else band_now
            inside = x <= bound
            self.inside += int(np.count_nonzero(inside))
            if self.band is None and not inside.all():
                self._keep_in(x[~inside])
        c0, c1 = scan
        if c1 > c0:
            self._scan(a, t, abs_error, c0, c1, band_now)

    def _keep_in(self, values: np.ndarray) -> None:
        self.count += values.size
        if self.count > self.limit:
            self.overflow = True
            self.undecided_in = []
        elif not self.overflow:
            self.undecided_in.append(values.copy())

    def _scan(self, a: int, t: np.ndarray, abs_error: np.ndarray, c0: int, c1: int, band_now: float) -> None:
        if self.first_index is None:
            self.first_index, self.t_first = a + c0, float(t[c0])
        if self.pending_next:
            self.kept[-1][-1, 3] = t[c0]
            self.pending_next = False
        tracking = self.band is None and math.isnan(self.sure.converged_at) and not self.overflow
        if self.band is None:
            self.sure.band = band_now  # inside the band so far: inside for good
        self.sure.add(t[c0:c1], abs_error[c0:c1])
        if tracking:
            out = np.flatnonzero(~(abs_error[c0:c1] <= band_now)) + c0
            if out.size:
                self.count += out.size
                if self.count > self.limit:
                    self.overflow = True
                    self.kept = []
                else:
                    prev = np.where(out > c0, t[np.maximum(out - 1, 0)], self.t_last)
                    nxt = np.where(out < c1 - 1, t[np.minimum(out + 1, t.size - 1)], math.nan)
                    self.kept.append(np.column_stack((a + out, abs_error[out], prev, nxt)))
                    self.pending_next = bool(out[-1] == c1 - 1)
        self.t_last = float(t[c1 - 1])
        self.last_index = a + c1 - 1

    def in_band(self, band: float) -> float:
        """The share of the window's samples with ``|e| <= band`` (the final band)."""
        if self.n_in == 0:
            return math.nan
        extra = sum(int(np.count_nonzero(x <= band)) for x in self.undecided_in)
        return (self.inside + extra) / self.n_in

    def convergence_s(self, band: float) -> float:
        """The convergence time [s] with the final band (see :class:`~epslog.metrics.sums.ConvergenceScan`)."""
        if self.band is not None:
            return self.sure.convergence_s
        rows = np.concatenate(self.kept) if self.kept else np.empty((0, 4))
        out = rows[rows[:, 1] > band]
        if out.shape[0] == 0:
            return 0.0 if self.first_index is not None else math.nan
        index = out[:, 0].astype(np.int64)
        starts = np.concatenate(([self.t_first], out[:, 3]))
        ends = np.concatenate((out[:, 2], [self.t_last]))
        first_i = np.concatenate(([self.first_index], index + 1))
        last_i = np.concatenate((index - 1, [self.last_index]))
        runs = np.flatnonzero((last_i >= first_i) & (ends - starts >= self.hold))
        return float(starts[runs[0]] - self.t_first) if runs.size else math.nan


@dataclass(eq=False)
class Track:
    """The accumulators of one estimate against one reference, by span (``"window"`` and the segments)."""

    source: str
    quantity: str
    band_of: str
    sums: dict[str, ErrorSums]
    scans: dict[str, BandScan]
    lags: dict[str, float] = field(default_factory=dict)
    trace: TraceSamples | None = None


@dataclass(frozen=True, kw_only=True, eq=False)
class Findings:
    """What an :class:`Accumulator` found (a validation result is made of it).

    Attributes
    ----------
    quantities : dict of str to QuantityMetrics
        Over the window, by quantity.
    segments : dict of str to dict of str to QuantityMetrics
        By segment, by quantity.
    reconstruction : QuantityMetrics or None
        ``T_d_ref`` against the ``driver_torque`` channel, where there is one.
    sources : dict of str to str
        Where each quantity's reference comes from.
    traces : dict of str to (ndarray, ndarray, ndarray)
        By quantity: time, estimate and reference of the window's samples kept for plots.
    residuals : dict of str to EquationResidual
        By equation, over the window.
    bands : dict of str to float
        The tolerance band of each reference.
    """

    quantities: dict[str, QuantityMetrics]
    segments: dict[str, dict[str, QuantityMetrics]]
    reconstruction: QuantityMetrics | None
    sources: dict[str, str]
    traces: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]]
    residuals: dict
    bands: dict[str, float]


class Accumulator:
    """Every metric of a validation over the blocks of a log (see the module docstring).

    Parameters
    ----------
    facts : TimeFacts
        The log's time facts: its spans (window, segments) and their steps.
    settings : ValidationSettings
        The band, tolerances and lag search.
    bands : mapping of str to float, optional
        The tolerance band of each reference where it is known before the
        blocks; the others follow the peak.
    trace_points : int or None
        Samples kept per trace (decimated); ``None``: every sample.
    limit : int
        Most samples one span of one reference leaves undecided.
    one_block : bool
        The log comes as one block: its references' peaks, and so the bands,
        are known before its samples are counted.
    """

    def __init__(self, facts: TimeFacts, settings: ValidationSettings, *, bands: Mapping[str, float] | None = None,
                 trace_points: int | None = None, limit: int = UNDECIDED_LIMIT, one_block: bool = False):  # fmt: skip
        self.facts, self.settings, self.trace_points, self.limit = facts, settings, trace_points, limit
        self.one_block = one_block
        self.spans: dict[str, Span] = {"window": facts.window, **facts.segments}
        self.known = dict(bands or {})
        self.peaks: dict[str, float] = {}
        self.tracks: dict[str, Track] = {}
        self.grids: dict[str, LagGridStream] = {}
        self.groups: dict[str, LagGroup] = {}
        self.residuals: dict[str, ResidualSums] = {}
        self.closing = {k: _gap_shifts(span, facts) for k, span in self.spans.items()}

    def _gap_free(self, k: str, a: int, t: np.ndarray) -> np.ndarray:
        """The block's times (its first sample ``a``) on span ``k``'s clock with its gaps closed (see :func:`_gap_shifts`)."""
        starts, shifts = self.closing[k]
        if starts.size == 0:
            return t
        at = np.searchsorted(starts, np.arange(a, a + t.size), "right") - 1
        return t - np.where(at >= 0, shifts[np.maximum(at, 0)], 0.0)

    def _band_now(self, name: str) -> float:
        if name in self.known:
            return self.known[name]
        return self.settings.band * self.peaks.get(name, 0.0)

    def final_bands(self) -> dict[str, float]:
        """The tolerance band of each reference: given, else the share ``band`` of its peak over the window."""
        out = {}
        for name, peak in self.peaks.items():
            given = self.known.get(name, self.settings.tolerance(name))
            out[name] = given if given is not None else self.settings.band * peak if peak > 0 else self.settings.band
        return out

    def feed(self, a: int, t: np.ndarray, estimates: Mapping[str, np.ndarray],
             references: Mapping[str, tuple[np.ndarray, str, str]], *,
             reconstruction: tuple[str, str, str] | None = None,
             residuals: Mapping[str, tuple[np.ndarray, np.ndarray]] | None = None,
             fits: Mapping[str, tuple[np.ndarray, Sequence[np.ndarray]]] | None = None) -> None:  # fmt: skip
        """Add the block of samples ``a : a + len(t)``.

        ``estimates`` maps each estimated quantity to its values;
        ``references`` each reference's name to ``(values, source, estimated
        quantity)``; ``reconstruction`` names the two references that make
        ``T_d_ref``'s check (``T_d_ref``, the driver-torque channel) and its
        source; ``residuals`` gives each equation's two sides, ``fits`` its
        regression ``(y, X)`` (:func:`~epslog.references.residuals.equation_regressors`).
        All arrays are the block's, shape (m,) (``X``: its columns).
        """
        w = self.spans["window"]
        wlo, whi = max(w.start, a) - a, min(w.stop, a + t.size) - a
        for name, (r, _, _) in references.items():
            if whi > wlo:
                part = r[wlo:whi]
                self.peaks[name] = max(self.peaks.get(name, 0.0), float(part.max()), -float(part.min()))
            else:
                self.peaks.setdefault(name, 0.0)
        if self.one_block:
            self.known = {**self.final_bands(), **self.known}
        signals = {f"est:{q}": v for q, v in estimates.items()}
        signals.update({f"ref:{name}": r for name, (r, _, _) in references.items()})
        pairs = {name: (f"est:{q}", f"ref:{name}", src, name) for name, (_, src, q) in references.items()}
        if reconstruction is not None:
            recon, truth, src = reconstruction
            pairs[RECONSTRUCTION] = (f"ref:{recon}", f"ref:{truth}", src, truth)
        points = self._plan(a, t, pairs)
        for name, (ka, kb, src, band_of) in pairs.items():
            track = self.tracks.get(name) or self._track(name, src, references[kb[4:]][2], band_of)
            self._feed(track, a, t, signals[ka], signals[kb], points, self._band_now(band_of))
        for k, (lo, hi, plan) in points.items():
            group = self.groups.get(k)
            if group is not None and hi > lo:
                group.add(plan, {key: x[lo:hi] for key, x in signals.items() if key in group.series})
        if residuals:
            for eq, (lhs, rhs) in residuals.items():
                if whi > wlo:
                    fit = (fits or {}).get(eq)
                    self.residuals.setdefault(eq, ResidualSums(eq)).add(
                        lhs[wlo:whi], rhs[wlo:whi], fit=None if fit is None else fit_rows(fit, wlo, whi, first=a))

    def _track(self, name: str, source: str, quantity: str, band_of: str) -> Track:
        spans = {"window": self.spans["window"]} if name == RECONSTRUCTION else self.spans
        bands = {k: self.known.get(band_of, self.settings.tolerance(band_of)) for k in spans}
        trace = None if name == RECONSTRUCTION else TraceSamples(self.facts.window.n, self.trace_points)
        track = Track(source=source, quantity=quantity, band_of=band_of,
                      sums={k: ErrorSums() for k in spans},
                      scans={k: BandScan(band=bands[k], limit=self.limit) for k in spans}, trace=trace)  # fmt: skip
        self.tracks[name] = track
        return track

    def _plan(self, a: int, t: np.ndarray, pairs) -> dict[str, tuple[int, int, object]]:
        """Each span's rows of the block, and its lag's grid points (or the whole span's grid, in one block)."""
        out = {}
        for k, span in self.spans.items():
            lo, hi = max(span.start, a) - a, min(span.stop, a + t.size) - a
            if hi <= lo:
                out[k] = (lo, hi, None)
                continue
            closed = self._gap_free(k, a, t)
            if lo == span.start - a and hi == span.stop - a and k not in self.grids:  # the whole span at once
                out[k] = (lo, hi, lag_grid(t[lo:hi], closed=None if closed is t else closed[lo:hi]))
            else:
                grid = self.grids.get(k)
                if grid is None:
                    starts, shifts = self.closing[k]
                    t_end = span.t1 - (float(shifts[-1]) if starts.size else 0.0)
                    grid = self.grids[k] = LagGridStream(t0=span.t0, t_end=t_end, dt=span.step,
                                                         uniform=span.uniform and not starts.size, n=span.n)  # fmt: skip
                    on_span = {name: (ka, kb) for name, (ka, kb, _, _) in pairs.items()
                               if k == "window" or name != RECONSTRUCTION}  # fmt: skip
                    self.groups[k] = LagGroup(grid, max_lag_s=self.settings.max_lag, pairs=on_span)
                out[k] = (lo, hi, grid.plan(closed[lo:hi]))
        return out

    def _feed(self, track: Track, a: int, t, e, r, points, band_now: float) -> None:
        error = e - r
        abs_error = np.abs(error)
        for k, scan in track.scans.items():
            span = self.spans[k]
            lo, hi, plan = points[k]
            c0 = max(0 if k == "window" else span.start, a) - a  # the window's convergence counts from sample 0
            if hi > c0:
                scan.add(a, t, abs_error, window=(lo, hi), scan=(c0, hi), band_now=band_now)
            if hi <= lo:
                continue
            track.sums[k].add(e[lo:hi], r[lo:hi], error=error[lo:hi], abs_error=abs_error[lo:hi])
            if isinstance(plan, LagGrid):  # the span in one block: its lag at once (a streamed one: its group)
                track.lags[k] = lag(t[lo:hi], e[lo:hi], r[lo:hi], max_lag_s=self.settings.max_lag, grid=plan)
            if k == "window" and track.trace is not None:
                track.trace.add(t[lo:hi], e[lo:hi], r[lo:hi], error[lo:hi])

    def result(self) -> Findings:
        """What the blocks fed gave.

        Raises
        ------
        BandsNeeded
            Too many samples were left undecided for some reference; run the
            blocks again with the bands it carries.
        """
        bands = self.final_bands()
        if any(s.overflow for tr in self.tracks.values() for s in tr.scans.values()):
            raise BandsNeeded(bands)
        for k, group in self.groups.items():
            for name, value in group.results().items():
                self.tracks[name].lags[k] = value
        window = {name: self._metrics(tr, "window", bands[tr.band_of]) for name, tr in self.tracks.items()}
        recon = window.pop(RECONSTRUCTION, None)
        segments = {k: {name: self._metrics(tr, k, bands[tr.band_of]) for name, tr in self.tracks.items()
                        if name != RECONSTRUCTION} for k in self.facts.segments}  # fmt: skip
        return Findings(
            quantities=window, segments=segments, reconstruction=recon,
            sources={name: tr.source for name, tr in self.tracks.items() if name != RECONSTRUCTION},
            traces={name: tr.trace.result() for name, tr in self.tracks.items() if tr.trace is not None},
            residuals={eq: r.result() for eq, r in self.residuals.items()}, bands=bands,
        )  # fmt: skip

    def _metrics(self, tr: Track, k: str, band: float) -> QuantityMetrics:
        sums = tr.sums[k]
        values = {m: getattr(sums, m) for m in METRICS if hasattr(sums, m) and m != "in_band"}
        lag_s = tr.lags.get(k, math.nan)
        scan = tr.scans[k]
        return QuantityMetrics(**values, lag_s=lag_s, convergence_s=scan.convergence_s(band), in_band=scan.in_band(band),
                               band=float(band), n=sums.n, peak=sums.peak, range=sums.range)  # fmt: skip


def _gap_shifts(span: Span, facts: TimeFacts) -> tuple[np.ndarray, np.ndarray]:
    """Where the gaps inside ``span`` end, and by how much the time from each on is moved back to close them.

    The lag between an estimate and its reference is searched on a uniform
    grid of the span's median step; over a gap such a grid would hold
    points for all the time no sample was taken (a clock that jumped a day
    ahead makes billions).  Each gap is closed to one median step instead,
    so the grid's points are bounded by the samples, as a gap-free span's
    are.  Returns ``(starts, shifts)``: the restarts ``start < r < stop``
    (sample indices) and the cumulative time moved back from each [s].
    """
    dt = facts.step
    pairs = [(r, end - start) for r, (start, end) in zip(facts.restarts, facts.gaps) if span.start < r < span.stop]
    if not pairs or not math.isfinite(dt):
        return np.empty(0, dtype=np.intp), np.empty(0)
    starts = np.array([r for r, _ in pairs], dtype=np.intp)
    return starts, np.cumsum([max(g - dt, 0.0) for _, g in pairs])
