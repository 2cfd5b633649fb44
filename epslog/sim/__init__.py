"""The simulate stage: closed-loop simulation of the scenarios, with known ground truth.

:mod:`.scenarios` declares the scenarios (their profiles in :mod:`.profiles`),
:mod:`.sensors` the sensor profiles a log is recorded through,
:mod:`.run` runs the plant with a driver and a boost curve, :mod:`.recording`
records it through the sensors, each channel on its clock, and
:mod:`.files` writes a simulated log (``epslog simulate``).  The names
below are imported on first use, so that the scenario registry loads no
numpy.
"""

from __future__ import annotations

from ..runtime.lazy import exports

_EXPORTS = {
    "SCENARIOS": "scenarios", "Scenario": "scenarios", "Profile": "scenarios",
    "SimulationSettings": "run", "simulate": "run",
    "SENSOR_PROFILES": "sensors", "SensorProfile": "sensors", "recording_sensors": "sensors",
    "scaled_noise": "sensors", "export_raster": "recording",
    "SimulateResult": "files", "simulate_file": "files", "SIM_COLUMNS": "files",
}  # fmt: skip

__all__ = sorted(_EXPORTS)


__getattr__, __dir__ = exports(__name__, {name: f".{module}" for name, module in _EXPORTS.items()})
