"""An output into a missing or read-only folder is refused (exit 4) before any log is read; batch's reports all or none."""

from __future__ import annotations

import os

import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import EXIT_OUTPUT, OutputError
from epslog.files import atomic_paths, check_output_folder

as_root = pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """A good log and a file that is no log: reading it would print an ERROR line or exit 3."""
    from epslog.sim.files import simulate_file

    d = tmp_path_factory.mktemp("outs")
    good = simulate_file(d / "good.parquet", seed=3, duration=2.5).output
    bad = d / "bad.parquet"
    bad.write_bytes(b"not a parquet file")
    return good, bad


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


@pytest.fixture()
def read_only(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o555)
    yield folder
    folder.chmod(0o755)


def _commands(tmp, bad, where):
    """Each command with an output into ``where`` (and, for the first, a good report beside it)."""
    return {
        "batch --report .json": ["batch", bad, "--report", tmp / "ok.md", "--report", where / "r.json"],
        "batch --report .md": ["batch", bad, "--report", where / "r.md"],
        "batch --report .xml": ["batch", bad, "--report", where / "r.xml"],
        "batch --report .html": ["batch", bad, "--report", where / "r.html"],
        "validate --json": ["validate", bad, "--json", where / "v.json"],
        "validate --rrd": ["validate", bad, "--rrd", where / "v.rrd"],
        "estimate -o": ["estimate", bad, "-o", where / "e.parquet"],
        "estimate --rrd": ["estimate", bad, "--rrd", where / "e.rrd"],
        "tune -o": ["tune", bad, "--bounds", "-o", where / "t.toml"],
    }


COMMANDS = ["batch --report .json", "batch --report .md", "batch --report .xml", "batch --report .html",
            "validate --json", "validate --rrd", "estimate -o", "estimate --rrd", "tune -o"]


@pytest.mark.parametrize("name", COMMANDS)
def test_an_output_into_a_missing_folder_is_refused_before_the_log_is_read(logs, tmp_path, name):
    _, bad = logs
    args = _commands(tmp_path, bad, tmp_path / "missing")[name]
    r = run(*args)
    assert r.exit_code == EXIT_OUTPUT, r.output  # not 3 (the log is unreadable): it was never opened
    assert f"the folder {tmp_path / 'missing'} does not exist" in r.output
    assert "ERROR" not in r.output  # batch read no log
    assert sorted(p.name for p in tmp_path.iterdir()) == []  # nor wrote the other report


@pytest.mark.parametrize("name", COMMANDS)
def test_an_output_whose_folder_is_a_file_is_refused(logs, tmp_path, name):
    _, bad = logs
    (tmp_path / "file").write_text("x")
    r = run(*_commands(tmp_path, bad, tmp_path / "file")[name])
    assert r.exit_code == EXIT_OUTPUT, r.output
    assert "is not a folder" in r.output


@as_root
@pytest.mark.parametrize("name", COMMANDS)
def test_an_output_into_a_read_only_folder_is_refused_before_the_log_is_read(logs, tmp_path, read_only, name):
    _, bad = logs
    r = run(*_commands(tmp_path, bad, read_only)[name])
    assert r.exit_code == EXIT_OUTPUT, r.output
    assert f"cannot write in {read_only}: permission denied" in r.output
    assert "ERROR" not in r.output
    assert list(read_only.iterdir()) == []


def test_a_good_batch_still_writes_every_report(logs, tmp_path):
    good, _ = logs
    r = run("batch", good, *(a for s in ("json", "md", "xml", "html") for a in ("--report", tmp_path / f"r.{s}")))
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["r.html", "r.json", "r.md", "r.xml"]


def test_standard_output_is_not_a_folder_to_check(logs):
    good, _ = logs
    r = run("validate", good, "--json", "-")
    assert r.exit_code == 0, r.output


def test_outputs_written_together_are_all_or_none(tmp_path):
    a, b = tmp_path / "a.txt", tmp_path / "b.txt"
    a.write_text("previous")
    with pytest.raises(RuntimeError), atomic_paths([a, b]) as (ta, tb):
        ta.write_text("new a")
        tb.write_text("new b")
        raise RuntimeError("the second render failed")
    assert a.read_text() == "previous" and not b.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt"]  # no temporary file left
    with atomic_paths([a, b]) as (ta, tb):
        ta.write_text("new a")
        tb.write_text("new b")
    assert (a.read_text(), b.read_text()) == ("new a", "new b")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.txt", "b.txt"]


def test_check_output_folder_refuses_a_folder_as_the_output(tmp_path):
    with pytest.raises(OutputError, match="is a folder"):
        check_output_folder(tmp_path)
    check_output_folder(tmp_path / "x.json")  # passes
