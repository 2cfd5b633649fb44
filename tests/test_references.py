"""Reference signals: the zero-phase differentiator, T_d_ref of eq. (1a), the sensor references."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from epslog.errors import DataError
from epslog.log import Log
from epslog.params import default_params
from epslog.references import (
    build_references,
    driver_torque_1a,
    savgol_derivative,
    savgol_smooth,
    window_samples,
)
from epslog.references.settings import DEFAULT_DERIV_WINDOW
from epslog.sim import simulate

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"


def test_derivative_of_a_cubic_is_exact_including_the_ends():
    t = np.arange(0, 2, 1e-3)
    y = t**3 - 2 * t + 1
    d = savgol_derivative(t, y, window=41, polyorder=3)
    np.testing.assert_allclose(d, 3 * t**2 - 2, atol=1e-8)


def test_derivative_on_a_smoothly_varying_rate():
    # The sample step drifts by +-30 %: the derivative over the index divided by
    # that of the time stays right, where a constant step would be 30 % off.
    i = np.arange(3000)
    h = 1e-3
    t = i * h + 0.3 * h * 50 * np.sin(i / 50)
    y = np.sin(2 * np.pi * 1.5 * t)
    d = savgol_derivative(t, y, window=31, polyorder=3)
    exact = 2 * np.pi * 1.5 * np.cos(2 * np.pi * 1.5 * t)
    assert np.max(np.abs(d - exact)) < 1e-3 * np.max(np.abs(exact))
    naive = np.gradient(y, h)
    assert np.max(np.abs(naive - exact)) > 0.2 * np.max(np.abs(exact))


def test_derivative_has_no_phase_lag():
    from epslog.metrics import lag

    t = np.arange(0, 4, 1e-3)
    y = np.sin(2 * np.pi * 2.0 * t)
    d = savgol_derivative(t, y, window=41, polyorder=3)
    # Search within a fifth of the period: a periodic signal also peaks a period away.
    assert abs(lag(t, d, 2 * np.pi * 2.0 * np.cos(2 * np.pi * 2.0 * t), max_lag_s=0.1)) < 1e-4


def test_derivative_does_not_cross_a_gap():
    t = np.concatenate([np.arange(0, 1, 1e-3), 5 + np.arange(0, 1, 1e-3)])
    y = np.where(t < 2, t, 100 + 2 * t)  # a jump at the gap
    d = savgol_derivative(t, y, window=41, polyorder=3, restarts=[1000])
    np.testing.assert_allclose(d[:1000], 1.0, atol=1e-8)
    np.testing.assert_allclose(d[1000:], 2.0, atol=1e-8)


def test_short_piece_between_gaps():
    t = np.arange(20) * 1e-3
    y = 3 * t
    # A 7-sample piece gets a shorter window and is still exact for a line.
    d = savgol_derivative(t, y, window=41, polyorder=3, restarts=[13])
    np.testing.assert_allclose(d, 3.0, atol=1e-8)
    with pytest.raises(DataError, match="2 samples between gaps at rows 19 to 20"):
        savgol_derivative(t, y, window=41, polyorder=3, restarts=[18])


def test_smoothing_keeps_a_cubic_and_averages_noise():
    t = np.arange(0, 2, 1e-3)
    y = t**3 - t
    np.testing.assert_allclose(savgol_smooth(y, window=41, polyorder=3), y, atol=1e-10)
    noise = np.random.default_rng(0).normal(size=t.size)
    assert np.std(savgol_smooth(noise, window=41, polyorder=3)) < 0.5 * np.std(noise)


def test_window_samples_from_the_rate():
    assert window_samples(np.arange(100) * 1e-3, DEFAULT_DERIV_WINDOW, 3) == (41, pytest.approx(1000.0))
    assert window_samples(np.arange(100) * 2e-3, DEFAULT_DERIV_WINDOW, 3)[0] == 21
    assert window_samples(np.arange(100) * 1e-2, DEFAULT_DERIV_WINDOW, 3)[0] == 5  # at least polyorder + 2, odd
    with pytest.raises(DataError, match="window must be positive"):
        window_samples(np.arange(10.0), 0.0, 3)


def _analytic_log(n=4000, h=1e-3):
    p = default_params().plant
    t = np.arange(n) * h
    w = 2 * np.pi * 0.8
    omega = 0.5 * np.sin(w * t)
    y2 = 2.0 * np.cos(0.5 * w * t)
    td = p.J_s * 0.5 * w * np.cos(w * t) + p.d_s * omega + y2  # eq. (1a)
    channels = {"wheel_velocity": omega, "torsion_bar_torque": y2, "motor_torque": np.zeros(n)}
    return Log(time=t, channels=channels, source="analytic"), td


def test_driver_torque_1a_against_the_analytic_case():
    log, td = _analytic_log()
    ref, settings = driver_torque_1a(log, default_params())
    assert settings.window == 41 and settings.polyorder == 3
    assert ref.quantity == "driver_torque" and ref.unit == "Nm"
    assert np.max(np.abs(ref.values - td)) < 1e-5 * np.max(np.abs(td))


def test_driver_torque_1a_against_simulated_ground_truth():
    log = simulate("paper", default_params(), rng=np.random.default_rng(7), duration=3.0)
    ref, _ = driver_torque_1a(log, default_params())
    truth = log["driver_torque"]
    assert np.max(np.abs(ref.values - truth)) <= 0.01 * np.max(np.abs(truth))


@pytest.mark.parametrize("name", ["paper", "parking", "lane_change"])
def test_driver_torque_1a_within_1_percent_on_the_shipped_logs(name):
    from epslog.io import read_log

    log = read_log(SAMPLES / f"{name}.parquet")
    ref, _ = driver_torque_1a(log, default_params())
    truth = log["driver_torque"]
    assert np.max(np.abs(ref.values - truth)) <= 0.01 * np.max(np.abs(truth))


def test_build_references_on_a_full_log():
    params = default_params()
    log = simulate("lane_change", params, rng=np.random.default_rng(1), duration=2.0)
    refs = build_references(log, params)
    assert set(refs.references) == {"driver_torque", "rack_force", "shaft_velocity"}
    assert refs.missing == {}
    assert refs.references["driver_torque"].source == "driver_torque channel (ground truth)"
    np.testing.assert_array_equal(refs.references["driver_torque"].values, log["driver_torque"])
    # ground truth first, the testbed's references beside it
    np.testing.assert_array_equal(refs.references["rack_force"].values, log["rack_force_true"])
    np.testing.assert_array_equal(refs.references["shaft_velocity"].values, log["shaft_velocity"])
    assert set(refs.beside) == {"driver_torque_1a", "rack_force_sensor", "shaft_velocity_motor"}
    np.testing.assert_array_equal(refs.beside["rack_force_sensor"].values, log["rack_force"])
    np.testing.assert_allclose(refs.beside["shaft_velocity_motor"].values, log["motor_velocity"] / params.plant.r_m)
    assert refs.reconstruction is refs.beside["driver_torque_1a"] and "eq. (1a)" in refs.reconstruction.source


def test_build_references_on_a_testbed_log():
    params = default_params()
    full = simulate("lane_change", params, rng=np.random.default_rng(1), duration=2.0)
    testbed = {k: v for k, v in full.channels.items() if k not in ("driver_torque", "shaft_velocity", "rack_force_true")}
    from epslog.log import Log

    refs = build_references(Log(time=full.time, channels=testbed), params)
    assert refs.beside == {}
    assert "eq. (1a)" in refs.references["driver_torque"].source
    np.testing.assert_array_equal(refs.references["rack_force"].values, full["rack_force"])
    np.testing.assert_allclose(refs.references["shaft_velocity"].values, full["motor_velocity"] / params.plant.r_m)


def test_build_references_on_a_testbed_log_without_truth_or_force():
    params = default_params()
    log, td = _analytic_log()
    refs = build_references(log, params)
    assert set(refs.references) == {"driver_torque"}
    assert "eq. (1a)" in refs.references["driver_torque"].source
    assert refs.reconstruction is None
    assert "rack_force" in refs.missing and "rack_force" in refs.missing["rack_force"]
    assert "motor_velocity" in refs.missing["shaft_velocity"]
