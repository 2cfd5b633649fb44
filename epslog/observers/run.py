"""Run observers A, B and C (or the Kalman filter or smoother) over a log: the estimate step."""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING

import numpy as np

from ..log import Log
from ..params import Params
from .gains import Gains, observer_gains
from .methods import DEFAULT_METHOD, get_method

if TYPE_CHECKING:
    from .kalman import KalmanNoise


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
        The adaptive gain ``k5`` of observer C; all NaN for the Kalman
        methods, which have none (the column is kept so that every method
        writes the same table).
    method : str
        The method used (a key of :data:`epslog.observers.methods.METHODS`).
    gains : Gains or None
        The observer gains used; ``None`` for the Kalman methods.
    noise : KalmanNoise or None
        The noise levels the Kalman methods used (and which of them were
        derived from the log); ``None`` for the observers.
    """

    time: np.ndarray
    driver_torque: np.ndarray
    shaft_velocity: np.ndarray
    rack_force: np.ndarray
    kappa5: np.ndarray
    method: str
    gains: Gains | None
    noise: KalmanNoise | None = None

    #: Column names of the estimate output table, in order.
    COLUMNS = ("time", "driver_torque_est", "shaft_velocity_est", "rack_force_est", "kappa5")
    #: SI unit of each output column (kappa5: the adaptive gain k5 of (23a), the unit of delta).
    UNITS = {"time": "s", "driver_torque_est": "Nm", "shaft_velocity_est": "rad/s", "rack_force_est": "N",
             "kappa5": "rad^(1/2)/s^(3/2)"}  # fmt: skip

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
    source: str = "<memory>",
) -> Estimates:
    """Run the three observers (or a Kalman method) over sampled signals.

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
        Plant parameters, observer bounds and the ``[kalman]`` noise levels.
    method : str
        A method of :data:`epslog.observers.methods.METHODS`: a
        discretization of the super-twisting terms (``implicit``, ``euler``),
        or the Kalman filter (``kalman``, causal) or RTS smoother
        (``smoother``, offline) of :mod:`epslog.observers.kalman`.
    restarts : sequence of int
        Sample indices at which the observers restart from their initial state
        (after a gap in the recording), instead of integrating across; the
        Kalman filter restarts from its initial state and covariance there, and
        the smoother does not smooth across.
    source : str
        Name of the log, for error messages of the Kalman methods (which
        derive their noise levels from the signals).

    Returns
    -------
    Estimates
        For the Kalman methods ``kappa5`` is all NaN and ``gains`` is None.
        Where the plant has a rack friction ``F_c``, the rack force is the
        force at the rack (:func:`without_friction`).
    """
    est = get_method(method).run(time, wheel_velocity, torsion_bar_torque, motor_torque, params,
                                 restarts=restarts, source=source)  # fmt: skip
    return without_friction(est, params)


def without_friction(est: Estimates, params: Params) -> Estimates:
    """The estimates with the rack's Coulomb friction taken out of the rack force.

    The estimators' model has no friction: the unknown input they estimate
    is the whole force at the pinion, friction included.  A rack force
    sensor on a tie rod measures the force without it, so with a friction
    ``F_c`` in the parameters the estimate becomes
    ``F - F_c tanh(omega_t / FRICTION_VELOCITY)`` with the estimated shaft
    velocity (:func:`epslog.model.rack_friction`), sample by sample, as an
    ECU could.  Without friction the estimates are returned as they are.
    """
    F_c = params.plant.F_c
    if not F_c > 0:
        return est
    from ..model import rack_friction

    return replace(est, rack_force=est.rack_force - rack_friction(est.shaft_velocity, F_c=F_c))


def run_sliding_mode(time, wheel_velocity, torsion_bar_torque, motor_torque, params, *, method: str, kernel: str,
                     restarts: Sequence[int] = (), source: str = "<memory>") -> Estimates:  # fmt: skip
    """:func:`run_observers` for the paper's observers with the compiled loop ``kernel``."""
    out = np.empty((4, np.shape(time)[0]), dtype=np.float64)
    gains = None
    for block in _observer_blocks(time, wheel_velocity, torsion_bar_torque, motor_torque, params, method=method,
                                  kernel=kernel, restarts=restarts, out=out):  # fmt: skip
        gains = block.gains
    return Estimates(
        time=np.ascontiguousarray(time, dtype=np.float64),
        driver_torque=out[0],
        shaft_velocity=out[1],
        rack_force=out[2],
        kappa5=out[3],
        method=method,
        gains=gains if gains is not None else observer_gains(params),
    )


def iter_sliding_mode(time, wheel_velocity, torsion_bar_torque, motor_torque, params, *, method: str, kernel: str,
                      restarts: Sequence[int] = (), block: int, source: str = "<memory>") -> Iterator[Estimates]:
    """:func:`iter_observers` for the paper's observers: the kernel carries its state across blocks."""
    return _observer_blocks(time, wheel_velocity, torsion_bar_torque, motor_torque, params, method=method,
                            kernel=kernel, restarts=restarts, block=block)  # fmt: skip


def iter_observers(
    time: np.ndarray,
    wheel_velocity: np.ndarray,
    torsion_bar_torque: np.ndarray,
    motor_torque: np.ndarray,
    params: Params,
    *,
    method: str = DEFAULT_METHOD,
    restarts: Sequence[int] = (),
    block: int = 131_072,
    source: str = "<memory>",
) -> Iterator[Estimates]:
    """Run the observers block by block: yields the estimates of consecutive blocks of samples.

    The same estimates as :func:`run_observers`, bit for bit, in pieces of
    at most ``block`` samples (cut at the restarts too), each with its own
    arrays: what a writer needs to write a long log without holding every
    estimate in memory.  The kernels carry their state from one block to the
    next, as an ECU carries it from one sample to the next.  The Kalman
    methods (whose noise levels and smoothing need the whole log) are run in
    one go and yielded in slices.

    Parameters
    ----------
    block : int
        Samples per block (positive).

    See :func:`run_observers` for the others.
    """
    if not block > 0:
        raise ValueError(f"block must be positive, got {block}")
    entry = get_method(method)
    if entry.streams:
        for est in entry.run_blocks(time, wheel_velocity, torsion_bar_torque, motor_torque, params,
                                    restarts=restarts, block=block, source=source):  # fmt: skip
            yield without_friction(est, params)
        return
    est = entry.run(time, wheel_velocity, torsion_bar_torque, motor_torque, params, restarts=restarts, source=source)
    est = without_friction(est, params)
    for a in range(0, est.time.shape[0], block):
        yield _slice(est, a, a + block)


def _slice(est: Estimates, a: int, b: int) -> Estimates:
    return Estimates(time=est.time[a:b], driver_torque=est.driver_torque[a:b], shaft_velocity=est.shaft_velocity[a:b],
                     rack_force=est.rack_force[a:b], kappa5=est.kappa5[a:b], method=est.method, gains=est.gains,
                     noise=est.noise)  # fmt: skip


def _observer_blocks(time, wheel_velocity, torsion_bar_torque, motor_torque, params, *, method, kernel, restarts,
                     block=None, out=None):  # fmt: skip
    """Run the observer loop ``kernel`` over blocks; yields each block's :class:`Estimates`.

    With ``out`` (shape (4, n)), the blocks are views into it and the whole
    log is one block between restarts; else each block has new arrays of at
    most ``block`` samples.
    """
    from .layout import new_state, pack_constants

    loop = _kernel(kernel)
    t = np.ascontiguousarray(time, dtype=np.float64)
    y1 = np.ascontiguousarray(wheel_velocity, dtype=np.float64)
    y2 = np.ascontiguousarray(torsion_bar_torque, dtype=np.float64)
    tm = np.ascontiguousarray(motor_torque, dtype=np.float64)
    n = t.shape[0]
    if not (y1.shape == y2.shape == tm.shape == (n,)):
        raise ValueError("time and the three signals must have the same shape (n,)")
    gains = observer_gains(params)
    c = pack_constants(params, gains)
    state = new_state()
    step = n if block is None else block
    cuts = sorted({int(r) for r in restarts if 0 < int(r) < n})
    edges = [0, *cuts, n]
    for lo, hi in zip(edges[:-1], edges[1:]):
        state[0] = 0.0  # a restart: the observers start again from the quasi-static state
        for a in range(lo, hi, max(step, 1)):
            b = min(a + step, hi)
            o = out[:, a:b] if out is not None else np.empty((4, b - a), dtype=np.float64)
            loop(t[a:b], y1[a:b], y2[a:b], tm[a:b], c, state, o[0], o[1], o[2], o[3])
            yield Estimates(time=t[a:b], driver_torque=o[0], shaft_velocity=o[1], rack_force=o[2], kappa5=o[3],
                            method=method, gains=gains)  # fmt: skip


def run_kalman_method(time, wheel_velocity, torsion_bar_torque, motor_torque, params, *, method: str, smoother: bool,
                      restarts: Sequence[int] = (), source: str = "<memory>") -> Estimates:  # fmt: skip
    """:func:`run_observers` for the Kalman filter or the RTS smoother (:mod:`epslog.observers.kalman`)."""
    from .kalman import run_kalman

    res = run_kalman(time, wheel_velocity, torsion_bar_torque, motor_torque, params,
                     smoother=smoother, restarts=restarts, source=source)  # fmt: skip
    return Estimates(
        time=res.time,
        driver_torque=res.driver_torque,
        shaft_velocity=res.shaft_velocity,
        rack_force=res.rack_force,
        kappa5=np.full(res.time.shape, np.nan),
        method=method,
        gains=None,
        noise=res.noise,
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
    return run_observers(*_signals(log), params, method=method,
                         restarts=log.restarts if restarts is None else restarts, source=log.source)  # fmt: skip


def iter_estimate(
    log: Log,
    params: Params,
    *,
    method: str = DEFAULT_METHOD,
    block: int = 131_072,
) -> Iterator[Estimates]:
    """:func:`iter_observers` over a :class:`~epslog.log.Log`: its estimates block by block, restarting after its gaps."""
    return iter_observers(*_signals(log), params, method=method, restarts=log.restarts, block=block,
                          source=log.source)  # fmt: skip


def _signals(log: Log) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The time and the three measured signals the observers take, from ``log``."""
    log.require("wheel_velocity", "torsion_bar_torque", "motor_torque")
    return log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"]


def _kernel(kernel: str):
    """The compiled loop ``kernel``: the one built at install (:mod:`.aot`), else numba's JIT, loaded."""
    from . import aot

    compiled = aot.load(kernel)
    if compiled is not None:
        return compiled
    from .kernels import KERNELS, warm_up  # numba is imported only here

    if not KERNELS[kernel].signatures:
        warm_up(kernel)  # the first call in this process: load the kernel without numba's BLAS probe
    return KERNELS[kernel]


def kernel_source(method: str = DEFAULT_METHOD) -> str:
    """Where the compiled loop of a sliding-mode ``method`` comes from: ``"ahead-of-time"`` or ``"numba JIT"``."""
    from . import aot

    kernel = dict(get_method(method).options).get("kernel", method)
    return "ahead-of-time" if aot.load(kernel) is not None else "numba JIT"


def load_kernels(method: str = DEFAULT_METHOD) -> None:
    """Load the compiled loops of ``method`` into this process.

    For the paper's observers the ahead-of-time module (a millisecond) or
    numba and its cache (half a second; a compilation the first time): what a
    first estimate would do anyway, done ahead of time by :func:`preload`, by
    the batch's worker initializer and by its fork server.
    """
    get_method(method).load()


def load_sliding_mode(*, kernel: str) -> None:
    """Load the compiled observer loop ``kernel``."""
    _kernel(kernel)


def load_kalman(*, smoother: bool) -> None:
    """Load the Kalman filter's and smoother's compiled loops (both are loaded together)."""
    from .kalman import warm_up

    warm_up()


def observer_start(logs, params: Params, keys) -> dict[str, float]:
    """Where ``tune --search`` starts for the paper's observers: the ``[observer]`` values of ``params``."""
    return {k: float(getattr(params.observer, k)) for k in keys}


def kalman_start(logs, params: Params, keys) -> dict[str, float]:
    """Where ``tune --search`` starts for the Kalman methods: the ``[kalman]`` values of ``params``.

    A noise level that ``params`` leaves to the log is derived from each log
    as the methods derive it (:func:`epslog.observers.kalman.resolve_noise`),
    and the search starts from its median over the logs.
    """
    from .kalman import resolve_noise

    given = {k: getattr(params.kalman, k) for k in keys}
    if all(v is not None for v in given.values()):
        return {k: float(v) for k, v in given.items()}
    derived = [resolve_noise(*_signals(log), params, restarts=log.restarts, source=log.source) for log in logs]
    return {k: float(v) if v is not None else float(np.median([getattr(n, k) for n in derived]))
            for k, v in given.items()}  # fmt: skip


def preload(method: str = DEFAULT_METHOD):
    """Start :func:`load_kernels` of ``method`` in a background thread; returns the thread.

    Where the kernels run on numba's JIT (not built at install), loading
    numba and its cached machine code takes about half a second: started
    before a log is read, it overlaps with the reading.  ``join()`` the
    thread before estimating (the estimate works without it too; this only
    saves time).
    """
    import threading

    thread = threading.Thread(target=load_kernels, args=(method,), name=f"epslog-preload-{method}", daemon=True)
    thread.start()
    return thread


class ObserverStream:
    """The paper's observers over the consecutive blocks of a log, the loop's state carried from one to the next.

    What :func:`iter_observers` does over arrays it holds, for blocks that
    arrive one at a time (read from a file): the estimates are the same, bit
    for bit, as those of :func:`run_observers` over the whole log.

    Parameters
    ----------
    params : Params
        Plant parameters and observer bounds.
    method : str
        A method that streams (:attr:`~epslog.observers.methods.Method.streams`).
    """

    def __init__(self, params: Params, *, method: str = DEFAULT_METHOD):
        from .layout import new_state, pack_constants

        entry = get_method(method)
        if not entry.streams:
            raise ValueError(f"method '{method}' does not run block by block")
        self.method = method
        self.loop = _kernel(dict(entry.options)["kernel"])
        self.gains = observer_gains(params)
        self.constants = pack_constants(params, self.gains)
        self.state = new_state()

    def run(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts: Sequence[int] = ()) -> Estimates:
        """The estimates of the next block, arrays of shape (m,); ``restarts`` in the block's own indices.

        A restart at 0 restarts the observers at the block's first sample (the
        log's first block, or a gap just before the block).
        """
        t = np.ascontiguousarray(time, dtype=np.float64)
        signals = [np.ascontiguousarray(x, dtype=np.float64) for x in (wheel_velocity, torsion_bar_torque, motor_torque)]
        n = t.shape[0]
        out = np.empty((4, n), dtype=np.float64)
        edges = [0, *sorted({int(r) for r in restarts if 0 < int(r) < n}), n]
        for lo, hi in zip(edges[:-1], edges[1:]):
            if lo > 0 or 0 in restarts:
                self.state[0] = 0.0  # a restart: the observers start again from the quasi-static state
            y1, y2, tm = (x[lo:hi] for x in signals)
            self.loop(t[lo:hi], y1, y2, tm, self.constants, self.state, out[0, lo:hi], out[1, lo:hi], out[2, lo:hi],
                      out[3, lo:hi])  # fmt: skip
        return Estimates(time=t, driver_torque=out[0], shaft_velocity=out[1], rack_force=out[2], kappa5=out[3],
                         method=self.method, gains=self.gains)  # fmt: skip
