"""linear_least_squares (the identification of plant parameters) and evolution_strategy (epslog tune)."""

from __future__ import annotations

import numpy as np
import pytest

from epslog import model
from epslog.numerics.fit import evolution_strategy, linear_least_squares


def test_recovers_the_wheel_equation_1a(params):
    """Eq. (1a) multiplied out, T_d - tau = J_s d(omega_s)/dt + d_s omega_s, is linear in (J_s, d_s)."""
    p = params.plant
    rng = np.random.default_rng(1)
    omega_s, tau, T_d = rng.normal(size=(3, 500)) * np.array([[2.0], [3.0], [4.0]])
    alpha = model.wheel_acceleration(omega_s, tau, T_d, J_s=p.J_s, d_s=p.d_s)
    fit = linear_least_squares(np.column_stack([alpha, omega_s]), T_d - tau, names=model.WHEEL_PARAMETERS)
    assert fit.as_dict() == pytest.approx({"J_s": p.J_s, "d_s": p.d_s}, rel=1e-10)
    assert fit.rank == 2 and fit.dof == 498 and fit.residual_rms < 1e-12
    assert fit.condition < 10


def test_standard_errors_against_the_textbook_formula():
    rng = np.random.default_rng(2)
    n = 400
    X = np.column_stack([np.ones(n), rng.normal(size=n) * 1e3, rng.normal(size=n) * 1e-3])
    coef = np.array([0.5, 2e-3, 700.0])
    y = X @ coef + 0.1 * rng.normal(size=n)
    fit = linear_least_squares(X, y)
    ref, *_ = np.linalg.lstsq(X, y, rcond=None)
    np.testing.assert_allclose(fit.coef, ref, rtol=1e-9)
    resid = y - X @ ref
    cov = resid @ resid / (n - 3) * np.linalg.inv(X.T @ X)
    np.testing.assert_allclose(fit.stderr, np.sqrt(np.diag(cov)), rtol=1e-8)
    assert np.all(np.abs(fit.coef - coef) < 5 * fit.stderr)


def test_weights_equal_scaled_rows():
    rng = np.random.default_rng(3)
    X, y, w = rng.normal(size=(50, 2)), rng.normal(size=50), rng.uniform(0.1, 3.0, 50)
    a = linear_least_squares(X, y, weights=w)
    b = linear_least_squares(X * np.sqrt(w)[:, None], y * np.sqrt(w))
    np.testing.assert_allclose(a.coef, b.coef, rtol=1e-12)
    np.testing.assert_allclose(a.stderr, b.stderr, rtol=1e-12)


def test_collinear_columns_are_reported_not_hidden():
    x = np.linspace(0.0, 1.0, 20)
    fit = linear_least_squares(np.column_stack([x, 2.0 * x]), 3.0 * x)
    assert fit.rank == 1 and fit.condition == np.inf and np.all(np.isnan(fit.stderr))
    np.testing.assert_allclose(np.column_stack([x, 2.0 * x]) @ fit.coef, 3.0 * x, atol=1e-12)


@pytest.mark.parametrize(("X", "y", "kw", "match"), [
    (np.ones((3, 2)), np.ones(4), {}, "shape"),
    (np.ones((1, 2)), np.ones(1), {}, "cannot determine"),
    (np.array([[1.0], [np.nan]]), np.ones(2), {}, "finite"),
    (np.ones((2, 1)), np.ones(2), {"weights": np.array([1.0, -1.0])}, "non-negative"),
    (np.ones((2, 1)), np.ones(2), {"names": ("a", "b")}, "names"),
])  # fmt: skip
def test_bad_input_is_a_value_error(X, y, kw, match):
    with pytest.raises(ValueError, match=match):
        linear_least_squares(X, y, **kw)


def _bowl(points):
    # minimum at a = 0.1, b = 3, below the floor of a in the tests
    return [((np.log(p["a"] / 0.1)) ** 2 + (np.log(p["b"] / 3.0)) ** 2, None) for p in points]


def test_evolution_strategy_never_evaluates_below_its_lower_bounds():
    seen = []

    def evaluate(points):
        seen.extend(points)
        return _bowl(points)

    r = evolution_strategy(evaluate, {"a": 2.0, "b": 1.0}, rng=np.random.default_rng(3), budget=60, population=4,
                           sigma=1.0, lower={"a": 1.0})  # fmt: skip
    assert len(seen) == r.evaluations == 60
    assert min(p["a"] for p in seen) == 1.0  # clipped to the floor, never below it
    assert r.best["a"] == 1.0 and r.best["b"] == pytest.approx(3.0, rel=0.2)
    free = evolution_strategy(_bowl, {"a": 2.0, "b": 1.0}, rng=np.random.default_rng(3), budget=60, population=4,
                              sigma=1.0)  # fmt: skip
    assert free.best["a"] < 0.5  # without the floor it goes where the minimum is


def test_evolution_strategy_lower_bounds_are_checked():
    with pytest.raises(ValueError, match="below its lower bound"):
        evolution_strategy(_bowl, {"a": 0.5, "b": 1.0}, rng=np.random.default_rng(0), budget=5, lower={"a": 1.0})
    with pytest.raises(ValueError, match="lower bound of 'c'"):
        evolution_strategy(_bowl, {"a": 2.0, "b": 1.0}, rng=np.random.default_rng(0), budget=5, lower={"c": 1.0})
