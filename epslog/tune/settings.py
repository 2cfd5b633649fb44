"""How ``epslog tune --search`` searches: one frozen :class:`SearchSettings`.

Standard library only: the command line makes it before it loads numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..errors import OptionError, did_you_mean
from ..metrics.names import DEFAULT_SKIP
from ..observers.methods import get_method
from ..runtime.limits import MAX_JOBS, MAX_POPULATION, MIN_HOLDOUT


@dataclass(frozen=True, kw_only=True)
class SearchSettings:
    """How ``tune --search`` searches (:func:`epslog.tune.run.search`).

    Attributes
    ----------
    vary : tuple of str or None
        Keys of the method's tuning table to vary (:attr:`Method.tunable`);
        ``None`` for the method's default (:attr:`Method.default_vary`).
    budget : int
        Most objective evaluations, the start included.
    time_limit : float or None
        Stop starting new rounds after this many seconds.
    holdout : float
        Share of each log's evaluation window held out, in [0, 0.5] (every
        k-th block of 2 s, k = round(1/holdout)); ignored with held-out logs.
    skip : float
        Start-up transient left out of every window [s].
    population : int
        Candidates per round of the evolution strategy (lambda): with
        ``seed``, what decides the result.
    jobs : int
        How many of a round's candidates are evaluated at once (processes);
        it changes the wall time, never the result.
    seed : int
        Seed of the ``numpy.random.Generator`` behind the perturbations.
    sigma : float
        Initial step, a standard deviation of the log of each parameter.
    below_bounds : bool
        After ``tune --bounds``, let ``L1`` and ``L2`` go below the measured
        bounds (by default they are kept at or above them).
    force : bool
        Write the tuned values even where they do worse on the held-out data
        than the start (by default such values, fitted to the tuning data
        only, are not written).
    """

    vary: tuple[str, ...] | None = None
    budget: int = 64
    time_limit: float | None = None
    holdout: float = 0.3
    skip: float = DEFAULT_SKIP
    population: int = 4
    jobs: int = 1
    seed: int = 0
    sigma: float = 0.5
    below_bounds: bool = False
    force: bool = False

    def __post_init__(self) -> None:
        if self.vary is not None:
            object.__setattr__(self, "vary", tuple(self.vary))
            if not self.vary:
                raise OptionError("nothing to tune: --vary is empty")
        if not (isinstance(self.budget, int) and self.budget >= 1):
            raise OptionError(f"the budget must be at least 1 evaluation, got {self.budget}")
        if not (self.holdout == 0 or MIN_HOLDOUT <= self.holdout <= 0.5):
            raise OptionError(f"the held-out share must be 0 or between {MIN_HOLDOUT:g} and 0.5, got {self.holdout}")
        if self.time_limit is not None and not self.time_limit > 0:
            raise OptionError(f"the time limit must be positive, got {self.time_limit}")
        if not (isinstance(self.jobs, int) and 1 <= self.jobs <= MAX_JOBS):
            raise OptionError(f"jobs must be from 1 to {MAX_JOBS}, got {self.jobs}")
        if not (isinstance(self.population, int) and 1 <= self.population <= MAX_POPULATION):
            raise OptionError(f"the population must be from 1 to {MAX_POPULATION} candidates a round, "
                              f"got {self.population}")  # fmt: skip
        if not (isinstance(self.seed, int) and self.seed >= 0):
            raise OptionError(f"the seed must be a whole number of at least 0, got {self.seed}")
        if not (math.isfinite(self.skip) and self.skip >= 0):
            raise OptionError(f"skip must be a non-negative number of seconds, got {self.skip}")
        if not self.sigma > 0:
            raise OptionError(f"the initial step must be positive, got {self.sigma}")

    def keys_for(self, method: str) -> tuple[str, ...]:
        """The keys varied for ``method``: ``vary``, checked against what it may vary, or its default.

        Raises
        ------
        OptionError
            A key the method does not read, or a method with nothing to vary.
        """
        entry = get_method(method)
        if not entry.tunable:
            raise OptionError(f"method '{entry.name}' has no parameter that tune --search can vary")
        keys = self.vary if self.vary is not None else entry.default_vary
        for k in keys:
            if k not in entry.tunable:
                raise OptionError(
                    f"cannot tune '{k}'{did_you_mean(k, entry.tunable)} (method '{entry.name}' varies keys of "
                    f"[{entry.tune_table}]: {', '.join(entry.tunable)})"
                )
        return tuple(keys)
