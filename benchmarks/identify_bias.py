"""The bias of ``epslog identify`` on the paper scenario of the second vehicle, by sensor noise and estimator.

The table of ``docs/identification.md``: each plant parameter in percent of
the truth (``sample_logs/vehicle_b/truth.toml``), mean of three seeds, with no
sensor noise (nor quantisation), the default noise and three times it; eq.
(13) by least squares and by instrumental variables (``--instruments``), the
other equations by least squares in both.  Run from the repository root::

    python -m benchmarks.identify_bias
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from epslog.identify.plant import identify
from epslog.identify.settings import IdentifySettings
from epslog.params import SensorParams, default_params, load_params
from epslog.sim import SimulationSettings, recording_sensors, scaled_noise, simulate
from epslog.sim.sensors import MEASURED

ROOT = Path(__file__).resolve().parent.parent
KEYS = ("k_s", "r_m", "J_t", "d_m", "r_t", "F_c", "J_s", "d_s")


def bias(seeds: tuple[int, ...] = (1, 2, 3), noises: tuple[float, ...] = (0.0, 1.0, 3.0)) -> list[dict]:
    """Mean error of each parameter [% of the truth] and the mean standard error of ``k_s`` [%], per noise
    scale and estimator of eq. (13); a noise scale of 0 is exact sensors (no noise, no steps, no jitter)."""
    truth = load_params(ROOT / "sample_logs" / "vehicle_b" / "truth.toml")
    rows = []
    for noise in noises:
        sensors = scaled_noise(recording_sensors(), noise) if noise else {c: SensorParams() for c in MEASURED}
        logs = [simulate("paper", truth, rng=np.random.default_rng(seed), settings=SimulationSettings(sensors=sensors))
                for seed in seeds]  # fmt: skip
        for instruments in (False, True):
            errors, se = [], []
            for log in logs:
                found = identify([log], default_params(), settings=IdentifySettings(instruments=instruments))
                errors.append([100 * (found.parameters[k].value / getattr(truth.plant, k) - 1) for k in KEYS])
                se.append(100 * (found.parameters["k_s"].stderr or np.nan) / truth.plant.k_s)
            mean = np.mean(errors, axis=0)
            rows.append({"noise": noise, "estimator": "instrumental variables" if instruments else "least squares",
                         **dict(zip(KEYS, mean)), "k_s_sd": float(np.std([e[0] for e in errors], ddof=1)),
                         "k_s_se": float(np.mean(se))})  # fmt: skip
    print("| sensor noise | eq. (13) | " + " | ".join(f"`{k}`" for k in KEYS) + " | sd, se of `k_s` |")
    print("|---|---|" + "---|" * (len(KEYS) + 1))
    for r in rows:
        label = f"{r['noise']:g}x" if r["noise"] else "none"
        cells = " | ".join(f"{r[k]:+.2f}" for k in KEYS)
        print(f"| {label} | {r['estimator']} | {cells} | {r['k_s_sd']:.2f}, {r['k_s_se']:.2f} |")
    return rows


if __name__ == "__main__":
    bias()
