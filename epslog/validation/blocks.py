"""A log given block by block: its time scanned first, then its blocks with the context the filters need.

The validation (:mod:`epslog.validation.validate`) sees every log as
consecutive blocks (:class:`LogBlocks`): one block, the whole log, for a log
in memory; a file's row groups for a long file whose format has a block
reader (:func:`epslog.io.blocks.open_blocks`).  Before the blocks:

- the time column is read first, alone, twice (:func:`scan_time`): the
  sample count, the gaps (the log's restarts, found as the aligner finds
  them) and the exact median steps that the differentiator's window and the
  lag's grids need (of the whole log, of the evaluation window, of each
  segment; an exact median in two passes, by a histogram of the steps' bit
  patterns, then the values of the one bin it falls in); a log in memory
  has them at once (:func:`memory_facts`);
- each block then comes with the last samples of the block before it and
  the first of the one after (:func:`contexts`), so that the zero-phase
  filters behind the references see around it what they see on the whole
  log.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError
from ..io.blocks import ReadWhole
from ..log import REQUIRED, Log
from ..numerics.stats import median
from ..observers.streams import BlockAccess
from .settings import Segment, ValidationSettings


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
    #: The step before each restart, ``(start, end)`` [s] in the log's time (the gap), in the order of ``restarts``.
    gaps: tuple[tuple[float, float], ...] = ()


class _Steps:
    """Exact median (and extremes) of the steps of one span, in one pass of the time column, or two.

    The first pass counts the steps by bins of their bit patterns and keeps
    the values of one bin, that of the first block's median; where the
    median falls in that bin (a steady clock: nearly always), the first pass
    is enough; else a second pass keeps the values of the bins that hold it.
    """

    SHIFT = 40  # bins of the steps' bit patterns: sign, exponent and the mantissa's top 12 bits

    def __init__(self):
        self.bins: dict[int, int] = {}
        self.count = 0
        self.lo, self.hi = math.inf, -math.inf
        self.want: set[int] = set()
        self.guess: int | None = None
        self.guessed: list[np.ndarray] = []
        self.values: list[tuple[np.ndarray, np.ndarray]] = []
        self.below = 0

    def first(self, steps: np.ndarray) -> None:
        if steps.size == 0:
            return
        keys = steps.view(np.int64) >> self.SHIFT
        if self.guess is None:  # the bin of the first block's median
            self.guess = int(np.array(median(steps)).view(np.int64) >> self.SHIFT)
        self.guessed.append(steps[keys == self.guess])
        lo = int(keys.min())
        if int(keys.max()) - lo < 1 << 16:  # a steady clock's steps fill few bins: counted directly
            counts = np.bincount(keys - lo)
            uk = np.flatnonzero(counts)
            counts = counts[uk]
            uk = uk + lo
        else:
            uk, counts = np.unique(keys, return_counts=True)
        for k, c in zip(uk.tolist(), counts.tolist()):
            self.bins[k] = self.bins.get(k, 0) + c
        self.count += steps.size
        self.lo, self.hi = min(self.lo, float(steps.min())), max(self.hi, float(steps.max()))

    def plan(self) -> bool:
        """Which bins hold the middle ranks; whether the first pass kept them all (no second pass needed)."""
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
        if n == 0 or self.want == {self.guess}:
            kept = np.concatenate(self.guessed) if self.guessed else np.empty(0)
            self.values = [np.unique(kept, return_counts=True)] if kept.size else []
            self.guessed = []
            return True
        self.guessed = []
        return False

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


#: Most steps a first pass keeps as possible gaps before it leaves them to a second pass.
GAP_CANDIDATES = 1 << 16


def scan_time(time_blocks: Callable[[], Iterator[np.ndarray]], *, n: int, skip: float, segments: Sequence[Segment],
              gap_factor: float, source: str) -> TimeFacts:  # fmt: skip
    """The :class:`TimeFacts` of a time column read by ``time_blocks()`` (consecutive blocks, [s]), once or twice.

    A second pass reads it again only where the first could not settle the
    medians (:class:`_Steps`) or the gaps: a step is a gap when it is longer
    than ``gap_factor`` times the median of a sample of the steps (as the
    aligner finds gaps), which is known only at the end, so the first pass
    keeps the steps longer than ``gap_factor`` times half its first block's
    median, and suffices where the sample's median is not below that half.

    Raises
    ------
    ReadWhole
        The time does not increase (the whole-log read names the rows).
    """
    stride = max(1, (n - 1) >> 17)  # the aligner's sample of steps for the gap period
    sampled = np.empty(len(range(0, n - 1, stride)))  # filled in place: no small array left between blocks
    scan = _Scan(facts=TimeFacts(n=n, t0=math.nan, t_end=math.nan, restarts=(), step=math.nan, window=Span(),
                                 segments={s.name: Span() for s in segments}),
                 spans={"": _Steps(), "window": _Steps(), **{s.name: _Steps() for s in segments}})  # fmt: skip
    facts, spans = scan.facts, scan.spans
    taken, candidates, floor = 0, [], None
    for base, ext, steps in scan.blocks(time_blocks, skip, segments):
        if steps.size and not float(steps.min()) > 0:
            raise ReadWhole("time does not increase")
        some = steps[(-base) % stride :: stride] if base >= 0 else steps[::stride]
        sampled[taken : taken + some.size] = some
        taken += some.size
        _span_facts(facts, ext, base, scan.limits)
        if floor is None and steps.size:
            floor = 0.5 * median(steps)
        if candidates is not None and floor is not None:
            big = np.flatnonzero(steps > gap_factor * floor)
            candidates.append((base + 1 + big, ext[big], ext[big + 1]))
            if sum(c[0].size for c in candidates) > GAP_CANDIDATES:
                candidates = None  # too many: the second pass finds the gaps
        for name, acc in spans.items():
            lo, hi = scan.limits.get(name, (-math.inf, math.inf))
            acc.first(steps[(ext[:-1] >= lo) & (ext[1:] <= hi)])
    if scan.pos != n:
        raise ReadWhole(f"{scan.pos} rows read, {n} expected")
    facts.t_end = scan.last
    settled = [acc.plan() for acc in spans.values()]
    period = median(sampled[:taken]) if taken else math.nan
    if candidates is not None and (floor is None or not period < floor) and all(settled):
        restarts, gaps = [], []
        for i, start, end in candidates:
            big = end - start > gap_factor * period  # the steps, as the scan computed them
            restarts.extend(i[big].tolist())
            gaps.extend(zip(start[big].tolist(), end[big].tolist()))
        facts.restarts, facts.gaps = tuple(restarts), tuple(gaps)
    else:
        facts.restarts, facts.gaps = _second_pass(scan, time_blocks, skip, segments, gap_factor * period)
    facts.step = spans[""].median()
    for name, span in [("window", facts.window), *facts.segments.items()]:
        acc = spans[name]
        span.step = acc.median()
        span.uniform = acc.hi - span.step <= 1e-9 * span.step and span.step - acc.lo <= 1e-9 * span.step
    _check_spans(facts, skip, segments, source)
    return facts


@dataclass(eq=False)
class _Scan:
    """A pass over a time column: its blocks with the last time of the one before (the steps across)."""

    facts: TimeFacts
    spans: dict
    limits: dict = field(default_factory=dict)
    pos: int = 0
    last: float | None = None

    def blocks(self, time_blocks, skip: float, segments: Sequence[Segment]):
        """``(index of the first time, the times with the one before, their steps)`` of each block."""
        self.pos, self.last = 0, None
        for t in time_blocks():
            t = np.asarray(t, dtype=np.float64)
            if t.size == 0:
                continue
            if self.last is None:
                self.facts.t0 = float(t[0])
                self.limits = {"window": (self.facts.t0 + skip, math.inf), **{s.name: (s.start, s.end) for s in segments}}
            ext = t if self.last is None else np.concatenate(([self.last], t))
            base = self.pos - (0 if self.last is None else 1)  # global index of ext[0]
            yield base, ext, np.diff(ext)
            self.pos += t.size
            self.last = float(t[-1])


def _second_pass(scan: _Scan, time_blocks, skip: float, segments: Sequence[Segment], threshold: float) -> tuple:
    """The gaps (the samples after steps longer than ``threshold``, and those steps' ``(start, end)``), and the
    medians' bins' values, read again."""
    restarts: list[int] = []
    gaps: list[tuple[float, float]] = []
    unsettled = {name: acc for name, acc in scan.spans.items() if acc.count and not acc.values}
    for base, ext, steps in scan.blocks(time_blocks, skip, segments):
        big = np.flatnonzero(steps > threshold)
        restarts.extend((base + 1 + big).tolist())
        gaps.extend(zip(ext[big].tolist(), ext[big + 1].tolist()))
        for name, acc in unsettled.items():
            lo, hi = scan.limits.get(name, (-math.inf, math.inf))
            acc.second(steps[(ext[:-1] >= lo) & (ext[1:] <= hi)])
    return tuple(restarts), tuple(gaps)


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


#: The optional canonical channels validation reads (the references, the residuals' channels).
CHANNELS = ("rack_force", "motor_velocity", "driver_torque", "shaft_velocity", "rack_force_true")


def contexts(blocks: Callable[[], Iterator[Log]], w: int) -> Iterator[tuple[int, Log, Log | None, Log | None]]:
    """The blocks (at least ``w`` samples but the last) with their first sample's index and ``w`` of context."""
    from ..runtime.memory import HeapWatch

    a, heap = 0, HeapWatch()
    for log, before, after in _with_context(_rechunk(blocks(), w), w):
        log.require(*REQUIRED)
        yield a, log, before, after
        a += len(log)
        heap.block_done()  # the heap's free holes back to the kernel when they add up over a long log


#: The channels filtered with a context around each block (``T_d_ref`` of eq. (1a), the residuals' terms).
FILTERED = ("wheel_velocity", "torsion_bar_torque", "motor_velocity", "motor_torque", "rack_force")


def with_context(log: Log, before: Log | None, after: Log | None, *, a: int, restarts: Sequence[int],
                 channels: Sequence[str] | None = None) -> tuple[Log, int]:  # fmt: skip
    """The block ``log`` (first sample ``a`` of the whole) with its context around it, and the block's offset in it.

    ``restarts`` are the whole log's; those inside the joined piece are given
    to it in its own indices, so that the filters work piecewise between
    gaps as on the whole log.  ``channels``: only these (those the log has)
    are joined; all by default.
    """
    keep = [c for c in (channels if channels is not None else log.channels) if c in log.channels]
    parts = [x for x in (before, log, after) if x is not None]
    if len(parts) > 1:
        x = Log(time=np.concatenate([p.time for p in parts]),
                channels={c: np.concatenate([p.channels[c] for p in parts]) for c in keep}, source=log.source)  # fmt: skip
    else:
        x = Log(time=log.time, channels={c: log.channels[c] for c in keep}, source=log.source)
    x0 = a - (len(before) if before is not None else 0)
    local = tuple(r - x0 for r in restarts if x0 < r < x0 + len(x))
    return Log(time=x.time, channels=x.channels, source=log.source, restarts=local), a - x0


@dataclass(eq=False)
class LogBlocks:
    """A log as consecutive blocks: what a validation reads, and what its estimator may know of the log.

    Attributes
    ----------
    facts : TimeFacts
        Its time column's facts (:func:`scan_time`, :func:`memory_facts`).
    blocks : callable
        ``blocks()``: the blocks in order (each a :class:`~epslog.log.Log`), read anew at each call.
    access : BlockAccess
        What an estimator stream may read of the log (rows, pieces; the arrays where it is in memory).
    whole : Log or None
        The log itself where it is in memory (then its one block).
    checked : bool
        Whether the plausibility checks of the log alone
        (:mod:`epslog.io.plausible`) ran where it was read; a file's block
        reader reads its first block without them.
    """

    facts: TimeFacts
    blocks: Callable[[], Iterator[Log]]
    access: BlockAccess
    whole: Log | None = None
    time_blocks: Callable[[], Iterator[np.ndarray]] | None = None
    checked: bool = True


def corrected_blocks(blocks: LogBlocks, corrections) -> LogBlocks:
    """``blocks`` with the inputs' offsets of ``corrections`` (a :class:`~epslog.references.sensors.SensorCorrections`)
    subtracted from every block and every row the estimator reads."""
    from dataclasses import replace

    offsets = corrections.offsets
    if not any(offsets.values()):
        return blocks
    o1, o2, o3 = (offsets.get(c, 0.0) for c in REQUIRED)

    def fix(rows):
        t, y1, y2, tm = rows
        return t, y1 - o1, y2 - o2, tm - o3

    def each():
        for log in blocks.blocks():
            yield corrections.apply(log)

    a = blocks.access
    access = replace(a, rows=lambda i, j: fix(a.rows(i, j)), unit=None if a.unit is None else (lambda i: fix(a.unit(i))),
                     arrays=None if a.arrays is None else fix(a.arrays))  # fmt: skip
    whole = None if blocks.whole is None else corrections.apply(blocks.whole)
    return LogBlocks(facts=blocks.facts, blocks=each, access=access, whole=whole, time_blocks=blocks.time_blocks,
                     checked=blocks.checked)


def memory_blocks(log: Log, settings: ValidationSettings, *, block: int | None = None, source: str) -> LogBlocks:
    """A log in memory as blocks of ``block`` samples (one block, the whole log, by default)."""
    n = len(log)
    size = n if block is None else block
    facts = memory_facts(log, settings, source=source, spans=size < n)

    def blocks():
        if size >= n:
            yield log
            return
        for a in range(0, n, size):
            yield _slice(log, a, a + size)

    log.require(*REQUIRED)
    access = BlockAccess.of_arrays(log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"],
                                   step=facts.step, restarts=log.restarts, source=source,
                                   unit_size=max(size, 1), recorded=log.recorded)  # fmt: skip
    return LogBlocks(facts=facts, blocks=blocks, access=access, whole=log if size >= n else None,
                     time_blocks=lambda: iter((log.time,)))


def file_blocks(reader, settings: ValidationSettings, *, gap_factor: float, source: str) -> LogBlocks:
    """A file read block by block (an :class:`~epslog.io.blocks.BlockReader`), its time scanned first."""
    facts = scan_time(reader.time_blocks, n=reader.n, skip=settings.skip, segments=settings.segments,
                      gap_factor=gap_factor, source=source)  # fmt: skip

    def unit(i: int):
        log = reader.unit(i)
        return log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"]

    access = BlockAccess(n=facts.n, step=facts.step, restarts=facts.restarts, rows=reader.rows, units=reader.units,
                         unit=unit, source=source)  # fmt: skip
    return LogBlocks(facts=facts, blocks=reader.blocks, access=access, time_blocks=reader.time_blocks, checked=False)


def memory_facts(log: Log, settings: ValidationSettings, *, source: str, spans: bool = True) -> TimeFacts:
    """The :class:`TimeFacts` of a log in memory, with its own restarts (the errors of a scan, too).

    ``spans``: also each span's median step and whether it is uniform, which
    a span fed in several blocks needs for its lag's grid.
    """
    t = log.time
    n = t.size
    steps = np.diff(t)
    restarts = tuple(log.restarts)
    facts = TimeFacts(n=n, t0=float(t[0]), t_end=float(t[-1]), restarts=restarts,
                      step=median(steps) if steps.size else math.nan, window=Span(),
                      segments={s.name: Span() for s in settings.segments},
                      gaps=tuple((float(t[r - 1]), float(t[r])) if 0 < r < n else (float(t[0]),) * 2
                                 for r in restarts))  # fmt: skip
    first = int(np.searchsorted(t, float(t[0]) + settings.skip, "left"))
    facts.window = _span_of(t, first, n, spans)
    for seg in settings.segments:
        i0, i1 = int(np.searchsorted(t, seg.start, "left")), int(np.searchsorted(t, seg.end, "right"))
        facts.segments[seg.name] = _span_of(t, i0, i1, spans)
    _check_spans(facts, settings.skip, settings.segments, source)
    return facts


def _span_of(t: np.ndarray, i0: int, i1: int, steps: bool) -> Span:
    if i1 <= i0:
        return Span()
    span = Span(start=i0, stop=i1, t0=float(t[i0]), t1=float(t[i1 - 1]))
    if steps and i1 - i0 >= 2:
        d = np.diff(t[i0:i1])
        lo, hi = float(d.min()), float(d.max())
        span.step = median(d, overwrite_input=True)
        span.uniform = hi - span.step <= 1e-9 * span.step and span.step - lo <= 1e-9 * span.step
    return span
