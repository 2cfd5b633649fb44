"""Recording the simulated closed loop through its sensors: each channel on its own clock.

The loop (:mod:`.plant`) runs on the simulation's *raster*, ``rate`` Hz from
``t = 0``: the ECU's instants, where it reads the torque sensor and sets the
motor torque.  The channels with no rate of their own and phase 0 are logged
at those instants (one raster, one set of instants: they jitter by the
largest ``jitter`` of those channels); every other channel has a clock of its
own, ``phase + k / rate`` with its own jitter, shared by the channels of one
``(rate, phase, jitter)`` (the signals of one CAN message).

What a channel logs at its instant ``t`` (:func:`record_channel`) is its true
signal at ``t - delay`` (the motor torque as the ECU held it, every other
signal interpolated linearly between the raster's instants, exact where
``t - delay`` is one of them), or for a velocity computed from an angle, the
difference of the quantised angle over the window (at its instant and at its
clock's instant as many samples before, as an ECU differences the angles it
read: :func:`earlier`); then plus the offset,
plus the noise, quantised to the resolution.  The torque sensor's reading on
the raster without a delay is the one the ECU took (:mod:`.plant`), offset,
noise and step included.

Where the channels' clocks differ, the :class:`~epslog.log.Log` is what a
reader makes of the file: every channel resampled onto the wheel velocity's
clock by :func:`epslog.align.align`, and each channel's own samples (the
ground truth's on the raster too) in :attr:`Log.recorded
<epslog.log.Log.recorded>`.  :func:`export_raster` is what an export tool
makes of such a recording: every channel linearly interpolated onto one
raster.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import ParameterError
from ..log import REQUIRED, Log
from ..params import SensorParams

#: Instants closer than this [s] are one instant (a CAN message sent at a raster instant takes the raster's sample).
SAME_INSTANT = 1e-9


def on_raster(sensor: SensorParams) -> bool:
    """Whether a channel is logged at the raster's instants (no rate of its own, phase 0)."""
    return sensor.rate is None and sensor.phase == 0.0


def raster_jitter(sensors: Mapping[str, SensorParams]) -> float:
    """The jitter of the raster's instants [s]: the largest of the channels logged on it (0 if none is)."""
    return max((s.jitter for s in sensors.values() if on_raster(s)), default=0.0)


def raster_times(duration: float, rate: float, jitter: float, rng: np.random.Generator) -> np.ndarray:
    """The raster's instants [s], shape (n,): ``k / rate`` with the jitter (clipped to 0.4 steps; the first is 0)."""
    n = int(round(duration * rate)) + 1
    dt = 1.0 / rate
    t = np.arange(n) * dt
    if jitter > 0:
        shift = np.clip(rng.normal(0.0, jitter, n), -0.4 * dt, 0.4 * dt)
        shift[0] = 0.0
        t = t + shift
    return t


def own_clocks(sensors: Mapping[str, SensorParams], *, rate: float, end: float,
               rng: np.random.Generator) -> dict[str, np.ndarray]:  # fmt: skip
    """The instants [s] of each channel not on the raster, drawn in channel order.

    Channels of one ``(rate, phase, jitter)`` share one array (one message).
    A clock's instants are ``phase + k / rate`` up to ``end``, each moved by
    its jitter (clipped to 0.4 of its step), those outside ``[0, end]`` left out.

    Raises
    ------
    ParameterError
        A clock with fewer than two instants in the simulation (a phase past its end).
    """
    by_key: dict[tuple[float, float, float], np.ndarray] = {}
    out = {}
    for channel, s in sensors.items():
        if on_raster(s):
            continue
        key = (s.rate if s.rate is not None else rate, s.phase, s.jitter)
        if key not in by_key:
            own_rate, phase, jitter = key
            step = 1.0 / own_rate
            m = int(np.floor((end - phase) * own_rate + 1e-9)) + 1
            if m < 2:
                raise ParameterError(f"[sensors.{channel}]: rate {own_rate:g} Hz from phase {phase:g} s gives "
                                     f"fewer than 2 samples in the {end:g} s simulated")  # fmt: skip
            t = phase + np.arange(m) * step
            if jitter > 0:
                t = t + np.clip(rng.normal(0.0, jitter, m), -0.4 * step, 0.4 * step)
                t = t[(t >= 0.0) & (t <= end)]
            by_key[key] = t
        out[channel] = by_key[key]
    return out


@dataclass(eq=False, kw_only=True)
class LoopTrace:
    """The closed loop at the raster's instants (the rows of :func:`~.plant.simulate_closed_loop`).

    Attributes
    ----------
    time : ndarray, shape (n,)
        The raster's instants [s].
    rows : ndarray, shape (9, n)
        phi_s, omega_s, phi_t, omega_t, T_d, F, T_m, y2 as the ECU read it, omega_t as the ECU measured it.
    k_s, r_m : float
        Torsion-bar stiffness [Nm/rad] and gear ratio [-].
    """

    time: np.ndarray
    rows: np.ndarray
    k_s: float
    r_m: float

    def signal(self, channel: str) -> np.ndarray:
        """The true signal of a measured channel at the raster's instants, SI."""
        phi_s, om_s, phi_t, om_t, _, F, T_m, _, _ = self.rows
        return {
            "wheel_velocity": om_s,
            "torsion_bar_torque": self.k_s * (phi_s - phi_t),
            "motor_torque": T_m,
            "rack_force": F,
            "motor_velocity": om_t * self.r_m,
            "steering_angle": phi_s,
        }[channel]

    def angle(self, channel: str) -> np.ndarray:
        """The angle a velocity channel is the rate of [rad]: the wheel's, or the motor's (at the motor)."""
        return self.rows[0] if channel == "wheel_velocity" else self.rows[2] * self.r_m


def value_at(time: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``values`` (on the instants ``time``) at the instants ``at``: linear, exact where ``at`` is one of ``time``.

    Outside ``time``'s span the end values are held (the loop at rest before it starts).
    """
    out = np.interp(at, time, values)
    hi = np.clip(np.searchsorted(time, at), 0, time.size - 1)
    lo = np.maximum(hi - 1, 0)
    for idx in (lo, hi):
        same = np.abs(time[idx] - at) <= SAME_INSTANT
        out[same] = values[idx[same]]
    return out


def held_at(time: np.ndarray, values: np.ndarray, at: np.ndarray) -> np.ndarray:
    """``values`` held from each instant of ``time`` to the next (zero-order hold), at the instants ``at``."""
    idx = np.searchsorted(time, at + SAME_INSTANT, side="right") - 1
    return values[np.clip(idx, 0, time.size - 1)]


def earlier(at: np.ndarray, window: float, rate: float) -> np.ndarray:
    """The instants a velocity over ``window`` [s] takes its earlier angle at: the clock's own instant ``m`` samples
    before each of ``at`` where the window is ``m`` of its steps (``rate`` [Hz]), as an ECU differences the angles it
    read; ``at - window`` for the first ``m``, and for a window of no whole number of steps.

    An ECU differences its own samples, ``phi_k - phi_(k-m)``, not the angle exactly ``window`` before a jittered
    instant: so the velocity's running sum over every ``m``-th sample is the angle itself (up to a constant),
    which the Kalman methods rebuild (``docs/kalman.md``).
    """
    m = int(round(window * rate))
    out = at - window
    if m >= 1 and abs(window * rate - m) <= 1e-6 and at.size > m:
        out[m:] = at[:-m]
    return out


def record_channel(channel: str, sensor: SensorParams, trace: LoopTrace, instants: np.ndarray, *, rate: float,
                   rng: np.random.Generator) -> np.ndarray:  # fmt: skip
    """What ``channel``'s sensor logs at ``instants`` [s] (see the module docstring); noise drawn from ``rng``.

    ``rate`` is the raster's [Hz], the step a velocity from an angle is
    differenced over when the sensor gives no window and no rate of its own.
    """
    exact = instants is trace.time and sensor.delay == 0.0
    if channel == "torsion_bar_torque" and exact:
        return trace.rows[7].copy()  # the ECU's reading: offset, noise and step applied in the loop
    at = instants - sensor.delay
    if sensor.angle_resolution is not None or sensor.window is not None:
        window = sensor.window if sensor.window is not None else 1.0 / (sensor.rate or rate)
        angle = trace.angle(channel)
        now, before = value_at(trace.time, angle, at), value_at(trace.time, angle, earlier(at, window,
                                                                                        sensor.rate or rate))
        if sensor.angle_resolution is not None:
            step = sensor.angle_resolution
            now, before = step * np.round(now / step), step * np.round(before / step)
        y = (now - before) / window
    elif exact:
        y = trace.signal(channel).copy()
    elif channel == "motor_torque":
        y = held_at(trace.time, trace.signal(channel), at)
    else:
        y = value_at(trace.time, trace.signal(channel), at)
    if sensor.offset != 0.0:
        y = y + sensor.offset
    if sensor.noise:
        y = y + rng.normal(0.0, sensor.noise, y.shape)
    if sensor.resolution is not None:
        y = sensor.resolution * np.round(y / sensor.resolution)
    return y


def record(trace: LoopTrace, sensors: Mapping[str, SensorParams], *, rate: float, rng: np.random.Generator,
           source: str, metadata: dict) -> Log:  # fmt: skip
    """The log the sensors record of the loop: each measured channel on its clock, the ground truth on the raster.

    The channels' clocks are drawn (:func:`own_clocks`), then their noise,
    in the order of :data:`~epslog.sim.sensors.MEASURED`.  Where every
    channel is on the raster, the log's time is the raster; else see
    :func:`recorded_log`.
    """
    from .sensors import MEASURED

    t = trace.time
    clocks = own_clocks({channel: sensors[channel] for channel in MEASURED}, rate=rate, end=float(t[-1]), rng=rng)
    recorded = {}
    for channel in MEASURED:
        instants = clocks.get(channel, t)
        recorded[channel] = (instants, record_channel(channel, sensors[channel], trace, instants, rate=rate, rng=rng))
    _, _, _, om_t, T_d, F, _, _, _ = trace.rows
    truth = {"driver_torque": T_d, "shaft_velocity": om_t, "rack_force_true": F}
    if not clocks:
        channels = {name: values for name, (_, values) in recorded.items()} | truth
        return Log(time=t, channels=channels, source=source, metadata=metadata)
    return recorded_log(recorded | {name: (t, values) for name, values in truth.items()}, source=source,
                        metadata=metadata)  # fmt: skip


def recorded_log(channels: Mapping[str, tuple[np.ndarray, np.ndarray]], *, source: str, metadata: dict) -> Log:
    """The :class:`~epslog.log.Log` of channels on their own clocks, as a reader makes it of their file.

    Every channel resampled onto the wheel velocity's clock over the span all
    cover (:func:`epslog.align.align`); in :attr:`Log.recorded
    <epslog.log.Log.recorded>` each channel's own ``(time, values)``, for
    those whose instants are not the log's; what :func:`epslog.align.align`
    did in ``metadata["alignment"]``.
    """
    from ..align.series import Clock, Series, align

    clocks: dict[int, Clock] = {}
    series = []
    for name, (time, values) in channels.items():
        clock = clocks.setdefault(id(time), Clock(time=time, label=f"the clock of '{name}'"))
        series.append(Series(name, values, clock, required=name in REQUIRED))
    log = align(series, source=source, base="wheel_velocity")
    log.metadata = {**metadata, "alignment": log.metadata}
    log.recorded = {name: (time, values) for name, (time, values) in channels.items()
                    if not (time.size == log.time.size and np.array_equal(time, log.time))}  # fmt: skip
    return log


def export_raster(log: Log, rate: float) -> Log:
    """``log`` as an export tool writes it: every channel linearly interpolated onto one raster of ``rate`` Hz.

    The raster is ``k / rate`` over the span every channel covers (nothing
    extrapolated), each channel taken from its own samples
    (:attr:`Log.recorded <epslog.log.Log.recorded>`, else the log's); where
    the raster's instants are the simulation's (a steady 1 kHz raster), the
    ground truth comes through exact.  The result has one clock: its
    ``recorded`` is empty, and ``metadata["export"]`` says what was done.
    """
    own = {name: log.recorded.get(name, (log.time, values)) for name, values in log.channels.items()}
    start = max(float(t[0]) for t, _ in own.values())
    end = min(float(t[-1]) for t, _ in own.values())
    step = 1.0 / rate
    k = np.arange(int(np.ceil(start * rate - 1e-6)), int(np.floor(end * rate + 1e-6)) + 1)
    grid = k * step
    grid = grid[(grid >= start - SAME_INSTANT) & (grid <= end + SAME_INSTANT)]
    if grid.size < 2:
        raise ParameterError(f"{log.source}: an export at {rate:g} Hz leaves fewer than 2 samples")
    channels = {name: value_at(t, v, grid) for name, (t, v) in own.items()}
    meta = {key: value for key, value in log.metadata.items() if key != "alignment"}
    meta["export"] = {"rate_hz": float(rate), "interpolation": "linear", "clocks": len({id(t) for t, _ in own.values()})}
    return Log(time=grid, channels=channels, source=log.source, metadata=meta)
