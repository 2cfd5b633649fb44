"""The simulator: reproducible, physically consistent ground truth, realistic sensors."""

from __future__ import annotations

import numpy as np
import pytest

from epslog.errors import EpslogError
from epslog.params import SensorParams
from epslog.sim import SCENARIOS, SimulationSettings, simulate
from epslog.sim.sensors import MEASURED

#: Exact sensors: no noise, no quantisation, no jitter.
NO_NOISE = {channel: SensorParams() for channel in MEASURED}


def test_seed_reproduces_and_differs(params):
    a = simulate("lane_change", params, rng=np.random.default_rng(5), duration=1.0)
    b = simulate("lane_change", params, rng=np.random.default_rng(5), duration=1.0)
    c = simulate("lane_change", params, rng=np.random.default_rng(6), duration=1.0)
    for name in a.channels:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["torsion_bar_torque"], c["torsion_bar_torque"])


@pytest.mark.parametrize("scenario", sorted(SCENARIOS))
def test_truth_obeys_the_plant_equations(params, scenario):
    """Without sensor noise, the logged channels satisfy (1a) and (1b) with the logged truth."""
    s = SimulationSettings(sensors=NO_NOISE)
    log = simulate(scenario, params, rng=np.random.default_rng(0), settings=s, duration=4.0)
    p = params.plant
    t = log.time
    om_s, y2, om_t = log["wheel_velocity"], log["torsion_bar_torque"], log["shaft_velocity"]
    T_d, T_m, F = log["driver_torque"], log["motor_torque"], log["rack_force_true"]
    mid = slice(1, -1)
    dom_s = (om_s[2:] - om_s[:-2]) / (t[2:] - t[:-2])
    dom_t = (om_t[2:] - om_t[:-2]) / (t[2:] - t[:-2])
    res_a = p.J_s * dom_s - (T_d[mid] - y2[mid] - p.d_s * om_s[mid])
    # T_m is held over each sample interval: average the two intervals around k
    Tm_mid = 0.5 * (T_m[:-2] + T_m[1:-1])
    res_b = p.J_t * dom_t - (y2[mid] + p.r_m * Tm_mid - p.d_m * om_t[mid] - p.r_t * F[mid])
    assert np.sqrt(np.mean(res_a**2)) < 0.01 * np.max(np.abs(T_d))
    assert np.sqrt(np.mean(res_b**2)) < 0.02 * np.max(np.abs(p.r_t * F) + 1.0)
    # the rack force is the tyre model (25)
    k = params.tyre.k
    assert np.all(np.isfinite(F)) and np.max(np.abs(F)) > 0.01 * k * p.r_t


def test_paper_scenario_shape(paper_log):
    log = paper_log
    t, angle = log.time, np.rad2deg(log["steering_angle"])
    hold = (t > 11.5) & (t < 14.0)
    assert np.ptp(angle[hold]) < 3.0  # held within a few degrees while k rises
    F = log["rack_force_true"]
    assert np.abs(F[(t > 13.5) & (t < 14.0)]).mean() > 2.0 * np.abs(F[(t > 10.8) & (t < 11.2)]).mean()
    assert np.max(np.abs(log["driver_torque"])) < 5.5  # |T_d| about 5 Nm at most
    zig = t > 16.5
    assert np.sum(np.diff(np.sign(angle[zig])) != 0) >= 10  # the zigzag
    dt = np.diff(t)
    assert 0.99e-3 < np.median(dt) < 1.01e-3 and np.std(dt) > 0  # 1 kHz, not perfectly regular


def test_sensors_are_quantised(paper_log):
    y2 = paper_log["torsion_bar_torque"]
    steps = y2 * 256.0
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-6)
    assert not np.array_equal(paper_log["rack_force"], paper_log["rack_force_true"])


def test_unknown_scenario(params):
    with pytest.raises(EpslogError, match="unknown scenario 'slalom'"):
        simulate("slalom", params, rng=np.random.default_rng(0))
