"""Sensors in the simulator: each effect measured on the log, independently of the code that makes it."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from epslog.cli import cli
from epslog.errors import ParameterError
from epslog.io import read_log
from epslog.io.read import open_source
from epslog.params import SensorParams, load_params
from epslog.sim import SCENARIOS, SENSOR_PROFILES, SimulationSettings, export_raster, simulate, simulate_file
from epslog.sim.sensors import MEASURED, TRUTH, choose_sensors, parse_sensor_tables, recording_sensors, sensors_toml

#: Exact sensors on a steady raster: the truth as it is, channel by channel.
EXACT = {channel: SensorParams() for channel in MEASURED}
DT = 1e-3


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def sim(params, sensors, *, scenario="paper", seed=0, duration=4.0):
    return simulate(scenario, params, rng=np.random.default_rng(seed), duration=duration,
                    settings=SimulationSettings(sensors=sensors))  # fmt: skip


# --- the default simulation ---------------------------------------------------------------------


@pytest.mark.parametrize("name", ["paper", "parking", "lane_change"])
def test_the_default_simulation_is_the_one_the_sample_logs_were_made_with(name):
    """The shipped logs (seed 1) came from the simulator before sensors were described: same samples."""
    shipped = pq.read_table(SAMPLE_LOGS / f"{name}.parquet")
    log = simulate(name, load_params(SAMPLE_LOGS / "params.toml"), rng=np.random.default_rng(1))
    assert not log.recorded
    np.testing.assert_array_equal(log.time, shipped["time"].to_numpy())
    for channel in MEASURED:
        np.testing.assert_array_equal(log[channel], shipped[channel].to_numpy(), err_msg=channel)
    for channel in TRUTH:  # the truth is not quantised: the build of the compiled loop may move its last digits
        np.testing.assert_allclose(log[channel], shipped[channel].to_numpy(), rtol=1e-9, atol=1e-9)


def test_the_ideal_profile_is_the_default(params):
    a = simulate("lane_change", params, rng=np.random.default_rng(4), duration=2.0)
    b = sim(params, SENSOR_PROFILES["ideal"].sensors(), scenario="lane_change", seed=4, duration=2.0)
    assert list(a.channels) == list(b.channels)
    for name in a.channels:
        np.testing.assert_array_equal(a[name], b[name])


@pytest.mark.parametrize("profile", sorted(SENSOR_PROFILES))
def test_a_seed_reproduces_a_profile(params, profile):
    sensors = SENSOR_PROFILES[profile].sensors()
    a, b = sim(params, sensors, seed=3, duration=2.0), sim(params, sensors, seed=3, duration=2.0)
    c = sim(params, sensors, seed=4, duration=2.0)
    for name in a.channels:
        np.testing.assert_array_equal(a[name], b[name])
    assert not np.array_equal(a["torsion_bar_torque"], c["torsion_bar_torque"])


# --- each effect --------------------------------------------------------------------------------


@pytest.mark.parametrize("profile", sorted(SENSOR_PROFILES))
def test_every_channel_is_a_multiple_of_its_resolution(params, profile):
    log = sim(params, SENSOR_PROFILES[profile].sensors(), duration=2.0)
    tables = recording_sensors((profile, SENSOR_PROFILES[profile].sensors()))
    for channel, sensor in tables.items():
        values = log.recorded.get(channel, (log.time, log[channel]))[1]
        step = sensor.resolution
        if step is None and sensor.angle_resolution is not None:  # a difference of two quantised angles
            step = sensor.angle_resolution / (sensor.window or DT)
        if step is None:
            continue
        steps = values / step
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-6, err_msg=channel)
        assert len(np.unique(np.round(steps))) > 1, channel  # 0.1 deg over 1 ms: 1.7 rad/s a step


def test_an_offset_is_the_mean_difference_from_the_truth_and_noise_its_spread(params):
    sensors = EXACT | {"rack_force": SensorParams(offset=50.0, noise=3.0, resolution=1.0)}
    log = sim(params, sensors, duration=10.0)
    diff = log["rack_force"] - log["rack_force_true"]
    assert abs(np.mean(diff) - 50.0) < 4 * 3.0 / np.sqrt(diff.size)
    assert np.std(diff) == pytest.approx(np.hypot(3.0, 1.0 / np.sqrt(12)), rel=0.03)


def test_the_torque_sensor_offset_is_logged_and_read_by_the_ecu(params):
    """(1a) gives the true torque; the motor torque is the ECU's boost curve of the torque as logged."""
    s = SimulationSettings()
    torque = SensorParams(offset=0.08, resolution=0.01)
    log = sim(params, EXACT | {"torsion_bar_torque": torque}, scenario="parking", duration=6.0)
    p, t = params.plant, log.time
    om_s, y2 = log["wheel_velocity"], log["torsion_bar_torque"]
    true_y2 = log["driver_torque"][1:-1] - p.d_s * om_s[1:-1] - p.J_s * (om_s[2:] - om_s[:-2]) / (t[2:] - t[:-2])
    assert np.mean(y2[1:-1] - true_y2) == pytest.approx(0.08, abs=0.002)
    speed = SCENARIOS["parking"].profile_at(t).speed
    gain = s.boost_standstill / (1.0 + speed / s.boost_speed)
    assist = (gain * y2**3 / (y2**2 + s.tau0**2) - s.c_damp * log["shaft_velocity"]) / p.r_m
    np.testing.assert_allclose(log["motor_torque"], np.clip(assist, -s.Tm_max, s.Tm_max), rtol=1e-12, atol=1e-12)
    # and the loop reacts to it: another offset, another drive
    other = sim(params, EXACT | {"torsion_bar_torque": replace(torque, offset=0.0)}, scenario="parking", duration=6.0)
    assert np.max(np.abs(other["driver_torque"] - log["driver_torque"])) > 0.01


def test_a_delay_is_the_lag_that_best_matches_the_truth(params):
    log = sim(params, EXACT | {"rack_force": SensorParams(delay=0.005)})
    F, truth = log["rack_force"], log["rack_force_true"]
    lags = np.arange(0, 20)
    errors = [np.mean((F[20:] - truth[20 - k : F.size - k]) ** 2) for k in lags]
    assert lags[int(np.argmin(errors))] * DT == pytest.approx(0.005)
    assert min(errors) < 1e-20 * np.mean(truth**2)
    # half a step late: midway between two samples of the truth
    half = sim(params, EXACT | {"rack_force": SensorParams(delay=0.0005)})
    np.testing.assert_allclose(half["rack_force"][1:], 0.5 * (truth[1:] + truth[:-1]), rtol=1e-12, atol=1e-9)


def test_a_delay_is_the_loggers_the_motor_torque_held_as_applied(params):
    now = sim(params, EXACT)
    late = sim(params, EXACT | {"motor_torque": SensorParams(delay=0.002)})
    for name in TRUTH:  # the loop is the same
        np.testing.assert_array_equal(now[name], late[name])
    np.testing.assert_array_equal(late["motor_torque"][2:], now["motor_torque"][:-2])


def test_own_clocks_have_the_rate_phase_and_jitter_asked(params):
    can = SensorParams(rate=100.0, phase=0.003, jitter=5e-5)
    log = sim(params, EXACT | {"wheel_velocity": can, "steering_angle": can,
                               "torsion_bar_torque": replace(can, phase=0.006, jitter=0.0)}, duration=20.0)  # fmt: skip
    t, _ = log.recorded["wheel_velocity"]
    k = np.round((t - 0.003) * 100.0)
    np.testing.assert_array_equal(np.diff(k), 1)  # one sample a step, none left out inside
    assert k[0] in (0, 1)
    shift = t - (0.003 + k / 100.0)
    assert np.std(shift) == pytest.approx(5e-5, rel=0.08)
    assert abs(np.mean(shift)) < 4 * 5e-5 / np.sqrt(t.size)
    assert log.recorded["steering_angle"][0] is t  # one message, one clock
    tq, _ = log.recorded["torsion_bar_torque"]
    np.testing.assert_allclose(tq, 0.006 + np.arange(tq.size) / 100.0, rtol=0, atol=1e-12)
    # the channels left on the raster share it, steady without jitter
    raster, _ = log.recorded["rack_force"]
    np.testing.assert_allclose(np.diff(raster), DT, rtol=1e-9)
    # and the log is read on the wheel velocity's clock, the others interpolated there
    inside = (t >= log.time[0]) & (t <= log.time[-1])
    np.testing.assert_array_equal(log.time, t[inside])
    np.testing.assert_allclose(log["torsion_bar_torque"], np.interp(log.time, *log.recorded["torsion_bar_torque"]))


def test_the_raster_jitters_by_the_jitter_of_its_channels(params):
    jittery = {channel: SensorParams(jitter=2e-5) for channel in MEASURED}
    log = sim(params, jittery, duration=20.0)
    assert not log.recorded
    assert np.std(np.diff(log.time)) == pytest.approx(2e-5 * np.sqrt(2), rel=0.05)
    assert log.time[0] == 0.0


def test_a_velocity_from_an_angle_is_the_difference_of_the_quantised_angle_over_the_window(params):
    step = np.deg2rad(0.01)
    log = sim(params, EXACT | {"wheel_velocity": SensorParams(angle_resolution=step, window=0.004)})
    angle = step * np.round(log["steering_angle"] / step)  # the exact angle, quantised here
    np.testing.assert_array_equal(log["wheel_velocity"][4:], (angle[4:] - angle[:-4]) / 0.004)
    # without a window, over one sample step
    one = sim(params, EXACT | {"wheel_velocity": SensorParams(angle_resolution=step)})
    np.testing.assert_array_equal(one["wheel_velocity"][1:], (angle[1:] - angle[:-1]) / DT)
    # on jittered instants, the angles the ECU read at its own instants, m of them apart (not 4 ms before each)
    jittery = {c: SensorParams(jitter=2e-5) for c in MEASURED}
    ecu = sim(params, jittery | {"wheel_velocity": SensorParams(angle_resolution=step, window=0.004, jitter=2e-5),
                                 "steering_angle": SensorParams(resolution=step, jitter=2e-5)})  # fmt: skip
    assert np.std(np.diff(ecu.time)) > 1e-5
    read = ecu["steering_angle"]
    np.testing.assert_allclose(ecu["wheel_velocity"][4:], (read[4:] - read[:-4]) / 0.004, rtol=0, atol=1e-9)


def test_the_ground_truth_stays_exact_on_the_raster(params):
    can = SENSOR_PROFILES["can-10ms"].sensors()
    log = sim(params, can)
    for name in TRUTH:
        t, values = log.recorded[name]
        np.testing.assert_allclose(t, np.arange(4001) * DT, rtol=0, atol=1e-12)
    # at instants of the raster, the log's truth is the raster's sample
    t, F = log.recorded["rack_force_true"]
    k = np.round(log.time / DT).astype(int)
    np.testing.assert_allclose(log["rack_force_true"], F[k], rtol=1e-12, atol=1e-9)


def test_sensor_errors(params):
    with pytest.raises(ParameterError, match=r"\[sensors.driver_torque\]: the simulator writes the ground truth"):
        sim(params, {"driver_torque": SensorParams(noise=1.0)})
    with pytest.raises(ParameterError, match="angle_resolution and window are for a velocity"):
        sim(params, {"rack_force": SensorParams(angle_resolution=1.0)})
    with pytest.raises(ParameterError, match="fewer than 2 samples"):
        sim(params, {"rack_force": SensorParams(rate=1.0, phase=1.5)}, duration=2.0)


def test_sensor_tables_written_read_back():
    tables = recording_sensors(("can", SENSOR_PROFILES["can-10ms"].sensors()))
    again = parse_sensor_tables(sensors_toml(tables, comment="test"), source="again")
    assert again == tables
    exact = parse_sensor_tables(sensors_toml(EXACT, comment="exact"), source="exact")
    assert exact == EXACT  # an empty table: a sensor without any effect, not the ideal one


# --- files --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def can_run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("can")
    files = {suffix: simulate_file(folder / f"can{suffix}", sensors="can-10ms", seed=5, duration=3.0)
             for suffix in (".mcap", ".mf4")}  # fmt: skip
    return folder, files


@pytest.mark.parametrize("suffix", [".mcap", ".mf4"])
def test_a_multi_rate_file_reads_back_each_channel_on_its_own_clock(can_run, suffix):
    _, files = can_run
    result = files[suffix]
    log = result.log
    assert result.clocks == 4  # wheel (with the angle), torque, motor (torque, velocity), the 1 kHz raster
    with open_source(result.output) as src:
        names = [src.lookup(c) for c in MEASURED + TRUTH]
        signals = dict(zip(MEASURED + TRUTH, src.signals(names)))
    for name in MEASURED + TRUTH:
        t, values = log.recorded.get(name, (log.time, log[name]))
        np.testing.assert_allclose(signals[name].clock.time, t, rtol=0, atol=1e-9 if suffix == ".mcap" else 0)
        np.testing.assert_array_equal(signals[name].values, values, err_msg=name)
    assert signals["motor_torque"].clock.time is not signals["torsion_bar_torque"].clock.time
    # read as a log, no mapping: on the wheel velocity's clock, every other channel interpolated onto it
    back = read_log(result.output)
    wheel = signals["wheel_velocity"].clock.time
    assert back.metadata["time_base"] == {"mode": "channel", "channel": "wheel_velocity", "samples": len(back)}
    np.testing.assert_array_equal(back.time, wheel[(wheel >= back.time[0]) & (wheel <= back.time[-1])])
    assert back.time[0] == pytest.approx(0.011) and np.median(np.diff(back.time)) == pytest.approx(0.01)
    for name in MEASURED + TRUTH:
        own = signals[name]
        np.testing.assert_allclose(back[name], np.interp(back.time, own.clock.time, own.values), rtol=1e-12,
                                   atol=1e-9, err_msg=name)  # fmt: skip
        np.testing.assert_allclose(back[name], log[name], rtol=1e-9, atol=1e-4, err_msg=name)


@pytest.mark.parametrize("suffix", [".mcap", ".mf4"])
def test_a_multi_rate_file_keeps_its_metadata(can_run, suffix):
    _, files = can_run
    if suffix == ".mcap":
        from mcap.reader import make_reader

        with open(files[suffix].output, "rb") as fh:
            meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}["epslog"]
    else:
        import xml.etree.ElementTree as ET

        from asammdf import MDF

        mdf = MDF(files[suffix].output)
        meta = {e.get("name"): e.text for e in ET.fromstring(mdf.header.comment).iter("e")}
        mdf.close()
    assert meta["epslog.scenario"] == "paper" and meta["epslog.seed"] == "5"
    assert parse_sensor_tables(meta["epslog.sensors"], source="meta") == recording_sensors(
        ("can", SENSOR_PROFILES["can-10ms"].sensors()))


def test_the_export_is_every_channel_interpolated_onto_one_raster(tmp_path, params):
    res = simulate_file(tmp_path / "export.parquet", sensors="can-10ms-1ms-export", seed=5, duration=3.0)
    table = pq.read_table(res.output)
    time = table["time"].to_numpy()
    np.testing.assert_allclose(np.diff(time), DT, rtol=1e-9)
    assert time[0] == pytest.approx(0.007) and time[-1] <= 2.991 + 1e-9
    can = simulate("paper", res.params, rng=np.random.default_rng(5), duration=3.0,
                   settings=SimulationSettings(sensors=SENSOR_PROFILES["can-10ms"].sensors()))  # fmt: skip
    for name in MEASURED + TRUTH:
        t, values = can.recorded.get(name, (can.time, can[name]))
        np.testing.assert_allclose(table[name].to_numpy(), np.interp(time, t, values), rtol=1e-12, atol=1e-9,
                                   err_msg=name)  # fmt: skip
    # the truth on the raster's instants: its own samples
    t, F = can.recorded["rack_force_true"]
    np.testing.assert_array_equal(table["rack_force_true"].to_numpy(), F[np.round(time / DT).astype(int)])
    assert export_raster(can, 1000.0).metadata["export"]["rate_hz"] == 1000.0


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_a_multi_rate_log_to_a_table_is_refused(tmp_path, suffix):
    res = run("simulate", "--duration", "0.5", "--sensors", "can-10ms", "-o", tmp_path / f"log{suffix}")
    assert res.exit_code == 2
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ") and ".mcap or .mf4" in lines[0]
    assert "--resample" in lines[0] and list(tmp_path.iterdir()) == []
    res = run("simulate", "--duration", "0.5", "--sensors", "can-10ms", "--resample", "500", "-o",
              tmp_path / f"log{suffix}")  # fmt: skip
    assert res.exit_code == 0, res.output
    assert np.median(np.diff(read_log(tmp_path / f"log{suffix}").time)) == pytest.approx(0.002)


def test_single_rate_profiles_go_to_tables(tmp_path):
    res = run("simulate", "--duration", "0.5", "--sensors", "ecu-1ms", "-o", tmp_path / "ecu.csv")
    assert res.exit_code == 0, res.output
    log = read_log(tmp_path / "ecu.csv")
    assert len(log) == 501 and np.all(np.abs(np.round(log["torsion_bar_torque"] / 0.01) * 0.01
                                             - log["torsion_bar_torque"]) < 1e-9)  # fmt: skip


def test_params_tables_apply_and_sensors_over_them(tmp_path):
    rig = tmp_path / "rig.toml"
    rig.write_text("[sensors.rack_force]\noffset = 50.0\n")
    mine = tmp_path / "mine.toml"
    mine.write_text("[sensors.rack_force]\noffset = -20.0\n")
    for extra, offset in (((), 50.0), (("--sensors", mine), -20.0)):
        out = tmp_path / "log.parquet"
        res = run("simulate", "--duration", "1", "--params", rig, *extra, "-o", out)
        assert res.exit_code == 0, res.output
        log = read_log(out)
        np.testing.assert_allclose(log["rack_force"] - log["rack_force_true"], offset, atol=1e-9)
        steps = log["torsion_bar_torque"] * 256  # the channels without a table keep their ideal sensors
        np.testing.assert_allclose(steps, np.round(steps), atol=1e-9)


def test_the_tables_a_log_was_recorded_through_reproduce_it(tmp_path):
    first = simulate_file(tmp_path / "a.parquet", sensors="ecu-1ms", seed=2, duration=1.0, noise_scale=2.0)
    tables = tmp_path / "sensors.toml"
    tables.write_text(pq.read_schema(first.output).metadata[b"epslog.sensors"].decode())
    again = simulate_file(tmp_path / "b.parquet", sensors=tables, seed=2, duration=1.0)
    a, b = pq.read_table(first.output), pq.read_table(again.output)
    for name in a.column_names:
        np.testing.assert_array_equal(a[name].to_numpy(), b[name].to_numpy())


def test_an_input_is_never_overwritten(tmp_path):
    tables = tmp_path / "s.mf4"  # a sensors file, whatever its name
    tables.write_text("[sensors.rack_force]\noffset = 1.0\n")
    res = run("simulate", "--duration", "0.2", "--sensors", tables, "-o", tables)
    assert res.exit_code == 4 and "refusing to overwrite the input file" in res.output and "(the sensors file)" in res.output
    assert tables.read_text() == "[sensors.rack_force]\noffset = 1.0\n"


# --- the option ---------------------------------------------------------------------------------


@pytest.mark.parametrize(("spec", "text", "message"), [
    ("can10ms", None, "--sensors can10ms: no sensor profile or file of that name; did you mean 'can-10ms'"),
    ("missing.toml", None, "--sensors missing.toml: no such file"),
    ("s.toml", "[sensors.wheel_velocity\n", "s.toml: not valid TOML"),
    ("s.toml", "[sensors.wheel_velocity]\nrate = -100\n", "'sensors.wheel_velocity.rate' must be positive"),
    ("s.toml", "[sensors.wheel_velocty]\nrate = 100\n", "unknown channel [sensors.wheel_velocty]"),
    ("s.toml", "[sensors.wheel_velocity]\nrat = 100\n", "unknown key 'rat' in [sensors.wheel_velocity]"),
    ("s.toml", "[plant]\nk_s = 100\n", "a sensors file holds [sensors.<channel>] tables only"),
    ("s.toml", "[sensors.shaft_velocity]\nnoise = 1\n", "the simulator writes the ground truth exact"),
])  # fmt: skip
def test_bad_sensors_are_one_error_line_exit_2(tmp_path, spec, text, message):
    if text is not None:
        spec = tmp_path / spec
        spec.write_text(text)
    res = run("simulate", "--duration", "0.2", "--sensors", spec, "-o", tmp_path / "log.parquet")
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: ") and message in lines[0], res.output
    assert not (tmp_path / "log.parquet").exists()


def test_bad_sensors_from_a_real_process(tmp_path):
    (tmp_path / "s.toml").write_text("[sensors.torsion_bar_torque]\nresolution = 0\n")
    for spec, message in (("s.toml", "'sensors.torsion_bar_torque.resolution' must be positive"),
                          ("angle-0.1", "did you mean 'angle-0.1deg'")):  # fmt: skip
        res = subprocess.run([sys.executable, "-m", "epslog", "simulate", "--duration", "0.2", "--sensors", spec,
                              "-o", "log.parquet"], capture_output=True, text=True, check=False, cwd=tmp_path)  # fmt: skip
        assert res.returncode == 2 and res.stdout == ""
        assert res.stderr.startswith("Error: ") and res.stderr.count("\n") == 1 and message in res.stderr
    assert not (tmp_path / "log.parquet").exists()


def test_the_help_lists_the_profiles_of_the_registry():
    option = next(p for p in cli.commands["simulate"].params if p.name == "sensors")
    shown = " ".join(run("simulate", "--help").output.split()).replace("- ", "-")  # words broken at a hyphen
    for profile in SENSOR_PROFILES.values():
        assert f"{profile.name}: {profile.description}" in option.help
        assert f"{profile.name}: " in shown


def test_choose_sensors_takes_a_profile_before_a_file(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "ideal").write_text("[sensors.rack_force]\n")
    assert choose_sensors("ideal").tables == SENSOR_PROFILES["ideal"].sensors()
    assert choose_sensors("can-10ms-1ms-export").resample == 1000.0
