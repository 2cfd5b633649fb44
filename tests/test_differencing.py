"""The window a wheel velocity was differenced over from a rounded angle, found from its values alone.

Synthetic velocities differenced in numpy from an angle rounded to whole steps check the noise model against
an independent construction; short simulated logs through the sensor profiles (``epslog.sim``, seeded) check
what a user of an ECU log relies on: the encoder's step and window found exactly, reported with what to put
in ``[sensors.wheel_velocity]``, taken by the Kalman methods as if declared, and nothing found on the other
profiles or on a smooth unquantised velocity.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import replace

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.align.facts import measure_channels
from epslog.cli import cli
from epslog.numerics.differencing import difference_window, fit_window, nominal_step, pattern
from epslog.observers import estimate
from epslog.observers.kalman_noise import differenced_angle, found_window
from epslog.params import Params, SensorParams

DEG = math.pi / 180.0
SCENARIOS = ("paper", "parking", "lane_change")


def _simulated(params, scenario, seed, sensors, duration=6.0):
    from epslog.sim import SimulationSettings, simulate

    return simulate(scenario, params, rng=np.random.default_rng(seed), settings=SimulationSettings(sensors=sensors),
                    duration=duration)  # fmt: skip


def _profile(name):
    from epslog.sim import SENSOR_PROFILES

    return SENSOR_PROFILES[name].sensors()


def _custom(angle_resolution, window):
    """The ecu-1ms profile with another encoder and window."""
    sensors = dict(_profile("ecu-1ms"))
    sensors["wheel_velocity"] = replace(sensors["wheel_velocity"], angle_resolution=angle_resolution, window=window)
    return sensors


def _velocity(log):
    t, v = log.recorded.get("wheel_velocity", (log.time, log["wheel_velocity"]))
    return t, v


def test_patterns_are_those_of_differenced_white_noise():
    # the normalised autocorrelation of the third differences of (1 - z^-m) e, e white, computed from the
    # filters' coefficients with numpy
    for m in (0, 1, 2, 3, 4, 7, 16):
        taps = np.convolve([1.0, -3.0, 3.0, -1.0], np.r_[1.0, np.zeros(m - 1), -1.0] if m else [1.0])
        acf = np.correlate(taps, taps, mode="full")[taps.size - 1:]
        want = np.zeros(21)
        want[: min(21, acf.size)] = acf[:21]
        assert pattern(m) == pytest.approx(want[1:] / want[0], abs=1e-12), m
    assert pattern(5)[4] == pytest.approx(-0.5)  # lag m: minus half of lag 0


@pytest.mark.parametrize("m", [1, 2, 3, 5, 9, 16])
def test_window_of_an_angle_rounded_and_differenced_in_numpy(m):
    rng = np.random.default_rng(m)
    a, h = 0.01 * DEG, 1e-3
    t = np.arange(20_000) * h
    phi = 0.3 * np.sin(2 * np.pi * 0.7 * t) + 0.05 * np.sin(2 * np.pi * 3.1 * t + 1.0) + rng.uniform(0, a)
    rounded = a * np.round(phi / a)
    v = (rounded[m:] - rounded[:-m]) / (m * h)
    # over one sample the pattern is near that of three (the autocorrelations of (1 - z^-1)^4 and of
    # (1 - z^-1)^3 (1 - z^-3) differ little): left to the test of the differencing ratios
    assert difference_window([v]) == (None if m == 1 else m)
    got = differenced_angle(v, SensorParams(), sample_step=h)
    assert got is not None and got[0] == pytest.approx(a, rel=1e-9) and got[1] == pytest.approx(m * h, rel=1e-12)
    # white noise of the same size, on the same lattice, is no difference of rounded angles
    white = (a / (m * h)) * np.round(rng.normal(0.0, 1.0, v.size) + np.diff(phi, n=1)[m - 1:] / a)
    assert difference_window([white]) is None
    fit = fit_window([white])
    assert fit is not None and fit.share < 0.5


@pytest.mark.parametrize("scenario", SCENARIOS)
@pytest.mark.parametrize("seed", [1, 2])
def test_ecu_encoder_and_window_found_exactly(params, scenario, seed):
    log = _simulated(params, scenario, seed, _profile("ecu-1ms"))
    t, v = _velocity(log)
    a, w = found_window(v, sample_step=nominal_step([t]))
    assert w == pytest.approx(4e-3, rel=1e-6) and a == pytest.approx(0.01 * DEG, rel=1e-6)
    facts = measure_channels(log)["wheel_velocity"]
    assert facts.window_s == pytest.approx(4e-3, rel=1e-3) and facts.angle_resolution == pytest.approx(0.01 * DEG,
                                                                                                       rel=1e-3)
    assert "over 4 samples" in facts.describe() and "window = 0.004 in [sensors.wheel_velocity]" in facts.describe()
    for other in ("torsion_bar_torque", "motor_torque", "motor_velocity"):
        assert measure_channels(log)[other].window_s is None


@pytest.mark.parametrize("seed", [1, 2])
def test_another_encoder_and_window_found_exactly(params, seed):
    log = _simulated(params, "paper", seed, _custom(0.02 * DEG, 3e-3))
    t, v = _velocity(log)
    a, w = found_window(v, sample_step=nominal_step([t]))
    assert w == pytest.approx(3e-3, rel=1e-6) and a == pytest.approx(0.02 * DEG, rel=1e-6)
    assert measure_channels(log)["wheel_velocity"].window_s == pytest.approx(3e-3, rel=1e-3)


@pytest.mark.parametrize("profile", ["ideal", "can-10ms", "can-10ms-1ms-export", "angle-0.1deg"])
@pytest.mark.parametrize("scenario", SCENARIOS)
def test_no_window_on_the_other_profiles(params, profile, scenario):
    from epslog.sim import SENSOR_PROFILES, export_raster

    log = _simulated(params, scenario, 1, _profile(profile), duration=12.0)
    resample = SENSOR_PROFILES[profile].resample
    log = export_raster(log, resample) if resample else log
    t, v = _velocity(log)
    m = difference_window([v[i : i + 1024] for i in range(0, v.size - 1024, v.size // 16)])
    assert m is None or (profile == "angle-0.1deg" and m == 1)  # one sample: the existing test's, not a window
    assert found_window(v, sample_step=nominal_step([t])) in (None, (pytest.approx(0.1 * DEG), pytest.approx(1e-3)))
    for name, facts in measure_channels(log).items():
        if profile == "angle-0.1deg" and name == "wheel_velocity":  # one sample, by the variance ratios
            assert facts.window_s == pytest.approx(1e-3, rel=1e-6)
            assert facts.angle_resolution == pytest.approx(0.1 * DEG, rel=1e-4)
            assert "over 1 samples (1 ms): put angle_resolution = 0.0017453" in facts.describe()
        else:
            assert facts.window_s is None and facts.angle_resolution is None, (name, facts)


def test_no_window_on_a_smooth_unquantised_velocity(params):
    log = _simulated(params, "paper", 1, _profile("ideal"))
    smooth = log["shaft_velocity"]  # the simulation's truth: no noise, no step
    assert difference_window([smooth]) is None
    assert found_window(smooth, sample_step=1e-3) is None
    # quantised but not differenced: a fine velocity sensor's rounding is white
    assert found_window(0.001 * np.round(smooth / 0.001), sample_step=1e-3) is None


def test_kalman_methods_take_the_found_window_as_declared(params):
    log = _simulated(params, "paper", 1, _profile("ecu-1ms"), duration=8.0)
    told = Params(plant=params.plant, observer=params.observer, tyre=params.tyre,
                  sensors={"wheel_velocity": SensorParams(angle_resolution=0.01 * DEG, window=4e-3)})  # fmt: skip
    for method in ("kalman", "smoother"):
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # found before any pass: no warning, as when declared
            found = estimate(log, params, method=method)
        declared = estimate(log, told, method=method)
        assert found.diagnostics["noise"].wheel_angle_noise == pytest.approx(0.01 * DEG / math.sqrt(12), rel=0.05)
        for q in ("driver_torque", "rack_force"):
            x, y = getattr(found, q), getattr(declared, q)
            assert np.sqrt(np.mean((x - y) ** 2)) <= 0.02 * np.sqrt(np.mean(y**2)), (method, q)


def test_info_and_validate_say_what_to_declare(params, tmp_path):
    from epslog.sim.files import simulate_file

    path = tmp_path / "ecu.mcap"
    simulate_file(path, scenario="paper", seed=1, params=params, sensors="ecu-1ms", duration=6.0)
    hint = "differenced from a 0.01 deg angle over 4 samples (4 ms): put angle_resolution = 0.00017453 and " \
           "window = 0.004 in [sensors.wheel_velocity]"  # fmt: skip
    r = CliRunner().invoke(cli, ["info", str(path)])
    assert r.exit_code == 0, r.output
    line = next(x for x in r.stdout.splitlines() if x.startswith("  wheel_velocity:"))
    assert hint in line
    r = CliRunner().invoke(cli, ["validate", str(path), "--method", "euler"])
    assert r.exit_code == 0, r.output
    assert hint in next(x for x in r.stdout.splitlines() if x.startswith("  wheel_velocity:"))
    ideal = tmp_path / "ideal.mcap"
    simulate_file(ideal, scenario="paper", seed=1, params=params, sensors="ideal", duration=6.0)
    r = CliRunner().invoke(cli, ["info", str(ideal)])
    assert r.exit_code == 0 and "differenced from" not in r.stdout
