"""``batch FOLDER`` (and a glob) leaves out the files epslog itself wrote, told by their content, and says so."""

from __future__ import annotations

import json
import shutil

import pytest
from click.testing import CliRunner

from epslog.batch.logs import collect_logs, written_by_epslog
from epslog.cli import cli


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    """A log, its estimates (Parquet and CSV), and reports beside them, as a run leaves them."""
    from epslog.sim.files import simulate_file

    d = tmp_path_factory.mktemp("skips")
    log = simulate_file(d / "run.parquet", seed=3, duration=2.0).output
    for out in ("run_est.parquet", "run_est.csv"):
        assert run("estimate", log, "-o", d / out).exit_code == 0
    # the same estimate under names that look like logs: told by content, not by name
    shutil.copy(d / "run_est.parquet", d / "testbed_2024.parquet")
    shutil.copy(d / "run_est.csv", d / "testbed_2024.csv")
    assert run("batch", log, "--report", d / "r.json", "--report", d / "r.md", "--report", d / "r.xml").exit_code == 0
    assert run("validate", log, "--json", d / "v.json").exit_code == 0
    return d


def test_the_files_epslog_wrote_are_recognised_by_content(folder):
    kinds = {p.name: written_by_epslog(p) for p in folder.iterdir()}
    assert kinds == {"run.parquet": None, "run_est.parquet": "estimate", "run_est.csv": "estimate",
                     "testbed_2024.parquet": "estimate", "testbed_2024.csv": "estimate",
                     "r.json": None, "r.md": None, "r.xml": None, "v.json": None}  # fmt: skip
    # reports are no log suffix: a folder search never takes them in the first place
    skipped: list[str] = []
    found, errors = collect_logs([folder], skipped=skipped)
    assert [p.split("/")[-1] for p in found] == ["run.parquet"] and errors == []
    assert sorted(p.split("/")[-1] for p in skipped) == ["run_est.csv", "run_est.parquet", "testbed_2024.csv",
                                                          "testbed_2024.parquet"]  # fmt: skip


def test_batch_of_a_folder_skips_them_and_says_so_in_one_line(folder, tmp_path):
    r = run("batch", folder, "--report", tmp_path / "r.json")
    assert r.exit_code == 0, r.output
    lines = [ln for ln in r.output.splitlines() if ln.startswith("skipped")]
    assert len(lines) == 1 and lines[0].startswith("skipped 4 files written by epslog (estimates, not logs): ")
    assert "ERROR" not in r.output and "1 log: 1 passed" in r.output
    assert len(json.loads((tmp_path / "r.json").read_text())["skipped"]) == 4


def test_a_glob_skips_them_but_a_file_named_is_taken(folder, tmp_path):
    r = run("batch", str(folder / "*.parquet"), folder / "run_est.csv", "--report", tmp_path / "r.json")
    assert "skipped 2 files written by epslog" in r.output  # the two estimate Parquet files of the glob
    assert "ERROR" in r.output and "run_est.csv" in r.output  # named: read, and not a log
    assert r.exit_code == 3


def test_a_folder_of_nothing_but_estimates_is_an_error(folder, tmp_path):
    only = tmp_path / "only"
    only.mkdir()
    shutil.copy(folder / "run_est.parquet", only / "a.parquet")
    r = run("batch", only, "--report", tmp_path / "r.json")
    assert r.exit_code == 3
    assert "no log files in this folder, only 1 written by epslog (estimates)" in r.output


def test_a_simulated_log_and_a_damaged_file_are_not_skipped(folder, tmp_path):
    bad = tmp_path / "bad.parquet"
    bad.write_bytes(b"PAR1 damaged")
    assert written_by_epslog(bad) is None and written_by_epslog(folder / "run.parquet") is None
