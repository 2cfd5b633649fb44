"""The plant of eqs. (1a), (1b), (2), (3) in epslog.model: the matrix form and the function form agree."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numba
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from epslog import model
from epslog.observers import kalman as K


def _random_plant(params, rng):
    """The preset with every parameter scaled by a factor in [0.5, 2]."""
    p = params.plant
    return replace(p, **{k: getattr(p, k) * rng.uniform(0.5, 2.0)
                         for k in ("J_s", "I_c", "I_m", "m", "d_s", "d_m", "k_s", "r_t", "r_m")})  # fmt: skip


def _functions(plant, x, T_m, w):
    """The derivative of the states through the functions of epslog.model."""
    omega_s, omega_t, tau = x
    T_d, F = w
    p = plant
    return np.array([
        model.wheel_acceleration(omega_s, tau, T_d, J_s=p.J_s, d_s=p.d_s),
        model.shaft_acceleration(omega_t, tau, T_m, F, J_t=p.J_t, d_m=p.d_m, r_m=p.r_m, r_t=p.r_t),
        model.torsion_rate(omega_s, omega_t, k_s=p.k_s),
    ])  # fmt: skip


@given(seed=st.integers(0, 2**32 - 1))
def test_matrix_form_equals_function_form(params, seed):
    rng = np.random.default_rng(seed)
    plant = _random_plant(params, rng)
    n = 50
    x = rng.normal(size=(3, n)) * np.array([[3.0], [3.0], [5.0]])  # rad/s, rad/s, Nm
    T_m = rng.normal(size=n) * 2.0  # Nm
    w = rng.normal(size=(2, n)) * np.array([[5.0], [3000.0]])  # Nm, N
    ss = model.StateSpace.from_plant(plant)
    by_matrix = ss.derivative(x, T_m, w)
    by_function = _functions(plant, x, T_m, w)
    scale = np.abs(ss.A) @ np.abs(x) + np.abs(ss.b)[:, None] * np.abs(T_m) + np.abs(ss.D) @ np.abs(w)
    np.testing.assert_array_less(np.abs(by_matrix - by_function), 1e-12 * scale + 1e-300)
    # one sample (1-d arrays) and scalars give the same
    np.testing.assert_allclose(ss.derivative(x[:, 3], T_m[3], w[:, 3]), by_function[:, 3], rtol=1e-12, atol=0)
    np.testing.assert_allclose(_functions(plant, x[:, 3].tolist(), float(T_m[3]), w[:, 3].tolist()),
                               by_function[:, 3], rtol=0, atol=0)  # fmt: skip
    np.testing.assert_array_equal(ss.output(x), x[[0, 2]])


def test_quasi_static_state_has_zero_accelerations(params):
    """At the observers' initial state, T_d = d_s y1 + y2 and F = (y2 + r_m T_m - d_m omega_t) / r_t, nothing moves."""
    p = params.plant
    rng = np.random.default_rng(7)
    y1, y2, T_m = rng.normal(size=100) * 2.0, rng.normal(size=100) * 4.0, rng.normal(size=100)
    omega_t = y1
    T_d, F = model.quasi_static_inputs(y1, omega_t, y2, T_m, d_s=p.d_s, d_m=p.d_m, r_m=p.r_m, r_t=p.r_t)
    np.testing.assert_array_equal(T_d, p.d_s * y1 + y2)
    np.testing.assert_array_equal(F, (y2 + p.r_m * T_m - p.d_m * omega_t) / p.r_t)
    acc_s = model.wheel_acceleration(y1, y2, T_d, J_s=p.J_s, d_s=p.d_s)
    acc_t = model.shaft_acceleration(omega_t, y2, T_m, F, J_t=p.J_t, d_m=p.d_m, r_m=p.r_m, r_t=p.r_t)
    eps = np.finfo(float).eps
    # zero up to the round-off of the terms that cancel
    np.testing.assert_array_less(np.abs(acc_s), 4 * eps * (np.abs(T_d) + np.abs(y2) + p.d_s * np.abs(y1)) / p.J_s)
    terms_t = np.abs(y2) + p.r_m * np.abs(T_m) + p.d_m * np.abs(omega_t) + p.r_t * np.abs(F)
    np.testing.assert_array_less(np.abs(acc_t), 4 * eps * terms_t / p.J_t)
    assert model.torsion_rate(y1, omega_t, k_s=p.k_s).tolist() == [0.0] * 100
    ss = model.StateSpace.from_plant(p)
    np.testing.assert_allclose(ss.derivative(np.array([y1, omega_t, y2]), T_m, np.array([T_d, F])), 0.0,
                               atol=1e-9)  # fmt: skip


def test_kalman_initial_state_is_the_quasi_static_one(params):
    p = params.plant
    x = K._initial_state(0.3, 1.2, -0.4, p)
    assert x[K.I_TD] == p.d_s * 0.3 + 1.2
    assert x[K.I_F] == (1.2 + p.r_m * -0.4 - p.d_m * 0.3) / p.r_t
    assert x[K.I_DTD] == x[K.I_DF] == 0.0


def test_shaft_inertia_is_eq_2(params):
    p = params.plant
    J_t = model.shaft_inertia(p.I_c, p.I_m, p.m, r_m=p.r_m, r_t=p.r_t)
    assert J_t == p.J_t
    assert J_t == pytest.approx(0.008 + 18.0**2 * 0.0004 + 0.0115**2 * 4.7, rel=1e-15)


def test_torsion_torque_and_its_rate():
    assert model.torsion_torque(0.02, 0.015, k_s=200.0) == pytest.approx(1.0, rel=1e-12)
    assert model.torsion_rate(1.5, 0.5, k_s=200.0) == 200.0


def test_kalman_model_holds_the_plant_matrices(params):
    """The 7-state model of the Kalman filter is the plant's, augmented with the random walks."""
    ss = model.StateSpace.from_plant(params.plant)
    m = K.continuous_model(params.plant)
    plant = [K.I_WS, K.I_WT, K.I_TAU]
    np.testing.assert_array_equal(m.A[np.ix_(plant, plant)], ss.A)
    np.testing.assert_array_equal(m.A[np.ix_(plant, [K.I_TD, K.I_F])], ss.D)
    np.testing.assert_array_equal(m.B[plant], ss.b)
    np.testing.assert_array_equal(m.H[:, plant], ss.C)
    assert m.A[K.I_TD, K.I_DTD] == m.A[K.I_F, K.I_DF] == 1.0
    assert np.count_nonzero(m.A) == np.count_nonzero(ss.A) + np.count_nonzero(ss.D) + 2


def test_functions_compile_with_numba(params):
    p = params.plant
    wheel = numba.njit(inline="always")(model.wheel_acceleration)
    shaft = numba.njit(inline="always")(model.shaft_acceleration)

    @numba.njit
    def both(om_s, om_t, tau, T_m, T_d, F, J_s, d_s, J_t, d_m, r_m, r_t):
        return wheel(om_s, tau, T_d, J_s=J_s, d_s=d_s), shaft(om_t, tau, T_m, F, J_t=J_t, d_m=d_m, r_m=r_m, r_t=r_t)

    args = (0.4, -0.2, 1.5, 0.3, 2.0, 800.0)
    got = both(*args, p.J_s, p.d_s, p.J_t, p.d_m, p.r_m, p.r_t)
    om_s, om_t, tau, T_m, T_d, F = args
    assert got[0] == model.wheel_acceleration(om_s, tau, T_d, J_s=p.J_s, d_s=p.d_s)
    assert got[1] == model.shaft_acceleration(om_t, tau, T_m, F, J_t=p.J_t, d_m=p.d_m, r_m=p.r_m, r_t=p.r_t)


def test_model_imports_numpy_only():
    code = "import sys, epslog.model; print('numba' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "False"
