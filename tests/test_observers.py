"""The observers: compiled against plain Python, convergence, gains, adaptation law."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from reference_observers import implicit_sta, reference_run

from epslog.observers import observer_gains, run_observers
from epslog.observers.kernels import sta_implicit_step
from epslog.params import with_observer


@pytest.mark.parametrize("method", ["euler", "implicit"])
def test_compiled_step_matches_plain_python(short_log, params, method):
    log = short_log
    n = 1500  # 1.5 s, irregular steps
    t, y1, y2, tm = (log.time[:n], log["wheel_velocity"][:n], log["torsion_bar_torque"][:n], log["motor_torque"][:n])
    est = run_observers(t, y1, y2, tm, params, method=method)
    ref = reference_run(t.tolist(), y1.tolist(), y2.tolist(), tm.tolist(), params, observer_gains(params), method)
    assert np.std(np.diff(t)) > 0  # the log really is irregular
    for got, want in zip((est.driver_torque, est.shaft_velocity, est.rack_force, est.kappa5), ref):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12)


def _plant_with_constant_inputs(params, T_d, F, *, duration=3.0, rate=1000.0, sub=20):
    """Integrate (1) with RK4 in plain numpy; T_d and F constant, T_m a known sine."""
    p = params.plant
    J_t = p.J_t
    n = int(duration * rate) + 1
    t = np.arange(n) / rate
    tm = 0.05 * np.sin(2 * np.pi * 1.5 * t)

    def f(x, Tm):
        om_s, om_t, dphi = x
        return np.array(
            [
                (T_d - p.k_s * dphi - p.d_s * om_s) / p.J_s,
                (p.k_s * dphi + p.r_m * Tm - p.d_m * om_t - p.r_t * F) / J_t,
                om_s - om_t,
            ]
        )

    x = np.zeros(3)
    out = np.empty((n, 3))
    h = 1.0 / rate / sub
    for k in range(n):
        out[k] = x
        for _ in range(sub):
            a = f(x, tm[k])
            b = f(x + 0.5 * h * a, tm[k])
            c = f(x + 0.5 * h * b, tm[k])
            d = f(x + h * c, tm[k])
            x = x + h / 6 * (a + 2 * b + 2 * c + d)
    return t, out[:, 0], p.k_s * out[:, 2], tm, out[:, 1]


@pytest.mark.parametrize("method", ["euler", "implicit"])
def test_converges_to_constant_unknown_inputs(params, method):
    T_d, F = 2.0, 400.0
    t, y1, y2, tm, om_t = _plant_with_constant_inputs(params, T_d, F)
    est = run_observers(t, y1, y2, tm, params, method=method)
    late = t > 2.0
    g = observer_gains(params)
    h = 1e-3
    if method == "implicit":
        # no chattering: every sample is on target
        assert np.max(np.abs(est.driver_torque[late] - T_d)) < 0.002 * T_d
        assert np.max(np.abs(est.shaft_velocity[late] - om_t[late])) < 0.01
        assert np.max(np.abs(est.rack_force[late] - F)) < 0.005 * F
    else:
        # forward Euler chatters around the target: the mean converges (to
        # within its O(h) bias), the sawtooth stays within a few of the steps
        # h*k2 of (8b) and h*k4 of (14b) it is made of
        assert abs(np.mean(est.driver_torque[late]) - T_d) < 0.015 * T_d
        assert abs(np.mean(est.rack_force[late]) - F) < 0.01 * F
        assert np.max(np.abs(est.driver_torque[late] - T_d)) < 3 * h * g.k2 * params.plant.J_s
        assert np.max(np.abs(est.shaft_velocity[late] - om_t[late])) < 3 * h * g.k4 / params.plant.k_s


def test_gains_follow_eq_12_and_17(params):
    p = with_observer(params, L1=50.0, L2=100.0)
    g = observer_gains(p)
    # (12) with L = L1 / J_s = 50 / 0.039 = 1282.05... rad/s^3
    assert g.k1 == pytest.approx(1.5 * math.sqrt(50.0 / 0.039))
    assert g.k2 == pytest.approx(1.1 * 50.0 / 0.039)
    assert g.k2 == pytest.approx(1410.2564102564)
    # (17) with L = k_s L2 = 200 * 100 = 20000 Nm/s^2
    assert g.k3 == pytest.approx(1.5 * math.sqrt(20000.0))
    assert g.k4 == pytest.approx(22000.0)
    # gains scale with the square root and linearly in the bound
    g4 = observer_gains(with_observer(p, L1=200.0, L2=400.0))
    assert g4.k1 == pytest.approx(2 * g.k1) and g4.k2 == pytest.approx(4 * g.k2)
    assert g4.k3 == pytest.approx(2 * g.k3) and g4.k4 == pytest.approx(4 * g.k4)


def test_adaptation_law_23(params):
    """k5 grows at alpha while |e3| > beta, shrinks at alpha inside, never below delta."""
    p = with_observer(params, alpha=800.0, beta=0.1, gamma=100.0, delta=18.0)
    # The logged motor torque jumps by 3 Nm at 0.5 s while the plant did not
    # get it: to observer C this is a jump of the rack force of r_m*3/r_t,
    # e3 leaves the band and k5 must grow.
    T_d, F = 1.0, 0.0
    t, y1, y2, tm, _ = _plant_with_constant_inputs(p, T_d, F, duration=1.0)
    step = np.where(t >= 0.5, 3.0, 0.0)
    est = run_observers(t, y1, y2, tm + step, p, method="euler")
    k5 = est.kappa5
    h = np.diff(t)
    dk = np.diff(k5)
    assert np.all(k5 >= 18.0)
    # every step is one of: +alpha h, -alpha h (or clamped to delta), +gamma h at delta
    at_delta = k5[:-1] <= 18.0
    grow = np.isclose(dk, 800.0 * h)
    shrink = np.isclose(dk, -800.0 * h) | (np.isclose(k5[1:], 18.0) & (dk <= 0))
    delta_rule = np.isclose(dk, 100.0 * h)
    assert np.all(np.where(at_delta, delta_rule, grow | shrink))
    assert k5[t > 0.5].max() > 18.0 + 800.0 * 0.005  # it grew after the step


@settings(max_examples=300, deadline=None)
@given(
    q=st.floats(-10, 10, allow_nan=False),
    h=st.floats(1e-5, 1e-2),
    ka=st.floats(0.1, 500),
    kb=st.floats(0.1, 1e5),
)
def test_implicit_step_solves_its_equation(q, h, ka, kb):
    e, s = sta_implicit_step(q, h, ka, kb)
    e_ref, s_ref = implicit_sta(q, h, ka, kb)
    assert -1.0 <= s <= 1.0
    if e != 0.0:
        assert s == math.copysign(1.0, e)
    residual = e + h * ka * math.copysign(math.sqrt(abs(e)), e) + h * h * kb * s - q
    assert abs(residual) <= 1e-9 * max(1.0, abs(q))
    assert e == pytest.approx(e_ref, rel=1e-9, abs=1e-15)


def test_restarts_reinitialise(short_log, params):
    log = short_log
    args = (log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"], params)
    whole = run_observers(*args, method="implicit", restarts=[1000])
    tail = run_observers(*(a[1000:] for a in args[:4]), params, method="implicit")
    np.testing.assert_array_equal(whole.rack_force[1000:], tail.rack_force)
    np.testing.assert_array_equal(whole.driver_torque[:1000], run_observers(*(a[:1000] for a in args[:4]), params).driver_torque)
