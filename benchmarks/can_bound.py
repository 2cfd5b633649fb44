"""How close a causal filter can come on 10 ms CAN messages: the Kalman filter's own Riccati covariance beside its errors.

For each scenario and seed the simulator writes the run twice, with ideal
sensors (1 kHz) and through the ``can-10ms`` profile (``.mcap``, one clock
per message; and its 1 ms linear export), and the Kalman filter runs on
each with the inputs' sensors declared (the motor torque's delay applied
when the file is read), its noise levels derived from the log.  Every
error is evaluated at 1 kHz, the truth's own rate: a multi-rate file is
read onto a 1 kHz grid (``rate = 1000``), so that between two messages the
estimate is the filter's prediction, as an ECU's 1 ms task would read it.

The predicted errors are the filter's own model's: with the noise levels
the run derived, the steady-state covariance of T_d and F, on the ideal
log the posterior of the 1 kHz Riccati equation, on the CAN log the
periodic solution over the cycle of its messages (y1 and y2 in their
phases, each a scalar update, the held motor torque's noise over each
step), propagated to every 1 ms instant of the cycle and averaged there
(:func:`periodic_covariance`).  The model's predicted ratio of the two is
what any causal linear estimator can reach on that sensor under that model
(the Kalman filter is the best one); the measured ratio is what the filter
reaches.  Run from the repository root::

    python -m benchmarks.can_bound
"""

from __future__ import annotations

import tempfile
import warnings
from dataclasses import replace
from pathlib import Path

import numpy as np

from epslog.io import read_log
from epslog.io.options import ReadOptions
from epslog.observers.kalman import I_F, I_TD, continuous_model, discretize, solve_steady_state
from epslog.params import load_params

ROOT = Path(__file__).resolve().parent.parent
SCENARIOS = ("paper", "parking", "lane_change")
INPUTS = ("wheel_velocity", "torsion_bar_torque", "motor_torque")
#: The rate of the evaluation [Hz]: the truth's.
EVALUATION_RATE = 1000.0


def periodic_covariance(model, noise, *, phases: tuple[float, float], period: float, step: float,
                        sweeps: int = 5000) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    """The filter's steady-state standard deviations of T_d and F on messages every ``period`` [s].

    y1 measured at ``phases[0]``, y2 at ``phases[1]`` of each period [s];
    the periodic Riccati recursion (a scalar update in Joseph form at each
    message, the exact discretization over the steps between) run to
    convergence, then each posterior propagated to the instants ``step``
    [s] apart up to the next message.

    Returns
    -------
    mean : ndarray, shape (2,)
        Root mean variance of T_d [Nm] and F [N] over the instants of one period.
    at_y1 : ndarray, shape (2,)
        The same right after the y1 update.
    """
    H = model.H
    R = (noise.y1_noise**2, noise.torque_noise**2)
    order = sorted(((phases[0], 0), (phases[1], 1)))
    gaps = (order[1][0] - order[0][0], period - (order[1][0] - order[0][0]))
    disc = {round(g / step): discretize(model, noise, g)[0::2] for g in gaps}
    P = solve_steady_state(model, noise, period).P_prior
    posts = [P, P]
    for _ in range(sweeps):
        before = P
        for j, (_, ch) in enumerate(order):
            h = H[ch]
            K = P @ h / (h @ P @ h + R[ch])
            IKH = np.eye(P.shape[0]) - np.outer(K, h)
            P = IKH @ P @ IKH.T + R[ch] * np.outer(K, K)
            posts[j] = P = 0.5 * (P + P.T)
            Phi, Qd = disc[round(gaps[j] / step)]
            P = Phi @ P @ Phi.T + Qd
        scale = np.sqrt(np.outer(np.diag(P), np.diag(P)))
        if np.max(np.abs(P - before) / scale) < 1e-13:
            break
    variances = []
    for j in range(2):
        for d in range(round(gaps[j] / step)):
            if d == 0:
                Pd = posts[j]
            else:
                Phi, _, Qd = discretize(model, noise, d * step)
                Pd = Phi @ posts[j] @ Phi.T + Qd
            variances.append((Pd[I_TD, I_TD], Pd[I_F, I_F]))
    variances = np.asarray(variances)
    at_y1 = variances[0] if order[0][1] == 0 else variances[round(gaps[0] / step)]
    return np.sqrt(variances.mean(axis=0)), np.sqrt(at_y1)


def _errors(path: Path, params, *, rate: float | None):
    """The Kalman filter's T_d and F RMSE after the first second [% of the truth's peak], at its estimates'
    instants, the truth's peaks, its noise levels, and the run's own samples of the inputs."""
    from epslog.estimation.estimate import estimate_file

    truth = read_log(path)
    own = {name: truth.recorded.get(name, (truth.time, truth[name])) for name in truth.channels}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        res = estimate_file(path, params=params, method="kalman", read=ReadOptions(rate=rate) if rate else None)
    est = res.estimates
    sel = est.time >= 1.0
    out, peaks = [], []
    for e, name in ((est.driver_torque, "driver_torque"), (est.rack_force, "rack_force_true")):
        t, v = own[name]
        ref = np.interp(est.time, t, v)[sel]
        peaks.append(float(np.max(np.abs(ref))))
        out.append(100 * float(np.sqrt(np.mean((e[sel] - ref) ** 2))) / peaks[-1])
    return np.array(out), np.array(peaks), est.diagnostics["noise"], own


def bound(seeds=(1, 2)) -> list[dict]:
    """One row per scenario and seed: measured and predicted errors [% of peak] and their ratios."""
    from epslog.sim import SENSOR_PROFILES
    from epslog.sim.files import simulate_file

    params = load_params(ROOT / "sample_logs" / "params.toml")
    can = SENSOR_PROFILES["can-10ms"]
    told = replace(params, sensors={c: s for c, s in can.sensors().items() if c in INPUTS})
    model = continuous_model(params.plant)
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for seed in seeds:
            for scenario in SCENARIOS:
                paths = {name: Path(tmp) / f"{name}-{scenario}-{seed}.mcap"
                         for name in ("ideal", "can-10ms", "can-10ms-1ms-export")}  # fmt: skip
                for name, path in paths.items():
                    simulate_file(path, scenario=scenario, seed=seed, params=params, sensors=name)
                ideal, peaks, n_ideal, _ = _errors(paths["ideal"], params, rate=None)
                ss = solve_steady_state(model, n_ideal, 1.0 / EVALUATION_RATE)
                p_ideal = 100 * np.sqrt([ss.P_post[I_TD, I_TD], ss.P_post[I_F, I_F]]) / peaks
                on_can, _, n_can, own = _errors(paths["can-10ms"], told, rate=EVALUATION_RATE)
                at_y1, _, _, _ = _errors(paths["can-10ms"], told, rate=None)
                export, _, _, _ = _errors(paths["can-10ms-1ms-export"], told, rate=None)
                phases = tuple(float(own[k][0][0] % 0.01) for k in INPUTS[:2])
                step = 1.0 / EVALUATION_RATE
                mean, y1 = periodic_covariance(model, n_can, phases=phases, period=0.01, step=step)
                rate_only, _ = periodic_covariance(model, replace(n_can, wheel_velocity_noise=n_ideal.wheel_velocity_noise,
                                                                  torque_noise=n_ideal.torque_noise,
                                                                  motor_torque_noise=n_ideal.motor_torque_noise),
                                                   phases=phases, period=0.01, step=step)  # fmt: skip
                rows.append({"scenario": scenario, "seed": seed, "ideal": ideal, "ideal_pred": p_ideal,
                             "can": on_can, "can_pred": 100 * mean / peaks, "at_y1": at_y1,
                             "at_y1_pred": 100 * y1 / peaks, "export": export,
                             "rate_only_pred": 100 * rate_only / peaks})  # fmt: skip
    _print(rows)
    return rows


def _print(rows: list[dict]) -> None:
    def pair(v):
        return f"{v[0]:.3f} / {v[1]:.3f}"

    print("| scenario | seed | ideal, measured (predicted) | can-10ms at 1 kHz, measured (predicted) "
          "| ratio measured | ratio predicted | ratio predicted, CAN noise as ideal | at the y1 messages, "
          "measured (predicted) | 1 ms export |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        ratio = r["can"] / r["ideal"]
        pred = r["can_pred"] / r["ideal_pred"]
        rate = r["rate_only_pred"] / r["ideal_pred"]
        print(f"| {r['scenario']} | {r['seed']} | {pair(r['ideal'])} ({pair(r['ideal_pred'])}) "
              f"| {pair(r['can'])} ({pair(r['can_pred'])}) | {ratio[0]:.2f} / {ratio[1]:.2f} "
              f"| {pred[0]:.2f} / {pred[1]:.2f} | {rate[0]:.2f} / {rate[1]:.2f} "
              f"| {pair(r['at_y1'])} ({pair(r['at_y1_pred'])}) | {pair(r['export'])} |")  # fmt: skip


if __name__ == "__main__":
    bound()
