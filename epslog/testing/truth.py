"""How far estimates are from a simulated log's ground truth, as the accuracy tests and benchmarks count it."""

from __future__ import annotations

import numpy as np


def truth_errors_pct(est, log, *, after: float) -> tuple[float, float]:
    """RMSE of the driver torque and the rack force from ``after`` [s] on, in % of the truth's peak there.

    ``est`` has the estimates (:class:`~epslog.observers.estimates.Estimates`),
    ``log`` the truth (its ``driver_torque`` and ``rack_force_true``
    channels, as :func:`epslog.sim.simulate` writes them), on one time base.
    """
    sel = log.time >= after
    out = []
    for e, truth in ((est.driver_torque, log["driver_torque"]), (est.rack_force, log["rack_force_true"])):
        out.append(100 * float(np.sqrt(np.mean((e[sel] - truth[sel]) ** 2))) / float(np.max(np.abs(truth[sel]))))
    return out[0], out[1]
