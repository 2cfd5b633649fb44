"""Parameter sets: the plant of eq. (1)-(2), the observer bounds, the tyre model.

Parameters carry the paper's symbols.  A parameter file is TOML with the
tables ``[plant]``, ``[observer]``, (for the simulator) ``[tyre]`` and (for
the Kalman methods, all keys optional) ``[kalman]``; it overrides any subset of
the built-in preset (:func:`default_params`), whose Table I values are partly
inferred from a damaged extraction of the paper (see ``docs/model.md``).  All
values are SI.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import asdict, dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from .errors import ParameterError, did_you_mean


@dataclass(frozen=True, kw_only=True)
class PlantParams:
    """Column EPS plant of eq. (1): two inertias coupled by the torsion bar.

    Attributes
    ----------
    J_s : float
        Inertia of the steering wheel and upper column [kg m^2].
    I_c : float
        Inertia of the intermediate shaft [kg m^2].
    I_m : float
        Inertia of the motor shaft [kg m^2].
    m : float
        Mass of the steering rack [kg].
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
    """

    J_s: float
    I_c: float
    I_m: float
    m: float
    d_s: float
    d_m: float
    k_s: float
    r_t: float
    r_m: float

    @property
    def J_t(self) -> float:
        """Inertia of the lower part seen at the intermediate shaft, eq. (2) [kg m^2]."""
        from .model import shaft_inertia

        return shaft_inertia(I_c=self.I_c, I_m=self.I_m, m=self.m, r_m=self.r_m, r_t=self.r_t)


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
class Params:
    """A complete parameter set."""

    plant: PlantParams
    observer: ObserverParams
    tyre: TyreParams
    kalman: KalmanParams = field(default_factory=KalmanParams)
    source: str = "built-in preset 'paper'"

    def to_dict(self) -> dict[str, dict[str, float]]:
        """The parameters as nested dicts, in the parameter file's layout.

        ``[kalman]`` holds only the keys that are set (``None``, derived from
        the log, is left out).
        """
        out = {name: asdict(getattr(self, name)) for name in _TABLES}
        out["kalman"] = {k: v for k, v in out["kalman"].items() if v is not None}
        return out

    def to_toml(self) -> str:
        """The parameters as a TOML parameter file that :func:`load_params` reads back.

        Each key has its SI unit and meaning beside it as a comment
        (:data:`PARAM_UNITS`), and the file begins with what ``preset`` is.
        """
        lines = [f"# epslog parameters (from {self.source}); SI units, given beside each key.", *PRESET_HELP,
                 'preset = "none"']  # fmt: skip
        for table, values in self.to_dict().items():
            lines.append(f"\n[{table}]")
            if table == "kalman":
                lines.append("# keys left out are derived from each log (docs/kalman.md); any of these may be set:")
                lines.extend(f"# {key} = ...  # {unit}  {what}" for key, (unit, what) in PARAM_UNITS[table].items()
                             if key not in values)  # fmt: skip
            pairs = [(f"{key} = {value!r}", PARAM_UNITS[table][key]) for key, value in values.items()]
            width = max((len(text) for text, _ in pairs), default=0)
            lines.extend(f"{text:<{width}}  # {unit}  {what}" for text, (unit, what) in pairs)
        return "\n".join(lines) + "\n"


#: What the ``preset`` key of a parameter file is, as ``epslog params`` writes it (comment lines).
PRESET_HELP = (
    "#",
    "# preset: where the keys a file leaves out come from.",
    '#   "paper" (the default, when the key is absent): the built-in preset, the parameters of the paper',
    "#            (Table I, partly inferred: docs/model.md) and tuned observer bounds (epslog/presets/paper.toml);",
    '#   "none":  every [plant] key must be given, so that no inferred Table I value is used for a testbed',
    "#            by accident; [observer] and [tyre] keys left out still come from the paper preset.",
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


_TABLES: dict[str, type] = {
    "plant": PlantParams, "observer": ObserverParams, "tyre": TyreParams, "kalman": KalmanParams,
}  # fmt: skip
# Every parameter is a physical constant or a bound: all must be > 0.
_POSITIVE = {"plant", "observer", "tyre", "kalman"}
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
        ``[tyre]``, ``[kalman]``.  Keys it sets override the preset; the rest
        keep the preset's values (``[kalman]`` keys left out are derived from
        each log).  A top-level ``preset = "none"`` makes every
        ``[plant]`` value required, so that no inferred Table I value is used
        for a testbed by accident (observer bounds and tyre still default to
        the preset).  ``None`` returns the preset.

    Raises
    ------
    ParameterError
        The file is missing or not TOML, or has an unknown table or key, a
        non-numeric or non-finite value, or a value that is not positive.
    """
    base = default_params()
    if path is None:
        return base
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterError(f"parameter file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"cannot read parameter file {path}: {exc}") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{path}: not valid TOML: {exc}") from None
    return _build(data, base=base, source=str(path))


def _build(data: dict[str, Any], *, base: Params | None, source: str) -> Params:
    data = dict(data)
    preset = data.pop("preset", "paper")
    if preset not in ("paper", "none"):
        raise ParameterError(f"{source}: 'preset' must be \"paper\" or \"none\", got {preset!r}")
    for table in data:
        if table not in _TABLES:
            raise ParameterError(
                f"{source}: unknown table [{table}]{did_you_mean(table, _TABLES)}"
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
                    f"{source}: unknown key '{key}' in [{table}]{did_you_mean(key, names)}"
                )
        values = {}
        for key in names:
            if key in given:
                values[key] = _number(given[key], f"{table}.{key}", source)
            elif base is not None and not (preset == "none" and table == "plant"):
                values[key] = getattr(getattr(base, table), key)
            elif table in _OPTIONAL:
                values[key] = None
            else:
                raise ParameterError(f"{source}: missing key '{key}' in [{table}]")
        parts[table] = cls(**values)
    return Params(**parts, source=source)


def _number(value: Any, key: str, source: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParameterError(f"{source}: '{key}' must be a number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ParameterError(f"{source}: '{key}' must be finite, got {value!r}")
    if key.split(".")[0] in _POSITIVE and value <= 0.0:
        raise ParameterError(f"{source}: '{key}' must be positive, got {value!r}")
    return value


def with_observer(params: Params, **changes: float) -> Params:
    """A copy of ``params`` with some observer parameters changed (keyword-only)."""
    return replace(params, observer=replace(params.observer, **changes))


def with_kalman(params: Params, **changes: float | None) -> Params:
    """A copy of ``params`` with some ``[kalman]`` noise levels changed (keyword-only)."""
    return replace(params, kalman=replace(params.kalman, **changes))
