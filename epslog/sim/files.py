"""``epslog simulate``: a scenario simulated and written as a log file (:func:`simulate_file`)."""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import OptionError
from ..log import Log
from ..params import Params, load_params


@dataclass(eq=False, kw_only=True)
class SimulateResult:
    """What :func:`simulate_file` did: the simulated log and where it went."""

    log: Log
    params: Params
    output: Path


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
) -> SimulateResult:
    """Simulate a scenario and write the log (measured channels and ground truth).

    Parameters
    ----------
    output : str or Path
        ``.parquet`` or ``.csv``.
    scenario : str
        A name of :data:`epslog.sim.SCENARIOS` (``paper``, ``parking``,
        ``lane_change``, ``release``).
    seed : int
        Seed of the ``numpy.random.Generator`` behind the sensor noise.
    params : Params or path, optional
        Plant and tyre parameters.
    duration : float, optional
        Length [s], the scenario's own by default.
    noise_scale : float
        Factor on every sensor's noise standard deviation
        (:meth:`epslog.sim.SensorModel.scaled`), >= 0.

    The file's metadata holds the scenario, the seed, the parameters and the
    windows where the hands are off the wheel (``epslog.hands_off``, JSON
    ``[[start, end], ...]`` in seconds).
    """
    from ..outputs.tables import TABLE_SUFFIXES, write_table
    from .run import simulate

    if Path(output).suffix.lower() not in TABLE_SUFFIXES:
        raise OptionError(f"{output}: unknown output format '{Path(output).suffix}' (use .parquet or .csv)")
    if duration is not None and not duration > 0:
        raise OptionError(f"duration must be positive, got {duration}")
    if not (noise_scale >= 0 and math.isfinite(noise_scale)):
        raise OptionError(f"noise scale must be finite and >= 0, got {noise_scale}")
    from .run import SensorModel, SimulationSettings

    params = params if isinstance(params, Params) else load_params(params)
    settings = SimulationSettings(sensors=SensorModel().scaled(noise_scale))
    log = simulate(scenario, params, rng=np.random.default_rng(seed), duration=duration, settings=settings)
    log.metadata["seed"] = seed
    cols = {"time": log.time, **{name: log[name] for name in SIM_COLUMNS[1:]}}
    meta = {"epslog.scenario": scenario, "epslog.seed": str(seed), "epslog.params": params.to_toml(),
            "epslog.noise_scale": repr(float(noise_scale)),
            "epslog.hands_off": json.dumps(log.metadata["hands_off_s"])}  # fmt: skip
    from ..log import UNITS

    path = write_table(output, cols, metadata=meta, units={name: UNITS[name] for name in cols if name in UNITS})
    return SimulateResult(log=log, params=params, output=path)
