"""`validate --method all`: every method on one log, best marked, one JSON key per method."""

from __future__ import annotations

import json

from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from epslog.cli import cli
from epslog.observers.methods import METHODS
from epslog.params import default_params
from epslog.validation.compare import compare_file
from epslog.validation.validate import validate_file

PAPER = SAMPLE_LOGS / "paper.parquet"


def test_smoother_beats_every_causal_method_twice_on_the_paper_log():
    cmp = compare_file(PAPER)
    assert list(cmp.results) == list(METHODS)
    causal = [m for m in METHODS if m != "smoother"]  # the smoother alone sees the future
    for q in ("rack_force", "driver_torque"):
        best_causal = min(cmp.results[m].quantities[q].rmse for m in causal)
        assert cmp.results["smoother"].quantities[q].rmse * 2 <= best_causal, q
        assert cmp.best[q] == "smoother"
        assert cmp.causal_best[q] == min(causal, key=lambda m: cmp.results[m].quantities[q].rmse)
    # each method's figures are those of a plain validate with that method
    alone = validate_file(PAPER, method="kalman", params=default_params())
    assert cmp.results["kalman"].quantities["rack_force"].to_dict() == alone.quantities["rack_force"].to_dict()


def test_cli_table_json_and_gates(tmp_path):
    out = tmp_path / "all.json"
    res = CliRunner().invoke(cli, ["validate", str(PAPER), "--method", "all", "--json", str(out),
                                   "--fail-if", "rack_force.nrmse_peak > 0.01"])  # fmt: skip
    assert res.exit_code == 1, res.output  # euler misses the gate (1.4 % of the peak)
    assert "Gate failed (euler): rack_force.nrmse_peak > 0.01" in res.output
    assert "gate ok (implicit)" in res.output
    table = res.output.split("\n\n")[0]
    for m in METHODS:
        assert m in table
    assert "* smoother" in table
    data = json.loads(out.read_text())
    assert set(data["methods"]) == set(METHODS)
    assert data["best"]["rack_force"] == "smoother" and data["causal_best"]["rack_force"] == "kalman"
    assert data["methods"]["implicit"]["method"] == "implicit"
    assert [g["failed"] for g in data["gates"]["euler"]] == [True]


def test_all_needs_no_rrd(tmp_path):
    res = CliRunner().invoke(cli, ["validate", str(PAPER), "--method", "all", "--rrd", str(tmp_path / "x.rrd")])
    assert res.exit_code == 2 and "need one method" in res.output
