"""Shared fixtures: parameters, short simulated logs, and small files on disk."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

# Property tests draw the same examples on every run (CI must not be flaky);
# HYPOTHESIS_PROFILE=explore draws new ones, to hunt for bugs by hand.
settings.register_profile("ci", derandomize=True, database=None)
settings.register_profile("explore", max_examples=1000)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))

sys.path.insert(0, str(Path(__file__).parent))

from epslog.params import default_params  # noqa: E402

REPO = Path(__file__).resolve().parent.parent
SAMPLE_LOGS = REPO / "sample_logs"


@pytest.fixture(scope="session")
def params():
    return default_params()


@pytest.fixture(scope="session")
def paper_log(params):
    """The full simulated paper scenario (22 s at 1 kHz), seed 7."""
    from epslog.sim import simulate

    return simulate("paper", params, rng=np.random.default_rng(7))


@pytest.fixture(scope="session")
def short_log(params):
    """Three seconds of the lane-change scenario, seed 3: irregular sample times."""
    from epslog.sim import simulate

    return simulate("lane_change", params, rng=np.random.default_rng(3), duration=3.0)


@pytest.fixture()
def canonical_csv(tmp_path, short_log):
    """A canonical CSV log of ``short_log`` (measured channels only)."""
    from epslog.outputs.tables import write_table

    cols = {"time": short_log.time}
    for name in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force"):
        cols[name] = short_log[name]
    return write_table(tmp_path / "log.csv", cols)
