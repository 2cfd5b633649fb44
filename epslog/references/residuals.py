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


#: The free fit of an equation's coefficients (:class:`ResidualSums`) takes every this many samples of the log
#: (counted from its first): its columns are filtered over 41 samples, so that the ones between add little.
FIT_STRIDE = 4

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
    differences: Callable[[np.ndarray], np.ndarray]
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
            self.cache[key] = self.differences(self.s(channel))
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

    # a derivative is of the smoothed signal, so that regressand and regressors pass the same filter
    differences = CentralDifferences(log.time, log.restarts)

    short = max(5, (window // 4) | 1)

    def presmooth(x):
        # the sign of a velocity is taken after a short filter, which takes the sensor noise out of the
        # friction term's regressor and leaves the reversals sharp
        return savgol_smooth(x, window=short, polyorder=2, restarts=log.restarts)

    return Prepared(name=name, log=log, window=window, smooth=smooth, differences=differences, presmooth=presmooth)


class CentralDifferences:
    """``dx/dt`` by central differences on the times ``t`` (second order at the ends), piecewise between gaps.

    ``numpy.gradient(x, t, edge_order=2)`` of each piece, to the bit, with
    its coefficients worked out once for every signal on the same times.
    """

    def __init__(self, t: np.ndarray, restarts: Sequence[int]):
        bounds = [0, *sorted(r for r in restarts if 0 < r < t.size), t.size]
        self.n = t.size
        self.pieces = []
        for a, b in zip(bounds[:-1], bounds[1:]):
            self.pieces.append((a, b, _coefficients(t[a:b]) if b - a > 2 else None))

    def __call__(self, x: np.ndarray) -> np.ndarray:
        out = np.empty(self.n)
        for a, b, coef in self.pieces:
            if coef is None:
                out[a:b] = 0.0
                continue
            f = x[a:b]
            o = out[a:b]
            if coef[0] == "uniform":
                h = coef[1]
                o[1:-1] = (f[2:] - f[:-2]) / (2.0 * h)
                o[0] = (-1.5 / h) * f[0] + (2.0 / h) * f[1] + (-0.5 / h) * f[2]
                o[-1] = (0.5 / h) * f[-3] + (-2.0 / h) * f[-2] + (1.5 / h) * f[-1]
            else:
                _, (ia, ib, ic), first, last = coef
                o[1:-1] = ia * f[:-2] + ib * f[1:-1] + ic * f[2:]
                o[0] = first[0] * f[0] + first[1] * f[1] + first[2] * f[2]
                o[-1] = last[0] * f[-3] + last[1] * f[-2] + last[2] * f[-1]
        return out


def _coefficients(t: np.ndarray):
    """The weights ``numpy.gradient`` gives the samples on the times ``t`` (its formulas, in its order)."""
    dx = np.diff(t)
    if (dx == dx[0]).all():
        return ("uniform", dx[0])
    dx1, dx2 = dx[0:-1], dx[1:]
    interior = (-(dx2) / (dx1 * (dx1 + dx2)), (dx2 - dx1) / (dx1 * dx2), dx1 / (dx2 * (dx1 + dx2)))
    d1, d2 = dx[0], dx[1]
    first = (-(2.0 * d1 + d2) / (d1 * (d1 + d2)), (d1 + d2) / (d1 * d2), -d1 / (d2 * (d1 + d2)))
    d1, d2 = dx[-2], dx[-1]
    last = (d2 / (d1 * (d1 + d2)), -(d2 + d1) / (d1 * d2), (2.0 * d2 + d1) / (d2 * (d1 + d2)))
    return ("spaced", interior, first, last)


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
    fitted : float
        ``relative`` with the equation's coefficients fitted to these
        samples instead (:func:`equation_regressors`: least squares, with
        an intercept, on every :data:`FIT_STRIDE`-th sample) [-]: about
        the least any parameters could leave; near ``relative`` where
        other parameters would fit no better (the residual is the
        sensors', not the parameters'); ``nan`` where not computed.
    """

    equation: str
    rms: float
    offset: float
    relative: float
    samples: int
    fitted: float = math.nan

    @property
    def unit(self) -> str:
        """The residual's unit."""
        return RESIDUAL_UNITS[self.equation]

    def to_dict(self) -> dict:
        """JSON-ready form."""
        return {"equation": self.equation, "rms": self.rms, "offset": self.offset, "relative": self.relative,
                "unit": self.unit, "samples": self.samples,
                "fitted_relative": self.fitted if math.isfinite(self.fitted) else None}  # fmt: skip


def residual_terms(log: Log, params: Params, *, window_s: float = DEFAULT_DERIV_WINDOW,
                   polyorder: int = DEFAULT_DERIV_ORDER, step: float | None = None,
                   prepared: Prepared | None = None) -> dict[str, tuple[np.ndarray, np.ndarray]]:  # fmt: skip
    """The two sides of eqs. (13) and (1b) with ``params`` on the log's samples, where it has their channels.

    Each is ``(lhs, rhs)``, shapes (n,), the equation's regressand (what
    ``identify`` fits) and what the plant with ``params`` makes of the other
    terms; their difference is the residual.  The signals pass the filter
    of :func:`prepare` (``step``: the whole log's median step where ``log``
    is one block of it; ``prepared``: the log's filter where the caller has
    it).  The filter is linear: each side is made of the channels each
    filtered once (and kept in ``prepared``, whose free fit,
    :func:`equation_regressors`, and ``T_d_ref`` take the same ones).
    """
    p = params.plant
    prep = prepared if prepared is not None else prepare(log, log.source, window_s=window_s, polyorder=polyorder,
                                                         step=step)  # fmt: skip
    out = {}
    if all(c in log for c in CHANNELS["13"]):
        lhs = prep.d("torsion_bar_torque")
        rhs = p.k_s * (prep.s("wheel_velocity") - prep.s("motor_velocity") / p.r_m)
        out["13"] = (lhs, rhs)
    if all(c in log for c in CHANNELS["1b"]):
        lhs = prep.s("torsion_bar_torque") + p.r_m * prep.s("motor_torque")
        terms = lhs - p.d_m / p.r_m * prep.s("motor_velocity") - p.r_t * prep.s("rack_force")
        if p.F_c > 0:
            terms = terms - p.r_t * p.F_c * smoothed_friction(prep, p.r_m)
        acc = prep.d("motor_velocity") / p.r_m
        out["1b"] = (lhs, lhs - terms + p.J_t * acc)
    return out


def smoothed_friction(prep: Prepared, r_m: float) -> np.ndarray:
    """The filtered shape of the rack's friction, :meth:`Prepared.friction_sign` through the smoother (kept)."""
    key = ("friction", r_m)
    if key not in prep.cache:
        prep.cache[key] = prep.smooth(prep.friction_sign(r_m))
    return prep.cache[key]


def equation_regressors(log: Log, params: Params, *,
                        prepared: Prepared) -> dict[str, tuple[np.ndarray, tuple[np.ndarray, ...]]]:  # fmt: skip
    """Each of eqs. (13) and (1b) as a regression ``y ~ X c``, where the log has its channels.

    ``(y, X)``: ``y`` shape (n,), ``X`` the k columns, each shape (n,).

    With the coefficients ``c`` that ``params`` give, ``y - X c`` is the
    residual of :func:`residual_terms`; fitted freely (with an intercept:
    the sensors' offsets), it is the least that any parameters could leave.
    Every column passes the filter of ``prepared``, as in :func:`residual_terms`.

    - (13): ``y = d(y2)/dt``, ``X = [omega_s, omega_m]``, ``c = [k_s, -k_s / r_m]``;
    - (1b): ``y = y2``, ``X = [T_m, omega_m, F, tanh(omega_t / v_c), d(omega_m)/dt]``,
      ``c = [-r_m, d_m / r_m, r_t, r_t F_c, J_t / r_m]``.
    """
    prep = prepared
    out = {}
    if all(c in log for c in CHANNELS["13"]):
        out["13"] = (prep.d("torsion_bar_torque"), (prep.s("wheel_velocity"), prep.s("motor_velocity")))
    if all(c in log for c in CHANNELS["1b"]):
        out["1b"] = (prep.s("torsion_bar_torque"), (prep.s("motor_torque"), prep.s("motor_velocity"),
                                                    prep.s("rack_force"), smoothed_friction(prep, params.plant.r_m),
                                                    prep.d("motor_velocity")))  # fmt: skip
    return out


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
    prep = prepare(log, log.source, window_s=window_s, polyorder=polyorder)
    terms = residual_terms(log, params, prepared=prep)
    fits = equation_regressors(log, params, prepared=prep)
    a, b, _ = window.indices(len(log))
    return {eq: ResidualSums(eq).add(lhs[a:b], rhs[a:b], fit=fit_rows(fits[eq], a, b)).result()
            for eq, (lhs, rhs) in terms.items()}  # fmt: skip


def fit_rows(fit: tuple[np.ndarray, Sequence[np.ndarray]], lo: int, hi: int, *, first: int = 0):
    """The rows ``lo:hi`` of a regression ``(y, X)`` that the free fit takes: those whose index in the log
    (``first`` + their index here) is a multiple of :data:`FIT_STRIDE`."""
    start = lo + (-(first + lo)) % FIT_STRIDE
    y, columns = fit
    return y[start:hi:FIT_STRIDE], [c[start:hi:FIT_STRIDE] for c in columns]


class ResidualSums:
    """The :class:`EquationResidual` of one equation over samples fed block by block (mergeable moments, and the
    normal equations of its free fit)."""

    def __init__(self, equation: str):
        from ..numerics.stats import Moments

        self.equation = equation
        self.residual = Moments()
        self.lhs = Moments()
        self.gram: np.ndarray | None = None  # [X 1]' [X 1], [X 1]' y, y' y of the free fit
        self.cross: np.ndarray | None = None
        self.yy = 0.0

    def add(self, lhs: np.ndarray, rhs: np.ndarray, *,
            fit: tuple[np.ndarray, Sequence[np.ndarray]] | None = None) -> ResidualSums:  # fmt: skip
        """Add the samples that follow: the equation's two sides, shape (m,), and its regression ``(y, X)``
        (:func:`equation_regressors`: ``X`` its columns, each shape (m,)) where known; returns ``self``."""
        self.residual.add(lhs - rhs)
        self.lhs.add(lhs)
        if fit is not None and fit[0].size:
            y, columns = fit
            z = np.empty((len(columns) + 1, y.size))  # [X 1]', one row per column: one pass of BLAS for its Gram
            for i, c in enumerate(columns):
                z[i] = c
            z[-1] = 1.0
            gram, cross = z @ z.T, z @ y
            self.gram = gram if self.gram is None else self.gram + gram
            self.cross = cross if self.cross is None else self.cross + cross
            self.yy += float(y @ y)
        return self

    def fitted_rms(self) -> float:
        """The RMS residual of the free fit (``nan`` without one)."""
        if self.gram is None or not self.gram[-1, -1] > 0:
            return math.nan
        scale = np.sqrt(np.diag(self.gram))
        scale[scale == 0] = 1.0
        g, c = self.gram / np.outer(scale, scale), self.cross / scale
        try:
            u = np.linalg.lstsq(g, c, rcond=None)[0]
        except np.linalg.LinAlgError:  # sums that overflowed: no fit to report
            return math.nan
        ss = self.yy - 2.0 * float(u @ c) + float(u @ g @ u)
        return math.sqrt(max(ss, 0.0) / self.gram[-1, -1])  # over the rows fitted (the intercept's column sums them)

    def result(self) -> EquationResidual:
        """The residual's RMS about its mean, its mean and its share of the equation's terms (and the free fit's)."""
        r = self.residual
        if r.n == 0:
            nan = math.nan
            return EquationResidual(equation=self.equation, rms=nan, offset=nan, relative=nan, samples=0)
        rms, scale = r.std, self.lhs.std
        return EquationResidual(equation=self.equation, rms=rms, offset=float(r.mean),
                                relative=rms / scale if scale > 0 else math.nan, samples=int(r.n),
                                fitted=self.fitted_rms() / scale if scale > 0 else math.nan)  # fmt: skip
