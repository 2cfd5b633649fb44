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
and passed in, so this kernel is deterministic.
"""

from __future__ import annotations

import math

import numba
import numpy as np

#: Order of the constants in the packed array ``c`` of :func:`simulate_closed_loop`.
SIM_CONSTANTS = (
    "J_s", "d_s", "k_s", "J_t", "d_m", "r_t", "r_m", "d_tyre",
    "Kp", "Ki", "Kd", "tau_d", "Td_max", "tau0", "c_damp", "Tm_max", "q_y2",
)  # fmt: skip


@numba.njit(cache=True, inline="always")
def _deriv(x, Td_cmd, Tm, k_tyre, c):
    """Time derivative of [phi_s, omega_s, phi_t, omega_t, T_d, integral]."""
    J_s, d_s, k_s, J_t, d_m, r_t, r_m, d_tyre = c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]
    tau_d = c[11]
    phi_s, om_s, phi_t, om_t, Td = x[0], x[1], x[2], x[3], x[4]
    tors = k_s * (phi_s - phi_t)
    F = d_tyre * r_t * om_t + k_tyre * r_t * phi_t
    return (
        om_s,
        (Td - tors - d_s * om_s) / J_s,
        om_t,
        (tors + r_m * Tm - d_m * om_t - r_t * F) / J_t,
        (Td_cmd - Td) / tau_d,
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


@numba.njit(cache=True, nogil=True)
def simulate_closed_loop(t, ref, dref, k_tyre, gain, c, n_y2, n_om, nsub, out):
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
        motor), y2 as measured (with noise, quantized), omega_t as measured.
    """
    k_s, r_t, r_m, d_tyre = c[2], c[5], c[6], c[7]
    tau0, c_damp, Tm_max, q_y2 = c[13], c[14], c[15], c[16]
    n = t.shape[0]
    x = np.zeros(6)
    x[0] = ref[0]
    x[2] = ref[0]
    xs = np.zeros(6)
    for k in range(n):
        # ECU at sample k: measured torque and velocity -> motor torque, held.
        y2m = k_s * (x[0] - x[2]) + n_y2[k]
        y2m = q_y2 * math.floor(y2m / q_y2 + 0.5)
        omm = x[3] + n_om[k]
        # Boost curve: little assist on centre, gain[k] times the torque above tau0.
        boost = gain[k] * y2m * y2m * y2m / (y2m * y2m + tau0 * tau0)
        Tm = (boost - c_damp * omm) / r_m
        if Tm > Tm_max:
            Tm = Tm_max
        elif Tm < -Tm_max:
            Tm = -Tm_max
        out[0, k] = x[0]
        out[1, k] = x[1]
        out[2, k] = x[2]
        out[3, k] = x[3]
        out[4, k] = x[4]
        out[5, k] = d_tyre * r_t * x[3] + k_tyre[k] * r_t * x[2]
        out[6, k] = Tm
        out[7, k] = y2m
        out[8, k] = omm
        if k == n - 1:
            break
        h = (t[k + 1] - t[k]) / nsub
        for j in range(nsub):
            a0 = j / nsub
            a1 = (j + 0.5) / nsub
            a2 = (j + 1.0) / nsub
            r0 = ref[k] + a0 * (ref[k + 1] - ref[k])
            r1 = ref[k] + a1 * (ref[k + 1] - ref[k])
            r2 = ref[k] + a2 * (ref[k + 1] - ref[k])
            d0 = dref[k] + a0 * (dref[k + 1] - dref[k])
            d1 = dref[k] + a1 * (dref[k + 1] - dref[k])
            d2 = dref[k] + a2 * (dref[k + 1] - dref[k])
            kt0 = k_tyre[k] + a0 * (k_tyre[k + 1] - k_tyre[k])
            kt1 = k_tyre[k] + a1 * (k_tyre[k + 1] - k_tyre[k])
            kt2 = k_tyre[k] + a2 * (k_tyre[k + 1] - k_tyre[k])
            # RK4 over [phi_s, omega_s, phi_t, omega_t, T_d, integral of angle error]
            f1 = _deriv(x, _driver(x, r0, d0, c), Tm, kt0, c)
            g1 = r0 - x[0]
            for i in range(5):
                xs[i] = x[i] + 0.5 * h * f1[i]
            xs[5] = x[5] + 0.5 * h * g1
            f2 = _deriv(xs, _driver(xs, r1, d1, c), Tm, kt1, c)
            g2 = r1 - xs[0]
            for i in range(5):
                xs[i] = x[i] + 0.5 * h * f2[i]
            xs[5] = x[5] + 0.5 * h * g2
            f3 = _deriv(xs, _driver(xs, r1, d1, c), Tm, kt1, c)
            g3 = r1 - xs[0]
            for i in range(5):
                xs[i] = x[i] + h * f3[i]
            xs[5] = x[5] + h * g3
            f4 = _deriv(xs, _driver(xs, r2, d2, c), Tm, kt2, c)
            g4 = r2 - xs[0]
            for i in range(5):
                x[i] += h / 6.0 * (f1[i] + 2.0 * f2[i] + 2.0 * f3[i] + f4[i])
            x[5] += h / 6.0 * (g1 + 2.0 * g2 + 2.0 * g3 + g4)
