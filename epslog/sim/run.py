"""Simulate a scenario into a :class:`~epslog.log.Log` with sensors and ground truth."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import EpslogError
from ..log import Log
from ..params import Params, SensorParams
from .scenarios import SCENARIOS
from .sensors import recording_sensors


@dataclass(frozen=True, kw_only=True)
class SimulationSettings:
    """The closed loop around the plant: driver, ECU assist, integration, and the sensors it is recorded through.

    Attributes
    ----------
    rate : float
        The simulation's raster [Hz]: the ECU's sample rate, and the log's
        (the rate of every channel whose sensor has none of its own).
    substeps : int
        RK4 substeps per sample (fine step = 1/(rate*substeps)).
    Kp, Ki, Kd : float
        Driver's PID on the wheel angle [Nm/rad, Nm/(rad s), Nm s/rad].
    tau_d : float
        Driver's neuromuscular lag [s]; bounds dT_d/dt.
    Td_max : float
        Driver's torque limit [Nm].
    boost_standstill : float
        Assist gain of the boost curve at standstill [-].
    boost_speed : float
        Speed at which the boost gain has halved [m/s].
    tau0 : float
        Torque below which the boost curve gives little assist [Nm].
    c_damp : float
        Active damping of the ECU at the intermediate shaft [Nm s/rad].
    Tm_max : float
        Motor torque limit [Nm].
    tau_release : float
        Time constant of the driver's torque falling to zero when the hands
        leave the wheel (release tests) [s].
    sensors : mapping of str to SensorParams
        ``[sensors.<channel>]`` tables over those of the parameter set
        (``Params.sensors``), which are over the ``ideal`` profile's: each
        replaces the sensor of its channel whole
        (:func:`epslog.sim.sensors.recording_sensors`).  Empty: the
        parameter set's sensors, else the ideal ones.
    """

    rate: float = 1000.0
    substeps: int = 10
    Kp: float = 20.0
    Ki: float = 40.0
    Kd: float = 1.2
    tau_d: float = 0.05
    Td_max: float = 8.0
    boost_standstill: float = 12.0
    boost_speed: float = 8.0
    tau0: float = 1.0
    c_damp: float = 0.6
    Tm_max: float = 5.0
    tau_release: float = 0.01
    sensors: Mapping[str, SensorParams] = field(default_factory=dict)


def simulate(
    scenario: str,
    params: Params,
    *,
    rng: np.random.Generator,
    settings: SimulationSettings | None = None,
    duration: float | None = None,
) -> Log:
    """Simulate ``scenario`` and return the log its sensors record.

    Parameters
    ----------
    scenario : str
        A name of :data:`~epslog.sim.scenarios.SCENARIOS`.
    params : Params
        Plant and tyre parameters, and (``Params.sensors``) the sensors of
        the parameter file.
    rng : numpy.random.Generator
        Source of the sensor noise and sample-time jitter.
    settings : SimulationSettings, optional
        Driver, ECU and sensors; the defaults if omitted.
    duration : float, optional
        Length [s]; the scenario's own by default (longer runs repeat its
        profile, for benchmarks).

    Returns
    -------
    Log
        Measured channels (``wheel_velocity``, ``torsion_bar_torque``,
        ``motor_torque``, ``rack_force``, ``motor_velocity``,
        ``steering_angle``) and ground truth (``driver_torque``,
        ``shaft_velocity``, ``rack_force_true``).  Where every measured
        channel is on the raster, the log's time is the raster; else the log
        is what a reader makes of the recording (every channel on the wheel
        velocity's clock, each one's own samples in ``Log.recorded``: see
        :mod:`epslog.sim.recording`).  ``metadata["sensors"]`` holds the
        ``[sensors.<channel>]`` keys of every measured channel.

    Raises
    ------
    ParameterError
        A sensor table for a ground-truth channel, an angle on a channel that
        is not a velocity, a clock with too few samples.
    """
    from .plant import simulate_closed_loop
    from .recording import LoopTrace, raster_jitter, raster_times, record

    if scenario not in SCENARIOS:
        raise EpslogError(f"unknown scenario '{scenario}' (choose from {', '.join(SCENARIOS)})")
    sc = SCENARIOS[scenario]
    s = settings or SimulationSettings()
    sensors = recording_sensors((params.source, params.sensors), ("the simulation settings", s.sensors))
    duration = sc.duration if duration is None else float(duration)
    t = raster_times(duration, s.rate, raster_jitter(sensors), rng)
    n = t.shape[0]
    prof = sc.profile_at(np.mod(t, sc.duration) if duration > sc.duration else t)
    dref = np.gradient(prof.ref, t)
    gain = s.boost_standstill / (1.0 + prof.speed / s.boost_speed)
    # the draws keep one order (jitter, the ECU's noise, the channels' clocks, the logged sensors'), so that a
    # seed reproduces; the ECU's damping sees the motor velocity with the noise of its sensor
    n_y2 = rng.normal(0.0, sensors["torsion_bar_torque"].noise or 0.0, n)
    n_om = rng.normal(0.0, sensors["motor_velocity"].noise or 0.0, n) / params.plant.r_m
    out = np.empty((9, n))
    hands = np.ones(n) if prof.hands is None else prof.hands
    simulate_closed_loop(t, prof.ref, dref, params.tyre.k * prof.k_scale, hands, gain,
                         _constants(params, s, sensors["torsion_bar_torque"]), n_y2, n_om, s.substeps, out)  # fmt: skip
    if not np.all(np.isfinite(out)):
        raise EpslogError(f"simulation of '{scenario}' diverged; check the parameters")
    meta = {
        "scenario": scenario,
        "description": sc.description,
        "duration_s": duration,
        "rate_hz": s.rate,
        "settings": {k: v for k, v in asdict(s).items() if k != "sensors"},
        "hands_off_s": [list(w) for w in _repeated(sc.hands_off, sc.duration, duration)],
        "sensors": {channel: sensor.to_dict() for channel, sensor in sensors.items()},
    }
    trace = LoopTrace(time=t, rows=out, k_s=params.plant.k_s, r_m=params.plant.r_m)
    return record(trace, sensors, rate=s.rate, rng=rng, source=f"simulated '{scenario}'", metadata=meta)


def _repeated(windows, period: float, duration: float) -> list[tuple[float, float]]:
    """The scenario's windows [s] over a run of ``duration`` that repeats its profile every ``period``."""
    out = []
    start = 0.0
    while start < duration:
        out.extend((start + a, min(start + b, duration)) for a, b in windows if start + a < duration)
        start += period
    return out


def _constants(params: Params, s: SimulationSettings, torque: SensorParams) -> np.ndarray:
    """The constants of the compiled loop, in the order of :data:`~epslog.sim.plant.SIM_CONSTANTS`.

    ``torque`` is the torque sensor the ECU reads: its step (0: none) and offset.
    """
    from .plant import SIM_CONSTANTS

    p = params.plant
    consts = dict(
        J_s=p.J_s, d_s=p.d_s, k_s=p.k_s, J_t=p.J_t, d_m=p.d_m, r_t=p.r_t, r_m=p.r_m,
        d_tyre=params.tyre.d, Kp=s.Kp, Ki=s.Ki, Kd=s.Kd, tau_d=s.tau_d, Td_max=s.Td_max,
        tau0=s.tau0, c_damp=s.c_damp, Tm_max=s.Tm_max, q_y2=torque.resolution or 0.0, F_c=p.F_c,
        tau_release=s.tau_release, y2_offset=torque.offset,
    )  # fmt: skip
    return np.array([consts[name] for name in SIM_CONSTANTS], dtype=np.float64)
