"""Signals on their own clocks, and their alignment onto the one time base of a :class:`~epslog.log.Log`.

A reader hands over each channel as a :class:`Series`: values in SI units on
a :class:`Clock` (its sample times).  Channels of one table share one clock;
MCAP topics and MDF data groups each have their own, at their own rates.
:func:`align` then

1. checks each clock: finite, strictly increasing (or, with ``sort=True``,
   sorts it and drops duplicate timestamps, with a warning);
2. checks the values: NaN or infinite values in a required channel are an
   error naming the channel and the first row, unless a fill policy is given;
3. finds the gaps of each channel: steps longer than ``gap_factor`` times
   the channel's median sample period;
4. picks the time base: the clock itself when every channel is on one clock
   (the samples are used as they are), else the timestamps of
   ``wheel_velocity`` or a regular grid at ``rate`` Hz, restricted to the span
   all channels cover (nothing is extrapolated) and without the instants that
   fall inside a gap of any channel;
5. interpolates every channel linearly onto it, and sets
   :attr:`Log.restarts <epslog.log.Log.restarts>` to the first sample after
   each gap, so that the observers restart there instead of integrating
   across;
6. keeps, for every channel it resampled, the samples as they came in
   :attr:`Log.recorded <epslog.log.Log.recorded>` (the arrays it read, not
   copies: channels of one clock share its time array), for the estimators
   that take each sample at its own instant.  A log whose channels share
   one clock has none.

What was done is recorded in ``Log.metadata`` (JSON-serialisable):
``time_base``, ``span``, ``gaps``, ``sample_rates`` (each channel's own),
``resampled`` (the channels interpolated onto the time base), ``recorded``
(those whose own samples :attr:`Log.recorded <epslog.log.Log.recorded>`
keeps), ``filled``, ``sorted`` and ``warnings``.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..errors import DataError, EpslogError, EpslogWarning, OptionError
from ..log import MAX_SIGNAL, Log
from ..numerics.stats import median
from ..runtime.limits import rate_problem
from .policies import FILL_POLICIES

#: A step longer than this many median sample periods is a gap.
DEFAULT_GAP_FACTOR = 5.0


def _rows(i: int) -> str:
    return f"row {i + 1}"


@dataclass(eq=False)
class Clock:
    """The sample times of one or more signals.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s], float64, in the order stored in the file.
    label : str
        How messages name it: ``"column 'time'"``, ``"topic '/eps/steer' (log time)"``.
    where : callable
        ``where(i)`` names sample ``i`` (0-based) in the file: ``"row 3 (line 4)"``.
    """

    time: np.ndarray
    label: str = "column 'time'"
    where: Callable[[int], str] = _rows


@dataclass(eq=False)
class Series:
    """One channel: SI values on a clock.

    Attributes
    ----------
    name : str
        Channel name in the log (canonical, or the file's own for extra columns).
    values : ndarray, shape (n,)
        Values [SI], float64, one per sample of ``clock``.
    clock : Clock
        Their sample times.
    label : str
        The file's name for the signal, for messages (``"column 'SWA_Speed'"``);
        empty when it is the channel's own name.
    required : bool
        Whether NaN or infinite values are an error (without a fill policy).
    """

    name: str
    values: np.ndarray
    clock: Clock
    label: str = ""
    required: bool = False


@dataclass(eq=False)
class _Prepared:
    """A clock after checking (and, on request, sorting)."""

    time: np.ndarray
    rows: np.ndarray | None  # original row of each kept sample, None if unchanged
    clock: Clock

    def where(self, i: int) -> str:
        return self.clock.where(int(self.rows[i]) if self.rows is not None else int(i))


@dataclass(eq=False)
class _Track:
    """A series on its own (possibly reduced) times."""

    series: Series
    time: np.ndarray
    values: np.ndarray
    prepared: _Prepared
    gaps: list[tuple[float, float]] = field(default_factory=list)
    rate: float | None = None


def _warn(message: str, sink: list[str]) -> None:
    sink.append(message)
    warnings.warn(message, EpslogWarning, stacklevel=4)


def _fmt_t(t: float) -> str:
    return f"{t:.6g} s"


def _prepare_clock(clock: Clock, *, source: str, sort: bool, notes: list[str], sorted_info: dict) -> _Prepared:
    time = np.ascontiguousarray(clock.time, dtype=np.float64)
    if time.size == 0:
        raise DataError(f"{source}: {clock.label}: no samples")
    bad = np.flatnonzero(~np.isfinite(time))
    if bad.size:
        where = clock.where(int(bad[0]))
        raise DataError(f"{source}: {clock.label}, {where}: {float(time[bad[0]])!r} is not a finite time")
    step = np.diff(time)
    bad = np.flatnonzero(step <= 0)
    if not bad.size:
        return _Prepared(time=time, rows=None, clock=clock)
    i = int(bad[0])
    what = "duplicate timestamp" if step[i] == 0 else "time goes backwards"
    if not sort:
        raise DataError(
            f"{source}: {clock.label}: {what} at {clock.where(i + 1)} "
            f"(t = {float(time[i + 1])!r} s after {float(time[i])!r} s at {clock.where(i)}); "
            "pass --sort to sort the samples by time"
        )
    order = np.argsort(time, kind="stable")
    reordered = int(np.count_nonzero(order != np.arange(order.size)))
    t_sorted = time[order]
    keep = np.ones(order.size, dtype=bool)
    keep[1:] = np.diff(t_sorted) > 0
    dropped = int(order.size - np.count_nonzero(keep))
    rows = order[keep]
    parts = []
    if reordered:
        first_back = np.flatnonzero(step < 0)
        at = clock.where(int(first_back[0]) + 1) if first_back.size else clock.where(i + 1)
        parts.append(f"{reordered} samples out of time order (first at {at}) sorted")
    if dropped:
        first_dup = np.flatnonzero(np.diff(t_sorted) == 0)
        at = clock.where(int(order[first_dup[0] + 1]))
        parts.append(f"{dropped} samples with a duplicate timestamp dropped, the first of each kept (first at {at})")
    _warn(f"{source}: {clock.label}: " + "; ".join(parts), notes)
    sorted_info[clock.label] = {"reordered": reordered, "dropped_duplicates": dropped}
    return _Prepared(time=t_sorted[keep], rows=rows, clock=clock)


def _check_values(
    s: Series, prep: _Prepared, *, source: str, fill: str | None, filled: dict
) -> tuple[np.ndarray, np.ndarray]:
    values = np.ascontiguousarray(s.values, dtype=np.float64)
    if values.shape != s.clock.time.shape:
        raise EpslogError(f"{source}: channel '{s.name}' has {values.size} values for {s.clock.time.size} times")
    if prep.rows is not None:
        values = values[prep.rows]
    time = prep.time
    finite = np.isfinite(values)
    if s.required and finite.any():
        _check_range(values, finite, s, prep, source)
    if finite.all():
        return time, values
    if fill is None:
        if not s.required:
            return time, values
        bad = np.flatnonzero(~finite)
        what = "missing value" if np.isnan(values[bad[0]]) else f"{float(values[bad[0]])!r}"
        label = f" ({s.label})" if s.label else ""
        raise DataError(
            f"{source}: channel '{s.name}'{label}, {prep.where(int(bad[0]))}: {what} "
            f"({bad.size} non-finite value{'s' if bad.size > 1 else ''} in all; "
            "pass --fill interpolate or --fill hold to fill them)"
        )
    good = np.flatnonzero(finite)
    if good.size == 0:
        label = f" ({s.label})" if s.label else ""
        raise DataError(f"{source}: channel '{s.name}'{label} holds no finite value")
    filled[s.name] = int(values.size - good.size)
    if fill == "interpolate":
        # drop the bad samples: the alignment interpolates across them (a long
        # run becomes a gap) and a run at either end shortens the channel's span
        return time[good], values[good]
    # hold: each bad sample takes the last good value before it; a leading run is dropped
    idx = np.maximum.accumulate(np.where(finite, np.arange(values.size), -1))
    start = int(good[0])
    return time[start:], values[idx[start:]]


def _check_range(values: np.ndarray, finite: np.ndarray, s: Series, prep, source: str) -> None:
    """A :class:`DataError` for a required channel's finite sample beyond :data:`~epslog.log.MAX_SIGNAL`.

    Such a value (``1e308``: a corrupt sample) would overflow the observers
    and every metric of them; NaN and infinite values have their own message.
    """
    some = values if finite.all() else values[finite]
    if not (float(some.max()) > MAX_SIGNAL or float(some.min()) < -MAX_SIGNAL):
        return
    at = int(np.flatnonzero(finite & (np.abs(values) > MAX_SIGNAL))[0])
    label = f" ({s.label})" if s.label else ""
    raise DataError(f"{source}: channel '{s.name}'{label}, {prep.where(at)}: {float(values[at])!r} is beyond any "
                    f"sensor's range (|value| up to {MAX_SIGNAL:g} in SI units)")  # fmt: skip


def _find_gaps(time: np.ndarray, gap_factor: float) -> tuple[list[tuple[float, float]], float | None]:
    if time.size < 2:
        return [], None
    dt = np.diff(time)
    # the median step of at most 2**17 evenly spread steps: the same typical
    # period for any real log, at a fraction of the cost for long ones
    stride = max(1, dt.size >> 17)
    period = median(dt[::stride])
    big = np.flatnonzero(dt > gap_factor * period)
    return [(float(time[i]), float(time[i + 1])) for i in big], 1.0 / period


def _merge_gaps(tracks: Sequence[_Track]) -> list[dict]:
    spans = sorted((a, b, t.series.name) for t in tracks for a, b in t.gaps)
    merged: list[dict] = []
    for a, b, name in spans:
        if merged and a <= merged[-1]["end"]:
            m = merged[-1]
            m["end"] = max(m["end"], b)
            if name not in m["channels"]:
                m["channels"].append(name)
        else:
            merged.append({"start": a, "end": b, "channels": [name]})
    for m in merged:
        m["duration"] = m["end"] - m["start"]
    return merged


def align(
    series: Sequence[Series],
    *,
    source: str,
    rate: float | None = None,
    base: str = "wheel_velocity",
    sort: bool = False,
    fill: str | None = None,
    gap_factor: float = DEFAULT_GAP_FACTOR,
    notes: list[str] | None = None,
) -> Log:
    """Put ``series`` onto one time base and return the :class:`~epslog.log.Log`.

    Parameters
    ----------
    series : sequence of Series
        The channels, each on its clock (clocks may be shared).
    source : str
        The file, for messages and ``Log.source``.
    rate : float, optional
        Resample onto a regular grid at this rate [Hz] over the common span;
        by default the samples of ``base`` (or, when all channels share one
        clock, the clock itself) are the time base.
    base : str
        The channel whose timestamps are the time base when ``rate`` is not given.
    sort : bool
        Sort samples that are out of time order and drop duplicate
        timestamps (keeping the first), with a warning, instead of failing.
    fill : {None, 'interpolate', 'hold'}
        What to do with NaN or infinite values: ``None`` makes them an error
        in a required channel; ``'interpolate'`` drops them and interpolates
        linearly across; ``'hold'`` repeats the last finite value.
    gap_factor : float
        A step longer than this many median sample periods of a channel is a gap.
    notes : list of str, optional
        Warnings already given by the reader, to be kept in the metadata.

    Raises
    ------
    DataError
        Bad timestamps, non-finite required values, channels without a
        common span.
    """
    notes = list(notes or [])
    _check_options(series, source=source, rate=rate, fill=fill, gap_factor=gap_factor)
    tracks, n_clocks, sorted_info, filled = _tracks(series, source=source, sort=sort, fill=fill,
                                                    gap_factor=gap_factor, notes=notes)  # fmt: skip
    shared = rate is None and n_clocks == 1 and all(t.time is t.prepared.time for t in tracks)
    b = _shared_base(tracks) if shared else _common_base(tracks, source=source, rate=rate, base=base)
    restarts = [r for r in b.restarts if 0 < r < b.time.size]
    meta: dict = {
        "time_base": b.time_base,
        "span": {
            "start": b.start,
            "end": b.end,
            "channels": {t.series.name: [float(t.time[0]), float(t.time[-1])] for t in tracks},
            "trimmed_samples": b.trimmed,
        },
        "gaps": b.gaps,
        "gap_factor": float(gap_factor),
        "sample_rates": {t.series.name: t.rate for t in tracks},
        "resampled": list(b.resampled),
        "restarts": list(restarts),
        "filled": filled,
        "sorted": sorted_info,
        "recorded": list(b.recorded),
        "warnings": notes,
    }
    return Log(time=b.time, channels=b.channels, source=source, metadata=meta, restarts=tuple(restarts),
               recorded=b.recorded)  # fmt: skip


def _check_options(series: Sequence[Series], *, source: str, rate: float | None, fill: str | None,
                   gap_factor: float) -> None:  # fmt: skip
    """The options of :func:`align`, checked before any channel is read."""
    if fill is not None and fill not in FILL_POLICIES:
        raise EpslogError(f"unknown fill policy '{fill}' (choose from {', '.join(FILL_POLICIES)})")
    if rate is not None and rate_problem(rate) is not None:
        raise OptionError(rate_problem(rate))
    if not gap_factor > 1:
        raise EpslogError(f"the gap factor must be greater than 1, got {gap_factor}")
    if not series:
        raise DataError(f"{source}: no channels to read")


def _tracks(series: Sequence[Series], *, source: str, sort: bool, fill: str | None, gap_factor: float,
            notes: list[str]) -> tuple[list[_Track], int, dict, dict]:  # fmt: skip
    """Steps 1 to 3: each series on its checked clock, with its gaps.

    Returns the tracks, the number of distinct clocks, and the ``sorted``
    and ``filled`` entries of the metadata.
    """
    prepared: dict[int, _Prepared] = {}
    sorted_info: dict = {}
    filled: dict = {}
    tracks: list[_Track] = []
    gap_memo: dict[int, tuple] = {}
    for s in series:
        key = id(s.clock)
        if key not in prepared:
            prepared[key] = _prepare_clock(s.clock, source=source, sort=sort, notes=notes, sorted_info=sorted_info)
        prep = prepared[key]
        time, values = _check_values(s, prep, source=source, fill=fill, filled=filled)
        if id(time) not in gap_memo:  # channels on one clock share its gaps
            gap_memo[id(time)] = (time, _find_gaps(time, gap_factor))
        gaps, r = gap_memo[id(time)][1]
        tracks.append(_Track(series=s, time=time, values=values, prepared=prep, gaps=list(gaps), rate=r))
    return tracks, len(prepared), sorted_info, filled


@dataclass(eq=False)
class _Base:
    """The time base chosen and the channels on it, with what the metadata records of it."""

    time: np.ndarray
    channels: dict[str, np.ndarray]
    restarts: list[int]
    start: float
    end: float
    time_base: dict
    trimmed: dict
    gaps: list[dict]
    resampled: list[str] = field(default_factory=list)
    recorded: dict = field(default_factory=dict)


def _shared_base(tracks: Sequence[_Track]) -> _Base:
    """Steps 4 and 5 when every channel is on one clock: its samples, as they are."""
    t_base = tracks[0].time
    gaps = tracks[0].gaps
    names = [t.series.name for t in tracks]
    return _Base(
        time=t_base,
        channels={t.series.name: t.values for t in tracks},
        restarts=sorted({int(np.searchsorted(t_base, b)) for _, b in gaps}),
        start=float(t_base[0]),
        end=float(t_base[-1]),
        time_base={"mode": "shared", "clock": tracks[0].prepared.clock.label, "samples": int(t_base.size)},
        trimmed={},
        gaps=[{"start": a, "end": b, "channels": list(names), "duration": b - a} for a, b in gaps],
    )


#: What a run needs per sample of the time base besides the channels [bytes]: the estimates, references, errors
#: and temporaries of the observers and the metrics (a log in memory; a validation peaks near 64 doubles a sample).
RUN_BYTES_PER_SAMPLE = 8 * 64


def _rate_instants(start: float, end: float, rate: float, gaps: Sequence[dict], *, channels: int,
                   source: str) -> np.ndarray:  # fmt: skip
    """The instants ``start + k / rate`` up to ``end`` [s] but those inside ``gaps``, made piece by piece.

    Sized by the pieces between the gaps, never by the whole span (a clock
    that jumped a day ahead would make a grid of the whole day), and checked
    against the memory the resampled channels would take before any is
    made.
    """
    from ..runtime.memory import format_bytes, memory_budget

    edges = [start, *[x for g in gaps for x in (g["start"], g["end"])], end]
    pieces = []
    for lo, hi in zip(edges[::2], edges[1::2]):  # each run between gaps, its instants lo <= t <= hi
        k0 = max(0, int(np.floor((lo - start) * rate)) - 1)
        k1 = int(np.floor((hi - start) * rate * (1 + 1e-12))) + 1
        if k1 >= k0:
            pieces.append((lo, hi, k0, k1))
    count = sum(k1 - k0 + 1 for _, _, k0, k1 in pieces)
    need, budget = float(count) * (8 * (channels + 2) + RUN_BYTES_PER_SAMPLE), memory_budget()
    if need > budget:
        span = sum(max(0.0, hi - lo) for lo, hi, _, _ in pieces)
        raise OptionError(f"{source}: a rate of {rate:g} Hz makes {count:.3g} samples of {channels} channels over "
                          f"the {span:.6g} s recorded ({format_bytes(need)}), more than the {format_bytes(budget)} "
                          f"this run may use; at most {rate * budget / need:.3g} Hz fits")  # fmt: skip
    parts = []
    for lo, hi, k0, k1 in pieces:
        t = start + np.arange(k0, k1 + 1) / rate
        parts.append(t[(t >= lo) & (t <= hi)])
    t_base = np.concatenate(parts) if parts else np.empty(0)
    return t_base[t_base <= end]


def _common_base(tracks: Sequence[_Track], *, source: str, rate: float | None, base: str) -> _Base:
    """Steps 4 and 5 for channels on several clocks (or a rate): the span all cover, without the gaps."""
    start, end = _common_span(tracks, source=source)
    base_time = None
    if rate is None:
        by_name = {t.series.name: t for t in tracks}
        if base not in by_name:
            raise DataError(f"{source}: no channel '{base}' to take the time base from; pass a rate")
        base_time = by_name[base].prepared.time
        t_base = base_time[(base_time >= start) & (base_time <= end)]
        time_base = {"mode": "channel", "channel": base}
    merged = _merge_gaps(tracks)
    if rate is not None:
        t_base = _rate_instants(start, end, rate, merged, channels=len(tracks), source=source)
        time_base = {"mode": "rate", "rate_hz": float(rate)}
    else:
        inside = np.zeros(t_base.size, dtype=bool)
        for g in merged:
            lo = int(np.searchsorted(t_base, g["start"], side="right"))  # first instant after the gap opens
            hi = int(np.searchsorted(t_base, g["end"], side="left"))  # first instant at or after it closes
            inside[lo:hi] = True
        t_base = t_base[~inside]
    if t_base.size == 0:
        raise DataError(f"{source}: no sample of the time base lies in the span all channels cover")
    # the base's own clock: its channels' samples at the instants kept (taken, not resampled)
    on_base = np.searchsorted(base_time, t_base) if base_time is not None else None
    channels, resampled, recorded = {}, [], {}
    for t in tracks:
        if t.time.size == t_base.size and np.array_equal(t.time, t_base):
            channels[t.series.name] = t.values
        elif on_base is not None and t.time is base_time:
            channels[t.series.name] = t.values[on_base]
        else:
            channels[t.series.name] = np.interp(t_base, t.time, t.values)
            recorded[t.series.name] = (t.time, t.values)
            at = np.minimum(np.searchsorted(t.time, t_base), t.time.size - 1)
            if not np.array_equal(t.time[at], t_base):  # not a subset of its own samples (the base channel's are)
                resampled.append(t.series.name)
    time_base["samples"] = int(t_base.size)
    trimmed = {
        t.series.name: [int(np.count_nonzero(t.time < start)), int(np.count_nonzero(t.time > end))] for t in tracks
    }
    return _Base(
        time=t_base,
        channels=channels,
        restarts=sorted({int(np.searchsorted(t_base, g["end"])) for g in merged}),
        start=start,
        end=end,
        time_base=time_base,
        trimmed={k: v for k, v in trimmed.items() if v != [0, 0]},
        gaps=merged,
        resampled=resampled,
        recorded=recorded,
    )


def _common_span(tracks: Sequence[_Track], *, source: str) -> tuple[float, float]:
    """``(start, end)`` [s]: the span every channel covers (each needs two samples)."""
    for t in tracks:
        if t.time.size < 2:
            label = f" ({t.series.label})" if t.series.label else ""
            raise DataError(f"{source}: channel '{t.series.name}'{label} has {t.time.size} sample; "
                            "at least 2 are needed to align it with the others")
    start = max(float(t.time[0]) for t in tracks)
    end = min(float(t.time[-1]) for t in tracks)
    if not start < end:
        first = max(tracks, key=lambda t: t.time[0])
        last = min(tracks, key=lambda t: t.time[-1])
        raise DataError(
            f"{source}: the channels do not overlap in time: '{first.series.name}' starts at "
            f"{_fmt_t(first.time[0])}, '{last.series.name}' ends at {_fmt_t(last.time[-1])}"
        )
    return start, end
