"""The sensors' offsets and delays: measured on a log, undone before the estimators, reported.

What a parameter file's ``[sensors.<channel>]`` table says (``docs/sensors.md``):
the logged value is the true one plus ``offset``, and the value logged at
``t`` is the true one at ``t - delay``.

Offsets
    A channel's ``offset`` is subtracted from it before the estimators and
    the references see it (:func:`correct_log`).  Where the driver's hands
    are off the wheel (``--hands-off`` windows, ``T_d = 0``), eq. (1a) gives
    the torque sensor's offset on the log itself: there ``y2 = -(J_s
    d(omega_s)/dt + d_s omega_s) + offset``, so the offset is the mean of
    ``T_d_ref`` (:func:`~epslog.references.build.driver_torque_1a`, through
    the same zero-phase filter) over the windows, each shortened by half a
    filter window at either end so that the filter sees no hands-on
    sample.  Offsets drift from one recording to the next (a torque sensor
    is zeroed at ignition), so a value measured on the log wins over the
    parameter file's, and the report says so.  The motor torque's offset is
    not measured in these windows: the assist is not zero there (the ECU's
    active damping and its return to centre act while the hands are off), and
    a log does not mark where it is; eq. (1b)'s per-log intercept gives it
    where a rack force sensor is logged (``epslog identify``, which writes it
    to the parameter file).
Delays
    A delay is applied when the log is read, before the channels are aligned
    (:mod:`epslog.io.read`: the channel map's ``delay``, else the parameter
    file's).  :class:`DelaySums` estimates what is left of each input's delay
    against the others: the residual of eq. (13) with the wheel velocity
    shifted by each candidate delay (against the torque sensor and the motor
    velocity), of eq. (1b) with the motor torque shifted (against the torque
    sensor, the motor velocity and the rack force sensor), or, without a
    motor velocity, of eq. (1a) in the hands-off windows; the candidate of
    least residual variance, refined between samples by the parabola through
    it and its neighbours, is the delay.  The torque sensor is the clock the
    others are measured against.  The filter is linear and shift-invariant,
    so each candidate is the filtered channel shifted, and the sums of each
    candidate are accumulated block by block (a long log's validation).  The
    motor torque is the command the ECU holds over its sample interval
    (zero-order hold), as the estimators take it: its samples describe the
    torque half a sample later, and its delay counts from there (half the
    ECU's cycle, :func:`hold_time`, on a log slower than the ECU).  On a log
    coarser than :data:`FINE_STEP` (a CAN message's 10 ms) the candidates
    lie between the samples too, the channel read by a cubic between them
    (:func:`substep_moments`): a cycle's delay is otherwise one candidate,
    at the search's edge.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import DataError, OptionError
from ..log import REQUIRED, UNITS, Log
from ..params import Params
from .settings import DEFAULT_DERIV_ORDER, DEFAULT_DERIV_WINDOW, HandsOff, SensorSettings

#: The inputs whose delay is estimated, and the equations that tell it, in order of preference.
DELAY_EQUATIONS = {"wheel_velocity": ("13", "1a"), "motor_torque": ("1b",)}
#: What each delay equation needs of the log (beyond the three inputs).
DELAY_CHANNELS = {"13": ("motor_velocity",), "1b": ("motor_velocity", "rack_force"), "1a": ()}
#: Inputs logged as the command held over the sample interval: their delay counts from half a sample on.
HELD = ("motor_torque",)
#: A remaining delay shorter than this share of the sample step is reported as none.
ON_TIME = 0.25
#: The widest spacing of the candidate delays [s]: a coarser log's sample interval is split into candidates this
#: close (a CAN message's 10 ms into ten), the shifted channel interpolated between its samples.
FINE_STEP = 0.001
#: The longest cycle over which an ECU holds the command it logs [s]: EPS controllers run at 1 kHz or faster.
ECU_CYCLE = 0.001


def delay_substeps(step: float) -> int:
    """Into how many candidates each sample interval of step ``step`` [s] is split (:data:`FINE_STEP`)."""
    return max(1, int(math.ceil(step / FINE_STEP - 1e-6)))


def hold_time(channel: str, step: float) -> float:
    """How long the samples of ``channel``, on a log of sample step ``step`` [s], precede the torque they describe
    [s]: half the cycle over which the ECU holds a command (:data:`HELD`), which is the log's step where the log
    is the ECU's raster, and at most :data:`ECU_CYCLE` where the log samples the held command more slowly (a CAN
    message every 10 ms carries the command of the ECU's 1 ms cycle current at its instant); none for a channel
    that is not a command."""
    return 0.5 * min(step, ECU_CYCLE) if channel in HELD else 0.0


def window_ranges(time: np.ndarray, windows: Sequence[HandsOff], *, window: int, name: str) -> list[tuple[int, int]]:
    """The sample ranges ``[a, b)`` of the hands-off windows of the log ``name``, each shortened by half
    the filter's ``window`` (samples) at either end.

    Raises
    ------
    DataError
        A window outside the log, or too short for the filter.
    """
    out = []
    for w in windows:
        if w.start < time[0] or w.end > time[-1]:
            raise DataError(f"--hands-off {w.label} lies outside {name}, which spans {time[0]:g} to {time[-1]:g} s")
        a = int(np.searchsorted(time, w.start, side="left")) + window // 2
        b = int(np.searchsorted(time, w.end, side="right")) - window // 2
        if b - a < 2 * window:
            raise DataError(f"--hands-off {w.label}: too short in {name} for the {window}-sample filter")
        out.append((a, b))
    return out


def window_ranges_in_blocks(time_blocks, windows: Sequence[HandsOff], *, window: int, name: str,
                            t0: float, t_end: float) -> list[tuple[int, int]]:  # fmt: skip
    """:func:`window_ranges` of a time column read block by block (``time_blocks()``, as a long file's).

    Raises
    ------
    DataError
        As :func:`window_ranges`.
    """
    for w in windows:
        if w.start < t0 or w.end > t_end:
            raise DataError(f"--hands-off {w.label} lies outside {name}, which spans {t0:g} to {t_end:g} s")
    first = [0] * len(windows)
    last = [0] * len(windows)
    for t in time_blocks():  # the samples before each bound, counted block by block: its global index
        t = np.asarray(t, dtype=np.float64)
        for i, w in enumerate(windows):
            first[i] += int(np.searchsorted(t, w.start, side="left"))
            last[i] += int(np.searchsorted(t, w.end, side="right"))
    out = []
    for w, a, b in zip(windows, first, last):
        a, b = a + window // 2, b - window // 2
        if b - a < 2 * window:
            raise DataError(f"--hands-off {w.label}: too short in {name} for the {window}-sample filter")
        out.append((a, b))
    return out


def _mask(n: int, ranges: Sequence[tuple[int, int]]) -> np.ndarray:
    inside = np.zeros(n, dtype=bool)
    for a, b in ranges:
        inside[a:b] = True
    return inside


@dataclass(frozen=True, kw_only=True)
class ChannelCorrection:
    """What is undone of one input channel's sensor.

    Attributes
    ----------
    channel : str
        The canonical channel.
    offset : float
        Subtracted from it [its unit].
    offset_from : str
        Where the offset comes from (``""``: none).
    unused_offset : float or None
        The parameter file's offset where a measured one was applied instead.
    samples : int
        Samples the measured offset is the mean of (0: not measured).
    delay : float
        Its time stamps were moved back by this when the log was read [s].
    delay_from : str
        Where the delay comes from (``""``: none).
    """

    channel: str
    offset: float = 0.0
    offset_from: str = ""
    unused_offset: float | None = None
    samples: int = 0
    delay: float = 0.0
    delay_from: str = ""

    @property
    def active(self) -> bool:
        """Whether anything was done to the channel."""
        return bool(self.offset_from or self.delay)

    def line(self) -> str:
        """One line for the terminal."""
        unit = UNITS[self.channel]
        parts = []
        if self.offset_from:
            text = f"offset {self.offset:.4g} {unit} subtracted ({self.offset_from}"
            if self.unused_offset is not None:
                text += f"; the parameter file's {self.unused_offset:.4g} {unit} not used"
            parts.append(text + ")")
        if self.delay:
            parts.append(f"time stamps moved back by the delay {_ms(self.delay)} ({self.delay_from})")
        return f"{self.channel}: " + ("; ".join(parts) if parts else "as logged")

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"offset": self.offset, "unit": UNITS[self.channel], "offset_from": self.offset_from or None,
                "unused_offset": self.unused_offset, "samples": self.samples, "delay": self.delay,
                "delay_from": self.delay_from or None}  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class SensorCorrections:
    """The offsets and delays undone on a log, by input channel (:data:`epslog.log.REQUIRED`)."""

    channels: dict[str, ChannelCorrection] = field(default_factory=dict)

    @property
    def offsets(self) -> dict[str, float]:
        """The offset subtracted from each channel, where one is."""
        return {c: x.offset for c, x in self.channels.items() if x.offset_from}

    def apply(self, log: Log) -> Log:
        """``log`` with the offsets subtracted (the same log where there are none)."""
        offsets = {c: v for c, v in self.offsets.items() if v != 0.0 and c in log}
        if not offsets:
            return log
        channels = {k: (v - offsets[k] if k in offsets else v) for k, v in log.channels.items()}
        recorded = {k: ((t, v - offsets[k]) if k in offsets else (t, v)) for k, (t, v) in log.recorded.items()}
        return replace(log, channels=channels, recorded=recorded)

    def lines(self) -> list[str]:
        """One terminal line per channel that was corrected."""
        return [c.line() for c in self.channels.values() if c.active]

    def to_dict(self) -> dict:
        """JSON-ready form, by channel."""
        return {c: x.to_dict() for c, x in self.channels.items()}


def torque_offset(log: Log, params: Params, windows: Sequence[HandsOff], *, name: str,
                  window_s: float = DEFAULT_DERIV_WINDOW, polyorder: int = DEFAULT_DERIV_ORDER,
                  step: float | None = None) -> tuple[float, int]:  # fmt: skip
    """The torque sensor's offset measured in the hands-off ``windows`` of ``log`` [Nm], and its sample count.

    The mean of ``T_d_ref`` of eq. (1a) over the windows (see the module
    docstring); ``step``: the whole log's median step where ``log`` is an
    excerpt of it.
    """
    from .build import driver_torque_1a
    from .savgol import window_samples

    w, _ = window_samples(log.time, window_s, polyorder, step=step)
    inside = _mask(len(log), window_ranges(log.time, windows, window=w, name=name))
    ref, _ = driver_torque_1a(log, params, window_s=window_s, polyorder=polyorder, step=step)
    return float(np.mean(ref.values[inside])), int(np.count_nonzero(inside))


def sensor_corrections(params: Params, settings: SensorSettings | None = None, *, name: str, log: Log | None = None,
                       window_s: float = DEFAULT_DERIV_WINDOW, polyorder: int = DEFAULT_DERIV_ORDER,
                       measured: Mapping[str, tuple[float, int]] | None = None) -> SensorCorrections:  # fmt: skip
    """What is to be undone of the inputs of the log ``name``: the parameter file's offsets, the torque
    sensor's measured in the log's hands-off windows (which wins), and the delays applied when it was read.

    ``log``: the log in memory, where the offset is measured and whose
    metadata says the delays applied; ``measured``: the torque sensor's
    offset measured already (``{channel: (offset, samples)}``, as
    :func:`torque_offset` gives it), where the caller read the windows'
    samples rather than the whole log.
    """
    settings = settings if settings is not None else SensorSettings()
    windows = settings.for_log(name)
    if measured is None:
        measured = {}
        if windows and log is not None:
            base = offset_corrections(params, ("wheel_velocity",)).apply(log)
            measured["torsion_bar_torque"] = torque_offset(base, params, windows, name=name, window_s=window_s,
                                                           polyorder=polyorder)  # fmt: skip
    info = log.metadata.get("channels", {}) if log is not None and isinstance(log.metadata, dict) else {}
    out = {}
    for channel in REQUIRED:
        given = params.sensor(channel).offset
        own = info.get(channel) if isinstance(info.get(channel), dict) else {}
        delay = float(own.get("delay", 0.0))
        delay_from = str(own.get("delay_from", "")) if delay else ""
        if channel in measured:
            value, n = measured[channel]
            out[channel] = ChannelCorrection(
                channel=channel, offset=value, samples=n, delay=delay, delay_from=delay_from,
                offset_from=f"measured in {len(windows)} hands-off window{'s' if len(windows) > 1 else ''}, "
                            f"{n} samples", unused_offset=given if given else None)  # fmt: skip
        else:
            out[channel] = ChannelCorrection(channel=channel, offset=given, delay=delay, delay_from=delay_from,
                                             offset_from=f"[sensors.{channel}] of the parameter file" if given else "")
    return SensorCorrections(channels=out)


def offset_corrections(params: Params, channels: Sequence[str] = REQUIRED) -> SensorCorrections:
    """The parameter file's offsets of ``channels`` alone."""
    return SensorCorrections(channels={c: ChannelCorrection(channel=c, offset=params.sensor(c).offset,
                                                            offset_from="parameter file")
                                       for c in channels if params.sensor(c).offset})  # fmt: skip


def correct_log(log: Log, params: Params, settings: SensorSettings | None = None, *, name: str | None = None,
                window_s: float = DEFAULT_DERIV_WINDOW,
                polyorder: int = DEFAULT_DERIV_ORDER) -> tuple[Log, SensorCorrections]:  # fmt: skip
    """``log`` with its inputs' offsets subtracted, and what was done (:func:`sensor_corrections`).

    Raises
    ------
    DataError
        A hands-off window outside the log, or too short for the filter.
    """
    corrections = sensor_corrections(params, settings, name=name or log.source, log=log, window_s=window_s,
                                     polyorder=polyorder)  # fmt: skip
    return corrections.apply(log), corrections


def torque_offset_in_rows(rows, params: Params, windows: Sequence[HandsOff], ranges: Sequence[tuple[int, int]], *,
                         n: int, step: float, restarts: Sequence[int], name: str, window_s: float = DEFAULT_DERIV_WINDOW,
                         polyorder: int = DEFAULT_DERIV_ORDER) -> tuple[float, int]:  # fmt: skip
    """:func:`torque_offset` of a log read in excerpts: ``rows(a, b)`` gives the time and the inputs of rows
    ``a:b`` (of ``n``), ``ranges`` the windows' samples (:func:`window_ranges_in_blocks`).

    Each window is read with a filter window and a half of context either
    side, so that the filter gives there what it gives on the whole log.
    """
    from .savgol import window_samples

    w, _ = window_samples(np.zeros(2), window_s, polyorder, step=step)
    wheel = params.sensor("wheel_velocity").offset
    total, count = 0.0, 0
    for win, (a, b) in zip(windows, ranges):
        lo, hi = max(0, a - w // 2 - w), min(n, b + w // 2 + w)
        t, y1, y2, _ = rows(lo, hi)
        excerpt = Log(time=t, channels={"wheel_velocity": y1 - wheel, "torsion_bar_torque": y2}, source=name,
                      restarts=tuple(r - lo for r in restarts if lo < r < hi))  # fmt: skip
        value, k = torque_offset(excerpt, params, [win], name=name, window_s=window_s, polyorder=polyorder, step=step)
        total += value * k
        count += k
    return total / count, count


def _ms(seconds: float) -> str:
    return f"{round(1e3 * seconds, 2):g} ms"


# --- delays ------------------------------------------------------------------------------------


def lags_by_half_window(total: float, window: float, step: float) -> bool:
    """Whether a velocity lagging the other inputs by ``total`` [s] lags by its differencing over ``window`` [s]
    alone (0: none): by half the window, within half a sample ``step`` [s] or 0.5 ms."""
    return window > 0 and abs(total - 0.5 * window) <= max(0.5e-3, 0.5 * step)


@dataclass(frozen=True, kw_only=True)
class DelayEstimate:
    """What is left of one input's delay against the others, as a log's residuals tell it.

    Attributes
    ----------
    channel : str
        ``wheel_velocity`` or ``motor_torque``.
    equation : str or None
        The equation it comes from (``13``, ``1b``, ``1a``); ``None``: none could tell.
    delay : float or None
        How late the channel still is against the others [s] (negative:
        early); ``None``: not found (the reason says why).
    applied : float
        The delay already applied when the log was read [s].
    rms_zero, rms_best : float
        The equation's residual RMS (about its mean) as read and at ``delay``.
    step : float
        The log's median sample step [s].
    reason : str
        Why there is no estimate, or empty.
    window : float
        The differencing window of a velocity differenced from an angle [s],
        as its ``[sensors]`` table declares it or as its values show it (0:
        none): such a velocity lags the angle's rate by half of it.
    """

    channel: str
    equation: str | None
    delay: float | None
    applied: float = 0.0
    rms_zero: float = math.nan
    rms_best: float = math.nan
    step: float = math.nan
    reason: str = ""
    window: float = 0.0

    @property
    def of_window(self) -> bool:
        """Whether the delay found is the half window of its differencing (within half a sample, at least
        0.5 ms)."""
        return self.delay is not None and lags_by_half_window(self.total, self.window, self.step)

    @property
    def total(self) -> float | None:
        """The channel's whole delay, applied and remaining [s]: what the channel map's ``delay`` should say."""
        return None if self.delay is None else self.applied + self.delay

    @property
    def on_time(self) -> bool:
        """Whether what is left is below a quarter of a sample (:data:`ON_TIME`)."""
        return self.delay is not None and abs(self.delay) < ON_TIME * self.step

    def line(self) -> str:
        """One terminal line: the delay, and what to put in the map."""
        if self.delay is None:
            return f"{self.channel}: delay not estimated: {self.reason}"
        eq = f"eq. ({self.equation}) residual {self.rms_zero:.4g} -> {self.rms_best:.4g}"
        done = f" with the {_ms(self.applied)} applied" if self.applied else ""
        if self.on_time:
            return (f"{self.channel}: on time against the other inputs{done} (within {1e3 * abs(self.delay):.2g} ms; "
                    f"{eq})")
        verb = "lags" if self.delay > 0 else "leads"
        more = f" more than the {_ms(self.applied)} applied" if self.applied else ""
        if self.of_window:  # the Kalman methods measure the angle itself: a delay in the map would shift it
            return (f"{self.channel} lags the other inputs by {_ms(abs(self.delay))}: half its "
                    f"{_ms(self.window)} differencing window, which the Kalman methods undo (they measure the angle "
                    f"it was differenced from: give it no delay for them); the paper's observers gain from "
                    f"delay = \"{_ms(self.total)}\" in the map ({eq})")  # fmt: skip
        return (f"{self.channel} {verb} the other inputs by {_ms(abs(self.delay))}{more}: give it "
                f"delay = \"{_ms(self.total)}\" in the map ({eq})")  # fmt: skip

    def to_dict(self) -> dict:
        """JSON-ready form (seconds)."""
        finite = (lambda v: v if v is not None and math.isfinite(v) else None)  # noqa: E731
        return {"equation": self.equation, "delay": self.delay, "applied": self.applied, "total": self.total,
                "on_time": self.on_time, "rms_zero": finite(self.rms_zero), "rms_best": finite(self.rms_best),
                "step": finite(self.step), "reason": self.reason or None}  # fmt: skip


def delay_shifts(step: float, window: int, max_delay: float) -> int:
    """How many samples either way the candidates span: ``max_delay`` in samples (rounded up, so that a delay of
    ``max_delay`` lies inside the search, not at its edge), within half the filter window (the context a block is
    filtered with)."""
    return max(1, min(int(math.ceil(max_delay / step - 1e-6)) + 1, window // 2))


class DelaySums:
    """The residual moments of each input's candidate delays, fed block by block (see the module docstring).

    Parameters
    ----------
    params : Params
        The plant the residuals are taken with.
    shifts : int
        The candidates span ``-shifts .. shifts`` samples.
    sub : int
        Candidates per sample interval (:func:`delay_substeps`): ``j / sub``
        samples for ``j`` of ``-shifts sub .. shifts sub``.
    """

    def __init__(self, params: Params, *, shifts: int, sub: int = 1):
        from ..numerics.stats import Moments

        self.params, self.shifts, self.sub = params, int(shifts), max(1, int(sub))
        self.moments: dict[str, tuple[str, list]] = {}
        self._new = lambda: [Moments() for _ in range(2 * self.shifts * self.sub + 1)]

    def add(self, prep, lo: int, hi: int, valid: np.ndarray, hands_off: np.ndarray | None = None) -> None:
        """Add the samples ``lo:hi`` of the filtered log ``prep`` (a :class:`~epslog.references.residuals.Prepared`
        holding at least ``shifts`` samples of context each side of them) where ``valid`` (shape ``(hi - lo,)``);
        ``hands_off``: the same samples' mask of the hands-off windows, for eq. (1a)."""
        log, p, K = prep.log, self.params.plant, self.shifts
        idx = np.arange(lo, hi)[valid]
        for channel, equations in DELAY_EQUATIONS.items():
            eq = next((e for e in equations if all(c in log for c in DELAY_CHANNELS[e])
                       and (e != "1a" or hands_off is not None)), None)  # fmt: skip
            if eq is None or (channel in self.moments and self.moments[channel][0] != eq):
                continue
            rows = idx if eq != "1a" else idx[hands_off[valid]]
            if rows.size == 0:
                continue
            base, moving, gain = _delay_terms(eq, prep, p)
            sums = self.moments.setdefault(channel, (eq, self._new()))[1]
            for m, part in zip(sums, substep_moments(base, moving, gain, rows, K, self.sub)):
                m.merge(part)

    def merge(self, other: DelaySums) -> DelaySums:
        """Add what ``other`` (of the same candidates) was fed; returns ``self``."""
        for channel, (eq, sums) in other.moments.items():
            mine = self.moments.setdefault(channel, (eq, self._new()))[1]
            for m, o in zip(mine, sums):
                m.merge(o)
        return self

    def result(self, *, step: float, applied: Mapping[str, float] | None = None,
               missing: Mapping[str, str] | None = None,
               windows: Mapping[str, float] | None = None) -> dict[str, DelayEstimate]:  # fmt: skip
        """The :class:`DelayEstimate` of each input (``applied``: the delays applied when the log was read;
        ``windows``: the differencing windows found in the channels' values [s], which the Kalman methods take
        as declared ones where the ``[sensors]`` table declares none)."""
        applied = applied or {}
        out = {}
        for channel, equations in DELAY_EQUATIONS.items():
            done = float(applied.get(channel, 0.0))
            if channel not in self.moments:
                needs = " or ".join(f"eq. ({e}), which needs " + (", ".join(DELAY_CHANNELS[e]) or "hands-off windows")
                                    for e in equations)  # fmt: skip
                out[channel] = DelayEstimate(channel=channel, equation=None, delay=None, applied=done, step=step,
                                             reason=(missing or {}).get(channel, f"no residual tells it ({needs})"))
                continue
            eq, sums = self.moments[channel]
            var = np.array([m.m2 / m.n if m.n else math.nan for m in sums])
            found = _vertex(channel, eq, var, step=step, shifts=self.shifts, sub=self.sub, applied=done,
                            hold=hold_time(channel, step))  # fmt: skip
            sensor = self.params.sensor(channel)
            if sensor.angle_resolution is not None and sensor.window:
                found = replace(found, window=float(sensor.window))
            elif (windows or {}).get(channel):
                found = replace(found, window=float(windows[channel]))
            out[channel] = found
        return out


def shifted_moments(base: np.ndarray, moving: np.ndarray, gain: float, rows: np.ndarray, shifts: int) -> list:
    """The :class:`~epslog.numerics.stats.Moments` of ``base[rows] + gain * moving[rows + k]`` for each ``k``
    of ``-shifts .. shifts``, without forming the ``2 shifts + 1`` sums.

    With ``b`` and ``m`` about their means over the rows (and over the rows
    reach), the sum of squares of each candidate is ``sum b^2 + 2 gain sum
    b m_k + gain^2 sum m_k^2`` less the square of its sum over ``n``: the
    sums of ``m_k`` and ``m_k^2`` are differences of cumulative sums, and the
    cross sums one correlation, over each run of consecutive rows.
    """
    from ..numerics.stats import Moments

    K, n = int(shifts), int(rows.size)
    out = [Moments() for _ in range(2 * K + 1)]
    if n == 0:
        return out
    cuts = np.flatnonzero(np.diff(rows) != 1) + 1
    runs = [(int(r[0]), int(r[-1]) + 1) for r in np.split(rows, cuts)]
    b_mean = float(np.mean(base[rows]))
    m_mean = float(np.mean(moving[rows[0] - K : rows[-1] + K + 1]))
    s1, s2, cross, bb = np.zeros(2 * K + 1), np.zeros(2 * K + 1), np.zeros(2 * K + 1), 0.0
    j = np.arange(2 * K + 1)
    for a, e in runs:
        bc = base[a:e] - b_mean
        mc = moving[a - K : e + K] - m_mean
        c1 = np.concatenate(([0.0], np.cumsum(mc)))
        c2 = np.concatenate(([0.0], np.cumsum(mc * mc)))
        s1 += c1[j + (e - a)] - c1[j]
        s2 += c2[j + (e - a)] - c2[j]
        cross += np.correlate(mc, bc, mode="valid")
        bb += float(np.dot(bc, bc))
    total = gain * s1
    m2 = bb + 2.0 * gain * cross + gain * gain * s2 - total * total / n
    for k, moments in enumerate(out):
        moments.n, moments.mean, moments.m2 = n, b_mean + gain * m_mean + total[k] / n, max(float(m2[k]), 0.0)
    return out


def substep_moments(base: np.ndarray, moving: np.ndarray, gain: float, rows: np.ndarray, shifts: int,
                    sub: int) -> list:  # fmt: skip
    """:func:`shifted_moments` of the candidates ``j / sub`` samples apart, ``j`` of ``-shifts sub .. shifts sub``.

    The candidate ``k + s / sub`` reads ``moving`` between its samples ``k``
    and ``k + 1`` later by the cubic through the samples ``k - 1 .. k + 2``:
    a fixed four-tap filter, which commutes with the zero-phase filter
    ``moving`` went through, so that it is still the filtered channel moved;
    each fraction ``s / sub`` is one call of :func:`shifted_moments` on the
    channel so interpolated (its end samples held).  A cubic rather than a
    straight line: a line between samples damps the channel's noise most
    half-way, which draws the least residual towards half-sample candidates
    (a 10 ms delay on a 100 Hz log found 1 to 2 ms short).
    """
    if sub == 1:
        return shifted_moments(base, moving, gain, rows, shifts)
    out = [None] * (2 * shifts * sub + 1)
    index = np.arange(moving.size, dtype=np.float64)
    for s in range(sub):
        between = moving if s == 0 else read_between(moving, index + s / sub)
        part = shifted_moments(base, between, gain, rows, shifts)
        for k, m in enumerate(part):
            j = (k - shifts) * sub + s + shifts * sub
            if 0 <= j < len(out):
                out[j] = m
    return out


def read_between(x: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``x`` (shape ``(n,)``) read at the fractional sample indices ``at`` by the cubic through the four samples
    around each (Lagrange, exact at the samples; ``x``'s end samples held beyond its ends)."""
    n = x.size
    i = np.floor(at).astype(np.int64)
    f = at - i
    w = (-f * (f - 1) * (f - 2) / 6, (f + 1) * (f - 1) * (f - 2) / 2, -(f + 1) * f * (f - 2) / 2,
         (f + 1) * f * (f - 1) / 6)  # fmt: skip
    return sum(c * x[np.clip(i + o, 0, n - 1)] for c, o in zip(w, (-1, 0, 1, 2)))


def _delay_terms(eq: str, prep, p) -> tuple[np.ndarray, np.ndarray, float]:
    """The residual of ``eq`` as ``base + gain * moving[shifted]``: the terms without the shifted input, the
    shifted input filtered, and its coefficient."""
    if eq == "13":
        base = prep.d("torsion_bar_torque") + (p.k_s / p.r_m) * prep.s("motor_velocity")
        return base, prep.s("wheel_velocity"), -p.k_s
    if eq == "1a":
        moving = p.J_s * prep.d("wheel_velocity") + p.d_s * prep.s("wheel_velocity")
        return prep.s("torsion_bar_torque"), moving, 1.0
    log = prep.log
    terms = log["torsion_bar_torque"] - p.d_m * log["motor_velocity"] / p.r_m - p.r_t * log["rack_force"]
    if p.F_c > 0:
        terms = terms - p.r_t * p.F_c * prep.friction_sign(p.r_m)
    base = prep.smooth(terms) - p.J_t * prep.d("motor_velocity") / p.r_m
    return base, prep.s("motor_torque"), p.r_m


def _vertex(channel: str, eq: str, var: np.ndarray, *, step: float, shifts: int, applied: float, sub: int = 1,
            hold: float = 0.0) -> DelayEstimate:  # fmt: skip
    """The delay of least residual variance ``var`` (one per candidate, ``1 / sub`` samples apart), refined by a
    parabola; ``hold``: how long the channel's samples precede what they describe [s] (:func:`hold_time`)."""
    if not np.all(np.isfinite(var)):
        return DelayEstimate(channel=channel, equation=eq, delay=None, applied=applied, step=step,
                             reason=f"eq. ({eq}) has too few samples")  # fmt: skip
    j = int(np.argmin(var))
    centre = shifts * sub
    rms = (float(np.sqrt(var[centre])), float(np.sqrt(var[j])))
    if j in (0, var.size - 1):
        return DelayEstimate(channel=channel, equation=eq, delay=None, applied=applied, step=step,
                             rms_zero=rms[0], rms_best=rms[1],
                             reason=f"beyond the {_ms(shifts * step)} searched (eq. ({eq}) least at its edge)")
    a, b, c = var[j - 1], var[j], var[j + 1]
    curve = a - 2.0 * b + c
    frac = 0.5 * (a - c) / curve if curve > 0 else 0.0
    delay = (j - centre + frac) * step / sub + hold
    best = b - 0.25 * (a - c) * frac
    return DelayEstimate(channel=channel, equation=eq, delay=float(delay), applied=applied, step=step,
                         rms_zero=rms[0], rms_best=float(np.sqrt(max(best, 0.0))))


def valid_shifts(n_block: int, *, start: int, n: int, restarts: Sequence[int], shifts: int) -> np.ndarray:
    """Which samples of a block (its first at ``start`` of a log of ``n``) every candidate shift keeps on the
    same side of the log's ends and gaps (``restarts``)."""
    i = np.arange(start, start + n_block)
    ok = (i >= shifts) & (i < n - shifts)
    for r in restarts:
        ok &= ~((i > r - 1 - shifts) & (i < r + shifts))
    return ok


def estimate_delays(log: Log, params: Params, *, settings: SensorSettings | None = None, name: str | None = None,
                    window_s: float = DEFAULT_DERIV_WINDOW, polyorder: int = DEFAULT_DERIV_ORDER,
                    first: int = 0) -> dict[str, DelayEstimate]:  # fmt: skip
    """What is left of each input's delay on ``log`` (a log in memory; see :class:`DelaySums`).

    ``first``: the first sample used (the validation window's); the delays
    applied when it was read come from its metadata.
    """
    from .residuals import prepare
    from .savgol import window_samples

    settings = settings if settings is not None else SensorSettings()
    name = name or log.source
    prep = prepare(log, name, window_s=window_s, polyorder=polyorder)
    step = float(np.median(np.diff(log.time)))
    w, _ = window_samples(log.time, window_s, polyorder)
    sums = DelaySums(params, shifts=delay_shifts(step, w, settings.max_delay), sub=delay_substeps(step))
    valid = valid_shifts(len(log), start=0, n=len(log), restarts=log.restarts, shifts=sums.shifts)
    valid[:first] = False
    windows = settings.for_log(name)
    hands = _mask(len(log), window_ranges(log.time, windows, window=w, name=name)) if windows else None
    sums.add(prep, 0, len(log), valid, hands)
    return sums.result(step=step, applied=applied_delays(log))


def applied_delays(log: Log) -> dict[str, float]:
    """The delays applied to the inputs when ``log`` was read (its metadata), by channel [s]."""
    info = log.metadata.get("channels", {}) if isinstance(log.metadata, dict) else {}
    return {c: float(info[c]["delay"]) for c in REQUIRED if isinstance(info.get(c), dict) and "delay" in info[c]}


def check_windows(settings: SensorSettings, names: Sequence[str]) -> None:
    """Refuse a window naming none of the logs ``names``.

    Raises
    ------
    OptionError
        A window whose log is none of them.
    """
    for w in settings.hands_off:
        if not any(w.applies_to(n) for n in names):
            raise OptionError(f"--hands-off {w.label}: no log named '{w.log}' (the logs are {', '.join(names)})")
