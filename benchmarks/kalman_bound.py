"""What bounds the Kalman filter's driver torque on the ``ecu-1ms`` profile: the steady-state covariance of its own
model, fed the ideal sensors or the ECU's.

For each scenario and seed, the filter is run on the ideal recording and on the ``ecu-1ms`` one (the torque
sensor's offset and the motor torque's delay given, the wheel velocity's encoder found in its values); its
noise levels as derived on each log (``Estimates.diagnostics["noise"]``) give the steady-state posterior
covariance of T_d of the Riccati equation at 1 ms (:func:`epslog.observers.kalman.solve_steady_state`), and the
RTS smoother's steady state from it:

* ideal: the model fitted on the ideal log, measuring the velocity (0.002 rad/s white noise);
* ecu, q ideal: the ideal log's process noise (q_d, q_F, the motor torque's noise) with the ECU's measurements:
  the rebuilt angle with its rounding ``a / sqrt(12)`` and the torque sensor's 0.01 Nm step;
* ecu, own fit: the model as fitted on the ECU log;
* angle, torque: the ideal log's model with only the angle (the torque sensor ideal), or only the torque
  sensor's step (the velocity sensor ideal), of the ECU;
* and, in a second table, the filter's steady state were the logged motor velocity a third measurement, on the
  ideal log's sensors and on the ECU's, each relative to the ideal filter as it runs.

Printed: the predicted ratio ``sqrt(P_ecu / P_ideal)`` of T_d beside the measured ratio of the RMSE (after the
first second).  Run from the repository root::

    python -m benchmarks.kalman_bound
"""

from __future__ import annotations

import math
import tempfile
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from epslog.io import read_log
from epslog.params import SensorParams, load_params

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ("paper", "parking", "lane_change")
SEEDS = (1, 2)
STEP = 1e-3


def td_variances(noise, plant) -> tuple[float, float]:
    """The steady-state variance of T_d of the filter and of the RTS smoother [Nm^2] for ``noise`` at 1 ms."""
    from epslog.observers.kalman import I_TD, continuous_model, solve_steady_state

    ss = solve_steady_state(continuous_model(plant, angle=noise.wheel_angle_noise is not None), noise, STEP)
    ps = ss.P_post.copy()
    for _ in range(20_000):  # P_s = P_post + G (P_s - P_prior) G', to convergence
        nxt = ss.P_post + ss.G @ (ps - ss.P_prior) @ ss.G.T
        if np.max(np.abs(nxt - ps)) <= 1e-14 * np.max(np.abs(ps)):
            break
        ps = nxt
    return float(ss.P_post[I_TD, I_TD]), float(ps[I_TD, I_TD])


#: The ``ecu-1ms`` and ideal profiles' motor velocity: white noise and a 0.01 rad/s step [rad/s], at the motor shaft.
MOTOR_VELOCITY_NOISE = math.sqrt(0.05**2 + 0.01**2 / 12)


def td_variance_with_motor_velocity(noise, plant) -> float:
    """The filter's steady-state variance of T_d [Nm^2] were the logged motor velocity (``r_m omega_t`` plus
    :data:`MOTOR_VELOCITY_NOISE`) a third measurement: information the filter does not take."""
    import scipy.linalg as sla

    from epslog.observers.kalman import I_TD, I_WT, continuous_model, discretize

    model = continuous_model(plant, angle=noise.wheel_angle_noise is not None)
    phi, _, qd = discretize(model, noise, STEP)
    row = np.zeros(model.A.shape[0])
    row[I_WT] = plant.r_m
    H = np.vstack([model.H, row])
    R = np.diag([noise.y1_noise**2, noise.torque_noise**2, MOTOR_VELOCITY_NOISE**2])
    P = sla.solve_discrete_are(phi.T, H.T, qd, R)
    K = np.linalg.solve(H @ P @ H.T + R, H @ P).T
    return float(((np.eye(P.shape[0]) - K @ H) @ P)[I_TD, I_TD])


def run(path: Path, params, method: str):
    from epslog.estimation.estimate import estimate_file

    truth = read_log(path)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        est = estimate_file(path, params=params, method=method).estimates
    sel = est.time >= 1.0
    ref = np.interp(est.time, truth.time, truth["driver_torque"])[sel]
    return float(np.sqrt(np.mean((est.driver_torque[sel] - ref) ** 2))), est.diagnostics["noise"]


def main() -> list[dict]:
    from epslog.sim.files import simulate_file

    params = load_params(ROOT / "sample_logs" / "params.toml")
    given = replace(params, sensors={"torsion_bar_torque": SensorParams(offset=0.08),
                                     "motor_torque": SensorParams(delay=0.002)})  # fmt: skip
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for scenario in SCENARIOS:
            for seed in SEEDS:
                paths = {}
                for profile in ("ideal", "ecu-1ms"):
                    paths[profile] = Path(tmp) / f"{profile}-{scenario}-{seed}.mcap"
                    simulate_file(paths[profile], scenario=scenario, seed=seed, params=params, sensors=profile)
                row = {"scenario": scenario, "seed": seed}
                for method in ("kalman", "smoother"):
                    e_ideal, n_ideal = run(paths["ideal"], params, method)
                    e_ecu, n_ecu = run(paths["ecu-1ms"], given, method)
                    mixed = replace(n_ideal, wheel_angle_noise=n_ecu.wheel_angle_noise, torque_noise=n_ecu.torque_noise)
                    k = 0 if method == "kalman" else 1
                    v_ideal = td_variances(n_ideal, params.plant)[k]
                    angle = replace(n_ideal, wheel_angle_noise=n_ecu.wheel_angle_noise)  # the torque sensor ideal
                    torque = replace(n_ideal, torque_noise=n_ecu.torque_noise)  # the velocity sensor ideal
                    ratio = lambda n: math.sqrt(td_variances(n, params.plant)[k] / v_ideal)  # noqa: E731
                    row[method] = {"measured": e_ecu / e_ideal, "q_ideal": ratio(mixed), "own": ratio(n_ecu),
                                   "angle": ratio(angle), "torque": ratio(torque)}  # fmt: skip
                    if method == "kalman":
                        with_mv = lambda n: math.sqrt(td_variance_with_motor_velocity(n, params.plant) / v_ideal)  # noqa: E731
                        row["motor_velocity"] = {"ideal": with_mv(n_ideal), "ecu": with_mv(mixed)}
                rows.append(row)
    keys = ("measured", "q_ideal", "own", "angle", "torque")
    print("| scenario | seed | " + " | ".join(f"{m}: {k}" for m in ("filter", "smoother") for k in keys) + " |")
    print("|---|---|" + "---|" * 2 * len(keys))
    for r in rows:
        cells = " | ".join(f"{r[m][k]:.2f}" for m in ("kalman", "smoother") for k in keys)
        print(f"| {r['scenario']} | {r['seed']} | {cells} |")
    print("\n| scenario | seed | filter with the motor velocity measured: ideal | ecu, q ideal |\n|---|---|---|---|")
    for r in rows:
        print(f"| {r['scenario']} | {r['seed']} | {r['motor_velocity']['ideal']:.2f} | {r['motor_velocity']['ecu']:.2f} |")
    return rows


if __name__ == "__main__":
    main()
