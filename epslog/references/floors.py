"""How much of the residuals of eqs. (13) and (1b) the sensors' quantisation alone makes.

A residual beyond its limit (:data:`~epslog.references.residuals.RESIDUAL_LIMITS`)
says that the log does not obey the plant's equations with the parameters
in use; but a coarse sensor makes it too, with the right parameters (a
wheel velocity that is the 1 ms difference of a 0.1 deg angle steps 1.75
rad/s).  :func:`quantisation_floors` says how much: each channel's
quantisation error, of standard deviation ``step / sqrt(12)`` and taken as
white, through the filter the residuals are computed with
(:func:`~epslog.references.residuals.prepare`: the Savitzky-Golay smoother,
and its central difference for a derivative) and the equation's
coefficient of the channel.  White error is what a quantiser makes of a
signal that moves by more than its step between samples; the error of a
differenced angle is not white (its steps cancel over the window), so the
floor is an upper bound of what such a sensor makes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import numpy as np

from ..params import Params
from .settings import DEFAULT_DERIV_ORDER, DEFAULT_DERIV_WINDOW


def filter_gains(step: float, *, window_s: float = DEFAULT_DERIV_WINDOW,
                 polyorder: int = DEFAULT_DERIV_ORDER) -> tuple[float, float]:  # fmt: skip
    """``(G_s, G_d)``: the white-noise gains of the residuals' smoother [-] and of its derivative [1/s].

    The RMS of the filter's output for a white input of unit standard
    deviation, on samples ``step`` seconds apart: the 2-norm of its impulse
    response.
    """
    from .residuals import CentralDifferences
    from .savgol import savgol_smooth, window_samples

    window, _ = window_samples(np.zeros(2), window_s, polyorder, step=step)
    n = 4 * window + 1
    t = np.arange(n) * step
    impulse = np.zeros(n)
    impulse[n // 2] = 1.0
    smoothed = savgol_smooth(impulse, window=window, polyorder=polyorder, restarts=())
    derivative = CentralDifferences(t, ())(smoothed)
    return float(np.linalg.norm(smoothed)), float(np.linalg.norm(derivative))


def quantisation_floors(resolutions: Mapping[str, float | None], params: Params, *, step: float,
                        window_s: float = DEFAULT_DERIV_WINDOW,
                        polyorder: int = DEFAULT_DERIV_ORDER) -> dict[str, dict[str, float]]:  # fmt: skip
    """The RMS residual of each equation that each channel's quantisation alone makes.

    Parameters
    ----------
    resolutions : mapping of str to float or None
        Each channel's quantisation step [SI]; ``None`` or missing: none.
    params : Params
        The plant (the equations' coefficients).
    step : float
        The log's median sample step [s].
    window_s, polyorder : float, int
        The residuals' filter (:func:`~epslog.references.residuals.prepare`).

    Returns
    -------
    dict
        ``{"13": {channel: floor [Nm/s]}, "1b": {channel: floor [Nm]}}``, the
        channels of each equation that have a step.
    """
    p = params.plant
    g_s, g_d = filter_gains(step, window_s=window_s, polyorder=polyorder)
    gains = {
        "13": {"torsion_bar_torque": g_d, "wheel_velocity": p.k_s * g_s, "motor_velocity": p.k_s / p.r_m * g_s},
        "1b": {"torsion_bar_torque": g_s, "motor_torque": p.r_m * g_s, "rack_force": p.r_t * g_s,
               "motor_velocity": math.hypot(p.d_m / p.r_m * g_s, p.J_t / p.r_m * g_d)},
    }  # fmt: skip
    out: dict[str, dict[str, float]] = {}
    for eq, coefficients in gains.items():
        out[eq] = {c: k * resolutions[c] / math.sqrt(12.0) for c, k in coefficients.items() if resolutions.get(c)}
    return out
