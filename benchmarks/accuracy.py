"""Accuracy of every method on the shipped simulated sample logs, against their ground truth.

RMSE after the first second: driver torque and rack force relative to the
peak of the truth, shaft velocity in rad/s.  Run from the repository root::

    python -m benchmarks.accuracy
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from epslog.io import read_log
from epslog.observers import estimate
from epslog.params import load_params

ROOT = Path(__file__).resolve().parent.parent


def main() -> list[dict]:
    rows = []
    for name in ("paper", "parking", "lane_change"):
        log = read_log(ROOT / "sample_logs" / f"{name}.parquet")
        params = load_params(ROOT / "sample_logs" / "params.toml")
        sel = log.time >= log.time[0] + 1.0
        T_d, om, F = log["driver_torque"][sel], log["shaft_velocity"][sel], log["rack_force_true"][sel]
        for method in ("implicit", "euler", "kalman", "smoother"):
            est = estimate(log, params, method=method)
            rmse = lambda a, b: float(np.sqrt(np.mean((a[sel] - b) ** 2)))  # noqa: E731
            rows.append({
                "log": f"{name}.parquet", "method": method,
                "driver_torque_pct": 100 * rmse(est.driver_torque, T_d) / np.max(np.abs(T_d)),
                "rack_force_pct": 100 * rmse(est.rack_force, F) / np.max(np.abs(F)),
                "shaft_velocity": rmse(est.shaft_velocity, om),
                "max_T_d": float(np.max(np.abs(T_d))), "max_F": float(np.max(np.abs(F))),
            })  # fmt: skip
    print("| log | method | RMSE T_d / max abs T_d | RMSE F / max abs F | RMSE omega_t [rad/s] |")
    print("|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['log']} | {r['method']} | {r['driver_torque_pct']:.2f} % of {r['max_T_d']:.2f} Nm "
              f"| {r['rack_force_pct']:.2f} % of {r['max_F']:.0f} N | {r['shaft_velocity']:.4f} |")  # fmt: skip
    return rows


if __name__ == "__main__":
    main()
