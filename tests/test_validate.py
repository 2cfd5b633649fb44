"""validate_log / validate_file: references, metrics, segments, JSON, errors."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from epslog.errors import DataError, EpslogError, OptionError, OutputError
from epslog.log import Log
from epslog.observers.run import estimate
from epslog.params import default_params
from epslog.sim import simulate
from epslog.validation.settings import ValidationSettings, parse_segment, parse_tolerance
from epslog.validation.validate import validate_file, validate_log

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
PARAMS = default_params()


@pytest.fixture(scope="module")
def sim_log():
    return simulate("paper", PARAMS, rng=np.random.default_rng(11), duration=3.0)


def _rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)))


@pytest.mark.parametrize("name", ["paper", "parking", "lane_change"])
def test_shipped_logs_meet_the_accuracy_targets_from_the_references_alone(name):
    path = SAMPLES / f"{name}.parquet"
    r = validate_file(path)
    assert r.window[0] >= 1.0 and r.skip == 1.0 and r.method == "implicit"
    # From the testbed's references alone: T_d_ref of (1a), the force sensor, motor_velocity / r_m
    # (reported beside the ground truth, which the sample logs carry).
    assert r.references["driver_torque_1a"].startswith("eq. (1a)")
    assert r.references["rack_force_sensor"] == "rack_force sensor"
    assert r.references["shaft_velocity_motor"].startswith("motor_velocity / r_m")
    assert r.quantities["driver_torque_1a"].nrmse_peak <= 0.03
    assert r.quantities["rack_force_sensor"].nrmse_peak <= 0.05
    assert r.quantities["shaft_velocity_motor"].rmse <= 0.05
    # and against the ground truth
    assert r.references["rack_force"] == "rack_force_true channel (ground truth)"
    assert r.quantities["driver_torque"].nrmse_peak <= 0.03
    assert r.quantities["rack_force"].nrmse_peak <= 0.05
    assert r.quantities["shaft_velocity"].rmse <= 0.05
    # T_d_ref agrees with the simulated ground truth within 1 % of its peak.
    assert r.reconstruction is not None
    assert r.reconstruction.max_abs_over_peak <= 0.01
    # With the ground truth, driver_torque uses it; check against plain numpy.
    from epslog.io import read_log

    log = read_log(path)
    est = estimate(log, PARAMS)
    sel = log.time >= log.time[0] + 1.0
    assert r.quantities["driver_torque"].rmse == pytest.approx(
        _rmse(est.driver_torque[sel], log["driver_torque"][sel]), rel=1e-12)  # fmt: skip
    assert r.quantities["rack_force"].rmse == pytest.approx(_rmse(est.rack_force[sel], log["rack_force_true"][sel]),
                                                            rel=1e-12)  # fmt: skip
    assert r.quantities["rack_force_sensor"].rmse == pytest.approx(
        _rmse(est.rack_force[sel], log["rack_force"][sel]), rel=1e-12)  # fmt: skip
    omega_ref = log["motor_velocity"][sel] / PARAMS.plant.r_m
    assert r.quantities["shaft_velocity_motor"].max_abs == pytest.approx(
        np.max(np.abs(est.shaft_velocity[sel] - omega_ref)), rel=1e-12)  # fmt: skip
    assert r.quantities["shaft_velocity"].max_abs == pytest.approx(
        np.max(np.abs(est.shaft_velocity[sel] - log["shaft_velocity"][sel])), rel=1e-12)  # fmt: skip


def test_metrics_and_bands(sim_log):
    r = validate_log(sim_log, PARAMS, settings=ValidationSettings(skip=0.5, tolerances={"rack_force": 25.0}))
    est = estimate(sim_log, PARAMS)
    sel = sim_log.time >= sim_log.time[0] + 0.5
    m = r.quantities["rack_force"]
    assert m.n == int(sel.sum())
    assert m.band == 25.0
    e = est.rack_force[sel] - sim_log["rack_force_true"][sel]
    assert m.in_band == pytest.approx(np.mean(np.abs(e) <= 25.0))
    assert m.bias == pytest.approx(np.mean(e), rel=1e-10, abs=1e-12)
    # Default band: 5 % of max |reference| over the window.
    td = r.quantities["driver_torque"]
    assert td.band == pytest.approx(0.05 * np.max(np.abs(sim_log["driver_torque"][sel])))
    assert set(r.quantities) == {"rack_force", "driver_torque", "shaft_velocity", "driver_torque_1a",
                                 "rack_force_sensor", "shaft_velocity_motor"}  # fmt: skip
    assert r.quantities["rack_force_sensor"].band == 25.0  # the quantity's tolerance carries over


def test_segments_against_plain_numpy(sim_log):
    r = validate_log(sim_log, PARAMS, settings=ValidationSettings(segments=["1.5:2.5", parse_segment("late=2:")]))
    est = estimate(sim_log, PARAMS)
    t = sim_log.time
    sel = (t >= 1.5) & (t <= 2.5)
    seg = r.segments["1.5:2.5"]
    assert seg.window[0] >= 1.5 and seg.window[1] <= 2.5
    assert seg.quantities["driver_torque"].rmse == pytest.approx(
        _rmse(est.driver_torque[sel], sim_log["driver_torque"][sel]), rel=1e-12)  # fmt: skip
    assert r.segments["late"].quantities["rack_force"].n == int((t >= 2).sum())
    assert r.metric("rack_force", "rmse", segment="late") == r.segments["late"].quantities["rack_force"].rmse


def test_a_log_without_force_sensor_is_validated_on_what_it_has(sim_log):
    keep = ("wheel_velocity", "torsion_bar_torque", "motor_torque")
    log = Log(time=sim_log.time, channels={k: sim_log[k] for k in keep}, source="bench.csv")
    r = validate_log(log, PARAMS)
    assert set(r.quantities) == {"driver_torque"}
    assert r.references["driver_torque"].startswith("eq. (1a)")
    assert "rack_force" in r.missing and "shaft_velocity" in r.missing
    assert r.reconstruction is None
    text = r.format_table()
    assert "rack_force: missing, no rack_force channel" in text
    # Without the ground truth, the (1a) reference still gives the estimate's accuracy.
    est = estimate(log, PARAMS)
    sel = log.time >= 1.0
    assert r.quantities["driver_torque"].rmse == pytest.approx(
        _rmse(est.driver_torque[sel], sim_log["driver_torque"][sel]), rel=0.2)  # fmt: skip


def test_json_form_round_trips(tmp_path, sim_log):
    r = validate_log(sim_log, PARAMS, settings=ValidationSettings(segments=["hold=1:2"]))
    out = r.write_json(tmp_path / "v.json", extra={"gates": []})
    data = json.loads(out.read_text())
    assert data["method"] == "implicit" and data["log"] == sim_log.source
    assert data["window"] == [r.window[0], r.window[1]]
    assert set(data["quantities"]["rack_force"]) >= {
        "rmse", "mae", "max_abs", "bias", "nrmse", "r2", "pearson", "lag_s", "convergence_s", "in_band"}
    assert data["quantities"]["rack_force"]["rmse"] == r.quantities["rack_force"].rmse
    assert data["segments"]["hold"]["quantities"]["driver_torque"]["n"] == r.segments["hold"].quantities[
        "driver_torque"].n
    assert "peak-to-peak" in data["definitions"]["nrmse"]
    assert "lags behind" in data["definitions"]["lag_s"]
    assert data["gates"] == []
    assert not list(tmp_path.glob(".*tmp"))


def test_json_never_overwrites_the_log(tmp_path):
    log_path = tmp_path / "paper.parquet"
    log_path.write_bytes((SAMPLES / "paper.parquet").read_bytes())
    before = log_path.read_bytes()
    with pytest.raises(OutputError, match="refusing to overwrite the input"):
        validate_file(log_path, json_path=log_path)
    assert log_path.read_bytes() == before


def test_errors(sim_log):
    with pytest.raises(DataError, match="skipping the first 10 s leaves 0 samples"):
        validate_log(sim_log, PARAMS, settings=ValidationSettings(skip=10.0))
    with pytest.raises(DataError, match="segment '30:40' holds 0 samples"):
        validate_log(sim_log, PARAMS, settings=ValidationSettings(segments=["30:40"]))
    with pytest.raises(EpslogError, match="unknown method 'rk4'"):
        validate_log(sim_log, PARAMS, method="rk4")
    with pytest.raises(OptionError, match="given twice"):
        validate_log(sim_log, PARAMS, settings=ValidationSettings(segments=["a=1:2", "a=2:3"]))
    bad = dict(sim_log.channels)
    force = bad["rack_force"].copy()
    force[1234] = np.nan
    bad["rack_force"] = force
    with pytest.raises(DataError, match=r"channel 'rack_force', row 1235: missing value \(1 non-finite value"):
        validate_log(Log(time=sim_log.time, channels=bad, source="f.csv"), PARAMS)


def test_missing_channel_names_the_nearest(tmp_path, sim_log):
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols = {"time": sim_log.time, "wheel_velocity": sim_log["wheel_velocity"],
            "torsion_bar_torq": sim_log["torsion_bar_torque"], "motor_torque": sim_log["motor_torque"]}
    path = tmp_path / "bad.parquet"
    pq.write_table(pa.table(cols), path)
    with pytest.raises(EpslogError, match="torsion_bar_torque.*did you mean 'torsion_bar_torq'"):
        validate_file(path)


@pytest.mark.parametrize(
    "text, message",
    [("11-14", "START:END"), ("a:14", "start 'a' is not a number"), ("14:11", "end must come after"),
     ("x=1:b", "end 'b'")],
)
def test_bad_segments(text, message):
    with pytest.raises(OptionError, match=message):
        parse_segment(text)


def test_segment_forms():
    s = parse_segment("hold=11:14")
    assert (s.name, s.start, s.end) == ("hold", 11.0, 14.0)
    s = parse_segment(":5")
    assert s.name == ":5" and s.start == -np.inf and s.end == 5.0


def test_tolerance_parsing():
    assert parse_tolerance("rack_force=50") == ("rack_force", 50.0)
    with pytest.raises(OptionError, match="unknown quantity 'rack_forc'; did you mean 'rack_force'"):
        parse_tolerance("rack_forc=50")
    with pytest.raises(OptionError, match="positive"):
        parse_tolerance("rack_force=-1")
    with pytest.raises(OptionError, match="QUANTITY=VALUE"):
        parse_tolerance("rack_force")


def test_the_gates_checked_are_on_the_result_and_in_the_json_alike(tmp_path):
    """A Python caller reads the ``--fail-if`` outcomes (a gate fails where its condition holds) from the result;
    the JSON lists the same ones."""
    from epslog.validation.gates import parse_gate

    gates = [parse_gate("rack_force_sensor.nrmse_peak > 0.05"), parse_gate("driver_torque_1a.rmse > 0")]
    out = tmp_path / "v.json"
    r = validate_file(SAMPLES / "paper.parquet", json_path=out, gates=gates)
    assert [g.gate for g in r.gates] == gates
    assert [g.failed for g in r.gates] == [False, True]
    assert r.gates[0].value == pytest.approx(r.quantities["rack_force_sensor"].nrmse_peak)
    assert json.loads(out.read_text())["gates"] == [g.to_dict() for g in r.gates]
    assert validate_file(SAMPLES / "paper.parquet").gates == ()
