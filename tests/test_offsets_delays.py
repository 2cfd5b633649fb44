"""Sensor offsets and input delays: put into simulated logs with plain numpy, found, undone, written by identify.

The logs are the simulator's with a torque-sensor offset added and the motor
torque made late by ``np.interp`` (the value logged at ``t`` the one of
``t - delay``): what is found is checked against what was put in, and the
estimators' errors against those on the clean log.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog.cli import cli
from epslog.errors import MappingError
from epslog.identify.plant import identify
from epslog.identify.settings import IdentifySettings
from epslog.io import read_log
from epslog.io.mapping import load_mapping
from epslog.io.options import ReadOptions
from epslog.log import Log
from epslog.observers import estimate
from epslog.outputs.tables import write_table
from epslog.params import default_params, load_params
from epslog.references.sensors import correct_log, estimate_delays
from epslog.references.settings import HandsOff, SensorSettings
from epslog.sim import simulate
from epslog.testing.truth import truth_errors_pct
from epslog.validation import validate_log

ROOT = Path(__file__).resolve().parent.parent
TRUTH = load_params(ROOT / "sample_logs" / "vehicle_b" / "truth.toml")
OFFSET = 0.08  # Nm, added to the torque sensor
DELAY = 0.002  # s, of the motor torque
#: The hands-off windows of the release scenario, from 0.1 s after the hands leave (T_d decays in 10 ms).
RELEASES = ((3.1, 5.0), (7.6, 9.5), (13.1, 15.0))


def spoiled(log: Log, *, offset: float = OFFSET, delay: float = DELAY, source: str | None = None) -> Log:
    """``log`` with ``offset`` added to the torque sensor and the motor torque ``delay`` late (plain numpy)."""
    t = log.time
    channels = dict(log.channels)
    channels["torsion_bar_torque"] = channels["torsion_bar_torque"] + offset
    channels["motor_torque"] = np.interp(t - delay, t, channels["motor_torque"])
    return Log(time=t, channels=channels, source=source or log.source, metadata=dict(log.metadata))


@pytest.fixture(scope="module")
def release():
    return simulate("release", TRUTH, rng=np.random.default_rng(5))


@pytest.fixture(scope="module")
def lane_change():
    return simulate("lane_change", TRUTH, rng=np.random.default_rng(6))


WINDOWS = SensorSettings(hands_off=tuple(HandsOff(start=a, end=b) for a, b in RELEASES))


def rmse_pct(log: Log, params, method: str) -> tuple[float, float]:
    """RMSE of the driver torque and rack force after the first second, in % of the truth's peak."""
    return truth_errors_pct(estimate(log, params, method=method), log, after=1.0)


def test_the_offset_is_found_in_the_hands_off_windows_and_the_errors_come_back(release):
    log = spoiled(release, delay=0.0)
    corrected, corrections = correct_log(log, TRUTH, WINDOWS)
    found = corrections.channels["torsion_bar_torque"]
    # T_d = 0 there, so T_d_ref is the offset plus its own error (a few mNm: 0.35 % of the peak T_d, averaged)
    assert found.offset == pytest.approx(OFFSET, abs=0.002)
    assert np.allclose(corrected["torsion_bar_torque"], log["torsion_bar_torque"] - found.offset)
    assert "measured in 3 hands-off windows" in corrections.lines()[0]
    for method, worse in (("implicit", 1.1), ("kalman", 1.5)):
        clean, bad, fixed = (rmse_pct(x, TRUTH, method)[0] for x in (release, log, corrected))
        assert bad > worse * clean  # the offset shows in the driver torque ...
        assert fixed < 1.05 * clean  # ... and is gone once subtracted


def test_a_measured_offset_wins_over_the_parameter_files(release, tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(TRUTH_TEXT + "\n[sensors.torsion_bar_torque]\noffset = 0.05\n")
    params = load_params(path)
    log = spoiled(release, delay=0.0)
    _, given = correct_log(log, params)
    assert given.offsets == {"torsion_bar_torque": 0.05}
    _, measured = correct_log(log, params, WINDOWS)
    c = measured.channels["torsion_bar_torque"]
    assert c.offset == pytest.approx(OFFSET, abs=0.002) and c.unused_offset == 0.05
    assert "the parameter file's 0.05 Nm not used" in c.line()


TRUTH_TEXT = (ROOT / "sample_logs" / "vehicle_b" / "truth.toml").read_text()


def test_the_motor_torques_delay_is_found_from_eq_1b(lane_change):
    # the motor torque is the command held over the sample (zero-order hold): on time as the simulator logs it
    clean = estimate_delays(lane_change, TRUTH)
    assert abs(clean["motor_torque"].delay) < 0.1e-3 and clean["motor_torque"].on_time
    assert abs(clean["wheel_velocity"].delay) < 0.05e-3
    late = estimate_delays(spoiled(lane_change, offset=0.0, delay=DELAY), TRUTH)
    assert late["motor_torque"].delay == pytest.approx(DELAY, abs=0.1e-3)
    assert late["motor_torque"].line().startswith('motor_torque lags the other inputs by 2')
    assert 'give it delay = "2' in late["motor_torque"].line()
    # a sub-sample delay of the wheel velocity, against the torque sensor and motor velocity of eq. (13)
    t = lane_change.time
    early = Log(time=t, channels={**lane_change.channels,
                                  "wheel_velocity": np.interp(t - 0.0004, t, lane_change["wheel_velocity"])})
    assert estimate_delays(early, TRUTH)["wheel_velocity"].delay == pytest.approx(0.0004, abs=0.05e-3)


def test_validation_reports_the_delay_the_same_block_by_block(lane_change):
    log = spoiled(lane_change, offset=0.0)
    whole = validate_log(log, TRUTH, method="implicit")
    blocks = validate_log(log, TRUTH, method="implicit", block=3000)
    d = whole.delays["motor_torque"].delay
    assert d == pytest.approx(DELAY, abs=0.1e-3)
    assert blocks.delays["motor_torque"].delay == pytest.approx(d, rel=1e-9)
    assert whole.to_dict()["sensors"]["delays"]["motor_torque"]["total"] == pytest.approx(d)
    assert any(line.startswith("motor_torque lags") for line in whole.sensor_lines())


def test_a_long_log_sums_its_delays_over_blocks_spread_over_it(lane_change, monkeypatch):
    from epslog.validation import validate as v

    log = spoiled(lane_change, offset=0.0)
    every = validate_log(log, TRUTH, method="implicit", block=3000)
    monkeypatch.setattr(v, "SENSOR_SAMPLES", log.time.size // 2)  # every other block of 3000 samples
    sampled = validate_log(log, TRUTH, method="implicit", block=3000)
    assert sampled.delays["motor_torque"].delay == pytest.approx(DELAY, abs=0.15e-3)
    assert sampled.delays["motor_torque"].delay != every.delays["motor_torque"].delay  # half the blocks summed
    assert sampled.to_dict()["quantities"] == every.to_dict()["quantities"]  # the metrics are the whole log's


def write_log(log: Log, path: Path) -> Path:
    return write_table(path, {"time": log.time, **log.channels})


MAP = """[channels]
wheel_velocity = "wheel_velocity"
torsion_bar_torque = "torsion_bar_torque"
motor_torque = {{ source = "motor_torque", unit = "Nm", delay = {delay} }}
rack_force = "rack_force"
motor_velocity = "motor_velocity"
"""


def test_the_maps_delay_moves_the_channel_back_as_numpy_does(lane_change, tmp_path):
    path = write_log(lane_change, tmp_path / "log.parquet")
    (tmp_path / "map.toml").write_text(MAP.format(delay='"2 ms"'))
    log = read_log(path, mapping=tmp_path / "map.toml")
    t = lane_change.time
    keep = t <= t[-1] - 0.002  # the motor torque's samples end 2 ms earlier: the common span ends there
    assert np.array_equal(log.time, t[keep])
    assert np.array_equal(log["motor_torque"], np.interp(t[keep], t - 0.002, lane_change["motor_torque"]))
    assert np.array_equal(log["wheel_velocity"], lane_change["wheel_velocity"][keep])
    # a late log read with its delay is the clean log again: the delay estimate finds what is left, nothing
    late = write_log(spoiled(lane_change, offset=0.0), tmp_path / "late.parquet")
    again = read_log(late, mapping=tmp_path / "map.toml")
    assert again.metadata["channels"]["motor_torque"]["delay"] == 0.002
    found = estimate_delays(again, TRUTH)["motor_torque"]
    assert abs(found.delay) < 0.1e-3 and found.total == pytest.approx(0.002, abs=0.1e-3)


def test_the_parameter_files_delay_applies_and_the_map_wins(lane_change, tmp_path):
    path = write_log(lane_change, tmp_path / "log.parquet")
    by_params = read_log(path, ReadOptions(delays={"motor_torque": 0.002}))
    t = lane_change.time
    keep = t <= t[-1] - 0.002
    assert np.array_equal(by_params["motor_torque"], np.interp(t[keep], t - 0.002, lane_change["motor_torque"]))
    (tmp_path / "map.toml").write_text(MAP.format(delay="0.001"))
    from epslog.errors import EpslogWarning

    with pytest.warns(EpslogWarning, match="delay 0.001 s of the mapping .* is applied, not the parameter file's"):
        both = read_log(path, ReadOptions(mapping=tmp_path / "map.toml", delays={"motor_torque": 0.002}))
    assert both.metadata["channels"]["motor_torque"]["delay"] == 0.001


@pytest.mark.parametrize(("value", "message"), [
    ('"2 Nm"', "unit 'Nm' measures torque, not time"),
    ('"soon"', "'soon' is not a number with a time unit"),
    ("nan", "a time span must be finite"),
    ("true", "expected a number of seconds"),
])  # fmt: skip
def test_a_bad_delay_in_the_map_names_the_file_and_key(tmp_path, value, message):
    (tmp_path / "map.toml").write_text(MAP.format(delay=value))
    with pytest.raises(MappingError, match=message) as info:
        load_mapping(tmp_path / "map.toml")
    assert str(tmp_path / "map.toml") in str(info.value) and "channel 'motor_torque', key 'delay'" in str(info.value)


def test_a_bad_delay_is_one_error_line_on_the_command_line(lane_change, tmp_path):
    path = write_log(lane_change, tmp_path / "log.parquet")
    (tmp_path / "map.toml").write_text(MAP.format(delay='"2 kg"'))
    result = CliRunner().invoke(cli, ["validate", str(path), "--map", str(tmp_path / "map.toml")])
    assert result.exit_code == 3
    lines = [line for line in result.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: ") and "key 'delay'" in lines[0]


@pytest.fixture(scope="module")
def identified():
    logs = [spoiled(simulate("paper", TRUTH, rng=np.random.default_rng(7)), source="paper"),
            spoiled(simulate("release", TRUTH, rng=np.random.default_rng(8)), source="release")]
    for log in logs:  # the releases measure the wheel's eq. (1a); no driver torque channel, as on a testbed
        del log.channels["driver_torque"]
    windows = tuple(HandsOff(start=a, end=b, log="release") for a, b in RELEASES)
    return identify(logs, default_params(), settings=IdentifySettings(hands_off=windows), names=["paper", "release"])


def test_identify_writes_the_offsets_and_delays_and_no_gains(identified, tmp_path):
    path = tmp_path / "testbed.toml"
    path.write_text(identified.to_toml())
    loaded = load_params(path)
    assert loaded.sensor("torsion_bar_torque").offset == pytest.approx(OFFSET, abs=0.003)
    assert loaded.sensor("motor_torque").delay == pytest.approx(DELAY, abs=0.1e-3)
    assert abs(loaded.sensor("motor_torque").offset) < 0.002  # none put in: (1b)'s intercept less y2's
    assert loaded.observer == default_params().observer  # L1, L2 kept; what the logs measure is a comment
    text = path.read_text()
    assert "[sensors.torsion_bar_torque]" in text and "[sensors.motor_torque]" in text
    assert "these logs' manoeuvres measure" in text
    assert loaded.plant.k_s == pytest.approx(TRUTH.plant.k_s, rel=0.02)
    assert loaded.plant.J_t == pytest.approx(TRUTH.plant.J_t, rel=0.02)


def test_identify_writes_the_bounds_when_asked(identified):
    logs = [spoiled(simulate("release", TRUTH, rng=np.random.default_rng(8)), source="release")]
    windows = tuple(HandsOff(start=a, end=b) for a, b in RELEASES)
    asked = identify(logs, default_params(), settings=IdentifySettings(hands_off=windows, write_bounds=True))
    assert asked.params.observer.L1 != default_params().observer.L1


def test_the_identified_file_brings_another_manoeuvre_to_its_true_plant_accuracy(identified, lane_change):
    log = spoiled(lane_change)
    params = identified.params
    from epslog.io.options import with_sensor_delays

    assert dict(with_sensor_delays(None, params).delays) == {"motor_torque": params.sensor("motor_torque").delay}
    d = params.sensor("motor_torque").delay
    t = log.time
    keep = t <= t[-1] - d
    moved = Log(time=t[keep], channels={k: (np.interp(t[keep], t - d, v) if k == "motor_torque" else v[keep])
                                        for k, v in log.channels.items()})  # as read with the file's delay
    corrected, _ = correct_log(moved, params)
    for method in ("implicit", "kalman"):
        true = rmse_pct(lane_change, TRUTH, method)
        got = rmse_pct(corrected, params, method)
        assert got[0] <= 1.05 * true[0] + 0.02 and got[1] <= 1.05 * true[1] + 0.05, (method, got, true)


def run_cli(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_hands_off_on_every_command(release, tmp_path):
    path = write_log(spoiled(release, delay=0.0), tmp_path / "release.parquet")
    # the offset is the mean of T_d_ref there, which needs the testbed's J_s and d_s
    windows = [x for a, b in RELEASES for x in ("--hands-off", f"{a}:{b}")] + [
        "--params", ROOT / "sample_logs" / "vehicle_b" / "truth.toml"]
    r = run_cli("estimate", path, "-o", tmp_path / "est.parquet", *windows)
    assert r.exit_code == 0, r.output
    assert "torsion_bar_torque: offset 0.0" in r.output and "measured in 3 hands-off windows" in r.output
    r = run_cli("validate", path, "--json", tmp_path / "v.json", *windows)
    assert r.exit_code == 0, r.output
    data = json.loads((tmp_path / "v.json").read_text())
    assert data["sensors"]["channels"]["torsion_bar_torque"]["offset"] == pytest.approx(OFFSET, abs=0.002)
    assert data["settings"]["sensors"]["hands_off"] == [f"{a:g}:{b:g}" for a, b in RELEASES]
    r = run_cli("batch", path, "--report", tmp_path / "b.json", "--report", tmp_path / "b.md", "-j", 1, *windows)
    assert r.exit_code == 0, r.output
    logs = json.loads((tmp_path / "b.json").read_text())["logs"]
    assert logs[0]["result"]["sensors"]["channels"]["torsion_bar_torque"]["offset"] == pytest.approx(OFFSET, abs=0.002)
    assert "### Sensors" in (tmp_path / "b.md").read_text()
    r = run_cli("tune", path, "--bounds", *windows)
    assert r.exit_code == 0, r.output
    assert "torsion_bar_torque: offset" in r.output
    r = run_cli("validate", path, "--hands-off", "other.parquet:3:5")
    assert r.exit_code == 2 and "no log named 'other.parquet'" in r.output
    r = run_cli("estimate", path, "-o", tmp_path / "e.parquet", "--hands-off", "5:3")
    assert r.exit_code == 2 and "END must be after START" in r.output


def test_identify_on_the_command_line_writes_the_sensors(tmp_path):
    paper = write_log(spoiled(simulate("paper", TRUTH, rng=np.random.default_rng(9))), tmp_path / "paper.parquet")
    out = tmp_path / "testbed.toml"
    env = {**__import__("os").environ, "PYTHONPATH": str(ROOT)}
    done = subprocess.run([sys.executable, "-m", "epslog", "identify", str(paper), "-o", str(out)],
                          capture_output=True, text=True, timeout=300, cwd=ROOT, env=env)  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert "motor_torque: delay " in done.stdout and f"{out}: parameters written" in done.stderr
    loaded = load_params(out)
    assert loaded.sensor("motor_torque").delay == pytest.approx(DELAY, abs=0.1e-3)
    assert loaded.sensor("torsion_bar_torque").offset == pytest.approx(OFFSET, abs=0.003)  # its driver_torque


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), shifts=st.integers(1, 15), gain=st.floats(-50, 50).filter(lambda g: abs(g) > 1e-3))
def test_the_candidates_moments_equal_those_of_the_shifted_sums(seed, shifts, gain):
    """Each candidate delay's residual moments, from cumulative sums and one correlation, against the
    candidate formed and summed as it is (plain numpy), on rows with gaps."""
    from epslog.numerics.stats import Moments
    from epslog.references.sensors import shifted_moments

    rng = np.random.default_rng(seed)
    n = int(rng.integers(200, 3000))
    base = rng.normal(5.0, 1.0, n)
    moving = 40.0 + np.cumsum(rng.normal(size=n)) * 0.1
    keep = np.ones(n, bool)
    keep[: shifts] = keep[n - shifts :] = False
    for _ in range(int(rng.integers(0, 4))):
        a = int(rng.integers(0, n))
        keep[a : a + int(rng.integers(1, 80))] = False
    rows = np.flatnonzero(keep)
    got = shifted_moments(base, moving, gain, rows, shifts)
    for j, k in enumerate(range(-shifts, shifts + 1)):
        want = Moments().add(base[rows] + gain * moving[rows + k])
        assert got[j].n == want.n
        assert got[j].mean == pytest.approx(want.mean, rel=1e-12, abs=1e-12)
        assert got[j].m2 == pytest.approx(want.m2, rel=1e-9)


def test_the_half_window_of_a_declared_differencing_is_not_advised_as_a_delay_for_the_kalman_methods():
    """A velocity differenced over a declared 4 ms window lags by 2 ms: the line says so, and that the Kalman
    methods (which measure the angle) want no delay, where a plain delay would shift their rebuilt angle."""
    from epslog.references.sensors import DelayEstimate

    half = DelayEstimate(channel="wheel_velocity", equation="13", delay=0.00201, step=0.001, rms_zero=2.6,
                         rms_best=0.55, window=0.004)  # fmt: skip
    assert half.of_window
    assert "half its 4 ms differencing window" in half.line() and "no delay for them" in half.line()
    other = DelayEstimate(channel="wheel_velocity", equation="13", delay=0.006, step=0.001, window=0.004)
    assert not other.of_window and 'give it delay = "6 ms"' in other.line()
    undeclared = DelayEstimate(channel="wheel_velocity", equation="13", delay=0.002, step=0.001)
    assert not undeclared.of_window and 'give it delay = "2 ms"' in undeclared.line()


def test_a_window_found_in_the_values_gets_the_advice_of_a_declared_one(tmp_path):
    """An ECU log as logged, nothing declared: the encoder's 4 ms window is found in the wheel velocity, and
    validate says its 2 ms lag is the window's, which the Kalman methods undo, as for a declared window."""
    from epslog.sim.files import simulate_file

    path = tmp_path / "ecu.parquet"
    simulate_file(path, scenario="paper", seed=1, duration=8.0, sensors="ecu-1ms")
    res = CliRunner().invoke(cli, ["validate", str(path), "--method", "kalman"])
    assert res.exit_code == 0, res.output
    (line,) = [x for x in res.stdout.splitlines() if x.strip().startswith("wheel_velocity lags")]
    assert "half its 4 ms differencing window" in line and "give it no delay for them" in line

