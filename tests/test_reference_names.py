"""Every output names the reference the metrics were computed against: ground truth, or the testbed's."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from epslog.batch.reports import render_html, render_markdown
from epslog.batch.run import run_batch
from epslog.batch.settings import BatchSettings
from epslog.cli import cli

TRUTH = {"rack_force": "rack_force_true channel (ground truth)",
         "driver_torque": "driver_torque channel (ground truth)",
         "shaft_velocity": "shaft_velocity channel (ground truth)"}  # fmt: skip


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A simulated log with its ground truth, and the same samples as a testbed has them (sensors only)."""
    from epslog.outputs.tables import write_table
    from epslog.sim.files import simulate_file

    d = tmp_path_factory.mktemp("refs")
    sim = simulate_file(d / "sim.parquet", scenario="parking", seed=3, duration=3.0)
    sensors = ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force", "motor_velocity")
    write_table(d / "testbed.csv", {"time": sim.log.time, **{c: sim.log[c] for c in sensors}})
    return d / "sim.parquet", d / "testbed.csv"


def test_validate_text_and_json_name_the_ground_truth_or_the_testbeds_references(logs, tmp_path):
    sim, testbed = logs
    res = CliRunner().invoke(cli, ["validate", str(sim), "--json", str(tmp_path / "sim.json")])
    assert res.exit_code == 0, res.output
    header = res.output.splitlines()[1]
    assert header.startswith("  against ground truth: rack_force, driver_torque, shaft_velocity; against the "
                             "testbed's references: driver_torque_1a, rack_force_sensor, shaft_velocity_motor")  # fmt: skip
    data = json.loads((tmp_path / "sim.json").read_text())
    assert data["ground_truth"] == ["rack_force", "driver_torque", "shaft_velocity"]
    assert {q: data["references"][q] for q in TRUTH} == TRUTH
    assert data["references"]["rack_force_sensor"] == "rack_force sensor"

    res = CliRunner().invoke(cli, ["validate", str(testbed), "--json", str(tmp_path / "tb.json")])
    assert res.exit_code == 0, res.output
    header = res.output.splitlines()[1]
    assert header.startswith("  against the testbed's references: rack_force, driver_torque, shaft_velocity")
    assert "ground truth" not in res.output
    data = json.loads((tmp_path / "tb.json").read_text())
    assert data["ground_truth"] == []
    assert data["references"]["rack_force"] == "rack_force sensor"
    assert data["references"]["shaft_velocity"].startswith("motor_velocity / r_m")
    assert data["references"]["driver_torque"].startswith("eq. (1a)")


def test_a_measured_driver_torque_is_named_measured(logs, tmp_path):
    import pyarrow.csv as pacsv

    from epslog.outputs.tables import write_table
    from epslog.sim.files import simulate_file

    sim, testbed = logs
    log = simulate_file(tmp_path / "s.parquet", scenario="parking", seed=3, duration=3.0).log
    table = pacsv.read_csv(testbed)
    cols = {name: table.column(name).to_numpy() for name in table.column_names}
    write_table(tmp_path / "measured.csv", {**cols, "driver_torque": log["driver_torque"]})
    res = CliRunner().invoke(cli, ["validate", str(tmp_path / "measured.csv")])
    assert res.exit_code == 0, res.output
    assert "driver_torque: driver_torque channel (measured)" in res.output
    assert "against ground truth: driver_torque;" in res.output  # a measured driver torque is the truth there


def test_reports_name_the_references_used(logs):
    sim, testbed = logs
    batch = run_batch([sim, testbed], settings=BatchSettings(jobs=1))
    md = render_markdown(batch)
    footer = next(line for line in md.splitlines() if line.startswith("RMSE after the skipped start"))
    assert "F: rack_force_true channel (ground truth) (1 log), rack_force sensor (1 log)" in footer
    assert "omega_t: shaft_velocity channel (ground truth) (1 log), motor_velocity / r_m (r_m = 18) (1 log)" in footer
    assert "the sensor" not in footer
    only_sim = render_markdown(run_batch([sim], settings=BatchSettings(jobs=1)))
    assert "References used: T_d: driver_torque channel (ground truth); omega_t: shaft_velocity channel (ground " \
           "truth); F: rack_force_true channel (ground truth)." in only_sim  # fmt: skip
    page = render_html(batch)
    assert "rack_force: estimate against rack_force_true channel (ground truth)" in page
    assert "rack_force: estimate against rack_force sensor" in page
    assert "reference: rack_force sensor" in page  # the plot's legend


def test_help_says_ground_truth_is_the_reference_where_the_log_has_it():
    for command in ("validate", "batch"):
        text = " ".join(CliRunner().invoke(cli, [command, "--help"]).output.split())
        assert "the rack_force_true channel (ground truth) if the log has one, else the rack force sensor" in text
        assert "the shaft_velocity channel (ground truth) if the log has one, else motor_velocity / r_m" in text
