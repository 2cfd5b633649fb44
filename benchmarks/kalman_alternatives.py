"""Would another model of the Kalman filter bring its driver torque on a rig's log within 2x its ideal-sensor error?

``benchmarks.kalman_bound`` and ``benchmarks.can_bound`` show that, under the filter's own model, no causal
linear estimator brings T_d on the ``ecu-1ms`` and ``can-10ms`` profiles within twice its error on ideal
sensors. This script tries the three ways around that a model change offers, each on the ideal and the
``ecu-1ms`` recording of the same run (the torque sensor's offset, the motor torque's delay and the encoder
given), with a plain filter of its own (numpy and scipy: the exact discretization, the steady-state gain of
``scipy.linalg.solve_discrete_are``, a first-order correction of the prediction for each step's deviation
from 1 ms), its two process-noise densities fitted by maximum likelihood of the innovations on the whole
log, the sensor noise as the epslog filter derived it on that log:

* ``irw``: the epslog filter's model (T_d and F integrated random walks), as a check of this filter;
* ``iirw``: T_d and F twice-integrated random walks (``d^3 T_d/dt^3`` white), a smoother prior;
* ``motor velocity``: ``irw`` with the logged motor velocity (``r_m omega_t``, 0.05 rad/s) a third measurement;
* ``crossings``: ``irw`` on the ECU log with the encoder's crossings of a step taken as what they say: where the
  angle moved one step from one sample to the next, slower than a step per sample, it crossed the boundary
  between the two within the step, ``phi_k = b + omega_s (t_k - t_c)``, ``t_c`` uniform over the step (a
  measurement of ``phi_k - omega_s h / 2`` with the variance ``(omega_s h)^2 / 12``, the predicted
  ``omega_s`` in it), besides the angle with its rounding's variance (on the ideal log: ``irw``).

Then, for ``can-10ms``, the model's own prediction (:func:`benchmarks.can_bound.periodic_covariance`) of the
ratio with the ``iirw`` prior, its densities as fitted on the ideal log. Run from the repository root::

    python -m benchmarks.kalman_alternatives
"""

from __future__ import annotations

import math
import tempfile
import warnings
from dataclasses import replace
from pathlib import Path

import numba
import numpy as np
import scipy.linalg as sla
from scipy.optimize import minimize

from epslog.io import read_log
from epslog.model import StateSpace
from epslog.params import SensorParams, load_params

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ("paper", "parking", "lane_change")
STEP = 1e-3
#: The ``ecu-1ms`` profile's encoder: step [rad] and window [s]; its torque offset [Nm] and motor torque delay [s].
ENCODER, WINDOW, OFFSET, DELAY = math.radians(0.01), 0.004, 0.08, 0.002
MOTOR_VELOCITY_NOISE = math.sqrt(0.05**2 + 0.01**2 / 12)  # rad/s at the motor: white noise and its step
BURN_IN = 500  # samples of innovations the likelihood leaves out


def model(plant, order: int, *, angle: bool, motor_velocity: bool = False):
    """``(A, B, G, H, i_td, i_F)``: states ``[omega_s, omega_t, tau, T_d and order - 1 derivatives, F and ...,
    (phi_s)]``; ``G`` the columns of the white noises driving the highest derivatives of T_d and F."""
    ss = StateSpace.from_plant(plant)
    nx = 3 + 2 * order + angle
    i_td, i_f = 3, 3 + order
    A = np.zeros((nx, nx))
    A[:3, :3], A[:3, i_td], A[:3, i_f] = ss.A, ss.D[:, 0], ss.D[:, 1]
    for j in range(order - 1):
        A[i_td + j, i_td + j + 1] = A[i_f + j, i_f + j + 1] = 1.0
    B = np.zeros(nx)
    B[:3] = ss.b
    G = np.zeros((nx, 2))
    G[i_td + order - 1, 0] = G[i_f + order - 1, 1] = 1.0
    H = np.zeros((2 + motor_velocity, nx))
    H[:2, :3] = ss.C
    if angle:
        A[-1, 0], H[0, :], H[0, -1] = 1.0, 0.0, 1.0
    if motor_velocity:
        H[2, 1] = plant.r_m
    return A, B, G, H, i_td, i_f


def discretized(A, B, G, q, motor_torque_noise: float, h: float):
    """``(Phi, Gam, Qd)`` over ``h`` [s]: Van Loan's integral, plus the held motor torque's noise."""
    n = A.shape[0]
    M = np.zeros((2 * n, 2 * n))
    M[:n, :n], M[:n, n:], M[n:, n:] = -A, G @ np.diag(q) @ G.T, A.T
    E = sla.expm(M * h)
    phi = E[n:, n:].T
    Mb = np.zeros((n + 1, n + 1))
    Mb[:n, :n], Mb[:n, n] = A, B
    gam = sla.expm(Mb * h)[:n, n]
    qd = phi @ E[:n, n:] + motor_torque_noise**2 * np.outer(gam, gam)
    return phi, gam, 0.5 * (qd + qd.T)


@numba.njit(cache=True)
def steady_pass(phi, K, gam, H, A, B, y, u, dev, x0):
    """The steady-state filter: posterior states, shape (n, nx), and innovations, shape (n, ny)."""
    n, nx = y.shape[0], x0.size
    out, innov = np.empty((n, nx)), np.empty((n, y.shape[1]))
    x = x0.copy()
    for k in range(n):
        innov[k] = y[k] - H @ x
        x = x + K @ innov[k]
        out[k] = x
        x = phi @ x + gam * u[k] + dev[k] * (A @ x + B * u[k])
    return out, innov


@numba.njit(cache=True)
def crossings_pass(phi, gam, Qd, A, B, y, u, dev, x0, P0, step, r_tau):
    """The time-varying filter on the ECU log's angle ``y[:, 0]`` (state ``-1``) and torque (state 2), a crossing
    of one step also a measurement of ``phi - omega_s h / 2``; posterior states, shape (n, nx)."""
    n, nx = y.shape[0], x0.size
    out, x, P = np.empty((n, nx)), x0.copy(), P0.copy()
    rows = np.zeros((3, nx))
    rows[0, 2] = rows[1, -1] = rows[2, -1] = 1.0
    rows[2, 0] = -0.5 * STEP
    for k in range(n):
        moved = abs(y[k, 0] - y[k - 1, 0]) if k > 0 else 0.0
        crossed = abs(moved - step) < 1e-3 * step and abs(x[0]) * STEP < step
        boundary = 0.5 * (y[k, 0] + y[k - 1, 0]) if crossed else 0.0
        for j, (z, r) in enumerate(((y[k, 1], r_tau), (y[k, 0], step * step / 12.0),
                                    (boundary, (x[0] * STEP) ** 2 / 12.0 + 1e-16))):  # fmt: skip
            if j == 2 and not crossed:
                continue
            h = rows[j]
            g = P @ h / (h @ P @ h + r)
            x = x + g * (z - h @ x)
            P = P - np.outer(g, h @ P)
        out[k] = x
        x = phi @ x + gam * u[k] + dev[k] * (A @ x + B * u[k])
        P = phi @ (0.5 * (P + P.T)) @ phi.T + Qd
    return out


def signals(path: Path, profile: str, *, motor_velocity: bool):
    """``(log, y, u, dev, angle)``: the measurements (the rebuilt angle on the ECU log), the motor torque at
    its instants, each step's deviation from 1 ms [s]."""
    from epslog.observers.kalman_angle import rebuilt_angle

    log = read_log(path)
    t, y1, y2, u = log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"]
    angle = profile != "ideal"
    if angle:
        y1 = rebuilt_angle(t, y1, step=ENCODER, window=WINDOW, tolerance=0.1)
        y2, u = y2 - OFFSET, np.interp(t + DELAY, t, u)
    cols = [y1, y2] + ([log["motor_velocity"]] if motor_velocity else [])
    return log, np.column_stack(cols), u, np.append(np.diff(t) - STEP, 0.0), angle


def fitted_run(plant, noise, path: Path, profile: str, variant: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(T_d, F, q)`` of one variant on one log, the densities ``q`` fitted by maximum likelihood."""
    order = 3 if variant == "iirw" else 2
    mv = variant == "motor velocity"
    log, y, u, dev, angle = signals(path, profile, motor_velocity=mv)
    A, B, G, H, i_td, i_f = model(plant, order, angle=angle, motor_velocity=mv)
    R = np.diag([noise.y1_noise**2, noise.torque_noise**2] + ([MOTOR_VELOCITY_NOISE**2] if mv else []))
    x0 = np.zeros(A.shape[0])
    x0[2], x0[-1 if angle else 0] = y[0, 1], y[0, 0]

    def steady(q):
        phi, gam, qd = discretized(A, B, G, q, noise.motor_torque_noise, STEP)
        P = sla.solve_discrete_are(phi.T, H.T, qd, R)
        S = H @ P @ H.T + R
        return phi, gam, qd, np.ascontiguousarray(np.linalg.solve(S, H @ P).T), S

    def nll(theta):
        try:
            phi, gam, _, K, S = steady(np.exp(theta))
        except (np.linalg.LinAlgError, ValueError):
            return 1e300
        e = steady_pass(phi, K, gam, H, A, B, y, u, dev, x0)[1][BURN_IN:]
        return 0.5 * (len(e) * math.log(np.linalg.det(S)) + np.einsum("ij,jk,ik->", e, np.linalg.inv(S), e))

    start = np.log([noise.driver_torque_q, noise.rack_force_q]) + (math.log(1e3) if order == 3 else 0.0)
    q = np.exp(minimize(nll, start, method="Nelder-Mead", options={"xatol": 1e-3, "fatol": 1e-3}).x)
    phi, gam, qd, K, _ = steady(q)
    if variant == "crossings" and angle:
        P0 = np.diag(np.diag(qd)) * 1e3 + 1e-8 * np.eye(A.shape[0])
        out = crossings_pass(phi, gam, qd, A, B, y, u, dev, x0, P0, ENCODER, R[1, 1])
    else:
        out = steady_pass(phi, K, gam, H, A, B, y, u, dev, x0)[0]
    return out[:, i_td], out[:, i_f], q


def scored(log, td: np.ndarray, F: np.ndarray) -> np.ndarray:
    """RMSE of T_d and F after the first second [% of the truth's peak]."""
    sel = log.time >= 1.0
    out = []
    for est, name in ((td, "driver_torque"), (F, "rack_force_true")):
        ref = log[name][sel]
        out.append(100 * math.sqrt(np.mean((est[sel] - ref) ** 2)) / np.max(np.abs(ref)))
    return np.array(out)


VARIANTS = ("irw", "iirw", "motor velocity", "crossings")


def ecu_rows(seeds=(1,)) -> list[dict]:
    """Per scenario and seed: the epslog filter's errors and each variant's, ideal and ``ecu-1ms`` [% of peak],
    and the ``iirw`` densities fitted on the ideal log."""
    from epslog.estimation.estimate import estimate_file
    from epslog.sim.files import simulate_file

    params = load_params(ROOT / "sample_logs" / "params.toml")
    given = replace(params, sensors={"torsion_bar_torque": SensorParams(offset=OFFSET),
                                     "motor_torque": SensorParams(delay=DELAY)})  # fmt: skip
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for scenario in SCENARIOS:
                row = {"scenario": scenario, "seed": seed}
                for profile, told in (("ideal", params), ("ecu-1ms", given)):
                    path = Path(tmp) / f"{profile}-{scenario}-{seed}.mcap"
                    simulate_file(path, scenario=scenario, seed=seed, params=params, sensors=profile)
                    log = read_log(path)
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        est = estimate_file(path, params=told, method="kalman").estimates
                    noise = est.diagnostics["noise"]
                    row[profile, "epslog"] = scored(log, np.interp(log.time, est.time, est.driver_torque),
                                                    np.interp(log.time, est.time, est.rack_force))  # fmt: skip
                    for variant in VARIANTS:
                        td, F, q = fitted_run(params.plant, noise, path, profile, variant)
                        row[profile, variant] = scored(log, td, F)
                        if profile == "ideal" and variant == "iirw":
                            row["iirw_q"], row["ideal_noise"] = q, noise
                rows.append(row)
    return rows


def iirw_model(plant):
    """The ``iirw`` prior in the epslog filter's :class:`~epslog.observers.kalman.ContinuousModel`, its T_d and F
    where :data:`~epslog.observers.kalman.I_TD` and ``I_F`` say, their second derivatives appended."""
    from epslog.observers.kalman import ContinuousModel, continuous_model

    m = continuous_model(plant)
    n = m.A.shape[0] + 2
    A = np.zeros((n, n))
    A[:-2, :-2] = m.A
    A[np.argmax(m.G[:, 0]), -2] = A[np.argmax(m.G[:, 1]), -1] = 1.0
    G = np.zeros((n, 2))
    G[-2, 0] = G[-1, 1] = 1.0
    return ContinuousModel(A=A, B=np.append(m.B, [0.0, 0.0]), G=G, H=np.hstack([m.H, np.zeros((2, 2))]))


def can_predictions(rows: list[dict]) -> list[dict]:
    """The model's predicted ratio ``can-10ms`` / ideal of T_d and F, with the filter's prior and with ``iirw``
    (both with the ideal log's densities of their own prior, the CAN log's sensor noise)."""
    from benchmarks.can_bound import INPUTS, periodic_covariance
    from epslog.estimation.estimate import estimate_file
    from epslog.observers.kalman import I_F, I_TD, continuous_model, solve_steady_state
    from epslog.sim import SENSOR_PROFILES
    from epslog.sim.files import simulate_file

    params = load_params(ROOT / "sample_logs" / "params.toml")
    told = replace(params, sensors={c: s for c, s in SENSOR_PROFILES["can-10ms"].sensors().items() if c in INPUTS})
    out = []
    with tempfile.TemporaryDirectory() as tmp:
        for row in rows:
            path = Path(tmp) / "can.mcap"
            simulate_file(path, scenario=row["scenario"], seed=row["seed"], params=params, sensors="can-10ms")
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                n_can = estimate_file(path, params=told, method="kalman").estimates.diagnostics["noise"]
            log = read_log(path)  # its time base is the wheel velocity's clock
            phases = tuple(float(log.recorded.get(k, (log.time,))[0][0] % 0.01) for k in INPUTS[:2])
            n_ideal = row["ideal_noise"]
            ratios = {}
            for name, m, q in (("irw", continuous_model(params.plant), (n_ideal.driver_torque_q, n_ideal.rack_force_q)),
                               ("iirw", iirw_model(params.plant), tuple(row["iirw_q"]))):  # fmt: skip
                ideal = replace(n_ideal, driver_torque_q=q[0], rack_force_q=q[1])
                can = replace(n_can, driver_torque_q=q[0], rack_force_q=q[1])
                P = solve_steady_state(m, ideal, STEP).P_post
                mean, _ = periodic_covariance(m, can, phases=phases, period=0.01, step=STEP)
                ratios[name] = mean / np.sqrt([P[I_TD, I_TD], P[I_F, I_F]])
            out.append({"scenario": row["scenario"], "seed": row["seed"], **ratios})
    return out


def main(seeds=(1,)) -> tuple[list[dict], list[dict]]:
    rows = ecu_rows(seeds)
    pair = lambda v: f"{v[0]:.3f} / {v[1]:.3f}"  # noqa: E731
    names = ("epslog", *VARIANTS)
    print("| scenario | seed | " + " | ".join(f"{n}: ideal, ecu-1ms, ratio" for n in names) + " |")
    print("|---|---|" + "---|" * len(names))
    for r in rows:
        cells = [f"{pair(r['ideal', n])}, {pair(r['ecu-1ms', n])}, "
                 f"{r['ecu-1ms', n][0] / r['ideal', n][0]:.2f} / {r['ecu-1ms', n][1] / r['ideal', n][1]:.2f}"
                 for n in names]  # fmt: skip
        print(f"| {r['scenario']} | {r['seed']} | " + " | ".join(cells) + " |")
    preds = can_predictions(rows)
    print("\n| scenario | seed | can-10ms / ideal predicted, the filter's prior | iirw prior |\n|---|---|---|---|")
    for p in preds:
        print(
            f"| {p['scenario']} | {p['seed']} | {p['irw'][0]:.2f} / {p['irw'][1]:.2f} | {p['iirw'][0]:.2f} / {p['iirw'][1]:.2f} |"
        )
    return rows, preds


if __name__ == "__main__":
    main()
