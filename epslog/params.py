"""Parameter sets: the plant of eq. (1)-(2), the observer bounds, the tyre model.

Parameters carry the paper's symbols.  A parameter file is TOML with the
tables ``[plant]``, ``[observer]``, (for the simulator) ``[tyre]``, (for
the Kalman methods, all keys optional) ``[kalman]`` and (all optional) one
``[sensors.<channel>]`` table per logged channel whose sensor is known; it
overrides any subset of the built-in preset (:func:`default_params`), whose
Table I values are partly inferred from a damaged extraction of the paper
(see ``docs/model.md``).  All values are SI.
"""

from __future__ import annotations

import math
import tomllib
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ParameterError, did_you_mean
from .files import excerpt, read_bounded_text, toml_error


@dataclass(frozen=True, kw_only=True)
class PlantParams:
    """Column EPS plant of eq. (1): two inertias coupled by the torsion bar.

    The lower inertia ``J_t`` is either given directly (a testbed identifies
    it as one number, ``epslog identify``) or follows from ``I_c``, ``I_m``
    and ``m`` by eq. (2); :func:`load_params` takes either form.

    Attributes
    ----------
    J_s : float
        Inertia of the steering wheel and upper column [kg m^2].
    d_s : float
        Viscous damping of the steering column [Nm s/rad].
    d_m : float
        Viscous damping of the intermediate shaft and motor, at the shaft [Nm s/rad].
    k_s : float
        Stiffness of the torsion bar of the torque sensor [Nm/rad].
    r_t : float
        Pinion radius [m].
    r_m : float
        Gear ratio from the motor shaft to the intermediate shaft [-].
    J_t : float
        Inertia of the lower part seen at the intermediate shaft [kg m^2]:
        the value given, or eq. (2) of the three below.
    I_c, I_m, m : float or None
        Intermediate shaft inertia [kg m^2], motor shaft inertia [kg m^2]
        and rack mass [kg]; ``None`` where ``J_t`` is given directly.
    F_c : float
        Coulomb friction of the rack [N], ``>= 0``.  The simulator applies it
        (``F_c tanh(omega_t / FRICTION_VELOCITY)`` at the pinion, see
        :func:`epslog.model.rack_friction`) and ``epslog identify`` measures
        it; the estimators' model has no friction term, so their rack force
        is the force at the pinion, friction included.
    """

    J_s: float
    d_s: float
    d_m: float
    k_s: float
    r_t: float
    r_m: float
    J_t: float = None  # type: ignore[assignment]  # filled from eq. (2) when not given
    I_c: float | None = None
    I_m: float | None = None
    m: float | None = None
    F_c: float = 0.0

    def __post_init__(self) -> None:
        parts = (self.I_c, self.I_m, self.m)
        if self.J_t is None:
            if any(v is None for v in parts):
                raise ValueError("PlantParams needs J_t, or all of I_c, I_m and m")
            from .model import shaft_inertia

            object.__setattr__(self, "J_t", shaft_inertia(I_c=self.I_c, I_m=self.I_m, m=self.m,
                                                          r_m=self.r_m, r_t=self.r_t))  # fmt: skip

    @property
    def J_t_from_parts(self) -> bool:
        """Whether ``J_t`` is eq. (2) of ``I_c``, ``I_m``, ``m`` (rather than given directly)."""
        return self.I_c is not None


@dataclass(frozen=True, kw_only=True)
class ObserverParams:
    """Bounds and adaptation constants of the three observers.

    Attributes
    ----------
    L1 : float
        Bound on ``|dT_d/dt|`` [Nm/s]; gives the gains (12) of observer A.
    L2 : float
        Bound on ``|d omega_t/dt|`` [rad/s^2]; gives the gains (17) of observer B.
    alpha : float
        Rate of change of the adaptive gain ``k5`` outside/inside the band (23a).
    beta : float
        Half-width of the band ``|e3| <= beta`` [rad/s] (23a).
    gamma : float
        Rate of growth of ``k5`` while ``k5 <= delta`` (23a).
    delta : float
        Lower bound of ``k5`` (23a); ``k5`` starts there.
    epsilon : float
        Ratio in ``k6 = 2 * epsilon * k5`` (23b).
    """

    L1: float
    L2: float
    alpha: float
    beta: float
    gamma: float
    delta: float
    epsilon: float


@dataclass(frozen=True, kw_only=True)
class TyreParams:
    """Spring-damper tyre model (25), ``F = d r_t omega_t + k r_t phi_t``; simulator only.

    Attributes
    ----------
    d : float
        Damping [N s/m].
    k : float
        Stiffness [N/m] (the simulator's scenarios scale it over time).
    """

    d: float
    k: float


@dataclass(frozen=True, kw_only=True)
class KalmanParams:
    """Noise levels of the Kalman filter and smoother (``--method kalman``, ``smoother``).

    Every key is optional: ``None`` (the key absent from the file) means
    "derive it from the log being processed", as ``docs/kalman.md`` explains
    (sensor noise from the high-frequency residual of the channel, the two
    process-noise densities by maximum likelihood of the filter's innovations).

    Attributes
    ----------
    wheel_velocity_noise : float or None
        Standard deviation of the noise of y1, the wheel-velocity sensor [rad/s].
    torque_noise : float or None
        Standard deviation of the noise of y2, the torque sensor [Nm].
    motor_torque_noise : float or None
        Standard deviation of the noise of the logged motor torque T_m, at the
        motor shaft [Nm]; it enters the model as process noise through the input.
    driver_torque_q : float or None
        Spectral density of the white noise driving ``d^2 T_d/dt^2`` (T_d is an
        integrated random walk) [Nm^2/s^3].
    rack_force_q : float or None
        Spectral density of the white noise driving ``d^2 F/dt^2`` [N^2/s^3].
    """

    wheel_velocity_noise: float | None = None
    torque_noise: float | None = None
    motor_torque_noise: float | None = None
    driver_torque_q: float | None = None
    rack_force_q: float | None = None


@dataclass(frozen=True, kw_only=True)
class SensorParams:
    """What is known of the sensor behind one logged channel (a ``[sensors.<channel>]`` table).

    The same description serves the two sides of a rig: the simulator
    records a channel through it (``epslog simulate``), and the estimators
    undo what can be undone (the offset, the delay) and take the rest
    (resolution, noise) as what the channel's noise cannot be below.  Values
    are in the channel's SI unit (:data:`epslog.log.UNITS`) or in seconds.

    Attributes
    ----------
    offset : float
        What the sensor adds to the true value [channel unit]: the logged
        value is ``true + offset``.
    delay : float
        How late the logged value is [s]: the value logged at ``t`` is the
        true one at ``t - delay``.
    resolution : float or None
        Quantisation step [channel unit]; ``None``: not known (found from
        the log where needed).
    noise : float or None
        Standard deviation of the sensor's noise [channel unit]; ``None``:
        not known.
    rate : float or None
        The channel's own sample rate [Hz] (a CAN message's); ``None``: the
        log's.
    phase : float
        Time of the channel's first sample after the log's start [s] (its
        place in a bus schedule).
    jitter : float
        Standard deviation of the channel's sample instants [s].
    angle_resolution : float or None
        For a velocity computed from an angle sensor (``wheel_velocity``
        from the steering-angle sensor, ``motor_velocity`` from the motor's
        encoder): the angle's quantisation step [rad]; ``None``: a velocity
        sensor of its own.
    window : float or None
        For such a velocity: the time over which the angle is differenced [s]
        (the sample step where ``None``).
    """

    offset: float = 0.0
    delay: float = 0.0
    resolution: float | None = None
    noise: float | None = None
    rate: float | None = None
    phase: float = 0.0
    jitter: float = 0.0
    angle_resolution: float | None = None
    window: float | None = None

    def to_dict(self) -> dict[str, float]:
        """The keys a parameter file gives for it: those set (``None`` and zero offsets, delays left out)."""
        defaults = SensorParams()
        return {k: v for k, v in asdict(self).items() if v is not None and v != getattr(defaults, k)}


@dataclass(frozen=True, kw_only=True)
class Params:
    """A complete parameter set.

    ``sensors`` maps a canonical channel name (:data:`epslog.log.CANONICAL`)
    to its :class:`SensorParams`, for the channels whose sensor is known; a
    channel absent from it is taken as recorded (no offset, no delay).
    """

    plant: PlantParams
    observer: ObserverParams
    tyre: TyreParams
    kalman: KalmanParams = field(default_factory=KalmanParams)
    sensors: Mapping[str, SensorParams] = field(default_factory=dict)
    source: str = "built-in preset 'paper'"

    def sensor(self, channel: str) -> SensorParams:
        """The sensor of ``channel``: its ``[sensors.<channel>]`` table, else one without offset or delay."""
        return self.sensors.get(channel, _NO_SENSOR)

    def to_dict(self) -> dict[str, dict[str, float]]:
        """The parameters as nested dicts, in the parameter file's layout.

        ``[kalman]`` holds only the keys that are set (``None``, derived from
        the log, is left out).
        """
        out = {name: asdict(getattr(self, name)) for name in _TABLES}
        out["plant"] = {k: v for k, v in out["plant"].items() if v is not None}
        out["kalman"] = {k: v for k, v in out["kalman"].items() if v is not None}
        sensors = {name: sensor.to_dict() for name, sensor in self.sensors.items()}
        if any(sensors.values()):
            out["sensors"] = {name: values for name, values in sensors.items() if values}
        return out

    def to_toml(self) -> str:
        """The parameters as a TOML parameter file that :func:`load_params` reads back.

        Each key has its SI unit and meaning beside it as a comment
        (:data:`PARAM_UNITS`), and the file begins with what ``preset`` is.
        """
        lines = [f"# epslog parameters (from {self.source}); SI units, given beside each key.", *PRESET_HELP,
                 'preset = "none"']  # fmt: skip
        tables = self.to_dict()
        sensors = tables.pop("sensors", {})
        for table, values in tables.items():
            lines.append(f"\n[{table}]")
            if table == "kalman":
                lines.append("# keys left out are derived from each log (docs/kalman.md); any of these may be set:")
                lines.extend(f"# {key} = ...  # {unit}  {what}" for key, (unit, what) in PARAM_UNITS[table].items()
                             if key not in values)  # fmt: skip
            if table == "plant" and self.plant.J_t_from_parts:
                # J_t follows from I_c, I_m and m: written as a comment, so that editing them keeps it so
                values = {k: v for k, v in values.items() if k != "J_t"}
                lines.append(f"# J_t = {self.plant.J_t!r} by eq. (2) of I_c, I_m and m (or give J_t instead)")
            pairs = [(f"{key} = {value!r}", PARAM_UNITS[table][key]) for key, value in values.items()]
            width = max((len(text) for text, _ in pairs), default=0)
            lines.extend(f"{text:<{width}}  # {unit}  {what}" for text, (unit, what) in pairs)
        for channel, values in sensors.items():
            lines.append(f"\n[sensors.{channel}]")
            pairs = [(f"{key} = {value!r}", _sensor_unit(key, channel)) for key, value in values.items()]
            width = max(len(text) for text, _ in pairs)
            lines.extend(f"{text:<{width}}  # {unit}  {what}" for text, (unit, what) in pairs)
        return "\n".join(lines) + "\n"


#: What the ``preset`` key of a parameter file is, as ``epslog params`` writes it (comment lines).
PRESET_HELP = (
    "#",
    "# preset: where the keys a file leaves out come from.",
    '#   "paper" (the default, when the key is absent): the built-in preset, the parameters of the paper',
    "#            (Table I, partly inferred: docs/model.md) and tuned observer bounds (epslog/presets/paper.toml);",
    '#   "none":  every [plant] key must be given (J_t, or I_c, I_m and m; F_c may be left out, 0), so that',
    "#            no inferred Table I value is used for a testbed by accident; [observer] and [tyre] keys",
    "#            left out still come from the paper preset.",
    "# This file gives every key: edit the values for your testbed, or delete lines to take the preset's",
    '# (with preset = "paper").',
)

#: The SI unit and the meaning of each parameter, by table (the comments ``epslog params`` writes).
PARAM_UNITS: dict[str, dict[str, tuple[str, str]]] = {
    "plant": {
        "J_s": ("kg m^2", "inertia of the steering wheel and upper column"),
        "I_c": ("kg m^2", "inertia of the intermediate shaft"),
        "I_m": ("kg m^2", "inertia of the motor shaft"),
        "m": ("kg", "mass of the steering rack"),
        "d_s": ("Nm s/rad", "viscous damping of the steering column"),
        "d_m": ("Nm s/rad", "viscous damping of the intermediate shaft and motor"),
        "k_s": ("Nm/rad", "stiffness of the torsion bar (torque sensor)"),
        "r_t": ("m", "pinion radius"),
        "r_m": ("-", "gear ratio from the motor shaft to the intermediate shaft"),
        "J_t": ("kg m^2", "inertia of the lower column at the intermediate shaft (or eq. (2) of I_c, I_m, m)"),
        "F_c": ("N", "Coulomb friction of the rack (0: none)"),
    },
    "observer": {
        "L1": ("Nm/s", "bound on |dT_d/dt|: the gains (12)"),
        "L2": ("rad/s^2", "bound on |d omega_t/dt|: the gains (17)"),
        "alpha": ("rad^(1/2)/s^(5/2)", "rate of change of k5 (23a)"),
        "beta": ("rad/s", "half-width of the band |e3| <= beta (23a)"),
        "gamma": ("rad^(1/2)/s^(5/2)", "growth rate of k5 while k5 <= delta (23a)"),
        "delta": ("rad^(1/2)/s^(3/2)", "lower bound (and start) of k5 (23a)"),
        "epsilon": ("rad^(1/2)/s^(3/2)", "k6 = 2 epsilon k5 (23b)"),
    },
    "tyre": {
        "d": ("N s/m", "damping of the tyre model (25); simulator only"),
        "k": ("N/m", "stiffness of the tyre model (25); simulator only"),
    },
    "kalman": {
        "wheel_velocity_noise": ("rad/s", "standard deviation of the wheel-velocity sensor's noise"),
        "torque_noise": ("Nm", "standard deviation of the torque sensor's noise"),
        "motor_torque_noise": ("Nm", "standard deviation of the logged motor torque's noise"),
        "driver_torque_q": ("Nm^2/s^3", "spectral density of the noise driving d^2 T_d/dt^2"),
        "rack_force_q": ("N^2/s^3", "spectral density of the noise driving d^2 F/dt^2"),
    },
}


#: The meaning of each ``[sensors.<channel>]`` key; its unit is the channel's (``unit``) or seconds.
SENSOR_KEYS: dict[str, tuple[str, str]] = {
    "offset": ("unit", "what the sensor adds to the true value"),
    "delay": ("s", "how late the logged value is"),
    "resolution": ("unit", "quantisation step"),
    "noise": ("unit", "standard deviation of the sensor's noise"),
    "rate": ("Hz", "the channel's own sample rate"),
    "phase": ("s", "time of the channel's first sample after the log's start"),
    "jitter": ("s", "standard deviation of the sample instants"),
    "angle_resolution": ("rad", "quantisation step of the angle the velocity is computed from"),
    "window": ("s", "time over which that angle is differenced"),
}
_SENSOR_CHECKS = {"resolution": "positive", "noise": "non-negative", "rate": "positive", "phase": "non-negative",
                  "jitter": "non-negative", "angle_resolution": "positive", "window": "positive"}  # fmt: skip
_NO_SENSOR = SensorParams()


def _sensor_unit(key: str, channel: str) -> tuple[str, str]:
    from .log import UNITS

    unit, what = SENSOR_KEYS[key]
    return (UNITS.get(channel, "-") if unit == "unit" else unit), what


_TABLES: dict[str, type] = {
    "plant": PlantParams, "observer": ObserverParams, "tyre": TyreParams, "kalman": KalmanParams,
}  # fmt: skip
# Every parameter is a physical constant or a bound: all must be > 0 (but friction, which may be absent).
_POSITIVE = {"plant", "observer", "tyre", "kalman"}
_NON_NEGATIVE = {"plant.F_c"}
# The [plant] keys always needed, and the three eq. (2) makes J_t of when J_t is not given.
_PLANT_REQUIRED = ("J_s", "d_s", "d_m", "k_s", "r_t", "r_m")
_PLANT_PARTS = ("I_c", "I_m", "m")
# Tables whose keys may be absent everywhere (None: derived from the log).
_OPTIONAL = {"kalman"}


def default_params() -> Params:
    """The built-in preset ``paper``: Table I of the paper and tuned observer bounds."""
    text = resources.files("epslog").joinpath("presets/paper.toml").read_text(encoding="utf-8")
    data = tomllib.loads(text)
    return _build(data, base=None, source="built-in preset 'paper'")


def load_params(path: str | Path | None = None) -> Params:
    """Load a parameter file over the built-in preset.

    Parameters
    ----------
    path : str or Path or None
        A TOML file with any of the tables ``[plant]``, ``[observer]``,
        ``[tyre]``, ``[kalman]``, ``[sensors.<channel>]``.  Keys it sets override the preset; the rest
        keep the preset's values (``[kalman]`` keys left out are derived from
        each log).  A top-level ``preset = "none"`` makes every
        ``[plant]`` value required, so that no inferred Table I value is used
        for a testbed by accident (observer bounds and tyre still default to
        the preset).  ``None`` returns the preset.

    Raises
    ------
    ParameterError
        The file is missing, no regular file (a device, a FIFO, a folder),
        larger than ``SIZE_LIMITS["parameter file"]``
        (:data:`epslog.files.SIZE_LIMITS`), or not TOML (the line and column
        named, none of its text), or has an unknown table or key, a
        non-numeric or non-finite value, or a value that is not positive.
    """
    if path is None:
        return default_params()
    path = Path(path)
    if not path.exists() and not path.is_symlink():
        raise ParameterError(f"parameter file not found: {path}")
    text = read_bounded_text(path, kind="parameter file", error=ParameterError)
    return loads_params(text, source=str(path))


def loads_params(text: str, *, source: str = "<text>") -> Params:
    """:func:`load_params` of a parameter file's text (``source`` names it in messages)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{source}: not valid TOML: {toml_error(exc)}") from None
    return _build(data, base=default_params(), source=source)


def _build(data: dict[str, Any], *, base: Params | None, source: str) -> Params:
    data = dict(data)
    preset = data.pop("preset", "paper")
    if preset not in ("paper", "none"):
        raise ParameterError(f"{source}: 'preset' must be \"paper\" or \"none\", got {excerpt(preset)}")
    sensors = _sensors(data.pop("sensors", {}), base.sensors if base is not None else {}, source)
    for table in data:
        if table not in _TABLES:
            raise ParameterError(
                f"{source}: unknown table [{excerpt(table)[1:-1]}]{did_you_mean(table[:64], (*_TABLES, 'sensors'))}"
            )
    parts = {}
    for table, cls in _TABLES.items():
        given = data.get(table, {})
        if not isinstance(given, dict):
            raise ParameterError(f"{source}: '{table}' must be a table [{table}]")
        names = [f.name for f in fields(cls)]
        for key in given:
            if key not in names:
                raise ParameterError(
                    f"{source}: unknown key {excerpt(key)} in [{table}]{did_you_mean(key[:64], names)}"
                )
        given = {key: _number(value, f"{table}.{key}", source) for key, value in given.items()}
        inherit = base is not None and not (preset == "none" and table == "plant")
        if table == "plant":
            parts[table] = _plant(given, base.plant if inherit else None, source)
            continue
        values = {}
        for key in names:
            if key in given:
                values[key] = given[key]
            elif inherit:
                values[key] = getattr(getattr(base, table), key)
            elif table in _OPTIONAL:
                values[key] = None
            else:
                raise ParameterError(f"{source}: missing key '{key}' in [{table}]")
        parts[table] = cls(**values)
    return Params(**parts, sensors=sensors, source=source)


def _sensors(given: Any, base: Mapping[str, SensorParams], source: str) -> dict[str, SensorParams]:
    """The ``[sensors.<channel>]`` tables over those of ``base`` (a channel's keys given replace its keys)."""
    from .log import CANONICAL

    if not isinstance(given, dict):
        raise ParameterError(f"{source}: 'sensors' must be tables [sensors.<channel>]")
    out = dict(base)
    names = [f.name for f in fields(SensorParams)]
    for channel, table in given.items():
        if channel not in CANONICAL or channel == "time":
            raise ParameterError(f"{source}: unknown channel [sensors.{excerpt(channel)[1:-1]}]"
                                 f"{did_you_mean(channel[:64], CANONICAL[1:])}")  # fmt: skip
        if not isinstance(table, dict):
            raise ParameterError(f"{source}: 'sensors.{channel}' must be a table [sensors.{channel}]")
        values = {}
        for key, value in table.items():
            if key not in names:
                raise ParameterError(f"{source}: unknown key {excerpt(key)} in [sensors.{channel}]"
                                     f"{did_you_mean(key[:64], names)}")  # fmt: skip
            where = f"sensors.{channel}.{key}"
            number = _number(value, where, source)
            check = _SENSOR_CHECKS.get(key)
            if check == "positive" and not number > 0:
                raise ParameterError(f"{source}: '{where}' must be positive, got {number!r}")
            if check == "non-negative" and number < 0:
                raise ParameterError(f"{source}: '{where}' must not be negative, got {number!r}")
            values[key] = number
        out[channel] = replace(out.get(channel, _NO_SENSOR), **values)
    return out


def _plant(given: dict[str, float], base: PlantParams | None, source: str) -> PlantParams:
    """The ``[plant]`` table: ``J_t`` directly, or ``I_c``, ``I_m`` and ``m`` of eq. (2)."""
    values: dict[str, float | None] = {}
    for key in _PLANT_REQUIRED:
        if key in given:
            values[key] = given[key]
        elif base is not None:
            values[key] = getattr(base, key)
        else:
            raise ParameterError(f"{source}: missing key '{key}' in [plant]")
    values["F_c"] = given.get("F_c", base.F_c if base is not None else 0.0)
    parts = [key for key in _PLANT_PARTS if key in given]
    if "J_t" in given:
        if parts and len(parts) < len(_PLANT_PARTS):
            raise ParameterError(f"{source}: [plant] gives J_t and {', '.join(parts)}: "
                                 "give J_t alone, or I_c, I_m and m (eq. (2))")  # fmt: skip
        values["J_t"] = given["J_t"]
        if parts:
            values.update({key: given[key] for key in _PLANT_PARTS})
            implied = PlantParams(**{**values, "J_t": None}).J_t
            if not math.isclose(implied, given["J_t"], rel_tol=1e-9):
                raise ParameterError(f"{source}: [plant] J_t = {given['J_t']!r} disagrees with eq. (2) of "
                                     f"I_c, I_m and m ({implied!r}): give one or the other")  # fmt: skip
        return PlantParams(**values)
    for key in _PLANT_PARTS:
        if key in given:
            values[key] = given[key]
        elif base is not None and base.J_t_from_parts:
            values[key] = getattr(base, key)
        else:
            raise ParameterError(f"{source}: missing key '{key}' in [plant] (or give J_t directly)")
    return PlantParams(**values)


#: Largest magnitude of any parameter [SI]: a steering system's stiffness, force or gain is orders of magnitude
#: below it, and products of values up to it and of signals stay far inside the floating-point range (a value
#: near 1e308 would overflow the estimates and every metric of them).
MAX_MAGNITUDE = 1e12


def _number(value: Any, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{source}: '{key}' must be a number, got {excerpt(value)}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{source}: '{key}' must be finite, got {value!r}")
    if abs(value) > MAX_MAGNITUDE:
        raise ParameterError(f"{source}: '{key}' = {value!r} is beyond what a steering system has "
                             f"(|value| up to {MAX_MAGNITUDE:g} in SI units)")  # fmt: skip
    if key in _NON_NEGATIVE:
        if value < 0.0:
            raise ParameterError(f"{source}: '{key}' must not be negative, got {value!r}")
    elif key.split(".")[0] in _POSITIVE and value <= 0.0:
        raise ParameterError(f"{source}: '{key}' must be positive, got {value!r}")
    return value


def with_plant(params: Params, **changes: float | None) -> Params:
    """A copy of ``params`` with some plant parameters changed (keyword-only).

    ``J_t`` follows eq. (2) again where the plant has ``I_c``, ``I_m`` and
    ``m`` and ``J_t`` is not among the changes (a plain
    :func:`dataclasses.replace` would keep the old ``J_t``).
    """
    plant = params.plant
    if "J_t" in changes:
        changes = {"I_c": None, "I_m": None, "m": None, **changes}
    elif plant.J_t_from_parts:
        changes = {"J_t": None, **changes}
    return replace(params, plant=replace(plant, **changes))


def with_observer(params: Params, **changes: float) -> Params:
    """A copy of ``params`` with some observer parameters changed (keyword-only)."""
    return replace(params, observer=replace(params.observer, **changes))


def with_kalman(params: Params, **changes: float | None) -> Params:
    """A copy of ``params`` with some ``[kalman]`` noise levels changed (keyword-only)."""
    return replace(params, kalman=replace(params.kalman, **changes))
