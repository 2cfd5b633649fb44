"""``epslog batch``: finding logs, parallel runs, bad logs beside good ones, exit codes, baseline."""

from __future__ import annotations

import json
import sys

import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from epslog.batch.baseline import compare_with_baseline, load_baseline
from epslog.batch.logs import collect_logs
from epslog.batch.run import run_batch
from epslog.batch.settings import BatchSettings
from epslog.cli import cli
from epslog.errors import InputFileError, OptionError
from epslog.validation.gates import parse_gate


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    from epslog.sim.files import simulate_file

    d = tmp_path_factory.mktemp("batch")
    (d / "sub").mkdir()
    simulate_file(d / "a.parquet", scenario="paper", seed=1, duration=3.0)
    simulate_file(d / "sub" / "b.parquet", scenario="lane_change", seed=2, duration=3.0)
    simulate_file(d / "c.csv", scenario="parking", seed=3, duration=2.0)
    (d / "bad.csv").write_text("time,wheel_velocity\n0.0,1.0\n0.001,1.0\n0.002,1.0\n")  # channels missing
    (d / "notes.md").write_text("not a log\n")
    (d / ".hidden.parquet").write_bytes(b"junk")
    return d


def test_collect_logs(logs):
    found, errors = collect_logs([logs, logs / "a.parquet", str(logs / "sub" / "*.parquet"), logs / "nope.parquet",
                                  str(logs / "*.mf9")])
    names = [p.rsplit("/", 1)[-1] for p in found]
    assert names == ["a.parquet", "bad.csv", "c.csv", "b.parquet"]  # folder sorted, recursive, each once
    assert [e.error for e in errors] == [f"{logs / 'nope.parquet'}: no such file or folder",
                                         f"{logs / '*.mf9'}: no file matches this pattern"]
    assert all(e.status == "error" and e.exit_code == 3 for e in errors)
    empty = logs / "sub" / "empty"
    empty.mkdir(exist_ok=True)
    _, errors = collect_logs([empty])
    assert "no log files in this folder" in errors[0].error


def test_one_bad_log_does_not_stop_the_batch(logs):
    gates = [parse_gate("rack_force.nrmse > 0.5"), parse_gate("driver_torque.rmse > 0.001")]
    serial = run_batch([logs], settings=BatchSettings(jobs=1, gates=gates))
    parallel = run_batch([logs], settings=BatchSettings(jobs=2, gates=gates))
    assert parallel.jobs == 2 and serial.jobs == 1
    for res in (serial, parallel):
        by_name = {o.path.rsplit("/", 1)[-1]: o for o in res.outcomes}
        assert by_name["bad.csv"].status == "error"
        assert "missing required channel 'torsion_bar_torque'" in by_name["bad.csv"].error
        for name in ("a.parquet", "b.parquet", "c.csv"):
            o = by_name[name]
            assert o.status == "failed" and o.exit_code == 1  # the second gate fails everywhere
            assert [g.failed for g in o.gates] == [False, True]
        assert res.exit_code == 3  # worst log: the error
        assert res.counts() == {"passed": 0, "failed": 3, "error": 1}
    # The same numbers whether run in this process or in workers, in the same order.
    assert [o.path for o in serial.outcomes] == [o.path for o in parallel.outcomes]
    for a, b in zip(serial.outcomes, parallel.outcomes):
        if a.result is not None:
            assert a.result.to_dict()["quantities"] == b.result.to_dict()["quantities"]


def test_exit_code_is_that_of_the_worst_log(logs):
    good = [logs / "a.parquet", logs / "c.csv"]
    assert run_batch(good, settings=BatchSettings(jobs=1)).exit_code == 0
    assert run_batch(good, settings=BatchSettings(jobs=1, gates=[parse_gate("rack_force.rmse > 0")])).exit_code == 1
    gate = [parse_gate("rack_force.rmse > 0")]
    assert run_batch([*good, logs / "bad.csv"], settings=BatchSettings(jobs=1, gates=gate)).exit_code == 3


def test_baseline_comparison(logs, tmp_path):
    first = run_batch([logs / "a.parquet", logs / "c.csv"], settings=BatchSettings(jobs=1))
    report = tmp_path / "old.json"
    report.write_text(json.dumps(first.to_dict(), allow_nan=False))
    same = run_batch([logs / "a.parquet", logs / "c.csv"], settings=BatchSettings(jobs=1, baseline=report))
    assert same.baseline.regressions == [] and same.baseline.compared > 0
    assert same.exit_code == 0
    # Make the baseline better than now: rack_force.rmse by 10 % (flagged at 5 %), mae by 2 % (not flagged).
    data = json.loads(report.read_text())
    q = data["logs"][0]["result"]["quantities"]["rack_force"]
    q["rmse"] /= 1.10
    q["mae"] /= 1.02
    data["logs"][0]["result"]["quantities"]["driver_torque"]["in_band"] = 2.0  # not compared by default
    data["logs"][0]["result"]["quantities"]["driver_torque"]["convergence_s"] = -1.0  # nor this
    report.write_text(json.dumps(data))
    worse = run_batch([logs / "a.parquet", logs / "c.csv"], settings=BatchSettings(jobs=1, baseline=report))
    keys = sorted(r.key for r in worse.baseline.regressions)
    assert keys == ["rack_force.rmse"]
    reg = next(r for r in worse.baseline.regressions if r.key == "rack_force.rmse")
    assert reg.new == pytest.approx(reg.old * 1.10)
    assert worse.exit_code == 1
    # A looser tolerance lets the 10 % pass.
    loose_settings = BatchSettings(jobs=1, baseline=report, regression_tol=0.2, compare=("rmse",))
    loose = run_batch([logs / "a.parquet"], settings=loose_settings)
    assert loose.baseline.regressions == []


def test_baseline_flags_a_log_that_now_fails_and_notes_new_ones(logs, tmp_path):
    ok = run_batch([logs / "a.parquet"], settings=BatchSettings(jobs=1))
    old = {o.path: {"status": o.status, "result": o.result.to_dict()} for o in ok.outcomes}
    old[str(logs / "bad.csv")] = old.pop(str(logs / "a.parquet"))
    now = run_batch([logs / "bad.csv", logs / "c.csv"], settings=BatchSettings(jobs=1))
    cmp = compare_with_baseline(now.outcomes, old, baseline="old.json")
    assert [r.key for r in cmp.regressions] == ["status"]
    assert any("c.csv: not in the baseline" in n for n in cmp.notes)


def test_baseline_from_validate_json_and_bad_baselines(logs, tmp_path):
    v = tmp_path / "v.json"
    r = CliRunner().invoke(cli, ["validate", str(logs / "a.parquet"), "--json", str(v)])
    assert r.exit_code == 0, r.output
    assert list(load_baseline(v)) == [str(logs / "a.parquet")]
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputFileError, match="not valid JSON"):
        load_baseline(tmp_path / "bad.json")
    (tmp_path / "other.json").write_text('{"x": 1}')
    with pytest.raises(InputFileError, match="not an epslog report"):
        load_baseline(tmp_path / "other.json")
    with pytest.raises(InputFileError, match="no such file"):
        run_batch([logs / "a.parquet"], settings=BatchSettings(baseline=tmp_path / "none.json"))
    with pytest.raises(OptionError, match="unknown metric"):
        run_batch([logs / "a.parquet"], settings=BatchSettings(compare=("rsme",)))


def test_cli_batch(logs, tmp_path, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    out = tmp_path / "r.json"
    r = CliRunner().invoke(cli, ["batch", str(logs), "--report", str(out), "--jobs", "1",
                                 "--fail-if", "rack_force.nrmse > 0.5"])
    assert r.exit_code == 3, r.output
    assert "validating" not in r.stderr  # not a terminal: no progress bar
    assert f"ERROR {logs / 'bad.csv'}: missing required channel" in r.stdout
    assert "4 logs: 3 passed, 0 failed a gate, 1 error; exit code 3" in r.stdout
    data = json.loads(out.read_text())
    assert data["exit_code"] == 3 and len(data["logs"]) == 4
    # Baseline against itself: no regression; only the bad log decides the exit code.
    r = CliRunner().invoke(cli, ["batch", str(logs / "a.parquet"), "--report", str(tmp_path / "s.md"),
                                 "--baseline", str(out), "-j", "1"])
    assert r.exit_code == 0, r.output
    assert "0 regressions" in r.stdout


@pytest.mark.parametrize(
    "args, message",
    [
        (["--report", "r.pdf"], "unknown report format '.pdf'"),
        (["--report", "r.json", "--jobs", "0"], "Invalid value for '-j' / '--jobs'"),
        (["--report", "r.json", "--fail-if", "force > 1"], "Invalid value for '--fail-if'"),
        (["--report", "r.json", "--compare", "rsme"], "unknown metric 'rsme'"),
    ],
)
def test_cli_batch_usage_errors(logs, tmp_path, args, message):
    args = [a if not a.startswith("r.") else str(tmp_path / a) for a in args]
    r = CliRunner().invoke(cli, ["batch", str(logs / "a.parquet"), *args])
    assert r.exit_code == 2
    assert message in r.stderr
    assert not list(tmp_path.iterdir())


def test_a_batch_without_a_report_prints_its_lines_and_exits_with_the_worst_code(logs, tmp_path):
    """In CI the exit code may be all one wants: no --report, nothing written."""
    r = CliRunner().invoke(cli, ["batch", str(logs / "a.parquet"), "-j", "1", "--fail-if", "rack_force.rmse > 1e-9"],
                           catch_exceptions=False)  # fmt: skip
    assert r.exit_code == 1, r.output
    assert r.stdout.splitlines()[0] == f"FAIL  {logs / 'a.parquet'}" and "1 failed a gate" in r.stdout
    assert "wrote" not in r.output and not list(tmp_path.iterdir())


def test_warnings_of_a_log_are_kept_with_it(tmp_path):
    import shutil

    # the reader's warning on this log (its motor velocity against r_m), raised in the worker, named once
    log = tmp_path / "drive.parquet"
    shutil.copy(SAMPLE_LOGS / "vehicle_b" / "drive.parquet", log)
    res = run_batch([log], settings=BatchSettings(jobs=1))
    (warning,) = res.outcomes[0].warnings
    assert warning.startswith(f"{log}: motor_velocity") and warning.count(str(log)) == 1
    assert res.to_dict()["logs"][0]["warnings"] == res.outcomes[0].warnings


def test_workers_run_one_thread_each_for_blas_and_arrow():
    """N workers from the fork server on N cores: each with one OpenBLAS and one Arrow thread, not one per core each."""
    import os
    from concurrent.futures import ProcessPoolExecutor

    import pyarrow as pa

    from epslog.batch.run import _warm_worker
    from epslog.batch.workers import PRELOAD, start_server
    from epslog.runtime.workers import WORKER_ENV, _server_context

    before = dict(os.environ)
    start_server()
    assert dict(os.environ) == before  # the caller's environment is left as it was
    with ProcessPoolExecutor(max_workers=1, mp_context=_server_context(PRELOAD), initializer=_warm_worker,
                             initargs=("implicit",)) as pool:  # fmt: skip
        env = {k: pool.submit(os.getenv, k).result() for k in WORKER_ENV}
        arrow_threads = pool.submit(pa.cpu_count).result()
    assert env == WORKER_ENV and arrow_threads == 1


_FORKED = """
import json, os, sys, threading
from epslog.runtime.workers import QUIET_ENV
os.environ.update(QUIET_ENV)  # as the command line does, before numpy and pyarrow load
from epslog.runtime import workers
from epslog.batch import run_batch
from epslog.batch.settings import BatchSettings
from epslog.batch.workers import PRELOAD
if sys.argv[1] == "threaded":  # a caller with a thread of its own: fork is not safe there
    threading.Thread(target=threading.Event().wait, daemon=True).start()
method = workers.pool_context(PRELOAD).get_start_method()
outcomes = run_batch(sys.argv[2:], settings=BatchSettings(jobs=2)).outcomes
print(json.dumps({"method": method, "threads": workers.thread_count(),
                  "results": [o.result.to_dict()["quantities"] for o in outcomes]}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="fork, and /proc/self/task")
def test_workers_fork_from_a_single_threaded_caller_and_give_the_same_results(logs):
    """The command line's process runs one thread: its workers are forked from it, loaded; else a fork server."""
    import json
    import subprocess

    paths = [str(logs / "a.parquet"), str(logs / "sub" / "b.parquet")]
    serial = [o.result.to_dict()["quantities"] for o in run_batch(paths, settings=BatchSettings(jobs=1)).outcomes]
    for mode, expected in (("plain", "fork"), ("threaded", "forkserver")):
        out = subprocess.run([sys.executable, "-c", _FORKED, mode, *paths], capture_output=True, text=True,
                             check=True)  # fmt: skip
        got = json.loads(out.stdout)
        assert got["method"] == expected, (mode, out.stderr)
        assert got["results"] == serial
        assert "DeprecationWarning" not in out.stderr


_FAULTS = """
import resource, sys
import numpy as np
from epslog.runtime.memory import retain_freed_memory
took = retain_freed_memory() if sys.argv[1] == "retain" else None
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(40):  # a log's arrays, freed and allocated again for the next log
    a = np.ones(1_250_000)
    b = a * 2.0
    del a, b
print(took, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's allocator; page faults from getrusage")
def test_freed_memory_is_reused_not_faulted_in_again():
    """Log after log in one worker: the arrays of the next log reuse the memory of the last, page faults once."""
    import subprocess

    def faults(mode: str) -> tuple[str, int]:
        out = subprocess.run([sys.executable, "-c", _FAULTS, mode], capture_output=True, text=True, check=True)
        took, count = out.stdout.split()
        return took, int(count)

    took, kept = faults("retain")
    if took != "True":
        pytest.skip("not glibc: no mallopt")
    _, default = faults("default")
    pages = 2 * 1_250_000 * 8 // 4096  # two 10 MB arrays (fewer faults where they get huge pages)
    assert kept < pages  # the first round only
    assert default > 5 * kept  # round after round, memory given back and faulted in again


def test_a_batch_keeps_no_whole_log_arrays(tmp_path):
    """Thousands of logs: each outcome holds its metrics and short traces, not every sample of its log."""
    import pickle

    from epslog.batch.run import run_batch
    from epslog.sim.files import simulate_file

    log = simulate_file(tmp_path / "a.parquet", duration=6.0, seed=2).output
    (outcome,) = run_batch([log], settings=BatchSettings(jobs=1)).outcomes
    r = outcome.result
    assert r.estimates is None and r.reference_set is None
    assert all(t.time.size <= 1100 for t in r.traces.values()) and r.samples == 6001
    assert len(pickle.dumps(outcome)) < 200_000  # what a worker sends back: 6001 samples would be ~50 kB a channel


def test_a_bag_directory_is_one_log_not_a_folder_of_storage_files(tmp_path):
    import shutil

    from epslog.io import ReadOptions

    formats = SAMPLE_LOGS / "formats"
    for bag in ("ros2_sqlite3", "ros2_mcap"):
        shutil.copytree(formats / bag, tmp_path / "runs" / bag)
    shutil.copy(formats / "ros1.bag", tmp_path / "runs" / "ros1.bag")
    found, errors = collect_logs([tmp_path / "runs"])
    assert [p.rsplit("/", 1)[-1] for p in found] == ["ros1.bag", "ros2_mcap", "ros2_sqlite3"] and not errors
    found, _ = collect_logs([str(tmp_path / "runs" / "ros2_*")])
    assert len(found) == 2
    res = run_batch([tmp_path / "runs"], settings=BatchSettings(jobs=1, read=ReadOptions(mapping=formats / "mcap.toml")))
    assert res.counts() == {"passed": 3, "failed": 0, "error": 0}, [o.error for o in res.outcomes]


def test_baseline_messages_say_what_is_compared_and_are_grouped_by_log_and_quantity(logs, tmp_path):
    now = run_batch([logs / "a.parquet", logs / "c.csv"], settings=BatchSettings(jobs=1))
    data = now.to_dict()
    a = data["logs"][0]["result"]["quantities"]
    r2, rmse, mae = (now.outcomes[0].result.quantities["rack_force"].value(k) for k in ("r2", "rmse", "mae"))
    a["rack_force"]["r2"] = 1 - (1 - r2) / 1.16  # 1 - r2 grows 16 % from the baseline to now
    a["rack_force"]["rmse"] = rmse / 1.5
    a["rack_force"]["mae"] = mae / 1.5
    a["driver_torque"]["rmse"] /= 2
    (tmp_path / "old.json").write_text(json.dumps(data))
    cmp = compare_with_baseline(now.outcomes, load_baseline(tmp_path / "old.json"), baseline="old.json")
    assert sorted(r.key for r in cmp.regressions) == ["driver_torque.rmse", "rack_force.mae", "rack_force.r2",
                                                      "rack_force.rmse"]  # fmt: skip
    reg = next(r for r in cmp.regressions if r.key == "rack_force.r2")
    assert reg.change.startswith("1 - r2 grew 16 % (") and f"r2 {a['rack_force']['r2']:.6g} -> {r2:.6g}" in reg.change
    assert reg.message.endswith(", tolerance 5 %")
    path = str(logs / "a.parquet")
    assert [(log, q, len(regs)) for log, q, regs in cmp.grouped()] == [(path, "rack_force", 3),
                                                                        (path, "driver_torque", 1)]  # fmt: skip
    lines = cmp.lines(detail=True)
    assert len(lines) == 2  # one line per log and quantity, not one per metric
    assert lines[0].startswith(f"{path}: rack_force: rmse grew 50 % (")
    assert "; mae grew 50 % (" in lines[0] and "; 1 - r2 grew 16 % (" in lines[0]
    assert lines[0].endswith("(tolerance 5 %)")
    assert lines[1].startswith(f"{path}: driver_torque: rmse grew 100 % (")
    assert cmp.lines(str(logs / "c.csv")) == []
    short = cmp.lines()  # the metrics that grew by one share named together, largest growth first
    assert short == [f"{path}: rack_force: rmse, mae +50 %; r2 +16 % (tolerance 5 %)",
                     f"{path}: driver_torque: rmse +100 % (tolerance 5 %)"]  # fmt: skip
    lines = short
    res = CliRunner().invoke(cli, ["batch", str(logs / "a.parquet"), str(logs / "c.csv"), "--jobs", "1", "--report",
                                   str(tmp_path / "new.json"), "--baseline", str(tmp_path / "old.json")])  # fmt: skip
    assert res.exit_code == 1
    assert [line for line in res.output.splitlines() if line.startswith("REGRESSION")] == [f"REGRESSION {x}"
                                                                                            for x in lines]  # fmt: skip


def test_default_comparison_leaves_out_the_threshold_metrics_and_help_lists_it():
    from epslog.batch.settings import DEFAULT_COMPARE

    assert "convergence_s" not in DEFAULT_COMPARE and "in_band" not in DEFAULT_COMPARE
    text = " ".join(CliRunner().invoke(cli, ["batch", "--help"]).output.split())
    assert f"[default: {' '.join(DEFAULT_COMPARE)};" in text
