"""The search of ``epslog tune --search``: the free parameters of a method fitted to logs (:func:`search`).

The bounds of ``tune --bounds`` are measured by
:func:`epslog.references.bounds.estimate_bounds`; :func:`epslog.tune.files.tune_files`
runs either or both on log files.

:func:`search` (``--search``)
    Minimises a validation objective over some free parameters of the
    method (those of its entry in :data:`epslog.observers.methods.METHODS`:
    by default ``L1, L2, alpha, beta, epsilon`` of ``[observer]`` for the
    paper's observers, the process-noise densities ``driver_torque_q,
    rack_force_q`` of ``[kalman]`` for the Kalman methods, which start from
    the values they derive from the logs), the mean over logs of
    ``nrmse(rack_force) + nrmse(driver_torque)`` against the references of
    ``epslog validate`` (a log without a rack force sensor counts its driver
    torque only), by the evolution strategy of :func:`epslog.numerics.fit.evolution_strategy`
    with ``population`` candidates a round, ``jobs`` of them evaluated at
    once: the draws, and so the result, depend on the seed and the
    population, never on the number of jobs (the time limit aside).  After
    :func:`estimate_bounds`, ``L1`` and ``L2`` are kept at or above the
    *measured* bounds (candidates below them are clipped), since the
    observers' convergence assumes the bounds hold; ``below_bounds`` lifts
    that floor.  The starting
    point is evaluated first and kept unless a candidate beats it, so the
    result is never worse than the start on the tuning data.  To keep the result from being fitted to noise, it is
    scored on held-out data that the search never sees: by default every
    k-th block of 2 s of each log's evaluation window, ``k = round(1 /
    holdout)`` (a third of the samples for ``holdout = 0.3``), so that the
    held-out part has the same kinds of manoeuvre as the rest; or whole
    held-out logs.  The observers run over the whole log either way (they
    are causal and carry their state across blocks); only the scoring is
    split.
"""

from __future__ import annotations

import functools
import math
import time as _time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import EpslogError, OptionError
from ..log import Log
from ..observers.methods import DEFAULT_METHOD, get_method
from ..params import Params
from .settings import SearchSettings

#: What the search's workers import before their first candidate (the last one loads the kernels).
WORKER_PRELOAD = ("numpy", "epslog.tune.run", "epslog.observers.preload")
#: Length of the blocks of which one in ``round(1 / holdout)`` is held out [s].
HOLDOUT_BLOCK_S = 2.0


@dataclass(frozen=True, kw_only=True)
class _Case:
    """One log prepared for evaluation: its references and the two windows."""

    name: str
    log: Log
    references: dict[str, np.ndarray]
    tune: np.ndarray  # boolean mask of the tuning window
    holdout: np.ndarray | None  # boolean mask of the held-out window, if any


def objective_terms(estimates, references: dict[str, np.ndarray], mask: np.ndarray) -> dict[str, float]:
    """NRMSE of rack force and driver torque over ``mask`` (those with a reference)."""
    from ..metrics import nrmse

    est = {"rack_force": estimates.rack_force, "driver_torque": estimates.driver_torque}
    out = {}
    for q, ref in references.items():
        e = est[q][mask]
        if not np.all(np.isfinite(e)):
            out[q] = math.inf
            continue
        out[q] = nrmse(e, ref[mask])
    return out


def _score(terms: list[dict[str, float]]) -> float:
    total = [sum(t.values()) for t in terms]
    value = float(np.mean(total)) if total else math.nan
    return value if math.isfinite(value) else math.inf


@dataclass(frozen=True, kw_only=True)
class TuneResult:
    """What :func:`search` found.

    Attributes
    ----------
    start, best : dict of str to float
        The free parameters (keys of ``table``) at the start and at the best point.
    objective_start, objective_best : float
        The objective on the tuning data [-].
    holdout_start, holdout_best : float or None
        The objective on the held-out data (``None`` without held-out data).
    evaluations : int
        Objective evaluations made (each runs the observers over every log).
    seconds : float
        Wall time of the search [s].
    stopped_by : str
        ``budget``, ``time`` or ``converged``.
    params : Params
        The parameter set at the best point.
    history : list of (dict, float)
        Every evaluated point and its objective, in order.
    lower : dict of str to float
        The floor the search kept the keys above (empty without one).
    population : int
        Candidates per round.
    """

    start: dict[str, float]
    best: dict[str, float]
    objective_start: float
    objective_best: float
    holdout_start: float | None
    holdout_best: float | None
    evaluations: int
    seconds: float
    stopped_by: str
    params: Params
    method: str
    holdout: str
    table: str = "observer"
    history: list = field(default_factory=list, repr=False)
    lower: dict = field(default_factory=dict)
    population: int = 1


def prepare_cases(
    logs: Sequence[Log], params: Params, *, skip: float, holdout: float, whole: bool = False
) -> list[_Case]:
    """References and windows of each log; ``whole`` keeps the whole window for tuning."""
    from ..references import build_references

    cases = []
    for log in logs:
        refs = build_references(log, params)
        wanted = {q: refs.references[q].values for q in ("rack_force", "driver_torque") if q in refs.references}
        t = log.time
        usable = t >= t[0] + skip
        if np.count_nonzero(usable) < 10:
            raise EpslogError(f"{log.source}: skipping {skip:g} s leaves too few samples to tune on")
        if whole or holdout <= 0:
            cases.append(_Case(name=log.source, log=log, references=wanted, tune=usable, holdout=None))
            continue
        period = max(2, round(1.0 / holdout))
        block = np.floor((t - t[usable][0]) / HOLDOUT_BLOCK_S).astype(np.int64)
        held = usable & (block % period == period - 1)
        if not held.any() or not (usable & ~held).any():
            raise EpslogError(
                f"{log.source}: too short to hold out one {HOLDOUT_BLOCK_S:g} s block in {period}; "
                "give --holdout-log files or --holdout 0"
            )
        cases.append(_Case(name=log.source, log=log, references=wanted, tune=usable & ~held, holdout=held))
    return cases


# Worker state, set once per process by the pool initializer (never in the parent): the logs
# go to each worker once, not with every candidate.
_WORKER: dict = {}


def _load_kernels(method: str) -> None:
    from ..observers.run import load_kernels

    load_kernels(method)


def _init_worker(cases, holdout_cases, params, method):
    _WORKER.update(cases=cases, holdout_cases=holdout_cases, params=params, method=method)


def _evaluate(point: dict[str, float]) -> tuple[float, float | None]:
    return evaluate(point, _WORKER["cases"], _WORKER["holdout_cases"], _WORKER["params"], _WORKER["method"])


def evaluate(point, cases, holdout_cases, params, method) -> tuple[float, float | None]:
    """The objective at ``point`` (values of the method's tuning table) on the tuning windows and held-out data."""
    from ..observers.run import estimate

    p = get_method(method).with_values(params, point)
    tune_terms, hold_terms = [], []
    for case in cases:
        est = estimate(case.log, p, method=method)
        tune_terms.append(objective_terms(est, case.references, case.tune))
        if case.holdout is not None:
            hold_terms.append(objective_terms(est, case.references, case.holdout))
    for case in holdout_cases:
        est = estimate(case.log, p, method=method)
        hold_terms.append(objective_terms(est, case.references, case.tune))
    return _score(tune_terms), (_score(hold_terms) if hold_terms else None)


def search(
    logs: Sequence[Log],
    params: Params,
    *,
    method: str = DEFAULT_METHOD,
    settings: SearchSettings | None = None,
    holdout_logs: Sequence[Log] = (),
    rng: np.random.Generator,
    lower: Mapping[str, float] | None = None,
    progress: Callable[[int, float], None] | None = None,
) -> TuneResult:
    """Search the free parameters of ``method`` that minimise the objective (module docstring).

    Parameters
    ----------
    logs : sequence of Log
        The logs to tune on.
    params : Params
        The starting point (and the fixed parameters).
    method : str
        The estimator to tune (:data:`epslog.observers.methods.METHODS`);
        its entry says which keys may be varied and where they start.
    settings : SearchSettings, optional
        The keys to vary, budget, time limit, held-out share, population,
        workers (the defaults if not given).
    holdout_logs : sequence of Log
        Whole logs held out from the search (instead of blocks of each log).
    rng : numpy.random.Generator
        Source of the perturbations.
    lower : mapping of str to float, optional
        Lower bounds of keys of the method's table (those not varied are
        ignored): no candidate goes below them.
    progress : callable, optional
        Called as ``progress(evaluations, best_objective)`` after each round.

    Raises
    ------
    OptionError
        A key the method cannot vary, a method with nothing to vary, or a
        starting value below its lower bound.
    EpslogError
        No log, or logs too short for the held-out blocks.
    """
    settings = settings if settings is not None else SearchSettings()
    entry = get_method(method)
    keys = settings.keys_for(method)
    if not logs:
        raise EpslogError("no log to tune on")
    t_start = _time.perf_counter()
    holdout = 0.0 if holdout_logs else settings.holdout
    cases = prepare_cases(logs, params, skip=settings.skip, holdout=holdout, whole=bool(holdout_logs))
    hold_cases = prepare_cases(holdout_logs, params, skip=settings.skip, holdout=0.0, whole=True) if holdout_logs else []
    start = entry.starting_point(logs, params, keys)
    bad = [k for k, v in start.items() if not (v > 0 and math.isfinite(v))]
    if bad:
        raise OptionError(f"cannot tune '{bad[0]}': its starting value {start[bad[0]]!r} is not a positive number")
    floor = {k: float(v) for k, v in (lower or {}).items() if k in start}
    below = [k for k, v in floor.items() if not start[k] >= v]
    if below:
        raise OptionError(f"cannot tune '{below[0]}': its starting value {start[below[0]]:.6g} is below its "
                          f"floor {floor[below[0]]:.6g}")  # fmt: skip
    found = _run_search(start, cases, hold_cases, params, method=method, settings=settings, rng=rng, lower=floor,
                        deadline=None if settings.time_limit is None else t_start + settings.time_limit,
                        progress=progress)  # fmt: skip
    how = (f"{len(holdout_logs)} held-out log(s)" if holdout_logs
           else (f"one {HOLDOUT_BLOCK_S:g} s block in {max(2, round(1 / holdout))} of each log"
                 if holdout > 0 else "none"))  # fmt: skip
    tuned = replace(entry.with_values(params, found.best), source=f"{params.source}, tuned by epslog tune --search")
    return TuneResult(
        start=start, best=found.best, objective_start=found.value_start, objective_best=found.value_best,
        holdout_start=found.extra_start, holdout_best=found.extra_best, evaluations=found.evaluations,
        seconds=_time.perf_counter() - t_start, stopped_by=found.stopped_by, params=tuned, method=method,
        holdout=how, table=entry.tune_table, history=found.history, lower=floor, population=settings.population,
    )  # fmt: skip


def _run_search(start, cases, hold_cases, params, *, method, settings: SearchSettings, rng, lower, deadline,
                progress):  # fmt: skip
    """The evolution strategy over ``start``, its candidates evaluated here or in a pool of workers.

    The pool's size only decides how many of a round's candidates run at
    once: they are drawn in this process and scored in order.
    """
    import contextlib

    from ..numerics.fit import evolution_strategy
    from ..runtime.workers import started_pool, starting  # forked from here where that is safe, as batch's workers

    jobs = min(settings.jobs, settings.population)  # more workers than candidates a round would idle
    # an interrupt kills and reaps the workers at once rather than waiting for the round
    pooled = started_pool(jobs, initializer=_init_worker, initargs=(cases, hold_cases, params, method),
                          preload=WORKER_PRELOAD, warm=functools.partial(_load_kernels, method))
    with pooled if jobs > 1 else contextlib.nullcontext() as pool:

        def run(points):
            if pool is None:
                return [evaluate(p, cases, hold_cases, params, method) for p in points]
            with starting():
                results = pool.map(_evaluate, points)
            return list(results)

        return evolution_strategy(run, start, rng=rng, budget=settings.budget, population=settings.population,
                                  sigma=settings.sigma, lower=lower, deadline=deadline, progress=progress)  # fmt: skip
