"""Run observers A, B and C over a log: the estimate step of the pipeline."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..errors import EpslogError
from ..log import Log
from ..params import Params
from .gains import Gains, observer_gains

#: Discretizations, best first: ``implicit`` is the default (it is the more
#: accurate on the simulated scenarios, see the README's accuracy table).
METHODS = ("implicit", "euler")
DEFAULT_METHOD = "implicit"


@dataclass(eq=False, kw_only=True)
class Estimates:
    """Observer outputs, one value per input sample.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s] (those of the log).
    driver_torque : ndarray, shape (n,)
        ``T_d_hat`` [Nm], observer A.
    shaft_velocity : ndarray, shape (n,)
        ``x2_hat = omega_t_hat`` [rad/s], observer B.
    rack_force : ndarray, shape (n,)
        ``F_hat`` [N], observer C.
    kappa5 : ndarray, shape (n,)
        The adaptive gain ``k5`` of observer C.
    method : str
        The discretization used.
    gains : Gains
        The gains used.
    """

    time: np.ndarray
    driver_torque: np.ndarray
    shaft_velocity: np.ndarray
    rack_force: np.ndarray
    kappa5: np.ndarray
    method: str
    gains: Gains

    #: Column names of the estimate output table, in order.
    COLUMNS = ("time", "driver_torque_est", "shaft_velocity_est", "rack_force_est", "kappa5")

    def columns(self) -> dict[str, np.ndarray]:
        """The output table: ``time`` and the estimates under their output names."""
        return {
            "time": self.time,
            "driver_torque_est": self.driver_torque,
            "shaft_velocity_est": self.shaft_velocity,
            "rack_force_est": self.rack_force,
            "kappa5": self.kappa5,
        }


def run_observers(
    time: np.ndarray,
    wheel_velocity: np.ndarray,
    torsion_bar_torque: np.ndarray,
    motor_torque: np.ndarray,
    params: Params,
    *,
    method: str = DEFAULT_METHOD,
    restarts: Sequence[int] = (),
) -> Estimates:
    """Run the three observers over sampled signals.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Sample times [s], strictly increasing (need not be regular).
    wheel_velocity : ndarray, shape (n,)
        y1, steering-wheel angular velocity [rad/s].
    torsion_bar_torque : ndarray, shape (n,)
        y2, torque-sensor signal [Nm].
    motor_torque : ndarray, shape (n,)
        T_m, motor torque at the motor shaft [Nm].
    params : Params
        Plant parameters and observer bounds.
    method : {'implicit', 'euler'}
        Discretization of the super-twisting terms.
    restarts : sequence of int
        Sample indices at which the observers restart from their initial state
        (after a gap in the recording), instead of integrating across.

    Returns
    -------
    Estimates
    """
    from .kernels import KERNELS, pack_constants  # numba is imported only here

    if method not in KERNELS:
        raise EpslogError(f"unknown method '{method}' (choose from {', '.join(METHODS)})")
    t = np.ascontiguousarray(time, dtype=np.float64)
    y1 = np.ascontiguousarray(wheel_velocity, dtype=np.float64)
    y2 = np.ascontiguousarray(torsion_bar_torque, dtype=np.float64)
    tm = np.ascontiguousarray(motor_torque, dtype=np.float64)
    n = t.shape[0]
    if not (y1.shape == y2.shape == tm.shape == (n,)):
        raise ValueError("time and the three signals must have the same shape (n,)")
    gains = observer_gains(params)
    c = pack_constants(params, gains)
    out = np.empty((4, n), dtype=np.float64)
    kernel = KERNELS[method]
    bounds = [0, *sorted({int(r) for r in restarts if 0 < int(r) < n}), n]
    for a, b in zip(bounds[:-1], bounds[1:]):
        kernel(t[a:b], y1[a:b], y2[a:b], tm[a:b], c, out[0, a:b], out[1, a:b], out[2, a:b], out[3, a:b])
    return Estimates(
        time=t,
        driver_torque=out[0],
        shaft_velocity=out[1],
        rack_force=out[2],
        kappa5=out[3],
        method=method,
        gains=gains,
    )


def estimate(
    log: Log,
    params: Params,
    *,
    method: str = DEFAULT_METHOD,
    restarts: Sequence[int] | None = None,
) -> Estimates:
    """Run the observers over a :class:`~epslog.log.Log` (its required channels).

    See :func:`run_observers` for the parameters; ``restarts`` defaults to
    the log's own (the samples after its gaps).
    """
    log.require("wheel_velocity", "torsion_bar_torque", "motor_torque")
    return run_observers(
        log.time,
        log["wheel_velocity"],
        log["torsion_bar_torque"],
        log["motor_torque"],
        params,
        method=method,
        restarts=log.restarts if restarts is None else restarts,
    )
