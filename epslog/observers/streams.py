"""Estimators fed block by block: what a :class:`~epslog.observers.methods.Method` entry opens to run on a log
that arrives in pieces (a long file read a row group at a time) without holding it whole.

A method's entry names its opener (:attr:`~epslog.observers.methods.Method.stream`),
``open(params, access, **options)``, which returns an :class:`EstimatorStream`:
:meth:`~EstimatorStream.feed` takes the next block of samples and returns their
estimates, the estimator's state carried from one block to the next as an
ECU carries it from one sample to the next; :meth:`~EstimatorStream.close`
releases what it holds (it is also a context manager).  What a stream may
need of the log beyond the block in hand is in the :class:`BlockAccess`:
its length, median step and restarts, any rows by index (the Kalman
methods derive their noise levels from excerpts of the whole log), and its
natural pieces (the RTS smoother runs backwards over them).

An opener that cannot run on the log this way raises :class:`NotStreamable`
(the Kalman filter on a log with gaps: each gap-free segment has a nominal
step of its own); the caller then reads the log whole.  Where the log is in
memory already (:attr:`BlockAccess.arrays`), the Kalman methods run over it
in one go and hand out its slices: the same estimates, bit for bit, as the
whole-log run.
"""

from __future__ import annotations

import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..params import Params
from .estimates import Estimates
from .gains import observer_gains
from .loops import kernel_for

#: The rows ``a:b`` of a log: its time [s] and the three signals the estimators take, contiguous float64.
Rows = Callable[[int, int], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]


class NotStreamable(Exception):
    """The method cannot run on this log block by block; read the log whole instead (the reason is the message)."""


@dataclass(frozen=True, kw_only=True, eq=False)
class BlockAccess:
    """What an estimator may know of a log that it is fed block by block.

    Attributes
    ----------
    n : int
        Samples in the log.
    step : float
        The log's median sample step [s] (over the whole log).
    restarts : tuple of int
        The samples after the log's gaps, where the estimators restart.
    rows : callable
        ``rows(a, b)``: the time and the three signals of the rows ``a:b``
        (for the Kalman methods' noise levels, read in excerpts).
    units : int
        How many natural pieces the log comes in (row groups); 0 if none.
    unit : callable or None
        ``unit(i)``: the rows of the ``i``-th piece, as :data:`Rows` gives them.
    arrays : tuple of ndarray or None
        The whole log's time and signals where it is in memory.
    source : str
        The log's name, for messages.
    recorded : mapping
        The inputs that came on clocks of their own, as recorded
        (:attr:`Log.recorded <epslog.log.Log.recorded>`); empty for a log on
        one clock.  Such a log is in memory (a multi-rate file is read whole).
    """

    n: int
    step: float
    restarts: tuple[int, ...] = ()
    rows: Rows
    units: int = 0
    unit: Callable[[int], tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]] | None = None
    arrays: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
    source: str = "<memory>"
    recorded: Mapping = field(default_factory=dict)

    @classmethod
    def of_arrays(cls, time, wheel_velocity, torsion_bar_torque, motor_torque, *, step: float,
                  restarts: Sequence[int] = (), source: str = "<memory>", unit_size: int = 131_072,
                  recorded: Mapping | None = None) -> BlockAccess:  # fmt: skip
        """The access to a log held in memory, its pieces ``unit_size`` samples long (``recorded``: its inputs'
        own samples, where they came on clocks of their own)."""
        arrays = tuple(np.ascontiguousarray(x, dtype=np.float64)
                       for x in (time, wheel_velocity, torsion_bar_torque, motor_torque))  # fmt: skip
        n = arrays[0].shape[0]

        def rows(a: int, b: int):
            return tuple(x[a:b] for x in arrays)

        def unit(i: int):
            return rows(i * unit_size, (i + 1) * unit_size)

        from .clocks import recorded_inputs

        return cls(n=n, step=float(step), restarts=tuple(int(r) for r in restarts), rows=rows,
                   units=-(-n // unit_size), unit=unit, arrays=arrays, source=source,
                   recorded=recorded_inputs(recorded))  # fmt: skip


class EstimatorStream:
    """Base of the streams: :meth:`feed` the blocks in order, then :meth:`close` (or use it in a ``with`` block)."""

    method: str = ""

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts: Sequence[int] = ()) -> Estimates:
        """The estimates of the next block (arrays of shape (m,)); ``restarts`` in the block's own indices.

        A restart at 0 restarts the estimator at the block's first sample
        (the log's first block, or one just after a gap).
        """
        raise NotImplementedError

    def close(self) -> None:  # noqa: B027  (most streams hold nothing to release)
        """Release what the stream holds (a temporary file)."""

    def __enter__(self) -> EstimatorStream:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class SlidingModeStream(EstimatorStream):
    """The paper's observers over consecutive blocks: the compiled loop's state carried from one to the next.

    The estimates are the same, bit for bit, as those of the loop over the
    whole log (:func:`epslog.observers.run.run_observers`).
    """

    def __init__(self, params: Params, *, method: str, kernel: str):
        from .layout import new_state, pack_constants

        self.method = method
        self.loop = kernel_for(kernel)
        self.gains = observer_gains(params)
        self.constants = pack_constants(params, self.gains)
        self.state = new_state()

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts: Sequence[int] = ()) -> Estimates:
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
                         method=self.method, diagnostics={"gains": self.gains})  # fmt: skip


def open_sliding_mode(params: Params, access: BlockAccess, *, method: str, kernel: str) -> EstimatorStream:
    """The stream of the paper's observers with the compiled loop ``kernel``: they run on any log.

    Inputs that came on clocks of their own are held between their samples
    (:func:`~epslog.observers.clocks.held_inputs`), whatever the blocks hold.
    """
    stream = SlidingModeStream(params, method=method, kernel=kernel)
    if not access.recorded:
        return stream
    if access.arrays is None:
        raise NotStreamable("inputs on clocks of their own are held from their samples, which a log in memory has")
    from .clocks import held_inputs

    return HeldStream(stream, held_inputs(*access.arrays, access.recorded))


class HeldStream(EstimatorStream):
    """A stream fed, in place of each block's inputs, those held from their own samples (the same rows)."""

    def __init__(self, inner: EstimatorStream, held: tuple[np.ndarray, np.ndarray, np.ndarray]):
        self.inner = inner
        self.held = held
        self.method = inner.method
        self.pos = 0

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts: Sequence[int] = ()) -> Estimates:
        a, b = self.pos, self.pos + np.shape(time)[0]
        self.pos = b
        return self.inner.feed(time, *(x[a:b] for x in self.held), restarts=restarts)

    def close(self) -> None:
        self.inner.close()


class SlicedStream(EstimatorStream):
    """Estimates computed over the whole log at once, handed out block by block (a log in memory)."""

    def __init__(self, estimates: Estimates):
        self.estimates = estimates
        self.method = estimates.method
        self.pos = 0

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts: Sequence[int] = ()) -> Estimates:
        a, b = self.pos, self.pos + np.shape(time)[0]
        self.pos = b
        return self.estimates.slice(a, b)


class KalmanFilterStream(EstimatorStream):
    """The Kalman filter over the blocks of a gap-free log (:class:`~epslog.observers.kalman.KalmanStream`).

    Its noise levels are those of the whole log, derived from the excerpts
    of it that :func:`~epslog.observers.kalman.noise_from_excerpts` reads.
    """

    def __init__(self, params: Params, access: BlockAccess, *, method: str):
        from .kalman import KalmanStream, noise_from_excerpts, warn_raised

        self.method = method
        self.noise = noise_from_excerpts(access.rows, access.n, params, source=access.source)
        warn_raised(self.noise, access.source)
        self.stream = KalmanStream(params, self.noise, access.step)

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts: Sequence[int] = ()) -> Estimates:
        out = self.stream.run(time, wheel_velocity, torsion_bar_torque, motor_torque)
        return _kalman_estimates(time, out, self.method, self.noise)


class SmootherStream(EstimatorStream):
    """The RTS smoother of a gap-free log over its blocks, in memory that does not grow with the log's length.

    Before the first block is fed, the smoother's own passes
    (:class:`~epslog.observers.kalman.SmootherStream`): the filter forward
    over the log's pieces (:attr:`BlockAccess.unit`), then each piece from
    the last smoothed; the smoothed estimates go to an unnamed temporary file
    (24 bytes a sample: 520 MB for 6 h at 1 kHz, on the disk, not in memory;
    gone when closed or when the process ends, on an error too), from which
    :meth:`feed` gives them back in time order.  The noise levels as for
    :class:`KalmanFilterStream`.
    """

    def __init__(self, params: Params, access: BlockAccess, *, method: str):
        from .kalman import SmootherStream as Passes
        from .kalman import noise_from_excerpts, warn_raised

        if access.unit is None or access.units < 1:
            raise NotStreamable("the smoother needs the log's pieces for its backward pass")
        self.method = method
        self.noise = noise_from_excerpts(access.rows, access.n, params, source=access.source)
        warn_raised(self.noise, access.source)
        passes = Passes(params, self.noise, access.step)
        self.file = tempfile.TemporaryFile(prefix="epslog-smoother-")
        try:
            starts, pos = [], 0
            for i in range(access.units):
                rows = access.unit(i)
                passes.forward(*rows)
                starts.append(pos)
                pos += rows[0].shape[0]
            for i in reversed(range(access.units)):
                out = passes.backward(i, *access.unit(i))
                self.file.seek(8 * 3 * starts[i])
                np.ascontiguousarray(out.T).tofile(self.file)
        except BaseException:
            self.close()
            raise
        self.pos = 0

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts: Sequence[int] = ()) -> Estimates:
        m = np.shape(time)[0]
        self.file.seek(8 * 3 * self.pos)
        out = np.fromfile(self.file, dtype=np.float64, count=3 * m).reshape(m, 3).T
        self.pos += m
        return _kalman_estimates(time, out, self.method, self.noise)

    def close(self) -> None:
        self.file.close()


def open_kalman(params: Params, access: BlockAccess, *, method: str, smoother: bool) -> EstimatorStream:
    """The stream of the Kalman filter (``smoother=False``) or the RTS smoother.

    Raises
    ------
    NotStreamable
        A log with gaps, which is not in memory: each gap-free segment has a
        nominal step of its own, which the whole-log run gives it.  Inputs
        on clocks of their own, which are not in memory; inputs a file
        resampled from rasters of their own, or a wheel velocity differenced
        from an angle (the rows in the middle of the log tell, see
        :func:`_check_one_clock`).
    """
    if access.arrays is not None:
        from .kalman_events import run_kalman_method

        return SlicedStream(run_kalman_method(*access.arrays, params, method=method, smoother=smoother,
                                              restarts=access.restarts, source=access.source,
                                              recorded=access.recorded))  # fmt: skip
    if access.recorded:
        raise NotStreamable("the Kalman methods take inputs on clocks of their own from a log in memory")
    if access.restarts:
        raise NotStreamable("the Kalman methods restart at gaps with a nominal step of their own")
    _check_one_clock(params, access)
    if smoother:
        return SmootherStream(params, access, method=method)
    return KalmanFilterStream(params, access, method=method)


#: Rows from the middle of a long log that tell whether its inputs need the passes over their own samples.
SCREEN_ROWS = 20_000


def _check_one_clock(params: Params, access: BlockAccess) -> None:
    """Refuse a long log whose inputs the file resampled from rasters of their own, or whose wheel velocity is
    differenced from an angle: the passes over their own samples (:mod:`.kalman_events`) need it whole.

    Raises
    ------
    NotStreamable
        The rows from the middle of the log say so.
    """
    from .kalman_noise import differenced_angle
    from .rasters import resampled_inputs

    mid = access.n // 2
    t, y1, y2, tm = access.rows(max(0, mid - SCREEN_ROWS // 2), min(access.n, mid + SCREEN_ROWS // 2))
    if resampled_inputs(t, y1, y2, tm):
        raise NotStreamable("the file resampled the Kalman methods' inputs from rasters of their own")
    if t.size > 1 and differenced_angle(y1, params.sensor("wheel_velocity"), sample_step=float(np.median(np.diff(t)))):
        raise NotStreamable("the wheel velocity is differenced from an angle, which the Kalman methods measure")


def _kalman_estimates(time, out: np.ndarray, method: str, noise) -> Estimates:
    return Estimates(time=np.ascontiguousarray(time, dtype=np.float64), driver_torque=out[0], shaft_velocity=out[1],
                     rack_force=out[2], kappa5=np.full(out.shape[1], np.nan), method=method,
                     diagnostics={"noise": noise})  # fmt: skip


@dataclass(eq=False)
class FrictionFree(EstimatorStream):
    """A stream whose rack force has the rack's Coulomb friction taken out (:func:`~epslog.observers.run.without_friction`)."""

    inner: EstimatorStream
    params: Params
    method: str = field(default="")

    def __post_init__(self) -> None:
        self.method = self.inner.method

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts: Sequence[int] = ()) -> Estimates:
        from .estimates import without_friction

        est = self.inner.feed(time, wheel_velocity, torsion_bar_torque, motor_torque, restarts=restarts)
        return without_friction(est, self.params)

    def close(self) -> None:
        self.inner.close()
