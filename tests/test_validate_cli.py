"""``epslog validate``: output, gates, exit codes, JSON."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    from epslog.sim.files import simulate_file

    d = tmp_path_factory.mktemp("logs")
    full = simulate_file(d / "short.parquet", scenario="paper", seed=3, duration=3.0)
    # A testbed log: the observers' channels only, as CSV (no force sensor, no truth).
    log = full.log
    lines = ["time,wheel_velocity,torsion_bar_torque,motor_torque"]
    lines += [",".join(repr(float(v)) for v in row) for row in
              zip(log.time, log["wheel_velocity"], log["torsion_bar_torque"], log["motor_torque"])]  # fmt: skip
    (d / "bench.csv").write_text("\n".join(lines) + "\n")
    return d


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


def test_prints_the_metric_table(logs):
    r = run("validate", logs / "short.parquet")
    assert r.exit_code == 0, r.output
    out = r.stdout
    for word in ("rack_force", "driver_torque", "shaft_velocity", "driver_torque_1a", "rmse", "nrmse", "lag_s",
                 "convergence_s", "in_band", "peak-to-peak", "lags behind"):
        assert word in out
    assert "T_d_ref of eq. (1a) against the driver_torque channel" in out
    assert "Traceback" not in r.output


def test_gates_and_exit_codes(logs, tmp_path):
    ok = run("validate", logs / "short.parquet", "--fail-if", "rack_force.nrmse > 0.5",
             "--fail-if", "shaft_velocity.rmse > 0.05")
    assert ok.exit_code == 0, ok.output
    assert "gate ok: rack_force.nrmse > 0.5" in ok.stdout
    bad = run("validate", logs / "short.parquet", "--fail-if", "rack_force.nrmse > 0.5",
              "--fail-if", "rack_force.rmse > 0.001", "--json", tmp_path / "v.json")
    assert bad.exit_code == 1
    assert "Gate failed: rack_force.rmse > 0.001: rack_force.rmse = " in bad.stderr
    assert "rack_force.nrmse > 0.5" not in bad.stderr
    data = json.loads((tmp_path / "v.json").read_text())
    assert [g["failed"] for g in data["gates"]] == [False, True]
    assert data["quantities"]["rack_force"]["rmse"] == data["gates"][1]["value"]


@pytest.mark.parametrize(
    "args, message",
    [
        (["--fail-if", "rack_force.nrmse >> 1"], "Invalid value for '--fail-if': cannot parse gate"),
        (["--fail-if", "rackforce.nrmse > 1"], "unknown quantity 'rackforce'; did you mean 'rack_force'"),
        (["--fail-if", "rack_force.rsme > 1"], "unknown metric 'rsme'; did you mean 'rmse'"),
        (["--segment", "11-14"], "Invalid value for '--segment'"),
        (["--tolerance", "force=3"], "Invalid value for '--tolerance'"),
        (["--skip", "-1"], "Invalid value for '--skip'"),
        (["--method", "rk4"], "Invalid value for '--method'"),
    ],
)
def test_usage_errors_exit_2(logs, args, message):
    r = run("validate", logs / "short.parquet", *args)
    assert r.exit_code == 2
    assert message in r.stderr
    assert "Traceback" not in r.output


def test_unprocessable_log_exits_3(logs, tmp_path):
    r = run("validate", tmp_path / "nope.parquet")
    assert r.exit_code == 3
    assert r.stderr.strip() == f"Error: {tmp_path / 'nope.parquet'}: no such file"
    r = run("validate", logs / "short.parquet", "--skip", "100")
    assert r.exit_code == 3
    assert r.stderr.startswith("Error: ") and "use a shorter --skip" in r.stderr
    r = run("validate", logs / "short.parquet", "--segment", "50:60")
    assert r.exit_code == 3 and "segment '50:60' holds 0 samples" in r.stderr


def test_unwritable_json_exits_4(logs, tmp_path):
    r = run("validate", logs / "short.parquet", "--json", tmp_path / "no" / "v.json")
    assert r.exit_code == 4
    assert "Error: " in r.stderr and "does not exist" in r.stderr


def test_log_without_force_sensor(logs):
    r = run("validate", logs / "bench.csv")
    assert r.exit_code == 0, r.output
    assert "rack_force: missing, no rack_force channel" in r.stdout
    assert "driver_torque: eq. (1a)" in r.stdout
    g = run("validate", logs / "bench.csv", "--fail-if", "rack_force.nrmse > 0.05")
    assert g.exit_code == 1
    assert "cannot check, no rack_force channel" in g.stderr


def test_segments_in_output(logs):
    r = run("validate", logs / "short.parquet", "--segment", "turn=1:2.5", "--fail-if", "driver_torque.rmse@turn > 10")
    assert r.exit_code == 0, r.output
    assert "segment turn: 1.0" in r.stdout and " to 2.49" in r.stdout


def test_help_documents_exit_codes_and_conventions():
    r = run("validate", "--help")
    assert r.exit_code == 0
    text = " ".join(r.output.split())
    for phrase in ("Exit codes: 0 every gate holds, 1 a --fail-if gate failed", "2 usage error",
                   "3 a log cannot be processed", "positive: the estimate lags behind the reference",
                   "until |error| first stays inside the tolerance band for 1 s", "[default: 1.0; x>=0]",
                   "RMSE / peak-to-peak range"):
        assert phrase in text, phrase


def test_deriv_options_change_the_reference(logs, tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    assert run("validate", logs / "short.parquet", "--json", a).exit_code == 0
    assert run("validate", logs / "short.parquet", "--json", b, "--deriv-window", "0.08").exit_code == 0
    da, db = json.loads(a.read_text()), json.loads(b.read_text())
    assert da["derivative"]["window_samples"] == 41 and db["derivative"]["window_samples"] == 81
    assert da["quantities"]["driver_torque"] == db["quantities"]["driver_torque"]  # truth: unchanged
    assert not np.isclose(da["quantities"]["driver_torque_1a"]["rmse"], db["quantities"]["driver_torque_1a"]["rmse"],
                          rtol=1e-9)
