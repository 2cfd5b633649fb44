"""One recording in every format gives the same log and the same estimates."""

from __future__ import annotations

import numpy as np
import pytest

from epslog.io import read_log
from epslog.observers.run import estimate
from epslog.testing.writers import MEASURED, quantized_time, write_examples

FORMATS = ("canonical_csv", "comma_csv", "semicolon_csv", "parquet", "mcap_json", "mcap_protobuf", "mcap_ros2", "mf4",
           "rosbag2_db3", "rosbag2_mcap", "rosbag1")  # fmt: skip


@pytest.fixture(scope="module")
def exact_recording(params):
    """Three seconds at 512 Hz without jitter: every time is exact in s, ms and ns."""
    from dataclasses import replace

    from epslog.sim import SimulationSettings, recording_sensors, simulate

    sensors = {channel: replace(sensor, jitter=0.0) for channel, sensor in recording_sensors().items()}
    settings = SimulationSettings(rate=512.0, sensors=sensors)
    return simulate("lane_change", params, rng=np.random.default_rng(8), duration=3.0, settings=settings)


@pytest.fixture(scope="module")
def exact_files(tmp_path_factory, exact_recording):
    folder = tmp_path_factory.mktemp("exact")
    log = exact_recording
    return write_examples(folder, {c: log[c] for c in MEASURED}, time=log.time)


def test_every_format_gives_the_same_samples_and_estimates(exact_files, params):
    ref_log = read_log(*exact_files["canonical_csv"][:1])
    ref = estimate(ref_log, params)
    assert set(exact_files) == set(FORMATS)
    for fmt in FORMATS:
        path, mapping = exact_files[fmt]
        log = read_log(path, mapping=mapping)
        np.testing.assert_array_equal(log.time, ref_log.time, err_msg=fmt)
        for name in MEASURED:
            np.testing.assert_array_equal(log[name], ref_log[name], err_msg=f"{fmt} {name}")
        est = estimate(log, params)
        for q in ("driver_torque", "shaft_velocity", "rack_force", "kappa5"):
            want = getattr(ref, q)
            np.testing.assert_allclose(getattr(est, q), want, rtol=1e-9, atol=1e-9 * np.max(np.abs(want)), err_msg=f"{fmt} {q}")


def rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


def accuracy(log, truth, params):
    """The core's accuracy measures, against the simulation's ground truth at the log's instants."""
    est = estimate(log, params)
    tq = quantized_time(truth.time)
    idx = np.searchsorted(tq, log.time)
    np.testing.assert_array_equal(tq[idx], log.time)  # the time base is the wheel_velocity samples
    sel = log.time >= log.time[0] + 1.0
    T_d, F, om = truth["driver_torque"][idx][sel], truth["rack_force_true"][idx][sel], truth["shaft_velocity"][idx][sel]
    return {
        "driver_torque": rmse(est.driver_torque[sel], T_d) / np.max(np.abs(T_d)),
        "rack_force": rmse(est.rack_force[sel], F) / np.max(np.abs(F)),
        "shaft_velocity": rmse(est.shaft_velocity[sel], om),
    }


@pytest.mark.slow
def test_topics_at_different_rates_meet_the_accuracy_targets(tmp_path, params):
    """A 1 kHz recording, jittered, whose motor topic ran at 500 Hz and rack force at 200 Hz."""
    from epslog.sim import simulate

    truth = simulate("lane_change", params, rng=np.random.default_rng(11), duration=6.0)
    t = quantized_time(truth.time)
    files = write_examples(tmp_path, {c: truth[c] for c in MEASURED}, time=t,
                           rates={"/eps/motor": 2, "/testbed/rack": 5, "mf4_slow": 4},
                           formats=("canonical_csv", "mcap_ros2", "mcap_json", "mf4"))  # fmt: skip
    base = accuracy(read_log(files["canonical_csv"][0]), truth, params)
    for fmt in ("mcap_ros2", "mcap_json", "mf4"):
        path, mapping = files[fmt]
        log = read_log(path, mapping=mapping)
        if fmt.startswith("mcap"):
            assert log.metadata["sample_rates"]["motor_torque"] == pytest.approx(500, rel=0.01)
            assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(200, rel=0.01)
        e = accuracy(log, truth, params)
        # the accuracy targets of the README (lane change: 10 % for the small rack forces)
        assert e["driver_torque"] <= 0.03, (fmt, e)
        assert e["shaft_velocity"] <= 0.05, (fmt, e)
        assert e["rack_force"] <= 0.10, (fmt, e)
        # and the slower motor topic costs little against the full-rate table
        assert e["driver_torque"] <= base["driver_torque"] + 0.01, (fmt, e, base)


def test_jittered_recording_reads_the_same_to_the_last_bits(tmp_path, short_log):
    """With irregular 1 kHz stamps and unit conversions the samples agree to rounding."""
    t = quantized_time(short_log.time)
    files = write_examples(tmp_path, {c: short_log[c] for c in MEASURED}, time=t)
    ref = read_log(files["canonical_csv"][0])
    for fmt in FORMATS[1:]:
        path, mapping = files[fmt]
        log = read_log(path, mapping=mapping)
        np.testing.assert_allclose(log.time, ref.time, rtol=0, atol=1e-15, err_msg=fmt)
        for name in MEASURED:
            np.testing.assert_allclose(log[name], ref[name], rtol=1e-15, atol=1e-300, err_msg=f"{fmt} {name}")
