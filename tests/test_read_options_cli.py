"""The reading options (--map, ...) reach every command that reads a log."""

from __future__ import annotations

import json
import shutil

from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from epslog.cli import cli

FORMATS = SAMPLE_LOGS / "formats"
DSPACE = [str(FORMATS / "dspace_export.csv"), "--map", str(FORMATS / "dspace_export.toml")]


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def test_validate_batch_tune_view_take_a_map(tmp_path, monkeypatch):
    out = tmp_path / "v.json"
    res = run("validate", *DSPACE, "--json", out)
    assert res.exit_code == 0, res.output
    assert set(json.loads(out.read_text())["quantities"]) >= {"rack_force", "driver_torque", "shaft_velocity"}
    res = run("batch", *DSPACE, "--report", tmp_path / "b.json", "-j", "1")
    assert res.exit_code == 0, res.output
    assert json.loads((tmp_path / "b.json").read_text())["logs"][0]["status"] == "passed"
    res = run("tune", *DSPACE, "--bounds")
    assert res.exit_code == 0 and "L1  measured" in res.output, res.output
    opened = []
    monkeypatch.setattr("epslog.outputs.viewer.open_viewer", lambda path, remove=None: opened.append((path, remove)))
    assert run("view", *DSPACE).exit_code == 0 and len(opened) == 1
    shutil.rmtree(opened[0][1])  # the temporary folder, as the viewer removes it once closed


def test_without_the_map_the_names_are_missing():
    res = run("validate", FORMATS / "dspace_export.csv")
    assert res.exit_code == 3 and res.output.startswith("Error: ")
