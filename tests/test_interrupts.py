"""SIGINT and SIGTERM stop a command at once: one line, exit 130 or 143, no process left, reports all or none.

Each test runs ``python -m epslog`` as a process of its own session (so
that a signal to its group reaches it and its workers, as Ctrl-C in a
terminal does, and nothing else) and signals it at a moment read from what
it does: its handlers installed (``/proc/PID/status``), a number of its logs
finished (the lines it prints as each finishes), every log finished (it is
writing the reports then).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.skipif(not Path("/proc/self/status").exists(), reason="reads processes from /proc")

N_LOGS = 32
REPORTS = ("r.json", "r.md", "r.xml", "r.html")


@pytest.fixture(scope="module")
def log_folder(tmp_path_factory):
    """``N_LOGS`` copies of a 20 s simulated log."""
    from epslog.sim.files import simulate_file

    folder = tmp_path_factory.mktemp("many")
    first = folder / "log00.parquet"
    simulate_file(first, duration=20.0, seed=3)
    for i in range(1, N_LOGS):
        shutil.copy(first, folder / f"log{i:02d}.parquet")
    return folder


def _proc_table() -> dict[int, tuple[int, str]]:
    """``{pid: (parent pid, state)}`` of every process."""
    table = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                text = Path(f"/proc/{name}/stat").read_text()
            except OSError:
                continue
            fields = text[text.rindex(")") + 2:].split()
            table[int(name)] = (int(fields[1]), fields[0])
    return table


def descendants(pid: int) -> set[int]:
    """The processes below ``pid`` (children, theirs, ...)."""
    table = _proc_table()
    found, todo = set(), [pid]
    while todo:
        parent = todo.pop()
        kids = {p for p, (pp, _) in table.items() if pp == parent}
        todo += list(kids - found)
        found |= kids
    return found


def running(pids: set[int]) -> set[int]:
    """Those of ``pids`` still running (a zombie runs nothing: it waits for its new parent to reap it)."""
    table = _proc_table()
    return {p for p in pids if p in table and table[p][1] != "Z"}


def handlers_installed(pid: int) -> bool:
    """Whether ``pid`` catches SIGTERM: epslog's main entry has installed its handlers."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    caught = int(next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:")), 16)
    return bool(caught & (1 << (signal.SIGTERM - 1)))


def wait_for(condition, timeout: float = 60.0) -> None:
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError("the moment to signal never came")
        time.sleep(0.005)


def start(args, cwd: Path, env: dict | None = None) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "epslog", *args], cwd=cwd, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, start_new_session=True,
                            env={**os.environ, **(env or {})})  # fmt: skip


def stop(proc: subprocess.Popen, sig: int, *, group: bool) -> tuple[float, str, str, set[int]]:
    """Send ``sig`` to the process (or its group); return the seconds it took to end, its outputs, its survivors."""
    below = descendants(proc.pid)
    t0 = time.monotonic()
    if group:
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)
    try:
        out, err = proc.communicate(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise AssertionError(f"still running 30 s after {signal.Signals(sig).name}") from None
    seconds = time.monotonic() - t0
    end = time.monotonic() + 2.0  # a fork server ends once it sees its parent gone
    while running(below) and time.monotonic() < end:
        time.sleep(0.02)
    return seconds, out, err, running(below)


def read_lines_until(proc: subprocess.Popen, n: int) -> list[str]:
    """Read ``proc``'s stdout until ``n`` lines came (the batch's log lines, each printed as its log finishes)."""
    lines = []
    while len(lines) < n:
        line = proc.stdout.readline()
        if not line:
            break
        lines.append(line)
    return lines


MOMENTS = {
    "start": lambda proc: wait_for(lambda: handlers_installed(proc.pid)),  # before the workers exist
    "mid-run": lambda proc: read_lines_until(proc, N_LOGS // 3),
    "reports": lambda proc: read_lines_until(proc, N_LOGS),  # every log done: the reports are being written
}


@pytest.mark.slow
@pytest.mark.parametrize(("sig", "group", "moment", "server"), [
    (signal.SIGINT, True, "start", False),
    (signal.SIGINT, True, "mid-run", False),
    (signal.SIGINT, False, "mid-run", False),
    (signal.SIGTERM, False, "start", False),
    (signal.SIGTERM, False, "mid-run", False),
    (signal.SIGINT, True, "reports", False),
    (signal.SIGTERM, False, "reports", False),
    (signal.SIGINT, True, "mid-run", True),
    (signal.SIGTERM, False, "mid-run", True),
    (signal.SIGTERM, True, "mid-run", True),
])  # fmt: skip
def test_a_signalled_batch_stops_at_once_and_cleanly(log_folder, tmp_path, sig, group, moment, server):
    out = tmp_path / "out"
    out.mkdir()
    args = ["batch", str(log_folder), "--jobs", "2", *(a for r in REPORTS for a in ("--report", str(out / r)))]
    # BLAS threads in the command's process: it cannot fork its workers itself and starts a fork server
    proc = start(args, tmp_path, env={"OPENBLAS_NUM_THREADS": "4"} if server else None)
    try:
        MOMENTS[moment](proc)
        if moment == "mid-run":
            assert len(descendants(proc.pid)) >= (3 if server else 2)  # the workers (and the fork server) run
        if server and moment != "start":
            table = _proc_table()
            assert any(b"forkserver" in Path(f"/proc/{p}/cmdline").read_bytes() for p in descendants(proc.pid)
                       if p in table)  # fmt: skip
        seconds, stdout, stderr, survivors = stop(proc, sig, group=group)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    name = signal.Signals(sig).name
    assert proc.returncode == 128 + sig, stderr
    assert seconds < 5.0  # the goal is 2 s; the machines these tests run on are shared and noisy
    assert not survivors, f"processes left behind: {survivors}"
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr
    written = sorted(p.name for p in out.iterdir())
    assert written in ([], sorted(REPORTS)), written  # no temporary file either
    said = "every report written" if written else "no report written"
    # a signal while the command line parses its options, before the batch starts, is said without the detail
    said_before = [f"Error: interrupted ({name})"] if not written else None
    assert stderr.splitlines() in ([f"Error: interrupted ({name}); {said}"], said_before), stderr
    assert "log(s)" not in stdout and not any(line.startswith(f"{N_LOGS} logs") for line in stdout.splitlines())
    if moment != "reports":
        assert not written


@pytest.mark.slow
def test_a_signalled_search_stops_its_workers(log_folder, tmp_path):
    """tune --search with workers: SIGTERM to the parent alone ends it and its workers, without the tuned file."""
    proc = start(["tune", str(log_folder / "log00.parquet"), "--search", "--budget", "100000", "--jobs", "2", "-o", "t.toml"], tmp_path)
    try:
        wait_for(lambda: len(descendants(proc.pid)) >= 2)  # the workers run only while the search does
        seconds, _, stderr, survivors = stop(proc, signal.SIGTERM, group=False)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 143
    assert seconds < 5.0
    assert not survivors
    assert stderr.splitlines()[-1:] == ["Error: interrupted (SIGTERM)"]
    assert "Traceback" not in stderr
    assert not (tmp_path / "t.toml").exists()


@pytest.mark.parametrize("command", [["validate"], ["estimate", "-o", "e.parquet"], ["tune", "--search", "--jobs", "1"]])
def test_ctrl_c_in_a_single_process_command_is_one_line_and_exit_130(log_folder, tmp_path, command):
    args = [command[0], str(log_folder / "log00.parquet"), *command[1:]]
    if command[0] == "tune":
        args += ["--budget", "100000"]
    proc = start(args, tmp_path)
    try:
        wait_for(lambda: handlers_installed(proc.pid))  # the command then imports what it needs, reads the log...
        _, _, stderr, _ = stop(proc, signal.SIGINT, group=True)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    assert proc.returncode == 130, stderr
    assert stderr.splitlines() == ["Error: interrupted (SIGINT)"]
    assert list(tmp_path.iterdir()) == []  # nothing half-written


class _SignalsInDel:
    """An object whose ``__del__`` sends SIGTERM and runs on, so that the handler runs inside it."""

    def __del__(self):
        os.kill(os.getpid(), signal.SIGTERM)
        for _ in range(10_000):
            pass


def test_an_interrupt_raised_where_python_ignores_it_is_raised_again():
    from epslog.errors import Interrupted
    from epslog.runtime.interrupts import signals_raise

    with pytest.raises(Interrupted) as info, signals_raise():
        _SignalsInDel()  # deleted at once: the handler's exception is ignored inside __del__ ...
        end = time.monotonic() + 5.0
        while time.monotonic() < end:  # ... and the signal comes again here
            time.sleep(0.001)
    assert info.value.exit_code == 143
