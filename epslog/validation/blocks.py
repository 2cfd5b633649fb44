"""Validation of a long log block by block, in memory that does not grow with the log's length.

:func:`validate_blocks` computes what :func:`epslog.validation.validate_log`
computes, from consecutive blocks of a log (a Parquet file's batches, see
:func:`parquet_blocks`, or slices of a log in memory):

- the time column is read first, alone, twice (:func:`scan_time`): the
  sample count, the gaps (the log's restarts, found as the aligner finds
  them) and the exact median steps that the differentiator's window and the
  lag's grids need (of the whole log, of the evaluation window, of each
  segment; an exact median in two passes, by a histogram of the steps' bit
  patterns, then the values of the one bin it falls in);
- the observers carry their state across blocks
  (:class:`~epslog.observers.run.ObserverStream`);
- the references of a block are computed with one differentiator window of
  the blocks before and after it around it, so that the Savitzky-Golay
  filter sees what it sees on the whole log;
- a first pass over the references alone finds each one's peak over the
  window, the tolerance band of ``in_band`` and ``convergence_s`` being a
  share of it (about a fifth of the time: the blocks are read, and the
  references computed, twice);
- the metrics accumulate per block and span (window, segments):
  :class:`~epslog.metrics.ErrorSums` (merged),
  :class:`~epslog.metrics.sums.ConvergenceScan`, and
  :class:`~epslog.metrics.stream.LagSums` (the lag's cross-spectra, on the
  grid points that :class:`~epslog.metrics.stream.LagGridStream` works out
  once a block for every quantity).

The metrics equal the whole-log ones to round-off (tested to 1e-9).  What a
block holds is about ``block`` samples of each channel, its estimates and
references; the traces for the reports' plots are decimated as they come
(min and max per bucket).  The Kalman filter and smoother run this way on a
log without gaps (:class:`KalmanBlocks`, :class:`SmootherBlocks`).
"""

from __future__ import annotations

import math
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from ..errors import DataError, EpslogWarning
from ..log import REQUIRED, Log
from ..metrics import METRICS, ErrorSums, QuantityMetrics
from ..metrics.names import CONVERGENCE_HOLD_S
from ..metrics.stream import LagGridStream, LagSums
from ..metrics.sums import ConvergenceScan
from ..params import Params
from ..quantities import BESIDE, ESTIMATED
from .settings import DEFAULT_TRACE_POINTS, Segment, ValidationSettings

if TYPE_CHECKING:
    from ..io import ReadOptions

#: Samples per block (a Parquet row group of epslog's own tables).
BLOCK = 131_072

#: Samples between two returns of the allocator's free memory to the kernel (:func:`_contexts`): every block, since the
#: holes its temporaries leave in the heap add up over a long log (the peak of a 6 h log was 12 % above a 1 h
#: one's with a return every 16 blocks, 6 % with one every block), for about 5 % of the time in page faults.
TRIM_EVERY = BLOCK


class NotStreamable(Exception):
    """The log needs the whole-log path (a layout or an option that blocks cannot reproduce)."""


def check_finite(values: np.ndarray, *, source: str, channel: str, what: str, offset: int = 0) -> None:
    """A :class:`DataError` naming the first non-finite value (``offset``: the row of ``values[0]``, 0-based)."""
    bad = np.flatnonzero(~np.isfinite(values))
    if bad.size:
        raise DataError(
            f"{source}: {what} '{channel}', row {int(bad[0]) + 1 + offset}: "
            f"{'missing value' if np.isnan(values[bad[0]]) else repr(float(values[bad[0]]))} "
            f"({bad.size} non-finite value{'s' if bad.size > 1 else ''} in all)"
        )


# --- the time column first ------------------------------------------------------------------------


@dataclass(kw_only=True)
class Span:
    """A run of samples ``[start, stop)`` and the facts of its steps that the lag's grid needs."""

    start: int = -1
    stop: int = -1
    t0: float = math.nan
    t1: float = math.nan
    step: float = math.nan
    uniform: bool = False

    @property
    def n(self) -> int:
        return self.stop - self.start


@dataclass(kw_only=True)
class TimeFacts:
    """What :func:`scan_time` found: samples, restarts, median step, the window's and segments' spans."""

    n: int
    t0: float
    t_end: float
    restarts: tuple[int, ...]
    step: float
    window: Span
    segments: dict[str, Span] = field(default_factory=dict)


class _Steps:
    """Exact median (and extremes) of the steps of one span, over two passes of the time column."""

    SHIFT = 40  # bins of the steps' bit patterns: sign, exponent and the mantissa's top 12 bits

    def __init__(self):
        self.bins: dict[int, int] = {}
        self.count = 0
        self.lo, self.hi = math.inf, -math.inf
        self.want: set[int] = set()
        self.values: list[tuple[np.ndarray, np.ndarray]] = []
        self.below = 0

    def first(self, steps: np.ndarray) -> None:
        if steps.size == 0:
            return
        keys, counts = np.unique(steps.view(np.int64) >> self.SHIFT, return_counts=True)
        for k, c in zip(keys.tolist(), counts.tolist()):
            self.bins[k] = self.bins.get(k, 0) + c
        self.count += steps.size
        self.lo, self.hi = min(self.lo, float(steps.min())), max(self.hi, float(steps.max()))

    def plan(self) -> None:
        """Which bins hold the middle ranks (for the second pass)."""
        n = self.count
        ranks = {n // 2} if n % 2 else {n // 2 - 1, n // 2}
        seen = 0
        for k in sorted(self.bins):  # positive steps: the bit patterns sort as the values
            c = self.bins[k]
            if any(seen <= r < seen + c for r in ranks):
                self.want.add(k)
            elif seen + c <= min(ranks):
                self.below += c
            seen += c

    def second(self, steps: np.ndarray) -> None:
        if steps.size == 0:
            return
        keys = steps.view(np.int64) >> self.SHIFT
        keep = steps[np.isin(keys, list(self.want))]
        if keep.size:
            self.values.append(np.unique(keep, return_counts=True))
            if len(self.values) > 16:
                self._compact()

    def _compact(self) -> None:
        v = np.concatenate([a for a, _ in self.values])
        c = np.concatenate([b for _, b in self.values])
        u, inv = np.unique(v, return_inverse=True)
        self.values = [(u, np.bincount(inv, weights=c).astype(np.int64))]

    def median(self) -> float:
        if self.count == 0:
            return math.nan
        self._compact()
        values, counts = self.values[0]
        cum = self.below + np.cumsum(counts)
        n = self.count

        def at(rank: int) -> float:
            return float(values[int(np.searchsorted(cum, rank, "right"))])

        return at(n // 2) if n % 2 else float((at(n // 2 - 1) + at(n // 2)) / 2.0)


def scan_time(time_blocks: Callable[[], Iterator[np.ndarray]], *, n: int, skip: float, segments: Sequence[Segment],
              gap_factor: float, source: str) -> TimeFacts:  # fmt: skip
    """The :class:`TimeFacts` of a time column read twice by ``time_blocks()`` (consecutive blocks, [s]).

    Raises
    ------
    NotStreamable
        The time does not increase (the whole-log path names the rows).
    """
    from ..numerics.stats import median

    stride = max(1, (n - 1) >> 17)  # the aligner's sample of steps for the gap period
    sampled = np.empty(len(range(0, n - 1, stride)))  # filled in place: no small array left between blocks
    taken = 0
    spans = {"": _Steps(), "window": _Steps(), **{s.name: _Steps() for s in segments}}
    facts = TimeFacts(n=n, t0=math.nan, t_end=math.nan, restarts=(), step=math.nan, window=Span(),
                      segments={s.name: Span() for s in segments})  # fmt: skip
    limits = {}
    for first_pass in (True, False):
        pos, last = 0, None
        period = None if first_pass else median(sampled[:taken]) if taken else math.nan
        restarts: list[int] = []
        for t in time_blocks():
            t = np.asarray(t, dtype=np.float64)
            if t.size == 0:
                continue
            if last is None:
                facts.t0 = float(t[0])
                limits = {"window": (facts.t0 + skip, math.inf), **{s.name: (s.start, s.end) for s in segments}}
            ext = t if last is None else np.concatenate(([last], t))
            base = pos - (0 if last is None else 1)  # global index of ext[0]
            steps = np.diff(ext)
            if first_pass:
                if steps.size and not float(steps.min()) > 0:
                    raise NotStreamable("time does not increase")
                some = steps[(-base) % stride :: stride] if base >= 0 else steps[::stride]
                sampled[taken : taken + some.size] = some
                taken += some.size
                _span_facts(facts, ext, base, limits)
            else:
                restarts.extend((base + 1 + np.flatnonzero(steps > gap_factor * period)).tolist())
            for name, acc in spans.items():
                lo, hi = limits.get(name, (-math.inf, math.inf))
                sel = steps[(ext[:-1] >= lo) & (ext[1:] <= hi)]
                (acc.first if first_pass else acc.second)(sel)
            pos += t.size
            last = float(t[-1])
        if first_pass:
            if pos != n:
                raise NotStreamable(f"{pos} rows read, {n} expected")
            facts.t_end = last
            for acc in spans.values():
                acc.plan()
        else:
            facts.restarts = tuple(restarts)
    facts.step = spans[""].median()
    for name, span in [("window", facts.window), *facts.segments.items()]:
        acc = spans[name]
        span.step = acc.median()
        span.uniform = acc.hi - span.step <= 1e-9 * span.step and span.step - acc.lo <= 1e-9 * span.step
    _check_spans(facts, skip, segments, source)
    return facts


def _span_facts(facts: TimeFacts, ext: np.ndarray, base: int, limits) -> None:
    """Record where the window and the segments start and stop in this block of times."""
    for name, (lo, hi) in limits.items():
        span = facts.window if name == "window" else facts.segments[name]
        inside = np.flatnonzero((ext >= lo) & (ext <= hi))
        if inside.size:
            if span.start < 0:
                span.start, span.t0 = base + int(inside[0]), float(ext[inside[0]])
            span.stop, span.t1 = base + int(inside[-1]) + 1, float(ext[inside[-1]])


def _check_spans(facts: TimeFacts, skip: float, segments: Sequence[Segment], source: str) -> None:
    """The errors of the whole-log path for a window or segment with too few samples."""
    w = facts.window
    if w.start < 0 or w.n < 3:
        count = max(w.n, 0) if w.start >= 0 else 0
        raise DataError(f"{source}: skipping the first {skip:g} s leaves {count} samples "
                        f"(the log lasts {facts.t_end - facts.t0:.3f} s); use a shorter --skip")  # fmt: skip
    for seg in segments:
        s = facts.segments[seg.name]
        count = s.n if s.start >= 0 else 0
        if count < 3:
            raise DataError(f"{source}: segment '{seg.name}' holds {count} sample{'s' if count != 1 else ''} "
                            f"(the log spans {facts.t0:.3f} to {facts.t_end:.3f} s)")  # fmt: skip


# --- blocks with the context the differentiator needs ---------------------------------------------------


def _with_context(blocks: Iterable[Log], context: int) -> Iterator[tuple[Log, Log | None, Log | None]]:
    """Each block with the last ``context`` samples before it and the first ``context`` after it.

    Every block but the last must hold at least ``context`` samples (see :func:`_rechunk`).
    """
    it = iter(blocks)
    before, current, nxt = None, next(it, None), None
    if current is not None:
        nxt = next(it, None)
    while current is not None:
        yield current, before, None if nxt is None else _slice(nxt, 0, context)
        tail = current if before is None or len(current) >= context else _concat([before, current])
        before = _slice(tail, max(0, len(tail) - context), len(tail))
        current, nxt = nxt, (next(it, None) if nxt is not None else None)


def _rechunk(blocks: Iterable[Log], minimum: int) -> Iterator[Log]:
    """The same samples in blocks of at least ``minimum`` (the last one maybe shorter).

    A block that long is passed on as it is (a view of the batch read, no
    copy); shorter ones are joined to the next.
    """
    pending: list[Log] = []
    have = 0
    for log in blocks:
        if not pending and len(log) >= minimum:
            yield log
            continue
        pending.append(log)
        have += len(log)
        if have >= minimum:
            yield _concat(pending) if len(pending) > 1 else pending[0]
            pending, have = [], 0
    if pending:
        yield _concat(pending) if len(pending) > 1 else pending[0]


def _slice(log: Log, a: int, b: int) -> Log:
    return Log(time=log.time[a:b], channels={k: v[a:b] for k, v in log.channels.items()}, source=log.source)


def _concat(logs: Sequence[Log]) -> Log:
    return Log(time=np.concatenate([x.time for x in logs]),
               channels={k: np.concatenate([x.channels[k] for x in logs]) for k in logs[0].channels},
               source=logs[0].source)  # fmt: skip


# --- the validation ----------------------------------------------------------------------------------------


@dataclass(eq=False)
class _Track:
    """The accumulators of one estimate against one reference, by span (``"window"`` and the segments)."""

    source: str
    band: float
    sums: dict[str, ErrorSums]
    lags: dict[str, LagSums]
    scans: dict[str, ConvergenceScan]
    trace: _TraceSamples | None = None


class _TraceSamples:
    """The window's estimate, reference and error decimated as :meth:`epslog.validation.Trace.decimated` does.

    The samples :class:`~epslog.outputs.decimate.MinMaxBuckets` keeps (each
    bucket's first smallest and first largest value of each series, and the
    window's first and last samples), found a block at a time by one
    ``argmin`` and one ``argmax`` per series and bucket of the block rather
    than by its general bookkeeping, which took a fifth of a validation.
    """

    def __init__(self, n: int, max_points: int):
        from ..outputs.decimate import buckets_for

        self.n = n
        self.whole: list[np.ndarray] | None = [] if n <= max_points else None  # every sample: no decimation
        self.size = max(1, -(-n // buckets_for(max_points, 3)))  # samples per bucket
        count = -(-n // self.size)
        self.best = np.empty((count, 3, 2))  # bucket x series x (min, max)
        self.row = np.empty((count, 3, 2, 3))  # the estimate, reference and error at that sample
        self.time = np.empty((count, 3, 2))
        self.index = np.full((count, 3, 2), -1, dtype=np.int64)
        self.ends: dict[int, tuple[float, np.ndarray]] = {}
        self.fed = 0

    def add(self, t: np.ndarray, e: np.ndarray, r: np.ndarray) -> None:
        m, a = t.size, self.fed
        self.fed += m
        if self.whole is not None:
            self.whole.append(np.column_stack((t, e, r)))
            return
        series = (e, r, e - r)
        for i in (0, m - 1):
            if a + i in (0, self.n - 1):
                self.ends[a + i] = (float(t[i]), np.array([x[i] for x in series]))
        for k in range(a // self.size, (a + m - 1) // self.size + 1):
            lo, hi = max(k * self.size - a, 0), min((k + 1) * self.size - a, m)
            for j, x in enumerate(series):
                for side, pick in enumerate((np.argmin, np.argmax)):
                    i = lo + int(pick(x[lo:hi]))
                    v = x[i]
                    if self.index[k, j, side] < 0 or (v < self.best[k, j, side] if side == 0 else
                                                      v > self.best[k, j, side]):  # fmt: skip
                        self.best[k, j, side], self.index[k, j, side], self.time[k, j, side] = v, a + i, t[i]
                        self.row[k, j, side] = (e[i], r[i], series[2][i])

    def result(self):
        """``(time, estimate, reference)`` of the kept samples, in time order."""
        if self.whole is not None:
            rows = np.concatenate(self.whole) if self.whole else np.empty((0, 3))
            return rows[:, 0], rows[:, 1], rows[:, 2]
        ok = self.index >= 0
        index = np.concatenate([self.index[ok], np.fromiter(self.ends, dtype=np.int64, count=len(self.ends))])
        time = np.concatenate([self.time[ok], [v[0] for v in self.ends.values()]])
        rows = np.concatenate([self.row[ok].reshape(-1, 3), np.array([v[1] for v in self.ends.values()]).reshape(-1, 3)])
        index, first = np.unique(index, return_index=True)
        return time[first], rows[first, 0], rows[first, 1]


def _track(source: str, band: float, grids: dict[str, LagGridStream], settings: ValidationSettings, *,
           trace: _TraceSamples | None, offsets: dict[str, float]) -> _Track:  # fmt: skip
    return _Track(source=source, band=band, sums={k: ErrorSums(band=band) for k in grids},
                  lags={k: LagSums(g, max_lag_s=settings.max_lag, offset=offsets.get(k)) for k, g in grids.items()},
                  scans={k: ConvergenceScan(band=band, hold=CONVERGENCE_HOLD_S) for k in grids},
                  trace=trace)  # fmt: skip


def _block_refs(log: Log, params: Params, settings: ValidationSettings, facts: TimeFacts, *, a: int,
                before: Log | None, after: Log | None, source: str):  # fmt: skip
    """The block's references by name (values, source, estimated quantity), and the reference set.

    Each reference is computed on the block with its context, so that the
    differentiator sees what it sees on the whole log, and checked finite.
    """
    from ..references import build_references

    parts = [x for x in (before, log, after) if x is not None]
    x = _concat(parts) if len(parts) > 1 else log
    x0 = a - (len(before) if before is not None else 0)
    restarts = tuple(r - x0 for r in facts.restarts if x0 < r < x0 + len(x))
    refs = build_references(Log(time=x.time, channels=x.channels, source=source, restarts=restarts), params,
                            window_s=settings.deriv_window, polyorder=settings.deriv_order, step=facts.step)  # fmt: skip
    lo, hi = a - x0, a - x0 + len(log)
    out = {}
    named = [(q, refs.references.get(q), q) for q in ESTIMATED] + [(n, r, BESIDE[n]) for n, r in refs.beside.items()]
    for name, ref, quantity in named:
        if ref is not None:
            check_finite(ref.values[lo:hi], source=source, channel=ref.channel or name, what="channel", offset=a)
            out[name] = (ref.values[lo:hi], ref.source, quantity)
    if refs.reconstruction is not None:
        out[RECONSTRUCTION] = (refs.references["driver_torque"].values[lo:hi], refs.reconstruction.source,
                               refs.reconstruction.values[lo:hi])  # fmt: skip
    return out, refs


#: The name under which ``T_d_ref`` against the ``driver_torque`` channel is tracked.
RECONSTRUCTION = "\0reconstruction"


def _contexts(blocks: Callable[[], Iterator[Log]], w: int) -> Iterator[tuple[int, Log, Log | None, Log | None]]:
    """The blocks (at least ``w`` samples but the last) with their first sample's index and ``w`` of context."""
    from ..runtime.workers import release_freed_memory

    a, since = 0, 0
    for log, before, after in _with_context(_rechunk(blocks(), w), w):
        log.require(*REQUIRED)
        yield a, log, before, after
        a += len(log)
        since += len(log)
        if since >= TRIM_EVERY:  # the heap's free holes back to the kernel, or they add up over a long log
            release_freed_memory()
            since = 0


def _bands(blocks, facts: TimeFacts, params: Params, settings: ValidationSettings, w: int, source: str):
    """The tolerance band of each reference, and its mean over each span.

    The band is given, else the share ``settings.band`` of the reference's
    peak over the window.  A first pass over the references alone: the band
    must be known before the errors are counted inside it (``in_band``,
    ``convergence_s``); the means are the offsets the lag's sums are taken
    about (:class:`~epslog.metrics.stream.LagSums`), close to both signals'
    own means, so that their correction to those loses no digits.
    """
    peaks: dict[str, float] = {}
    sums: dict[tuple[str, str], list[float]] = {}
    spans = {"window": facts.window, **facts.segments}
    for a, log, before, after in _contexts(blocks, w):
        refs, _ = _block_refs(log, params, settings, facts, a=a, before=before, after=after, source=source)
        for k, span in spans.items():
            lo, hi = max(span.start, a) - a, min(span.stop, a + len(log)) - a
            if hi <= lo:
                continue
            for name, (r, _, _) in refs.items():
                if name == RECONSTRUCTION:
                    r = refs[name][2]  # T_d_ref, the "estimate" of the reconstruction's check
                elif k == "window":
                    peaks[name] = max(peaks.get(name, 0.0), float(np.max(np.abs(r[lo:hi]))))
                acc = sums.setdefault((name, k), [0.0, 0])
                acc[0] += float(r[lo:hi].sum())
                acc[1] += hi - lo
    bands = {}
    for name, peak in peaks.items():
        band = settings.tolerance(name)
        bands[name] = band if band is not None else settings.band * peak if peak > 0 else settings.band
    if "driver_torque" in bands:
        bands[RECONSTRUCTION] = bands["driver_torque"]
    return bands, {key: total / count for key, (total, count) in sums.items()}


def _feed(tr: _Track, k: str, span: Span, a: int, t, e, r, points) -> None:
    """Add the samples of the block starting at global index ``a`` that lie in span ``k``."""
    n = t.size
    lo, hi = max(span.start, a) - a, min(span.stop, a + n) - a
    c0 = max(0 if k == "window" else span.start, a) - a  # the window's convergence counts from the first sample
    if hi > c0:
        tr.scans[k].add(t[c0:hi], np.abs(e[c0:hi] - r[c0:hi]))
    if hi > lo:
        tr.sums[k].add(e[lo:hi], r[lo:hi])
        tr.lags[k].add(points, e[lo:hi], r[lo:hi])
        if k == "window" and tr.trace is not None:
            tr.trace.add(t[lo:hi], e[lo:hi], r[lo:hi])


def validate_blocks(blocks: Callable[[], Iterator[Log]], facts: TimeFacts, params: Params, *, method: str,
                    settings: ValidationSettings, source: str, trace_points: int = DEFAULT_TRACE_POINTS,
                    estimator=None) -> BlockMetrics:  # fmt: skip
    """:func:`epslog.validation.validate_log`'s metrics of a log given as consecutive blocks (module docstring).

    ``blocks()`` yields the log's blocks in order (each a :class:`Log`);
    ``facts`` is the :func:`scan_time` of its time column.  The traces keep
    at most about ``trace_points`` samples each of the window (min and max
    per bucket, as :meth:`epslog.validation.Trace.decimated`).  ``estimator``
    runs the method over the blocks (its ``run`` as
    :meth:`~epslog.observers.run.ObserverStream.run`); by default the
    observers' :class:`~epslog.observers.run.ObserverStream`.
    """
    from ..observers.run import ObserverStream
    from ..references import window_samples

    if facts.n < 3:
        raise DataError(f"{source}: {facts.n} samples, too few to validate")
    w, _ = window_samples(np.zeros(2), settings.deriv_window, settings.deriv_order, step=facts.step)
    bands, means = _bands(blocks, facts, params, settings, w, source)
    spans = {"window": facts.window, **facts.segments}
    stream = ObserverStream(params, method=method) if estimator is None else estimator
    tracks: dict[str, _Track] = {}
    grids = {k: LagGridStream(t0=s.t0, t_end=s.t1, dt=s.step, uniform=s.uniform, n=s.n) for k, s in spans.items()}
    first = None
    for a, log, before, after in _contexts(blocks, w):
        local = [r - a for r in facts.restarts if a <= r < a + len(log)]
        est = stream.run(log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"],
                         restarts=[0, *local] if a == 0 else local)  # fmt: skip
        for q in ESTIMATED:
            check_finite(getattr(est, q), source=source, channel=q, what="estimate", offset=a)
        refs, first_refs = _block_refs(log, params, settings, facts, a=a, before=before, after=after, source=source)
        first = first_refs if first is None else first
        points = {}
        for k, span in spans.items():
            lo, hi = max(span.start, a) - a, min(span.stop, a + len(log)) - a
            points[k] = grids[k].plan(log.time[lo:hi]) if hi > lo else None
        for name, (r, src, q) in refs.items():
            recon = name == RECONSTRUCTION
            if name not in tracks:
                trace = None if recon else _TraceSamples(facts.window.n, trace_points)
                tracks[name] = _track(src, bands[name], {"window": grids["window"]} if recon else grids, settings,
                                      trace=trace, offsets={k: means.get((name, k)) for k in spans})  # fmt: skip
            e = q if recon else getattr(est, q)
            for k in tracks[name].sums:
                _feed(tracks[name], k, spans[k], a, log.time, e, r, points[k])
    return _result(tracks, facts, first)


#: The methods :func:`validate_blocks` runs: those that stream, and the Kalman filter and smoother on a gap-free
#: log (:class:`KalmanBlocks`, :class:`SmootherBlocks`).
KALMAN = "kalman"


def runs_in_blocks(method: str) -> bool:
    """Whether :func:`validate_blocks` can run ``method``."""
    from ..observers.methods import get_method

    return get_method(method).streams or method in (KALMAN, SMOOTHER)


@dataclass(frozen=True, eq=False)
class _BlockEstimates:
    driver_torque: np.ndarray
    shaft_velocity: np.ndarray
    rack_force: np.ndarray


class KalmanBlocks:
    """The Kalman filter as :func:`validate_blocks`' estimator (:class:`~epslog.observers.kalman.KalmanStream`).

    Its noise levels are those of the whole log, derived from the excerpts
    that :func:`~epslog.observers.kalman.resolve_noise` reads
    (``read(a, b)``: the rows ``a:b`` of the time and the three signals).
    A log with gaps is left to the whole-log path (:class:`NotStreamable`):
    there each segment has a nominal step of its own.
    """

    def __init__(self, params: Params, facts: TimeFacts, read, *, source: str):
        from ..observers.kalman import KalmanStream, noise_from_excerpts

        if facts.restarts:
            raise NotStreamable("the Kalman filter restarts at gaps")
        noise = noise_from_excerpts(read, facts.n, params, source=source)
        self.stream = KalmanStream(params, noise, facts.step)

    def run(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts=()) -> _BlockEstimates:
        out = self.stream.run(time, wheel_velocity, torsion_bar_torque, motor_torque)
        return _BlockEstimates(driver_torque=out[0], shaft_velocity=out[1], rack_force=out[2])


class SmootherBlocks:
    """The RTS smoother as :func:`validate_blocks`' estimator, in bounded memory.

    Before the validation's passes, the smoother's own
    (:class:`~epslog.observers.kalman.SmootherStream`): the filter forward
    over the log's units (its row groups), then each unit from the last
    smoothed; the smoothed estimates go to an unnamed temporary file (24
    bytes a sample: 520 MB for 6 h at 1 kHz, on the disk, not in memory;
    gone when closed or when the process ends, on an error too), from which
    :meth:`run` gives them back in time order.  The noise levels and gaps as
    for :class:`KalmanBlocks`.

    Parameters
    ----------
    unit : callable
        ``unit(i)``: the :class:`Log` of the ``i``-th of ``units`` consecutive pieces of the log.
    """

    def __init__(self, params: Params, facts: TimeFacts, read, *, source: str, unit: Callable[[int], Log],
                 units: int):  # fmt: skip
        import tempfile

        from ..observers.kalman import SmootherStream, noise_from_excerpts

        if facts.restarts:
            raise NotStreamable("the smoother does not smooth across gaps")
        stream = SmootherStream(params, noise_from_excerpts(read, facts.n, params, source=source), facts.step)
        self.file = tempfile.TemporaryFile(prefix="epslog-smoother-")
        self.pos = 0
        try:
            starts = []
            for i in range(units):
                log = unit(i)
                stream.forward(*_signals(log))
                starts.append(self.pos)
                self.pos += len(log)
            for i in reversed(range(units)):
                out = stream.backward(i, *_signals(unit(i)))
                self.file.seek(8 * 3 * starts[i])
                np.ascontiguousarray(out.T).tofile(self.file)
        except BaseException:
            self.close()
            raise
        self.pos = 0

    def run(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts=()) -> _BlockEstimates:
        m = len(time)
        self.file.seek(8 * 3 * self.pos)
        out = np.fromfile(self.file, dtype=np.float64, count=3 * m).reshape(m, 3).T
        self.pos += m
        return _BlockEstimates(driver_torque=out[0], shaft_velocity=out[1], rack_force=out[2])

    def close(self) -> None:
        self.file.close()


def _signals(log: Log):
    return log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"]


#: The Kalman smoother's method name.
SMOOTHER = "smoother"


def _estimator(method: str, params: Params, facts: TimeFacts, read, *, source: str, unit, units: int):
    if method == KALMAN:
        return KalmanBlocks(params, facts, read, source=source)
    if method == SMOOTHER:
        return SmootherBlocks(params, facts, read, source=source, unit=unit, units=units)
    return None


def _validate_with(estimator, blocks, facts: TimeFacts, params: Params, **kwargs) -> BlockMetrics:
    """:func:`validate_blocks` with ``estimator``, closed at the end (on an error too)."""
    try:
        return validate_blocks(blocks, facts, params, estimator=estimator, **kwargs)
    finally:
        if hasattr(estimator, "close"):
            estimator.close()


def _metrics(tr: _Track, k: str) -> QuantityMetrics:
    sums = tr.sums[k]
    values = {m: getattr(sums, m) for m in METRICS if hasattr(sums, m)}
    return QuantityMetrics(**values, lag_s=tr.lags[k].result(), convergence_s=tr.scans[k].convergence_s,
                           band=float(tr.band), n=sums.n, peak=sums.peak, range=sums.range)  # fmt: skip


@dataclass(frozen=True, kw_only=True, eq=False)
class BlockMetrics:
    """What :func:`validate_blocks` computed (:func:`epslog.validation.validate_log` makes its result of it).

    Attributes
    ----------
    window : (float, float)
        The evaluation window [s].
    quantities : dict of str to QuantityMetrics
        Over the window, by quantity.
    references : dict of str to str
        Where each quantity's reference comes from.
    references_set : References
        Those of the first block (their ``missing`` and ``derivative`` hold for the log).
    segments : dict of str to ((float, float), dict of str to QuantityMetrics)
        By segment: its window [s] and metrics.
    reconstruction : QuantityMetrics or None
        ``T_d_ref`` against the ``driver_torque`` channel, where there is one.
    samples, window_samples : int
        In the log and in the window.
    traces : dict of str to (ndarray, ndarray, ndarray)
        By quantity: time, estimate and reference of the window's samples
        kept for plots (decimated, see :func:`validate_blocks`).
    """

    window: tuple[float, float]
    quantities: dict[str, QuantityMetrics]
    references: dict[str, str]
    references_set: object
    segments: dict[str, tuple[tuple[float, float], dict[str, QuantityMetrics]]]
    reconstruction: QuantityMetrics | None
    samples: int
    window_samples: int
    traces: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)


def _result(tracks: dict[str, _Track], facts: TimeFacts, refs) -> BlockMetrics:
    window_m = {name: _metrics(tr, "window") for name, tr in tracks.items()}
    segment_m = {k: {name: _metrics(tr, k) for name, tr in tracks.items() if name != RECONSTRUCTION}
                 for k in facts.segments}  # fmt: skip
    recon_m = window_m.pop(RECONSTRUCTION, None)
    return BlockMetrics(
        window=(facts.window.t0, facts.window.t1),
        quantities=window_m,
        references={q: tr.source for q, tr in tracks.items() if q != RECONSTRUCTION},
        references_set=refs,
        segments={k: ((facts.segments[k].t0, facts.segments[k].t1), segment_m[k]) for k in facts.segments},
        reconstruction=recon_m,
        samples=facts.n,
        window_samples=facts.window.n,
        traces={q: tr.trace.result() for q, tr in tracks.items() if tr.trace is not None},
    )


# --- the sources of blocks -----------------------------------------------------------------------------------


def log_blocks(log: Log, block: int) -> Callable[[], Iterator[Log]]:
    """The blocks of a log in memory (what the tests compare with the whole-log path)."""

    def blocks():
        for a in range(0, len(log), block):
            yield Log(time=log.time[a : a + block], channels={k: v[a : a + block] for k, v in log.channels.items()},
                      source=log.source)  # fmt: skip

    return blocks


def log_rows(log: Log):
    """``read(a, b)`` of a log in memory: the rows ``a:b`` of its time and the observers' three signals."""

    def read(a: int, b: int):
        return tuple(np.ascontiguousarray(x[a:b], dtype=np.float64) for x in
                     (log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"]))  # fmt: skip

    return read


def validate_memory(log: Log, params: Params, *, method: str, settings: ValidationSettings, source: str,
                    block: int) -> BlockMetrics:  # fmt: skip
    """:func:`validate_blocks` of a log in memory, cut into blocks of ``block`` samples (what the tests compare).

    Raises
    ------
    NotStreamable
        The method does not run on this log in blocks (the Kalman filter on a log with gaps).
    """
    facts = memory_facts(log, settings, block)
    estimator = _estimator(method, params, facts, log_rows(log), source=source,
                           unit=lambda i: _slice(log, i * block, (i + 1) * block), units=-(-len(log) // block))
    return _validate_with(estimator, log_blocks(log, block), facts, params, method=method, settings=settings,
                          source=source)  # fmt: skip


def memory_facts(log: Log, settings: ValidationSettings, block: int) -> TimeFacts:
    """The :func:`scan_time` of a log in memory, with its own restarts."""
    facts = scan_time(lambda: (log.time[a : a + block] for a in range(0, len(log), block)), n=len(log),
                      skip=settings.skip, segments=settings.segments, gap_factor=math.inf, source=log.source)  # fmt: skip
    facts.restarts = tuple(log.restarts)
    return facts


#: Parquet logs of fewer rows are validated whole: the block path takes about 1.2 times as long on a one-hour log
#: (the time column's two passes and the references' first pass read and filter the log again) and more on a
#: five-minute one, while the whole-log path's memory grows by about 450 MB an hour at 1 kHz (35 min: 260 MB).
STREAM_ROWS = 1 << 21

#: The canonical channels validation reads.
_CHANNELS = ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force", "motor_velocity", "driver_torque",
             "shaft_velocity", "rack_force_true")  # fmt: skip


def validate_parquet(path: str | Path, params: Params, *, method: str, settings: ValidationSettings,
                     read: ReadOptions | None = None, block: int | None = None, min_rows: int | None = None,
                     trace_points: int = DEFAULT_TRACE_POINTS) -> BlockMetrics | None:  # fmt: skip
    """Validate a Parquet log block by block (its record batches), or ``None`` where it must be read whole.

    ``block`` defaults to :data:`BLOCK`, ``min_rows`` to :data:`STREAM_ROWS`;
    ``trace_points`` as for :func:`validate_blocks`.
    Whole: a file of fewer than ``min_rows`` rows, another format, date-time
    stamps, a resampling ``rate``, ``sort`` or ``fill``, a column with
    empty or non-finite cells (read around or filled over the whole column),
    or the Kalman methods on a log with gaps.
    """
    from ..io import read_options
    from ..io.mapping import as_mapping

    block = BLOCK if block is None else block
    min_rows = STREAM_ROWS if min_rows is None else min_rows
    options = read_options(read, {}, caller="validate")
    options = replace_mapping(options, as_mapping(options.mapping))
    if options.rate is not None or options.sort or options.fill is not None or not runs_in_blocks(method):
        return None
    opened = _open_parquet(Path(path), options, min_rows)
    if opened is None:
        return None
    pf, rows, units, time_column = opened
    from ..align.series import DEFAULT_GAP_FACTOR
    from ..runtime.workers import release_freed_memory

    gap = DEFAULT_GAP_FACTOR if options.gap_factor is None else options.gap_factor

    def batches(columns=None, groups=None):
        # one row group at a time, each read on its own: pyarrow's iter_batches over the whole file keeps
        # buffers of the row groups it has read (its peak grew by ~50 MB an hour of log, each column read)
        for i in range(pf.num_row_groups) if groups is None else groups:
            for batch in pf.read_row_group(i, columns=columns, use_threads=True).to_batches(max_chunksize=block):
                yield _table(batch, str(path), units)

    def times():
        for t in batches([time_column]):
            yield _source(t, options, []).clock.time

    def blocks():
        for t in batches():
            yield _block_log(t, options)

    try:
        facts = scan_time(times, n=rows, skip=settings.skip, segments=settings.segments, gap_factor=gap,
                          source=str(path))  # fmt: skip
        release_freed_memory()  # what the scan left scattered in the heap would add to the blocks' peak
        def group(i):
            return [_block_log(t, options) for t in batches(groups=[i])]

        estimator = _estimator(method, params, facts, _parquet_rows(pf, group), source=str(path),
                               unit=lambda i: _concat(group(i)), units=pf.num_row_groups)  # fmt: skip
        return _validate_with(estimator, blocks, facts, params, method=method, settings=settings, source=str(path),
                              trace_points=trace_points)  # fmt: skip
    except NotStreamable:
        return None


def _parquet_rows(pf, group):
    """``read(a, b)`` of a Parquet log: its rows ``a:b`` (time and the observers' signals), read by row group.

    ``group(i)`` gives the logs of row group ``i``.
    """
    starts = np.cumsum([0] + [pf.metadata.row_group(i).num_rows for i in range(pf.num_row_groups)])

    def read(a: int, b: int):
        first = int(np.searchsorted(starts, a, "right")) - 1
        last = int(np.searchsorted(starts, b, "left"))
        parts = []
        for i in range(first, last):
            parts.extend(group(i))
        log = _concat(parts) if len(parts) > 1 else parts[0]
        lo = a - int(starts[first])
        return log_rows(log)(lo, lo + b - a)

    return read


def _open_parquet(path: Path, options, min_rows: int):
    """The ParquetFile, rows, units and time column of a Parquet log to read in blocks, ``None`` to read it whole.

    Only the schema and the first row group are read: the whole-file source
    would decode the whole time column (170 MB a 6 h log) to say its unit.
    """
    import pyarrow.parquet as pq

    from ..io import find_format
    from ..io.parquet import read_parquet

    fmt = find_format(path)
    if fmt.name != "parquet":
        return None
    fmt.check_options(path, options, options.mapping)
    table = read_parquet(path)
    if table.rows is None or table.rows < min_rows:
        return None
    pf = pq.ParquetFile(path)
    if pf.num_row_groups == 0:
        return None
    units = dict(table.units)
    notes: list[str] = []
    src = _source(_table(pf.read_row_group(0).slice(0, 2).to_batches()[0], str(path), units), options, notes)
    if src.time_unit == "date-time" or notes:
        return None
    return pf, table.rows, units, src.time_column


def replace_mapping(options, mapping):
    from dataclasses import replace

    return replace(options, mapping=mapping)


def _table(batch, source: str, units: dict):
    from ..io.table import Table

    return Table(columns={name: batch.column(i) for i, name in enumerate(batch.schema.names)}, source=source,
                 units=units, rows=batch.num_rows)  # fmt: skip


def _source(table, options, notes):
    from ..io.source import TableSource

    return TableSource.of(table, options, fmt="parquet", notes=notes)


def _block_log(table, options) -> Log:
    """One batch as a :class:`Log`, read as the whole file is; :class:`NotStreamable` where a column has holes."""
    from ..io import log_from_source

    for col in table.columns.values():
        if col.null_count:
            raise NotStreamable("empty cells")
    notes: list[str] = []
    src = _source(table, options, notes)
    for name in src.names():
        values = table.float_column(name) if src.is_numeric(name) else None
        if values is not None and not np.isfinite(values).all():
            raise NotStreamable("non-finite values")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EpslogWarning)
        log = log_from_source(src, options, notes=notes, channels=[c for c in _CHANNELS if c not in REQUIRED])
    if notes or len(log) != table.rows:
        raise NotStreamable("; ".join(notes) or "rows dropped")
    return log
