"""Sensor profiles: how the simulator records each channel, declared once as data.

A profile is the ``[sensors.<channel>]`` tables of a parameter file
(:class:`epslog.params.SensorParams`, one table per channel), kept as TOML
text, so that a profile and a user's own file are one thing: ``epslog
simulate --sensors NAME`` takes a name of :data:`SENSOR_PROFILES`, ``--sensors
FILE`` a file of such tables (``epslog simulate`` writes the tables it used
into every log's metadata, ``epslog.sensors``, and that text is such a file).

How the tables combine (:func:`recording_sensors`): every measured channel
starts from the ``ideal`` profile's sensor; a ``[sensors.<channel>]`` table of
the parameter file replaces it, and one of ``--sensors`` replaces that.  A
table describes its sensor whole: a key it leaves out is an effect that
sensor does not have (no offset, delay, quantisation, noise or jitter; the
log's rate, from its start).  The ground truth (``driver_torque``,
``shaft_velocity``, ``rack_force_true``) is written exact, at the
simulation's rate; a table for it is an error.

Clocks: the channels at the log's rate from its start (no ``rate``, ``phase``
0) are logged at the simulation's raster, the ECU's instants, which jitter by
the largest ``jitter`` among them (one raster, one set of instants); a channel
with a rate or a phase of its own has a clock of its own, shared by the
channels of one ``(rate, phase, jitter)`` (the signals of one CAN message).

Which effects are the sensor's (in the loop) and which the logger's: the
offset, noise and step of ``torsion_bar_torque`` are the torque sensor's, and
the ECU reads that same sensor, so they enter the closed loop (the assist
reacts to an offset as a car's does); the raster's jitter is the ECU's own and
enters it too; the ECU's active damping reads the motor velocity with the
noise of the ``motor_velocity`` sensor (a draw of its own).  Every channel's
delay, and the rate, phase and jitter of a clock of its own, are how its value
reaches the log (a motor torque reported a cycle after it is applied, a bus
schedule), and leave the loop as it is.  A profile's ``resample`` is an export
tool's step after the recording (every channel resampled onto one raster by
linear interpolation, :func:`epslog.sim.recording.export_raster`), the
logger's too.

Standard library only, so that the command line builds its help from the
registry without loading numpy.
"""

from __future__ import annotations

import functools
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from ..errors import OptionError, ParameterError, did_you_mean
from ..files import excerpt, read_bounded_text, toml_error
from ..params import SENSOR_KEYS, SensorParams, loads_params

#: The channels the simulator measures, in the order their noise is drawn.
MEASURED = ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force", "motor_velocity", "steering_angle")
#: The ground truth, written exact at the simulation's rate.
TRUTH = ("driver_torque", "shaft_velocity", "rack_force_true")
#: The velocities that may be computed from an angle sensor (``angle_resolution``), and that angle.
ANGLE_OF = {"wheel_velocity": "the steering-wheel angle", "motor_velocity": "the motor's angle"}


@dataclass(frozen=True, kw_only=True)
class SensorProfile:
    """A named set of sensors: what ``epslog simulate --sensors NAME`` records through.

    Attributes
    ----------
    name : str
        What ``--sensors`` takes.
    description : str
        One line for help texts.
    tables : str
        TOML text of ``[sensors.<channel>]`` tables; a channel it does not
        name keeps its ``ideal`` sensor.
    resample : float or None
        An export onto one raster of this rate [Hz] by linear interpolation
        after the recording (what export tools do to a multi-rate log);
        ``None``: the recording as it is.
    """

    name: str
    description: str
    tables: str
    resample: float | None = None

    def sensors(self) -> dict[str, SensorParams]:
        """The profile's tables, parsed (only the channels it names)."""
        return dict(_parsed(self.tables, self.name))


@functools.cache
def _parsed(tables: str, name: str) -> tuple[tuple[str, SensorParams], ...]:
    return tuple(parse_sensor_tables(tables, source=f"sensor profile '{name}'").items())


_IDEAL = """\
# The default sensors: every channel on the simulation's 1 kHz raster, whose
# instants jitter by 10 us; white noise and a quantisation step per sensor.
[sensors.wheel_velocity]      # the ECU's steering-wheel velocity signal
noise = 0.002                 # rad/s
resolution = 0.001            # rad/s
jitter = 1e-05                # s
[sensors.torsion_bar_torque]  # a 12-bit torque sensor, read by the ECU too
noise = 0.005                 # Nm
resolution = 0.00390625       # Nm (1/256 Nm)
jitter = 1e-05
[sensors.motor_torque]        # from the phase currents, at the motor shaft
noise = 0.002                 # Nm
resolution = 0.001            # Nm
jitter = 1e-05
[sensors.rack_force]          # the testbed's load cell
noise = 3.0                   # N
resolution = 1.0              # N
jitter = 1e-05
[sensors.motor_velocity]      # the motor's encoder, at the motor shaft
noise = 0.05                  # rad/s
resolution = 0.01             # rad/s
jitter = 1e-05
[sensors.steering_angle]      # a 0.1 deg steering-angle sensor
resolution = 0.0017453292519943296  # rad (0.1 deg)
jitter = 1e-05
"""

_ECU_1MS = """\
# An ECU measurement (XCP/CCP) at the ECU's 1 ms raster, whose instants jitter by 20 us.
[sensors.wheel_velocity]      # differenced from the 0.01 deg angle encoder over 4 ms
angle_resolution = 0.00017453292519943296  # rad (0.01 deg)
window = 0.004                # s
jitter = 2e-05                # s
[sensors.torsion_bar_torque]  # 0.08 Nm offset, 0.01 Nm step: what the ECU reads
offset = 0.08                 # Nm
noise = 0.005                 # Nm
resolution = 0.01             # Nm
jitter = 2e-05
[sensors.motor_torque]        # the command, reported 2 ms after it is applied
delay = 0.002                 # s
noise = 0.002                 # Nm
resolution = 0.001            # Nm
jitter = 2e-05
[sensors.rack_force]          # the testbed's load cell, in the same measurement
noise = 3.0                   # N
resolution = 1.0              # N
jitter = 2e-05
[sensors.motor_velocity]
noise = 0.05                  # rad/s
resolution = 0.01             # rad/s
jitter = 2e-05
[sensors.steering_angle]      # the 0.01 deg encoder
resolution = 0.00017453292519943296  # rad (0.01 deg)
jitter = 2e-05
"""

_CAN_10MS = """\
# CAN messages every 10 ms, each in its own phase of the bus schedule; the
# rack force from the testbed's DAQ on the simulation's 1 kHz raster (steady clock).
[sensors.wheel_velocity]      # steering-angle sensor message: 0.5 deg/s signal
rate = 100.0                  # Hz
phase = 0.001                 # s
noise = 0.002                 # rad/s
resolution = 0.008726646259971648  # rad/s (0.5 deg/s)
[sensors.steering_angle]      # the same message
rate = 100.0
phase = 0.001
resolution = 0.0017453292519943296  # rad (0.1 deg)
[sensors.torsion_bar_torque]  # torque message: 0.01 Nm signal
rate = 100.0
phase = 0.004
noise = 0.005                 # Nm
resolution = 0.01             # Nm
[sensors.motor_torque]        # motor message: 0.01 Nm, the command of the cycle before
rate = 100.0
phase = 0.007
delay = 0.01                  # s
noise = 0.002                 # Nm
resolution = 0.01             # Nm
[sensors.motor_velocity]      # the same message
rate = 100.0
phase = 0.007
noise = 0.05                  # rad/s
resolution = 0.01             # rad/s
[sensors.rack_force]          # the DAQ
noise = 3.0                   # N
resolution = 1.0              # N
"""

_ANGLE_01DEG = """\
# The wheel velocity differentiated every 1 ms from a 0.1 deg angle sensor; all else ideal.
[sensors.wheel_velocity]
angle_resolution = 0.0017453292519943296  # rad (0.1 deg)
window = 0.001                # s
jitter = 1e-05                # s
"""

#: The sensor profiles, by name.
SENSOR_PROFILES: dict[str, SensorProfile] = {
    p.name: p
    for p in (
        SensorProfile(name="ideal", tables=_IDEAL,
                      description="the default: every channel on the 1 kHz raster (10 us jitter), white noise and "
                                  "a step per sensor, no offset, no delay"),
        SensorProfile(name="ecu-1ms", tables=_ECU_1MS,
                      description="an ECU measurement at its 1 ms raster (20 us jitter): torque sensor 0.08 Nm "
                                  "offset and 0.01 Nm step (the ECU reads it so), motor torque 2 ms late, wheel "
                                  "velocity from a 0.01 deg encoder differenced over 4 ms"),
        SensorProfile(name="can-10ms", tables=_CAN_10MS,
                      description="CAN messages every 10 ms in their own phases (1, 4, 7 ms), 0.5 deg/s and "
                                  "0.01 Nm steps, motor torque one cycle late; rack force from the DAQ at 1 kHz "
                                  "(one clock per message: .mcap or .mf4)"),
        SensorProfile(name="can-10ms-1ms-export", tables=_CAN_10MS, resample=1000.0,
                      description="the can-10ms recording exported onto one 1 ms raster by linear "
                                  "interpolation, as export tools resample"),
        SensorProfile(name="angle-0.1deg", tables=_ANGLE_01DEG,
                      description="the wheel velocity differentiated every 1 ms from a 0.1 deg angle sensor, "
                                  "all else ideal"),
    )
}  # fmt: skip


def parse_sensor_tables(text: str, *, source: str) -> dict[str, SensorParams]:
    """The ``[sensors.<channel>]`` tables of a TOML text, checked as a parameter file's are.

    Raises
    ------
    ParameterError
        Not TOML, a table other than ``[sensors.*]`` (parameters belong in
        ``--params``), an unknown channel or key, a bad value.
    """
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError(f"{source}: not valid TOML: {toml_error(exc)}") from None
    other = [key for key in data if key != "sensors"]
    if other:
        raise ParameterError(f"{source}: a sensors file holds [sensors.<channel>] tables only, not {excerpt(other[0])} "
                             "(parameters go in --params)")  # fmt: skip
    return dict(loads_params(text, source=source).sensors)


@dataclass(frozen=True, kw_only=True)
class SensorChoice:
    """What ``--sensors`` named: the tables, where they came from, and a profile's export step."""

    label: str
    tables: Mapping[str, SensorParams]
    resample: float | None = None


def choose_sensors(spec: str | Path) -> SensorChoice:
    """The sensors ``--sensors`` names: a profile of :data:`SENSOR_PROFILES`, else a TOML file.

    Raises
    ------
    OptionError
        An unknown profile (the nearest names suggested), a file that does
        not exist or cannot be read, no regular file or one larger than
        ``SIZE_LIMITS["sensors file"]`` (:data:`epslog.files.SIZE_LIMITS`), or
        one whose tables are bad: all usage errors of the option.
    """
    text = str(spec)
    if text in SENSOR_PROFILES:
        profile = SENSOR_PROFILES[text]
        return SensorChoice(label=profile.name, tables=profile.sensors(), resample=profile.resample)
    path = Path(text)
    if not path.is_file():
        if path.exists():
            raise OptionError(f"--sensors {text}: not a file")
        if path.suffix.lower() == ".toml" or len(path.parts) > 1:
            raise OptionError(f"--sensors {text}: no such file")
        raise OptionError(f"--sensors {text}: no sensor profile or file of that name{did_you_mean(text, SENSOR_PROFILES)}"
                          f" (profiles: {', '.join(SENSOR_PROFILES)}; or a TOML file of [sensors.<channel>] tables)")
    body = read_bounded_text(path, kind="sensors file", error=OptionError, label=f"--sensors {text}")
    try:
        tables = parse_sensor_tables(body, source=text)
        recording_sensors((text, tables))
    except ParameterError as exc:
        raise OptionError(str(exc)) from None
    return SensorChoice(label=text, tables=tables)


def recording_sensors(*layers: tuple[str, Mapping[str, SensorParams]]) -> dict[str, SensorParams]:
    """The sensor of every measured channel: the ``ideal`` one, replaced table by table by each layer in turn.

    Parameters
    ----------
    *layers : (str, mapping of str to SensorParams)
        Where the tables come from (a file, a profile; for messages) and the
        tables, lowest first (the parameter file's, then ``--sensors``).

    Raises
    ------
    ParameterError
        A table for a ground-truth channel, or an ``angle_resolution`` for a
        channel that is not a velocity computed from an angle.
    """
    out = SENSOR_PROFILES["ideal"].sensors()
    for source, tables in layers:
        for channel, sensor in tables.items():
            if channel not in MEASURED:
                raise ParameterError(f"{source}: [sensors.{channel}]: the simulator writes the ground truth "
                                     f"exact; sensors are for the measured channels ({', '.join(MEASURED)})")  # fmt: skip
            if channel not in ANGLE_OF and (sensor.angle_resolution is not None or sensor.window is not None):
                raise ParameterError(f"{source}: [sensors.{channel}]: angle_resolution and window are for a "
                                     f"velocity computed from an angle ({', '.join(ANGLE_OF)})")  # fmt: skip
            out[channel] = sensor
    return {channel: out[channel] for channel in MEASURED}


def scaled_noise(sensors: Mapping[str, SensorParams], factor: float) -> dict[str, SensorParams]:
    """The same sensors with every noise standard deviation times ``factor`` (steps, offsets, clocks kept)."""
    from dataclasses import replace

    if not (factor >= 0 and factor < float("inf")):
        raise OptionError(f"noise scale must be finite and >= 0, got {factor}")
    return {ch: replace(s, noise=None if s.noise is None else s.noise * factor) for ch, s in sensors.items()}


def sensors_toml(sensors: Mapping[str, SensorParams], *, comment: str) -> str:
    """``sensors`` as ``[sensors.<channel>]`` tables that :func:`choose_sensors` reads back (every channel named)."""
    from ..log import UNITS

    lines = [f"# {comment}"]
    for channel, sensor in sensors.items():
        lines.append(f"[sensors.{channel}]")
        for key, value in sensor.to_dict().items():
            unit = SENSOR_KEYS[key][0]
            lines.append(f"{key} = {value!r}  # {UNITS[channel] if unit == 'unit' else unit}")
    return "\n".join(lines) + "\n"


def profiles_help() -> str:
    """One line per profile, for ``--help``."""
    return "; ".join(f"{p.name}: {p.description}" for p in SENSOR_PROFILES.values())
