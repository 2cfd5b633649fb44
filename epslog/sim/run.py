"""Simulate a scenario into a :class:`~epslog.log.Log` with sensors and ground truth."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field, fields, replace

import numpy as np

from ..errors import EpslogError
from ..log import Log
from ..params import Params
from .scenarios import SCENARIOS


@dataclass(frozen=True, kw_only=True)
class SensorModel:
    """Noise (standard deviation) and quantisation step of each logged sensor, SI units.

    The defaults are those of a production column EPS with a lab rack force
    sensor: a 0.1 deg steering-angle sensor differentiated in the ECU, a 12-bit
    torque sensor, motor torque from the phase currents, a motor encoder.
    """

    wheel_velocity_noise: float = 0.002      # rad/s
    wheel_velocity_step: float = 0.001       # rad/s
    torque_noise: float = 0.005              # Nm
    torque_step: float = 1.0 / 256.0         # Nm
    motor_torque_noise: float = 0.002        # Nm
    motor_torque_step: float = 0.001         # Nm
    rack_force_noise: float = 3.0            # N
    rack_force_step: float = 1.0             # N
    motor_velocity_noise: float = 0.05       # rad/s at the motor
    motor_velocity_step: float = 0.01        # rad/s at the motor
    steering_angle_step: float = np.deg2rad(0.1)  # rad
    time_jitter: float = 10e-6               # s, standard deviation of the sample instants

    def scaled(self, factor: float) -> SensorModel:
        """The same sensors with every noise standard deviation times ``factor`` (quantisation and jitter kept)."""
        if not (factor >= 0 and np.isfinite(factor)):
            raise ValueError(f"noise scale must be finite and >= 0, got {factor}")
        noises = {f.name: getattr(self, f.name) * factor for f in fields(self) if f.name.endswith("_noise")}
        return replace(self, **noises)


@dataclass(frozen=True, kw_only=True)
class SimulationSettings:
    """The closed loop around the plant: driver, ECU assist, integration.

    Attributes
    ----------
    rate : float
        Sensor sample rate [Hz].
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
    sensors: SensorModel = field(default_factory=SensorModel)


def simulate(
    scenario: str,
    params: Params,
    *,
    rng: np.random.Generator,
    settings: SimulationSettings | None = None,
    duration: float | None = None,
) -> Log:
    """Simulate ``scenario`` and return the sampled log.

    Parameters
    ----------
    scenario : str
        A name of :data:`~epslog.sim.scenarios.SCENARIOS`.
    params : Params
        Plant and tyre parameters.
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
        ``shaft_velocity``, ``rack_force_true``).
    """
    from .plant import simulate_closed_loop

    if scenario not in SCENARIOS:
        raise EpslogError(f"unknown scenario '{scenario}' (choose from {', '.join(SCENARIOS)})")
    sc = SCENARIOS[scenario]
    s = settings or SimulationSettings()
    duration = sc.duration if duration is None else float(duration)
    t = _sample_times(duration, s, rng)
    n = t.shape[0]
    prof = sc.profile_at(np.mod(t, sc.duration) if duration > sc.duration else t)
    dref = np.gradient(prof.ref, t)
    gain = s.boost_standstill / (1.0 + prof.speed / s.boost_speed)
    # the draws keep one order (jitter, the ECU's noise, then the logged sensors'), so that a seed reproduces
    n_y2 = rng.normal(0.0, s.sensors.torque_noise, n)
    n_om = rng.normal(0.0, s.sensors.motor_velocity_noise, n) / params.plant.r_m
    out = np.empty((9, n))
    hands = np.ones(n) if prof.hands is None else prof.hands
    simulate_closed_loop(t, prof.ref, dref, params.tyre.k * prof.k_scale, hands, gain, _constants(params, s), n_y2,
                         n_om, s.substeps, out)  # fmt: skip
    if not np.all(np.isfinite(out)):
        raise EpslogError(f"simulation of '{scenario}' diverged; check the parameters")
    meta = {
        "scenario": scenario,
        "description": sc.description,
        "duration_s": duration,
        "rate_hz": s.rate,
        "settings": {k: v for k, v in asdict(s).items() if k != "sensors"},
        "hands_off_s": [list(w) for w in _repeated(sc.hands_off, sc.duration, duration)],
        "sensors": asdict(s.sensors),
    }
    channels = _channels(out, s.sensors, params.plant.r_m, rng)
    return Log(time=t, channels=channels, source=f"simulated '{scenario}'", metadata=meta)


def _repeated(windows, period: float, duration: float) -> list[tuple[float, float]]:
    """The scenario's windows [s] over a run of ``duration`` that repeats its profile every ``period``."""
    out = []
    start = 0.0
    while start < duration:
        out.extend((start + a, min(start + b, duration)) for a, b in windows if start + a < duration)
        start += period
    return out


def _sample_times(duration: float, s: SimulationSettings, rng: np.random.Generator) -> np.ndarray:
    """The sample instants [s], shape (n,): the rate's grid with the sensors' jitter (the first instant 0)."""
    n = int(round(duration * s.rate)) + 1
    dt = 1.0 / s.rate
    t = np.arange(n) * dt
    if s.sensors.time_jitter > 0:
        jitter = np.clip(rng.normal(0.0, s.sensors.time_jitter, n), -0.4 * dt, 0.4 * dt)
        jitter[0] = 0.0
        t = t + jitter
    return t


def _constants(params: Params, s: SimulationSettings) -> np.ndarray:
    """The constants of the compiled loop, in the order of :data:`~epslog.sim.plant.SIM_CONSTANTS`."""
    from .plant import SIM_CONSTANTS

    p = params.plant
    consts = dict(
        J_s=p.J_s, d_s=p.d_s, k_s=p.k_s, J_t=p.J_t, d_m=p.d_m, r_t=p.r_t, r_m=p.r_m,
        d_tyre=params.tyre.d, Kp=s.Kp, Ki=s.Ki, Kd=s.Kd, tau_d=s.tau_d, Td_max=s.Td_max,
        tau0=s.tau0, c_damp=s.c_damp, Tm_max=s.Tm_max, q_y2=s.sensors.torque_step, F_c=p.F_c,
        tau_release=s.tau_release,
    )  # fmt: skip
    return np.array([consts[name] for name in SIM_CONSTANTS], dtype=np.float64)


def _channels(out: np.ndarray, sens: SensorModel, r_m: float, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """The logged channels from the loop's rows (see :func:`~epslog.sim.plant.simulate_closed_loop`).

    Each sensor adds its noise (drawn from ``rng`` in the order of the
    channels) and quantizes; the ground truth is logged as it is.
    """
    phi_s, om_s, phi_t, om_t, T_d, F, T_m, y2m, om_m = out

    def sensor(x: np.ndarray, noise: float, step: float) -> np.ndarray:
        y = x + rng.normal(0.0, noise, x.shape) if noise > 0 else x.copy()
        return step * np.round(y / step) if step > 0 else y

    return {
        "wheel_velocity": sensor(om_s, sens.wheel_velocity_noise, sens.wheel_velocity_step),
        "torsion_bar_torque": y2m,
        "motor_torque": sensor(T_m, sens.motor_torque_noise, sens.motor_torque_step),
        "rack_force": sensor(F, sens.rack_force_noise, sens.rack_force_step),
        "motor_velocity": sensor(om_t * r_m, sens.motor_velocity_noise, sens.motor_velocity_step),
        "steering_angle": sensor(phi_s, 0.0, sens.steering_angle_step),
        "driver_torque": T_d,
        "shaft_velocity": om_t,
        "rack_force_true": F,
    }
