"""``epslog simulate``: a scenario simulated and written as a log file (:func:`simulate_file`)."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..log import UNITS, Log
from ..outputs.recording import RECORDING_SUFFIXES, ClockGroup, write_recording
from ..outputs.tables import TABLE_SUFFIXES, write_table
from ..params import Params, load_params
from ..runtime.limits import MAX_NOISE_SCALE, MIN_SIM_DURATION_S, rate_problem
from .recording import export_raster, on_raster
from .sensors import TRUTH, SensorChoice, choose_sensors, recording_sensors, scaled_noise, sensors_toml


@dataclass(eq=False, kw_only=True)
class SimulateResult:
    """What :func:`simulate_file` did: the simulated log, where it went, and on how many clocks."""

    log: Log
    params: Params
    output: Path
    clocks: int = 1


#: Column order of a simulated log file.
SIM_COLUMNS = (
    "time", "wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force",
    "motor_velocity", "steering_angle", "driver_torque", "shaft_velocity", "rack_force_true",
)  # fmt: skip


def simulate_file(
    output: str | Path,
    *,
    scenario: str = "paper",
    seed: int = 0,
    params: Params | str | Path | None = None,
    duration: float | None = None,
    noise_scale: float = 1.0,
    sensors: str | Path | None = None,
    resample: float | None = None,
) -> SimulateResult:
    """Simulate a scenario and write the log (measured channels and ground truth).

    Parameters
    ----------
    output : str or Path
        ``.parquet`` or ``.csv`` (one time column), or ``.mcap`` or ``.mf4``
        (each clock on its own: :func:`epslog.outputs.recording.write_recording`).
        A recording whose channels have clocks of their own goes to the
        latter only, unless it is resampled onto one raster.
    scenario : str
        A name of :data:`epslog.sim.SCENARIOS` (``paper``, ``parking``,
        ``lane_change``, ``release``).
    seed : int
        Seed of the ``numpy.random.Generator`` behind the sensor noise.
    params : Params or path, optional
        Plant and tyre parameters; its ``[sensors.<channel>]`` tables
        describe sensors too.
    duration : float, optional
        Length [s], the scenario's own by default.
    noise_scale : float
        Factor on every sensor's noise standard deviation
        (:func:`epslog.sim.scaled_noise`), >= 0.
    sensors : str or Path, optional
        A profile of :data:`epslog.sim.SENSOR_PROFILES` or a TOML file of
        ``[sensors.<channel>]`` tables, over those of ``params``
        (:mod:`epslog.sim.sensors`).
    resample : float, optional
        Export the recording onto one raster of this rate [Hz] by linear
        interpolation (:func:`epslog.sim.export_raster`); by default the
        profile's own export, if it has one.

    The file's metadata holds the scenario, the seed, the parameters, the
    sensors as ``[sensors.<channel>]`` tables (``epslog.sensors``, a file
    ``sensors`` reads back) and the windows where the hands are off the wheel
    (``epslog.hands_off``, JSON ``[[start, end], ...]`` in seconds).

    Raises
    ------
    OptionError
        An unknown output format; a recording on several clocks to a table;
        a bad duration, noise scale, resample rate or ``sensors``.
    """
    from .run import SimulationSettings, simulate

    params = params if isinstance(params, Params) else load_params(params)
    out, tables, choice, resample = _check(output, duration=duration, noise_scale=noise_scale, sensors=sensors,
                                           resample=resample, params=params, seed=seed)  # fmt: skip
    settings = SimulationSettings(sensors=scaled_noise(tables, noise_scale))
    log = simulate(scenario, params, rng=np.random.default_rng(seed), duration=duration, settings=settings)
    if resample is not None:
        log = export_raster(log, resample)
    log.metadata["seed"] = seed
    meta = {"epslog.scenario": scenario, "epslog.seed": str(seed), "epslog.params": params.to_toml(),
            "epslog.noise_scale": repr(float(noise_scale)),
            "epslog.sensors": sensors_toml(settings.sensors, comment=_sensors_comment(choice, params, noise_scale)),
            "epslog.hands_off": json.dumps(log.metadata["hands_off_s"])}  # fmt: skip
    if resample is not None:
        meta["epslog.resample_hz"] = repr(float(resample))
    inputs = [p for p in (params.source, sensors) if p is not None and Path(p).is_file()]
    units = {name: UNITS[name] for name in SIM_COLUMNS}
    if out.suffix.lower() in RECORDING_SUFFIXES:
        groups = clock_groups(log)
        path = write_recording(out, groups, units=units, metadata=meta, inputs=inputs)
        clocks = len({id(g.time) for g in groups})
    else:
        cols = {"time": log.time, **{name: log[name] for name in SIM_COLUMNS[1:]}}
        path = write_table(out, cols, metadata=meta, units=units, inputs=inputs)
        clocks = 1
    return SimulateResult(log=log, params=params, output=path, clocks=clocks)


def _check(output, *, duration, noise_scale, sensors, resample, seed,
           params: Params) -> tuple[Path, dict, SensorChoice, float | None]:  # fmt: skip
    """The options of :func:`simulate_file`, checked before anything is simulated.

    Raises :class:`~epslog.errors.OutputError` for an output over the
    parameter file or the sensors file, or into a missing or read-only
    folder.  Returns the output path, the sensors of every measured channel (before
    the noise scale), what ``sensors`` named, and the export rate (``None``:
    no export).
    """
    from ..io.inputs import SENSORS_FILE, check_command_outputs
    from .sensors import SENSOR_PROFILES

    named = [] if sensors is None or str(sensors) in SENSOR_PROFILES else [(SENSORS_FILE, sensors)]
    check_command_outputs([output], params=params, others=named)  # not over the parameter or sensors file
    out = Path(output)
    suffix = out.suffix.lower()
    if suffix not in TABLE_SUFFIXES + RECORDING_SUFFIXES:
        raise OptionError(f"{output}: unknown output format '{out.suffix}' (use .parquet or .csv, or .mcap or .mf4 "
                          "for channels on clocks of their own)")  # fmt: skip
    if not (isinstance(seed, int) and seed >= 0):
        raise OptionError(f"the seed must be a whole number of at least 0, got {seed}")
    if duration is not None and not duration > 0:
        raise OptionError(f"duration must be positive, got {duration}")
    if duration is not None and duration < MIN_SIM_DURATION_S:
        raise OptionError(f"duration must be at least {MIN_SIM_DURATION_S:g} s, got {duration:g}")
    if not (0 <= noise_scale <= MAX_NOISE_SCALE):
        raise OptionError(f"noise scale must be finite and from 0 to {MAX_NOISE_SCALE:g}, got {noise_scale}")
    if resample is not None and rate_problem(resample) is not None:
        raise OptionError(rate_problem(resample, "the resample rate"))
    choice = choose_sensors(sensors) if sensors is not None else SensorChoice(label="ideal", tables={})
    resample = resample if resample is not None else choice.resample
    if duration is not None:
        _check_memory(duration, resample)
    tables = recording_sensors((params.source, params.sensors), (choice.label, choice.tables))
    own = [channel for channel, sensor in tables.items() if not on_raster(sensor)]
    if own and resample is None and suffix in TABLE_SUFFIXES:
        raise OptionError(f"{output}: {', '.join(own)} have clocks of their own (sensors {choice.label}) and a "
                          f"{suffix} table has one time column: write .mcap or .mf4, or export onto one raster "
                          "with --resample HZ")  # fmt: skip
    return out, tables, choice, resample


#: What one sample of the simulation's raster takes while it runs and is written [bytes]: the states, the
#: sensors' signals, the truth and the writer's buffers (measured: about 210 bytes; with a margin).
SIM_BYTES_PER_SAMPLE = 320


def _check_memory(duration: float, resample: float | None) -> None:
    """Refuse a duration (and export rate) whose simulation would not fit in memory, with the longest that fits."""
    from ..runtime.memory import format_bytes, memory_budget
    from .run import SimulationSettings

    per_second = SimulationSettings().rate * SIM_BYTES_PER_SAMPLE + (resample or 0.0) * 8 * (len(SIM_COLUMNS) + 2)
    need, budget = duration * per_second, memory_budget()
    if need > budget:
        raise OptionError(f"a simulation of {duration:g} s needs about {format_bytes(need)}, more than the "
                          f"{format_bytes(budget)} this run may use: at most {budget / per_second:.0f} s "
                          "(simulate longer runs in parts)")  # fmt: skip


def _sensors_comment(choice: SensorChoice, params: Params, noise_scale: float) -> str:
    """Where the sensors of a simulated log came from, for the head of its ``epslog.sensors`` tables."""
    layers = ["the ideal profile"] + ([f"the [sensors.*] tables of {params.source}"] if params.sensors else [])
    if choice.tables:
        layers.append(f"--sensors {choice.label}")
    scale = f", noise times {noise_scale:g}" if noise_scale != 1.0 else ""
    return f"the sensors this log was recorded through: {', then '.join(layers)}{scale}"


def clock_groups(log: Log) -> list[ClockGroup]:
    """The log's channels by clock, each on its own samples (``Log.recorded``, else the log's time).

    Measured channels that share a clock are one group, ``/sensors/<its
    first channel>``; the ground truth is ``/simulation/truth``.
    """
    measured: list[tuple[np.ndarray, dict[str, np.ndarray]]] = []
    truth: dict[str, np.ndarray] = {}
    truth_time = None
    for name in SIM_COLUMNS[1:]:
        time, values = log.recorded.get(name, (log.time, log[name]))
        if name in TRUTH:
            truth[name], truth_time = values, time
            continue
        same = [group for group in measured if group[0] is time or np.array_equal(group[0], time)]
        if same:
            same[0][1][name] = values
        else:
            measured.append((time, {name: values}))
    groups = [ClockGroup(name=f"/sensors/{next(iter(channels))}", time=time, channels=channels)
              for time, channels in measured]  # fmt: skip
    return groups + [ClockGroup(name="/simulation/truth", time=truth_time, channels=truth)]
