"""Whether a parameter set fits a log at all: the residuals of the plant's equations (13) and (1b).

Before any estimate is trusted, ``validate`` reports how well the log obeys
the plant's own equations with the parameters in use: with the right plant
the residual of (13) is a few percent of the equation's terms (its
torque-sensor rate is noisy) and that of (1b) below one percent; a wrong
``k_s``, ``r_m``, ``J_t`` or ``r_t`` makes them many times larger.  The
signals pass one zero-phase Savitzky-Golay filter (:func:`prepare`), the one
``epslog identify`` fits the equations through, so that both see the same
terms: every term smoothed, every derivative a central difference of the
smoothed signal.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from .. import model
from ..log import Log
from ..params import Params
from .settings import DEFAULT_DERIV_ORDER, DEFAULT_DERIV_WINDOW

#: The channels each equation needs.
CHANNELS = {
    "13": ("wheel_velocity", "torsion_bar_torque", "motor_velocity"),
    "1b": ("torsion_bar_torque", "motor_torque", "motor_velocity", "rack_force"),
    "1a": ("wheel_velocity", "torsion_bar_torque"),
}

#: Units of each equation's residual.
RESIDUAL_UNITS = {"13": "Nm/s", "1b": "Nm", "1a": "Nm"}


#: Residual of an equation, as a share of its terms, above which validate says the parameters do not fit the log
#: (with the right plant: 5 to 10 % for (13), whose torque-sensor rate is noisy, and below 1 % for (1b)).
RESIDUAL_LIMITS = {"13": 0.25, "1b": 0.05}


@dataclass(frozen=True, kw_only=True, eq=False)
class Prepared:
    """One log's channels, smoothed (``s_``) and differentiated (``d_``) by the same filter."""

    name: str
    log: Log
    window: int
    smooth: Callable[[np.ndarray], np.ndarray]
    derive: Callable[[np.ndarray], np.ndarray]
    presmooth: Callable[[np.ndarray], np.ndarray]
    cache: dict = field(default_factory=dict)

    def s(self, channel: str) -> np.ndarray:
        key = ("s", channel)
        if key not in self.cache:
            self.cache[key] = self.smooth(self.log[channel])
        return self.cache[key]

    def d(self, channel: str) -> np.ndarray:
        key = ("d", channel)
        if key not in self.cache:
            self.cache[key] = self.derive(self.log[channel])
        return self.cache[key]

    def friction_sign(self, r_m: float) -> np.ndarray:
        """``tanh(omega_t / v_c)``, the shape of the rack's friction in eq. (1b), unfiltered.

        The sign of the shaft velocity (``motor_velocity / r_m``) is taken
        after the short filter :attr:`presmooth`.
        """
        return np.tanh(self.presmooth(self.log["motor_velocity"]) / r_m / model.FRICTION_VELOCITY)


def prepare(log: Log, name: str, *, window_s: float = DEFAULT_DERIV_WINDOW, polyorder: int = DEFAULT_DERIV_ORDER,
            step: float | None = None) -> Prepared:  # fmt: skip
    """The channels of ``log`` through the Savitzky-Golay filter of ``window_s`` seconds and degree ``polyorder``.

    ``step``, the median sample step [s] of the whole log where ``log`` is one
    block of it (see :func:`~epslog.references.savgol.window_samples`).
    """
    from .savgol import savgol_smooth, window_samples

    window, _ = window_samples(log.time, window_s, polyorder, step=step)
    order = polyorder

    def smooth(x):
        return savgol_smooth(x, window=window, polyorder=order, restarts=log.restarts)

    def derive(x):
        # the derivative of the smoothed signal, so that regressand and regressors pass the same filter
        return _central_derivative(log.time, smooth(x), log.restarts)

    short = max(5, (window // 4) | 1)

    def presmooth(x):
        # the sign of a velocity is taken after a short filter, which takes the sensor noise out of the
        # friction term's regressor and leaves the reversals sharp
        return savgol_smooth(x, window=short, polyorder=2, restarts=log.restarts)

    return Prepared(name=name, log=log, window=window, smooth=smooth, derive=derive, presmooth=presmooth)


def _central_derivative(t: np.ndarray, x: np.ndarray, restarts: Sequence[int]) -> np.ndarray:
    """``dx/dt`` by central differences (second order at the ends), piecewise between gaps."""
    out = np.empty_like(x)
    bounds = [0, *sorted(r for r in restarts if 0 < r < x.size), x.size]
    for a, b in zip(bounds[:-1], bounds[1:]):
        out[a:b] = np.gradient(x[a:b], t[a:b], edge_order=2) if b - a > 2 else 0.0
    return out


@dataclass(frozen=True, kw_only=True)
class EquationResidual:
    """The residual of one plant equation on a log, with the parameters in use.

    Attributes
    ----------
    equation : str
        ``13`` or ``1b``.
    rms : float
        RMS of the residual about its mean [:data:`RESIDUAL_UNITS`].
    offset : float
        Mean of the residual (sensor offsets) [same unit].
    relative : float
        ``rms`` over the RMS of the equation's left-hand side (its
        regressand) [-]: a few percent where the parameters fit the log.
    samples : int
        Samples used.
    """

    equation: str
    rms: float
    offset: float
    relative: float
    samples: int

    @property
    def unit(self) -> str:
        """The residual's unit."""
        return RESIDUAL_UNITS[self.equation]

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"equation": self.equation, "rms": self.rms, "offset": self.offset, "relative": self.relative,
                "unit": self.unit, "samples": self.samples}  # fmt: skip


def equation_residuals(
    log: Log, params: Params, *, window: slice = slice(None), window_s: float = DEFAULT_DERIV_WINDOW,
    polyorder: int = DEFAULT_DERIV_ORDER,
) -> dict[str, EquationResidual]:
    """The residuals of eqs. (13) and (1b) with ``params``, where the log has their channels.

    They say whether the parameters fit the log before any estimate is
    trusted: with the right plant the residual is a few percent of the
    equation's terms, with a wrong ``k_s``, ``r_m``, ``J_t`` or ``r_t`` many
    times more.  The signals are filtered as :func:`prepare` filters them, as ``epslog identify`` does.

    Parameters
    ----------
    log : Log
        The log.
    params : Params
        The parameters in use.
    window : slice
        The samples to evaluate (the validation window).
    window_s, polyorder : float, int
        The filter's window [s] and degree (:func:`prepare`).
    """
    p = params.plant
    prep = prepare(log, log.source, window_s=window_s, polyorder=polyorder)
    out = {}
    # the filter is linear: each residual is filtered once, as a whole, rather than term by term
    if all(c in log for c in CHANNELS["13"]):
        lhs = prep.d("torsion_bar_torque")
        rhs = p.k_s * prep.smooth(log["wheel_velocity"] - log["motor_velocity"] / p.r_m)
        out["13"] = _residual("13", lhs[window], rhs[window])
    if all(c in log for c in CHANNELS["1b"]):
        omega_m = log["motor_velocity"]
        raw = log["torsion_bar_torque"] + p.r_m * log["motor_torque"]
        terms = raw - p.d_m * omega_m / p.r_m - p.r_t * log["rack_force"]
        if p.F_c > 0:
            terms = terms - p.r_t * p.F_c * prep.friction_sign(p.r_m)
        lhs = prep.smooth(raw)
        acc = prep.d("motor_velocity") / p.r_m
        out["1b"] = _residual("1b", lhs[window], (lhs - prep.smooth(terms) + p.J_t * acc)[window])
    return out


def _residual(eq: str, lhs: np.ndarray, rhs: np.ndarray) -> EquationResidual:
    r = lhs - rhs
    offset = float(np.mean(r)) if r.size else math.nan
    rms = float(np.sqrt(np.mean((r - offset) ** 2))) if r.size else math.nan
    scale = float(np.sqrt(np.mean((lhs - np.mean(lhs)) ** 2))) if r.size else math.nan
    return EquationResidual(equation=eq, rms=rms, offset=offset, relative=rms / scale if scale > 0 else math.nan,
                            samples=int(r.size))  # fmt: skip
