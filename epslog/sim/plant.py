"""Compiled closed-loop simulation of the column EPS: plant (1), tyre (25), ECU, driver.

The plant (1a)-(1b) is integrated with classical Runge-Kutta (RK4) at
``nsub`` substeps per sensor sample, so the fine step is about 0.1 ms at the
1 kHz sample rate.  Around it:

* the rack force comes from the tyre spring-damper (25),
  ``F = d r_t omega_t + k(t) r_t phi_t``;
* the driver is a PID steering controller on the wheel angle with a
  first-order neuromuscular lag ``tau_d`` and a torque limit, so that ``T_d``
  tracks a reference angle with a bounded rate;
* the ECU runs at the sample rate: from the *measured* torque-sensor signal and
  motor velocity it computes a boost-curve assist and an active damping term,
  and holds the motor torque constant until the next sample (zero-order hold),
  as a production EPS does.

Random sensor noise is drawn outside (from a seeded ``numpy.random.Generator``)
and passed in, so this kernel is deterministic.  What the ECU reads of the
torque sensor (its offset, noise and step) is the sensor of the logged
``torsion_bar_torque`` channel; how that channel reaches the log (its rate,
delay, clock) is the logger's and does not enter the loop
(:mod:`epslog.sim.recording`).
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .. import model

#: Order of the constants in the packed array ``c`` of :func:`simulate_closed_loop`.
SIM_CONSTANTS = (
    "J_s", "d_s", "k_s", "J_t", "d_m", "r_t", "r_m", "d_tyre",
    "Kp", "Ki", "Kd", "tau_d", "Td_max", "tau0", "c_damp", "Tm_max", "q_y2", "F_c", "tau_release", "y2_offset",
)  # fmt: skip

# The plant's equations are those of epslog.model, compiled into the loop.  numba's cache keys a kernel on its
# own file only: after editing epslog/model.py, delete epslog/sim/__pycache__/*.nbi so that the loop is rebuilt.
_torsion_torque = numba.njit(inline="always")(model.torsion_torque)
_wheel_acceleration = numba.njit(inline="always")(model.wheel_acceleration)
_shaft_acceleration = numba.njit(inline="always")(model.shaft_acceleration)
_rack_friction = numba.njit(inline="always")(model.rack_friction)


@numba.njit(cache=True, inline="always")
def _tyre_force(om_t, phi_t, k_tyre, d_tyre, r_t):
    """Rack force of the spring-damper tyre (25), ``d r_t omega_t + k r_t phi_t`` [N]."""
    return d_tyre * r_t * om_t + k_tyre * r_t * phi_t


@numba.njit(cache=True, inline="always")
def _deriv(x, Td_cmd, Tm, k_tyre, hands, c):
    """Time derivative of [phi_s, omega_s, phi_t, omega_t, T_d, integral].

    With the hands off (``hands`` 0) the driver's torque decays to zero with
    the release time constant; the friction of the rack adds to the tyre's
    force at the pinion.
    """
    J_s, d_s, k_s, J_t, d_m, r_t, r_m, d_tyre = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    tau_d, F_c, tau_release = c[11], c[17], c[18]
    phi_s, om_s, phi_t, om_t, Td = x[0], x[1], x[2], x[3], x[4]
    tors = _torsion_torque(phi_s, phi_t, k_s=k_s)
    F = _tyre_force(om_t, phi_t, k_tyre, d_tyre, r_t)
    if F_c > 0.0:
        F = F + _rack_friction(om_t, F_c=F_c)
    dTd = (Td_cmd - Td) / tau_d if hands > 0.0 else -Td / tau_release
    return (
        om_s,
        _wheel_acceleration(om_s, tors, Td, J_s=J_s, d_s=d_s),
        om_t,
        _shaft_acceleration(om_t, tors, Tm, F, J_t=J_t, d_m=d_m, r_m=r_m, r_t=r_t),
        dTd,
    )


@numba.njit(cache=True, inline="always")
def _driver(x, ref, dref, c):
    """The driver's commanded torque, PID on the wheel angle, saturated [Nm]."""
    Kp, Ki, Kd, Td_max = c[8], c[9], c[10], c[12]
    u = Kp * (ref - x[0]) + Kd * (dref - x[1]) + Ki * x[5]
    if u > Td_max:
        u = Td_max
    elif u < -Td_max:
        u = -Td_max
    return u


@numba.njit(cache=True, inline="always")
def _ecu(x, n_y2, n_om, gain, c):
    """The ECU at a sample: ``(T_m, y2, omega_t)``, the motor torque it holds and what it measured.

    The torque sensor's signal is what the ECU reads: the torsion-bar torque
    with the sensor's offset and noise, quantized to its step ``q_y2`` (none
    where ``q_y2`` is 0).  From it a boost curve gives little assist on
    centre and ``gain`` times the torque above ``tau0``; the measured shaft
    velocity gives active damping; the sum is limited to ``Tm_max`` at the
    motor.
    """
    k_s, r_m = c[2], c[6]
    tau0, c_damp, Tm_max, q_y2, y2_offset = c[13], c[14], c[15], c[16], c[19]
    y2m = _torsion_torque(x[0], x[2], k_s=k_s) + n_y2 + y2_offset
    if q_y2 > 0.0:
        y2m = q_y2 * math.floor(y2m / q_y2 + 0.5)
    omm = x[3] + n_om
    boost = gain * y2m * y2m * y2m / (y2m * y2m + tau0 * tau0)
    Tm = (boost - c_damp * omm) / r_m
    if Tm > Tm_max:
        Tm = Tm_max
    elif Tm < -Tm_max:
        Tm = -Tm_max
    return Tm, y2m, omm


@numba.njit(cache=True, inline="always")
def _between(v, k, a):
    """``v`` linearly interpolated at the fraction ``a`` of the interval from sample ``k`` to ``k + 1``."""
    return v[k] + a * (v[k + 1] - v[k])


@numba.njit(cache=True, inline="always")
def _rk4_substep(x, xs, h, j, nsub, k, ref, dref, k_tyre, hands, Tm, c):
    """Advance ``x`` = [phi_s, omega_s, phi_t, omega_t, T_d, integral of angle error] by substep ``j`` of ``h``.

    The references and the tyre stiffness are interpolated within the sample
    interval ``k``; ``T_m`` and ``hands`` (1 hands on, 0 off) are held;
    ``xs`` is work space, shape (6,).  With the hands off the driver's
    integral of the angle error is frozen.
    """
    a0 = j / nsub
    a1 = (j + 0.5) / nsub
    a2 = (j + 1.0) / nsub
    r0, r1, r2 = _between(ref, k, a0), _between(ref, k, a1), _between(ref, k, a2)
    d0, d1, d2 = _between(dref, k, a0), _between(dref, k, a1), _between(dref, k, a2)
    kt0, kt1, kt2 = _between(k_tyre, k, a0), _between(k_tyre, k, a1), _between(k_tyre, k, a2)
    f1 = _deriv(x, _driver(x, r0, d0, c), Tm, kt0, hands, c)
    g1 = r0 - x[0] if hands > 0.0 else 0.0
    for i in range(5):
        xs[i] = x[i] + 0.5 * h * f1[i]
    xs[5] = x[5] + 0.5 * h * g1
    f2 = _deriv(xs, _driver(xs, r1, d1, c), Tm, kt1, hands, c)
    g2 = r1 - xs[0] if hands > 0.0 else 0.0
    for i in range(5):
        xs[i] = x[i] + 0.5 * h * f2[i]
    xs[5] = x[5] + 0.5 * h * g2
    f3 = _deriv(xs, _driver(xs, r1, d1, c), Tm, kt1, hands, c)
    g3 = r1 - xs[0] if hands > 0.0 else 0.0
    for i in range(5):
        xs[i] = x[i] + h * f3[i]
    xs[5] = x[5] + h * g3
    f4 = _deriv(xs, _driver(xs, r2, d2, c), Tm, kt2, hands, c)
    g4 = r2 - xs[0] if hands > 0.0 else 0.0
    for i in range(5):
        x[i] += h / 6.0 * (f1[i] + 2.0 * f2[i] + 2.0 * f3[i] + f4[i])
    x[5] += h / 6.0 * (g1 + 2.0 * g2 + 2.0 * g3 + g4)


@numba.njit(cache=True, nogil=True)
def simulate_closed_loop(t, ref, dref, k_tyre, hands, gain, c, n_y2, n_om, nsub, out):
    """Integrate the closed loop over the sample times ``t``.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Sample times [s], strictly increasing.
    ref, dref : ndarray, shape (n,)
        Reference wheel angle [rad] and its rate [rad/s] at the samples
        (linearly interpolated in between).
    k_tyre : ndarray, shape (n,)
        Tyre stiffness k(t) [N/m] at the samples (interpolated).
    hands : ndarray, shape (n,)
        1 where the driver holds the wheel, 0 where the hands are off
        (held over each sample interval).
    gain : ndarray, shape (n,)
        Boost gain of the assist at each sample (speed-dependent) [-].
    c : ndarray
        Constants in the order of :data:`SIM_CONSTANTS`.
    n_y2, n_om : ndarray, shape (n,)
        Noise added to the torque sensor [Nm] and to the motor velocity as the
        ECU sees it, at the shaft [rad/s].
    nsub : int
        RK4 substeps per sample interval.
    out : ndarray, shape (9, n)
        Rows: phi_s, omega_s, phi_t, omega_t, T_d, F, T_m (applied, at the
        motor), y2 as the ECU read it (offset, noise, quantized), omega_t as
        the ECU measured it.
    """
    r_t, d_tyre = c[5], c[7]
    n = t.shape[0]
    x = np.zeros(6)
    x[0] = ref[0]
    x[2] = ref[0]
    xs = np.zeros(6)
    for k in range(n):
        # the ECU's motor torque at sample k is held over the interval to the next sample
        Tm, y2m, omm = _ecu(x, n_y2[k], n_om[k], gain[k], c)
        for i in range(5):
            out[i, k] = x[i]
        out[5, k] = _tyre_force(x[3], x[2], k_tyre[k], d_tyre, r_t)
        out[6, k] = Tm
        out[7, k] = y2m
        out[8, k] = omm
        if k == n - 1:
            break
        h = (t[k + 1] - t[k]) / nsub
        for j in range(nsub):
            _rk4_substep(x, xs, h, j, nsub, k, ref, dref, k_tyre, hands[k], Tm, c)
