"""Run an estimator over a log: the estimate step, dispatched by the method's registry entry.

:func:`run_observers` runs a method over whole arrays (its entry's runner),
:func:`iter_observers` block by block (the stream its entry opens,
:mod:`.streams`), the same estimates either way; :func:`estimate` and
:func:`iter_estimate` take a :class:`~epslog.log.Log`.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence

import numpy as np

from ..log import Log
from ..params import Params, load_params
from .estimates import Estimates, without_friction
from .loops import kernel_for
from .methods import DEFAULT_METHOD, get_method
from .streams import BlockAccess, SlidingModeStream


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
    recorded=None,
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
    recorded : mapping, optional
        The inputs that came on clocks of their own, as recorded
        (:attr:`Log.recorded <epslog.log.Log.recorded>`): the Kalman methods
        take each of their samples at its own instant, the paper's
        observers run on ``time`` with them held between their samples
        (:mod:`epslog.observers.clocks`).

    Returns
    -------
    Estimates
        For the Kalman methods ``kappa5`` is all NaN.  Where the plant has a
        rack friction ``F_c``, the rack force is the force at the rack
        (:func:`~epslog.observers.estimates.without_friction`).
    """
    est = get_method(method).run(time, wheel_velocity, torsion_bar_torque, motor_torque, params,
                                 restarts=restarts, source=source, recorded=recorded)  # fmt: skip
    return without_friction(est, params)


def run_sliding_mode(time, wheel_velocity, torsion_bar_torque, motor_torque, params, *, method: str, kernel: str,
                     restarts: Sequence[int] = (), source: str = "<memory>", recorded=None) -> Estimates:  # fmt: skip
    """:func:`run_observers` for the paper's observers with the compiled loop ``kernel``: one stream, one block.

    ``recorded`` is empty: their entry does not take the inputs' own
    samples, and :meth:`Method.run <epslog.observers.methods.Method.run>`
    has held them onto ``time`` already.
    """
    t = np.ascontiguousarray(time, dtype=np.float64)
    n = t.shape[0]
    if not (np.shape(wheel_velocity) == np.shape(torsion_bar_torque) == np.shape(motor_torque) == (n,)):
        raise ValueError("time and the three signals must have the same shape (n,)")
    stream = SlidingModeStream(params, method=method, kernel=kernel)
    return stream.feed(t, wheel_velocity, torsion_bar_torque, motor_torque, restarts=[0, *restarts])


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
    recorded=None,
) -> Iterator[Estimates]:
    """Run the estimator block by block: yields the estimates of consecutive blocks of samples.

    The same estimates as :func:`run_observers`, bit for bit, in pieces of
    at most ``block`` samples (cut at the restarts too), each with its own
    arrays: what a writer needs to write a long log without holding every
    estimate in memory.  The method's stream (:meth:`Method.open_stream
    <epslog.observers.methods.Method.open_stream>`) carries its state from
    one block to the next, as an ECU carries it from one sample to the
    next; the Kalman methods, whose noise levels and smoothing need the
    whole log, run over the arrays in one go and hand out slices.

    Parameters
    ----------
    block : int
        Samples per block (positive).

    See :func:`run_observers` for the others.
    """
    if not block > 0:
        raise ValueError(f"block must be positive, got {block}")
    t = np.ascontiguousarray(time, dtype=np.float64)
    n = t.shape[0]
    access = BlockAccess.of_arrays(t, wheel_velocity, torsion_bar_torque, motor_torque, step=math.nan,
                                   restarts=restarts, source=source, recorded=recorded)  # fmt: skip
    _, y1, y2, tm = access.arrays
    edges = [0, *sorted({int(r) for r in restarts if 0 < int(r) < n}), n]
    with get_method(method).open_stream(params, access) as stream:
        for lo, hi in zip(edges[:-1], edges[1:]):
            for a in range(lo, hi, block):
                b = min(a + block, hi)
                yield stream.feed(t[a:b], y1[a:b], y2[a:b], tm[a:b], restarts=[0] if a == lo else [])


def estimate(
    log: Log,
    params: Params | None = None,
    *,
    method: str = DEFAULT_METHOD,
    restarts: Sequence[int] | None = None,
) -> Estimates:
    """Run the observers over a :class:`~epslog.log.Log` (its required channels).

    See :func:`run_observers` for the parameters; ``params`` defaults to the
    built-in preset (:func:`epslog.params.load_params`), as for
    :func:`epslog.api.estimate_file`, and ``restarts`` to the log's own (the
    samples after its gaps).  The inputs the log recorded on clocks of their
    own (:attr:`Log.recorded <epslog.log.Log.recorded>`) are taken as
    :func:`run_observers` takes ``recorded``.
    """
    params = params if params is not None else load_params()
    return run_observers(*_signals(log), params, method=method, restarts=log.restarts if restarts is None else restarts,
                         source=log.source, recorded=log.recorded)  # fmt: skip


def iter_estimate(
    log: Log,
    params: Params,
    *,
    method: str = DEFAULT_METHOD,
    block: int = 131_072,
) -> Iterator[Estimates]:
    """:func:`iter_observers` over a :class:`~epslog.log.Log`: its estimates block by block, restarting after its gaps."""
    return iter_observers(*_signals(log), params, method=method, restarts=log.restarts, block=block,
                          source=log.source, recorded=log.recorded)  # fmt: skip


def _signals(log: Log) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The time and the three measured signals the observers take, from ``log``."""
    log.require("wheel_velocity", "torsion_bar_torque", "motor_torque")
    return log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"]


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
    kernel_for(kernel)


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
    given = {k: getattr(params.kalman, k) for k in keys}
    if all(v is not None for v in given.values()):
        return {k: float(v) for k, v in given.items()}
    derived = [_noise_of(log, params) for log in logs]
    return {k: float(v) if v is not None else float(np.median([getattr(n, k) for n in derived]))
            for k, v in given.items()}  # fmt: skip


def _noise_of(log: Log, params: Params):
    """The Kalman noise levels derived from ``log`` (on its inputs' own clocks where it recorded them)."""
    from .clocks import recorded_inputs

    if recorded_inputs(log.recorded):
        from .kalman_events import clock_noise

        return clock_noise(*_signals(log), params, recorded=log.recorded, restarts=log.restarts, source=log.source)
    from .kalman import resolve_noise

    return resolve_noise(*_signals(log), params, restarts=log.restarts, source=log.source)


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

