"""Accuracy of every method on logs as rigs record them, against the ground truth of the simulation behind them.

From each simulated 1 kHz scenario (default sensors, the preset's plant, seeded):

* ``ideal``: the log as simulated;
* ``can``: the three inputs as CAN messages every 10 ms in phases of their own (0, 3, 7 ms), at the bus
  resolutions 0.5 deg/s, 0.01 Nm, 0.01 Nm, the motor torque sent one cycle late and that delay corrected,
  aligned onto the DAQ's 1 kHz clock that has the references (``epslog.align.series.align``, which keeps
  the messages' own samples in ``Log.recorded``);
* ``export``, ``export-hold``: that recording as an export tool writes it, every channel on the 1 ms raster,
  linearly interpolated or held, with nothing of the messages kept;
* ``angle``: the wheel velocity differenced every 1 ms from the quantised (0.1 deg) steering angle.

RMSE after the first second, driver torque and rack force relative to the truth's peak, and whether the
run gave a warning.  Run from the repository root::

    python -m benchmarks.accuracy_rig
"""

from __future__ import annotations

import math
import warnings

import numpy as np

INPUTS = ("wheel_velocity", "torsion_bar_torque", "motor_torque")
SCENARIOS = (("paper", 22), ("lane_change", 21), ("parking", 5))
CASES = ("ideal", "can", "export", "export-hold", "angle")


def can_recording(sim, *, phases=(0, 3, 7), period=10, steps=(0.5 * math.pi / 180, 0.01, 0.01), late=10):
    """The inputs of ``sim`` as CAN messages, aligned onto its own (DAQ) clock, and the messages' samples
    (name to times and values); see the module's docstring."""
    from epslog.align.series import Clock, Series, align

    t = sim.time
    daq = Clock(time=t, label="daq", where=lambda i: f"row {i}")
    series = [Series(name=n, values=sim[n], clock=daq) for n in ("rack_force", "driver_torque", "rack_force_true")]
    own = {}
    for name, phase, step in zip(INPUTS, phases, steps):
        k = np.arange(phase, t.size - late, period)
        own[name] = (t[k], step * np.round(sim[name][k] / step))  # the motor torque's stamps t[k + late], corrected
        series.append(Series(name=name, values=own[name][1], clock=Clock(time=own[name][0], label=name, where=str),
                             required=True))  # fmt: skip
    return align(series, source="can", base="rack_force"), own


def case_log(case: str, sim):
    from epslog.log import Log

    if case == "ideal":
        return sim
    if case == "angle":
        channels = dict(sim.channels)
        v = np.diff(sim["steering_angle"]) / 1e-3
        channels["wheel_velocity"] = np.concatenate([[v[0]], v])
        return Log(time=sim.time, channels=channels, source="angle")
    can, own = can_recording(sim)
    if case == "can":
        return can
    channels = dict(can.channels)
    if case == "export-hold":
        for name, (t, v) in own.items():
            channels[name] = v[np.maximum(np.searchsorted(t, can.time, side="right") - 1, 0)]
    return Log(time=can.time, channels=channels, source=case)


def errors(est, log) -> tuple[float, float]:
    from epslog.testing.truth import truth_errors_pct

    return truth_errors_pct(est, log, after=log.time[0] + 1.0)


def main() -> list[dict]:
    from epslog.observers import estimate
    from epslog.params import default_params
    from epslog.sim import simulate

    params = default_params()
    rows = []
    for scenario, seed in SCENARIOS:
        sim = simulate(scenario, params, rng=np.random.default_rng(seed))
        for case in CASES:
            log = case_log(case, sim)
            row = {"scenario": scenario, "case": case}
            for method in ("implicit", "kalman", "smoother"):
                with warnings.catch_warnings(record=True) as caught:
                    warnings.simplefilter("always")
                    row[method] = (*errors(estimate(log, params, method=method), log), len(caught))
            rows.append(row)
    print("| scenario | log | implicit T_d / F | kalman T_d / F | smoother T_d / F |")
    print("|---|---|---|---|---|")
    for r in rows:
        cells = [f"{r[m][0]:.2f} / {r[m][1]:.2f} %" + (" (w)" if r[m][2] else "") for m in ("implicit", "kalman",
                                                                                              "smoother")]  # fmt: skip
        print(f"| {r['scenario']} | {r['case']} | " + " | ".join(cells) + " |")
    return rows


if __name__ == "__main__":
    main()
