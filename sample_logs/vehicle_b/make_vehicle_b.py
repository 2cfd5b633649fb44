"""Write the sample logs of the simulated second vehicle (``truth.toml``); run from the repository root.

* ``robot.parquet``: the paper's manoeuvre driven by a steering robot, which
  measures the driver torque; with the rack force sensor and the motor velocity;
* ``release.parquet``: release tests (hands off at 3-5, 7.5-9.5 and 13-15 s),
  no driver torque, at twice the default sensor noise;
* ``drive.parquet``: a double lane change with what a production EPS
  measures only (wheel velocity, torque sensor, motor torque and velocity).

Sensor values are stored as float32 (the readers give float64), to keep the files small.
"""

from pathlib import Path

import numpy as np

from epslog.outputs.tables import write_table
from epslog.params import load_params
from epslog.sim import SimulationSettings, recording_sensors, scaled_noise, simulate

HERE = Path(__file__).resolve().parent
MEASURED = ("wheel_velocity", "torsion_bar_torque", "motor_torque", "motor_velocity")
LOGS = {
    "robot.parquet": ("paper", 11, 1.0, None, MEASURED + ("rack_force", "driver_torque")),
    "release.parquet": ("release", 12, 2.0, None, MEASURED + ("rack_force",)),
    "drive.parquet": ("lane_change", 13, 1.0, None, MEASURED),
}


def main() -> None:
    params = load_params(HERE / "truth.toml")
    for name, (scenario, seed, noise, duration, columns) in LOGS.items():
        settings = SimulationSettings(sensors=scaled_noise(recording_sensors(), noise))
        log = simulate(scenario, params, rng=np.random.default_rng(seed), settings=settings, duration=duration)
        cols = {"time": log.time, **{c: log[c].astype(np.float32) for c in columns}}
        write_table(HERE / name, cols, metadata={"epslog.scenario": scenario, "epslog.seed": str(seed),
                                                 "epslog.noise_scale": repr(noise)})
        print(f"{name}: {scenario}, {len(log)} samples, {(HERE / name).stat().st_size / 1e3:.0f} kB")


if __name__ == "__main__":
    main()
