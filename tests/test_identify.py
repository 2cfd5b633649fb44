"""``epslog identify``: the plant of a second vehicle from its simulated logs, against its truth."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import DataError, ParameterError
from epslog.identify.plant import identify
from epslog.identify.settings import HandsOff, IdentifySettings
from epslog.log import Log
from epslog.params import SensorParams, default_params, load_params, with_plant
from epslog.sim import SCENARIOS, SimulationSettings, recording_sensors, scaled_noise, simulate
from epslog.sim.sensors import MEASURED

ROOT = Path(__file__).resolve().parent.parent
TRUTH = load_params(ROOT / "sample_logs" / "vehicle_b" / "truth.toml")
#: Within 2 % of the truth; the small terms of eq. (1b) within 10 % or these absolute bounds (README).
REL = 0.02
SMALL = {"d_m": 0.02, "F_c": 10.0}


def sim(scenario: str, noise: float, seed: int, *, clean: bool = False) -> Log:
    sensors = scaled_noise(recording_sensors(), noise)
    if clean:  # exact sensors: no noise, no steps, no jitter
        sensors = {channel: SensorParams() for channel in MEASURED}
    return simulate(scenario, TRUTH, rng=np.random.default_rng(seed), settings=SimulationSettings(sensors=sensors))


def without(log: Log, *names: str) -> Log:
    return Log(time=log.time, channels={k: v for k, v in log.channels.items() if k not in names}, source=log.source)


def check_truth(result, keys) -> None:
    for key in keys:
        p = result.parameters[key]
        assert p.status == "identified", (key, p.note, result.warnings)
        true = getattr(TRUTH.plant, key)
        if key in SMALL:
            assert abs(p.value - true) <= max(0.1 * true, SMALL[key]), (key, p.value, true)
        else:
            assert p.value == pytest.approx(true, rel=REL), (key, p.value, true)


@pytest.fixture(scope="module")
def robot_logs():
    return {noise: sim("paper", noise, 30 + int(noise)) for noise in (1.0, 3.0)}


@pytest.fixture(scope="module")
def release_log():
    return without(sim("release", 2.0, 41), "driver_torque")


RELEASES = tuple(HandsOff(start=a + 0.1, end=b) for a, b in SCENARIOS["release"].hands_off)


@pytest.mark.parametrize("noise", [1.0, 3.0])
def test_a_steering_robot_log_gives_every_parameter(robot_logs, noise):
    result = identify([robot_logs[noise]], default_params())
    check_truth(result, ("k_s", "r_m", "J_t", "d_m", "r_t", "F_c", "J_s", "d_s"))
    assert set(result.equations) == {"13", "1b", "1a"}
    assert all(e.r2 > 0.95 for e in result.equations.values())


def test_release_windows_give_the_wheel_without_a_driver_torque(release_log):
    result = identify([release_log], default_params(), settings=IdentifySettings(hands_off=RELEASES))
    check_truth(result, ("J_s", "d_s", "k_s", "r_m", "J_t", "r_t"))
    # without the windows, eq. (1a) has nothing to fit on and says why
    bare = identify([release_log], default_params())
    assert bare.parameters["J_s"].status == "kept"
    assert "--hands-off" in bare.parameters["J_s"].note
    assert "1a" not in bare.equations


def test_logs_are_fitted_jointly_with_an_offset_each(robot_logs, release_log):
    shifted = Log(time=robot_logs[1.0].time, source="shifted",
                  channels={**robot_logs[1.0].channels,
                            "torsion_bar_torque": robot_logs[1.0]["torsion_bar_torque"] + 0.2})  # fmt: skip
    result = identify([shifted, release_log], default_params(), names=["robot", "release"],
                      settings=IdentifySettings(hands_off=tuple(replace(w, log="release") for w in RELEASES)))
    check_truth(result, ("k_s", "r_m", "J_t", "r_t", "J_s", "d_s"))
    # a torque-sensor offset is an intercept of the log's own in (1a), -0.2 Nm, and 0 in the other log
    offsets = result.equations["1a"].offsets
    assert offsets["robot"] == pytest.approx(-0.2, abs=0.01) and offsets["release"] == pytest.approx(0.0, abs=0.01)


def test_agrees_with_plain_least_squares_on_the_exact_states():
    """An independent fit: numpy lstsq on np.gradient of the noise-free simulated states."""
    log = sim("paper", 0.0, 5, clean=True)
    p = TRUTH.plant
    t, om_s, om_t = log.time, log["wheel_velocity"], log["shaft_velocity"]
    y2, T_m, F, T_d = log["torsion_bar_torque"], log["motor_torque"], log["rack_force_true"], log["driver_torque"]
    inner = slice(50, -50)

    def lstsq(columns, y):
        X = np.column_stack([c[inner] for c in columns])
        return np.linalg.lstsq(X, y[inner], rcond=None)[0]

    k_s, = lstsq([om_s - om_t], np.gradient(y2, t))
    J_s, d_s = lstsq([np.gradient(om_s, t), om_s], T_d - y2)
    friction = np.tanh(om_t / 0.005)
    J_t, d_m, r_t, q = lstsq([np.gradient(om_t, t), om_t, F, friction], y2 + p.r_m * T_m)
    plain = {"k_s": k_s, "J_s": J_s, "d_s": d_s, "J_t": J_t, "d_m": d_m, "r_t": r_t, "F_c": q / r_t}
    ours = identify([sim("paper", 1.0, 6)], default_params()).parameters
    for key, value in plain.items():
        true = getattr(p, key)
        tol = 0.1 if key in SMALL else 0.005
        assert value == pytest.approx(true, rel=tol), (key, "plain", value, true)
        assert ours[key].value == pytest.approx(value, rel=max(tol, REL)), (key, ours[key].value, value)


def test_fix_holds_a_value_and_fits_the_rest(robot_logs):
    result = identify([robot_logs[1.0]], default_params(), settings=IdentifySettings(fix={"r_m": 22.0, "J_s": 0.05}))
    assert result.parameters["r_m"].status == "fixed" and result.params.plant.r_m == 22.0
    assert result.params.plant.J_s == 0.05
    check_truth(result, ("k_s", "J_t", "r_t"))


def test_what_cannot_be_identified_is_kept_and_said(robot_logs):
    log = without(robot_logs[1.0], "rack_force", "driver_torque")
    start = default_params()
    result = identify([log], start)
    assert result.parameters["J_t"].status == "follows eq. (2)"
    for key in ("d_m", "r_t", "F_c", "J_s", "d_s"):
        assert result.parameters[key].status == "kept"
        if key != "J_t":
            assert result.parameters[key].value == getattr(start.plant, key)
    # J_t follows eq. (2) of the start's I_c, I_m and m with the identified gear ratio
    s, r_m = start.plant, result.params.plant.r_m
    assert result.parameters["J_t"].value == pytest.approx(s.I_c + r_m**2 * s.I_m + s.r_t**2 * s.m)
    assert result.params.plant.J_t == result.parameters["J_t"].value
    assert any("no rack_force" in w and "eq. (1b)" in w for w in result.warnings)
    check_truth(result, ("k_s", "r_m"))
    # J_t not identified: the file keeps I_c, I_m, m and J_t follows eq. (2) with the identified r_m
    text = result.to_toml()
    assert "I_c = " in text and "J_t = " not in text.split("[observer]")[0].replace("# J_t", "")


def test_the_written_file_is_a_parameter_file_with_its_reasons(robot_logs, tmp_path):
    result = identify([robot_logs[1.0]], default_params(), names=["robot.parquet"])
    path = tmp_path / "testbed.toml"
    path.write_text(result.to_toml())
    loaded = load_params(path)
    assert loaded.plant == result.params.plant
    assert loaded.observer == result.params.observer and loaded.kalman == result.params.kalman
    text = path.read_text()
    assert "identified from eq. (13) on 1 log: 95 % interval" in text
    # the bounds describe the manoeuvre: kept from the start, what the logs measure only as a comment
    assert loaded.observer.L1 == default_params().observer.L1
    assert "kept from the start; these logs' manoeuvres measure" in text.split("[observer]")[1].split("\n")[1]
    assert loaded.kalman.wheel_velocity_noise == pytest.approx(0.002, rel=0.2)
    assert loaded.kalman.driver_torque_q is None


def test_too_little_excitation_is_refused(robot_logs):
    log = robot_logs[1.0]
    still = Log(time=log.time, source="still",
                channels={**log.channels, "wheel_velocity": np.zeros(len(log)), "motor_velocity": np.zeros(len(log))})
    with pytest.raises(DataError, match="constant"):
        identify([without(still, "driver_torque", "rack_force")], default_params())


def test_windows_outside_the_log_are_refused(release_log):
    with pytest.raises(DataError, match="outside"):
        identify([release_log], default_params(), settings=IdentifySettings(hands_off=(HandsOff(start=20, end=30),)))


# --- parameter files with J_t and friction --------------------------------------------------


def test_a_parameter_file_may_give_J_t_directly(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[plant]\nJ_t = 0.2\nF_c = 30\n")
    p = load_params(path)
    assert p.plant.J_t == 0.2 and p.plant.I_c is None and p.plant.F_c == 30.0
    again = tmp_path / "q.toml"
    again.write_text(p.to_toml())
    assert load_params(again).plant == p.plant
    # eq. (2) when J_t is not given, and a J_t that disagrees with I_c, I_m, m is refused
    assert default_params().plant.J_t == pytest.approx(0.008 + 18**2 * 0.0004 + 0.0115**2 * 4.7)
    path.write_text("[plant]\nJ_t = 0.2\nI_c = 0.01\nI_m = 0.001\nm = 5\n")
    with pytest.raises(ParameterError, match="disagrees with eq. \\(2\\)"):
        load_params(path)
    path.write_text("[plant]\nJ_t = 0.2\nI_c = 0.01\n")
    with pytest.raises(ParameterError, match="give J_t alone"):
        load_params(path)
    path.write_text("[plant]\nF_c = -1\n")
    with pytest.raises(ParameterError, match="must not be negative"):
        load_params(path)


def test_with_plant_keeps_eq_2_true():
    p = with_plant(default_params(), r_m=20.0)
    assert p.plant.J_t == pytest.approx(0.008 + 20**2 * 0.0004 + 0.0115**2 * 4.7)
    assert with_plant(p, J_t=0.3).plant.J_t == 0.3


def test_a_known_friction_is_taken_out_of_the_rack_force(robot_logs):
    from epslog.observers import estimate

    log = robot_logs[1.0]
    plain = estimate(log, with_plant(TRUTH, F_c=0.0), method="kalman")
    corrected = estimate(log, TRUTH, method="kalman")
    expected = plain.rack_force - 50.0 * np.tanh(plain.shaft_velocity / 0.005)
    np.testing.assert_allclose(corrected.rack_force, expected, rtol=0, atol=1e-9)
    sel = log.time > 1
    err = lambda est: np.sqrt(np.mean((est.rack_force - log["rack_force_true"])[sel] ** 2))  # noqa: E731
    assert err(corrected) < 0.5 * err(plain)


# --- the simulator's options --------------------------------------------------------------------


def test_noise_scale_multiplies_every_noise_and_keeps_the_steps():
    ideal = recording_sensors()
    s = scaled_noise(ideal, 3.0)
    assert s["wheel_velocity"].noise == pytest.approx(0.006) and s["torsion_bar_torque"].noise == pytest.approx(0.015)
    assert s["steering_angle"].noise is None
    assert all(replace(s[c], noise=ideal[c].noise) == ideal[c] for c in MEASURED)


def test_release_scenario_lets_go_of_the_wheel():
    log = sim("release", 1.0, 3)
    for a, b in SCENARIOS["release"].hands_off:
        sel = (log.time > a + 0.1) & (log.time < b)
        assert np.max(np.abs(log["driver_torque"][sel])) < 1e-3
        assert np.max(np.abs(log["wheel_velocity"][sel])) > 0.3  # the wheel comes back by itself


# --- the command line ---------------------------------------------------------------------------


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


@pytest.fixture(scope="module")
def robot_file(tmp_path_factory, robot_logs):
    from epslog.outputs.tables import write_table

    log = robot_logs[1.0]
    path = tmp_path_factory.mktemp("id") / "robot.parquet"
    write_table(path, {"time": log.time, **log.channels})
    return path


def test_cli_writes_the_file_and_prints_the_table(robot_file, tmp_path):
    out = tmp_path / "testbed.toml"
    r = run("identify", robot_file, "-o", out, "--json", tmp_path / "id.json", "--fix", "r_m=22")
    assert r.exit_code == 0, r.output
    assert "eq. (13)" in r.output and "R^2" in r.output and "r_m" in r.output
    assert load_params(out).plant.k_s == pytest.approx(150.0, rel=REL)
    import json

    data = json.loads((tmp_path / "id.json").read_text())
    assert data["parameters"]["r_m"]["status"] == "fixed" and data["equations"]["1b"]["samples"] > 20000


@pytest.mark.parametrize("args, code, message", [
    (["--fix", "r_x=1"], 2, "unknown key 'r_x'"),
    (["--hands-off", "30:40"], 3, "--hands-off 30:40 lies outside"),
    (["--hands-off", "5:4"], 2, "END must be after START"),
    (["--hands-off", "other.parquet:1:4"], 2, "no log named 'other.parquet'"),
])  # fmt: skip
def test_cli_errors_are_one_line_and_write_nothing(robot_file, tmp_path, args, code, message):
    out = tmp_path / "t.toml"
    r = run("identify", robot_file, "-o", out, *args)
    assert r.exit_code == code, r.output
    assert message in r.output and "Traceback" not in r.output
    assert not out.exists()


def test_cli_on_a_log_without_the_channels(tmp_path):
    from epslog.outputs.tables import write_table

    path = tmp_path / "bare.parquet"
    t = np.arange(2000) / 1000.0
    write_table(path, {"time": t, "wheel_velocity": np.sin(t), "torsion_bar_torque": np.cos(t),
                       "motor_torque": np.sin(2 * t)})  # fmt: skip
    out = tmp_path / "t.toml"
    r = run("identify", path, "-o", out)
    assert r.exit_code == 3, r.output
    assert "no plant parameter can be identified" in r.output and "motor_velocity" in r.output
    assert not out.exists()


def test_equation_residuals_show_parameters_that_do_not_fit(robot_logs):
    from epslog.references.residuals import equation_residuals

    log = robot_logs[1.0]
    right = equation_residuals(log, TRUTH)
    wrong = equation_residuals(log, default_params())
    assert set(right) == {"13", "1b"}
    assert right["13"].relative < 0.1 and right["1b"].relative < 0.02
    assert wrong["13"].relative > 10 * right["13"].relative and wrong["1b"].relative > 5 * right["1b"].relative
    # against a plain numpy evaluation of (13) on central differences of the unfiltered channels
    p = TRUTH.plant
    plain = np.gradient(log["torsion_bar_torque"], log.time) - p.k_s * (log["wheel_velocity"]
                                                                        - log["motor_velocity"] / p.r_m)
    assert right["13"].offset == pytest.approx(np.mean(plain), abs=0.05)
    assert equation_residuals(without(log, "rack_force"), TRUTH).keys() == {"13"}


def test_validate_reports_the_residuals_and_says_when_parameters_do_not_fit(robot_logs):
    from epslog.validation.validate import validate_log

    log = robot_logs[1.0]
    good = validate_log(log, TRUTH)
    bad = validate_log(log, default_params())
    assert set(good.residuals) == {"13", "1b"} and good.to_dict()["residuals"]["1b"]["unit"] == "Nm"
    assert "do not fit" not in good.format_table()
    assert "residual of eq. (13) with these parameters" in bad.format_table()
    assert "the parameters do not fit this log" in bad.format_table()
    # the rack force's regression gain shows the wrong plant too
    assert abs(bad.metric("rack_force", "gain") - 1) > abs(good.metric("rack_force", "gain") - 1)


def test_cli_on_a_constant_signal(tmp_path, robot_logs):
    from epslog.outputs.tables import write_table

    log = robot_logs[1.0]
    path = tmp_path / "still.parquet"
    write_table(path, {"time": log.time, "wheel_velocity": np.zeros(len(log)), "motor_velocity": np.zeros(len(log)),
                       "torsion_bar_torque": log["torsion_bar_torque"], "motor_torque": log["motor_torque"]})
    out = tmp_path / "t.toml"
    r = run("identify", path, "-o", out)
    assert r.exit_code == 3, r.output
    assert "constant" in r.output and "no excitation" in r.output and "Traceback" not in r.output
    assert len([line for line in r.output.splitlines() if line.startswith("Error:")]) == 1
    assert not out.exists()


def test_cli_refuses_a_missing_output_folder_before_reading(tmp_path):
    out = tmp_path / "missing" / "t.toml"
    r = run("identify", tmp_path / "no_such_log.parquet", "-o", out)
    assert r.exit_code == 4, r.output
    assert "missing" in r.output and "no_such_log" not in r.output


def test_identify_writes_toml_only_to_a_toml_file_and_its_two_outputs_together(tmp_path):
    log = Path(__file__).resolve().parents[1] / "sample_logs" / "vehicle_b" / "robot.parquet"
    res = CliRunner().invoke(cli, ["identify", str(log), "-o", str(tmp_path / "id.json")])
    assert res.exit_code == 2 and "must end in .toml" in res.output and not list(tmp_path.iterdir())
    res = CliRunner().invoke(cli, ["identify", str(log), "-o", str(tmp_path / "id.toml"), "--json",
                                   str(tmp_path / "id.json")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["id.json", "id.toml"]


def test_what_identify_leaves_out_is_said(tmp_path):
    """--hands-off beside a driver_torque channel, an equation that cannot be fitted, and a J_t that follows
    eq. (2): each said, not silent."""
    import pandas as pd
    from click.testing import CliRunner

    from epslog.cli import cli

    lane = Path(__file__).resolve().parent.parent / "sample_logs" / "lane_change.parquet"
    frame = pd.read_parquet(lane)
    r = CliRunner().invoke(cli, ["identify", str(lane), "-o", str(tmp_path / "a.toml"), "--hands-off", "0:1"])
    assert r.exit_code == 0, r.output
    assert "--hands-off windows not used: eq. (1a) is fitted over the whole log with its driver_torque" in r.stderr
    frame.drop(columns=["rack_force", "rack_force_true", "driver_torque"]).to_parquet(tmp_path / "bare.parquet")
    r = CliRunner().invoke(cli, ["identify", str(tmp_path / "bare.parquet"), "-o", str(tmp_path / "b.toml"),
                                 "--fix", "r_m=17"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "Warning: eq. (1a) needs a driver_torque channel" in r.stderr and "J_s, d_s kept from the start" in r.stderr
    assert "Warning: eq. (1b) needs" in r.stderr
    j_t = next(line for line in r.stdout.splitlines() if line.startswith("J_t "))
    assert "follows eq. (2)" in j_t  # the gear changed J_t through eq. (2), not "kept"


def test_an_ecu_encoder_is_written_as_the_testbed_has_it_and_its_lag_left_to_the_kalman_methods(tmp_path):
    """On an ECU log the wheel velocity is a 0.01 deg encoder differenced over 4 ms: identify writes that (found in
    its values), not the 2 ms it lags by, which the Kalman methods undo; with the file, the filter on another log
    of the rig does as well as with the rig's sensors declared, where a written delay cost it a fifth of T_d and
    half of F."""
    import warnings

    from epslog.estimation.estimate import estimate_file
    from epslog.sim import SENSOR_PROFILES
    from epslog.sim.files import simulate_file

    calib, other = tmp_path / "calib.parquet", tmp_path / "other.parquet"
    simulate_file(calib, scenario="paper", seed=3, sensors="ecu-1ms")
    simulate_file(other, scenario="lane_change", seed=1, sensors="ecu-1ms")
    res = CliRunner().invoke(cli, ["identify", str(calib), "-o", str(tmp_path / "rig.toml")])
    assert res.exit_code == 0, res.output
    assert "wheel_velocity: differenced from a 0.01 deg angle over 4 ms" in res.stdout
    wheel = load_params(tmp_path / "rig.toml").sensor("wheel_velocity")
    assert wheel.angle_resolution == pytest.approx(np.radians(0.01), rel=1e-4)
    assert wheel.window == pytest.approx(0.004, rel=1e-4) and wheel.delay == 0.0
    declared = replace(load_params(tmp_path / "rig.toml"), sensors={c: s for c, s in SENSOR_PROFILES["ecu-1ms"]
                       .sensors().items() if c in ("wheel_velocity", "torsion_bar_torque", "motor_torque")})  # fmt: skip
    truth = read_truth(other)
    errors = {}
    for name, params in (("identified", tmp_path / "rig.toml"), ("declared", declared)):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the gains' and noise levels' notes
            est = estimate_file(other, params=params, method="kalman").estimates
        sel = est.time >= 1.0
        errors[name] = [np.sqrt(np.mean((getattr(est, q)[sel] - np.interp(est.time, *truth[q])[sel]) ** 2))
                        for q in ("driver_torque", "rack_force")]  # fmt: skip
    assert errors["identified"] == pytest.approx(errors["declared"], rel=0.1)


def read_truth(path):
    from epslog.io import read_log

    log = read_log(path)
    return {"driver_torque": (log.time, log["driver_torque"]), "rack_force": (log.time, log["rack_force_true"])}


@pytest.mark.parametrize("seed", [1, 2, 3])
def test_an_ideal_log_gets_no_delay_and_its_inputs_on_time_are_no_warning(tmp_path, seed):
    """On ideal sensors no input is late: identify writes no delay (a parabola through whole-sample candidates
    puts paper seed 2's wheel velocity 0.28 ms late), and says the inputs are on time in its summary, not as warnings."""
    from epslog.sim.files import simulate_file

    log = tmp_path / "ideal.parquet"
    simulate_file(log, scenario="paper", seed=seed)
    res = CliRunner().invoke(cli, ["identify", str(log), "-o", str(tmp_path / "id.toml")])
    assert res.exit_code == 0, res.output
    written = load_params(tmp_path / "id.toml")
    assert all(s.delay == 0.0 for s in written.sensors.values())
    assert "Warning: wheel_velocity: on time" not in res.stderr
    assert "  wheel_velocity: on time against the other inputs" in res.stdout


def test_instruments_take_the_noise_bias_out_of_k_s():
    """With three times the default sensor noise, least squares puts ``k_s`` 0.3 to 0.5 % low (the velocities'
    noise in its regressors); instrumental variables, the default, give it within 0.25 % of the truth, the truth inside its 95 %
    interval; ``r_m`` and the other equations stay as least squares has them (eq. (1b) moves only with ``r_m``)."""
    noisy = scaled_noise(recording_sensors(), 3.0)
    logs = [simulate("paper", TRUTH, rng=np.random.default_rng(60 + i), settings=SimulationSettings(sensors=noisy))
            for i in range(4)]  # fmt: skip
    iv = identify(logs, default_params())
    ls = identify(logs, default_params(), settings=IdentifySettings(instruments=False))
    true = TRUTH.plant.k_s
    k_s = iv.parameters["k_s"]
    assert iv.equations["13"].estimator == "instrumental variables" and ls.equations["13"].estimator == "least squares"
    assert k_s.status == "identified" and abs(k_s.value / true - 1) < 0.0025, (k_s.value, true)
    lo, hi = k_s.interval
    assert lo < true < hi
    assert ls.parameters["k_s"].value < true * (1 - 0.0025), ls.parameters["k_s"].value
    assert iv.parameters["r_m"].value == pytest.approx(TRUTH.plant.r_m, rel=2e-4)
    assert iv.parameters["r_m"].value == pytest.approx(ls.parameters["r_m"].value, rel=1e-4)
    for key in ("J_t", "d_m", "r_t", "F_c", "J_s", "d_s"):
        assert iv.parameters[key].value == pytest.approx(ls.parameters[key].value, rel=1e-3), key


def test_instruments_need_samples_past_their_lags():
    """A log too short for the instruments' lags says so, and the equation's parameters are kept."""
    log = sim("paper", 1.0, 7)
    short = Log(time=log.time[:60], channels={k: v[:60] for k, v in log.channels.items()}, source="short")
    result = identify([short], default_params())
    assert result.parameters["k_s"].status == "kept"
    assert any("first lag" in w for w in result.warnings), result.warnings


def test_instruments_on_an_ecu_recording_with_a_differenced_wheel_velocity():
    """Through the ``ecu-1ms`` sensors (the wheel velocity a 0.01 deg encoder differenced over 4 ms, a 0.01 Nm
    torque step, the torque sensor's offset), ``k_s`` comes within 0.25 % of the truth, where least squares
    puts it 0.6 to 0.8 % low; the wheel velocity's lag, half the window, is still reported as the differencing's."""
    from epslog.sim import SENSOR_PROFILES

    sensors = recording_sensors(("ecu-1ms", SENSOR_PROFILES["ecu-1ms"].sensors()))
    logs = [simulate("paper", TRUTH, rng=np.random.default_rng(60 + i), settings=SimulationSettings(sensors=sensors))
            for i in range(3)]  # fmt: skip
    names = [f"ecu-{i}" for i in range(3)]
    iv = identify(logs, default_params(), names=names)
    ls = identify(logs, default_params(), names=names, settings=IdentifySettings(instruments=False))
    true = TRUTH.plant.k_s
    assert abs(iv.parameters["k_s"].value / true - 1) < 0.0025, iv.parameters["k_s"].value
    assert ls.parameters["k_s"].value < true * (1 - 0.0025), ls.parameters["k_s"].value
    assert "half the window" in iv.notes["sensors.wheel_velocity.window"]
    assert iv.params.sensors["wheel_velocity"].delay == 0.0


def test_logs_of_one_name_keep_an_offset_each_and_a_log_given_twice_is_refused(tmp_path):
    """Simulated logs share their source ('simulated ...'): each still gets its own intercept (numbered names),
    so that the offsets written per log are each log's; the same file given twice is refused before it is read."""
    from epslog.errors import OptionError
    from epslog.identify.plant import identify_files

    logs = [simulate("paper", TRUTH, rng=np.random.default_rng(80 + i)) for i in range(2)]
    shifted = Log(time=logs[1].time, channels={**logs[1].channels,
                                               "torsion_bar_torque": logs[1]["torsion_bar_torque"] + 0.05},
                  source=logs[1].source, metadata=logs[1].metadata)  # fmt: skip
    result = identify([logs[0], shifted], default_params())
    assert logs[0].source == shifted.source
    assert len(set(result.logs)) == 2
    first, second = (result.equations["1b"].offsets[name] for name in result.logs)
    assert second - first == pytest.approx(0.05, abs=0.005)  # the second log's torque sensor reads 0.05 Nm high
    with pytest.raises(OptionError, match="given twice"):
        identify([logs[0], shifted], default_params(), names=["a", "a"])
    path = ROOT / "sample_logs" / "vehicle_b" / "robot.parquet"
    with pytest.raises(OptionError, match="given twice"):
        identify_files([path, path])
