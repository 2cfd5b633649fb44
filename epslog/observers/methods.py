"""The estimators epslog runs, declared once: one :class:`Method` entry per method.

Everything that depends on the method reads its entry here (see
:class:`Method`): no module outside :mod:`epslog.observers` names a method.
A new estimator is its module (a runner over whole arrays, a stream opener
for blocks) and one entry in :data:`METHODS`.

This module imports nothing but the standard library, so that the command
line can build its options from it without loading numpy (``epslog --help``
stays fast); an entry names its functions as ``"module:function"`` strings,
imported when the method first runs.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any

#: The outputs an estimator can have (fields of :class:`epslog.observers.Estimates`).
OUTPUTS = ("driver_torque", "shaft_velocity", "rack_force", "kappa5")


@dataclass(frozen=True, kw_only=True)
class Method:
    """One estimator and everything the rest of epslog needs to know of it.

    Attributes
    ----------
    name : str
        What ``--method`` takes.
    summary : str
        One line for help texts and reports.
    causal : bool
        Whether each estimate uses only the samples up to its own, as an ECU
        must (``False`` for a smoother, which sees the future).
    outputs : tuple of str
        The estimates it computes, from :data:`OUTPUTS`; the others are
        written as NaN so that every method writes the same table.
    reads : tuple of str
        The parameter-file tables it reads (``plant``, ``observer``, ``kalman``).
    tune_table : str
        The table whose keys ``tune --search`` varies.
    tunable : tuple of str
        The keys of ``tune_table`` that ``tune --search`` may vary (positive
        numbers, searched in log space).
    default_vary : tuple of str
        Those varied when ``--vary`` is not given.
    runner : str
        ``"module:function"`` that runs it over a whole log:
        ``function(time, y1, y2, tm, params, *, method, restarts, source, recorded, **options)``
        returning :class:`~epslog.observers.estimates.Estimates` (``recorded``:
        the inputs' own samples, :attr:`Log.recorded <epslog.log.Log.recorded>`;
        a runner whose method does not take them gets them held on ``time``
        instead, and an empty mapping).
    stream : str
        ``"module:function"`` that opens it on a log fed block by block,
        carrying its state across blocks:
        ``function(params, access, *, method, **options)`` returning an
        :class:`~epslog.observers.streams.EstimatorStream`, or raising
        :class:`~epslog.observers.streams.NotStreamable` where it cannot run
        on that log in blocks (see :mod:`epslog.observers.streams`).
    loader : str
        ``"module:function"`` that loads its compiled loops into this
        process (``function(**options)``).
    tune_start : str
        ``"module:function"`` giving the search's starting values of the
        keys varied: ``function(logs, params, keys)`` -> dict.
    fork_preload : bool
        Whether the batch's fork server loads it before forking workers
        (cheap: the loops built at install, no numba import).
    own_clocks : bool
        Whether it takes each input sample at its own instant where the
        inputs came on clocks of their own (:attr:`Log.recorded
        <epslog.log.Log.recorded>`); the others run on the log's time base
        with those inputs held between their samples
        (:mod:`epslog.observers.clocks`).
    options : tuple of (str, object)
        Keyword arguments passed to ``runner``, ``stream`` and
        ``loader``: what tells methods that share a runner apart.

    Everything that depends on the method reads these: the command line's
    ``--method`` choices, the dispatch of :func:`epslog.observers.run.run_observers`
    and of the streams that ``validate`` and ``estimate -o`` feed block by
    block, which methods ``validate --method all`` marks as causal, whether
    a recording gets a panel for the adaptive gain, what the batch's fork
    server loads, and what ``tune --search`` may vary.
    """

    name: str
    summary: str
    causal: bool
    outputs: tuple[str, ...]
    reads: tuple[str, ...]
    tune_table: str
    tunable: tuple[str, ...]
    default_vary: tuple[str, ...]
    runner: str
    stream: str
    loader: str
    tune_start: str
    fork_preload: bool = False
    own_clocks: bool = False
    options: tuple[tuple[str, Any], ...] = field(default=())

    @property
    def has_adaptive_gain(self) -> bool:
        """Whether it computes the adaptive gain k5 of observer C."""
        return "kappa5" in self.outputs


    def run(self, time, wheel_velocity, torsion_bar_torque, motor_torque, params, *, restarts=(), source="<memory>",
            recorded=None):  # fmt: skip
        """Run it over sampled signals (see :func:`epslog.observers.run_observers`).

        ``recorded``: the inputs' own samples where they came on clocks of
        their own; a method that does not take them (:attr:`own_clocks`)
        runs on ``time`` with them held between their samples.
        """
        signals = (wheel_velocity, torsion_bar_torque, motor_torque)
        if recorded and not self.own_clocks:
            from .clocks import held_inputs

            signals, recorded = held_inputs(time, *signals, recorded), {}
        return _resolve(self.runner)(time, *signals, params, method=self.name, restarts=restarts, source=source,
                                     recorded=dict(recorded or {}), **dict(self.options))  # fmt: skip

    def open_stream(self, params, access):
        """Open it on a log fed block by block (:class:`~epslog.observers.streams.BlockAccess`).

        Returns an :class:`~epslog.observers.streams.EstimatorStream` whose
        rack force has the rack friction taken out, as :func:`run` does.

        Raises
        ------
        epslog.observers.streams.NotStreamable
            The method cannot run on this log block by block.
        """
        from .streams import FrictionFree

        inner = _resolve(self.stream)(params, access, method=self.name, **dict(self.options))
        return FrictionFree(inner, params) if params.plant.F_c > 0 else inner

    def load(self) -> None:
        """Load its compiled loops into this process (what its first run would do)."""
        _resolve(self.loader)(**dict(self.options))

    def starting_point(self, logs, params, keys) -> dict[str, float]:
        """The values of ``keys`` (of :attr:`tune_table`) that ``tune --search`` starts from on ``logs``."""
        return _resolve(self.tune_start)(logs, params, tuple(keys))

    def with_values(self, params, values: Mapping[str, float]):
        """A copy of ``params`` with ``values`` set in :attr:`tune_table`."""
        from dataclasses import replace

        table = getattr(params, self.tune_table)
        return replace(params, **{self.tune_table: replace(table, **dict(values))})


def _resolve(target: str) -> Callable:
    module, _, name = target.partition(":")
    return getattr(importlib.import_module(module), name)


_OBSERVER_KEYS = ("L1", "L2", "alpha", "beta", "gamma", "delta", "epsilon")
_KALMAN_KEYS = ("wheel_velocity_noise", "torque_noise", "motor_torque_noise", "driver_torque_q", "rack_force_q")
_SLIDING_MODE = dict(
    outputs=OUTPUTS,
    reads=("plant", "observer"),
    tune_table="observer",
    tunable=_OBSERVER_KEYS,
    default_vary=("L1", "L2", "alpha", "beta", "epsilon"),
    runner="epslog.observers.run:run_sliding_mode",
    stream="epslog.observers.streams:open_sliding_mode",
    loader="epslog.observers.run:load_sliding_mode",
    tune_start="epslog.observers.run:observer_start",
    fork_preload=True,
)
_KALMAN = dict(
    outputs=("driver_torque", "shaft_velocity", "rack_force"),
    reads=("plant", "kalman"),
    tune_table="kalman",
    tunable=_KALMAN_KEYS,
    default_vary=("driver_torque_q", "rack_force_q"),
    own_clocks=True,
    runner="epslog.observers.kalman_events:run_kalman_method",
    stream="epslog.observers.streams:open_kalman",
    loader="epslog.observers.run:load_kalman",
    tune_start="epslog.observers.run:kalman_start",
)

#: Every method, by name, best first among the paper's observers (``implicit``
#: is the default: it is the more accurate on the simulated scenarios, see the
#: README's accuracy table), then the Kalman filter and the RTS smoother
#: (:mod:`epslog.observers.kalman`).
METHODS: dict[str, Method] = {
    "implicit": Method(
        name="implicit",
        summary="the paper's observers, implicit (backward-Euler) super-twisting steps: no chattering",
        causal=True, options=(("kernel", "implicit"),), **_SLIDING_MODE,
    ),
    "euler": Method(
        name="euler",
        summary="the paper's observers, forward Euler as the paper ran them",
        causal=True, options=(("kernel", "euler"),), **_SLIDING_MODE,
    ),
    "kalman": Method(
        name="kalman",
        summary="Kalman filter on the plant (3), T_d and F as integrated random walks (causal)",
        causal=True, options=(("smoother", False),), **_KALMAN,
    ),
    "smoother": Method(
        name="smoother",
        summary="Rauch-Tung-Striebel smoother over the whole log (offline only: it sees the future)",
        causal=False, options=(("smoother", True),), **_KALMAN,
    ),
}  # fmt: skip
DEFAULT_METHOD = "implicit"


def get_method(name: str | Method) -> Method:
    """The entry of method ``name``.

    Raises
    ------
    epslog.errors.EpslogError
        No such method (the message lists the known ones).
    """
    if isinstance(name, Method):
        return name
    method = METHODS.get(name)
    if method is None:
        from ..errors import EpslogError, did_you_mean

        raise EpslogError(f"unknown method '{name}'{did_you_mean(str(name), METHODS)} "
                          f"(choose from {', '.join(METHODS)})")  # fmt: skip
    return method
