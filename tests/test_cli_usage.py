"""The command line's habits: one exit code per kind of mistake, ``-`` for stdout, texts, batch's running lines."""

from __future__ import annotations

import json

import pytest
from click.testing import CliRunner

from epslog.batch.settings import BatchSettings
from epslog.cli import cli
from epslog.errors import OptionError
from epslog.validation.gates import parse_gate
from epslog.validation.settings import ValidationSettings


@pytest.fixture(scope="module")
def log(tmp_path_factory):
    from epslog.sim.files import simulate_file

    d = tmp_path_factory.mktemp("usage")
    return simulate_file(d / "short.parquet", scenario="paper", seed=3, duration=2.5).output


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


@pytest.mark.parametrize(
    "args, message",
    [
        (["simulate", "--duration", "-1", "-o", "{tmp}/s.parquet"], "-1.0 is not in the range x>=0.01"),
        (["simulate", "--duration", "0", "-o", "{tmp}/s.parquet"], "0.0 is not in the range x>=0.01"),
        (["simulate", "--duration", "0.1", "-o", "{tmp}/s.txt"], "unknown output format '.txt'"),
        (["estimate", "{log}", "-o", "{tmp}/x.txt"], "unknown output format '.txt' (use .parquet, .csv, .mf4 or .mcap)"),
        (["estimate", "{log}", "--rrd", "{tmp}/x.mcap"], "a Rerun recording must end in .rrd"),
        (["batch", "{log}", "--report", "{tmp}/r.txt"], "unknown report format '.txt'"),
        (["validate", "{log}", "--fail-if", "rack_force.rmse@hold > 1"], "no segment 'hold'"),
        (["validate", "{log}", "--segment", "hold=1:2", "--fail-if", "rack_force.rmse@hlod > 1"],
         "no segment 'hlod'; did you mean 'hold'?"),
        (["batch", "{log}", "--report", "{tmp}/r.json", "--fail-if", "rack_force.rmse@hold > 1"],
         "no segment 'hold'"),
    ],
)
def test_a_bad_option_value_is_a_usage_error_before_any_work(log, tmp_path, args, message):
    args = [a.format(tmp=tmp_path, log=log) for a in args]
    r = run(*args)
    assert r.exit_code == 2, r.output
    assert message in r.stderr and r.stderr.startswith(("Error: ", "Usage: ")), r.stderr
    assert "Traceback" not in r.output and r.stdout == ""  # no table, no gate line: nothing ran
    assert list(tmp_path.iterdir()) == []


def test_a_gate_on_a_segment_given_is_checked(log):
    r = run("validate", log, "--segment", "hold=1:2", "--fail-if", "rack_force.nrmse@hold > 10")
    assert r.exit_code == 0, r.output
    assert "gate ok: rack_force.nrmse@hold > 10" in r.stdout
    r = run("validate", log, "--segment", "1:2", "--fail-if", "rack_force.nrmse@1:2 > 10")  # unnamed: its span
    assert r.exit_code == 0, r.output


def test_the_library_refuses_a_gate_on_an_unknown_segment():
    gate = parse_gate("rack_force.rmse@hold > 1")
    with pytest.raises(OptionError, match="no segment 'hold'") as info:
        BatchSettings(gates=(gate,))
    assert info.value.exit_code == 2
    BatchSettings(gates=(gate,), validation=ValidationSettings(segments=("hold=1:2",)))


@pytest.mark.parametrize("method", ["implicit", "all"])
def test_validate_json_dash_prints_the_json_alone_on_stdout(log, tmp_path, monkeypatch, method):
    monkeypatch.chdir(tmp_path)
    r = run("validate", log, "--json", "-", "--method", method, "--fail-if", "rack_force.nrmse > 10")
    assert r.exit_code == 0, r.output
    data = json.loads(r.stdout)  # the whole of stdout is one JSON document
    assert data["log"] == str(log) and "gates" in data
    assert "rmse" in r.stderr and "gate ok" in r.stderr  # the table and the gates' lines
    assert list(tmp_path.iterdir()) == []  # no file named '-'
    r = run("validate", log, "--json", tmp_path / "v.json", "--method", method, "--fail-if", "rack_force.nrmse > 10")
    assert r.exit_code == 0 and "rmse" in r.stdout  # to a file: the table on stdout, as before
    assert json.loads((tmp_path / "v.json").read_text()) == data


def test_the_commands_summaries_are_whole_lines():
    out = CliRunner().invoke(cli, ["--help"], terminal_width=80).output
    rows = out.split("Commands:\n")[1].splitlines()
    cut = [r for r in rows if r.rstrip().endswith("...")]
    assert len(rows) == len(cli.commands) and not cut, out


def test_batch_help_and_summary_words(log, tmp_path):
    text = " ".join(run("batch", "--help").output.split())
    assert "a test case per log, and one per gate of each log" in text and "per log and per log" not in text
    r = run("batch", log, "--report", tmp_path / "r.json", "-j", "1")
    assert r.exit_code == 0, r.output
    assert "1 log: 1 passed, 0 failed a gate, 0 errors; exit code 0" in r.stdout
    r = run("batch", log, tmp_path / "none.parquet", "--report", tmp_path / "s.json", "-j", "1",
            "--baseline", tmp_path / "r.json")
    assert "2 logs: 1 passed, 0 failed a gate, 1 error; 0 regressions against" in r.stdout


def test_validate_header_counts_the_window_and_the_log(log):
    import pyarrow.parquet as pq

    time = pq.read_table(log, columns=["time"]).column("time").to_numpy()
    r = run("validate", log, "--json", "-")
    data = json.loads(r.stdout)
    inside = int((time >= data["window"][0]).sum())  # the samples from the window's first on
    assert (data["samples"], data["window_samples"]) == (time.size, inside) and inside < time.size - 900
    header = r.stderr.splitlines()[0]
    assert f"(first 1 s skipped): {inside} of the log's {time.size} samples" in header


def test_batch_prints_each_log_as_it_finishes(log, tmp_path, monkeypatch):
    import epslog.api

    real = epslog.api.run_batch
    printed = []

    def finishing_backwards(paths, *, progress, **kwargs):  # the second log finishes first
        result = real(paths, **kwargs)
        for o in reversed(result.outcomes):
            progress(o)
            printed.append(o.path)
        return result

    monkeypatch.setattr(epslog.api, "run_batch", finishing_backwards)
    missing = str(tmp_path / "none.parquet")
    r = run("batch", missing, log, "--report", tmp_path / "r.json", "-j", "1")
    lines = r.stdout.splitlines()
    assert lines[:2] == [f"pass  {log}", f"ERROR {missing}: no such file or folder"], r.output  # completion order
    assert lines[2].startswith("2 logs:") and len(lines) == 3  # each log once, then the summary
    assert [e["log"] for e in json.loads((tmp_path / "r.json").read_text())["logs"]] == [missing, str(log)]
