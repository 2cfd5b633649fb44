"""Logs as real rigs record them: what epslog measures of each channel (rate, jitter, quantisation step), the
plausibility warnings of unit mistakes (each with the map entry that fixes it), and validate's verdict on what is
at fault (the parameters, a sensor, the estimator)."""

from __future__ import annotations

import json
import math
import warnings
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from epslog.align.facts import CHUNK, CHUNKS, ChannelFacts, ChunkSampler, clock_facts, measure_channels, resolution_of
from epslog.cli import cli
from epslog.errors import (
    EpslogWarning,
    MotorVelocityWarning,
    PlausibilityWarning,
    TimeUnitWarning,
    WheelVelocityWarning,
)
from epslog.io import read_log
from epslog.io.plausible import check_log
from epslog.log import REQUIRED, Log
from epslog.params import load_params
from epslog.references.floors import filter_gains, quantisation_floors
from epslog.references.plausible import check_plant
from epslog.references.residuals import RESIDUAL_LIMITS, EquationResidual
from epslog.sim import simulate
from epslog.validation.diagnosis import BEYOND, FAR_OFF, diagnose

CANONICAL_CSV = SAMPLE_LOGS / "formats" / "canonical.csv"
DEG = math.pi / 180.0


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def columns_of(path: Path) -> dict[str, np.ndarray]:
    """The columns of a plain CSV file (a header, then numbers)."""
    head = path.read_text().splitlines()[0].split(",")
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    return {name: data[:, i] for i, name in enumerate(head)}


def write_csv(path: Path, cols: dict[str, np.ndarray]) -> Path:
    lines = [",".join(cols)] + [",".join(repr(float(v)) for v in row) for row in zip(*cols.values())]
    path.write_text("\n".join(lines) + "\n")
    return path


def write_map(path: Path, entries: list[str]) -> Path:
    path.write_text("[channels]\n" + "\n".join(entries) + "\n")
    return path


def read_quietly(path, **options):
    """Read a log and return it with the plausibility warnings given while reading."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        log = read_log(path, **options)
    return log, [w.message for w in caught if issubclass(w.category, PlausibilityWarning)]


# --- what is measured of each channel -----------------------------------------------------------------------------


def test_the_step_and_jitter_of_a_clock_are_those_it_was_made_with():
    rng = np.random.default_rng(1)
    n, dt, sigma = 200_000, 1e-3, 20e-6
    t = np.arange(n) * dt + rng.normal(0.0, sigma, n)
    step, jitter = clock_facts([t])
    assert step == pytest.approx(dt, rel=1e-3)
    assert jitter == pytest.approx(math.sqrt(2) * sigma, rel=0.03)  # the steps of independent instants
    log = Log(time=t, channels={"wheel_velocity": np.zeros(n)})
    facts = measure_channels(log)["wheel_velocity"]
    assert facts.rate_hz == pytest.approx(1 / dt, rel=1e-3) and facts.step_s == pytest.approx(dt, rel=1e-3)
    # the sample (16 pieces of 1024 samples) says what the whole clock says
    assert facts.jitter_s == pytest.approx(np.diff(t).std(), rel=0.05)


def test_a_bus_clock_that_misses_frames():
    rng = np.random.default_rng(4)
    steps = 10e-3 + rng.uniform(-1e-3, 1e-3, 20_000)
    steps[::100] += 10e-3  # a missed frame in a hundred: left out of the jitter
    t = np.concatenate(([0.0], np.cumsum(steps)))
    step, jitter = clock_facts([t])
    assert step == pytest.approx(10e-3, rel=3e-3)
    assert jitter == pytest.approx(2e-3 / math.sqrt(12), rel=0.03)  # the uniform spread's standard deviation


@pytest.mark.parametrize("q", [1.0 / 256.0, 0.01, 1.0, 0.1 * DEG, 1e-6])
def test_the_quantisation_step_is_the_spacing_of_the_values(q):
    rng = np.random.default_rng(2)
    x = np.cumsum(rng.normal(0.0, 3 * q, 20_000)) + rng.normal(0.0, 2 * q, 20_000)
    assert resolution_of(q * np.round(x / q)) == pytest.approx(q, rel=1e-9)
    quantised = q * np.round(x / q)
    quantised[::100] += 0.37 * q  # one value in a hundred off the grid (an interpolated sample)
    assert resolution_of(quantised) == pytest.approx(q, rel=1e-9)


def test_values_on_no_grid_have_no_quantisation_step():
    rng = np.random.default_rng(3)
    assert resolution_of(rng.normal(0.0, 1.0, 20_000)) is None
    assert resolution_of(np.sin(np.linspace(0, 10, 5000))) is None
    assert resolution_of(np.full(100, 2.5)) is None  # constant: no spacing
    q = 0.1 * DEG / 1e-3  # a differenced 0.1 deg angle of a slow wheel: -1, 0, 1 steps, spelt with round-off
    levels = np.array([-1.0, 0.0, 1.0, 0.0, 1.0, 0.0]) * q * (1 + np.array([1e-15, 0, -2e-16, 0, 3e-16, 0]))
    assert resolution_of(levels) == pytest.approx(q)


def test_a_channel_on_its_own_clock_is_measured_on_its_own_samples():
    """``Log.recorded`` (a CAN message's samples) is what its rate, jitter and step are measured on."""
    t = np.arange(20_000) * 1e-3
    own_t = np.arange(2_000) * 10e-3
    own_v = 0.5 * np.round(20 * np.sin(own_t))  # 0.5 rad/s steps at 100 Hz
    log = Log(time=t, channels={"wheel_velocity": np.sin(t), "motor_velocity": np.interp(t, own_t, own_v)},
              recorded={"motor_velocity": (own_t, own_v)})  # fmt: skip
    facts = measure_channels(log)
    m = facts["motor_velocity"]
    assert m.own_clock and m.samples == 2_000
    assert m.rate_hz == pytest.approx(100.0) and m.resolution == pytest.approx(0.5)
    w = facts["wheel_velocity"]
    assert not w.own_clock and w.rate_hz == pytest.approx(1000.0) and w.resolution is None


def test_a_log_fed_in_blocks_gives_the_facts_of_the_whole(paper_log):
    n = len(paper_log)
    assert n > CHUNKS * CHUNK  # the sample is spread pieces, some across the blocks' bounds
    whole = measure_channels(paper_log)
    sampler = ChunkSampler(n)
    for a in range(0, n, 5_003):
        sampler.add(a, Log(time=paper_log.time[a:a + 5_003],
                           channels={k: v[a:a + 5_003] for k, v in paper_log.channels.items()}))  # fmt: skip
    assert sampler.facts() == whole
    assert whole["torsion_bar_torque"].resolution == pytest.approx(1 / 256)
    assert whole["driver_torque"].resolution is None  # the simulation's truth


def test_channel_facts_slot_in_an_offset_and_a_delay():
    f = ChannelFacts(channel="torsion_bar_torque", unit="Nm", samples=10, rate_hz=1000.0, step_s=1e-3,
                     jitter_s=1e-5, resolution=1 / 256, spread=1.0)  # fmt: skip
    assert "offset" not in f.describe() and f.to_dict()["offset"] is None and f.to_dict()["delay_s"] is None
    g = replace(f, offset=0.05, delay_s=0.004)
    assert "offset 0.05 Nm" in g.describe() and "delay 4 ms" in g.describe()
    assert g.to_dict()["offset"] == 0.05 and g.to_dict()["delay_s"] == 0.004


# --- quiet on clean logs ------------------------------------------------------------------------------------------

SAMPLES = [*sorted(SAMPLE_LOGS.glob("*.parquet")), *sorted((SAMPLE_LOGS / "vehicle_b").glob("*.parquet"))]


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_the_sample_logs_read_without_a_plausibility_warning(path):
    log, found = read_quietly(path)
    params = load_params(SAMPLE_LOGS / "vehicle_b" / "truth.toml" if path.parent.name == "vehicle_b" else None)
    assert found == [] and check_plant(log, params) == []


@pytest.mark.parametrize("name, mapping", [("canonical.csv", None), ("dspace_export.csv", "dspace_export.toml"),
                                           ("daq_export.csv", "daq_export.toml"), ("ros2.mcap", "mcap.toml"),
                                           ("testbed.mf4", "testbed_mf4.toml"),
                                           ("testbed.parquet", "testbed_parquet.toml")])  # fmt: skip
def test_the_sample_formats_read_without_a_plausibility_warning(name, mapping):
    folder = SAMPLE_LOGS / "formats"
    log, found = read_quietly(folder / name, mapping=folder / mapping if mapping else None)
    assert found == [] and check_plant(log, load_params()) == []


def realistic(log: Log, rng: np.random.Generator) -> Log:
    """A simulated log as a rig records it: offsets, delays, a 100 Hz motor velocity held between frames, a wheel
    velocity in 0.1 deg/s steps, twice the noise, a jittered clock (plain numpy)."""
    t = log.time
    ch = {k: log[k].copy() for k in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force",
                                     "motor_velocity", "steering_angle")}  # fmt: skip

    def late(x, delay):
        return np.interp(t - delay, t, x)

    q = 0.1 * DEG
    w = late(ch["wheel_velocity"], 0.002) + 0.01 + rng.normal(0.0, 0.004, t.size)
    ch["wheel_velocity"] = q * np.round(w / q)
    ch["torsion_bar_torque"] = ch["torsion_bar_torque"] + 0.05 + rng.normal(0.0, 0.005, t.size)
    frames = np.searchsorted(t, np.arange(t[0], t[-1], 0.01), side="right") - 1
    held = np.repeat(late(ch["motor_velocity"], 0.005)[frames], np.diff(np.append(frames, t.size)))
    ch["motor_velocity"] = 0.1 * np.round(held / 0.1)
    ch["rack_force"] = late(ch["rack_force"], 0.003) + 20.0
    return Log(time=t, channels=ch, source="realistic")


@pytest.mark.parametrize("scenario", ["paper", "parking", "lane_change", "release"])
def test_simulated_logs_with_realistic_sensors_stay_quiet(scenario, params):
    """No warning, and the right parameters are not blamed: the delays and the bus rate make eq. (13)'s residual
    (its small torsion rate is the difference of two large velocities), which refitted parameters do not remove."""
    from epslog.validation.validate import validate_log

    rng = np.random.default_rng(11)
    log = realistic(simulate(scenario, params, rng=rng, duration=12.0), rng)
    assert check_log(log) == [] and check_plant(log, params) == []
    result = validate_log(log, params)
    assert result.diagnosis.verdict in ("fits", "sensors"), result.diagnosis.message
    assert "do not fit" not in result.format_table()


@pytest.mark.parametrize("profile", ["ideal", "ecu-1ms", "can-10ms", "can-10ms-1ms-export", "angle-0.1deg"])
def test_the_simulators_sensor_profiles_are_measured_as_declared_and_stay_quiet(profile, tmp_path):
    """Each profile's sensors (their [sensors] tables: rate, step, jitter) as the facts measure them on its
    recording; no plausibility warning; the right parameters never blamed."""
    from epslog.sim import SENSOR_PROFILES
    from epslog.sim.files import simulate_file
    from epslog.validation.validate import validate_file

    spec = SENSOR_PROFILES[profile]
    path = tmp_path / ("log.mcap" if profile == "can-10ms" else "log.parquet")
    simulate_file(path, scenario="paper", seed=2, duration=8.0, sensors=profile)
    log, found = read_quietly(path)
    assert found == [] and check_plant(log, load_params()) == []
    facts = measure_channels(log)
    for channel in (*REQUIRED, "rack_force", "motor_velocity"):
        sensor = spec.sensors().get(channel) or SENSOR_PROFILES["ideal"].sensors()[channel]
        f = facts[channel]
        rate = sensor.rate or 1000.0
        assert f.rate_hz == pytest.approx(rate if spec.resample is None else spec.resample, rel=2e-3), channel
        step = sensor.angle_resolution / (sensor.window or 1e-3) if sensor.angle_resolution else sensor.resolution
        if f.resampled:
            assert f.resolution is None and f.jitter_s is None
        elif spec.resample is None:
            assert f.resolution == pytest.approx(step, rel=1e-6), channel
            if log.metadata["time_base"]["mode"] == "shared":  # one clock: the raster's jitter, of its instants
                assert f.jitter_s == pytest.approx(math.sqrt(2) * sensor.jitter, rel=0.1, abs=1e-9), channel
            elif channel == "wheel_velocity":  # the time base: a bus message's exact schedule
                assert f.jitter_s == pytest.approx(0.0, abs=1e-9)
        else:  # linear interpolation onto the export's raster puts the values on a finer grid of the step
            assert f.resolution is None or round(step / f.resolution) == pytest.approx(step / f.resolution, abs=1e-6)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", EpslogWarning)  # the corrections' notes, not this test's concern
        result = validate_file(path)
    assert result.diagnosis.verdict != "parameters", result.diagnosis.message


@pytest.mark.parametrize("name", ["robot", "drive", "release"])
def test_the_wrong_plant_is_blamed_on_a_second_vehicles_logs(name, params):
    from epslog.validation.validate import validate_log

    folder = SAMPLE_LOGS / "vehicle_b"
    log = read_log(folder / f"{name}.parquet")
    assert validate_log(log, load_params(folder / "truth.toml")).diagnosis.verdict == "fits"
    wrong = validate_log(log, params)  # the preset's k_s and r_m
    assert wrong.diagnosis.verdict == "parameters" and wrong.diagnosis.equations["13"].cause == "parameters"
    assert "the parameters do not fit this log (those of eq. (13): k_s, r_m)" in wrong.format_table()


# --- each mistake caught, with its map entry ----------------------------------------------------------------------


@pytest.fixture(scope="module")
def canonical():
    return columns_of(CANONICAL_CSV)


def test_a_time_in_ms_read_as_seconds(tmp_path, canonical):
    path = write_csv(tmp_path / "ms.csv", {**canonical, "time": canonical["time"] * 1000.0})
    with pytest.warns(TimeUnitWarning) as caught:
        log = read_log(path)
    w = caught[0].message
    assert w.advice == 'time = { source = "time", unit = "ms" }'
    assert "steps 1 s (1 Hz)" in str(w) and "ms read as s" in str(w) and w.advice in str(w)
    assert 'wheel_velocity = "wheel_velocity"' in str(w)  # a new map names every channel: the others as they are
    assert log.metadata["warnings"] == [str(w)]
    others = [f'{c} = "{c}"' for c in canonical if c != "time"]
    fixed, found = read_quietly(path, mapping=write_map(tmp_path / "map.toml", [w.advice, *others]))
    assert found == [] and fixed.duration == pytest.approx(3.0, abs=1e-3)


def test_a_time_in_seconds_read_as_ms(tmp_path):
    mapping = write_map(tmp_path / "map.toml", ['time = { source = "time", unit = "ms" }',
                                                 *(f'{c} = "{c}"' for c in REQUIRED)])  # fmt: skip
    with pytest.warns(TimeUnitWarning) as caught:
        read_log(CANONICAL_CSV, mapping=mapping)
    w = caught[0].message
    assert w.advice == 'time = { source = "time", unit = "s" }' and f"the [channels] of {mapping}" in str(w)


def test_a_wheel_velocity_in_deg_per_s_under_the_canonical_name(tmp_path, canonical):
    path = write_csv(tmp_path / "degs.csv", {**canonical, "wheel_velocity": canonical["wheel_velocity"] / DEG})
    with pytest.warns(WheelVelocityWarning) as caught:
        read_log(path)
    w = caught[0].message
    assert w.advice == 'wheel_velocity = { source = "wheel_velocity", unit = "deg/s" }'
    assert "57.2 times the rate of change of steering_angle" in str(w) and "deg/s read as rad/s" in str(w)
    # what estimate reads (no steering angle): the speed alone gives it away
    with pytest.warns(WheelVelocityWarning) as caught:
        read_log(path, channels=REQUIRED)
    assert caught[0].message.advice == w.advice and "no steering wheel turns faster" in str(caught[0].message)
    entries = [w.advice, *(f'{c} = "{c}"' for c in canonical if c != "wheel_velocity")]
    fixed, found = read_quietly(path, mapping=write_map(tmp_path / "map.toml", entries))
    assert found == [] and np.allclose(fixed["wheel_velocity"], canonical["wheel_velocity"])


def test_a_wheel_velocity_in_rad_per_s_read_as_deg_per_s(tmp_path, canonical):
    mapping = write_map(tmp_path / "map.toml", ['wheel_velocity = { source = "wheel_velocity", unit = "deg/s" }',
                                                 *(f'{c} = "{c}"' for c in canonical if c != "wheel_velocity")])
    with pytest.warns(WheelVelocityWarning) as caught:
        read_log(CANONICAL_CSV, mapping=mapping)
    w = caught[0].message
    assert w.advice == 'wheel_velocity = { source = "wheel_velocity", unit = "rad/s" }' and str(mapping) in str(w)


def test_the_cli_warns_of_the_wheel_velocity_in_estimate(tmp_path, canonical):
    path = write_csv(tmp_path / "degs.csv", {**canonical, "wheel_velocity": canonical["wheel_velocity"] / DEG})
    r = run("estimate", path, "-o", tmp_path / "e.parquet")
    assert r.exit_code == 0, r.output
    lines = [line for line in r.stderr.splitlines() if line.startswith("Warning: ")]
    assert len(lines) == 1 and 'wheel_velocity = { source = "wheel_velocity", unit = "deg/s" }' in lines[0]


def test_a_motor_velocity_in_rpm(tmp_path, canonical, params):
    path = write_csv(tmp_path / "rpm.csv", {**canonical, "motor_velocity": canonical["motor_velocity"] * 60 / (2 * math.pi)})
    log, found = read_quietly(path)  # the log alone cannot tell
    assert found == []
    with pytest.warns(MotorVelocityWarning) as caught:
        from epslog.io.plausible import issue

        issue(check_plant(log, params), log)
    w = caught[0].message
    assert w.advice == 'motor_velocity = { source = "motor_velocity", unit = "rpm" }' and "in rpm, not rad/s" in str(w)
    r = run("validate", path)  # validate checks it, once
    assert r.exit_code == 0, r.output
    lines = [line for line in r.stderr.splitlines() if line.startswith("Warning: ")]
    assert len(lines) == 1 and w.advice in lines[0]
    entries = [w.advice, *(f'{c} = "{c}"' for c in canonical if c != "motor_velocity")]
    fixed, _ = read_quietly(path, mapping=write_map(tmp_path / "map.toml", entries))
    assert check_plant(fixed, params) == []


def test_a_wrong_gear_ratio_a_shaft_velocity_and_a_sign(tmp_path, canonical, params):
    log, _ = read_quietly(CANONICAL_CSV)
    (tmp_path / "p.toml").write_text("[plant]\nr_m = 22.0\n")
    [w] = check_plant(log, load_params(tmp_path / "p.toml"))
    assert isinstance(w, MotorVelocityWarning) and w.advice.startswith("r_m = 1") and "[plant]" in str(w)
    assert float(w.advice.split("=")[1]) == pytest.approx(params.plant.r_m, rel=0.01)
    at_shaft = write_csv(tmp_path / "shaft.csv", {**canonical, "motor_velocity": canonical["motor_velocity"] / 18.0})
    [w] = check_plant(read_quietly(at_shaft)[0], params)
    assert "logged at the shaft" in str(w) and "scale = 18" in w.advice
    flipped = write_csv(tmp_path / "flip.csv", {**canonical, "motor_velocity": -canonical["motor_velocity"]})
    [w] = check_plant(read_quietly(flipped)[0], params)
    assert "opposite sign" in str(w) and "scale = -1" in w.advice


# --- the verdict ---------------------------------------------------------------------------------------------------


def residual(eq: str, relative: float, rms: float, fitted: float = math.nan) -> EquationResidual:
    return EquationResidual(equation=eq, rms=rms, offset=0.0, relative=relative, samples=1000, fitted=fitted)


def facts(channel: str, resolution: float | None, spread: float) -> ChannelFacts:
    return ChannelFacts(channel=channel, unit="rad/s", samples=1000, rate_hz=1000.0, step_s=1e-3, jitter_s=0.0,
                        resolution=resolution, spread=spread)  # fmt: skip


FINE = {c: facts(c, 1e-3, 1.0) for c in REQUIRED}
GOOD_RESIDUALS = {"13": residual("13", 0.08, 0.25), "1b": residual("1b", 0.005, 0.02)}


def metrics(**rmse_peak):
    return {q: SimpleNamespace(rmse=r, peak=p) for q, (r, p) in rmse_peak.items()}


def test_the_verdict_fits_where_the_plant_fits_and_the_estimates_agree(params):
    d = diagnose(quantities=metrics(rack_force=(20.0, 1400.0), driver_torque=(0.1, 4.0)), residuals=GOOD_RESIDUALS,
                 channels=FINE, params=params, floors={})  # fmt: skip
    assert d.verdict == "fits" and d.message == "" and d.far_off == ()
    assert all(f.note() == "" for f in d.equations.values())


def test_the_estimator_is_at_fault_where_the_plant_fits_and_an_estimate_is_far_off(params):
    coarse = {**FINE, "wheel_velocity": facts("wheel_velocity", 1.745, 1.1)}
    d = diagnose(quantities=metrics(rack_force=(2111.0, 540.0), driver_torque=(0.1, 4.0)), residuals=GOOD_RESIDUALS,
                 channels=coarse, params=params, floors={}, method="m")  # fmt: skip
    assert d.verdict == "estimator" and d.suspect == "wheel_velocity"
    assert [f.quantity for f in d.far_off] == ["rack_force"]
    assert d.message.startswith("the estimator (m) is at fault, not the plant: rack_force RMSE 2111 N")
    assert "[sensors.wheel_velocity] resolution = 1.745" in d.message and "do not fit" not in d.message
    plain = diagnose(quantities=metrics(rack_force=(2111.0, 540.0)), residuals=GOOD_RESIDUALS, channels=FINE,
                     params=params, floors={})  # fmt: skip
    assert plain.verdict == "estimator" and plain.suspect is None
    assert "no input's quantisation looks coarse (the coarsest: wheel_velocity, step 0.001 rad/s" in plain.message
    slow = {c: replace(f, rate_hz=100.0) for c, f in FINE.items()}
    d = diagnose(quantities=metrics(rack_force=(2111.0, 540.0)), residuals=GOOD_RESIDUALS, channels=slow,
                 params=params, floors={})  # fmt: skip
    assert "the inputs come at 100 Hz" in d.message


def test_an_error_the_residuals_explain_is_no_estimators_fault(params):
    # the (1b) residual over r_t explains a rack-force error of rms / r_t; an RMSE below BEYOND times it is not far off
    explained = 0.5 * GOOD_RESIDUALS["1b"].rms / params.plant.r_t * BEYOND
    peak = explained / FAR_OFF / 2  # far beyond the peak's share, within what the residual explains
    d = diagnose(quantities=metrics(rack_force=(explained, peak)), residuals=GOOD_RESIDUALS, channels=FINE,
                 params=params, floors={})  # fmt: skip
    assert d.verdict == "fits"


def test_a_residual_beyond_its_limit_is_the_parameters_where_other_ones_would_fit(params):
    """The free fit of the equation's coefficients tells a wrong plant (it brings the residual down to a fraction)
    from the sensors' timing (it barely moves it)."""
    limit = RESIDUAL_LIMITS["13"]
    wrong = {"13": residual("13", 9.0, 30.0, fitted=0.06), "1b": GOOD_RESIDUALS["1b"]}
    d = diagnose(quantities=metrics(rack_force=(20.0, 1400.0)), residuals=wrong, channels=FINE, params=params,
                 floors={})  # fmt: skip
    assert d.verdict == "parameters" and d.equations["13"].cause == "parameters"
    late = {"13": residual("13", 6 * limit, 4.0, fitted=3 * limit), "1b": GOOD_RESIDUALS["1b"]}
    d = diagnose(quantities=metrics(rack_force=(20.0, 1400.0)), residuals=late, channels=FINE, params=params,
                 floors={"13": {"wheel_velocity": 0.01}})  # fmt: skip
    assert d.verdict == "sensors" and d.equations["13"].cause == "sensors" and d.equations["13"].named is None
    note = d.equations["13"].note()
    assert "no other values of k_s, r_m fit this log much better (fitted freely: 75 %)" in note
    assert "the sensors' (their delays, rates, noise or steps) doing, not the parameters'" in note
    assert "no other parameters fit the log much better" in d.message and "do not fit" not in d.message


def test_without_a_fit_a_residual_beyond_its_limit_is_the_parameters_unless_the_quantisation_makes_it(params):
    bad = {"13": residual("13", 3 * RESIDUAL_LIMITS["13"], 2.0), "1b": GOOD_RESIDUALS["1b"]}
    d = diagnose(quantities=metrics(rack_force=(2111.0, 540.0)), residuals=bad, channels=FINE, params=params,
                 floors={"13": {"wheel_velocity": 0.01}})  # fmt: skip
    assert d.verdict == "parameters" and d.equations["13"].cause == "parameters"
    assert "the parameters do not fit this log (those of eq. (13): k_s, r_m)" in d.equations["13"].note()
    assert "fit k_s, r_m" in d.message and "far off" in d.message
    coarse = {**FINE, "wheel_velocity": facts("wheel_velocity", 1.745, 1.1)}
    d = diagnose(quantities=metrics(rack_force=(20.0, 1400.0)), residuals=bad, channels=coarse, params=params,
                 floors={"13": {"wheel_velocity": 5.0, "torsion_bar_torque": 0.05}})  # fmt: skip
    assert d.verdict == "sensors" and d.equations["13"].cause == "sensors" and d.equations["13"].channel == "wheel_velocity"
    assert "a sensor's doing, not the parameters'" in d.equations["13"].note() and "1.745" in d.equations["13"].note()
    d = diagnose(quantities=metrics(driver_torque=(40.0, 4.0)), residuals=bad, channels=coarse, params=params,
                 floors={"13": {"wheel_velocity": 5.0}})  # fmt: skip
    assert d.verdict == "estimator" and d.suspect == "wheel_velocity"


def test_the_free_fit_of_an_equation_is_least_squares_block_by_block_as_whole():
    """ResidualSums' fitted residual against numpy's lstsq on the whole arrays, fed whole and in blocks."""
    from epslog.references.residuals import ResidualSums

    rng = np.random.default_rng(8)
    n = 30_000
    x = np.column_stack([np.sin(np.arange(n) / 300.0), rng.normal(0, 1, n).cumsum() / 100.0])
    y = 3.0 * x[:, 0] - 2.0 * x[:, 1] + 0.5 + rng.normal(0.0, 0.1, n)
    rhs = 2.5 * x[:, 0] - 2.0 * x[:, 1]  # a wrong coefficient
    z = np.column_stack([x, np.ones(n)])
    plain = y - z @ np.linalg.lstsq(z, y, rcond=None)[0]
    whole = ResidualSums("13").add(y, rhs, fit=(y, list(x.T))).result()
    blocks = ResidualSums("13")
    for a in range(0, n, 7_001):
        blocks.add(y[a:a + 7_001], rhs[a:a + 7_001], fit=(y[a:a + 7_001], list(x[a:a + 7_001].T)))
    blocks = blocks.result()
    assert whole.fitted == pytest.approx(np.std(plain) / np.std(y), rel=1e-9)
    assert blocks.fitted == pytest.approx(whole.fitted, rel=1e-9) and blocks.relative == pytest.approx(whole.relative)
    assert whole.relative > 3 * whole.fitted


def test_the_free_fit_takes_every_fourth_row_of_the_log_whatever_the_blocks():
    from epslog.references.residuals import FIT_STRIDE, fit_rows

    index = np.arange(100.0)
    whole = fit_rows((index, [index]), 3, 97)[0]
    assert np.all(whole % FIT_STRIDE == 0) and whole[0] == 4 and whole[-1] == 96
    parts = [fit_rows((index[a:a + 13], [index[a:a + 13]]), 0, min(13, 97 - a), first=a)[0] for a in range(3, 97, 13)]
    assert np.array_equal(np.concatenate(parts), whole)


def test_the_quantisation_floors_are_the_filters_white_noise_gains(params):
    """Through the residuals' filter, white noise of unit variance comes out with the gains' variance."""
    from epslog.references.residuals import prepare

    step = 1e-3
    g_s, g_d = filter_gains(step)
    rng = np.random.default_rng(5)
    t = np.arange(200_000) * step
    noise = rng.normal(0.0, 1.0, t.size)
    prep = prepare(Log(time=t, channels={"x": noise}), "noise")
    assert np.std(prep.s("x")) == pytest.approx(g_s, rel=0.02)
    assert np.std(prep.d("x")) == pytest.approx(g_d, rel=0.02)
    floors = quantisation_floors({"wheel_velocity": 1.0}, params, step=step)
    assert floors["13"] == {"wheel_velocity": pytest.approx(params.plant.k_s * g_s / math.sqrt(12))}
    assert floors["1b"] == {}


# --- end to end: the Kalman filter on a differenced, quantised steering angle ------------------------------------


@pytest.fixture(scope="module")
def differenced(tmp_path_factory):
    """The paper scenario, seeded, its wheel velocity the 1 ms difference of its 0.1 deg steering angle (what an
    ECU without a velocity sensor logs), as Parquet without ground truth."""
    from epslog.outputs.tables import write_table

    log = simulate("paper", load_params(), rng=np.random.default_rng(0))
    w = np.diff(log["steering_angle"], prepend=log["steering_angle"][0]) / 1e-3
    cols = {"time": log.time, "wheel_velocity": w,
            **{c: log[c] for c in ("torsion_bar_torque", "motor_torque", "rack_force", "motor_velocity", "steering_angle")}}  # fmt: skip
    return write_table(tmp_path_factory.mktemp("rig") / "differenced.parquet", cols)


def test_a_diverging_estimator_is_blamed_not_the_parameters(differenced):
    """True whatever the Kalman filter makes of this log: never the parameters; the coarse wheel velocity named;
    an estimate far off is the estimator's fault."""
    r = run("validate", differenced, "--method", "kalman", "--json", "-")
    assert r.exit_code == 0, r.output
    out = json.loads(r.stdout)
    d = out["diagnosis"]
    assert d["verdict"] in ("estimator", "sensors")
    assert d["equations"]["13"]["cause"] == "sensors" and d["equations"]["13"]["channel"] == "wheel_velocity"
    assert d["equations"]["1b"]["cause"] == "fits"
    assert out["channel_facts"]["wheel_velocity"]["resolution"] == pytest.approx(0.1 * DEG / 1e-3)
    far = [q for q, m in out["quantities"].items() if m["rmse"] >= FAR_OFF * m["peak"]]
    assert (d["verdict"] == "estimator") == bool(far)
    if far:
        assert d["suspect"] == "wheel_velocity"
        assert "the estimator (kalman) is at fault, not the plant" in r.stderr
    assert "do not fit" not in r.stderr and "verdict: " in r.stderr


# --- the reports -------------------------------------------------------------------------------------------------

FACT_KEYS = {"channel", "unit", "source_unit", "samples", "own_clock", "resampled", "rate_hz", "step_s", "jitter_s",
             "resolution", "spread", "offset", "delay_s", "window_s", "angle_resolution"}  # fmt: skip


def test_info_reports_each_channel_measured(tmp_path):
    folder = SAMPLE_LOGS / "formats"
    r = run("info", folder / "dspace_export.csv", "--map", folder / "dspace_export.toml")
    assert r.exit_code == 0, r.output
    text = r.stdout
    assert "measured (rate and jitter of each channel's own samples, quantisation step of its values)" in text
    line = next(x for x in text.splitlines() if x.startswith("  wheel_velocity:"))
    assert "1000.13 Hz (jitter 14.1 us)" in line and "step 0.001 rad/s (0.0573 deg/s)" in line
    r = run("info", folder / "dspace_export.csv", "--map", folder / "dspace_export.toml", "--json")
    report = json.loads(r.stdout)
    facts = report["channel_facts"]
    assert set(facts) == {"wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force", "motor_velocity",
                          "steering_angle"}  # fmt: skip
    assert all(set(f) == FACT_KEYS for f in facts.values())
    assert facts["torsion_bar_torque"]["resolution"] == pytest.approx(1 / 256)
    assert facts["wheel_velocity"]["source_unit"] == "deg/s" and facts["wheel_velocity"]["offset"] is None


def test_info_prints_a_plausibility_warning_with_its_advice(tmp_path, canonical):
    path = write_csv(tmp_path / "ms.csv", {**canonical, "time": canonical["time"] * 1000.0})
    r = run("info", path)
    assert r.exit_code == 0, r.output
    assert 'put time = { source = "time", unit = "ms" }' in r.stdout  # the report's warnings
    assert r.stderr.count("Warning: ") == 1


def test_validate_reports_the_channels_and_the_verdict(tmp_path):
    r = run("validate", SAMPLE_LOGS / "paper.parquet", "--json", tmp_path / "v.json")
    assert r.exit_code == 0, r.output
    assert "channels (rate and jitter of each one's own samples, quantisation step of its values):" in r.stdout
    assert "  torsion_bar_torque:  " in r.stdout and "verdict:" not in r.stdout and "Warning" not in r.stderr
    data = json.loads((tmp_path / "v.json").read_text())
    assert data["diagnosis"]["verdict"] == "fits" and data["diagnosis"]["message"] == ""
    assert set(data["diagnosis"]) == {"verdict", "message", "suspect", "equations", "far_off"}
    assert set(data["diagnosis"]["equations"]["13"]) == {"equation", "relative", "fitted", "limit", "cause",
                                                         "quantisation_floor", "channel", "rms"}  # fmt: skip
    assert data["residuals"]["13"]["fitted_relative"] == pytest.approx(data["residuals"]["13"]["relative"], rel=0.05)
    assert all(set(f) == FACT_KEYS for f in data["channel_facts"].values())
    assert data["channel_facts"]["rack_force"]["resolution"] == pytest.approx(1.0)


def test_a_long_file_validated_in_blocks_reports_what_the_whole_read_does(tmp_path, monkeypatch, paper_log):
    """The block path (a long Parquet file) measures the same pieces and gives the same facts and verdict."""
    import epslog.validation.validate as v
    from epslog.outputs.tables import write_table

    cols = {"time": paper_log.time, **{c: paper_log[c] for c in ("wheel_velocity", "torsion_bar_torque",
                                                                  "motor_torque", "rack_force", "motor_velocity")}}
    path = write_table(tmp_path / "long.parquet", cols)
    whole = v.validate_file(path)
    monkeypatch.setattr(v, "STREAM_ROWS", 1000)
    monkeypatch.setattr(v, "BLOCK", 4096)
    blocks = v.validate_file(path)
    assert blocks.estimates is None  # it did go block by block
    measured = {c: replace(f, delay_s=None) for c, f in whole.channels.items()}
    assert {c: replace(f, delay_s=None) for c, f in blocks.channels.items()} == measured
    for c, f in whole.channels.items():  # the delays estimated (the other inputs' against each other), to round-off
        assert (f.delay_s is None) == (blocks.channels[c].delay_s is None)
        assert f.delay_s is None or blocks.channels[c].delay_s == pytest.approx(f.delay_s, rel=1e-6, abs=1e-12)
    assert blocks.diagnosis.verdict == whole.diagnosis.verdict == "fits"
    for eq, r in whole.residuals.items():  # the free fit takes the same rows of the log either way
        assert blocks.residuals[eq].fitted == pytest.approx(r.fitted, rel=1e-7)  # to round-off
        assert r.fitted == pytest.approx(r.relative, rel=0.05)  # the right plant: no fit does much better
