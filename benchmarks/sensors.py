"""What the sensors' offset and delay corrections bring, on simulated logs of the second vehicle.

1. The identify -> estimate workflow: the plant, offsets and delays identified on the ``paper`` and
   ``release`` scenarios (the release's hands-off windows from its metadata), every method on
   ``lane_change`` with the identified file, against the true plant on the clean log.
2. An ECU-style log (torque-sensor offset 0.08 Nm at 0.01 Nm resolution, the motor torque 2 ms late,
   the wheel velocity of a 0.01 deg encoder differenced over 4 ms, 20 us jitter): every method as
   logged, with the offset measured in hands-off windows, with the delay given, with both.

RMSE after the first second, in % of the truth's peak.  Run from the repository root::

    python -m benchmarks.sensors
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np

from epslog.identify.plant import identify
from epslog.identify.settings import IdentifySettings
from epslog.log import Log
from epslog.observers import estimate
from epslog.params import SensorParams, default_params, load_params
from epslog.references.sensors import correct_log
from epslog.references.settings import HandsOff, SensorSettings
from epslog.sim import SimulationSettings, simulate
from epslog.sim.sensors import MEASURED
from epslog.testing.truth import truth_errors_pct

ROOT = Path(__file__).resolve().parent.parent
TRUTH = load_params(ROOT / "sample_logs" / "vehicle_b" / "truth.toml")
METHODS = ("implicit", "euler", "kalman", "smoother")


def errors(log: Log, params, method: str) -> tuple[float, float]:
    return truth_errors_pct(estimate(log, params, method=method), log, after=1.0)


def late(log: Log, channel: str, delay: float) -> Log:
    """``channel`` logged ``delay`` late (the value at ``t`` the one of ``t - delay``)."""
    t = log.time
    return Log(time=t, channels={**log.channels, channel: np.interp(t - delay, t, log[channel])}, source=log.source,
               metadata=log.metadata)  # fmt: skip


def moved_back(log: Log, channel: str, delay: float) -> Log:
    """What reading ``log`` with ``delay`` for ``channel`` gives: its time stamps moved back, then aligned."""
    t = log.time
    keep = t <= t[-1] - delay
    return Log(time=t[keep], channels={k: (np.interp(t[keep], t - delay, v) if k == channel else v[keep])
                                       for k, v in log.channels.items()}, source=log.source)  # fmt: skip


def testbed(log: Log, offset: float = 0.08, delay: float = 0.002) -> Log:
    """The testbed's sensors: an offset on the torque sensor, the motor torque late."""
    out = late(log, "motor_torque", delay)
    out.channels["torsion_bar_torque"] = out["torsion_bar_torque"] + offset
    return out


def workflow() -> None:
    logs = [testbed(simulate(s, TRUTH, rng=np.random.default_rng(seed))) for s, seed in (("paper", 31), ("release", 32))]
    for log in logs:
        del log.channels["driver_torque"]  # a testbed has none: the releases give eq. (1a)
    windows = tuple(HandsOff(start=a + 0.1, end=b, log="release") for a, b in logs[1].metadata["hands_off_s"])
    found = identify(logs, default_params(), settings=IdentifySettings(hands_off=windows), names=["paper", "release"])
    print("\n".join(found.sensor_lines()))
    params = found.params
    clean = simulate("lane_change", TRUTH, rng=np.random.default_rng(33))
    other = testbed(clean)
    corrected, _ = correct_log(moved_back(other, "motor_torque", params.sensor("motor_torque").delay), params)
    true = replace(params, plant=TRUTH.plant, sensors={})
    print("\n| method | true plant, clean log: T_d, F | identified file, testbed log | ratio | as logged, no corrections |")
    print("|---|---|---|---|---|")
    for m in METHODS:
        a, b = errors(clean, true, m), errors(corrected, params, m)
        c = errors(other, replace(params, sensors={}), m)
        print(f"| {m} | {a[0]:.2f} %, {a[1]:.2f} % | {b[0]:.2f} %, {b[1]:.2f} % | {b[0] / a[0]:.3f}, {b[1] / a[1]:.3f} "
              f"| {c[0]:.2f} %, {c[1]:.2f} % |")  # fmt: skip


def ecu_log(scenario: str, seed: int) -> tuple[Log, Log]:
    """An ideal-sensor log and its ECU-style twin (see the module docstring)."""
    sens = {c: SensorParams(jitter=20e-6) for c in MEASURED}  # exact sensors on the ECU's jittered raster
    log = simulate(scenario, TRUTH, rng=np.random.default_rng(seed), settings=SimulationSettings(sensors=sens))
    t = log.time
    angle = 0.01 * np.pi / 180 * np.round(log["steering_angle"] / (0.01 * np.pi / 180))
    w = np.interp(t - 0.004, t, angle)
    ecu = testbed(log)
    ecu.channels["torsion_bar_torque"] = 0.01 * np.round(ecu["torsion_bar_torque"] / 0.01)
    ecu.channels["wheel_velocity"] = (angle - w) / 0.004
    return log, ecu


def ecu() -> None:
    log, bad = ecu_log("release", 41)
    windows = SensorSettings(hands_off=tuple(HandsOff(start=a + 0.1, end=b) for a, b in log.metadata["hands_off_s"]))
    params = replace(TRUTH, kalman=default_params().kalman)
    offset_only, c = correct_log(bad, params, windows)
    delayed = moved_back(bad, "motor_torque", 0.002)
    both, _ = correct_log(delayed, params, windows)
    print(f"\n{c.lines()[0]}")
    print("\n| method | ideal sensors: T_d, F | ECU log as logged | offset measured | delay given | both | "
          "both / ideal |")
    print("|---|---|---|---|---|---|---|")
    for m in METHODS:
        rows = [errors(x, params, m) for x in (log, bad, offset_only, delayed, both)]
        cells = " | ".join(f"{r[0]:.2f} %, {r[1]:.2f} %" for r in rows)
        print(f"| {m} | {cells} | {rows[-1][0] / rows[0][0]:.2f}, {rows[-1][1] / rows[0][1]:.2f} |")


if __name__ == "__main__":
    workflow()
    ecu()
