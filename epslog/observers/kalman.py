"""Kalman filter and Rauch-Tung-Striebel smoother for the unknown inputs T_d and F.

The methods ``kalman`` (causal, as an ECU would run it) and ``smoother``
(fixed-interval RTS smoother over each gap-free segment of the log, which only
an offline tool can run) estimate the same quantities as the paper's
observers from the same signals: ``y1`` (wheel velocity), ``y2`` (torque
sensor) and the known input ``T_m``.  ``docs/kalman.md`` has the derivation;
in short:

Model
    The plant (3) with ``tau = k_s (phi_s - phi_t)`` (the torque-sensor
    signal) as its third state, augmented with the unknown inputs as
    integrated random walks (``d^2 T_d/dt^2`` and ``d^2 F/dt^2`` white noise
    of densities ``q_d``, ``q_F``)::

        x = [omega_s, omega_t, tau, T_d, dT_d/dt, F, dF/dt]        (STATES)
        d omega_s/dt = (T_d - tau - d_s omega_s) / J_s
        d omega_t/dt = (tau + r_m T_m - d_m omega_t - r_t F) / J_t
        d tau/dt     = k_s (omega_s - omega_t)
        y = [omega_s, tau] + v

    ``T_m`` is held from each sample to the next (zero-order hold, as the
    ECU applies it), and its logged noise enters as process noise through
    the input column.

Discretization
    Exact at the actual step of every sample (zero-order hold; the matrix
    exponential, Van Loan's method for the noise), see
    :mod:`epslog.observers.kalman_kernels`.

Noise levels
    From the parameter file's ``[kalman]`` table; each key left out is
    derived from the log: the three sensor noises from the high-frequency
    residual of the channel, never below what its quantisation and
    differencing imply (:func:`sensor_noise`,
    :mod:`epslog.observers.kalman_noise`), then the two process noise
    densities by maximising the likelihood of the filter's innovations on
    the log (:func:`fit_process_noise`).  The result is checked against the
    innovations, channel by channel (:func:`consistent_noise`,
    :func:`monitored`): a sensor whose noise the model understates has it
    raised, with one warning.  Nothing is taken from reference or
    ground-truth channels.

Inputs on their own clocks
    Where the inputs came on clocks of their own (``Log.recorded``), or a
    file resampled them, or the wheel velocity is differenced from an
    angle, :mod:`epslog.observers.kalman_events` runs the same model over
    each sample at its own instant; this module is the single-clock case.

Steady state
    Where the step is within ``step_tolerance`` (10 %) of the segment's median
    step, the gain is that of the nominal step, and once the covariance
    recursion has converged to the solution of the discrete algebraic
    Riccati equation the constant steady-state gains are used (filter and
    smoother); elsewhere (after a restart, off-nominal steps) the full
    recursion runs, in Joseph form.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace

import numpy as np

from ..errors import DataError, ParameterError
from ..model import StateSpace, quasi_static_inputs
from ..numerics.fit import nelder_mead
from ..numerics.stats import median
from ..params import KalmanParams, Params, PlantParams

#: The states of the augmented model, in order (SI units: rad/s, rad/s, Nm, Nm, Nm/s, N, N/s).
STATES = (
    "wheel_velocity", "shaft_velocity", "torsion_bar_torque",
    "driver_torque", "driver_torque_rate", "rack_force", "rack_force_rate",
)  # fmt: skip
I_WS, I_WT, I_TAU, I_TD, I_DTD, I_F, I_DF = range(len(STATES))
NX = len(STATES)
#: The states of the model where ``y1`` is the steering-wheel angle (a velocity differenced from a quantised
#: angle, :mod:`epslog.observers.kalman_events`): :data:`STATES` and the angle [rad].
ANGLE_STATES = (*STATES, "wheel_angle")
I_PHI = NX

#: Relative deviation of a step from the segment's nominal step up to which the
#: nominal (steady-state) covariance and gains are used.
STEP_TOLERANCE = 0.10
#: Relative gain difference at which the covariance recursion is taken as converged.
CONVERGENCE_TOLERANCE = 1e-6
#: Initial covariance: this multiple of the steady-state prediction variance of each state.
INITIAL_VARIANCE_FACTOR = 100.0
#: Samples of the log the maximum-likelihood fit of the process noise uses at most.
FIT_SAMPLES = 20_000
#: Number of excerpts the fit takes from a log longer than ``FIT_SAMPLES`` ...
FIT_EXCERPTS = 4
#: ... the most active of this many candidates (spread evenly), as the torsion-bar torque's changes tell.
FIT_CANDIDATES = 16
#: Samples the sensor-noise estimate uses at most (in ``NOISE_EXCERPTS`` excerpts spread evenly).
NOISE_SAMPLES = 200_000
NOISE_EXCERPTS = 8
#: Start of each piece of the fit whose innovations are left out (the filter's start-up transient) [s];
#: at most a quarter of the piece.
FIT_BURN_IN = 0.5
#: Rounds of the consistency check (raise the noise of the channels out of bounds, fit again, check again).
CHECK_ROUNDS = 3


@dataclass(frozen=True)
class Raised:
    """A sensor noise level raised because the filter's innovations showed more (:func:`consistent_noise`).

    Attributes
    ----------
    key : str
        The ``[kalman]`` key: ``wheel_velocity_noise`` or ``torque_noise``.
    before, after : float
        The level first derived (or given) and the one used [channel unit].
    fraction : float
        Fraction of the windows of updates whose NIS was out of bounds.
    """

    key: str
    before: float
    after: float
    fraction: float


@dataclass(frozen=True, kw_only=True)
class KalmanNoise:
    """The noise levels a Kalman run used, and which of them came from the log.

    Attributes
    ----------
    wheel_velocity_noise : float
        Standard deviation of the y1 noise [rad/s].
    torque_noise : float
        Standard deviation of the y2 noise [Nm].
    motor_torque_noise : float
        Standard deviation of the T_m noise at the motor shaft [Nm].
    driver_torque_q : float
        Spectral density of ``d^2 T_d/dt^2`` [Nm^2/s^3].
    rack_force_q : float
        Spectral density of ``d^2 F/dt^2`` [N^2/s^3].
    derived : tuple of str
        The names of the values derived from the log (the others came from
        the parameter file).
    raised : tuple of Raised
        The sensor noise levels raised by the consistency check, and from what.
    wheel_angle_noise : float or None
        Where ``y1`` is a velocity differenced from a quantised angle and the
        model takes the angle it was made from (:data:`ANGLE_STATES`): the
        standard deviation of that angle's noise [rad], which is then y1's
        measurement noise in place of ``wheel_velocity_noise``; ``None``
        otherwise.
    """

    wheel_velocity_noise: float
    torque_noise: float
    motor_torque_noise: float
    driver_torque_q: float
    rack_force_q: float
    derived: tuple[str, ...] = ()
    raised: tuple[Raised, ...] = ()
    wheel_angle_noise: float | None = None

    @property
    def y1_noise(self) -> float:
        """The standard deviation of y1's measurement noise: the angle's where y1 is measured as one."""
        return self.wheel_velocity_noise if self.wheel_angle_noise is None else self.wheel_angle_noise

    @property
    def y1_key(self) -> str:
        """The name of the field :attr:`y1_noise` is."""
        return "wheel_velocity_noise" if self.wheel_angle_noise is None else "wheel_angle_noise"

    def to_params(self) -> KalmanParams:
        """These values as a ``[kalman]`` table (every key set)."""
        return KalmanParams(**{f.name: getattr(self, f.name) for f in fields(KalmanParams)})


@dataclass(frozen=True, kw_only=True)
class KalmanStats:
    """How a Kalman run went.

    Attributes
    ----------
    nominal_steps : tuple of float
        The nominal step of each gap-free segment [s].
    full_steps : int
        Samples that ran the full covariance recursion (the rest used the
        steady-state gains).
    exact_discretizations : int
        Off-nominal steps whose discretization was computed anew.
    log_likelihood : float
        Log-likelihood of the innovations (Gaussian, constant terms included).
    nis : ndarray, shape (2, w)
        The mean normalised innovation squared of y1 and y2 over each window
        of updates that the consistency check looked at (w = 0 where it
        did not run: noise levels passed in).
    """

    nominal_steps: tuple[float, ...]
    full_steps: int
    exact_discretizations: int
    log_likelihood: float
    nis: np.ndarray = field(default_factory=lambda: np.zeros((2, 0)))


@dataclass(eq=False, kw_only=True)
class KalmanResult:
    """Estimates of the Kalman filter or smoother, one value per sample.

    Attributes
    ----------
    time : ndarray, shape (n,)
        Sample times [s].
    driver_torque : ndarray, shape (n,)
        ``T_d_hat`` [Nm].
    shaft_velocity : ndarray, shape (n,)
        ``omega_t_hat`` [rad/s].
    rack_force : ndarray, shape (n,)
        ``F_hat`` [N].
    method : str
        ``"kalman"`` (filtered) or ``"smoother"`` (smoothed).
    noise : KalmanNoise
        The noise levels used.
    stats : KalmanStats
        Steady-state use and the likelihood.
    covariance : ndarray, shape (7, 7)
        Covariance of the *filtered* state at the last sample, in the order
        of :data:`STATES` (SI units squared).
    """

    time: np.ndarray
    driver_torque: np.ndarray
    shaft_velocity: np.ndarray
    rack_force: np.ndarray
    method: str
    noise: KalmanNoise
    stats: KalmanStats
    covariance: np.ndarray


@dataclass(frozen=True, kw_only=True)
class ContinuousModel:
    """The augmented continuous-time model ``dx/dt = A x + B T_m + G w``, ``y = H x + v``.

    Attributes
    ----------
    A : ndarray, shape (7, 7)
    B : ndarray, shape (7,)
        Input column of the motor torque (at the motor shaft).
    G : ndarray, shape (7, 2)
        Where the white noises driving ``d^2 T_d/dt^2`` and ``d^2 F/dt^2`` enter.
    H : ndarray, shape (2, 7)
        Measurement matrix: y1 = omega_s, y2 = tau.
    """

    A: np.ndarray
    B: np.ndarray
    G: np.ndarray
    H: np.ndarray


def continuous_model(plant: PlantParams, *, angle: bool = False) -> ContinuousModel:
    """The plant (3) in the states of :data:`STATES`, with T_d and F as integrated random walks.

    The plant's rows and the input and measurement columns are the entries of
    :class:`epslog.model.StateSpace`; the rows of the two random walks are
    this filter's own.  With ``angle``, the states of :data:`ANGLE_STATES`:
    the wheel's angle ``d phi_s/dt = omega_s`` as an eighth, which ``y1``
    measures in place of ``omega_s``.
    """
    plant_ss = StateSpace.from_plant(plant)
    plant_states = [I_WS, I_WT, I_TAU]
    nx = NX + 1 if angle else NX
    A = np.zeros((nx, nx))
    A[np.ix_(plant_states, plant_states)] = plant_ss.A
    A[np.ix_(plant_states, [I_TD, I_F])] = plant_ss.D
    A[I_TD, I_DTD] = 1.0
    A[I_F, I_DF] = 1.0
    B = np.zeros(nx)
    B[plant_states] = plant_ss.b
    G = np.zeros((nx, 2))
    G[I_DTD, 0] = 1.0
    G[I_DF, 1] = 1.0
    H = np.zeros((2, nx))
    H[:, plant_states] = plant_ss.C
    if angle:
        A[I_PHI, I_WS] = 1.0
        H[0, :] = 0.0
        H[0, I_PHI] = 1.0
    return ContinuousModel(A=A, B=B, G=G, H=H)


def discretize(model: ContinuousModel, noise: KalmanNoise, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact zero-order-hold discretization over a step ``h`` [s].

    Returns
    -------
    Phi : ndarray, shape (7, 7)
        ``expm(A h)``.
    Gam : ndarray, shape (7,)
        ``int_0^h expm(A s) ds B``, the column of the held ``T_m``.
    Qd : ndarray, shape (7, 7)
        Process noise covariance of the step: Van Loan's integral of the
        integrated-random-walk noise plus ``motor_torque_noise^2 Gam Gam'``.

    Notes
    -----
    Computed by :func:`~epslog.observers.kalman_kernels.discretize_exact`
    (scaling and squaring of a Taylor series), the same code the compiled
    pass uses off the nominal step.
    """
    from .kalman_kernels import discretize_exact

    nx = model.A.shape[0]
    phi, gam, qd = np.empty((nx, nx)), np.empty(nx), np.empty((nx, nx))
    discretize_exact(model.A, model.B, _gqg(model, noise), noise.motor_torque_noise**2, float(h), phi, gam, qd)
    return phi, gam, qd


def _gqg(model: ContinuousModel, noise: KalmanNoise) -> np.ndarray:
    """``G diag(q_d, q_F) G'``: the continuous process noise intensity [SI^2 / s]."""
    return np.ascontiguousarray(model.G @ np.diag([noise.driver_torque_q, noise.rack_force_q]) @ model.G.T)


@dataclass(frozen=True, kw_only=True)
class SteadyState:
    """The discretization at a nominal step and the steady state of its Riccati equation.

    Attributes
    ----------
    h : float
        The nominal step [s].
    Phi, Gam, Qd : ndarray
        Its discretization (see :func:`discretize`).
    R : ndarray, shape (2, 2)
        Measurement noise covariance.
    P_prior : ndarray, shape (7, 7)
        Stabilizing solution of the discrete algebraic Riccati equation: the
        steady-state covariance of the prediction.
    P_post : ndarray, shape (7, 7)
        Steady-state covariance after the measurement update.
    K : ndarray, shape (7, 2)
        Steady-state Kalman gain.
    S : ndarray, shape (2, 2)
        Steady-state innovation covariance.
    G : ndarray, shape (7, 7)
        Steady-state RTS smoother gain ``P_post Phi' inv(P_prior)``.
    """

    h: float
    Phi: np.ndarray
    Gam: np.ndarray
    Qd: np.ndarray
    R: np.ndarray
    P_prior: np.ndarray
    P_post: np.ndarray
    K: np.ndarray
    S: np.ndarray
    G: np.ndarray


def solve_steady_state(model: ContinuousModel, noise: KalmanNoise, h: float) -> SteadyState:
    """Discretize at ``h`` and solve the discrete algebraic Riccati equation.

    The Riccati equation is solved by the structure-preserving doubling
    algorithm (:func:`~epslog.observers.kalman_kernels.dare_doubling`);
    ``tests/test_kalman.py`` checks it against scipy's ``solve_discrete_are``.

    Raises
    ------
    ParameterError
        The Riccati equation has no stabilizing solution for these
        parameters and noise levels.
    """
    from .kalman_kernels import dare_doubling

    Phi, Gam, Qd = discretize(model, noise, h)
    H = model.H
    nx = Phi.shape[0]
    R = np.diag([noise.y1_noise**2, noise.torque_noise**2])
    P = np.empty((nx, nx))
    if dare_doubling(Phi, H, Qd, R, P) < 0 or not (np.all(np.isfinite(P)) and np.all(np.diag(P) > 0)):
        raise ParameterError(
            f"the Kalman model has no steady state at a step of {h:g} s with these parameters and noise levels"
        )
    S = H @ P @ H.T + R
    K = np.linalg.solve(S, H @ P).T
    IKH = np.eye(nx) - K @ H
    P_post = IKH @ P @ IKH.T + K @ R @ K.T
    P_post = 0.5 * (P_post + P_post.T)
    G = np.linalg.solve(P, Phi @ P_post).T
    return SteadyState(h=h, Phi=Phi, Gam=Gam, Qd=Qd, R=R, P_prior=P, P_post=P_post, K=K, S=S, G=G)


# --- noise levels from the log ----------------------------------------------


def sensor_noise(values: np.ndarray, *, bounds: Sequence[int], name: str, source: str,
                 floor: float | None = None) -> float:  # fmt: skip
    """Standard deviation of the white noise on a channel, from its high-frequency residual.

    The third difference of a sampled signal removes any smooth content (a
    signal with bandwidth well below the sample rate contributes
    ``h^3 x'''``) and multiplies white noise of variance ``s^2`` by
    ``C(6, 3) = 20``.  The estimate is the standard deviation of the third
    differences within each gap-free segment, over those within four robust
    (MAD) standard deviations of their median (so that fast transients do
    not count as noise), divided by ``sqrt(20)``.  It is never below
    ``floor``, what the channel's quantisation and differencing imply
    (:func:`~epslog.observers.kalman_noise.noise_floor`): a signal quieter
    than its resolution shows (almost) no residual, yet carries the noise
    of its rounding.

    Parameters
    ----------
    values : ndarray, shape (n,)
        The channel.
    bounds : sequence of int
        Segment boundaries ``[0, ..., n]`` (differences never span a gap).
    name, source : str
        Channel name and log, for the error message.
    floor : float, optional
        The least noise [channel unit]; by default that of the channel's
        quantisation step as measured from its values,
        ``q / sqrt(12)`` (:func:`~epslog.observers.kalman_noise.quantisation_step`).

    Raises
    ------
    DataError
        Fewer than 16 third differences, or a constant channel.
    """
    from .kalman_noise import quantisation_step

    pieces = [np.diff(values[a:b], 3) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= 4]
    d3 = np.concatenate(pieces) if pieces else np.empty(0)
    hint = f"; set kalman.{_NOISE_KEY[name]} in the parameter file"
    if d3.size < 16:
        raise DataError(f"{source}: too few samples to measure the noise of channel '{name}'{hint}")
    if not np.any(values != values[0]):
        raise DataError(f"{source}: channel '{name}' is constant, its noise cannot be measured{hint}")
    med = median(d3)
    mad = 1.4826 * median(np.abs(d3 - med))
    kept = d3[np.abs(d3 - med) <= 4.0 * mad] if mad > 0 else d3[d3 == med]
    sigma = float(np.sqrt(np.mean((kept - med) ** 2) / 20.0)) if kept.size else 0.0
    if floor is None:
        floor = quantisation_step(values) / np.sqrt(12.0)
    if not max(sigma, floor) > 0:  # a quiet, unquantised channel: the least step it shows
        steps = np.abs(np.diff(values))
        floor = float(np.min(steps[steps > 0])) / np.sqrt(12.0)
    return max(sigma, float(floor))


_NOISE_KEY = {
    "wheel_velocity": "wheel_velocity_noise",
    "torsion_bar_torque": "torque_noise",
    "motor_torque": "motor_torque_noise",
}
_SENSOR_KEYS = tuple(_NOISE_KEY.values())


def _segment_bounds(n: int, restarts: Sequence[int]) -> list[int]:
    return [0, *sorted({int(r) for r in restarts if 0 < int(r) < n}), n]


def _excerpts(bounds: list[int], budget: int, count: int) -> list[tuple[int, int]]:
    """Up to ``budget`` samples of the log for the fit: everything if it fits, else ``count`` pieces."""
    segments = [(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= 3]
    total = sum(b - a for a, b in segments)
    if total <= 1.5 * budget:
        return segments
    # `count` windows at evenly spaced positions of the concatenated segments
    size = budget // count
    cum = np.cumsum([0] + [b - a for a, b in segments])
    out = []
    for i in range(count):
        pos = int((i + 0.5) * total / count)
        j = int(np.searchsorted(cum, pos, side="right") - 1)
        a, b = segments[j]
        start = max(a, min(a + pos - int(cum[j]) - size // 2, b - size))
        out.append((start, min(b, start + size)))
    return out


def active_excerpts(bounds: list[int], score) -> list[tuple[int, int]]:
    """The fit's excerpts of a log (:data:`FIT_SAMPLES` at most): everything if it fits, else the
    :data:`FIT_EXCERPTS` of :data:`FIT_CANDIDATES` evenly spread candidates that ``score(a, b)`` rates highest.

    The densities are fitted where the driver and the road move the wheel:
    excerpts taken blindly from a long log can all fall where the car
    stands or cruises (or, in a log that repeats a manoeuvre, on one quiet
    phase of it), and a density fitted there is far too low for the
    manoeuvres, whose innovations the filter then cannot follow.
    """
    if sum(b - a for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= 3) <= 1.5 * FIT_SAMPLES:
        return _excerpts(bounds, FIT_SAMPLES, FIT_EXCERPTS)  # the whole log
    pieces = _excerpts(bounds, FIT_SAMPLES, FIT_CANDIDATES)
    size = FIT_SAMPLES // FIT_EXCERPTS
    candidates = []
    for a, b in pieces:  # each candidate widened to an excerpt's size, inside its segment
        j = int(np.searchsorted(bounds, a, side="right"))
        lo, hi = bounds[j - 1], bounds[j]
        start = max(lo, min((a + b) // 2 - size // 2, hi - size))
        candidates.append((start, min(hi, start + size)))
    ranked = sorted(range(len(candidates)), key=lambda i: -score(*candidates[i]))
    return sorted(candidates[i] for i in ranked[:FIT_EXCERPTS])


def torque_activity(y2: np.ndarray) -> float:
    """How much an excerpt's torsion-bar torque moves: the RMS of its changes over 10 samples [Nm]."""
    d = y2[10:] - y2[:-10]
    return float(np.sqrt(np.mean(d * d))) if d.size else 0.0


def fit_process_noise(
    time: np.ndarray,
    wheel_velocity: np.ndarray,
    torsion_bar_torque: np.ndarray,
    motor_torque: np.ndarray,
    plant: PlantParams,
    noise: KalmanNoise,
    *,
    fit: Sequence[str] = ("driver_torque_q", "rack_force_q"),
    restarts: Sequence[int] = (),
) -> KalmanNoise:
    """Maximum-likelihood process noise densities, given the sensor noise.

    The log-likelihood of the innovations of the filter (which the filter
    computes as it runs) is maximised over ``log10`` of the densities named
    in ``fit``: a coarse grid of three decades, relative to the scales
    ``sigma_y2^2 / h^3`` [Nm^2/s^3] and ``(sigma_y2 / r_t)^2 / h^3`` [N^2/s^3],
    then Nelder-Mead from its best point to a twentieth of a decade.  The
    likelihood is evaluated on the whole log up to :data:`FIT_SAMPLES`
    samples, else on :data:`FIT_EXCERPTS` excerpts where the wheel moves
    most (:func:`active_excerpts`), each filtered from the initial state, with the innovations of its first
    :data:`FIT_BURN_IN` seconds (the start-up transient, which the
    quasi-static initial state does not describe) left out.  This uses the
    measured channels only.

    Returns
    -------
    KalmanNoise
        ``noise`` with the fitted values (and their names added to ``derived``).
    """
    fit = tuple(fit)
    if not fit:
        return noise
    return _fit_noise(_slicer(time, wheel_velocity, torsion_bar_torque, motor_torque), int(np.shape(time)[0]), plant,
                      noise, fit=fit, restarts=restarts)  # fmt: skip


def _slicer(*arrays):
    """``read(a, b)``: the rows ``a:b`` of ``arrays`` as contiguous float64 arrays (what the noise excerpts read)."""
    arrays = [np.asarray(x) for x in arrays]
    return lambda a, b: tuple(np.ascontiguousarray(x[a:b], dtype=np.float64) for x in arrays)


@dataclass(eq=False)
class FitPieces:
    """The excerpts of a log that the noise fit and the consistency check filter, each from the initial state.

    Attributes
    ----------
    data : list of tuple of ndarray
        Each piece's time [s] and three signals.
    burn_in : list of int
        Each piece's first sample whose innovation counts (its start-up
        transient, from the quasi-static state, does not).
    h : float
        The pieces' median step [s]: the nominal step of their passes.
    """

    data: list
    burn_in: list
    h: float

    @classmethod
    def read(cls, read, n: int, restarts: Sequence[int]) -> FitPieces | None:
        """The pieces of a log of ``n`` samples whose rows ``a:b`` ``read(a, b)`` gives; ``None`` if none is long enough."""
        bounds = _segment_bounds(n, restarts)
        pieces = [(a, b) for a, b in active_excerpts(bounds, lambda a, b: torque_activity(read(a, b)[2]))
                  if b - a >= 16]  # fmt: skip
        if not pieces:
            return None
        data = [read(a, b) for a, b in pieces]
        h = median(np.concatenate([np.diff(x[0]) for x in data]), overwrite_input=True)
        burn_in = [max(1, min(int(np.searchsorted(x[0], x[0][0] + FIT_BURN_IN)), (b - a) // 4))
                   for x, (a, b) in zip(data, pieces)]  # fmt: skip
        return cls(data=data, burn_in=burn_in, h=h)

    def evaluate(self, model: ContinuousModel, plant: PlantParams, noise: KalmanNoise, *,
                 check: bool = False) -> tuple[float, np.ndarray]:  # fmt: skip
        """``(-2 log-likelihood, windows)``: the pieces' innovations under ``noise``, and (with ``check``) the mean
        NIS of each channel over each window of updates, shape (2, w) (see :mod:`.kalman_noise`).

        Raises
        ------
        ParameterError
            No steady state at the pieces' step.
        """
        from .kalman_noise import nis_window

        ss = solve_steady_state(model, noise, self.h)
        window = nis_window(min(len(x[0]) - skip for x, skip in zip(self.data, self.burn_in))) if check else 0
        total, windows = 0.0, []
        for x, skip in zip(self.data, self.burn_in):
            _, stats, _, nis = _forward(*x, model=model, ss=ss, noise=noise, plant=plant, smooth=False,
                                        lik_start=skip, nis_window=window)  # fmt: skip
            total += stats[2] + stats[3]
            windows.append(nis)
        return total, (np.concatenate(windows, axis=1) if check else np.empty((2, 0)))


def _fit_noise(read, n: int, plant: PlantParams, noise: KalmanNoise, *, fit: tuple[str, ...],
               restarts: Sequence[int]) -> KalmanNoise:  # fmt: skip
    """:func:`fit_process_noise` of a log of ``n`` samples whose rows ``a:b`` ``read(a, b)`` gives (t, y1, y2, T_m)."""
    pieces = FitPieces.read(read, n, restarts)
    if pieces is None:
        raise DataError(f"too few samples between gaps to fit kalman.{fit[0]}; set it in the parameter file")
    return fit_on_pieces(pieces, plant, noise, fit=fit)


def fit_on_pieces(pieces, plant: PlantParams, noise: KalmanNoise, *, fit: tuple[str, ...]) -> KalmanNoise:
    """The maximum-likelihood densities ``fit`` on ``pieces`` (:class:`FitPieces`, or the multi-rate pieces of
    :mod:`.kalman_events`: anything with ``h`` and ``evaluate``), the rest of ``noise`` kept."""
    h = pieces.h
    scale = {
        "driver_torque_q": noise.torque_noise**2 / h**3,
        "rack_force_q": (noise.torque_noise / plant.r_t) ** 2 / h**3,
    }
    model = continuous_model(plant)

    def with_values(theta):
        return replace(noise, **{k: float(scale[k] * 10.0**v) for k, v in zip(fit, theta)})

    def objective(theta):
        try:
            total, _ = pieces.evaluate(model, plant, with_values(np.clip(theta, -12.0, 4.0)))
        except ParameterError:
            return np.inf
        return total if np.isfinite(total) else np.inf

    grid = np.arange(-9.0, 0.1, 3.0)
    if len(fit) == 1:
        candidates = [np.array([g]) for g in grid]
    else:
        candidates = [np.array([g1, g2]) for g1 in grid for g2 in grid]
    values = [objective(c) for c in candidates]
    best = candidates[int(np.argmin(values))]
    theta, value = nelder_mead(objective, best, step=1.5, xatol=0.05, fatol=0.01, maxfev=120)
    if not value <= min(values):
        theta = best
    fitted = with_values(np.clip(theta, -12.0, 4.0))
    return replace(fitted, derived=tuple(dict.fromkeys((*noise.derived, *fit))))


def consistent_noise(pieces, plant: PlantParams, noise: KalmanNoise, *, fit: tuple[str, ...],
                     rounds: int = CHECK_ROUNDS) -> KalmanNoise:  # fmt: skip
    """``noise``, its sensor noise raised where the filter's innovations on ``pieces`` show more.

    Each round filters the pieces and tests each measured channel's
    windowed NIS (:func:`~epslog.observers.kalman_noise.inconsistent_channels`);
    a channel out of bounds has its noise variance multiplied by what its
    windows show, the densities ``fit`` are fitted again for the new sensor
    noise, and the next round checks the result; what was raised is in
    :attr:`KalmanNoise.raised`.

    Only where both densities are fitted (:func:`checked`): given densities
    may be what is off, and a sensor noise that was given is left as it is.
    """
    if not checked(noise):
        return noise
    model = continuous_model(plant)
    for _ in range(rounds):
        try:
            _, windows = pieces.evaluate(model, plant, noise, check=True)
        except ParameterError:
            return noise
        found = _inconsistent(windows, noise)
        if not found:
            break
        noise = raised_noise(noise, found)
        if fit:
            noise = fit_on_pieces(pieces, plant, noise, fit=fit)
    return noise


def checked(noise: KalmanNoise) -> bool:
    """Whether the consistency check applies: both densities fitted (the model then the likelihood's best, so
    that innovations out of bounds point at a sensor's noise)."""
    return "driver_torque_q" in noise.derived and "rack_force_q" in noise.derived


def _inconsistent(windows, noise: KalmanNoise):
    """The channel at fault (:func:`~epslog.observers.kalman_noise.inconsistent_channels`), if its noise was derived."""
    from .kalman_noise import inconsistent_channels

    return [f for f in inconsistent_channels(windows) if (noise.y1_key, "torque_noise")[f.channel] in noise.derived]


def raised_noise(noise: KalmanNoise, found) -> KalmanNoise:
    """``noise`` with the sensor noise of each channel of ``found`` (:class:`~.kalman_noise.Inconsistency`) raised
    by its factor (in variance), and the raise recorded (the first level, the last, the worst fraction)."""
    changes = {}
    record = {r.key: r for r in noise.raised}
    for f in found:
        key = (noise.y1_key, "torque_noise")[f.channel]
        before = getattr(noise, key)
        after = before * math.sqrt(f.factor)
        changes[key] = after
        old = record.get(key)
        record[key] = Raised(key=key, before=old.before if old else before, after=after,
                             fraction=max(f.fraction, old.fraction if old else 0.0))  # fmt: skip
    return replace(noise, **changes, raised=tuple(record.values()))


def resolve_noise(
    time: np.ndarray,
    wheel_velocity: np.ndarray,
    torsion_bar_torque: np.ndarray,
    motor_torque: np.ndarray,
    params: Params,
    *,
    restarts: Sequence[int] = (),
    source: str = "<memory>",
) -> KalmanNoise:
    """The noise levels of a run: the ``[kalman]`` values given, the others derived from the log.

    See :func:`sensor_noise` and :func:`fit_process_noise` for the derivation
    (it reads the measured channels only, never a reference).  On a long
    log the sensor noise is measured on :data:`NOISE_SAMPLES` samples in
    :data:`NOISE_EXCERPTS` excerpts spread over it.  The result is then
    checked against the filter's innovations (:func:`consistent_noise`).

    Raises
    ------
    DataError
        A noise level cannot be derived (a constant channel, too few
        samples); the message names the ``[kalman]`` key to set instead.
    """
    return noise_from_excerpts(_slicer(time, wheel_velocity, torsion_bar_torque, motor_torque),
                               int(np.shape(time)[0]), params, restarts=restarts, source=source)  # fmt: skip


def noise_from_excerpts(read, n: int, params: Params, *, restarts: Sequence[int] = (),
                        source: str = "<memory>") -> KalmanNoise:  # fmt: skip
    """:func:`resolve_noise` of a log of ``n`` samples read in excerpts, as a long log in blocks is.

    ``read(a, b)`` gives the rows ``a:b`` of the time [s] and the three
    signals (contiguous float64 arrays); only the excerpts the derivation
    uses are read (:data:`NOISE_EXCERPTS` and :data:`FIT_EXCERPTS` pieces
    on a long log), so the result is the same as on the whole arrays.
    """
    k = params.kalman
    bounds = _segment_bounds(n, restarts)
    # a long log is sampled: NOISE_EXCERPTS pieces of it, never across a gap
    pieces = _excerpts(bounds, NOISE_SAMPLES, NOISE_EXCERPTS)
    piece_bounds = np.concatenate([[0], np.cumsum([b - a for a, b in pieces])]).astype(int).tolist()
    data = [read(a, b) for a, b in pieces] if any(getattr(k, key) is None for key in _SENSOR_KEYS) else []
    step = median(np.concatenate([np.diff(x[0]) for x in data]), overwrite_input=True) if data else math.nan
    columns = {channel: (np.concatenate([x[i] for x in data]) if data else np.empty(0), piece_bounds, step)
               for i, channel in enumerate(_NOISE_KEY, start=1)}  # fmt: skip
    noise = measured_noise(columns, params, source=source)
    fit = tuple(key for key in ("driver_torque_q", "rack_force_q") if getattr(k, key) is None)
    fit_pieces = FitPieces.read(read, n, restarts) if n >= 16 else None
    if fit:
        if fit_pieces is None:
            raise DataError(f"{source}: too few samples between gaps to fit kalman.{fit[0]}; "
                            "set it in the parameter file")  # fmt: skip
        noise = fit_on_pieces(fit_pieces, params.plant, noise, fit=fit)
    return consistent_noise(fit_pieces, params.plant, noise, fit=fit) if fit_pieces is not None else noise


def measured_noise(columns: dict, params: Params, *, source: str) -> KalmanNoise:
    """The sensor noise of the three channels: the ``[kalman]`` value given, else measured from ``columns``.

    ``columns`` maps each channel to ``(values, bounds, step)``: its samples
    (excerpts, joined; ``bounds`` their boundaries) and their sample step
    [s] (the window of a differenced angle whose ``[sensors]`` table gives
    none).  Each measured level is floored at what the channel's
    quantisation and differencing imply
    (:func:`~epslog.observers.kalman_noise.noise_floor`).  The two
    densities get placeholders (1), for the fit to replace.
    """
    from .kalman_noise import noise_floor, quantisation_step

    k = params.kalman
    derived, values = [], {}
    for key, channel in zip(_SENSOR_KEYS, _NOISE_KEY):
        given = getattr(k, key)
        if given is not None:
            values[key] = float(given)
            continue
        x, bounds, step = columns[channel]
        floor = noise_floor(params.sensor(channel), measured_step=quantisation_step(x) if x.size else 0.0,
                            sample_step=step)  # fmt: skip
        values[key] = sensor_noise(x, bounds=bounds, name=channel, source=source, floor=floor)
        derived.append(key)
    return KalmanNoise(
        **values,
        driver_torque_q=1.0 if k.driver_torque_q is None else float(k.driver_torque_q),
        rack_force_q=1.0 if k.rack_force_q is None else float(k.rack_force_q),
        derived=tuple(derived),
    )


# --- the passes ---------------------------------------------------------------


def _initial_state(y1: float, y2: float, tm: float, plant: PlantParams) -> np.ndarray:
    """The quasi-static state of the observers' start (accelerations and rates zero)."""
    x = np.zeros(NX)
    x[I_WS] = y1
    x[I_WT] = y1
    x[I_TAU] = y2
    x[I_TD], x[I_F] = quasi_static_inputs(y1, y1, y2, tm, d_s=plant.d_s, d_m=plant.d_m, r_m=plant.r_m, r_t=plant.r_t)
    return x


def _raise_on_breakdown(count: int, t: np.ndarray, stats: np.ndarray) -> None:
    """Turn the compiled pass's error codes into exceptions."""
    if count == -3:
        raise ValueError(f"the model must have {NX} states")
    if count < 0:
        what = {-1: "the predicted covariance", -2: "the innovation covariance"}[count]
        raise ParameterError(
            f"the Kalman recursion broke down near t = {t[int(stats[4])]:.6g} s: {what} is no longer "
            "positive definite (check the [plant] and [kalman] values)"
        )


@dataclass(frozen=True, eq=False)
class _Scaled:
    """The filter's matrices in the scaled coordinates ``x = D xs`` of the compiled passes (see :func:`_forward`)."""

    d: np.ndarray
    args: tuple  # kalman_forward's arguments from ``a`` to ``sss``
    p0: np.ndarray
    sel: np.ndarray
    scale: np.ndarray
    g_t: np.ndarray
    tt0: np.ndarray


def _scaled(model, ss, noise, step_tolerance) -> _Scaled:
    from .kalman_kernels import taylor_terms

    # scaled coordinates x = D xs, D the steady-state prediction standard deviations
    d = np.sqrt(np.diag(ss.P_prior))
    di = 1.0 / d

    def sim(mat):  # D^-1 mat D
        return np.ascontiguousarray(di[:, None] * mat * d[None, :])

    def cov(mat):  # D^-1 mat D^-1
        return np.ascontiguousarray(di[:, None] * mat * di[None, :])

    a_s = sim(model.A)
    b_s = np.ascontiguousarray(di * model.B)
    gqg_s = cov(_gqg(model, noise))
    h_s = np.ascontiguousarray(model.H * d[None, :])
    phi_s = sim(ss.Phi)
    mm = np.zeros((NX + 1, NX + 1))
    mm[:NX, :NX] = a_s
    mm[:NX, NX] = b_s
    tt0 = np.empty((4, NX + 1, NX))
    taylor_terms(phi_s, np.ascontiguousarray(di * ss.Gam), mm, tt0)
    sel = np.array([I_TD, I_WT, I_F], dtype=np.int64)
    args = (a_s, b_s, gqg_s, noise.motor_torque_noise**2, h_s, ss.R, ss.h, step_tolerance,
            tt0, phi_s, cov(ss.Qd), np.ascontiguousarray(di[:, None] * ss.K), cov(ss.P_post), ss.S)  # fmt: skip
    return _Scaled(d=d, args=args, p0=np.diag(INITIAL_VARIANCE_FACTOR * np.diag(cov(ss.P_prior))), sel=sel,
                   scale=d[sel].copy(), g_t=np.ascontiguousarray(sim(ss.G).T), tt0=tt0)  # fmt: skip


def _forward(t, y1, y2, tm, *, model, ss, noise, plant, smooth, step_tolerance=STEP_TOLERANCE,
             conv_tol=CONVERGENCE_TOLERANCE, lik_start=1, nis_window=0):
    """Run the compiled passes over one gap-free segment.

    Returns ``(out, stats, p_last, nis)``: ``out`` of shape (3, m) holds the
    filtered (or, with ``smooth``, smoothed) T_d, omega_t and F; ``stats`` as
    :data:`~epslog.observers.kalman_kernels.STATS`; ``p_last`` the filtered
    covariance at the last sample (unscaled); ``nis`` the mean NIS of each
    channel over each full window of ``nis_window`` updates from
    ``lik_start`` on, shape (2, w) (w = 0 without ``nis_window``).
    """
    from .kalman_kernels import kalman_forward, rts_backward

    m = t.shape[0]
    sc = _scaled(model, ss, noise, step_tolerance)
    x0 = _initial_state(y1[0], y2[0], tm[0], plant) * (1.0 / sc.d)
    out = np.empty((3, m))
    xf = np.empty((m if smooth else 0, NX))
    flags = np.zeros(m if smooth else 0, dtype=np.int8)
    cap = 256 if smooth else 0
    gbuf, xpbuf = np.empty((cap, NX, NX)), np.empty((cap, NX))
    stats = np.zeros(5)
    p_last = np.empty((NX, NX))
    nis = np.zeros((2, (m - max(lik_start, 1)) // nis_window if nis_window > 0 else 0))
    gbuf, xpbuf, count = kalman_forward(t, y1, y2, tm, *sc.args, x0, sc.p0, conv_tol, sc.sel, sc.scale, smooth, out,
                                        xf, flags, gbuf, xpbuf, stats, p_last, lik_start, np.empty(NX),
                                        False, nis, max(nis_window, 1))  # fmt: skip
    _raise_on_breakdown(count, t, stats)
    if smooth:
        rts_backward(t, tm, ss.h, sc.tt0, xf, flags, gbuf, xpbuf, count, sc.g_t, sc.sel, sc.scale, out, np.empty(NX))
    d = sc.d
    return out, stats, d[:, None] * p_last * d[None, :], nis / max(nis_window, 1)


_NO_NIS = np.zeros((2, 0))


class KalmanStream:
    """The Kalman filter over the consecutive blocks of a gap-free log, its state carried from one to the next.

    What :func:`run_kalman` (``smoother=False``) computes over a log
    without restarts, for blocks that arrive one at a time: the filter's
    state and covariance at a block's last sample start the next block
    (whose first step the compiled pass takes from that sample), on the
    steady-state gain if the block before ended on it.  The estimates are
    then those of the whole run, bit for bit; where a block starts off the
    steady state (after off-nominal steps) they agree to round-off (the
    pass's cached discretization of an off-nominal step starts afresh).

    Parameters
    ----------
    params : Params
        Plant parameters.
    noise : KalmanNoise
        The noise levels (of the whole log: :func:`resolve_noise`).
    step : float
        The log's median step [s] (its nominal step).
    """

    def __init__(self, params: Params, noise: KalmanNoise, step: float, *, step_tolerance: float = STEP_TOLERANCE):
        self.plant = params.plant
        self.noise = noise
        self.scaled = _scaled(continuous_model(params.plant), solve_steady_state(continuous_model(params.plant),
                              noise, step), noise, step_tolerance)  # fmt: skip
        self.x = np.empty(NX)
        self.p = np.empty((NX, NX))
        self.last: tuple[float, float, float, float] | None = None

    def run(self, time, wheel_velocity, torsion_bar_torque, motor_torque) -> np.ndarray:
        """The filtered T_d, omega_t and F of the block's samples, shape (3, m)."""
        from .kalman_kernels import kalman_forward

        t, signals = _checked_signals(time, wheel_velocity, torsion_bar_torque, motor_torque, source="<block>")
        sc = self.scaled
        if self.last is None:
            x0, p0, skip = _initial_state(signals[0][0], signals[1][0], signals[2][0], self.plant) * (1.0 / sc.d), sc.p0, 0
        else:  # the pass starts at the last sample before the block
            t, signals = np.concatenate(([self.last[0]], t)), [np.concatenate(([v], x)) for v, x in
                                                                zip(self.last[1:], signals)]  # fmt: skip
            x0, p0, skip = self.x.copy(), self.p.copy(), 1
        m = t.shape[0]
        out, stats = np.empty((3, m)), np.zeros(5)
        empty = np.empty((0, NX, NX)), np.empty((0, NX))
        steady = skip == 1 and np.array_equal(p0, sc.args[12])  # the pass before ended on the steady-state gain
        _, _, count = kalman_forward(t, *signals, *sc.args, x0, p0, CONVERGENCE_TOLERANCE, sc.sel, sc.scale, False,
                                     out, np.empty((0, NX)), np.zeros(0, np.int8), *empty, stats, self.p, 1,
                                     self.x, steady, _NO_NIS, 1)  # fmt: skip
        _raise_on_breakdown(count, t, stats)
        self.last = (float(t[-1]), *(float(x[-1]) for x in signals))
        return out[:, skip:]


class SmootherStream:
    """The RTS smoother of a gap-free log over its blocks, in memory that does not grow with the log's length.

    The smoother needs the whole forward pass.  Rather than keeping it (7
    filtered states a sample), the forward pass keeps the filter's state,
    covariance and last sample at each block's start (:meth:`forward`, a few
    hundred bytes a block); the backward pass (:meth:`backward`, the blocks
    from the last to the first) runs the filter again over each block from
    there, keeping what the smoother needs for that block only, and smooths
    it from the smoothed state at its last sample, which the block after
    gave.  The cost is a second forward pass (about a third of the
    smoother's time); the estimates are those of :func:`run_kalman`
    (``smoother=True``) on a log without restarts, bit for bit where each
    block starts on the steady-state gain (as :class:`KalmanStream`).

    Parameters
    ----------
    params, noise, step
        As for :class:`KalmanStream`.
    """

    def __init__(self, params: Params, noise: KalmanNoise, step: float, *, step_tolerance: float = STEP_TOLERANCE):
        self.filter = KalmanStream(params, noise, step, step_tolerance=step_tolerance)
        self.checkpoints: list[tuple[np.ndarray, np.ndarray, tuple] | None] = []
        self.xs_next: np.ndarray | None = None  # the smoothed state at the last sample of the block to smooth

    def forward(self, time, wheel_velocity, torsion_bar_torque, motor_torque) -> None:
        """The forward pass over the next block (in time order)."""
        f = self.filter
        self.checkpoints.append(None if f.last is None else (f.x.copy(), f.p.copy(), f.last))
        f.run(time, wheel_velocity, torsion_bar_torque, motor_torque)

    def backward(self, index: int, time, wheel_velocity, torsion_bar_torque, motor_torque) -> np.ndarray:
        """The smoothed T_d, omega_t and F of block ``index`` (shape (3, m)); the blocks from the last to the first."""
        from .kalman_kernels import kalman_forward, rts_backward

        t, signals = _checked_signals(time, wheel_velocity, torsion_bar_torque, motor_torque, source="<block>")
        sc = self.filter.scaled
        checkpoint = self.checkpoints[index]
        if checkpoint is None:
            x0, p0, skip = _initial_state(*(x[0] for x in signals), self.filter.plant) * (1.0 / sc.d), sc.p0, 0
        else:  # from the filter's state at the last sample before the block
            x0, p0, last = checkpoint
            t, signals = np.concatenate(([last[0]], t)), [np.concatenate(([v], x)) for v, x in zip(last[1:], signals)]
            skip = 1
        m = t.shape[0]
        out, xf, flags = np.empty((3, m)), np.empty((m, NX)), np.zeros(m, dtype=np.int8)
        gbuf, xpbuf, stats = np.empty((256, NX, NX)), np.empty((256, NX)), np.zeros(5)
        steady = skip == 1 and np.array_equal(p0, sc.args[12])
        gbuf, xpbuf, count = kalman_forward(t, *signals, *sc.args, x0.copy(), p0.copy(), CONVERGENCE_TOLERANCE, sc.sel,
                                            sc.scale, True, out, xf, flags, gbuf, xpbuf, stats, np.empty((NX, NX)), 1,
                                            np.empty(NX), steady, _NO_NIS, 1)  # fmt: skip
        _raise_on_breakdown(count, t, stats)
        if self.xs_next is not None:
            xf[-1] = self.xs_next
        xs_first = np.empty(NX)
        rts_backward(t, signals[2], sc.args[6], sc.tt0, xf, flags, gbuf, xpbuf, count, sc.g_t, sc.sel, sc.scale, out,
                     xs_first)  # fmt: skip
        self.xs_next = xs_first if skip else None
        return out[:, skip:]


def run_kalman(
    time: np.ndarray,
    wheel_velocity: np.ndarray,
    torsion_bar_torque: np.ndarray,
    motor_torque: np.ndarray,
    params: Params,
    *,
    smoother: bool = False,
    restarts: Sequence[int] = (),
    noise: KalmanNoise | None = None,
    step_tolerance: float = STEP_TOLERANCE,
    steady_state: bool = True,
    source: str = "<memory>",
) -> KalmanResult:
    """Run the Kalman filter (``smoother=False``) or the RTS smoother over sampled signals.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Sample times [s], strictly increasing (need not be regular).
    wheel_velocity : ndarray, shape (n,)
        y1 [rad/s].
    torsion_bar_torque : ndarray, shape (n,)
        y2 [Nm].
    motor_torque : ndarray, shape (n,)
        T_m at the motor shaft [Nm], held from each sample to the next.
    params : Params
        Plant parameters and the ``[kalman]`` table.
    smoother : bool
        Run the fixed-interval RTS smoother over each segment (non-causal)
        instead of returning the causal filtered estimates.
    restarts : sequence of int
        Sample indices after a gap: the filter restarts there from its initial
        state and covariance, and the smoother does not smooth across.
    noise : KalmanNoise, optional
        Noise levels to use as they are; by default :func:`resolve_noise`
        (``[kalman]`` values, the rest derived from the log).
    step_tolerance : float
        Relative deviation of a step from the segment's median step up to
        which the nominal step's covariance and (once converged) steady-state
        gains are used.
    steady_state : bool
        Use the steady-state gains once the covariance recursion has
        converged (the default); ``False`` runs the full recursion at every
        sample (slower, same result to within the convergence tolerance; for
        checks).
    source : str
        Name of the log, for error messages.

    Returns
    -------
    KalmanResult

    Raises
    ------
    DataError
        A signal holds a non-finite value, or the noise cannot be derived.
    ParameterError
        No steady state exists for the parameters and noise levels.
    """
    t, (y1, y2, tm) = _checked_signals(time, wheel_velocity, torsion_bar_torque, motor_torque, source=source)
    if noise is not None:
        return run_resolved(t, y1, y2, tm, params, noise=noise, smoother=smoother, restarts=restarts,
                            step_tolerance=step_tolerance, steady_state=steady_state, monitor=False, source=source)
    noise = resolve_noise(t, y1, y2, tm, params, restarts=restarts, source=source)
    res = run_resolved(t, y1, y2, tm, params, noise=noise, smoother=smoother, restarts=restarts,
                       step_tolerance=step_tolerance, steady_state=steady_state, source=source)  # fmt: skip
    warn_raised(res.noise, source)
    return res


def run_resolved(t, y1, y2, tm, params: Params, *, noise: KalmanNoise, smoother: bool = False,
                 restarts: Sequence[int] = (), step_tolerance: float = STEP_TOLERANCE, steady_state: bool = True,
                 monitor: bool = True, source: str = "<memory>") -> KalmanResult:  # fmt: skip
    """:func:`run_kalman` with noise levels resolved (:func:`resolve_noise`), checked by the consistency monitor
    where ``monitor`` (and :func:`checked`), without a warning (the caller gives it: :func:`warn_raised`)."""
    n = t.shape[0]
    bounds = _segment_bounds(n, restarts)
    monitor = monitor and checked(noise)
    model, h_all, window = continuous_model(params.plant), _log_step(t, bounds, source=source), _window(n) * monitor
    (est, stats, p_last), noise = monitored(
        lambda noise: _run_segments(t, y1, y2, tm, bounds, model=model, noise=noise, plant=params.plant, h_all=h_all,
                                    smoother=smoother, step_tolerance=step_tolerance, steady_state=steady_state,
                                    nis_window=window),
        noise, lambda raised: _refit(raised, _slicer(t, y1, y2, tm), n, params.plant, restarts), monitor=monitor,
    )  # fmt: skip
    return KalmanResult(time=t, driver_torque=est[0], shaft_velocity=est[1], rack_force=est[2],
                        method="smoother" if smoother else "kalman", noise=noise, stats=stats,
                        covariance=p_last)  # fmt: skip


def monitored(run, noise: KalmanNoise, refit, *, monitor: bool):
    """``(run(noise), noise)``, the run checked for consistency and run again where it was not.

    ``run(noise)`` gives ``(est, stats, p_last)``, ``stats.nis`` the windowed
    NIS of each channel; a channel out of bounds
    (:func:`~epslog.observers.kalman_noise.inconsistent_channels`) has its
    noise raised, ``refit(noise)`` fits the densities again for it, and the
    run is repeated, up to :data:`CHECK_ROUNDS` times.  Without ``monitor``
    (noise levels passed in, to be used as they are), one run.  As for
    :func:`consistent_noise`, only a derived sensor noise is raised.
    """
    for round_ in range(CHECK_ROUNDS + 1):
        result = run(noise)
        found = _inconsistent(result[1].nis, noise) if monitor else []
        if not found or round_ == CHECK_ROUNDS:
            break
        # the excerpts the noise came from did not show it: raise it, fit again, run again
        noise = refit(raised_noise(noise, found))
    return result, noise


def _window(updates: int) -> int:
    from .kalman_noise import nis_window

    return nis_window(updates)


def _refit(noise: KalmanNoise, read, n: int, plant: PlantParams, restarts) -> KalmanNoise:
    """``noise`` with the densities it derived fitted again (after its sensor noise was raised)."""
    fit = tuple(k for k in ("driver_torque_q", "rack_force_q") if k in noise.derived)
    return _fit_noise(read, n, plant, noise, fit=fit, restarts=restarts) if fit else noise


def warn_raised(noise: KalmanNoise, source: str, *, angle: str | None = None) -> None:
    """One :class:`~epslog.errors.InconsistentNoiseWarning` naming the channels whose noise was raised, if any
    (``angle``: what was done where y1 turned out a velocity differenced from an angle, said first)."""
    if not noise.raised and angle is None:
        return
    import warnings

    from ..errors import InconsistentNoiseWarning

    channel = {**{v: k for k, v in _NOISE_KEY.items()}, "wheel_angle_noise": "wheel_velocity"}
    unit = {"wheel_velocity_noise": "rad/s", "torque_noise": "Nm", "wheel_angle_noise": "rad (of the angle it was "
            "differenced from)"}  # fmt: skip
    parts = [f"channel '{channel[r.key]}': its innovations ran above the noise model's bounds in "
             f"{100 * r.fraction:.0f} % of the windows, so its noise was raised from {r.before:.3g} to "
             f"{r.after:.3g} {unit[r.key]} and the filter run again" for r in noise.raised]  # fmt: skip
    keys = ", ".join(f"[sensors.{channel[r.key]}]" + ("" if r.key == "wheel_angle_noise" else f" or kalman.{r.key}")
                     for r in noise.raised)  # fmt: skip
    hint = f" (describe the sensor in {keys} to set its noise; docs/kalman.md)" if keys else " (docs/kalman.md)"
    warnings.warn(f"{source}: Kalman filter: {'; '.join(([angle] if angle else []) + parts)}{hint}",
                  InconsistentNoiseWarning, stacklevel=3)  # fmt: skip


def _run_segments(t, y1, y2, tm, bounds, *, model, noise, plant, h_all, smoother, step_tolerance, steady_state,
                  nis_window=0):  # fmt: skip
    """The compiled passes over each gap-free segment ``bounds[i]:bounds[i + 1]``.

    Segments with one nominal step share its steady state.  Returns
    ``(est, stats, p_last)``: the estimates T_d, omega_t, F, shape (3, n);
    the :class:`KalmanStats` of the run (with the windowed NIS of every
    segment, if ``nis_window``); the filtered covariance at the last
    sample, shape (7, 7).
    """
    cache: dict[float, SteadyState] = {}
    est = np.empty((3, t.shape[0]))
    nominal, full, exact, quad, logdet, updates, windows = [], 0, 0, 0.0, 0.0, 0, []
    for a, b in zip(bounds[:-1], bounds[1:]):
        h0 = _nominal_step(t[a:b], h_all, step_tolerance=step_tolerance)
        if h0 not in cache:
            cache[h0] = solve_steady_state(model, noise, h0)
        est[:, a:b], st, p_last, nis = _forward(t[a:b], y1[a:b], y2[a:b], tm[a:b], model=model, ss=cache[h0],
                                                noise=noise, plant=plant, smooth=smoother,
                                                step_tolerance=step_tolerance, nis_window=nis_window,
                                                conv_tol=CONVERGENCE_TOLERANCE if steady_state else -1.0)  # fmt: skip
        nominal.append(h0)
        full += int(st[0])
        exact += int(st[1])
        quad += st[2]
        logdet += st[3]
        updates += int(st[4])
        windows.append(nis)
    loglik = -0.5 * (quad + logdet + updates * 2 * np.log(2 * np.pi))
    stats = KalmanStats(nominal_steps=tuple(nominal), full_steps=full, exact_discretizations=exact,
                        log_likelihood=float(loglik), nis=np.concatenate(windows, axis=1))  # fmt: skip
    return est, stats, p_last


def _checked_signals(time, wheel_velocity, torsion_bar_torque, motor_torque, *, source):
    """``(t, (y1, y2, T_m))`` as contiguous float64 arrays of one shape (n,), every value finite.

    Raises
    ------
    ValueError
        The shapes differ.
    DataError
        A non-finite value (the message names the channel and the row).
    """
    t = np.ascontiguousarray(time, dtype=np.float64)
    signals = {
        "wheel_velocity": np.ascontiguousarray(wheel_velocity, dtype=np.float64),
        "torsion_bar_torque": np.ascontiguousarray(torsion_bar_torque, dtype=np.float64),
        "motor_torque": np.ascontiguousarray(motor_torque, dtype=np.float64),
    }
    n = t.shape[0]
    for name, x in {"time": t, **signals}.items():
        if x.shape != (n,):
            raise ValueError("time and the three signals must have the same shape (n,)")
        bad = np.flatnonzero(~np.isfinite(x))
        if bad.size:
            raise DataError(f"{source}: channel '{name}' has a non-finite value at row {int(bad[0])}")
    return t, tuple(signals.values())


def _log_step(t: np.ndarray, bounds: list[int], *, source: str) -> float:
    """The median step of the log within its gap-free segments [s] (1 ms if no segment has two samples)."""
    steps = [np.diff(t[a:b]) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= 2]
    h_all = median(np.concatenate(steps), overwrite_input=True) if steps else 1e-3
    if steps and not h_all > 0:
        raise DataError(f"{source}: time is not strictly increasing")
    return h_all


def _nominal_step(t: np.ndarray, h_all: float, *, step_tolerance: float) -> float:
    """A segment's nominal step [s]: the log's median step if the segment's is within the tolerance of it.

    So that segments at one sample rate share one steady state.
    """
    h_seg = median(np.diff(t), overwrite_input=True) if t.shape[0] >= 2 else h_all
    return h_all if abs(h_seg - h_all) <= step_tolerance * h_all else h_seg


def warm_up() -> None:
    """Load (or, the first time, compile) the compiled loops of both methods, e.g. in a worker initializer.

    Runs the filter and the smoother over a few samples with fixed noise
    levels, so that nothing is derived from the (meaningless) signals.
    """
    n = 8
    t = np.arange(n) * 1e-3
    z = np.zeros(n)
    noise = KalmanNoise(wheel_velocity_noise=1e-3, torque_noise=1e-3, motor_torque_noise=1e-3,
                        driver_torque_q=1.0, rack_force_q=1.0)  # fmt: skip
    from ..params import default_params
    from .kernels import blas_probe_answered_no

    with blas_probe_answered_no():  # the compiled loops use no BLAS: numba need not import scipy.linalg
        for smoother in (False, True):
            run_kalman(t, z, z, z, default_params(), noise=noise, smoother=smoother)
