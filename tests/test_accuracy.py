"""The core accuracy targets on the simulated paper scenario, and the default method."""

from __future__ import annotations

import numpy as np
import pytest

from epslog.observers import estimate
from epslog.observers.run import DEFAULT_METHOD


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def errors(log, params, method):
    est = estimate(log, params, method=method)
    sel = log.time >= log.time[0] + 1.0  # counted after the first second
    T_d, F, om = log["driver_torque"][sel], log["rack_force_true"][sel], log["shaft_velocity"][sel]
    return {
        "driver_torque": rmse(est.driver_torque[sel], T_d) / np.max(np.abs(T_d)),
        "rack_force": rmse(est.rack_force[sel], F) / np.max(np.abs(F)),
        "shaft_velocity": rmse(est.shaft_velocity[sel], om),
    }


def test_default_method_meets_the_targets(paper_log, params):
    e = errors(paper_log, params, DEFAULT_METHOD)
    assert e["driver_torque"] <= 0.03
    assert e["rack_force"] <= 0.05
    assert e["shaft_velocity"] <= 0.05


def test_default_method_is_the_more_accurate(paper_log, params):
    implicit, euler = errors(paper_log, params, "implicit"), errors(paper_log, params, "euler")
    assert DEFAULT_METHOD == "implicit"
    for q in implicit:
        assert implicit[q] < euler[q], q


@pytest.mark.parametrize("scenario", ["parking", "lane_change"])
def test_other_scenarios_track(params, scenario):
    from epslog.sim import simulate

    log = simulate(scenario, params, rng=np.random.default_rng(11))
    e = errors(log, params, DEFAULT_METHOD)
    assert e["driver_torque"] <= 0.03
    assert e["shaft_velocity"] <= 0.05
    # the lane change has small rack forces (about 200 N): 10 % of them is 20 N
    assert e["rack_force"] <= (0.05 if scenario == "parking" else 0.10)
