"""Rerun recordings: read back with RrdReader, verified by the bundled `rerun rrd verify`."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.io import read_log
from epslog.observers import estimate
from epslog.outputs.rrd import COLORS, read_rrd_series, recording_id_for


@pytest.fixture()
def sim_log(tmp_path):
    path = tmp_path / "sim.parquet"
    res = CliRunner().invoke(cli, ["simulate", "--scenario", "paper", "--duration", "2.5", "--seed", "2", "-o", str(path)])
    assert res.exit_code == 0, res.output
    return path


def static_chunks(path):
    from rerun.chunk import RrdReader

    out = {}
    for chunk in RrdReader(path).stream().to_chunks():
        if chunk.is_static:
            rb = chunk.to_record_batch()
            out.setdefault(chunk.entity_path, {}).update({n: rb.column(n).to_pylist() for n in rb.schema.names})
    return out


def test_estimate_rrd_holds_every_series_exactly(tmp_path, sim_log, params):
    rrd = tmp_path / "run.rrd"
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(rrd)])
    assert res.exit_code == 0, res.output
    log = read_log(sim_log)
    est = estimate(log, params)
    series = read_rrd_series(rrd)
    assert set(series) == {"/driver_torque", "/rack_force", "/shaft_velocity", "/adaptive_gain", "/measured"}
    want_ns = np.round((log.time - log.time[0]) * 1e9).astype(np.int64)
    for entity, (t, _values) in series.items():
        assert len(t) == len(log), entity
        np.testing.assert_array_equal(t, want_ns)  # exact to the nanosecond
    np.testing.assert_array_equal(series["/driver_torque"][1][:, 0], est.driver_torque)
    np.testing.assert_array_equal(series["/rack_force"][1][:, 0], est.rack_force)
    # the testbed references, the ground truth, and the error against the truth (the metrics' reference)
    np.testing.assert_array_equal(series["/rack_force"][1][:, 1], log["rack_force"])
    np.testing.assert_array_equal(series["/rack_force"][1][:, 2], log["rack_force_true"])
    np.testing.assert_array_equal(series["/rack_force"][1][:, -1], est.rack_force - log["rack_force_true"])
    np.testing.assert_array_equal(series["/shaft_velocity"][1][:, 0], est.shaft_velocity)
    np.testing.assert_array_equal(series["/shaft_velocity"][1][:, 1], log["motor_velocity"] / params.plant.r_m)
    np.testing.assert_array_equal(series["/shaft_velocity"][1][:, -1], est.shaft_velocity - log["shaft_velocity"])
    np.testing.assert_array_equal(series["/adaptive_gain"][1][:, 0], est.kappa5)
    np.testing.assert_array_equal(series["/measured"][1][:, 1], log["torsion_bar_torque"])

    static = static_chunks(rrd)
    names = static["/rack_force"]["SeriesLines:names"][0]
    assert names == ["F_hat [N]", "F sensor [N]", "F truth [N]", "error [N]"]
    colors = static["/rack_force"]["SeriesLines:colors"][0]
    assert colors[0] == COLORS["estimate"] and colors[-1] == COLORS["error"]
    assert static["/driver_torque"]["SeriesLines:colors"][0][0] == COLORS["estimate"]
    assert "k_s = 200.0" in static["/info/parameters"]["TextDocument:text"][0][0]
    assert "method: `implicit`" in static["/info/run"]["TextDocument:text"][0][0]


def test_recording_id_and_blueprint(tmp_path, sim_log):
    from rerun.chunk import RrdReader

    rrd = tmp_path / "a.rrd"
    assert CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(rrd)]).exit_code == 0
    reader = RrdReader(rrd)
    (entry,) = reader.recordings()
    assert entry.recording_id == recording_id_for(sim_log)
    (bp,) = reader.blueprints()
    views = {}
    for chunk in reader.stream(store=bp).to_chunks():
        rb = chunk.to_record_batch()
        if "ViewBlueprint:space_origin" in rb.schema.names:
            views[rb.column("ViewBlueprint:space_origin").to_pylist()[0][0]] = chunk.entity_path
    # one time-series panel per quantity, then the documents
    assert {"/driver_torque", "/rack_force", "/shaft_velocity", "/adaptive_gain", "/info/run",
            "/info/parameters"} <= set(views)  # fmt: skip
    again = tmp_path / "b.rrd"
    assert CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(again)]).exit_code == 0
    assert RrdReader(again).recordings()[0].recording_id == entry.recording_id


def test_rerun_rrd_verify(tmp_path, sim_log):
    rrd = tmp_path / "v.rrd"
    assert CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(rrd)]).exit_code == 0
    env = dict(os.environ, HOME=str(tmp_path))  # the CLI's first-run banner and config stay in tmp
    res = subprocess.run([sys.executable, "-m", "rerun", "rrd", "verify", str(rrd)], capture_output=True, text=True,
                         env=env, check=False)  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert "verified without error" in (res.stdout + res.stderr)


def test_rrd_errors_leave_nothing(tmp_path, sim_log):
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(tmp_path / "x.mcap")])
    assert res.exit_code == 2 and "must end in .rrd" in res.output  # a bad option value
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--rrd", str(tmp_path / "nope" / "x.rrd")])
    assert res.exit_code == 4
    assert sorted(p.name for p in tmp_path.iterdir()) == ["sim.parquet"]


def test_spawn_and_view_open_the_viewer(tmp_path, sim_log, monkeypatch):
    opened = []
    monkeypatch.setattr("epslog.outputs.viewer.open_viewer", lambda path, remove=None: opened.append((path, remove)))
    res = CliRunner().invoke(cli, ["view", str(sim_log)])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--spawn", "--rrd", str(tmp_path / "s.rrd")])
    assert res.exit_code == 0, res.output
    assert len(opened) == 2 and opened[1] == (tmp_path / "s.rrd", None)  # the user's file: not to remove
    assert all(p.exists() and p.suffix == ".rrd" for p, _ in opened)
    assert len(read_rrd_series(opened[0][0])["/rack_force"][0]) == 2501
    assert opened[0][1] == opened[0][0].parent  # the temporary folder, for the viewer to remove once closed
    shutil.rmtree(opened[0][1])  # as the viewer would


def test_validate_rrd_has_references_errors_and_metrics(tmp_path, sim_log, params):
    from epslog.references import build_references

    rrd = tmp_path / "val.rrd"
    res = CliRunner().invoke(cli, ["validate", str(sim_log), "--rrd", str(rrd)])
    assert res.exit_code == 0, res.output
    log = read_log(sim_log)
    est = estimate(log, params)
    refs = build_references(log, params)
    dt = read_rrd_series(rrd)["/driver_torque"][1]
    np.testing.assert_array_equal(dt[:, 0], est.driver_torque)
    np.testing.assert_array_equal(dt[:, 1], refs.reconstruction.values)  # T_d_ref of (1a)
    np.testing.assert_array_equal(dt[:, 2], log["driver_torque"])  # ground truth
    np.testing.assert_array_equal(dt[:, 3], est.driver_torque - log["driver_torque"])  # as in the metrics
    static = static_chunks(rrd)
    assert static["/driver_torque"]["SeriesLines:names"][0] == ["T_d_hat [Nm]", "T_d_ref (1a) [Nm]",
                                                                 "T_d truth [Nm]", "error [Nm]"]  # fmt: skip
    assert static["/driver_torque"]["SeriesLines:colors"][0] == [COLORS[r] for r in ("estimate", "reference",
                                                                                     "truth", "error")]  # fmt: skip
    metrics = static["/info/metrics"]["TextDocument:text"][0][0]
    assert "rmse" in metrics and "rack_force" in metrics and "nrmse" in metrics


def test_kalman_recording_has_no_adaptive_gain(tmp_path, sim_log):
    rrd = tmp_path / "k.rrd"
    res = CliRunner().invoke(cli, ["estimate", str(sim_log), "--method", "kalman", "--rrd", str(rrd)])
    assert res.exit_code == 0, res.output
    assert set(read_rrd_series(rrd)) == {"/driver_torque", "/rack_force", "/shaft_velocity", "/measured"}
