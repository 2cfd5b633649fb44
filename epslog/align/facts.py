"""What epslog measures of each input channel of a log: its rate, jitter and quantisation step.

A real rig's channels are quantised, come at rates of their own and on
clocks that jitter; these facts say so per channel, from the channel's own
samples (``Log.recorded``, where it came on a clock of its own) or else from
the log's time base.  ``epslog info`` and ``epslog validate`` report them
(:class:`ChannelFacts`, one record per channel); the diagnosis of a
validation reads them to name a coarse sensor.

Everything is measured on a sample of the log, :data:`CHUNKS` pieces of
:data:`CHUNK` consecutive samples spread evenly over it
(:func:`chunk_starts`), so that an hour's log costs what a few seconds do.
A log fed block by block gives the same pieces (:class:`ChunkSampler`), and
so the same facts.

- rate and jitter: the median step between samples, and the standard
  deviation of the steps within half a median step of it (gaps and missed
  samples left out): for sample instants that jitter independently, the
  steps spread :math:`\\sqrt 2` times as much as the instants;
- quantisation step (``resolution``): the spacing of the channel's distinct
  values, where nearly all its samples lie on the grid of that spacing
  (:func:`resolution_of`); ``None`` for a channel whose values are not on
  a grid (a simulated truth, a value resampled between samples);
- differencing window (``window_s``, ``angle_resolution``): for a velocity
  channel (:data:`DIFFERENCED`) quantised in steps ``q``, the window of ``m``
  samples its noise shows it was differenced over from a rounded angle
  (:func:`epslog.numerics.differencing.difference_window`), and that
  angle's step ``q m h``: what its ``[sensors.<channel>]`` table takes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, replace

import numpy as np

from ..log import CANONICAL, UNITS, Log
from ..numerics.differencing import ONE_SAMPLE_RATIO, angle_step, difference_window, nominal_step, one_sample_ratios
from ..numerics.stats import median

#: Consecutive samples in each piece of the sample measured.
CHUNK = 1024
#: Pieces of the sample, spread evenly over the log.
CHUNKS = 16
#: Share of the samples that must lie on the grid of the step found.
ON_GRID = 0.9
#: How far from the grid a value may be, in steps.
GRID_TOLERANCE = 0.02


@dataclass(frozen=True, kw_only=True)
class ChannelFacts:
    """What was measured of one channel (see the module docstring).

    Attributes
    ----------
    channel : str
        Canonical name.
    unit : str
        Its SI unit, that of ``resolution``, ``spread`` and ``offset``.
    source_unit : str or None
        The unit the file's values were read in (``deg/s``), where known.
    samples : int
        Its own samples (those of its own clock where the log keeps them;
        the log's where it was resampled onto the time base).
    own_clock : bool
        Whether it came on a clock of its own, not on the log's time base.
    resampled : bool
        Whether its values were interpolated onto the log's time base from
        samples the log does not keep (not in ``Log.recorded``): its rate is
        its own clock's (what the aligner measured), its jitter and step
        are not measured (interpolated values lie between its steps).
    rate_hz : float or None
        ``1 / step_s`` [Hz].
    step_s : float or None
        Median step between its samples [s].
    jitter_s : float or None
        Standard deviation of the steps within half a median step of it [s].
    resolution : float or None
        Quantisation step [unit]: the spacing of its distinct values;
        ``None`` where they are on no grid.
    spread : float or None
        Standard deviation of its values over the sample [unit].
    offset : float or None
        What the sensor adds to the true value [unit], where it is
        measured (in windows where the true value is known: hands off the
        wheel); ``None`` where it is not.
    delay_s : float or None
        How late the channel is against the others [s], where it is
        estimated; ``None`` where it is not.
    window_s : float or None
        For a velocity differenced from a rounded angle: the window it was
        differenced over [s] (a whole number of steps); ``None`` where its
        values do not show one.
    angle_resolution : float or None
        That angle's quantisation step [rad]; ``None`` likewise.
    """

    channel: str
    unit: str
    source_unit: str | None = None
    samples: int
    own_clock: bool = False
    resampled: bool = False
    rate_hz: float | None = None
    step_s: float | None = None
    jitter_s: float | None = None
    resolution: float | None = None
    spread: float | None = None
    offset: float | None = None
    delay_s: float | None = None
    window_s: float | None = None
    angle_resolution: float | None = None

    @property
    def resolution_share(self) -> float | None:
        """``resolution / spread`` [-]: how coarse the quantisation is against the signal itself."""
        if self.resolution is None or not self.spread:
            return None
        return self.resolution / self.spread

    def to_dict(self) -> dict:
        """JSON-ready form (``None`` where not measured)."""
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in asdict(self).items()}

    def describe(self) -> str:
        """One line for a terminal: ``1000 Hz (jitter 14 us), step 0.001 rad/s, ...`` (a zero offset or delay left
        out)."""
        parts = []
        if self.rate_hz is not None:
            jitter = f" (jitter {format_seconds(self.jitter_s)})" if self.jitter_s is not None else ""
            clock = ", own clock" if self.own_clock else ""
            parts.append(f"{self.rate_hz:.6g} Hz{jitter}{clock}")
        if self.resampled:
            parts.append("resampled onto the time base (its own samples not kept: no step measured)")
        elif self.resolution is None:
            parts.append("no quantisation step")
        else:
            parts.append(f"step {self.resolution:.4g} {self.unit}{self._in_source_unit(self.resolution)}"
                         + (f" = {100 * self.resolution_share:.3g} % of its spread" if self.resolution_share else ""))
        if self.window_s is not None and self.angle_resolution is not None:
            parts.append(self.window_line())
        if self.offset:
            parts.append(f"offset {self.offset:.4g} {self.unit}")
        if self.delay_s:
            parts.append(f"delay {format_seconds(self.delay_s)}")
        return ", ".join(parts)

    def window_line(self) -> str:
        """What the differencing window found says, and what to put in the channel's ``[sensors]`` table."""
        m = round(self.window_s / self.step_s) if self.step_s else 0
        return (f"differenced from a {math.degrees(self.angle_resolution):.4g} deg angle over {m} samples "
                f"({format_seconds(self.window_s)}): put angle_resolution = {self.angle_resolution:.5g} and "
                f"window = {self.window_s:.4g} in [sensors.{self.channel}]")  # fmt: skip

    def _in_source_unit(self, value: float) -> str:
        from ..units import UNITS as UNIT_TABLE

        unit = UNIT_TABLE.get(self.source_unit) if self.source_unit else None
        if unit is None or unit.scale == 1.0:
            return ""
        return f" ({value / unit.scale:.4g} {unit.name})"


def format_seconds(s: float) -> str:
    """``14 us``, ``1.2 ms``, ``0.5 s``; ``0 s`` below half a nanosecond (round-off of a regular clock)."""
    if abs(s) < 5e-10:
        return "0 s"
    for scale, name in ((1.0, "s"), (1e-3, "ms"), (1e-6, "us")):
        if abs(s) >= 0.9995 * scale:  # what prints as 1 (to three digits) of a unit is in that unit
            return f"{s / scale:.3g} {name}"
    return f"{s / 1e-9:.3g} ns"


def chunk_starts(n: int, *, count: int = CHUNKS, size: int = CHUNK) -> np.ndarray:
    """The first sample of each piece of the sample of a log of ``n`` samples, shape (k,), k <= ``count``.

    Pieces of ``size`` samples, evenly spread from the first sample to the
    last; one piece, the whole log, where it is not longer than them all.
    """
    if n <= count * size:
        return np.zeros(1 if n else 0, dtype=np.int64)
    return np.linspace(0, n - size, count).round().astype(np.int64)  # distinct: n - size >= (count - 1) size


def chunks_of(n: int, *, count: int = CHUNKS, size: int = CHUNK) -> list[slice]:
    """The pieces of :func:`chunk_starts` as slices of ``range(n)``."""
    starts = chunk_starts(n, count=count, size=size)
    return [slice(int(a), int(min(a + size, n))) if n > count * size else slice(0, n) for a in starts]


def clock_facts(times: Sequence[np.ndarray]) -> tuple[float | None, float | None]:
    """``(median step, jitter)`` [s] of pieces of consecutive sample times (see the module docstring)."""
    steps = np.concatenate([np.diff(np.asarray(t, dtype=np.float64)) for t in times]) if times else np.empty(0)
    steps = steps[np.isfinite(steps) & (steps > 0)]
    if steps.size == 0:
        return None, None
    step = median(steps)
    near = steps[np.abs(steps - step) <= 0.5 * step]
    return step, float(near.std()) if near.size > 1 else 0.0


def resolution_of(values: np.ndarray) -> float | None:
    """The quantisation step of ``values`` (any shape, non-finite ones ignored), or ``None`` where there is none.

    The distinct values are sorted and their spacings taken (spacings below
    1e-9 of the largest magnitude are one level spelt twice, merged).  A
    candidate step is the smallest spacing, or a low quantile of them (a
    stray value off the grid makes spacings smaller than the step); the
    first candidate on whose grid through the commonest value at least
    :data:`ON_GRID` of the samples lie (within :data:`GRID_TOLERANCE` of a
    step) is the grid, and the step is the median of the spacings of one
    step.  A constant channel has no step; one of two levels, their
    spacing (a differenced angle of a slowly turning wheel dithers between
    -1, 0 and 1 steps).  (Sorted by ``numpy.sort``, not ``numpy.unique``, which
    imports ``numpy.ma``: 15 ms at the start of every command.)
    """
    v = np.sort(np.asarray(values, dtype=np.float64).ravel())
    v = v[np.isfinite(v)]
    if v.size < 4:
        return None
    tiny = 1e-9 * max(abs(float(v[0])), abs(float(v[-1])))
    first = np.flatnonzero(np.concatenate(([True], np.diff(v) > tiny)))  # where each distinct level begins
    if first.size < 2:
        return None
    levels, counts = v[first], np.diff(np.append(first, v.size))
    d = np.diff(levels)
    ordered = np.sort(d)
    common = levels[int(np.argmax(counts))]
    for q in dict.fromkeys(float(ordered[int(share * (d.size - 1))]) for share in (0.0, 0.01, 0.05, 0.2, 0.35, 0.5)):
        k = (levels - common) / q
        on = np.abs(k - np.round(k)) <= GRID_TOLERANCE
        if counts[on].sum() >= ON_GRID * v.size:
            one = d[np.abs(d / q - 1.0) <= GRID_TOLERANCE]
            return median(one) if one.size else q
    return None


def _facts(name: str, times: Sequence[np.ndarray], values: Sequence[np.ndarray], *, samples: int, own: bool,
           source_unit: str | None, clock: tuple[float | None, float | None] | None = None,
           nominal: float | None = None) -> ChannelFacts:  # fmt: skip
    """The :class:`ChannelFacts` of one channel from its pieces (``clock``: its clock's facts, where known;
    ``nominal``: its nominal step [s], where the pieces' times are not given,
    :func:`~epslog.numerics.differencing.nominal_step`)."""
    step, jitter = clock if clock is not None else clock_facts(times)
    if nominal is None and times:
        nominal = nominal_step(times)
    v = np.concatenate([np.asarray(x, dtype=np.float64) for x in values]) if values else np.empty(0)
    v = v[np.isfinite(v)]
    resolution = resolution_of(v)
    window, angle = differencing_of(name, values, resolution=resolution, step=nominal if nominal else step)
    return ChannelFacts(channel=name, unit=UNITS.get(name, ""), source_unit=source_unit, samples=int(samples),
                        own_clock=own, rate_hz=1.0 / step if step else None, step_s=step, jitter_s=jitter,
                        resolution=resolution, spread=float(v.std()) if v.size > 1 else None, window_s=window,
                        angle_resolution=angle)  # fmt: skip


#: The velocity channels a rig may difference from an angle sensor (its steering-angle sensor, the motor's encoder).
DIFFERENCED = ("wheel_velocity", "motor_velocity")


def differencing_of(name: str, pieces: Sequence[np.ndarray], *, resolution: float | None,
                    step: float | None) -> tuple[float | None, float | None]:  # fmt: skip
    """``(window [s], angle step [rad])`` of a velocity channel differenced from a rounded angle, found in the
    noise of its pieces of consecutive samples; ``(None, None)`` where it is no such channel, not quantised, or
    its noise shows no window (:func:`epslog.numerics.differencing.difference_window`, and for one sample
    :func:`~epslog.numerics.differencing.one_sample_ratios` below
    :data:`~epslog.numerics.differencing.ONE_SAMPLE_RATIO`, the test the
    Kalman methods make of a velocity whose innovations ran out of bounds)."""
    if name not in DIFFERENCED or not resolution or not step:
        return None, None
    pieces = [np.asarray(p, dtype=np.float64) for p in pieces]
    m = difference_window(pieces)
    if m is None and max(one_sample_ratios(pieces)) < ONE_SAMPLE_RATIO:
        m = 1
    return (None, None) if m is None else (m * step, angle_step(resolution, m, step))


def _source_units(metadata: Mapping) -> dict[str, str]:
    """The unit each channel was read in, from a read log's metadata (empty for a log built in memory)."""
    return {k: v.get("unit") for k, v in (metadata.get("channels") or {}).items() if isinstance(v, Mapping)}


#: The simulation's ground truth: no rig's sensor, not measured.
TRUTH = ("shaft_velocity", "rack_force_true")


def input_channels(log_channels) -> list[str]:
    """The canonical channels among ``log_channels`` that a rig records (time, the file's other columns and the
    simulation's truth, :data:`TRUTH`, left out; ``driver_torque`` stays: a steering robot measures it)."""
    return [c for c in CANONICAL[1:] if c in log_channels and c not in TRUTH]


def measure_channels(log: Log, names: Sequence[str] | None = None) -> dict[str, ChannelFacts]:
    """The :class:`ChannelFacts` of each canonical channel of ``log`` (of ``names`` only, where given).

    A channel of ``Log.recorded`` is measured on its own samples.  In a log
    aligned from several clocks (``Log.metadata["time_base"]`` not
    ``shared``), every other channel has its own clock's rate, as the
    aligner measured it (``sample_rates``), and the jitter of the time base
    where its rate is the base's; one the aligner resampled without keeping
    its samples (``resampled``) has no step measured.  The others are
    measured on the log's time base.
    """
    meta = log.metadata
    units = _source_units(meta)
    resampled = set(meta.get("resampled") or ())
    rates = meta.get("sample_rates") or {}
    several = (meta.get("time_base") or {}).get("mode") in ("channel", "rate")
    names = input_channels(log.channels) if names is None else [c for c in names if c in log.channels]
    pieces = chunks_of(len(log))
    base = clock_facts([log.time[p] for p in pieces])
    mean = nominal_step([log.time[p] for p in pieces])
    out = {}
    for name in names:
        if name in log.recorded:
            t, v = log.recorded[name]
            own = chunks_of(len(t))
            out[name] = _facts(name, [t[p] for p in own], [v[p] for p in own], samples=len(t), own=True,
                               source_unit=units.get(name), nominal=nominal_step([t]))  # fmt: skip
            continue
        x = log.channels[name]
        rate = rates.get(name) if several else None
        clock, nominal = base, mean
        if rate:
            same = base[0] is not None and abs(rate * base[0] - 1.0) < 0.01
            clock, nominal = (1.0 / rate, base[1] if same else None), (mean if same else 1.0 / rate)
        facts = _facts(name, [], [x[p] for p in pieces], samples=len(log), own=bool(rate),
                       source_unit=units.get(name), clock=clock, nominal=nominal)  # fmt: skip
        out[name] = replace(facts, resampled=True, resolution=None, jitter_s=None, window_s=None,
                                      angle_resolution=None) if name in resampled else facts
    return out


class ChunkSampler:
    """The pieces of :func:`chunk_starts` of a log of ``n`` samples, taken from its blocks as they go by.

    ``add(a, block)`` for each block (``a``: the index of its first sample)
    in order; :meth:`chunks` then gives the same pieces as slicing the whole
    log, and :meth:`facts` the same facts as :func:`measure_channels` of a
    log without ``Log.recorded``.
    """

    def __init__(self, n: int, *, count: int = CHUNKS, size: int = CHUNK):
        self.n = int(n)
        self.pieces = chunks_of(self.n, count=count, size=size)
        self.parts: list[list[Log]] = [[] for _ in self.pieces]
        self.metadata: dict = {}

    def add(self, a: int, block: Log) -> None:
        """Keep what ``block`` (samples ``a`` to ``a + len(block)`` of the log) holds of each piece."""
        if a == 0:
            self.metadata = block.metadata
        b = a + len(block)
        for piece, parts in zip(self.pieces, self.parts):
            lo, hi = max(piece.start, a), min(piece.stop, b)
            if lo < hi:  # copies: a view would keep the whole block alive
                parts.append(Log(time=block.time[lo - a:hi - a].copy(),
                                 channels={k: v[lo - a:hi - a].copy() for k, v in block.channels.items()},
                                 source=block.source))  # fmt: skip

    def chunks(self) -> list[Log]:
        """The pieces, each a :class:`~epslog.log.Log` of consecutive samples."""
        out = []
        for parts in self.parts:
            if not parts:
                continue
            out.append(parts[0] if len(parts) == 1 else Log(
                time=np.concatenate([p.time for p in parts]), source=parts[0].source,
                channels={k: np.concatenate([p.channels[k] for p in parts]) for k in parts[0].channels}))  # fmt: skip
        return out

    def facts(self, names: Sequence[str] | None = None) -> dict[str, ChannelFacts]:
        """The :class:`ChannelFacts` of each canonical channel of the blocks (of ``names`` only, where given)."""
        chunks = self.chunks()
        if not chunks:
            return {}
        units = _source_units(self.metadata)
        names = input_channels(chunks[0].channels) if names is None else names
        base = clock_facts([c.time for c in chunks])
        mean = nominal_step([c.time for c in chunks])
        return {name: _facts(name, [], [c.channels[name] for c in chunks], samples=self.n, own=False,
                             source_unit=units.get(name), clock=base, nominal=mean)
                for name in names if name in chunks[0].channels}  # fmt: skip

    def sample(self) -> LogSample:
        """The :class:`LogSample` of the blocks fed so far (the metadata of the first)."""
        return LogSample(pieces=self.chunks(), metadata=self.metadata, channels=self.facts())


def sample_of(log: Log) -> list[Log]:
    """The pieces of :func:`chunks_of` of ``log``, each a :class:`~epslog.log.Log` of consecutive samples."""
    return [Log(time=log.time[p], channels={k: v[p] for k, v in log.channels.items()}, source=log.source)
            for p in chunks_of(len(log))]  # fmt: skip


@dataclass(frozen=True, eq=False)
class LogSample:
    """What the checks and reports read of a log: its sample's pieces, its metadata and its channels' facts.

    Attributes
    ----------
    pieces : list of Log
        The pieces of :func:`chunks_of`, each of consecutive samples.
    metadata : dict
        The log's metadata (what the read recorded of its time and channels).
    channels : dict of str to ChannelFacts
        The facts of each canonical channel.
    """

    pieces: list[Log]
    metadata: dict
    channels: dict[str, ChannelFacts]

    @classmethod
    def of(cls, log: Log) -> LogSample:
        """The sample of a log in memory (its channels measured by :func:`measure_channels`)."""
        return cls(pieces=sample_of(log), metadata=log.metadata, channels=measure_channels(log))
