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
- the metrics accumulate: :class:`~epslog.metrics.ErrorSums` (merged),
  :class:`~epslog.metrics.stream.LagSums` (the lag's cross-spectra), and the
  error ``e`` of every sample is written to a temporary file (8 bytes a
  sample and quantity, removed at the end, on an error too) since the
  tolerance band of ``in_band`` and ``convergence_s`` is a share of the
  reference's peak, known only at the end; they are counted from that file
  once the band is known.

The metrics equal the whole-log ones to round-off (tested to 1e-9).  What a
block holds is about ``block`` samples of each channel, its estimates and
references; the reports get no traces (plots) of a log validated this way.
"""

from __future__ import annotations

import math
import tempfile
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import ExitStack
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .errors import DataError, EpslogWarning
from .log import REQUIRED, Log
from .metrics import METRICS, ErrorSums, QuantityMetrics
from .metrics.names import CONVERGENCE_HOLD_S
from .metrics.stream import LagSums
from .metrics.sums import ConvergenceScan
from .params import Params
from .quantities import BESIDE, ESTIMATED
from .settings import Segment, ValidationSettings

if TYPE_CHECKING:
    from .io import ReadOptions

#: Samples per block (a Parquet row group of epslog's own tables).
BLOCK = 131_072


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
    from .stats import median

    stride = max(1, (n - 1) >> 17)  # the aligner's sample of steps for the gap period
    sampled: list[np.ndarray] = []
    spans = {"": _Steps(), "window": _Steps(), **{s.name: _Steps() for s in segments}}
    facts = TimeFacts(n=n, t0=math.nan, t_end=math.nan, restarts=(), step=math.nan, window=Span(),
                      segments={s.name: Span() for s in segments})  # fmt: skip
    limits = {}
    for first_pass in (True, False):
        pos, last = 0, None
        period = None if first_pass else median(np.concatenate(sampled)) if sampled else math.nan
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
                sampled.append(steps[(-base) % stride :: stride] if base >= 0 else steps[::stride])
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


def _rechunk(blocks: Iterable[Log], size: int) -> Iterator[Log]:
    """The same samples in blocks of exactly ``size`` (the last one shorter)."""
    pending: list[Log] = []
    have = 0
    for log in blocks:
        pending.append(log)
        have += len(log)
        if have >= size:
            whole = _concat(pending) if len(pending) > 1 else pending[0]
            cut = have - have % size
            for a in range(0, cut, size):
                yield _slice(whole, a, a + size)
            rest = _slice(whole, cut, have)
            pending, have = ([rest] if len(rest) else []), len(rest)
    if have:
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
    """The accumulators of one estimate against one reference."""

    source: str
    spill: object
    window: ErrorSums
    lag: LagSums
    segments: dict[str, tuple[ErrorSums, LagSums]]


def _lag_sums(span: Span, settings: ValidationSettings) -> LagSums:
    return LagSums(t0=span.t0, t_end=span.t1, dt=span.step, uniform=span.uniform, n=span.n, max_lag_s=settings.max_lag)


def _feed(sums: ErrorSums, lag: LagSums, span: Span, a: int, t, e, r) -> None:
    """Add the samples of the block starting at global index ``a`` that lie in ``span``."""
    lo, hi = max(span.start, a) - a, min(span.stop, a + t.size) - a
    if hi > lo:
        sums.add(e[lo:hi], r[lo:hi])
        lag.add(t[lo:hi], e[lo:hi], r[lo:hi])


def _block_pairs(log: Log, est, params: Params, settings: ValidationSettings, facts: TimeFacts, *, a: int,
                 before: Log | None, after: Log | None, source: str):  # fmt: skip
    """The block's (estimate, reference, source) by quantity, the references, and T_d_ref against the channel."""
    from .references import build_references
    parts = [x for x in (before, log, after) if x is not None]
    x = _concat(parts) if len(parts) > 1 else log
    x0 = a - (len(before) if before is not None else 0)
    restarts = tuple(r - x0 for r in facts.restarts if x0 < r < x0 + len(x))
    refs = build_references(Log(time=x.time, channels=x.channels, source=source, restarts=restarts), params,
                            window_s=settings.deriv_window, polyorder=settings.deriv_order, step=facts.step)  # fmt: skip
    lo, hi = a - x0, a - x0 + len(log)
    pairs = {}
    for q in ESTIMATED:
        ref = refs.references.get(q)
        if ref is not None:
            check_finite(ref.values[lo:hi], source=source, channel=ref.channel or q, what="channel", offset=a)
            pairs[q] = (getattr(est, q), ref.values[lo:hi], ref.source)
    for name, ref in refs.beside.items():
        check_finite(ref.values[lo:hi], source=source, channel=ref.channel or name, what="channel", offset=a)
        pairs[name] = (getattr(est, BESIDE[name]), ref.values[lo:hi], ref.source)
    recon = None
    if refs.reconstruction is not None:
        recon = (refs.reconstruction.values[lo:hi], refs.references["driver_torque"].values[lo:hi],
                 refs.reconstruction.source)  # fmt: skip
    return pairs, refs, recon


def validate_blocks(blocks: Callable[[], Iterator[Log]], facts: TimeFacts, params: Params, *, method: str,
                    settings: ValidationSettings, source: str, block: int = BLOCK) -> BlockMetrics:  # fmt: skip
    """:func:`epslog.validation.validate_log`'s metrics of a log given as consecutive blocks (module docstring).

    ``blocks()`` yields the log's blocks in order (each a :class:`Log`);
    ``facts`` is the :func:`scan_time` of its time column.
    """
    from .observers.run import ObserverStream
    from .references import window_samples

    if facts.n < 3:
        raise DataError(f"{source}: {facts.n} samples, too few to validate")
    w, _ = window_samples(np.zeros(2), settings.deriv_window, settings.deriv_order, step=facts.step)
    stream = ObserverStream(params, method=method)
    tracks: dict[str, _Track] = {}
    first = None
    with tempfile.TemporaryDirectory(prefix="epslog-validate-") as tmp, ExitStack() as files:
        spill_time = files.enter_context(open(Path(tmp) / "time", "wb"))
        a = 0
        for log, before, after in _with_context(_rechunk(blocks(), max(block, w)), w):
            log.require(*REQUIRED)
            local = [r - a for r in facts.restarts if a <= r < a + len(log)]
            est = stream.run(log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"],
                             restarts=[0, *local] if a == 0 else local)  # fmt: skip
            for q in ESTIMATED:
                check_finite(getattr(est, q), source=source, channel=q, what="estimate", offset=a)
            pairs, refs, recon = _block_pairs(log, est, params, settings, facts, a=a, before=before, after=after,
                                              source=source)  # fmt: skip
            if first is None:
                first = refs
            if recon is not None:
                pairs["\0reconstruction"] = recon
            for name, (e, r, src) in pairs.items():
                if name not in tracks:
                    spill = files.enter_context(open(Path(tmp) / f"e{len(tracks)}", "wb"))
                    tracks[name] = _Track(source=src, spill=spill,
                                          window=ErrorSums(), lag=_lag_sums(facts.window, settings),
                                          segments={k: (ErrorSums(), _lag_sums(s, settings))
                                                    for k, s in facts.segments.items()})  # fmt: skip
                tr = tracks[name]
                (e - r).tofile(tr.spill)
                _feed(tr.window, tr.lag, facts.window, a, log.time, e, r)
                for k, (sums, lag) in tr.segments.items():
                    _feed(sums, lag, facts.segments[k], a, log.time, e, r)
            log.time.tofile(spill_time)
            a += len(log)
        files.close()
        return _result(tracks, facts, first, tmp, settings=settings)


def _band(tr: _Track, name: str, settings: ValidationSettings) -> float:
    band = settings.tolerance(name)
    if band is None:
        peak = tr.window.peak
        band = settings.band * peak if peak > 0 else settings.band
    return band


def _band_counts(path: Path, time_path: Path, band: float, spans: dict[str, Span], n: int) -> dict[str, tuple]:
    """By span: (samples inside the band, convergence time), read back from the error's file a chunk at a time."""
    scans = {k: ConvergenceScan(band=band, hold=CONVERGENCE_HOLD_S) for k in spans}
    inside = dict.fromkeys(spans, 0)
    chunk = 1 << 20
    with open(path, "rb") as fe, open(time_path, "rb") as ft:
        for a in range(0, n, chunk):
            e = np.abs(np.fromfile(fe, dtype=np.float64, count=chunk))
            t = np.fromfile(ft, dtype=np.float64, count=chunk)
            b = a + e.size
            for k, span in spans.items():
                # the window's convergence is counted from the log's first sample, a segment's from its own
                c0 = 0 if k == "window" else span.start
                lo, hi = max(c0, a) - a, min(span.stop, b) - a
                if hi > lo:
                    scans[k].add(t[lo:hi], e[lo:hi])
                lo = max(span.start, a) - a
                if hi > lo:
                    inside[k] += int(np.count_nonzero(e[lo:hi] <= band))
    return {k: (inside[k], scans[k].convergence_s) for k in spans}


def _metrics(sums: ErrorSums, lag: LagSums, band: float, counts: tuple[int, float]) -> QuantityMetrics:
    values = {m: getattr(sums, m) for m in METRICS if hasattr(sums, m) and m not in ("in_band",)}
    return QuantityMetrics(**values, lag_s=lag.result(), convergence_s=counts[1], in_band=counts[0] / sums.n,
                           band=float(band), n=sums.n, peak=sums.peak, range=sums.range)  # fmt: skip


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
    """

    window: tuple[float, float]
    quantities: dict[str, QuantityMetrics]
    references: dict[str, str]
    references_set: object
    segments: dict[str, tuple[tuple[float, float], dict[str, QuantityMetrics]]]
    reconstruction: QuantityMetrics | None
    samples: int
    window_samples: int


def _result(tracks, facts: TimeFacts, refs, tmp: str, *, settings) -> BlockMetrics:
    spans = {"window": facts.window, **facts.segments}
    window_m, segment_m, bands = {}, {k: {} for k in facts.segments}, {}
    for i, (name, tr) in enumerate(tracks.items()):
        recon = name == "\0reconstruction"
        band = bands["driver_torque"] if recon else _band(tr, name, settings)
        bands[name] = band
        counts = _band_counts(Path(tmp) / f"e{i}", Path(tmp) / "time", band,
                              {"window": facts.window} if recon else spans, facts.n)  # fmt: skip
        window_m[name] = _metrics(tr.window, tr.lag, band, counts["window"])
        if not recon:
            for k, (sums, lag) in tr.segments.items():
                segment_m[k][name] = _metrics(sums, lag, band, counts[k])
    recon_m = window_m.pop("\0reconstruction", None)
    return BlockMetrics(
        window=(facts.window.t0, facts.window.t1),
        quantities=window_m,
        references={q: tr.source for q, tr in tracks.items() if q[0] != "\0"},
        references_set=refs,
        segments={k: ((facts.segments[k].t0, facts.segments[k].t1), segment_m[k]) for k in facts.segments},
        reconstruction=recon_m,
        samples=facts.n,
        window_samples=facts.window.n,
    )


# --- the sources of blocks -----------------------------------------------------------------------------------


def log_blocks(log: Log, block: int) -> Callable[[], Iterator[Log]]:
    """The blocks of a log in memory (what the tests compare with the whole-log path)."""

    def blocks():
        for a in range(0, len(log), block):
            yield Log(time=log.time[a : a + block], channels={k: v[a : a + block] for k, v in log.channels.items()},
                      source=log.source)  # fmt: skip

    return blocks


def memory_facts(log: Log, settings: ValidationSettings, block: int) -> TimeFacts:
    """The :func:`scan_time` of a log in memory, with its own restarts."""
    facts = scan_time(lambda: (log.time[a : a + block] for a in range(0, len(log), block)), n=len(log),
                      skip=settings.skip, segments=settings.segments, gap_factor=math.inf, source=log.source)  # fmt: skip
    facts.restarts = tuple(log.restarts)
    return facts


#: Logs of fewer rows are validated whole: the block path holds memory flat but takes about 6 times as long
#: (the lag's grid interpolated per quantity and block, the error written to a file and read back), so it is
#: kept for the logs whose whole-log validation would need more than about 1 GB (2.3 h at 1 kHz).
STREAM_ROWS = 1 << 23

#: The canonical channels validation reads.
_CHANNELS = ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force", "motor_velocity", "driver_torque",
             "shaft_velocity", "rack_force_true")  # fmt: skip


def validate_parquet(path: str | Path, params: Params, *, method: str, settings: ValidationSettings,
                     read: ReadOptions | None = None, block: int | None = None,
                     min_rows: int | None = None) -> BlockMetrics | None:  # fmt: skip
    """Validate a Parquet log block by block (its record batches), or ``None`` where it must be read whole.

    ``block`` defaults to :data:`BLOCK`, ``min_rows`` to :data:`STREAM_ROWS`.
    Whole: a file of fewer than ``min_rows`` rows, another format, date-time
    stamps, a resampling ``rate``, ``sort`` or ``fill``, or a column with
    empty or non-finite cells (read around or filled over the whole column).
    """
    from .io import open_source, read_options
    from .mapping import as_mapping
    from .observers.methods import get_method

    block = BLOCK if block is None else block
    min_rows = STREAM_ROWS if min_rows is None else min_rows
    options = read_options(read, {}, caller="validate")
    options = replace_mapping(options, as_mapping(options.mapping))
    if options.rate is not None or options.sort or options.fill is not None or not get_method(method).streams:
        return None
    notes: list[str] = []
    src = open_source(path, options, notes=notes)
    try:
        table = getattr(src, "table", None)
        if src.format != "parquet" or table is None or table.rows is None or table.rows < min_rows \
                or src.time_unit == "date-time" or notes:  # fmt: skip
            return None
        rows, units = table.rows, dict(table.units)
        time_column = src.time_column
    finally:
        src.close()
    import pyarrow.parquet as pq

    from .align.series import DEFAULT_GAP_FACTOR

    pf = pq.ParquetFile(path)
    gap = DEFAULT_GAP_FACTOR if options.gap_factor is None else options.gap_factor

    def batches(columns=None):
        for batch in pf.iter_batches(batch_size=block, columns=columns, use_threads=True):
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
        return validate_blocks(blocks, facts, params, method=method, settings=settings, source=str(path), block=block)
    except NotStreamable:
        return None


def replace_mapping(options, mapping):
    from dataclasses import replace

    return replace(options, mapping=mapping)


def _table(batch, source: str, units: dict):
    from .io.table import Table

    return Table(columns={name: batch.column(i) for i, name in enumerate(batch.schema.names)}, source=source,
                 units=units, rows=batch.num_rows)  # fmt: skip


def _source(table, options, notes):
    from .io.source import TableSource

    return TableSource.of(table, options, fmt="parquet", notes=notes)


def _block_log(table, options) -> Log:
    """One batch as a :class:`Log`, read as the whole file is; :class:`NotStreamable` where a column has holes."""
    from .io import log_from_source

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
