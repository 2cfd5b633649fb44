"""Every file a command reads is protected as an output: an output over it is refused before any work (exit 4).

The matrix below takes every output option of every command against every
input option of the same command (and the DBC files a map names), so that a
new option is either classified here or fails :func:`test_every_file_option_is_classified`.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import EXIT_OUTPUT, OutputError
from epslog.files import check_outputs

ROOT = Path(__file__).resolve().parents[1]
LOG = ROOT / "sample_logs" / "formats" / "testbed.parquet"
PARAMS = ROOT / "sample_logs" / "params.toml"
MAP_TEXT = '[channels]\nwheel_velocity = "wheel_velocity"\n'
SENSORS_TEXT = "[sensors.wheel_velocity]\nnoise_std = 0.001\n"

#: The parameters of the commands that name files they write, by click's name of the parameter.
OUTPUT_OPTIONS = {"output", "json_path", "rrd", "reports"}
#: ... and of those that name files they read.  ``map dbc`` is no option: the DBC files a map's ``dbc`` list names.
INPUT_OPTIONS = {"log", "logs", "paths", "map_path", "params_path", "dbc", "sensors", "baseline", "holdout_logs"}

#: Each command's output options: the flag and the suffix the output must have.
OUTPUTS = {
    "estimate": {"output": ("-o", ".parquet"), "rrd": ("--rrd", ".rrd")},
    "validate": {"json_path": ("--json", ".json"), "rrd": ("--rrd", ".rrd")},
    "batch": {"reports": ("--report", ".md")},
    "tune": {"output": ("-o", ".toml")},
    "identify": {"output": ("-o", ".toml"), "json_path": ("--json", ".json")},
    "simulate": {"output": ("-o", ".parquet")},
}
#: What the refusal calls each input.
WHAT = {"log": "log", "logs": "log", "paths": "log", "map_path": "mapping file", "params_path": "parameter file",
        "dbc": "DBC file", "map dbc": "DBC file", "sensors": "sensors file", "baseline": "baseline",
        "holdout_logs": "hold-out log"}  # fmt: skip


def _file_params(command: click.Command) -> set[str]:
    """The parameters of ``command`` that name files: paths, arguments, and options whose metavar says FILE."""
    names = set()
    for p in command.params:
        if isinstance(p.type, click.Path) or isinstance(p, click.Argument) or "FILE" in (p.metavar or ""):
            names.add(p.name)
    return names


def test_every_file_option_is_classified():
    """A new option naming a file must be added to the outputs or the inputs here (and to the check)."""
    for name, command in cli.commands.items():
        unknown = _file_params(command) - OUTPUT_OPTIONS - INPUT_OPTIONS
        assert not unknown, f"epslog {name}: classify {sorted(unknown)} as an input or an output in this test"
        outputs = _file_params(command) & OUTPUT_OPTIONS
        assert outputs == set(OUTPUTS.get(name, {})), f"epslog {name}: outputs {sorted(outputs)}"


def _inputs_of(command: str) -> list[str]:
    names = _file_params(cli.commands[command]) & INPUT_OPTIONS
    if "map_path" in names:
        names.add("map dbc")
    return sorted(names)


MATRIX = [(c, out, inp) for c in OUTPUTS for out in OUTPUTS[c] for inp in _inputs_of(c)]


def test_the_matrix_covers_each_reproducer():
    assert ("validate", "json_path", "map_path") in MATRIX and ("estimate", "output", "params_path") in MATRIX
    assert ("batch", "reports", "map_path") in MATRIX and ("identify", "output", "params_path") in MATRIX
    assert ("simulate", "output", "sensors") in MATRIX and ("validate", "rrd", "map dbc") in MATRIX
    assert len(MATRIX) >= 40


def _content(inp: str) -> bytes:
    """What the input file holds: enough for the command to get as far as its output check."""
    if inp in ("log", "logs", "paths", "holdout_logs"):
        return LOG.read_bytes()
    if inp == "params_path":
        return PARAMS.read_bytes()
    if inp == "map_path":
        return MAP_TEXT.encode()
    if inp == "sensors":
        return SENSORS_TEXT.encode()
    if inp == "baseline":
        return b'{"logs": []}\n'
    return b'VERSION ""\n\nBU_: ECU\n'  # a DBC


def _command_line(command: str, out_flag: str, out: Path, inp: str, target: Path, tmp: Path) -> list:
    """``command`` with the output ``out`` and the input ``inp`` given as ``target``; every other input good."""
    log = target if inp in ("log", "logs", "paths") else tmp / "good.parquet"
    args = {"estimate": ["estimate", log], "validate": ["validate", log], "batch": ["batch", log],
            "tune": ["tune", log, "--bounds"], "identify": ["identify", log], "simulate": ["simulate"]}[command]  # fmt: skip
    if command == "identify" and out_flag != "-o":
        args += ["-o", tmp / "identified.toml"]
    args += [out_flag, out]
    flag = {"map_path": "--map", "params_path": "--params", "dbc": "--dbc", "sensors": "--sensors",
            "baseline": "--baseline", "holdout_logs": "--holdout-log"}  # fmt: skip
    if inp in flag:
        args += [flag[inp], target]
    if inp == "map dbc":
        (tmp / "with_dbc.toml").write_text(f'dbc = ["{target.name}"]\n' + MAP_TEXT)
        args += ["--map", tmp / "with_dbc.toml"]
    return [str(a) for a in args]


@pytest.mark.parametrize(("command", "output", "inp"), MATRIX, ids=[f"{c}-{o}-{i}" for c, o, i in MATRIX])
def test_an_output_over_an_input_is_refused_before_any_work(tmp_path, command, output, inp):
    shutil.copy(LOG, tmp_path / "good.parquet")
    flag, suffix = OUTPUTS[command][output]
    target = tmp_path / f"input{suffix}"
    content = _content(inp)
    target.write_bytes(content)
    args = _command_line(command, flag, target, inp, target, tmp_path)
    before = sorted(p.name for p in tmp_path.iterdir())
    res = CliRunner().invoke(cli, args)
    assert res.exit_code == EXIT_OUTPUT, res.output
    lines = res.output.strip().splitlines()
    assert lines == [f"Error: {target}: refusing to overwrite the input file {target} (the {WHAT[inp]})"], res.output
    assert target.read_bytes() == content
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no temporary file, no other output


@pytest.mark.parametrize("link", ["symlink", "hardlink"])
@pytest.mark.parametrize("inp", ["map_path", "params_path", "map dbc", "log"])
def test_a_link_to_an_input_is_the_input(tmp_path, link, inp):
    shutil.copy(LOG, tmp_path / "good.parquet")
    target = tmp_path / "input.json"
    content = _content(inp)
    target.write_bytes(content)
    alias = tmp_path / "alias.json"
    (os.symlink if link == "symlink" else os.link)(target, alias)
    res = CliRunner().invoke(cli, _command_line("validate", "--json", alias, inp, target, tmp_path))
    assert res.exit_code == EXIT_OUTPUT, res.output
    assert res.output.strip() == f"Error: {alias}: refusing to overwrite the input file {target} (the {WHAT[inp]})"
    assert target.read_bytes() == content and alias.read_bytes() == content


def test_a_map_named_through_a_link_protects_the_dbc_beside_the_real_map(tmp_path):
    """The map's relative DBC path is resolved in the real map's folder: that is the file protected."""
    real, elsewhere = tmp_path / "real", tmp_path / "elsewhere"
    real.mkdir()
    elsewhere.mkdir()
    (real / "m.toml").write_text('dbc = ["eps.dbc"]\n' + MAP_TEXT)
    (real / "eps.dbc").write_text('VERSION ""\n')
    (elsewhere / "m.toml").symlink_to(real / "m.toml")
    res = CliRunner().invoke(cli, ["validate", str(LOG), "--map", str(elsewhere / "m.toml"),
                                   "--json", str(real / "eps.dbc")])  # fmt: skip
    assert res.exit_code == EXIT_OUTPUT, res.output
    assert "(the DBC file)" in res.output and (real / "eps.dbc").read_text() == 'VERSION ""\n'


def test_the_library_functions_refuse_too(tmp_path):
    """The API faces run the same check: an output over the map or the parameter file is refused before work."""
    from epslog.api import estimate_file, identify_files, simulate_file, tune_files, validate_file
    from epslog.io.options import ReadOptions
    from epslog.references.settings import BoundsSettings

    m = tmp_path / "m.toml"
    m.write_text(MAP_TEXT)
    p = tmp_path / "p.toml"
    p.write_bytes(PARAMS.read_bytes())
    read = ReadOptions(mapping=m)
    calls = [
        lambda: estimate_file(LOG, output=tmp_path / "m.csv", read=ReadOptions(mapping=tmp_path / "m.csv")),
        lambda: validate_file(LOG, read=read, json_path=m),
        lambda: tune_files([LOG], bounds=BoundsSettings(), read=read, params=p, output=p),
        lambda: identify_files([LOG], read=read, output=tmp_path / "out.toml", json_path=m),
        lambda: simulate_file(p.with_suffix(".csv"), params=p.with_suffix(".csv")),
    ]
    shutil.copy(m, tmp_path / "m.csv")
    shutil.copy(p, tmp_path / "p.csv")
    for call in calls:
        with pytest.raises(OutputError, match="refusing to overwrite the input file"):
            call()
    assert m.read_text() == MAP_TEXT and p.read_bytes() == PARAMS.read_bytes()
    assert not (tmp_path / "out.toml").exists()


def test_two_outputs_on_one_file_are_refused(tmp_path):
    with pytest.raises(OutputError, match="named as two outputs"):
        check_outputs([tmp_path / "a.json", tmp_path / "a.json"], [])
    check_outputs([tmp_path / "a.json", None, "-", tmp_path / "b.json"], [("log", None)])


def test_a_batch_report_written_through_the_api_spares_the_map_and_the_parameter_file(tmp_path):
    from epslog.api import run_batch
    from epslog.batch.reports import write_report
    from epslog.batch.settings import BatchSettings
    from epslog.io.options import ReadOptions

    m = tmp_path / "m.md"
    m.write_text(MAP_TEXT)
    p = tmp_path / "p.json"
    p.write_bytes(PARAMS.read_bytes())
    result = run_batch([tmp_path / "none.parquet"], params=p,
                       settings=BatchSettings(read=ReadOptions(mapping=m), jobs=1))  # fmt: skip
    for report in (m, p):
        with pytest.raises(OutputError, match="refusing to overwrite the input file"):
            write_report(report, result)
    assert m.read_text() == MAP_TEXT and p.read_bytes() == PARAMS.read_bytes()
