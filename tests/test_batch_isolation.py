"""A reader that aborts the process, hangs in compiled code or overruns its time limit costs one log, not the batch.

The batch tests run ``epslog batch`` in a process of its own whose
``validate_file`` is replaced, for logs named so, by what a corrupt file
makes a compiled reader do: abort the process (``os.abort``, as rerun's MCAP
engine does on an allocation of 7e18 bytes), wait for ever in C with the GIL
held (:data:`NATIVE_HANG`, as the same engine does on another corruption),
or be killed (as by the kernel when out of memory).  The workers are forked
from that process, so that they inherit the replacement; the command line's
environment keeps it single-threaded, so that it can fork them.
"""

from __future__ import annotations

import json
import operator
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import SAMPLE_LOGS

from epslog.batch.settings import LOG_TIMEOUT_FLOOR, LOG_TIMEOUT_PER_MB, BatchSettings
from epslog.cli import cli
from epslog.errors import OptionError
from epslog.runtime.interrupts import native_call
from epslog.runtime.workers import WorkerLost, describe_end, started_pool

#: Waits for ever inside a C function, holding the GIL: Python runs no signal handler and no other thread.
NATIVE_HANG = '''
import ctypes


def native_hang(*args, **kwargs):
    api = ctypes.pythonapi  # a PyDLL: the GIL stays held during the call
    api.PyThread_allocate_lock.restype = ctypes.c_void_p
    api.PyThread_acquire_lock.argtypes = (ctypes.c_void_p, ctypes.c_int)
    lock = api.PyThread_allocate_lock()
    api.PyThread_acquire_lock(lock, 1)
    print("in the native call", file=sys.stderr, flush=True)
    api.PyThread_acquire_lock(lock, 1)  # taken: waits, and retries when a signal interrupts the wait
'''

#: The command line's environment before it loads numpy (epslog.cli.main sets it; this script loads it first).
QUIET = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
         "JE_ARROW_MALLOC_CONF": "background_thread:false", "ARROW_DEFAULT_MEMORY_POOL": "system"}  # fmt: skip

BATCH_SCRIPT = "import os, sys\n" + NATIVE_HANG + '''
import epslog.validation.validate as V
from epslog.batch import workers
from epslog.runtime.workers import can_fork

original = V.validate_file


def validate_file(path, **kw):
    name = os.path.basename(str(path))
    if name.startswith("abort"):
        os.abort()
    if name.startswith("hang"):
        native_hang()
    if name.startswith("killed"):
        os.kill(os.getpid(), 9)
    return original(path, **kw)


V.validate_file = validate_file
for name in workers.PRELOAD[:-1]:  # what the pool imports before it forks: still one thread
    __import__(name)
if not can_fork():
    sys.exit("the workers could not be forked from here: they would not see the replaced reader")
from epslog.cli import main

sys.argv = ["epslog", *sys.argv[1:]]
main()
'''


@pytest.fixture(scope="module")
def logs(tmp_path_factory):
    """Three good logs and, copies of the first, one that aborts, one that hangs, one that is killed."""
    from epslog.sim.files import simulate_file

    d = tmp_path_factory.mktemp("isolation")
    for i, scenario in enumerate(("paper", "lane_change", "parking")):
        simulate_file(d / f"good{i}.parquet", scenario=scenario, seed=i, duration=2.0)
    for bad in ("abort", "hang", "killed"):
        shutil.copy(d / "good0.parquet", d / f"{bad}.parquet")
    return d


def _run(script: str, args: list[str], cwd: Path, timeout: float = 120) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", script, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout, env={**os.environ, **QUIET})  # fmt: skip


@pytest.mark.slow
@pytest.mark.parametrize("jobs", [1, 2])
def test_a_log_whose_reader_aborts_hangs_or_is_killed_is_that_logs_error(logs, tmp_path, jobs):
    report = tmp_path / "r.json"
    t0 = time.monotonic()
    r = _run(BATCH_SCRIPT, ["batch", str(logs), "--jobs", str(jobs), "--log-timeout", "5", "--report", str(report)],
             tmp_path)  # fmt: skip
    assert time.monotonic() - t0 < 60
    assert r.returncode == 3, r.stderr
    assert "Traceback" not in r.stderr
    data = json.loads(report.read_text())
    by_name = {Path(o["log"]).name: o for o in data["logs"]}
    assert list(by_name) == ["abort.parquet", "good0.parquet", "good1.parquet", "good2.parquet", "hang.parquet",
                             "killed.parquet"]  # the order of the logs found  # fmt: skip
    for i in range(3):
        assert by_name[f"good{i}.parquet"]["status"] == "passed"
        assert by_name[f"good{i}.parquet"]["result"] is not None
    errors = {name: o["error"] for name, o in by_name.items() if o["status"] == "error"}
    assert set(errors) == {"abort.parquet", "hang.parquet", "killed.parquet"}
    assert all(by_name[n]["exit_code"] == 3 for n in errors)
    assert errors["abort.parquet"] == f"{logs / 'abort.parquet'}: the reader aborted the process (SIGABRT), as a " \
                                      "compiled reader does on a corrupt file"  # fmt: skip
    assert errors["hang.parquet"] == f"{logs / 'hang.parquet'}: took longer than 5 s (--log-timeout); its worker was " \
                                     "stopped"  # fmt: skip
    assert errors["killed.parquet"] == f"{logs / 'killed.parquet'}: the worker process validating it was killed by " \
                                       "SIGKILL (out of memory?)"  # fmt: skip
    assert by_name["hang.parquet"]["seconds"] >= 5.0
    lines = r.stdout.splitlines()
    assert sum(line.startswith("pass ") for line in lines) == 3 and sum(line.startswith("ERROR ") for line in lines) == 3
    assert lines[-1] == "6 logs: 3 passed, 0 failed a gate, 3 errors; exit code 3"


def test_the_pool_replaces_a_worker_that_dies_or_overruns_and_loses_only_its_task():
    tasks = [(abs, -1), (os.abort,), (abs, -2), (os._exit, 7), (time.sleep, 30), (abs, -3), (int, "x"), (abs, -4)]
    limits = [None, None, None, None, 1.0, None, None, None]
    with started_pool(2, initializer=int) as pool:
        got = {i: (ok, value) for i, ok, value in pool.run(operator.call, tasks, limits=limits)}
        assert sorted(got) == list(range(len(tasks)))
        assert [got[i] for i in (0, 2, 5, 7)] == [(True, 1), (True, 2), (True, 3), (True, 4)]
        aborted, exited, overran, raised = got[1][1], got[3][1], got[4][1], got[6][1]
        assert isinstance(aborted, WorkerLost) and aborted.how == "was aborted (SIGABRT)"
        assert aborted.signum == signal.SIGABRT and aborted.limit is None
        assert isinstance(exited, WorkerLost) and exited.how == "exited with code 7" and exited.signum is None
        assert isinstance(overran, WorkerLost) and overran.how == "took longer than 1 s" and overran.limit == 1.0
        assert 1.0 <= overran.seconds < 10
        assert isinstance(raised, ValueError) and not got[6][0]  # a task's own exception comes back as it is
        assert list(pool.map(abs, [-5, -6, -7])) == [5, 6, 7]  # in order, on the workers that replaced the dead
        with pytest.raises(WorkerLost, match="aborted"):
            list(pool.map(operator.call, [os.abort]))
        processes = [w.process for w in pool._workers]
    assert processes and all(not p.is_alive() for p in processes)  # reaped on leaving the block


def test_how_a_worker_ended():
    assert describe_end(-signal.SIGKILL) == ("was killed by SIGKILL (out of memory?)", signal.SIGKILL)
    assert describe_end(-signal.SIGSEGV) == ("crashed (SIGSEGV)", signal.SIGSEGV)
    assert describe_end(-signal.SIGTERM) == ("was killed by SIGTERM", signal.SIGTERM)
    assert describe_end(1) == ("exited with code 1", None)


def test_the_message_of_a_log_over_the_limit_derived_from_its_size():
    from epslog.batch.run import _lost_message

    lost = WorkerLost("took longer than 62.25 s", seconds=62.3, limit=62.25)
    assert _lost_message("b.mcap", lost, BatchSettings()) == (
        "b.mcap: took longer than 62.25 s (the limit of a log of its size: 60 s and 10 s per MB, --log-timeout); "
        "its worker was stopped")


def test_the_time_limit_of_a_log(tmp_path):
    log = tmp_path / "log.csv"
    log.write_bytes(b"x" * 2_000_000)
    assert BatchSettings().limit_for(log) == pytest.approx(LOG_TIMEOUT_FLOOR + 2 * LOG_TIMEOUT_PER_MB)
    assert BatchSettings().limit_for(tmp_path / "missing.csv") == LOG_TIMEOUT_FLOOR
    assert BatchSettings(log_timeout=7).limit_for(log) == 7.0
    assert BatchSettings(log_timeout=0).limit_for(log) is None
    for bad in (-1, float("nan"), "10", True):
        with pytest.raises(OptionError, match="log timeout"):
            BatchSettings(log_timeout=bad)


@pytest.mark.parametrize("value", ["-1", "abc", "nan", ""])
def test_a_bad_log_timeout_is_a_usage_error(tmp_path, value):
    log = tmp_path / "a.csv"
    log.write_text("time\n")
    r = CliRunner().invoke(cli, ["batch", str(log), "--report", str(tmp_path / "r.json"), "--log-timeout", value])
    assert r.exit_code == 2 and "Invalid value for '--log-timeout'" in r.output
    assert not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("value", ["none", "0"])
def test_no_time_limit(tmp_path, value):
    from epslog.sim.files import simulate_file

    simulate_file(tmp_path / "a.parquet", scenario="paper", seed=1, duration=2.0)
    r = CliRunner().invoke(cli, ["batch", str(tmp_path / "a.parquet"), "--report", str(tmp_path / "r.json"),
                                 "--log-timeout", value, "--jobs", "1"])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert json.loads((tmp_path / "r.json").read_text())["counts"] == {"passed": 1, "failed": 0, "error": 0}


def test_native_call_gives_the_signals_their_default_action_and_leaves_ignored_ones_ignored():
    def handler(signum, frame):
        raise AssertionError("not to be called")

    previous = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        signal.signal(signal.SIGINT, signal.SIG_IGN)
        signal.signal(signal.SIGTERM, handler)
        with native_call():
            assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN
            assert signal.getsignal(signal.SIGTERM) == signal.SIG_DFL
        assert signal.getsignal(signal.SIGINT) == signal.SIG_IGN and signal.getsignal(signal.SIGTERM) is handler
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


SPIN_SCRIPT = "import sys\n" + NATIVE_HANG + '''
from epslog.io.mcap import engine_rerun

engine_rerun._scan = native_hang  # as the reader's threads spin on a corrupt file, the main thread waiting on them
from epslog.cli import main

sys.argv = ["epslog", *sys.argv[1:]]
main()
'''


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_ends_a_command_while_the_mcap_reader_hangs_in_compiled_code(tmp_path, sig):
    formats = SAMPLE_LOGS / "formats"
    out = tmp_path / "out"
    out.mkdir()
    args = ["validate", str(formats / "json.mcap"), "--map", str(formats / "mcap.toml"), "--json", str(out / "v.json")]
    proc = subprocess.Popen([sys.executable, "-c", SPIN_SCRIPT, *args], cwd=tmp_path, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True, env={**os.environ, **QUIET})
    try:
        line = proc.stderr.readline()
        assert line == "in the native call\n", line + proc.stderr.read()
        time.sleep(0.2)
        assert proc.poll() is None
        t0 = time.monotonic()
        os.kill(proc.pid, sig)
        proc.wait(timeout=10)
        seconds = time.monotonic() - t0
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
    assert proc.returncode == -sig  # killed by the signal: what a shell reports as 128 + the signal, 143 or 130
    assert seconds < 2.0
    assert list(out.iterdir()) == []  # no output, no temporary file: the log is read before any output is made


def answer_then_abort(value):
    """Return ``value``, and abort the process a moment later, as a reader's leftover thread might."""
    import threading

    threading.Timer(0.1, os.abort).start()
    return value


def test_a_worker_that_dies_after_its_answer_costs_no_task():
    with started_pool(1, initializer=int) as pool:
        first = next(pool.run(answer_then_abort, [(1,)]))
        time.sleep(1.0)  # the worker is dead by now, idle
        assert pool._workers and not pool._workers[0].process.is_alive()
        assert first == (0, True, 1)
        assert list(pool.map(abs, [-2, -3])) == [2, 3]  # run by its replacement
