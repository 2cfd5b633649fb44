"""The column-EPS plant of eqs. (1a), (1b), (2), (3), written once.

The plant is two inertias coupled by the torsion bar of the torque sensor
(``docs/model.md``).  Here it is in the coordinates the Kalman filter and the
observers use: the state ``x = [omega_s, omega_t, tau]`` with
``tau = k_s (phi_s - phi_t)`` the torque-sensor signal, the unknown inputs
``w = [T_d, F]`` and the known input ``T_m`` (motor torque at the motor
shaft)::

    J_s d(omega_s)/dt = T_d - tau - d_s omega_s                       (1a)
    J_t d(omega_t)/dt = tau + r_m T_m - d_m omega_t - r_t F           (1b)
    J_t = I_c + r_m^2 I_m + r_t^2 m                                    (2)
    d tau/dt = k_s (omega_s - omega_t)                                 (13)
    y = [y1, y2] = [omega_s, tau]                                      (3)

Two forms of the same equations:

* :class:`StateSpace`, the matrices ``A, b, D, C`` of
  ``dx/dt = A x + b T_m + D w``, ``y = C x`` (the Kalman filter builds its
  augmented model from them);
* plain functions of arrays or scalars (:func:`wheel_acceleration`,
  :func:`shaft_acceleration`, :func:`torsion_rate`, ...), which numpy
  evaluates over whole logs (identification of the plant parameters fits
  these equations) and which numba compiles inside a kernel, e.g.
  ``numba.njit(inline="always")(model.wheel_acceleration)`` in
  :mod:`epslog.sim.plant`.

The functions take the plant parameters as ordinary (positional or keyword)
parameters, not keyword-only ones: numba cannot compile a function with
keyword-only parameters.  Call them with the parameters by keyword.  Each
expression is written in one fixed order of operations, which the compiled
simulator relies on to reproduce its results exactly; keep it when editing.

This module imports numpy only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

#: The states of :class:`StateSpace`, in order (units: rad/s, rad/s, Nm).
STATES = ("wheel_velocity", "shaft_velocity", "torsion_bar_torque")
#: The unknown inputs, the columns of :attr:`StateSpace.D` (units: Nm, N).
UNKNOWN_INPUTS = ("driver_torque", "rack_force")
#: The measurements, the rows of :attr:`StateSpace.C` (units: rad/s, Nm).
OUTPUTS = ("wheel_velocity", "torsion_bar_torque")
#: Velocity of the intermediate shaft [rad/s] over which the rack's Coulomb friction changes sign
#: (the width of the ``tanh`` in :func:`rack_friction`).
FRICTION_VELOCITY = 0.005
#: The plant parameters each equation depends on (keys of ``[plant]``, J_t from eq. (2)).
WHEEL_PARAMETERS = ("J_s", "d_s")
SHAFT_PARAMETERS = ("J_t", "d_m", "r_m", "r_t")
TORSION_PARAMETERS = ("k_s",)


def shaft_inertia(I_c, I_m, m, r_m, r_t):
    """Inertia of the lower column seen at the intermediate shaft, eq. (2) [kg m^2].

    Parameters
    ----------
    I_c : float or ndarray
        Intermediate shaft inertia [kg m^2].
    I_m : float or ndarray
        Motor shaft inertia [kg m^2].
    m : float or ndarray
        Rack mass [kg].
    r_m : float or ndarray
        Gear ratio from the motor shaft to the intermediate shaft [-].
    r_t : float or ndarray
        Pinion radius [m].

    Returns
    -------
    float or ndarray
        ``J_t = I_c + r_m^2 I_m + r_t^2 m``.
    """
    return I_c + r_m**2 * I_m + r_t**2 * m


def torsion_torque(phi_s, phi_t, k_s):
    """Torque of the torsion bar, the torque-sensor signal ``tau = k_s (phi_s - phi_t)`` [Nm].

    Parameters
    ----------
    phi_s, phi_t : float or ndarray, shape (n,)
        Steering-wheel and intermediate-shaft angles [rad].
    k_s : float
        Torsion bar stiffness [Nm/rad].
    """
    return k_s * (phi_s - phi_t)


def torsion_rate(omega_s, omega_t, k_s):
    """Rate of the torque-sensor signal, eq. (13): ``d tau/dt = k_s (omega_s - omega_t)`` [Nm/s].

    Parameters
    ----------
    omega_s, omega_t : float or ndarray, shape (n,)
        Steering-wheel and intermediate-shaft velocities [rad/s].
    k_s : float
        Torsion bar stiffness [Nm/rad].
    """
    return k_s * (omega_s - omega_t)


def wheel_acceleration(omega_s, tau, T_d, J_s, d_s):
    """Steering-wheel acceleration of eq. (1a): ``(T_d - tau - d_s omega_s) / J_s`` [rad/s^2].

    Parameters
    ----------
    omega_s : float or ndarray, shape (n,)
        Steering-wheel velocity [rad/s].
    tau : float or ndarray, shape (n,)
        Torsion bar torque ``k_s (phi_s - phi_t)`` [Nm].
    T_d : float or ndarray, shape (n,)
        Driver torque [Nm].
    J_s : float
        Steering wheel and upper column inertia [kg m^2].
    d_s : float
        Column damping [Nm s/rad].
    """
    return (T_d - tau - d_s * omega_s) / J_s


def shaft_acceleration(omega_t, tau, T_m, F, J_t, d_m, r_m, r_t):
    """Intermediate-shaft acceleration of eq. (1b): ``(tau + r_m T_m - d_m omega_t - r_t F) / J_t`` [rad/s^2].

    Parameters
    ----------
    omega_t : float or ndarray, shape (n,)
        Intermediate-shaft velocity [rad/s].
    tau : float or ndarray, shape (n,)
        Torsion bar torque [Nm].
    T_m : float or ndarray, shape (n,)
        Motor torque at the motor shaft [Nm].
    F : float or ndarray, shape (n,)
        Rack force [N].
    J_t : float
        Inertia at the intermediate shaft, eq. (2) [kg m^2].
    d_m : float
        Shaft and motor damping, at the shaft [Nm s/rad].
    r_m : float
        Gear ratio motor to shaft [-].
    r_t : float
        Pinion radius [m].
    """
    return (tau + r_m * T_m - d_m * omega_t - r_t * F) / J_t


def rack_friction(omega_t, F_c):
    """Coulomb friction of the rack, as a force at the rack opposing its motion [N].

    ``F_c tanh(omega_t / FRICTION_VELOCITY)``: a sign function smoothed over
    a few mrad/s, so that the simulator's integrator sees a continuous force.
    It adds to the rack force ``F`` in eq. (1b).

    Parameters
    ----------
    omega_t : float or ndarray, shape (n,)
        Intermediate-shaft velocity [rad/s].
    F_c : float
        Friction force [N], ``>= 0``.
    """
    return F_c * np.tanh(omega_t / FRICTION_VELOCITY)


def quasi_static_inputs(omega_s, omega_t, tau, T_m, d_s, d_m, r_m, r_t):
    """The unknown inputs that make both accelerations zero: the observers' initial state.

    Parameters
    ----------
    omega_s, omega_t : float or ndarray, shape (n,)
        Steering-wheel and intermediate-shaft velocities [rad/s].
    tau : float or ndarray, shape (n,)
        Torsion bar torque [Nm].
    T_m : float or ndarray, shape (n,)
        Motor torque at the motor shaft [Nm].
    d_s, d_m, r_m, r_t : float
        Plant parameters (see :func:`wheel_acceleration`, :func:`shaft_acceleration`).

    Returns
    -------
    T_d : float or ndarray
        ``d_s omega_s + tau`` [Nm], which zeroes (1a).
    F : float or ndarray
        ``(tau + r_m T_m - d_m omega_t) / r_t`` [N], which zeroes (1b).
    """
    return d_s * omega_s + tau, (tau + r_m * T_m - d_m * omega_t) / r_t


@dataclass(frozen=True, kw_only=True, eq=False)
class StateSpace:
    """The plant as ``dx/dt = A x + b T_m + D w``, ``y = C x``.

    ``x = [omega_s, omega_t, tau]`` (:data:`STATES`), ``w = [T_d, F]``
    (:data:`UNKNOWN_INPUTS`), ``y = [y1, y2]`` (:data:`OUTPUTS`); SI units.

    Attributes
    ----------
    A : ndarray, shape (3, 3)
        State matrix [1/s in the velocity rows' velocity columns; 1/(kg m^2)
        in their ``tau`` column; Nm/rad in the ``tau`` row].
    b : ndarray, shape (3,)
        Column of the motor torque ``T_m`` [1/(kg m^2)]: ``r_m / J_t`` in the
        ``omega_t`` row.
    D : ndarray, shape (3, 2)
        Columns of ``T_d`` [1/(kg m^2)] and ``F`` [m/(kg m^2)].
    C : ndarray, shape (2, 3)
        Measurement matrix [-]: ``y1 = omega_s``, ``y2 = tau``.
    """

    A: np.ndarray
    b: np.ndarray
    D: np.ndarray
    C: np.ndarray

    @classmethod
    def from_plant(cls, plant: Any) -> StateSpace:
        """The matrices of a :class:`~epslog.params.PlantParams` (or any object with its attributes and ``J_t``)."""
        p = plant
        J_t = p.J_t
        A = np.zeros((3, 3))
        A[0, 0] = -p.d_s / p.J_s
        A[0, 2] = -1.0 / p.J_s
        A[1, 1] = -p.d_m / J_t
        A[1, 2] = 1.0 / J_t
        A[2, 0] = p.k_s
        A[2, 1] = -p.k_s
        b = np.zeros(3)
        b[1] = p.r_m / J_t
        D = np.zeros((3, 2))
        D[0, 0] = 1.0 / p.J_s
        D[1, 1] = -p.r_t / J_t
        C = np.zeros((2, 3))
        C[0, 0] = 1.0
        C[1, 2] = 1.0
        for a in (A, b, D, C):
            a.flags.writeable = False
        return cls(A=A, b=b, D=D, C=C)

    def derivative(self, x: np.ndarray, T_m: np.ndarray, w: np.ndarray) -> np.ndarray:
        """``A x + b T_m + D w``.

        Parameters
        ----------
        x : ndarray, shape (3,) or (3, n)
            States [rad/s, rad/s, Nm].
        T_m : float or ndarray, shape (n,)
            Motor torque [Nm].
        w : ndarray, shape (2,) or (2, n)
            ``[T_d, F]`` [Nm, N].

        Returns
        -------
        ndarray, the shape of ``x``
            ``[d omega_s/dt, d omega_t/dt, d tau/dt]`` [rad/s^2, rad/s^2, Nm/s].
        """
        x = np.asarray(x, dtype=np.float64)
        w = np.asarray(w, dtype=np.float64)
        bt = self.b if x.ndim == 1 else self.b[:, None]
        return self.A @ x + bt * np.asarray(T_m, dtype=np.float64) + self.D @ w

    def output(self, x: np.ndarray) -> np.ndarray:
        """``C x``: ``[y1, y2]`` [rad/s, Nm] of states of shape (3,) or (3, n)."""
        return self.C @ np.asarray(x, dtype=np.float64)
