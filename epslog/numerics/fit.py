"""Fitters that the estimation, identification and tuning code share.

:func:`linear_least_squares`
    Coefficients of a model linear in its parameters, with their standard
    errors, for the identification of plant parameters from the equations of
    :mod:`epslog.model` (each is linear in its parameters once multiplied out).

Two derivative-free minimisers, each a plain loop over a user's objective:

:func:`nelder_mead`
    The simplex method, for the few smooth parameters of a likelihood (the
    Kalman methods' process noise, :mod:`epslog.observers.kalman`).
:func:`evolution_strategy`
    A (1+lambda) evolution strategy in log space, for positive parameters
    whose objective is noisy and not smooth (the observer bounds and
    adaptation constants, :mod:`epslog.tune`): each round perturbs the best
    point found so far multiplicatively, by ``exp(step * N(0, 1))`` per
    coordinate; the step grows by 1.2 after a round that improved (up to
    twice the initial one) and shrinks by 0.7 after one that did not.  The
    start is evaluated first and kept unless a candidate beats it, so the
    result is never worse than the start.  The candidates of a round are
    drawn before any is evaluated, so the draws, and the result, do not
    depend on how many of them run at once.  Optional per-key lower bounds
    clip every candidate, so that no point below them is ever evaluated.

None imports more than numpy; random numbers come from the
``numpy.random.Generator`` the caller passes.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass(frozen=True, kw_only=True, eq=False)
class LinearFit:
    """What :func:`linear_least_squares` found.

    Attributes
    ----------
    coef : ndarray, shape (p,)
        The coefficients, in the units of ``y`` over those of each column.
    stderr : ndarray, shape (p,)
        Their standard errors, from the residual variance (``nan`` with no
        degree of freedom left, or for a rank-deficient problem).
    residual_rms : float
        ``sqrt(mean(r^2))`` of the (weighted) residuals ``r = y - X coef``, in the unit of ``y``.
    dof : int
        Degrees of freedom of the residual, ``n - rank``.
    rank : int
        Rank of ``X`` (after the columns are scaled to unit norm).
    condition : float
        Condition number of ``X`` with its columns scaled to unit norm: how
        well the data separate the parameters (large: nearly collinear).
    names : tuple of str
        The parameters' names, in column order (empty if none were given).
    """

    coef: np.ndarray
    stderr: np.ndarray
    residual_rms: float
    dof: int
    rank: int
    condition: float
    names: tuple[str, ...] = ()

    def as_dict(self) -> dict[str, float]:
        """``{name: coefficient}`` (needs ``names``)."""
        if len(self.names) != self.coef.size:
            raise ValueError("the fit has no parameter names")
        return {k: float(v) for k, v in zip(self.names, self.coef)}


def linear_least_squares(
    X: np.ndarray,
    y: np.ndarray,
    *,
    weights: np.ndarray | None = None,
    names: Sequence[str] = (),
    rcond: float = 1e-12,
) -> LinearFit:
    """Minimise ``sum(w (y - X coef)^2)`` over ``coef``.

    The columns are scaled to unit norm before the solve (by SVD), so that
    parameters of very different sizes (an inertia of 0.04 kg m^2 beside a
    damping of 0.7 Nm s/rad) are solved as accurately as the data allow, and
    the condition number says how well they are separated.

    Parameters
    ----------
    X : ndarray, shape (n, p)
        Regressors, one column per parameter.
    y : ndarray, shape (n,)
        Observations.
    weights : ndarray, shape (n,), optional
        Non-negative weight of each observation (for example the inverse of
        its variance); all 1 by default.
    names : sequence of str
        The parameters' names, ``p`` of them, or none.
    rcond : float
        Singular values below ``rcond`` times the largest count as zero.

    Returns
    -------
    LinearFit

    Raises
    ------
    ValueError
        Shapes that do not match, a non-finite value, a negative weight, or
        fewer observations than parameters.
    """
    X = np.asarray(X, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    if X.ndim != 2 or y.shape != (X.shape[0],):
        raise ValueError(f"X must have shape (n, p) and y shape (n,), got {X.shape} and {y.shape}")
    n, p = X.shape
    if names and len(names) != p:
        raise ValueError(f"{len(names)} names for {p} parameters")
    if n < p:
        raise ValueError(f"{n} observations cannot determine {p} parameters")
    if not (np.all(np.isfinite(X)) and np.all(np.isfinite(y))):
        raise ValueError("X and y must be finite")
    if weights is not None:
        w = np.asarray(weights, dtype=np.float64)
        if w.shape != (n,) or not np.all(np.isfinite(w)) or np.any(w < 0):
            raise ValueError("the weights must be n finite non-negative numbers")
        sw = np.sqrt(w)
        X, y = X * sw[:, None], y * sw
    norms = np.linalg.norm(X, axis=0)
    norms[norms == 0] = 1.0
    u, sv, vt = np.linalg.svd(X / norms, full_matrices=False)
    keep = sv > rcond * sv[0] if sv.size and sv[0] > 0 else np.zeros(sv.shape, dtype=bool)
    rank = int(np.count_nonzero(keep))
    inv = np.where(keep, 1.0 / np.where(keep, sv, 1.0), 0.0)
    coef = (vt.T @ (inv * (u.T @ y))) / norms
    resid = y - X @ coef
    dof = n - rank
    if dof > 0 and rank == p:
        sigma2 = float(resid @ resid) / dof
        stderr = np.sqrt(sigma2 * np.sum((vt.T * inv) ** 2, axis=1)) / norms
    else:
        stderr = np.full(p, np.nan)
    condition = float(sv[0] / sv[-1]) if rank == p and p else math.inf
    rms = float(np.sqrt(np.mean(resid * resid))) if n else 0.0
    return LinearFit(coef=coef, stderr=stderr, residual_rms=rms, dof=dof, rank=rank, condition=condition,
                     names=tuple(names))  # fmt: skip


def nelder_mead(
    fun, x0: np.ndarray, *, step: float, xatol: float, fatol: float, maxfev: int
) -> tuple[np.ndarray, float]:
    """Minimise ``fun`` from ``x0`` by the Nelder-Mead simplex method (standard coefficients 1, 2, 1/2, 1/2).

    Stops when the simplex is smaller than ``xatol`` in every coordinate and
    its values differ by less than ``fatol``, or after ``maxfev``
    evaluations.  Returns the best point and its value.
    """
    n = len(x0)
    pts = [np.asarray(x0, dtype=float)] + [np.asarray(x0, dtype=float) + step * np.eye(n)[i] for i in range(n)]
    vals = [fun(p) for p in pts]
    nfev = len(pts)
    while nfev < maxfev:
        order = np.argsort(vals)
        pts = [pts[i] for i in order]
        vals = [vals[i] for i in order]
        if max(np.max(np.abs(p - pts[0])) for p in pts[1:]) <= xatol and vals[-1] - vals[0] <= fatol:
            break
        centroid = np.mean(pts[:-1], axis=0)
        xr = centroid + (centroid - pts[-1])
        fr = fun(xr)
        nfev += 1
        if fr < vals[0]:
            xe = centroid + 2.0 * (centroid - pts[-1])
            fe = fun(xe)
            nfev += 1
            pts[-1], vals[-1] = (xe, fe) if fe < fr else (xr, fr)
        elif fr < vals[-2]:
            pts[-1], vals[-1] = xr, fr
        else:
            xc = centroid + 0.5 * ((xr if fr < vals[-1] else pts[-1]) - centroid)
            fc = fun(xc)
            nfev += 1
            if fc < min(fr, vals[-1]):
                pts[-1], vals[-1] = xc, fc
            else:  # shrink towards the best point
                for i in range(1, n + 1):
                    pts[i] = pts[0] + 0.5 * (pts[i] - pts[0])
                    vals[i] = fun(pts[i])
                nfev += n
    best = int(np.argmin(vals))
    return pts[best], float(vals[best])


@dataclass(frozen=True, kw_only=True)
class SearchResult:
    """What :func:`evolution_strategy` found.

    Attributes
    ----------
    start, best : dict of str to float
        The parameters at the start and at the best point.
    value_start, value_best : float
        The objective there.
    extra_start, extra_best : object
        What the objective returned beside the value there (for example a
        score on held-out data).
    evaluations : int
        Objective evaluations made, the start included.
    stopped_by : {'budget', 'time', 'converged'}
        Why the search ended.
    history : list of (dict, float)
        Every point evaluated and its value, in order.
    """

    start: dict[str, float]
    best: dict[str, float]
    value_start: float
    value_best: float
    extra_start: Any
    extra_best: Any
    evaluations: int
    stopped_by: str
    history: list = field(default_factory=list, repr=False)


def _check_lower(start: dict[str, float], lower: Mapping[str, float] | None) -> dict[str, float]:
    floor = dict(lower or {})
    for k, v in floor.items():
        if k not in start:
            raise ValueError(f"a lower bound of '{k}', which is not a parameter of the start ({', '.join(start)})")
        if not start[k] >= v:
            raise ValueError(f"the start {k} = {start[k]!r} is below its lower bound {v!r}")
    return floor


def evolution_strategy(
    evaluate: Callable[[Sequence[dict[str, float]]], Sequence[tuple[float, Any]]],
    start: Mapping[str, float],
    *,
    rng: np.random.Generator,
    budget: int,
    population: int = 1,
    sigma: float = 0.5,
    min_step: float = 0.01,
    lower: Mapping[str, float] | None = None,
    deadline: float | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> SearchResult:
    """Minimise an objective of positive parameters by a (1+lambda) evolution strategy (module docstring).

    Parameters
    ----------
    evaluate : callable
        ``evaluate(points)`` returns ``(value, extra)`` for each point (a
        dict of the parameters), in order; a batch of points can be
        evaluated in parallel.
    start : mapping of str to float
        The starting point; every value positive.
    rng : numpy.random.Generator
        Source of the perturbations.
    budget : int
        Most evaluations, the start included (at least 1).
    population : int
        Candidates per round (lambda).
    sigma : float
        Initial step, a standard deviation of the log of each parameter.
    min_step : float
        The search has converged when the step falls below this.
    lower : mapping of str to float, optional
        Lower bounds of some keys of ``start``: a candidate below one is
        clipped to it (the start must not be below them).
    deadline : float, optional
        A ``time.perf_counter()`` value after which no new round starts.
    progress : callable, optional
        Called as ``progress(evaluations, best_value)`` after each round.

    Raises
    ------
    ValueError
        A budget below 1, a lower bound of a key not in ``start``, or a
        start below its lower bound.
    """
    if budget < 1:
        raise ValueError(f"the budget must be at least 1 evaluation, got {budget}")
    start = dict(start)
    floor = _check_lower(start, lower)
    ((f0, x0),) = evaluate([start])
    history: list = [(dict(start), f0)]
    best, f_best, x_best = dict(start), f0, x0
    evaluations, step, stopped_by = 1, sigma, "budget"
    lam = max(1, population)
    while evaluations < budget:
        if deadline is not None and time.perf_counter() >= deadline:
            stopped_by = "time"
            break
        if step < min_step:
            stopped_by = "converged"
            break
        n = min(lam, budget - evaluations)
        points = [{k: max(v * math.exp(step * rng.standard_normal()), floor.get(k, 0.0)) for k, v in best.items()}
                  for _ in range(n)]  # fmt: skip
        results = evaluate(points)
        evaluations += n
        improved = False
        for point, (f, x) in zip(points, results):
            history.append((point, f))
            if f < f_best:
                best, f_best, x_best, improved = point, f, x, True
        step = min(step * 1.2, 2.0 * sigma) if improved else step * 0.7
        if progress is not None:
            progress(evaluations, f_best)
    return SearchResult(start=start, best=best, value_start=f0, value_best=f_best, extra_start=x0, extra_best=x_best,
                        evaluations=evaluations, stopped_by=stopped_by, history=history)  # fmt: skip
