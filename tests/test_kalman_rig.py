"""The Kalman methods on signals as rigs record them: quantised, differenced from an angle, on clocks of their own,
resampled by an export tool.

Every log here is built in this file from a simulated 1 kHz log (``epslog.sim.simulate``, seeded): a CAN
recording samples it every 10 ms in phases of its own, at a bus resolution, and goes through the readers'
alignment (``epslog.align.series.align``); an export interpolates (or holds) that recording back onto 1 ms; an
angle sensor's velocity is its quantised ``steering_angle`` differenced every 1 ms.  References are analytic
(the rounding noise ``q / sqrt(12)``, ``a / (w sqrt(6))``) or a plain-numpy filter written out below.
"""

from __future__ import annotations

import functools
import math
import warnings

import numpy as np
import pytest
import scipy.linalg as sla

from epslog.align.series import Clock, Series, align
from epslog.errors import InconsistentNoiseWarning
from epslog.log import Log
from epslog.observers import estimate, run_observers
from epslog.observers import kalman as K
from epslog.observers import kalman_events as KE
from epslog.observers.clocks import held_inputs
from epslog.observers.kalman_noise import noise_floor, quantisation_step
from epslog.observers.rasters import resampled_inputs
from epslog.params import Params, SensorParams

INPUTS = ("wheel_velocity", "torsion_bar_torque", "motor_torque")
DEG = math.pi / 180.0


def rel(est, log, skip=1.0):
    """RMSE of T_d and F after the first ``skip`` seconds, relative to the truth's peak."""
    late = log.time >= log.time[0] + skip
    out = []
    for q, truth in (("driver_torque", "driver_torque"), ("rack_force", "rack_force_true")):
        x, y = getattr(est, q)[late], log[truth][late]
        out.append(float(np.sqrt(np.mean((x - y) ** 2)) / np.max(np.abs(y))))
    return tuple(out)


def quantised(x, q):
    return q * np.round(x / q)


def can_recording(sim: Log, *, phases=(0, 3, 7), period=10, steps=(0.5 * DEG, 0.01, 0.01), late=10) -> Log:
    """The three inputs of ``sim`` as CAN messages, aligned onto the DAQ's 1 kHz clock (which has the references).

    Each message every ``period`` samples in its phase, at the bus resolution ``steps``; the motor torque is
    sent ``late`` samples after it was measured (one cycle), and that delay is taken off its stamps before
    alignment, as the estimators need (what is known of a delay is corrected before them).
    """
    t = sim.time
    daq = Clock(time=t, label="daq", where=lambda i: f"row {i}")
    series = [Series(name=n, values=sim[n], clock=daq) for n in ("rack_force", "driver_torque", "rack_force_true")]
    for name, phase, step in zip(INPUTS, phases, steps):
        k = np.arange(phase, t.size - late, period)
        stamps = t[k + late] if name == "motor_torque" else t[k]  # what the logger saw
        if name == "motor_torque":
            stamps = stamps - (t[k + late] - t[k])  # the delay, corrected
        series.append(Series(name=name, values=quantised(sim[name][k], step),
                             clock=Clock(time=stamps, label=f"message {name}", where=lambda i: f"frame {i}"),
                             required=True))  # fmt: skip
    return align(series, source="can", base="rack_force")


def exported(log: Log, *, hold: bool) -> Log:
    """``log`` as an export tool writes it: every channel on the time base, the recorded ones linearly
    interpolated (as the alignment did) or held from their samples, and nothing kept of the samples themselves."""
    channels = dict(log.channels)
    if hold:
        channels.update(zip(INPUTS, held_inputs(log.time, *(log[k] for k in INPUTS), log.recorded)))
    return Log(time=log.time, channels=channels, source="export.csv")


def angle_velocity(sim: Log) -> Log:
    """``sim`` with the wheel velocity differenced from its quantised (0.1 deg) steering angle every 1 ms."""
    channels = dict(sim.channels)
    v = np.diff(sim["steering_angle"]) / 1e-3
    channels["wheel_velocity"] = np.concatenate([[v[0]], v])
    return Log(time=sim.time, channels=channels, source="angle.csv")


@pytest.fixture(scope="module")
def sim(params):
    from epslog.sim import simulate

    return simulate("paper", params, rng=np.random.default_rng(22))


@pytest.fixture(scope="module")
def can(sim):
    return can_recording(sim)


# --- the noise floor -------------------------------------------------------------------


def test_quantisation_step_and_its_noise_floor():
    rng = np.random.default_rng(1)
    q = 0.01
    walk = np.cumsum(rng.normal(0, 0.004, 50_000)) + 0.3
    x = quantised(walk, q) + 0.003  # an offset: the lattice need not pass through 0
    assert quantisation_step(x) == pytest.approx(q, rel=1e-6)
    assert quantisation_step(x * DEG) == pytest.approx(q * DEG, rel=1e-6)  # a unit conversion keeps it
    # the rounding error of a signal that moves over many steps has the standard deviation q / sqrt(12)
    err = quantised(walk, q) - walk
    assert np.std(err) == pytest.approx(q / math.sqrt(12), rel=0.02)
    # ... which is the floor of the measured noise: a slow channel's residual shows almost none of it
    slow = quantised(np.sin(2 * np.pi * 0.2 * np.arange(20_000) * 1e-3), q)
    level = K.sensor_noise(slow, bounds=[0, slow.size], name="torsion_bar_torque", source="s")
    assert level == pytest.approx(q / math.sqrt(12), rel=1e-6)
    # a difference of two quantised values rounds in several ways: one level, one step
    k = rng.integers(-50, 50, 20_000)
    assert quantisation_step(q * k - q * np.roll(k, 1)) == pytest.approx(q, rel=1e-6)
    # resampled by interpolation at instants of its own (or never quantised), a channel lies on no lattice
    instants = np.sort(rng.uniform(0, x.size - 1, 40_000))
    assert quantisation_step(np.interp(instants, np.arange(x.size), x)) == 0.0
    assert quantisation_step(walk) == 0.0
    # a resolution given in [sensors] is the floor, whatever the values show
    declared = noise_floor(SensorParams(resolution=0.05), measured_step=q, sample_step=1e-3)
    assert declared == pytest.approx(0.05 / math.sqrt(12))
    assert noise_floor(SensorParams(resolution=0.05, noise=0.02), measured_step=0, sample_step=1e-3) == pytest.approx(
        math.hypot(0.02, 0.05 / math.sqrt(12)))


def test_differenced_angle_noise_floor_is_that_of_two_rounded_angles():
    rng = np.random.default_rng(2)
    a, w = 0.1 * DEG, 4e-3
    angle = np.cumsum(rng.normal(0, 0.01, 200_000))  # moves over many steps between samples
    velocity = (quantised(angle[1:], a) - quantised(angle[:-1], a)) / w
    err = velocity - (angle[1:] - angle[:-1]) / w
    floor = noise_floor(SensorParams(angle_resolution=a, window=w), measured_step=0.0, sample_step=1e-3)
    assert floor == pytest.approx(a / (w * math.sqrt(6)))
    assert np.std(err) == pytest.approx(floor, rel=0.02)
    # without a window the velocity is differenced over the sample step
    assert noise_floor(SensorParams(angle_resolution=a), measured_step=0.0, sample_step=w) == pytest.approx(floor)


def test_resolution_declared_in_sensors_floors_the_derived_noise(params, sim):
    sensors = {"torsion_bar_torque": SensorParams(resolution=0.05)}
    p = Params(plant=params.plant, observer=params.observer, tyre=params.tyre, sensors=sensors)
    sig = (sim.time, *(sim[k] for k in INPUTS))
    plain, declared = K.resolve_noise(*sig, params), K.resolve_noise(*sig, p)
    assert plain.torque_noise < 0.01
    assert declared.torque_noise >= 0.05 / math.sqrt(12) * (1 - 1e-12)


# --- the consistency monitor ---------------------------------------------------------------


def test_monitor_is_quiet_on_ideal_logs(params, sim, short_log):
    for log in (sim, short_log):
        for method in ("kalman", "smoother"):
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                est = estimate(log, params, method=method)
            assert est.diagnostics["noise"].raised == ()
    res = K.run_kalman(sim.time, *(sim[k] for k in INPUTS), params)
    windows = np.concatenate(list(res.stats.nis))
    assert windows.size >= 40 and 0.85 < np.mean(windows) < 1.15  # consistent: the NIS averages 1


def test_velocity_differenced_from_an_angle(params, sim):
    log = angle_velocity(sim)
    implicit = rel(estimate(log, params, method="implicit"), log)
    for method in ("kalman", "smoother"):
        with pytest.warns(InconsistentNoiseWarning, match="channel 'wheel_velocity'") as caught:
            est = estimate(log, params, method=method)
        assert len(caught) == 1
        assert "took the angle it was made from" in str(caught[0].message)
        assert all(np.all(np.isfinite(getattr(est, q))) for q in ("driver_torque", "shaft_velocity", "rack_force"))
        got = rel(est, log)
        assert got[0] <= implicit[0] and got[1] <= implicit[1], (method, got, implicit)
        noise = est.diagnostics["noise"]
        assert noise.wheel_angle_noise >= 0.1 * DEG / math.sqrt(12) * (1 - 1e-9)
    # declared in [sensors]: the same model without a warning
    sensors = {"wheel_velocity": SensorParams(angle_resolution=0.1 * DEG, window=1e-3)}
    p = Params(plant=params.plant, observer=params.observer, tyre=params.tyre, sensors=sensors)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        declared = estimate(log, p, method="kalman")
    assert rel(declared, log)[0] <= implicit[0] and rel(declared, log)[1] <= implicit[1]


def _encoder_log(params, seed=22, scenario="paper"):
    """``(log, phi)``: a 1 kHz log whose wheel velocity is a 0.01 deg encoder's angle differenced over 4 samples,
    as an ECU computes it of the angles it read (``phi``, the quantised angle at the log's instants)."""
    from dataclasses import replace

    from epslog.sim import SimulationSettings, recording_sensors, simulate

    sensors = recording_sensors()
    sensors["steering_angle"] = replace(sensors["steering_angle"], resolution=None, jitter=0.0)
    sim = simulate(scenario, params, rng=np.random.default_rng(seed), settings=SimulationSettings(sensors=sensors))
    a, m = 0.01 * DEG, 4
    phi = quantised(sim["steering_angle"], a)
    v = np.concatenate([np.full(m, (phi[m] - phi[0]) / (m * 1e-3)), (phi[m:] - phi[:-m]) / (m * 1e-3)])
    return Log(time=sim.time, channels={**sim.channels, "wheel_velocity": v}, source="encoder.csv"), phi


def test_velocity_differenced_over_several_samples(params):
    # an encoder's 0.01 deg angle differenced over 4 ms, as ECUs compute the wheel velocity
    log, phi = _encoder_log(params)
    a, m = 0.01 * DEG, 4
    sensor = SensorParams(angle_resolution=a, window=m * 1e-3)
    clocks = KE.own_clocks(log.time, *(log[k] for k in INPUTS), {}) or KE._clocks_of(
        log.time, [log[k] for k in INPUTS], {}, ())
    clocks = clocks.with_angle((a, m * 1e-3))
    # the angle rebuilt is the angle itself, up to one constant: not the window's mean of it, not late
    _, rebuilt = clocks.wheel_angle
    assert np.ptp(rebuilt - phi) < 1e-9
    # the naive rebuild (one running sum) is the mean of the window's angles, which this is not
    mean = np.convolve(phi, np.ones(m) / m, mode="valid")
    assert np.ptp(rebuilt[m - 1 :] - mean) > 10 * a
    # declared, both methods measure that angle (at its rounding, no lag) and gain on the velocity alone (the
    # single-rate pass, which measures the velocity with its floor); undeclared, the values show the window
    told = Params(plant=params.plant, observer=params.observer, tyre=params.tyre, sensors={"wheel_velocity": sensor})
    for method, gain in (("smoother", 2.0), ("kalman", 1.04)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", InconsistentNoiseWarning)
            velocity = rel(K.run_kalman(log.time, *(log[k] for k in INPUTS), told, smoother=method == "smoother"),
                           log)  # fmt: skip
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            declared = estimate(log, told, method=method)
            found = estimate(log, params, method=method)
        got = rel(declared, log)
        assert got[0] * gain <= velocity[0] and got[1] <= velocity[1], (method, got, velocity)
        assert rel(found, log) == pytest.approx(got, rel=0.02), method
        for est in (declared, found):
            assert est.diagnostics["noise"].wheel_angle_noise == pytest.approx(a / math.sqrt(12), rel=0.05)


def test_rebuilt_angle_is_the_quantised_angle_of_a_simulated_encoder(params):
    # the simulator's ECU profile: the wheel velocity from a 0.01 deg encoder over 4 ms, 20 us jitter
    from epslog.observers.kalman_angle import rebuilt_angle
    from epslog.sim import SENSOR_PROFILES, SimulationSettings, simulate

    sensors = SENSOR_PROFILES["ecu-1ms"].sensors()
    a = sensors["wheel_velocity"].angle_resolution
    for scenario, seed in (("paper", 1), ("lane_change", 2)):
        log = simulate(scenario, params, rng=np.random.default_rng(seed), settings=SimulationSettings(sensors=sensors),
                       duration=6.0)  # fmt: skip
        assert np.std(np.diff(log.time)) > 1e-5  # the instants jitter
        got = rebuilt_angle(log.time, log["wheel_velocity"], step=a, window=4e-3, tolerance=K.STEP_TOLERANCE)
        truth = log["steering_angle"]  # the same encoder, logged
        assert np.ptp(got - truth) < 1e-3 * a, scenario
        # a lost sample (a step of 2 ms) breaks the interleaving: the sums start again, joined by the velocity
        keep = np.ones(log.time.size, bool)
        keep[3000] = False
        got = rebuilt_angle(log.time[keep], log["wheel_velocity"][keep], step=a, window=4e-3,
                            tolerance=K.STEP_TOLERANCE)  # fmt: skip
        d = got - truth[keep]
        assert np.ptp(d[:2999]) < 1e-3 * a and np.ptp(d[2999:]) < 1e-3 * a
        assert abs(d[2999] - d[0]) <= 2 * a  # the join: within the angle's change over the lost sample, rounded


def test_a_velocity_not_differenced_from_its_own_samples_keeps_the_velocity(params):
    # the angle taken exactly 4 ms before each jittered instant: no whole-sample difference, no exact angle
    from epslog.observers.kalman_angle import rebuilt_angle

    log, _ = _encoder_log(params)
    rng = np.random.default_rng(3)
    t = log.time + np.clip(rng.normal(0.0, 2e-5, log.time.size), -4e-5, 4e-5)
    t[0] = log.time[0]
    a = 0.01 * DEG
    phi = log["steering_angle"]
    before = np.interp(t - 4e-3, t, phi)
    v = (quantised(phi, a) - quantised(before, a)) / 4e-3
    assert rebuilt_angle(t, v, step=a, window=4e-3, tolerance=K.STEP_TOLERANCE) is None
    jittered = Log(time=t, channels={**log.channels, "wheel_velocity": v}, source="encoder.csv")
    told = Params(plant=params.plant, observer=params.observer, tyre=params.tyre,
                  sensors={"wheel_velocity": SensorParams(angle_resolution=a, window=4e-3)})  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        est = estimate(jittered, told, method="kalman")
    assert est.diagnostics["noise"].wheel_angle_noise is None
    assert rel(est, jittered)[0] < 0.02


def test_filter_on_an_ecu_log_with_its_encoder_declared(params, tmp_path):
    # the ecu-1ms profile as a file (offset, delay, 0.01 Nm torque step, a 0.01 deg encoder differenced over 4 ms),
    # its sensors declared as identify and validate report them; against the same run on ideal sensors
    from dataclasses import replace

    from epslog.estimation.estimate import estimate_file
    from epslog.io import read_log
    from epslog.sim import SENSOR_PROFILES
    from epslog.sim.files import simulate_file

    told = replace(params, sensors={k: s for k, s in SENSOR_PROFILES["ecu-1ms"].sensors().items() if k in INPUTS})
    errors = {}
    for profile, p in (("ideal", params), ("ecu-1ms", told)):
        path = tmp_path / f"{profile}.mcap"
        simulate_file(path, scenario="parking", seed=2, params=params, sensors=profile)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            est = estimate_file(path, params=p, method="kalman").estimates
        assert est.diagnostics["noise"].wheel_angle_noise is not None or profile == "ideal"
        truth = read_log(path)
        late = est.time >= 1.0
        errors[profile] = tuple(
            float(np.sqrt(np.mean((getattr(est, q)[late] - ref) ** 2)) / np.max(np.abs(ref)))
            for q, ref in ((q, np.interp(est.time, truth.time, truth[name])[late])
                           for q, name in (("driver_torque", "driver_torque"), ("rack_force", "rack_force_true"))))
    # the encoder's angle measured: T_d within 2.6 times the ideal error, F within 1.8 (the window's velocity
    # measured instead: 3.1 and 1.9)
    assert errors["ecu-1ms"][0] < 2.6 * errors["ideal"][0], errors
    assert errors["ecu-1ms"][1] < 1.8 * errors["ideal"][1], errors


# --- inputs on their own clocks ---------------------------------------------------------------


def test_alignment_keeps_the_samples_it_resampled(sim, can):
    assert set(can.recorded) == set(INPUTS)  # the DAQ's channels are on the base clock: not resampled
    assert can.metadata["recorded"] == list(can.recorded)
    t, v = can.recorded["wheel_velocity"]
    assert np.all(np.diff(t) > 0) and np.median(np.diff(t)) == pytest.approx(0.01, rel=1e-3)
    np.testing.assert_array_equal(can["wheel_velocity"], np.interp(can.time, t, v))
    # one clock: nothing to keep
    clock = Clock(time=sim.time, label="t", where=str)
    one = align([Series(name=k, values=sim[k], clock=clock) for k in INPUTS], source="s")
    assert one.recorded == {}


def test_can_recording_within_the_targets(params, sim, can):
    ideal = rel(estimate(sim, params, method="kalman"), sim)
    on_clocks = rel(estimate(can, params, method="kalman"), can)
    assert on_clocks[0] <= 0.015 and on_clocks[1] <= 0.03, on_clocks
    # the samples at their own instants beat the same filter on the aligned (interpolated) values, whose
    # straight stretches read as a perfect sensor until the monitor raises their noise
    with pytest.warns(InconsistentNoiseWarning, match="channel 'torsion_bar_torque'"):
        grid = K.run_kalman(can.time, *(can[k] for k in INPUTS), params)
    assert on_clocks[1] < rel(grid, can)[1]
    # a tenth of the samples: the causal filter's error between its updates grows, about three times the
    # same filter's on the 1 kHz log (docs/kalman.md); a guard against losing more than that
    assert on_clocks[0] < 4 * ideal[0] and on_clocks[1] < 4 * ideal[1]
    smooth = rel(estimate(can, params, method="smoother"), can)
    assert smooth[0] < on_clocks[0] and smooth[1] < on_clocks[1]


@pytest.mark.parametrize("hold", [False, True])
def test_resampled_export_within_twice_the_can_recording(params, can, hold):
    export = exported(can, hold=hold)
    assert export.recorded == {}
    found = resampled_inputs(export.time, *(export[k] for k in INPUTS), export.restarts)
    assert set(found) == set(INPUTS)
    for name, (t, v) in found.items():  # the samples the export was made from, rebuilt
        t_own, v_own = can.recorded[name]
        j = np.clip(np.searchsorted(t_own, t), 1, t_own.size - 1)
        j = np.where(np.abs(t_own[j - 1] - t) < np.abs(t_own[j] - t), j - 1, j)
        assert np.max(np.abs(t_own[j] - t)) <= 0.6e-3  # within the step of the file they showed in
        np.testing.assert_allclose(v, v_own[j], rtol=0, atol=1e-9 * np.max(np.abs(v_own)))
    own = rel(estimate(can, params, method="kalman"), can)
    got = rel(estimate(export, params, method="kalman"), export)
    assert got[0] <= 2 * own[0] and got[1] <= 2 * own[1], (got, own)


def test_a_linear_export_is_rebuilt_where_it_sat_on_one_level():
    # 10 ms messages of a quantised channel that sits on one level for its first 1.5 s and for 1.2 s in the middle
    # (120 messages in a row that repeat the value): a linear export is flat there, with no kink to find
    t_s = 0.004 + 0.01 * np.arange(600)
    still = (t_s < 1.5) | (np.abs(t_s - 3.5) < 0.6)
    v_s = quantised(np.where(still, 0.0, 0.3 * np.sin(2 * np.pi * 0.7 * t_s)), 0.01)
    t = 1e-3 * np.arange(4, 5995)
    from epslog.observers.rasters import rebuilt_samples

    got = rebuilt_samples(t, np.interp(t, t_s, v_s))
    assert got is not None
    # every message, the repeated ones too: the filter measures the wheel at rest as it measures it moving
    assert got[0].size == t_s.size
    np.testing.assert_allclose(got[0], t_s, rtol=0, atol=1e-9)
    np.testing.assert_allclose(got[1], v_s, rtol=0, atol=1e-12)


def test_an_export_read_with_the_motor_torques_delay_is_rebuilt_whole(params, can):
    """The linear export of the CAN recording, read with its motor torque's delay declared: the reader moves that
    channel's stamps back by the delay, so it comes on a 1 ms clock of its own, and the other two are the
    export's values on the log's raster.  Every input's samples are rebuilt, and the filter does as well as on the
    recording itself."""
    late = 0.01
    export = exported(can, hold=False)
    t_m, v_m = can.recorded["motor_torque"]
    raster = export.time[export.time >= t_m[0] + late - 1e-9]
    file_tm = np.interp(raster, t_m + late, v_m)  # the export of the stamps the logger saw, a cycle late
    moved = (raster - late, file_tm)
    time = raster[raster <= raster[-1] - late + 1e-9]
    channels = {k: np.interp(time, export.time, v) for k, v in export.channels.items()}
    channels["motor_torque"] = np.interp(time, *moved)
    log = Log(time=time, channels=channels, source="export.mcap", recorded={"motor_torque": moved})
    samples, how = KE.input_samples(log.time, *(log[k] for k in INPUTS), log.recorded, log.restarts)
    assert how == "resampled" and set(samples) == set(INPUTS)
    for name, (t, v) in samples.items():  # the recording's own samples, rebuilt
        t_own, v_own = can.recorded[name]
        j = np.clip(np.searchsorted(t_own, t), 1, t_own.size - 1)
        j = np.where(np.abs(t_own[j - 1] - t) < np.abs(t_own[j] - t), j - 1, j)
        assert np.max(np.abs(t_own[j] - t)) <= 0.1e-3, name  # the jitter of the file's instants
        assert t.size >= t_own[(t_own >= t[0]) & (t_own <= t[-1])].size - 2, name  # every message
        np.testing.assert_allclose(v, np.interp(t, t_own, v_own), rtol=0, atol=1e-6 * np.max(np.abs(v_own)))
    span = (can.time >= time[0]) & (can.time <= time[-1])
    own = estimate(can, params, method="kalman")
    got = estimate(log, params, method="kalman")
    late_ = log.time >= log.time[0] + 1.0
    for q, truth in (("driver_torque", "driver_torque"), ("rack_force", "rack_force_true")):
        ref = log[truth][late_]
        e_got = np.sqrt(np.mean((getattr(got, q)[late_] - ref) ** 2))
        e_own = np.sqrt(np.mean((getattr(own, q)[span][late_] - ref) ** 2))
        assert e_got <= 1.05 * e_own, (q, e_got, e_own)


def test_a_sample_at_an_output_instant_is_in_its_estimate_whatever_the_rounding(params, can):
    # the same log with every instant of its time base one rounding early (as `start + k / rate` can give it):
    # the messages stamped at those instants are still taken in before the estimates there are written
    early = np.nextafter(can.time, -np.inf)
    log = Log(time=early, channels=dict(can.channels), source="can", recorded=dict(can.recorded))
    want = estimate(can, params, method="kalman")
    got = estimate(log, params, method="kalman")
    scale = np.max(np.abs(want.rack_force))
    np.testing.assert_allclose(got.rack_force, want.rack_force, rtol=0, atol=1e-9 * scale)
    np.testing.assert_allclose(got.driver_torque, want.driver_torque, rtol=0,
                               atol=1e-9 * np.max(np.abs(want.driver_torque)))  # fmt: skip


def test_a_log_sampled_at_its_own_rate_is_not_taken_as_resampled(sim, short_log):
    for log in (sim, short_log, angle_velocity(sim)):
        assert resampled_inputs(log.time, *(log[k] for k in INPUTS)) == {}


def test_observers_hold_inputs_that_came_on_clocks_of_their_own(params, can):
    est = estimate(can, params, method="implicit")
    held = held_inputs(can.time, *(can[k] for k in INPUTS), can.recorded)
    want = run_observers(can.time, *held, params, method="implicit", restarts=can.restarts)
    np.testing.assert_array_equal(est.driver_torque, want.driver_torque)
    np.testing.assert_array_equal(est.rack_force, want.rack_force)
    t, v = can.recorded["torsion_bar_torque"]
    i = np.searchsorted(t, can.time, side="right") - 1
    np.testing.assert_array_equal(held[1], v[np.maximum(i, 0)])  # the last sample at or before each instant


def test_estimate_says_how_it_took_the_inputs(tmp_path, params, sim):
    from click.testing import CliRunner

    from epslog.cli import cli
    from epslog.testing.writers import Mf4Group, write_mf4_log

    t = sim.time
    k = np.arange(0, t.size - 10, 10)
    groups = [Mf4Group(time=t[k + p], channels={name: (sim[name][k + p], unit)}, comment="10 ms")
              for p, (name, unit) in zip((0, 3, 6), (("wheel_velocity", "rad/s"), ("torsion_bar_torque", "Nm"),
                                                     ("motor_torque", "Nm")))]  # fmt: skip
    groups.append(Mf4Group(time=t[:-10], channels={"rack_force": (sim["rack_force"][:-10], "N")}, comment="1 kHz"))
    path = write_mf4_log(tmp_path / "bus.mf4", groups)
    lines = {}
    for method in ("kalman", "implicit"):
        res = CliRunner().invoke(cli, ["estimate", str(path), "-o", str(tmp_path / f"{method}.csv"), "--method", method,
                                       "--rate", "1000"])  # fmt: skip
        assert res.exit_code == 0, res.output
        lines[method] = res.output.strip().splitlines()
    assert lines["kalman"][-1].endswith("inputs on their own clocks (10 ms, 10 ms, 10 ms): kalman takes each sample "
                                        "at its own instant")  # fmt: skip
    assert lines["implicit"][-1].endswith("observers on the 1 ms grid, inputs held")
    one = CliRunner().invoke(cli, ["estimate", str(tmp_path / "kalman.csv"), "-o", str(tmp_path / "x.csv")])
    assert len(one.output.strip().splitlines()) == 1  # one clock: nothing to say


# --- the multi-rate update against plain numpy -------------------------------------------------


def reference_events(t_out, own, plant, noise, *, h_nominal, smooth=False):
    """The event-driven filter (and smoother) of ``docs/kalman.md`` written out with scipy's ``expm``.

    Every step exact; at a measurement the covariance propagated from the measurement before over the whole
    step (the held input's noise constant over it), a scalar or 2 x 2 update in Joseph form; an output instant
    the state predicted there.  Smoother: RTS over the measurements, an output between ``j`` and ``j + 1`` at
    ``x_f + (Phi(d) P_j Phi(d)' + Qd(d)) Phi(t[j+1] - tau)' inv(P-[j+1]) (x_s[j+1] - x_p[j+1])``.
    """
    model = K.continuous_model(plant)
    A, B, H, n = model.A, model.B, model.H, model.A.shape[0]
    M = np.zeros((n + 1, n + 1))
    M[:n, :n], M[:n, n] = A, B
    Qc = np.zeros((n, n))
    Qc[K.I_DTD, K.I_DTD], Qc[K.I_DF, K.I_DF] = noise.driver_torque_q, noise.rack_force_q
    R = np.diag([noise.wheel_velocity_noise**2, noise.torque_noise**2])

    @functools.cache
    def trans(h):
        E = sla.expm(M * h)
        return E[:n, :n], E[:n, n]

    @functools.cache
    def disc(h):
        Phi, Gam = trans(h)
        V = sla.expm(np.block([[-A, Qc], [np.zeros((n, n)), A.T]]) * h)
        Qd = V[n:, n:].T @ V[:n, n:]
        return Phi, 0.5 * (Qd + Qd.T) + noise.motor_torque_noise**2 * np.outer(Gam, Gam)

    Phi0, Qd0 = disc(h_nominal)
    (t1, v1), (t2, v2), (tu, vu) = (own[k] for k in INPUTS)
    t0 = t_out[0]

    def at_start(t, v):
        i = np.searchsorted(t, t0, "right")
        return v[i - 1] if i > 0 else v[0]

    x = K._initial_state(at_start(t1, v1), at_start(t2, v2), at_start(tu, vu), plant)
    u = at_start(tu, vu)
    P = np.diag(100 * np.diag(sla.solve_discrete_are(Phi0.T, H.T, Qd0, R)))
    times = np.union1d(np.union1d(t_out, t1), np.union1d(t2, tu))
    times = times[(times > t0) & (times <= t_out[-1])]
    filtered = {t0: x.copy()}
    meas = [(t0, x.copy(), x.copy(), P.copy(), None, None)]  # time, x_f, x_p, P_f, P_p, Phi
    t_prev = t_meas = t0
    for te in times:
        Phi, Gam = trans(te - t_prev)
        x = Phi @ x + Gam * u
        rows = [c for c, t in ((0, t1), (1, t2)) if np.any(t == te)]
        if rows:
            Phc, Qdc = disc(te - t_meas)
            Pp = Phc @ P @ Phc.T + Qdc
            Hm, Rm = H[rows], R[np.ix_(rows, rows)]
            y = np.array([(v1, v2)[c][np.searchsorted((t1, t2)[c], te)] for c in rows])
            Kg = Pp @ Hm.T @ np.linalg.inv(Hm @ Pp @ Hm.T + Rm)
            xp = x.copy()
            x = x + Kg @ (y - Hm @ x)
            I_KH = np.eye(n) - Kg @ Hm
            P = I_KH @ Pp @ I_KH.T + Kg @ Rm @ Kg.T
            meas.append((te, x.copy(), xp, P.copy(), Pp, Phc))
            t_meas = te
        if np.any(tu == te):
            u = vu[np.searchsorted(tu, te)]
        filtered[te] = x.copy()
        t_prev = te
    sel = [K.I_TD, K.I_WT, K.I_F]
    if not smooth:
        return np.array([filtered[t][sel] for t in t_out])
    smoothed = dict(filtered)
    xs_next = meas[-1][1]
    for j in range(len(meas) - 2, -1, -1):
        tj, xf, _, Pf, _, _ = meas[j]
        tk, _, xpk, _, Ppk, Phik = meas[j + 1]
        lam = np.linalg.solve(Ppk, xs_next - xpk)
        xs_next = xf + Pf @ Phik.T @ lam
        for tau in t_out[(t_out >= tj) & (t_out < tk)]:
            d = tau - tj
            if d == 0:
                smoothed[tau] = xs_next
                continue
            Phd, Qdd = disc(d)
            smoothed[tau] = filtered[tau] + (Phd @ Pf @ Phd.T + Qdd) @ trans(tk - tau)[0].T @ lam
    return np.array([smoothed[t][sel] for t in t_out])


@pytest.mark.parametrize("smoother", [False, True])
def test_event_passes_match_a_numpy_reference(params, short_log, smoother):
    log = short_log
    t_out = np.arange(0.0, 1.5, 1e-3)
    # messages between the output instants, in phases of their own, the motor torque at twice the rate
    starts = {"wheel_velocity": (0.4e-3, 0.01), "torsion_bar_torque": (3.7e-3, 0.01), "motor_torque": (1.2e-3, 0.005)}
    own = {k: (np.arange(a, 1.5, h), np.interp(np.arange(a, 1.5, h), log.time, log[k])) for k, (a, h) in starts.items()}
    noise = K.KalmanNoise(wheel_velocity_noise=0.003, torque_noise=0.006, motor_torque_noise=0.003,
                          driver_torque_q=200.0, rack_force_q=2e7)  # fmt: skip
    on_grid = [np.interp(t_out, log.time, log[k]) for k in INPUTS]
    got = KE.run_kalman_clocks(t_out, *on_grid, params, recorded=own, noise=noise, smoother=smoother)
    assert sorted(got.stats.nominal_steps) == pytest.approx([3.3e-3, 6.7e-3])  # the two slots of the cycle
    assert got.stats.full_steps < 60  # and their periodic steady state took over
    # the passes hold T_m at the middle of its ramp, centred_hold (tested against numpy below)
    tu, vu = own["motor_torque"]
    ramped = {**own, "motor_torque": (tu, KE.centred_hold(tu, vu, causal=not smoother))}
    want = reference_events(t_out, ramped, params.plant, noise, h_nominal=0.01, smooth=smoother)
    late = t_out > 0.5
    for i, est in enumerate((got.driver_torque, got.shaft_velocity, got.rack_force)):
        peak = np.max(np.abs(want[:, i]))
        err = np.abs(est - want[:, i])
        assert np.max(err) < 1e-4 * peak
        assert np.max(err[late]) < (5e-5 if smoother else 1e-9) * peak


def test_a_coarse_input_is_held_at_its_ramps_middle_causally_for_the_filter():
    rng = np.random.default_rng(3)
    t = np.cumsum(np.full(40, 0.01)) + 0.007
    t[25:] += 0.02  # a lost message: a 30 ms interval
    v = np.cumsum(rng.normal(size=t.size))
    causal, between = KE.centred_hold(t, v, causal=True), KE.centred_hold(t, v, causal=False)
    for k in range(t.size):  # plain numpy: the filter's line through the sample and the one before, 5 ms on
        late = k == 0 or t[k] - t[k - 1] > 0.015
        assert causal[k] == pytest.approx(v[k] if late else v[k] + 0.005 * (v[k] - v[k - 1]) / (t[k] - t[k - 1]),
                                          abs=1e-12)  # fmt: skip
    mid = np.interp(0.5 * (t[:-1] + t[1:]), t, v)  # the smoother's: the middle of the line to the next
    np.testing.assert_allclose(between[:24], mid[:24], atol=1e-12)
    assert between[24] == v[24] and between[-1] == v[-1]  # held before the lost message, and at the end
    later = v.copy()  # causal: no held value before a sample depends on it
    later[30] += 5.0
    np.testing.assert_array_equal(KE.centred_hold(t, later, causal=True)[:30], causal[:30])
    fine = np.arange(100) * 1e-3  # an input at 1 ms or finer is held as it came
    np.testing.assert_array_equal(KE.centred_hold(fine, fine * 2, causal=True), fine * 2)


def test_event_filter_on_one_clock_is_the_single_rate_filter(params, short_log):
    sig = (short_log.time, *(short_log[k] for k in INPUTS))
    noise = K.resolve_noise(*sig, params)
    own = {k: (short_log.time, short_log[k]) for k in INPUTS}
    for smoother in (False, True):
        a = K.run_kalman(*sig, params, noise=noise, smoother=smoother)
        b = KE.run_kalman_clocks(*sig, params, recorded=own, noise=noise, smoother=smoother)
        for x, y in ((a.driver_torque, b.driver_torque), (a.rack_force, b.rack_force)):
            assert np.max(np.abs(x - y)) < 2e-4 * np.max(np.abs(x))


def test_multirate_logs_are_estimated_whole_and_validated(params, can):
    from epslog.observers.streams import BlockAccess, NotStreamable, open_kalman
    from epslog.validation.validate import validate_log

    access = BlockAccess(n=len(can), step=1e-3, rows=lambda a, b: None, recorded=can.recorded)
    with pytest.raises(NotStreamable, match="clocks of their own"):
        open_kalman(params, access, method="kalman", smoother=False)
    result = validate_log(can, params, method="kalman")
    direct = estimate(can, params, method="kalman")
    sel = (can.time >= result.window[0]) & (can.time <= result.window[1])
    rmse = float(np.sqrt(np.mean((direct.rack_force[sel] - can["rack_force_true"][sel]) ** 2)))
    assert result.quantities["rack_force"].rmse == pytest.approx(rmse, rel=1e-6)
    assert rmse < 0.03 * np.max(np.abs(can["rack_force_true"]))


def test_a_long_export_or_angle_log_is_read_whole(params, sim, can):
    from epslog.observers.streams import BlockAccess, KalmanFilterStream, NotStreamable, open_kalman

    def access(log):
        arrays = BlockAccess.of_arrays(log.time, *(log[k] for k in INPUTS), step=1e-3).arrays
        return BlockAccess(n=len(log), step=1e-3, rows=lambda a, b: tuple(x[a:b] for x in arrays))

    for log, why in ((exported(can, hold=False), "resampled"), (exported(can, hold=True), "resampled"),
                     (angle_velocity(sim), "differenced from an angle")):  # fmt: skip
        with pytest.raises(NotStreamable, match=why):
            open_kalman(params, access(log), method="kalman", smoother=False)
    with open_kalman(params, access(sim), method="kalman", smoother=False) as stream:  # one clock: streamed
        assert isinstance(stream, KalmanFilterStream)


# --- the fit's excerpts of a long log ----------------------------------------------------------


def test_fit_excerpts_are_the_active_ones():
    bounds = [0, 1_000_000]
    busy = (700_000, 720_000)

    def score(a, b):
        return float(max(0, min(b, busy[1]) - max(a, busy[0])))

    pieces = K.active_excerpts(bounds, score)
    assert len(pieces) == K.FIT_EXCERPTS and sum(b - a for a, b in pieces) <= K.FIT_SAMPLES
    assert any(a < busy[1] and b > busy[0] for a, b in pieces)
    assert all(0 <= a < b <= 1_000_000 for a, b in pieces) and pieces == sorted(pieces)
    # a short log is fitted whole, as before
    assert K.active_excerpts([0, 20_000], score) == [(0, 20_000)]


def test_a_long_log_repeating_a_manoeuvre_is_fitted_on_its_manoeuvres(params, sim):
    # the paper scenario 40 times over (restarts at the joins): four excerpts spread evenly over it all fall
    # on one quiet phase of the manoeuvre and fit a density far too low for the rest
    reps = 40
    n = sim.time.size
    time = np.concatenate([sim.time + i * (sim.time[-1] + 1e-3) for i in range(reps)])
    tiled = Log(time=time, channels={k: np.tile(v, reps) for k, v in sim.channels.items()}, source="tiled",
                restarts=tuple(i * n for i in range(1, reps)))  # fmt: skip
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # consistent: no noise raised
        est = estimate(tiled, params, method="kalman")
    got, once = rel(est, tiled), rel(estimate(sim, params, method="kalman"), sim)
    assert got[0] < 1.25 * once[0] and got[1] < 1.25 * once[1], (got, once)
