"""The observer bounds (11) and (16) measured on logs: what ``tune --bounds`` and ``identify`` report.

``L1`` bounds ``|dT_d/dt|`` and ``L2`` bounds ``|d omega_t/dt|``.  Both
derivatives are taken from the log with the zero-phase Savitzky-Golay
differentiator of :mod:`epslog.references` (window ``window``, 20 ms by
default, which averages the sensor noise the derivative amplifies), of
``T_d_ref`` of eq. (1a) for ``L1`` and of the shaft velocity for ``L2``:
``motor_velocity / r_m`` where the log has it, else the reconstruction
``omega_t = y1 - (dy2/dt) / k_s`` of eq. (13).  The *measured* bound is a
high percentile (99.9 % by default) of the absolute derivative, robust to
noise spikes where the raw maximum is not; the *recommended* bound
multiplies it by a margin (1.5 by default), because (11) and (16) must hold
everywhere, also in manoeuvres the log did not contain.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from ..errors import EpslogError
from ..log import Log
from ..observers.gains import Gains, observer_gains
from ..params import Params
from .settings import BoundsSettings


@dataclass(frozen=True, kw_only=True)
class BoundsEstimate:
    """Bounds (11) and (16) measured on logs, and the gains they give.

    Attributes
    ----------
    L1_measured : float
        ``percentile`` of ``|dT_d_ref/dt|`` [Nm/s], the largest over the logs.
    L2_measured : float
        ``percentile`` of ``|d omega_t/dt|`` [rad/s^2], the largest over the logs.
    L1, L2 : float
        The measured bounds times ``margin``: the values to use.
    margin, percentile, window : float
        How they were obtained (:class:`~epslog.references.settings.BoundsSettings`).
    L2_sources : tuple of str
        Per log, where omega_t came from.
    gains : Gains
        The gains (12), (17) of ``L1`` and ``L2`` (with the other parameters).
    params : Params
        The parameter set with ``L1`` and ``L2`` replaced.
    """

    L1_measured: float
    L2_measured: float
    L1: float
    L2: float
    margin: float
    percentile: float
    window: float
    L2_sources: tuple[str, ...]
    gains: Gains
    params: Params


def _robust_peak(time: np.ndarray, values: np.ndarray, *, window_s: float, percentile: float, restarts) -> float:
    from .savgol import savgol_derivative, window_samples

    w, _ = window_samples(time, window_s, 3)
    d = savgol_derivative(time, values, window=w, polyorder=3, restarts=restarts)
    return float(np.percentile(np.abs(d), percentile))


def shaft_velocity_for_bounds(log: Log, params: Params, *, window_s: float) -> tuple[np.ndarray, str]:
    """omega_t from the motor velocity, else from eq. (13): ``y1 - (dy2/dt) / k_s``."""
    if "motor_velocity" in log:
        return log["motor_velocity"] / params.plant.r_m, "motor_velocity / r_m"
    from .savgol import savgol_derivative, window_samples

    w, _ = window_samples(log.time, window_s, 3)
    dy2 = savgol_derivative(log.time, log["torsion_bar_torque"], window=w, polyorder=3, restarts=log.restarts)
    return log["wheel_velocity"] - dy2 / params.plant.k_s, "eq. (13): y1 - (dy2/dt) / k_s"


def estimate_bounds(logs: Sequence[Log], params: Params, *, settings: BoundsSettings | None = None) -> BoundsEstimate:
    """Measure the bounds L1 and L2 on ``logs`` (see the module docstring).

    Parameters
    ----------
    logs : sequence of Log
        The logs to measure on.
    params : Params
        The plant parameters of the references, and the rest of the set.
    settings : BoundsSettings, optional
        Margin, percentile and differentiator window (the defaults if not given).

    Raises
    ------
    EpslogError
        No log, or logs without motion.
    """
    from .build import driver_torque_1a

    settings = settings if settings is not None else BoundsSettings()
    margin, percentile, window_s = settings.margin, settings.percentile, settings.window
    if not logs:
        raise EpslogError("no log to measure the bounds on")
    l1, l2, sources = 0.0, 0.0, []
    for log in logs:
        td, _ = driver_torque_1a(log, params)
        l1 = max(l1, _robust_peak(log.time, td.values, window_s=window_s, percentile=percentile,
                                  restarts=log.restarts))  # fmt: skip
        om, source = shaft_velocity_for_bounds(log, params, window_s=window_s)
        l2 = max(l2, _robust_peak(log.time, om, window_s=window_s, percentile=percentile, restarts=log.restarts))
        sources.append(source)
    if not (l1 > 0 and l2 > 0):
        raise EpslogError("the logs hold no motion: the measured bounds are zero")
    tuned = replace(params, observer=replace(params.observer, L1=margin * l1, L2=margin * l2),
                    source=f"{params.source}, L1 and L2 from epslog tune --bounds")  # fmt: skip
    return BoundsEstimate(
        L1_measured=l1, L2_measured=l2, L1=margin * l1, L2=margin * l2, margin=margin, percentile=percentile,
        window=window_s, L2_sources=tuple(sources), gains=observer_gains(tuned), params=tuned,
    )  # fmt: skip
