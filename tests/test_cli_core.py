"""`epslog estimate`, `epslog simulate` and `epslog params` through click's CliRunner."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.io import read_log
from epslog.observers import estimate

OUT_COLUMNS = ["time", "driver_torque_est", "shaft_velocity_est", "rack_force_est", "kappa5"]


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def read_out(path):
    if path.suffix == ".csv":
        import pyarrow.csv as pacsv

        return pacsv.read_csv(path)
    return pq.read_table(path)


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_estimate_writes_the_documented_schema(tmp_path, canonical_csv, params, suffix):
    out = tmp_path / f"est{suffix}"
    res = run("estimate", canonical_csv, "-o", out)
    assert res.exit_code == 0, res.output
    table = read_out(out)
    assert table.column_names == OUT_COLUMNS
    log = read_log(canonical_csv)
    assert table.num_rows == len(log)
    want = estimate(log, params, method="implicit")
    np.testing.assert_array_equal(table["time"].to_numpy(), log.time)
    np.testing.assert_array_equal(table["rack_force_est"].to_numpy(), want.rack_force)
    np.testing.assert_array_equal(table["kappa5"].to_numpy(), want.kappa5)


def test_estimate_method_and_params(tmp_path, canonical_csv, params):
    pfile = tmp_path / "p.toml"
    pfile.write_text("[observer]\nL1 = 80\n")
    out = tmp_path / "e.parquet"
    assert run("estimate", canonical_csv, "-o", out, "--method", "euler", "--params", pfile).exit_code == 0
    from epslog.params import with_observer

    want = estimate(read_log(canonical_csv), with_observer(params, L1=80.0), method="euler")
    np.testing.assert_array_equal(pq.read_table(out)["driver_torque_est"].to_numpy(), want.driver_torque)
    meta = pq.read_schema(out).metadata
    assert meta[b"epslog.method"] == b"euler" and b"L1 = 80.0" in meta[b"epslog.params"]


def test_simulate_then_estimate_round_trip(tmp_path):
    log_path = tmp_path / "sim.parquet"
    res = run("simulate", "--scenario", "lane_change", "--seed", "4", "--duration", "2", "-o", log_path)
    assert res.exit_code == 0, res.output
    table = pq.read_table(log_path)
    for name in ("time", "wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force",
                 "motor_velocity", "steering_angle", "driver_torque", "shaft_velocity"):  # fmt: skip
        assert name in table.column_names
    assert table.num_rows == 2001
    again = tmp_path / "sim2.parquet"
    run("simulate", "--scenario", "lane_change", "--seed", "4", "--duration", "2", "-o", again)
    assert pq.read_table(again).equals(table)
    assert run("estimate", log_path, "-o", tmp_path / "e.csv").exit_code == 0


def test_params_prints_a_loadable_file(tmp_path):
    res = run("params")
    assert res.exit_code == 0
    path = tmp_path / "p.toml"
    path.write_text(res.output)
    from epslog.params import default_params, load_params

    assert load_params(path).to_dict() == default_params().to_dict()


def files_in(folder):
    return sorted(p.name for p in folder.iterdir())


def csv_file(tmp_path, text, name="bad.csv"):
    path = tmp_path / name
    path.write_text(text)
    return path


GOOD_HEADER = "time,wheel_velocity,torsion_bar_torque,motor_torque\n"


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d / "missing.csv", "missing.csv: no such file"),
        (lambda d: csv_file(d, "a,b\n1,2\n", "log.xlsx"), "unknown log format '.xlsx'"),
        (lambda d: csv_file(d, "time,wheel_velocty,torsion_bar_torque,motor_torque\n0,1,2,3\n0.001,1,2,3\n"),
         "missing required channel 'wheel_velocity'; did you mean 'wheel_velocty'?"),
        (lambda d: csv_file(d, GOOD_HEADER), "no data rows below the header"),
        (lambda d: csv_file(d, ""), "empty file"),
        (lambda d: csv_file(d, GOOD_HEADER + "0,1,2,3\n0.001,1,x2,3\n"),
         "column 'torsion_bar_torque', row 2 (line 3): 'x2' is not a number"),
        (lambda d: csv_file(d, GOOD_HEADER + "0,1,2,3\n0.001,,2,3\n"),
         "channel 'wheel_velocity', row 2 (line 3): missing value"),
        (lambda d: csv_file(d, GOOD_HEADER + "0,1,2,3\n0.002,1,2,3\n0.001,1,2,3\n"),
         "time goes backwards at row 3 (line 4)"),
        (lambda d: csv_file(d, GOOD_HEADER + "0,1,2,3\n0,1,2,3\n"), "duplicate timestamp at row 2"),
        (lambda d: csv_file(d, "PAR1 this is not parquet", "x.parquet"), "not a readable Parquet file"),
        (lambda d: csv_file(d, "garbage", "x.parquet"), "not a Parquet file"),
    ],
)
def test_bad_input_is_one_line_exit_3_nothing_written(tmp_path, make, message):
    src = make(tmp_path)
    before = files_in(tmp_path)
    res = run("estimate", src, "-o", tmp_path / "out.parquet")
    assert res.exit_code == 3, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.output
    assert message in lines[0]
    assert "Traceback" not in res.output
    assert files_in(tmp_path) == before


def test_never_overwrites_its_input(tmp_path, canonical_csv):
    before = canonical_csv.read_bytes()
    res = run("estimate", canonical_csv, "-o", canonical_csv)
    assert res.exit_code == 4
    assert "refusing to overwrite the input file" in res.output
    assert canonical_csv.read_bytes() == before


def test_output_errors(tmp_path, canonical_csv):
    res = run("estimate", canonical_csv, "-o", tmp_path / "no" / "such" / "dir.parquet")
    assert res.exit_code == 4 and "does not exist" in res.output
    res = run("estimate", canonical_csv, "-o", tmp_path / "out.xlsx")
    assert res.exit_code == 2 and "unknown output format '.xlsx'" in res.output  # a usage error, as for simulate
    assert files_in(tmp_path) == ["log.csv"]


def test_bad_params_and_usage(tmp_path, canonical_csv):
    pfile = tmp_path / "p.toml"
    pfile.write_text("[plant]\nk_s = 0\n")
    res = run("estimate", canonical_csv, "-o", tmp_path / "o.csv", "--params", pfile)
    assert res.exit_code == 3 and "'plant.k_s' must be positive" in res.output
    res = run("estimate", canonical_csv, "-o", tmp_path / "o.csv", "--method", "rk4")
    assert res.exit_code == 2
    res = run("estimate", canonical_csv)
    assert res.exit_code == 2 and "give -o/--output, --rrd or --spawn" in res.output


def test_failed_write_leaves_nothing(tmp_path, canonical_csv, monkeypatch):
    import pyarrow.parquet as pq

    calls = []
    real = pq.ParquetWriter.write_table

    def full_after_one_block(self, *args, **kwargs):  # the disk fills up after the first block
        calls.append(1)
        if len(calls) > 1:
            raise OSError(28, "No space left on device")
        return real(self, *args, **kwargs)

    monkeypatch.setattr("epslog.outputs.tables.ROW_GROUP_ROWS", 100)  # several blocks from a small log
    monkeypatch.setattr(pq.ParquetWriter, "write_table", full_after_one_block)
    res = run("estimate", canonical_csv, "-o", tmp_path / "o.parquet")
    assert res.exit_code == 4 and "No space left on device" in res.output
    assert len(calls) == 2
    assert files_in(tmp_path) == ["log.csv"]


def test_python_dash_m(tmp_path):
    res = subprocess.run([sys.executable, "-m", "epslog", "--help"], capture_output=True, text=True, check=False)
    assert res.returncode == 0 and "estimate" in res.stdout and "simulate" in res.stdout


def test_the_process_ends_with_the_commands_exit_code_and_all_its_output(tmp_path):
    """The console script skips the interpreter's finalization: codes and buffered output must survive it."""

    def epslog(*args):
        return subprocess.run([sys.executable, "-m", "epslog", *map(str, args)], capture_output=True, text=True,
                              check=False, cwd=tmp_path)  # fmt: skip

    res = epslog("estimate", "missing.csv", "-o", "out.csv")
    assert res.returncode == 3 and res.stderr == "Error: missing.csv: no such file\n" and res.stdout == ""
    res = epslog("estimate", "log.csv")
    assert res.returncode == 2 and "give -o/--output" in res.stderr
    res = epslog("params")  # a long stdout through a pipe: flushed in full
    assert res.returncode == 0 and res.stdout == CliRunner().invoke(cli, ["params"]).output
    res = epslog("simulate", "--duration", "0.2", "-o", "log.parquet")
    assert res.returncode == 0 and (tmp_path / "log.parquet").exists()
    res = epslog("estimate", "log.parquet", "-o", "est.csv")
    assert res.returncode == 0 and len((tmp_path / "est.csv").read_text().splitlines()) == 1 + 201


def test_simulate_to_an_unknown_format_is_a_usage_error(tmp_path):
    res = run("simulate", "--duration", "0.1", "-o", tmp_path / "log.xlsx")
    assert res.exit_code == 2 and "unknown output format '.xlsx'" in res.output
    assert list(tmp_path.iterdir()) == []
