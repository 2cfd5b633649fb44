"""The motor torque's delay on CAN-rate logs: each input its own 10 ms message, the motor torque a cycle late.

The simulator records the lane change through the ``can-10ms`` profile (the
motor torque's message carries the command of 10 ms before); written as
MCAP (each message on its own clock, read back on the wheel velocity's 100 Hz
clock) and exported onto a 1 ms raster, ``validate`` and ``identify`` must
find those 10 ms within 2 ms, and the wheel velocity on time.  The
sub-sample candidates are checked against plain numpy.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog.identify.plant import identify_files
from epslog.io import read_log
from epslog.params import load_params
from epslog.references.sensors import hold_time, read_between, substep_moments
from epslog.sim.files import simulate_file
from epslog.validation import validate_file

ROOT = Path(__file__).resolve().parent.parent
CYCLE = 0.01  # s: the can-10ms motor torque's delay, one message cycle


@pytest.fixture(scope="module")
def can_logs(tmp_path_factory):
    """The lane change through can-10ms as MCAP, and the same recording on a 1 ms raster (Parquet)."""
    folder = tmp_path_factory.mktemp("can")
    mcap = folder / "lane_change.mcap"
    simulate_file(mcap, scenario="lane_change", seed=1, sensors="can-10ms")
    export = folder / "lane_change_1ms.parquet"
    simulate_file(export, scenario="lane_change", seed=1, sensors="can-10ms-1ms-export")
    return {"mcap": mcap, "export": export, "folder": folder}


def _quiet(call, *args, **kwargs):
    with warnings.catch_warnings():  # the noise monitor's and plausibility warnings are not what is tested here
        warnings.simplefilter("ignore")
        return call(*args, **kwargs)


@pytest.mark.parametrize("kind", ["mcap", "export"])
def test_validate_finds_the_motor_torques_cycle_on_a_can_log(can_logs, kind):
    result = _quiet(validate_file, can_logs[kind], method="implicit")
    motor, wheel = result.delays["motor_torque"], result.delays["wheel_velocity"]
    assert motor.total == pytest.approx(CYCLE, abs=0.002), motor.line()
    assert 'give it delay = "' in motor.line()
    assert wheel.on_time or abs(wheel.total) < 0.5e-3, wheel.line()


def test_identify_writes_the_motor_torques_cycle_on_a_can_log(can_logs, tmp_path):
    found = _quiet(identify_files, [can_logs["mcap"]], output=tmp_path / "can.toml")
    assert found.params.sensor("motor_torque").delay == pytest.approx(CYCLE, abs=0.002)
    assert found.params.sensor("wheel_velocity").delay == 0.0
    assert "[sensors.motor_torque]" in (tmp_path / "can.toml").read_text()


def test_a_command_is_held_over_the_ecus_cycle_not_over_a_slower_logs_step():
    assert hold_time("motor_torque", 0.001) == 0.0005
    assert hold_time("motor_torque", 0.0005) == 0.00025
    assert hold_time("motor_torque", 0.01) == 0.0005
    assert hold_time("wheel_velocity", 0.01) == 0.0


def test_the_cubic_reads_a_cubic_exactly_between_its_samples():
    x = np.arange(40.0)
    poly = lambda u: 0.3 * u**3 - 2.0 * u**2 + u - 7.0  # noqa: E731
    at = np.linspace(1.0, 37.9, 300)
    np.testing.assert_allclose(read_between(poly(x), at), poly(at), rtol=1e-12, atol=1e-8)
    np.testing.assert_array_equal(read_between(poly(x), x), poly(x))


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shifts=st.integers(1, 4), sub=st.integers(2, 10))
def test_the_substep_candidates_moments_equal_those_of_the_shifted_sums(seed, shifts, sub):
    """Each sub-sample candidate's residual moments against the candidate formed by reading the channel at
    ``i + j / sub`` (plain numpy: the cubic of :func:`read_between`) and summed as it is."""
    from epslog.numerics.stats import Moments

    rng = np.random.default_rng(seed)
    n = int(rng.integers(100, 800))
    base = rng.normal(5.0, 1.0, n)
    moving = 40.0 + np.cumsum(rng.normal(size=n)) * 0.1
    keep = np.ones(n, bool)
    keep[: shifts + 2] = keep[n - shifts - 2 :] = False
    rows = np.flatnonzero(keep)
    got = substep_moments(base, moving, -3.0, rows, shifts, sub)
    assert len(got) == 2 * shifts * sub + 1
    for c, j in enumerate(range(-shifts * sub, shifts * sub + 1)):
        want = Moments().add(base[rows] - 3.0 * read_between(moving, rows + j / sub))
        assert got[c].n == want.n
        assert got[c].mean == pytest.approx(want.mean, rel=1e-12)
        assert got[c].m2 == pytest.approx(want.m2, rel=1e-8)


def test_the_motor_torque_held_at_its_ramps_middle_brings_the_rack_force_in(can_logs):
    """The lane change's rack force (a 209 N peak) on the CAN recording, told of its sensors: held between its
    messages, the motor torque lags 5 ms on average and the rack force takes it up (5.5 % of the peak for the
    filter, 1.8 % for the smoother); held at the middle of its ramp between them (4.0 and 1.0 %), the filter's
    is below 4.6 % and the smoother's below 1.3 %."""
    from dataclasses import replace

    from epslog.estimation.estimate import estimate_file
    from epslog.sim import SENSOR_PROFILES

    params = load_params(ROOT / "sample_logs" / "params.toml")
    told = replace(params, sensors={c: s for c, s in SENSOR_PROFILES["can-10ms"].sensors().items()
                                    if c in ("wheel_velocity", "torsion_bar_torque", "motor_torque")})  # fmt: skip
    path = can_logs["folder"] / "lane_change_params.mcap"
    simulate_file(path, scenario="lane_change", seed=1, params=params, sensors="can-10ms")
    truth = read_log(path)
    for method, bound in (("kalman", 4.6), ("smoother", 1.3)):
        est = _quiet(estimate_file, path, params=told, method=method).estimates
        sel = est.time >= 1.0
        t_d, force = (100 * np.sqrt(np.mean((e[sel] - np.interp(est.time[sel], truth.time, truth[k])) ** 2))
                      / np.max(np.abs(truth[k])) for e, k in ((est.driver_torque, "driver_torque"),
                                                              (est.rack_force, "rack_force_true")))  # fmt: skip
        assert force < bound and t_d < 1.0, (method, t_d, force)


def test_the_export_read_with_its_delay_does_as_well_as_the_recording(can_logs):
    """The 1 ms export of the CAN recording, read with the motor torque's delay (which moves that channel's stamps
    off the file's raster), gives the Kalman filter every message back: its errors are the recording's, both
    scored at 1 kHz (the recording read onto that rate), within 2 %."""
    from dataclasses import replace

    from epslog.estimation.estimate import estimate_file
    from epslog.io.options import ReadOptions
    from epslog.sim import SENSOR_PROFILES

    params = load_params(ROOT / "sample_logs" / "params.toml")
    told = replace(params, sensors={c: s for c, s in SENSOR_PROFILES["can-10ms"].sensors().items()
                                    if c in ("wheel_velocity", "torsion_bar_torque", "motor_torque")})  # fmt: skip
    errors = {}
    for kind, read in (("mcap", ReadOptions(rate=1000.0)), ("export", None)):
        truth = read_log(can_logs[kind])
        est = _quiet(estimate_file, can_logs[kind], params=told, method="kalman", read=read).estimates
        sel = est.time >= est.time[0] + 1.0
        cells = []
        for e, k in ((est.driver_torque, "driver_torque"), (est.rack_force, "rack_force_true")):
            t, v = truth.recorded.get(k, (truth.time, truth[k]))
            ref = np.interp(est.time[sel], t, v)
            cells.append(np.sqrt(np.mean((e[sel] - ref) ** 2)) / np.max(np.abs(ref)))
        errors[kind] = np.array(cells)
    np.testing.assert_allclose(errors["export"], errors["mcap"], rtol=0.02)
