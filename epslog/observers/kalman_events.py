"""The Kalman filter and smoother over inputs on clocks of their own: each sample taken at its own instant.

A CAN recording carries ``y1``, ``y2`` and ``T_m`` in messages of their own,
each on its own clock (10 ms apart, in phases of their own); a reader's
alignment (:func:`epslog.align.series.align`) resamples them onto one time
base and keeps the samples as they came in :attr:`Log.recorded
<epslog.log.Log.recorded>`.  Interpolated values are not measurements
(between two samples they carry no noise of their own, and an interpolated
value mixes in the sample after it), so these methods do not read them:
the filter walks the samples of the three channels in time order
(:func:`~epslog.observers.kalman_event_kernels.kalman_events`), updating
with ``y1`` and ``y2`` at their own instants, holding ``T_m`` from each of
its samples to the next as the ECU holds it, and writing its estimates at
the log's own time base.  ``docs/kalman.md`` ("Inputs on their own
clocks") has the model; the noise levels are derived as for one clock
(:mod:`epslog.observers.kalman`), from each channel's own samples.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np

from ..errors import DataError, ParameterError
from ..numerics.stats import median
from ..params import Params
from .estimates import Estimates
from .kalman import (
    CONVERGENCE_TOLERANCE,
    FIT_BURN_IN,
    I_F,
    I_TD,
    I_WT,
    INITIAL_VARIANCE_FACTOR,
    STEP_TOLERANCE,
    KalmanNoise,
    KalmanResult,
    KalmanStats,
    checked,
    consistent_noise,
    continuous_model,
    fit_on_pieces,
    measured_noise,
    monitored,
    solve_steady_state,
    warn_raised,
)

#: The three inputs, in the order the passes take them.
INPUTS = ("wheel_velocity", "torsion_bar_torque", "motor_torque")
#: Ratio of consecutive rungs of the ladder of reference steps (a step is within 4 % of its rung).
LADDER_RATIO = 0.92
#: Rungs of the ladder: from the longest step of the segment down to 6e-8 of it.
LADDER_RUNGS = 200
#: Longest cycle of measurement slots looked for.
MAX_SLOTS = 64
#: An input on a clock of its own coarser than this [s] is held at its ramp's middle (:func:`centred_hold`).
RAMP_STEP = 0.001
#: Measurement instants the schedule is read from (in the middle of the log).
SCHEDULE_INSTANTS = 4096
#: Fraction of the instants that must repeat the cycle for it to be one.
SCHEDULE_MATCH = 0.95
#: Instants closer than this [s] are one (the rounding of an instant computed two ways): :func:`on_outputs`.
SAME_INSTANT = 1e-9
#: Gain change per cycle at which the periodic Riccati recursion is taken as converged (relative).
PERIODIC_TOLERANCE = 1e-11
#: Most slot updates spent on the periodic steady state.
PERIODIC_UPDATES = 400_000


@dataclass(frozen=True, eq=False)
class OwnClocks:
    """The three inputs as they were sampled.

    Attributes
    ----------
    samples : dict of str to (ndarray, ndarray)
        For each of :data:`INPUTS`: its sample times [s] (on the log's time
        axis) and values (SI), each shape (m,).
    own : tuple of str
        The inputs that came on clocks of their own (the rest are sampled at
        the log's time base).
    angle : tuple of float or None
        Where ``wheel_velocity`` is a velocity differenced from a quantised
        angle over a whole number of its samples: the angle's step [rad] and
        the window [s] (:func:`~epslog.observers.kalman_noise.differenced_angle`);
        the passes then measure the angle, :attr:`wheel_angle`.
    """

    samples: dict
    own: tuple[str, ...]
    angle: tuple[float, float] | None = None

    @functools.cached_property
    def wheel_angle(self) -> tuple[np.ndarray, np.ndarray]:
        """The angle the wheel velocity was differenced from, rebuilt at the velocity's instants [rad], up to a
        constant (which each segment's initial state takes up).

        Over a window of ``m`` samples, ``phi_k = phi_(k-m) + w v_k``: the
        running sums over every ``m``-th sample, their ``m`` constants fitted
        from the start (:func:`~epslog.observers.kalman_angle.rebuilt_angle`).
        """
        from .kalman_angle import rebuilt_angle

        t, v = self.samples[INPUTS[0]]
        return t, rebuilt_angle(t, v, step=self.angle[0], window=self.angle[1], tolerance=STEP_TOLERANCE)

    def with_angle(self, angle: tuple[float, float] | None) -> OwnClocks:
        return OwnClocks(samples=self.samples, own=self.own, angle=angle)

    def steps(self) -> dict[str, float]:
        """Each input's median sample step [s]."""
        return {k: float(median(np.diff(t))) if t.size > 1 else math.nan for k, (t, _) in self.samples.items()}

    def describe(self) -> str:
        """``10 ms, 10 ms, 10 ms``: the inputs' own steps, in the order of :data:`INPUTS`."""
        return ", ".join(f"{1e3 * h:.3g} ms" for h in self.steps().values())


def own_clocks(time: np.ndarray, wheel_velocity, torsion_bar_torque, motor_torque,
               recorded: Mapping[str, tuple[np.ndarray, np.ndarray]] | None) -> OwnClocks | None:  # fmt: skip
    """The inputs on their own clocks where ``recorded`` (:attr:`Log.recorded <epslog.log.Log.recorded>`) holds any
    of them, the others at ``time``; ``None`` where it holds none (a log on one clock)."""
    recorded = recorded or {}
    own = tuple(k for k in INPUTS if k in recorded)
    if not own:
        return None
    return _clocks_of(time, (wheel_velocity, torsion_bar_torque, motor_torque), recorded, own)


def _clocks_of(time, values, recorded, own) -> OwnClocks:
    wheel_velocity, torsion_bar_torque, motor_torque = values
    samples = {}
    for name, values in zip(INPUTS, (wheel_velocity, torsion_bar_torque, motor_torque)):
        t, v = recorded[name] if name in recorded else (time, values)
        samples[name] = (np.ascontiguousarray(t, dtype=np.float64), np.ascontiguousarray(v, dtype=np.float64))
    return OwnClocks(samples=samples, own=own)


# --- the schedule of the measurements ------------------------------------------------


@dataclass(frozen=True, eq=False)
class Schedule:
    """The cycle of measurement slots (see :mod:`.kalman_event_kernels`): ``L`` of them, or none.

    Attributes
    ----------
    mask : ndarray of int64, shape (L,)
        The channels measured at each slot (bit 0: y1, bit 1: y2).
    prev : ndarray of int64, shape (L,)
        Those of the slot before.
    dt : ndarray, shape (L,)
        The step from the measurement before [s].
    """

    mask: np.ndarray
    prev: np.ndarray
    dt: np.ndarray


def measurement_instants(t1: np.ndarray, t2: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The instants at which y1, y2 or both are measured (sorted), and which (bit 0: y1, bit 1: y2)."""
    times = np.union1d(t1, t2)
    mask = np.zeros(times.size, dtype=np.int64)
    for bit, t in ((1, t1), (2, t2)):
        idx = np.searchsorted(times, t)
        mask[idx] |= bit
    return times, mask


def find_schedule(t1: np.ndarray, t2: np.ndarray, *, tol: float = STEP_TOLERANCE) -> Schedule:
    """The shortest cycle that :data:`SCHEDULE_MATCH` of the measurement instants repeat (their channels, and
    their step within ``tol``), read from :data:`SCHEDULE_INSTANTS` in the middle of the log; none (L = 0) if
    no cycle of up to :data:`MAX_SLOTS` slots does."""
    times, mask = measurement_instants(t1, t2)
    none = Schedule(mask=np.zeros(0, np.int64), prev=np.zeros(0, np.int64), dt=np.zeros(0))
    if times.size < 8:
        return none
    mid = times.size // 2
    lo = max(1, mid - SCHEDULE_INSTANTS // 2)
    hi = min(times.size, lo + SCHEDULE_INSTANTS)
    steps = times[lo:hi] - times[lo - 1 : hi - 1]
    masks = mask[lo:hi]
    for length in range(1, min(MAX_SLOTS, steps.size // 4) + 1):
        same = (masks[length:] == masks[:-length]) & (np.abs(steps[length:] - steps[:-length])
                                                      <= tol * steps[:-length])  # fmt: skip
        if np.mean(same) < SCHEDULE_MATCH:
            continue
        slot_mask = np.empty(length, np.int64)
        slot_dt = np.empty(length)
        for j in range(length):
            m = masks[j::length]
            values, counts = np.unique(m, return_counts=True)
            slot_mask[j] = values[np.argmax(counts)]
            slot_dt[j] = median(steps[j::length][m == slot_mask[j]])
        return Schedule(mask=slot_mask, prev=np.roll(slot_mask, 1), dt=slot_dt)
    return none


# --- the model in the passes' coordinates ----------------------------------------------


@dataclass(eq=False)
class EventModel:
    """What a pass needs of the model and the noise: scaled matrices, the ladder of steps, the periodic steady state.

    Coordinates ``x = D xs`` as the single-rate passes use them, ``D`` the
    steady-state prediction standard deviations at the nominal measurement
    step.  The ladder's rungs are filled as the passes meet their steps,
    and shared by every pass of one model (and noise).
    """

    d: np.ndarray
    a: np.ndarray
    b: np.ndarray
    gqg: np.ndarray
    sig_u2: float
    hm: np.ndarray
    r: np.ndarray
    p0: np.ndarray
    sel: np.ndarray
    scale: np.ndarray
    tab_h: np.ndarray
    log_top: float
    log_ratio: float
    tab_tt: np.ndarray
    tab_phi: np.ndarray
    tab_qd: np.ndarray
    tab_have: np.ndarray
    slots: tuple = field(default=())
    periodic_cycles: int = -1
    slot_pinv: np.ndarray = field(default_factory=lambda: np.zeros((0, 1, 1)))

    @classmethod
    def build(cls, params: Params, noise: KalmanNoise, *, h: float, top: float, schedule: Schedule) -> EventModel:
        """The model at nominal measurement step ``h`` [s], a ladder from ``top`` [s] down, the slots of ``schedule``.

        Raises
        ------
        ParameterError
            No steady state at ``h``.
        """
        model = continuous_model(params.plant, angle=noise.wheel_angle_noise is not None)
        ss = solve_steady_state(model, noise, h)
        d = np.sqrt(np.diag(ss.P_prior))
        di = 1.0 / d
        n = d.size
        gqg = model.G @ np.diag([noise.driver_torque_q, noise.rack_force_q]) @ model.G.T
        sel = np.array([I_TD, I_WT, I_F], dtype=np.int64)
        tab_h = top * LADDER_RATIO ** np.arange(LADDER_RUNGS)
        em = cls(d=d, a=np.ascontiguousarray(di[:, None] * model.A * d[None, :]), b=np.ascontiguousarray(di * model.B),
                 gqg=np.ascontiguousarray(di[:, None] * gqg * di[None, :]), sig_u2=noise.motor_torque_noise**2,
                 hm=np.ascontiguousarray(model.H * d[None, :]), r=ss.R,
                 p0=np.diag(INITIAL_VARIANCE_FACTOR * np.diag(ss.P_prior) * di * di), sel=sel, scale=d[sel].copy(),
                 tab_h=tab_h, log_top=math.log(top), log_ratio=math.log(LADDER_RATIO),
                 tab_tt=np.zeros((LADDER_RUNGS, 4, n + 1, n)), tab_phi=np.zeros((LADDER_RUNGS, n, n)),
                 tab_qd=np.zeros((LADDER_RUNGS, n, n)), tab_have=np.zeros(LADDER_RUNGS, np.int8))  # fmt: skip
        em.slots, em.periodic_cycles = em._periodic(schedule, di[:, None] * ss.P_post * di[None, :])
        return em

    def _periodic(self, schedule: Schedule, p_init: np.ndarray):
        """The slots' arrays for the pass, with their periodic steady state; no slots where it does not converge."""
        from .kalman_event_kernels import periodic_steady_state
        from .kalman_kernels import discretize_exact

        nslots, n = schedule.mask.size, self.d.size
        empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), *(np.zeros((0, n, n)),) * 2,
                 np.zeros((0, n, 2)), np.zeros((0, n, n)), np.zeros((0, 2, 2)))  # fmt: skip
        if nslots == 0:
            return empty, -1
        phi, qd = np.empty((nslots, n, n)), np.empty((nslots, n, n))
        for j, h in enumerate(schedule.dt):
            discretize_exact(self.a, self.b, self.gqg, self.sig_u2, float(h), phi[j], np.empty(n), qd[j])
        k, ppost, pprior, s = (np.zeros((nslots, n, 2)), np.zeros((nslots, n, n)), np.zeros((nslots, n, n)),
                               np.zeros((nslots, 2, 2)))  # fmt: skip
        cycles = periodic_steady_state(schedule.mask, phi, qd, self.hm, self.r, np.ascontiguousarray(p_init),
                                       PERIODIC_TOLERANCE, max(8, PERIODIC_UPDATES // nslots), k, ppost, pprior, s)
        if cycles < 0:
            return empty, -1
        self.slot_pinv = np.ascontiguousarray(np.linalg.inv(pprior))
        return (schedule.mask, schedule.prev, schedule.dt, phi, qd, k, ppost, s), cycles


# --- the passes ------------------------------------------------------------------------


@dataclass(eq=False)
class Segment:
    """One gap-free stretch of the log for a pass: its output instants and the inputs' samples after its start.

    Attributes
    ----------
    t_out : ndarray, shape (m,)
        Output instants [s] (its first is the pass's start).
    t1, v1, t2, v2, tu, vu : ndarray
        The samples of y1, y2 and T_m after ``t_out[0]`` up to ``t_out[-1]``.
    start : tuple of float
        y1, y2 and T_m in effect at ``t_out[0]`` (each channel's last sample
        at or before it), which the initial state is made of.
    angle0 : float
        Where y1 is measured as an angle (:attr:`OwnClocks.angle`; ``v1``
        then holds it): the angle at ``t_out[0]``, the initial state's;
        NaN otherwise.
    """

    t_out: np.ndarray
    t1: np.ndarray
    v1: np.ndarray
    t2: np.ndarray
    v2: np.ndarray
    tu: np.ndarray
    vu: np.ndarray
    start: tuple[float, float, float]
    angle0: float = math.nan

    @classmethod
    def of(cls, clocks: OwnClocks, t_out: np.ndarray, angle: tuple | None = None, *, smooth: bool = False) -> Segment:
        """The segment of ``clocks`` over the output instants ``t_out`` (``angle``: :attr:`OwnClocks.wheel_angle`,
        where y1 is measured as one; ``smooth``: for the smoother, which reads ``T_m`` between its samples
        from the sample after too, :func:`centred_hold`)."""
        t0, t1_ = float(t_out[0]), float(t_out[-1])
        parts, start = [], []
        for name in INPUTS:
            t, v = clocks.samples[name]
            if name == INPUTS[2] and name in clocks.own:
                v = centred_hold(t, v, causal=not smooth)
            i = int(np.searchsorted(t, t0 + SAME_INSTANT, side="right"))  # a sample at t0 is in effect there
            j = int(np.searchsorted(t, t1_ + SAME_INSTANT, side="right"))
            parts += [on_outputs(t[i:j], t_out), v[i:j]]
            start.append(float(v[i - 1] if i > 0 else v[0]))
            if name == INPUTS[0] and angle is not None:
                parts[-1] = angle[1][i:j]
                angle0 = float(angle[1][i - 1] if i > 0 else angle[1][0])
        return cls(t_out, *parts, start=tuple(start), angle0=angle0 if angle is not None else math.nan)


def on_outputs(t: np.ndarray, t_out: np.ndarray, *, tol: float = SAME_INSTANT) -> np.ndarray:
    """The sample instants ``t`` [s], those within ``tol`` [s] of an output instant moved onto it.

    A sample at an output instant is taken in before the estimate there is
    written.  Instants that are one but computed two ways (a log resampled
    onto ``start + k / rate``, a message's stamp) differ in their last
    bits, and a sample stamped a rounding after the instant would wait for
    the next one: the estimate there a step old, on every message.
    """
    if t.size == 0 or t_out.size == 0:
        return t
    j = np.clip(np.searchsorted(t_out, t), 1, t_out.size - 1) if t_out.size > 1 else np.zeros(t.size, np.int64)
    j = np.where(np.abs(t_out[j - 1] - t) < np.abs(t_out[j] - t), j - 1, j) if t_out.size > 1 else j
    near = np.abs(t_out[j] - t) <= tol
    if not np.any(near):
        return t
    moved = np.where(near, t_out[j], t)
    return moved if np.all(np.diff(moved) > 0) else t


def centred_hold(t: np.ndarray, v: np.ndarray, *, causal: bool, step: float = RAMP_STEP) -> np.ndarray:
    """The values (shape ``(k,)``) to hold an input's samples ``(t, v)`` at from each to the next: the ramp's
    through them at the middle of the interval, where its samples are further apart than ``step`` [s].

    The kernels hold ``T_m`` from one of its samples to the next; a CAN
    message's 10 ms hold is a lag of 5 ms on a torque that moves on, which
    the rack force takes up (eq. (1b)).  Held instead at the value half an
    interval on, the lag is gone and what is left is the ramp's swing about
    its middle.  The filter's ramp is the line through the sample and the one
    before, half a median interval on (it uses no later sample: causal); the
    smoother's the straight line to the next sample, at its middle.  After an
    interval longer than 1.5 times the median one (a lost message, a gap)
    the sample is held as it is, and so are the filter's first and the
    smoother's last; inputs no coarser than ``step`` are returned as they are.
    """
    if t.size < 3:
        return v
    dt = np.diff(t)
    med = float(median(dt))
    if med <= step * (1 + 1e-6):
        return v
    long = dt > 1.5 * med
    out = v.astype(np.float64, copy=True)
    if causal:
        slope = np.where(long, 0.0, np.diff(v) / dt)  # the line from each sample to the next
        out[1:] += 0.5 * med * slope  # ... is the line through the next sample and the one before it
    else:
        out[:-1] = np.where(long, v[:-1], 0.5 * (v[:-1] + v[1:]))
    return out


def _pass(seg: Segment, em: EventModel, plant, *, lik_t: float, nis_window: int,
          conv_tol: float = CONVERGENCE_TOLERANCE, smooth: bool = False):  # fmt: skip
    """The filter (``smooth``: the smoother) over ``seg``: ``(out (3, m), stats, windows, p_last)``, windows the
    mean NIS of each channel per full window of ``nis_window`` of its updates at or after ``lik_t`` (none
    without ``nis_window``), ``p_last`` the filtered covariance at the last measurement (unscaled)."""
    from .kalman import _initial_state
    from .kalman_event_kernels import kalman_events

    x0 = _initial_state(*seg.start, plant)
    if em.d.size > x0.size:  # y1 measured as the angle: its state starts at the angle
        x0 = np.append(x0, seg.angle0)
    x0 = x0 * (1.0 / em.d)
    m = seg.t_out.shape[0]
    out, stats = np.empty((3, m)), np.zeros(6)
    counts = [int(np.count_nonzero(t >= lik_t)) for t in (seg.t1, seg.t2)]
    nwin = [c // nis_window if nis_window > 0 else 0 for c in counts]
    nis = np.zeros((2, max(nwin)))
    n = em.d.size
    j = seg.t1.size + seg.t2.size + 1 if smooth else 0
    store = (np.zeros(j), np.zeros((j, n)), np.zeros((j, n)), *(np.zeros(j, np.int64) for _ in range(4)),
             np.zeros((256 if smooth else 0, n, n)), np.zeros((256 if smooth else 0, n, n)))  # fmt: skip
    p_last = np.empty((n, n))
    fb_pinv, fb_ppost, count = kalman_events(seg.t_out, seg.t1, seg.v1, seg.t2, seg.v2, seg.tu, seg.vu, seg.start[2],
                                             em.a, em.b, em.gqg, em.sig_u2, em.hm, em.r, em.tab_h, em.log_top,
                                             em.log_ratio, em.tab_tt, em.tab_phi, em.tab_qd, em.tab_have, *em.slots,
                                             STEP_TOLERANCE, conv_tol, x0, em.p0, em.sel, em.scale, out, stats, nis,
                                             max(nis_window, 1), lik_t, smooth, *store, p_last)  # fmt: skip
    if count < 0:
        raise ParameterError(f"the Kalman recursion broke down near t = {stats[5]:.6g} s: a covariance is no longer "
                             "positive definite (check the [plant] and [kalman] values)")  # fmt: skip
    if smooth:
        from .kalman_event_kernels import rts_events

        slots = em.slots
        rts_events(seg.t_out, seg.tu, seg.vu, seg.start[2], em.a, em.b, em.gqg, em.sig_u2, em.tab_h, em.log_top,
                   em.log_ratio, em.tab_tt, em.tab_phi, em.tab_qd, em.tab_have, slots[3], slots[6], em.slot_pinv,
                   count, *store[:7], fb_pinv, fb_ppost, em.sel, em.scale, out)  # fmt: skip
    windows = [nis[c, : nwin[c]] / max(nis_window, 1) for c in range(2)]
    return out, stats, windows, em.d[:, None] * p_last * em.d[None, :]


@dataclass(eq=False)
class EventPieces:
    """The excerpts the noise fit and the consistency check filter (:func:`~epslog.observers.kalman.fit_on_pieces`),
    as :class:`~epslog.observers.kalman.FitPieces` for one clock: each from the initial state, its first
    :data:`~epslog.observers.kalman.FIT_BURN_IN` seconds left out."""

    segments: list
    params: Params
    h: float
    top: float
    schedule: Schedule

    def evaluate(self, model, plant, noise: KalmanNoise, *, check: bool = False):
        """``(-2 log-likelihood, windows)`` of the pieces under ``noise`` (see ``FitPieces.evaluate``)."""
        from .kalman_noise import nis_window

        em = EventModel.build(self.params, noise, h=self.h, top=self.top, schedule=self.schedule)
        total, windows = 0.0, [[], []]
        for seg in self.segments:
            lik_t = float(seg.t_out[0]) + min(FIT_BURN_IN, 0.25 * float(seg.t_out[-1] - seg.t_out[0]))
            window = nis_window(min(seg.t1.size, seg.t2.size) // 2) if check else 0
            _, stats, w, _ = _pass(seg, em, plant, lik_t=lik_t, nis_window=window)
            total += stats[2] + stats[3]
            for c in range(2):
                windows[c].append(w[c])
        return total, [np.concatenate(w) for w in windows]


def _pieces(clocks: OwnClocks, time: np.ndarray, bounds: list[int], params: Params, *, h: float, top: float,
            schedule: Schedule) -> EventPieces:  # fmt: skip
    """The fit's excerpts of the log: as for one clock (up to :data:`FIT_SAMPLES` outputs in :data:`FIT_EXCERPTS`
    pieces), each with only its first and last output instant (the fit needs no estimates)."""
    from .kalman import active_excerpts, torque_activity

    t2, y2 = clocks.samples[INPUTS[1]]

    def score(a, b):
        return torque_activity(y2[np.searchsorted(t2, time[a]) : np.searchsorted(t2, time[b - 1], side="right")])

    segments = []
    angle = clocks.wheel_angle if clocks.angle is not None else None
    for a, b in active_excerpts(bounds, score):
        if b - a >= 16:
            segments.append(Segment.of(clocks, np.array([time[a], time[b - 1]]), angle))
    if not segments:
        raise DataError("too few samples between gaps to fit the Kalman filter's process noise; "
                        "set kalman.driver_torque_q and kalman.rack_force_q in the parameter file")  # fmt: skip
    return EventPieces(segments=segments, params=params, h=h, top=top, schedule=schedule)


# --- the run ---------------------------------------------------------------------------


@dataclass(eq=False)
class Clocks:
    """A log's inputs on their clocks, cut into its gap-free segments, and what the passes derive from them.

    Attributes
    ----------
    clocks : OwnClocks
    time : ndarray, shape (n,)
        The log's time base (the output instants).
    bounds : list of int
        Its segments' boundaries ``[0, ..., n]``.
    h : float
        The nominal measurement step: the median step of y2's samples [s].
    top : float
        The longest step a pass can meet [s] (the ladder's top rung).
    schedule : Schedule
        The cycle of measurement slots.
    """

    clocks: OwnClocks
    time: np.ndarray
    bounds: list
    h: float = field(init=False)
    top: float = field(init=False)
    schedule: Schedule = field(init=False)

    def __post_init__(self) -> None:
        (t1, _), (t2, _) = self.clocks.samples[INPUTS[0]], self.clocks.samples[INPUTS[1]]
        self.h = float(median(np.diff(t2))) if t2.size > 1 else float(median(np.diff(self.time)))
        longest = 0.0
        for a, b in zip(self.bounds[:-1], self.bounds[1:]):
            if b - a < 2:
                continue
            t0, t_end = self.time[a], self.time[b - 1]
            longest = max(longest, float(np.max(np.diff(self.time[a:b]))))
            for t, _ in self.clocks.samples.values():
                inside = t[(t >= t0) & (t <= t_end)]
                edges = np.concatenate(([t0], inside, [t_end]))
                longest = max(longest, float(np.max(np.diff(edges))))
        self.top = 1.05 * max(longest, self.h)
        self.schedule = find_schedule(t1, t2)

    def segments(self, *, smooth: bool = False):
        """The :class:`Segment` of each gap-free stretch, with its bounds ``(a, b)`` (``smooth``: for the smoother)."""
        angle = self.clocks.wheel_angle if self.clocks.angle is not None else None
        for a, b in zip(self.bounds[:-1], self.bounds[1:]):
            yield (a, b), Segment.of(self.clocks, self.time[a:b], angle, smooth=smooth)

    def model(self, params: Params, noise: KalmanNoise) -> EventModel:
        return EventModel.build(params, noise, h=self.h, top=self.top, schedule=self.schedule)


def resolve_clock_noise(c: Clocks, params: Params, *, source: str) -> KalmanNoise:
    """The noise levels of a run over inputs on their own clocks: as :func:`~epslog.observers.kalman.resolve_noise`,
    each sensor's noise measured on the channel's own samples (its quantisation step and third differences at
    its own rate), the densities fitted and the result checked on the fit's excerpts (:class:`EventPieces`).
    Where y1 is measured as an angle (:attr:`OwnClocks.angle`), that angle's noise too (at least its
    rounding's, ``a / sqrt(12)``)."""
    k = params.kalman
    columns = {name: _own_excerpts(c, *c.clocks.samples[name]) for name in INPUTS}
    noise = measured_noise(columns, params, source=source)
    if k.motor_torque_noise is None and INPUTS[2] in c.clocks.own:
        noise = replace(noise, motor_torque_noise=held_input_noise(*columns[INPUTS[2]][:2], noise.motor_torque_noise))
    if c.clocks.angle is not None:
        from .kalman import sensor_noise

        z, bounds, _ = _own_excerpts(c, *c.clocks.wheel_angle)
        level = sensor_noise(z, bounds=bounds, name=INPUTS[0], source=source, floor=c.clocks.angle[0] / math.sqrt(12))
        noise = replace(noise, wheel_angle_noise=level, derived=(*noise.derived, "wheel_angle_noise"))
    fit = tuple(key for key in ("driver_torque_q", "rack_force_q") if getattr(k, key) is None)
    try:
        pieces = _pieces(c.clocks, c.time, c.bounds, params, h=c.h, top=c.top, schedule=c.schedule)
    except DataError as exc:
        if fit:
            raise DataError(f"{source}: {exc}") from None
        return noise
    if fit:
        noise = fit_on_pieces(pieces, params.plant, noise, fit=fit)
    return consistent_noise(pieces, params.plant, noise, fit=fit)


def _own_excerpts(c: Clocks, t: np.ndarray, v: np.ndarray):
    """``(values, bounds, step)`` of a channel's own samples for the noise measurement: up to
    :data:`~epslog.observers.kalman.NOISE_SAMPLES` in excerpts, never across the log's gaps."""
    from .kalman import NOISE_EXCERPTS, NOISE_SAMPLES, _excerpts

    own = [0, *(int(np.searchsorted(t, c.time[r])) for r in c.bounds[1:-1]), t.size]
    parts = _excerpts(own, NOISE_SAMPLES, NOISE_EXCERPTS)
    values = np.concatenate([v[a:b] for a, b in parts]) if parts else np.empty(0)
    bounds = np.concatenate([[0], np.cumsum([b - a for a, b in parts])]).astype(int).tolist()
    return values, bounds, float(median(np.diff(t))) if t.size > 1 else math.nan


def held_input_noise(values: np.ndarray, bounds: Sequence[int], sensor: float) -> float:
    """The noise of an input held between samples of its own [unit]: its sensor's, and how far it moves meanwhile.

    Between two samples ``dt`` apart the input held at the first moves
    on; a ramp over the hold is off by ``Delta^2 / 3`` in the mean square
    over it, ``Delta`` its change from one sample to the next, whose mean
    square (less the ``2 sensor^2`` of the two samples' own noise) the
    samples give.  The input's process noise is the two together.
    """
    steps = [np.diff(values[a:b]) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= 2]
    if not steps:
        return sensor
    d = np.concatenate(steps)
    drift = max(0.0, float(np.mean(d * d)) - 2.0 * sensor * sensor) / 3.0
    return math.sqrt(sensor * sensor + drift)


def run_on_clocks(c: Clocks, params: Params, noise: KalmanNoise, *, smoother: bool, nis_window: int = 0):
    """The filter (or smoother) over every segment: ``(est (3, n), stats, p_last)``."""
    est = np.empty((3, c.time.size))
    em = c.model(params, noise)
    full = rungs = 0
    quad = logdet = comps = 0.0
    windows: list[list[np.ndarray]] = [[], []]
    for (a, b), seg in c.segments(smooth=smoother):
        est[:, a:b], st, w, p_last = _pass(seg, em, params.plant, lik_t=float(seg.t_out[0]), nis_window=nis_window,
                                           smooth=smoother)  # fmt: skip
        full += int(st[0])
        rungs += int(st[1])
        quad += st[2]
        logdet += st[3]
        comps += st[4]
        for ch in range(2):
            windows[ch].append(w[ch])
    loglik = -0.5 * (quad + logdet + comps * math.log(2 * math.pi))
    stats = KalmanStats(nominal_steps=tuple(float(h) for h in c.schedule.dt), full_steps=full,
                        exact_discretizations=rungs, log_likelihood=float(loglik),
                        nis=[np.concatenate(w) for w in windows])  # fmt: skip
    return est, stats, p_last


def run_kalman_clocks(time, wheel_velocity, torsion_bar_torque, motor_torque, params: Params, *,
                      recorded: Mapping[str, tuple[np.ndarray, np.ndarray]], smoother: bool = False,
                      restarts: Sequence[int] = (), noise: KalmanNoise | None = None,
                      source: str = "<memory>") -> KalmanResult:  # fmt: skip
    """:func:`~epslog.observers.kalman.run_kalman` over inputs that came on clocks of their own.

    Parameters
    ----------
    time : ndarray, shape (n,)
        The log's time base [s]: where the estimates are written.
    wheel_velocity, torsion_bar_torque, motor_torque : ndarray, shape (n,)
        The inputs on ``time`` (those not in ``recorded`` are taken as
        sampled there; the others are not read, but the start of each
        segment takes its first values from their samples).
    recorded : mapping
        :attr:`Log.recorded <epslog.log.Log.recorded>`: each input's own
        ``(time, values)``.
    smoother, restarts, noise, source
        As for :func:`~epslog.observers.kalman.run_kalman`; derived noise
        levels are checked against the filter's innovations and raised,
        with one warning, where they understate them.

    Returns
    -------
    KalmanResult
        The estimates at ``time``.
    """
    from .kalman import _checked_signals, _segment_bounds, run_kalman

    t, signals = _checked_signals(time, wheel_velocity, torsion_bar_torque, motor_torque, source=source)
    clocks = own_clocks(t, *signals, recorded) or _clocks_of(t, signals, {}, ())
    _check_own(clocks, source)
    bounds = _segment_bounds(t.size, restarts)
    clocks = clocks.with_angle(_declared_angle(clocks, params))
    known = clocks.angle is not None  # declared, or found in the values before any pass: as good as declared
    if not clocks.own and clocks.angle is None:  # one clock: the single-rate passes, unless y1 turns out an angle
        if noise is not None:
            return run_kalman(t, *signals, params, smoother=smoother, restarts=restarts, noise=noise, source=source)
        from .kalman import resolve_noise, run_resolved

        noise = resolve_noise(t, *signals, params, restarts=restarts, source=source)
        clocks = clocks.with_angle(_found_angle(clocks, params, noise))
        if clocks.angle is None:
            res = run_resolved(t, *signals, params, noise=noise, smoother=smoother, restarts=restarts, source=source)
            warn_raised(res.noise, source)
            return res
        noise = None
    c = Clocks(clocks=clocks, time=t, bounds=bounds)
    monitor = noise is None
    if noise is None:
        noise = resolve_clock_noise(c, params, source=source)
        if clocks.angle is None and (angle := _found_angle(clocks, params, noise)) is not None:
            c = Clocks(clocks=clocks.with_angle(angle), time=t, bounds=bounds)
            noise = resolve_clock_noise(c, params, source=source)
    monitor = monitor and checked(noise)
    (est, stats, p_last), noise = _monitored_run(c, params, noise, smoother=smoother, monitor=monitor)
    if monitor:
        warn_raised(noise, source, angle=None if known else _found_note(c.clocks, params))
    return KalmanResult(time=t, driver_torque=est[0], shaft_velocity=est[1], rack_force=est[2],
                        method="smoother" if smoother else "kalman", noise=noise, stats=stats,
                        covariance=p_last)  # fmt: skip


def _monitored_run(c: Clocks, params: Params, noise: KalmanNoise, *, smoother: bool, monitor: bool):
    """:func:`~epslog.observers.kalman.monitored` over :func:`run_on_clocks`."""
    window = _window(c) if monitor else 0

    def refit(noise):
        fit = tuple(k for k in ("driver_torque_q", "rack_force_q") if k in noise.derived)
        if not fit:
            return noise
        return fit_on_pieces(_pieces(c.clocks, c.time, c.bounds, params, h=c.h, top=c.top, schedule=c.schedule),
                             params.plant, noise, fit=fit)  # fmt: skip

    return monitored(lambda noise: run_on_clocks(c, params, noise, smoother=smoother, nis_window=window), noise,
                     refit, monitor=monitor)  # fmt: skip


def _declared_angle(clocks: OwnClocks, params: Params) -> tuple[float, float] | None:
    """The angle y1 is differenced from, where its ``[sensors]`` table declares one, or else where its values show
    one differenced over a window of samples (:func:`~epslog.observers.kalman_noise.found_window`), and the angle
    can be rebuilt from y1 (:func:`~epslog.observers.kalman_angle.rebuilt_angle`: a difference of its own clock's
    samples).

    Where it cannot (the velocity differenced over a window of several
    samples, not of its own samples), the passes keep the velocity, with its
    differencing floor (:func:`~epslog.observers.kalman_noise.noise_floor`).
    """
    from .kalman_noise import differenced_angle, found_window

    sensor = params.sensor(INPUTS[0])
    t, v = clocks.samples[INPUTS[0]]
    step = float(median(np.diff(t))) if t.size > 1 else 0.0
    if sensor.angle_resolution is not None:
        angle = differenced_angle(v, sensor, sample_step=step)
    elif step > 0:
        from ..numerics.differencing import nominal_step

        angle = found_window(v, sample_step=nominal_step([t]))
    else:
        angle = None
    if angle is None or clocks.with_angle(angle).wheel_angle[1] is None:
        return None
    return angle


def _found_angle(clocks: OwnClocks, params: Params, noise: KalmanNoise) -> tuple[float, float] | None:
    """The angle y1 is differenced from, found in its values, where its noise had to be raised (innovations out of
    bounds) and its table declares no sensor: the values quantised and their noise that of two rounded angles'
    difference (:func:`~epslog.observers.kalman_noise.differenced_angle`)."""
    if not any(r.key == "wheel_velocity_noise" for r in noise.raised):
        return None
    if params.sensor(INPUTS[0]).angle_resolution is not None:
        return None
    from ..params import SensorParams
    from .kalman_noise import differenced_angle

    t, v = clocks.samples[INPUTS[0]]
    step = float(median(np.diff(t)))
    a, b = (v.size // 2 - 100_000, v.size // 2 + 100_000) if v.size > 200_000 else (0, v.size)
    angle = differenced_angle(v[a:b], SensorParams(), sample_step=step)
    # a window of several samples whose residue classes drift (not the clock's own samples) has no angle to rebuild
    return angle if angle is not None and clocks.with_angle(angle).wheel_angle[1] is not None else None


def _found_note(clocks: OwnClocks, params: Params) -> str | None:
    """What the warning says of an angle found in y1's values (none where its table declared it)."""
    if clocks.angle is None or params.sensor(INPUTS[0]).angle_resolution is not None:
        return None
    a, w = clocks.angle
    return (f"channel '{INPUTS[0]}' moves in steps of {a / w:.3g} rad/s, as a velocity differenced from a "
            f"{math.degrees(a):.3g} deg angle every {1e3 * w:.3g} ms does, whose noise (two rounded angles' "
            "difference) no white noise describes: the filter took the angle it was made from and ran again; "
            f"[sensors.{INPUTS[0]}] angle_resolution = {a:.6g} and window = {w:.6g} say so")


def _window(c: Clocks) -> int:
    from .kalman_noise import nis_window

    return nis_window(min(c.clocks.samples[INPUTS[0]][0].size, c.clocks.samples[INPUTS[1]][0].size))


def _check_own(clocks: OwnClocks, source: str) -> None:
    """Each recorded input's samples: finite, strictly increasing in time, at least two."""
    for name in clocks.own:
        t, v = clocks.samples[name]
        if t.shape != v.shape or t.size < 2:
            raise DataError(f"{source}: the recorded samples of channel '{name}' are fewer than two or of "
                            "mismatched shapes")  # fmt: skip
        bad = np.flatnonzero(~(np.isfinite(v) & np.isfinite(t)))
        if bad.size:
            raise DataError(f"{source}: channel '{name}' has a non-finite recorded sample at its sample "
                            f"{int(bad[0])}")  # fmt: skip
        if not np.all(np.diff(t) > 0):
            raise DataError(f"{source}: the recorded samples of channel '{name}' are not in increasing time order")


def run_kalman_method(time, wheel_velocity, torsion_bar_torque, motor_torque, params, *, method: str, smoother: bool,
                      restarts: Sequence[int] = (), source: str = "<memory>", recorded=None) -> Estimates:  # fmt: skip
    """The runner of the Kalman methods (:data:`~epslog.observers.methods.METHODS`): over the inputs' own samples
    where they came on clocks of their own (``recorded``), or where the file resampled them from rasters of their
    own (:func:`~epslog.observers.rasters.resampled_inputs`), else over the log as it is."""
    own = input_samples(time, wheel_velocity, torsion_bar_torque, motor_torque, recorded, restarts)[0]
    res = run_kalman_clocks(time, wheel_velocity, torsion_bar_torque, motor_torque, params, recorded=own,
                            smoother=smoother, restarts=restarts, source=source)  # fmt: skip
    return Estimates(time=res.time, driver_torque=res.driver_torque, shaft_velocity=res.shaft_velocity,
                     rack_force=res.rack_force, kappa5=np.full(res.time.shape, np.nan), method=method,
                     diagnostics={"noise": res.noise})  # fmt: skip


def clock_noise(time, wheel_velocity, torsion_bar_torque, motor_torque, params: Params, *,
                recorded: Mapping, restarts: Sequence[int] = (), source: str = "<memory>") -> KalmanNoise:  # fmt: skip
    """:func:`~epslog.observers.kalman.resolve_noise` of a log whose inputs came on clocks of their own."""
    from .kalman import _checked_signals, _segment_bounds, resolve_noise

    t, signals = _checked_signals(time, wheel_velocity, torsion_bar_torque, motor_torque, source=source)
    clocks = own_clocks(t, *signals, recorded)
    if clocks is None:
        return resolve_noise(t, *signals, params, restarts=restarts, source=source)
    _check_own(clocks, source)
    return resolve_clock_noise(Clocks(clocks=clocks, time=t, bounds=_segment_bounds(t.size, restarts)), params,
                               source=source)  # fmt: skip


def input_samples(time, wheel_velocity, torsion_bar_torque, motor_torque, recorded=None, restarts=()):
    """``(samples, how)``: the inputs' own samples and where they came from, ``"recorded"`` (the log's
    :attr:`~epslog.log.Log.recorded`), ``"resampled"`` (rebuilt from the file's rasters) or ``None`` (a log on
    one clock: no samples).

    A file that resampled its inputs onto one raster keeps its raster where
    a delay moved an input's time stamps (the reader then records that input
    on a clock of its own, as fine as the log's): the samples of every input
    are rebuilt from the values on the file's raster, the moved input's from
    its own time stamps, whatever the delay did to them.  Left as they are,
    the others would be the export's interpolated values, each mixing in the
    message after it.
    """
    from .clocks import recorded_inputs
    from .rasters import rebuilt_samples, resampled_inputs

    own = recorded_inputs(recorded)
    t = np.ascontiguousarray(time, dtype=np.float64)
    if not own:
        found = resampled_inputs(t, wheel_velocity, torsion_bar_torque, motor_torque, restarts)
        return (found, "resampled") if found else ({}, None)
    step = float(median(np.diff(t))) if t.size > 1 else math.nan
    fine = {k: v for k, v in own.items() if v[0].size > 1 and float(median(np.diff(v[0]))) <= (1 + STEP_TOLERANCE) * step}
    if not fine:
        return own, "recorded"
    values = dict(zip(INPUTS, (wheel_velocity, torsion_bar_torque, motor_torque)))
    found = {}
    for name in INPUTS:
        if name in own and name not in fine:
            continue
        tk, vk = own[name] if name in own else (t, values[name])
        tk = np.ascontiguousarray(tk, dtype=np.float64)
        cuts = np.searchsorted(tk, t[np.asarray(restarts, dtype=np.int64)]) if len(restarts) else ()
        rebuilt = rebuilt_samples(tk, np.ascontiguousarray(vk, dtype=np.float64), restarts=cuts)
        if rebuilt is not None:
            found[name] = rebuilt
    if not found:
        return own, "recorded"
    return {**own, **found}, "resampled"
