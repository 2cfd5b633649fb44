"""What the terminal shows: results on stdout, the rest on stderr, a progress line that never shares a line with
a result, -q/-v, colour on a terminal only, reports on stdout, shell completion."""

from __future__ import annotations

import json
import os
import pty
import re
import select
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.console import Console

ROOT = Path(__file__).resolve().parent.parent
FORMATS = ROOT / "sample_logs" / "formats"
MAP = FORMATS / "testbed_parquet.toml"
#: Every control sequence: CSI sequences (colour, erase, cursor) and the bare control characters but newline.
CONTROL = re.compile(rb"\x1b\[[0-9;?]*[A-Za-z]|[\x00-\x09\x0b-\x1f\x7f]")


@pytest.fixture(scope="module")
def thirty(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("thirty")
    for i in range(30):
        shutil.copy(FORMATS / "testbed.parquet", folder / f"l{i:02d}.parquet")
    return folder


def _environment(**extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("CI", "NO_COLOR")}
    env.update(extra)
    return env


def _on_a_terminal(args, env) -> tuple[int, bytes]:
    """Run ``epslog ARGS`` with stdout and stderr on one pseudo-terminal; its exit code and every byte it wrote."""
    main, side = pty.openpty()
    proc = subprocess.Popen([sys.executable, "-m", "epslog", *args], stdout=side, stderr=side, stdin=side, env=env)
    os.close(side)
    out = b""
    while True:
        ready, _, _ = select.select([main], [], [], 120)
        if not ready:
            proc.kill()
            break
        try:
            chunk = os.read(main, 65536)
        except OSError:  # the other side closed (Linux: EIO)
            break
        if not chunk:
            break
        out += chunk
    os.close(main)
    return proc.wait(timeout=60), out


def _screen(raw: bytes) -> list[str]:
    """The lines a terminal shows after ``raw``: carriage returns go back to the line's start, ESC[K erases to its
    end, colour and cursor sequences draw nothing."""
    lines = [""]
    col = 0
    for token in re.split(rb"(\x1b\[[0-9;?]*[A-Za-z]|\r|\n)", raw):
        if token == b"\n":
            lines.append("")
            col = 0
        elif token == b"\r":
            col = 0
        elif token == b"\x1b[K":
            lines[-1] = lines[-1][:col]
        elif token.startswith(b"\x1b["):
            continue
        elif token:
            text = token.decode()
            line = lines[-1]
            lines[-1] = line[:col] + text + line[col + len(text):]
            col += len(text)
    return [line for line in lines if line]


def test_a_batch_on_a_terminal_shows_clean_lines_and_its_progress(thirty):
    code, raw = _on_a_terminal(["batch", str(thirty), "--report", str(thirty / "r.json"), "--map", str(MAP),
                                "-j", "2"], _environment())  # fmt: skip
    assert code == 0
    assert b"validating [" in raw  # the progress line was drawn
    screen = _screen(raw)
    assert sorted(screen[:30]) == [f"pass  {thirty / f'l{i:02d}.parquet'}" for i in range(30)]
    assert screen[30:] == [f"wrote {thirty / 'r.json'}", "30 logs: 30 passed, 0 failed a gate, 0 errors; exit code 0"]
    assert b"\x1b[32mpass" in raw  # green on a terminal


def test_a_batch_through_a_pipe_prints_no_control_characters(thirty):
    r = subprocess.run([sys.executable, "-m", "epslog", "batch", str(thirty), "--report", str(thirty / "r.md"),
                        "--map", str(MAP), "--fail-if", "rack_force.nrmse > 0.001"],
                       capture_output=True, env=_environment(), timeout=300)  # fmt: skip
    assert r.returncode == 1
    assert not CONTROL.search(r.stdout) and not CONTROL.search(r.stderr)
    assert r.stdout.decode().count("FAIL ") == 30


def test_no_color_and_the_color_flags(thirty):
    args = ["batch", str(thirty / "l00.parquet"), "--report", str(thirty / "one.json"), "--map", str(MAP)]
    _, raw = _on_a_terminal(args, _environment(NO_COLOR="1"))
    assert b"\x1b[3" not in raw
    _, raw = _on_a_terminal(["--no-color", *args], _environment())
    assert b"\x1b[3" not in raw
    r = CliRunner().invoke(cli, [*args, "--color"])  # not a terminal, colour asked for
    assert "\x1b[32mpass" in r.stdout


def test_quiet_and_verbose(thirty):
    args = ["batch", str(thirty / "l00.parquet"), "--report", str(thirty / "one.json"), "--map", str(MAP)]
    runner = CliRunner()
    normal = runner.invoke(cli, args)
    quiet = runner.invoke(cli, ["-q", *args])
    verbose = runner.invoke(cli, [*args, "-v"])
    assert normal.exit_code == quiet.exit_code == verbose.exit_code == 0
    assert normal.stdout == quiet.stdout == verbose.stdout  # the results, whatever the verbosity
    assert "wrote" in normal.stderr and "wrote" not in quiet.stderr
    assert "epslog batch: done in" in verbose.stderr and "done in" not in normal.stderr
    assert re.search(r"l00.parquet: \d+\.\d\d s$", verbose.stderr, re.M)  # each log's time


def test_quiet_keeps_warnings_and_qq_drops_them(tmp_path):
    import pandas as pd

    frame = pd.read_parquet(FORMATS / "testbed.parquet")
    frame = pd.concat([frame.iloc[:5], frame]).reset_index(drop=True)  # out of order: sorted, with a warning
    frame.to_parquet(tmp_path / "unsorted.parquet")
    args = ["estimate", str(tmp_path / "unsorted.parquet"), "-o", str(tmp_path / "e.csv"), "--map", str(MAP), "--sort"]
    quiet = CliRunner().invoke(cli, ["-q", *args])
    assert quiet.exit_code == 0, quiet.output
    assert "Warning:" in quiet.stderr and "e.csv:" not in quiet.stderr  # the note of what was written left out
    silent = CliRunner().invoke(cli, ["-qq", *args])
    assert silent.exit_code == 0 and silent.stderr == ""


def test_verbose_estimate_says_how_the_log_was_read(tmp_path):
    r = CliRunner().invoke(cli, ["-v", "estimate", str(FORMATS / "testbed.parquet"), "--map", str(MAP), "-o",
                                 str(tmp_path / "e.parquet")])  # fmt: skip
    assert r.exit_code == 0, r.output
    assert "read as parquet" in r.stderr
    assert "wheel_velocity: column 'SWA_Speed'" in r.stderr or "wheel_velocity: column" in r.stderr


def test_a_report_on_stdout(thirty):
    args = ["batch", str(thirty / "l00.parquet"), str(thirty / "l01.parquet"), "--map", str(MAP), "--report", "-"]
    r = CliRunner().invoke(cli, args)
    assert r.exit_code == 0, r.output
    report = json.loads(r.stdout)  # the report alone on stdout
    assert report["counts"]["passed"] == 2
    assert "pass " in r.stderr and "2 logs: 2 passed" in r.stderr
    md = CliRunner().invoke(cli, [*args, "--report-format", "md", "--report", str(thirty / "also.xml")])
    assert md.exit_code == 0 and md.stdout.startswith("## epslog validation")
    assert (thirty / "also.xml").is_file()


@pytest.mark.parametrize("args, message", [
    (["--report", "-", "--report", "-"], "one report only"),
    (["--report", "x.json", "--report-format", "md"], "applies to '--report -' only"),
])  # fmt: skip
def test_report_on_stdout_usage_errors(args, message, thirty):
    r = CliRunner().invoke(cli, ["batch", str(thirty / "l00.parquet"), *args])
    assert r.exit_code == 2 and message in r.stderr


def test_progress_only_on_a_terminal_outside_ci_and_not_when_quiet(monkeypatch):
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    monkeypatch.delenv("CI", raising=False)
    assert Console().progress_wanted()
    assert not Console(verbosity=-1).progress_wanted()
    monkeypatch.setenv("CI", "true")
    assert not Console().progress_wanted()
    monkeypatch.delenv("CI")
    monkeypatch.setattr(sys.stderr, "isatty", lambda: False, raising=False)
    assert not Console().progress_wanted()


def test_shell_completion_as_the_help_says():
    r = subprocess.run(["epslog"], env={**os.environ, "_EPSLOG_COMPLETE": "bash_source"}, capture_output=True,
                       text=True, timeout=60)  # fmt: skip
    assert r.returncode == 0 and "_epslog_completion" in r.stdout
    words = subprocess.run(["epslog"], env={**os.environ, "_EPSLOG_COMPLETE": "bash_complete", "COMP_WORDS": "epslog ba",
                                            "COMP_CWORD": "1"}, capture_output=True, text=True, timeout=60)  # fmt: skip
    assert "batch" in words.stdout
