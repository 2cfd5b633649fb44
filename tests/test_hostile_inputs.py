"""Files that name things are read as what they claim to be: regular files of bounded size, never echoed.

A map, a parameter file, a sensors file, a DBC and a baseline that are a
device, a FIFO, a folder, a system file, too large, or not of their kind are
one error line naming the file; no message shows more of a file's text than a
line number and a short printable excerpt, so a secret in a file a map names
reaches neither the terminal nor any batch report.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest
from click.testing import CliRunner

from epslog.batch.baseline import load_baseline
from epslog.cli import cli
from epslog.errors import InputFileError, MappingError, ParameterError
from epslog.files import EXCERPT_CHARS, SIZE_LIMITS, excerpt, read_bounded, toml_error
from epslog.io.can.dbc import MAX_MESSAGE_BYTES, load_dbc
from epslog.io.mapping import load_mapping
from epslog.params import load_params

ROOT = Path(__file__).resolve().parents[1]
FORMATS = ROOT / "sample_logs" / "formats"
CAN_LOG = FORMATS / "can.blf"
TOKEN = "ghp_FAKE0TOKEN0d41d8cd98f00b204e9800998ecf8427e"  # a made-up secret: nothing may print it
ENV_TEXT = f"HOME=/root\nEPSLOG_TEST_TOKEN={TOKEN}\nPATH=/usr/bin\n"
CHANNELS = '[channels]\nwheel_velocity = { source = "EPS_1.SteerWhlVel", unit = "deg/s" }\n'
linux_proc = pytest.mark.skipif(not Path("/proc/self/environ").exists(), reason="no /proc")


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def one_error(res, *needles, code=3):
    assert res.exit_code == code, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def epslog(*args, env=None, timeout=60, cwd=None):
    """The command in a process of its own, with a time limit and 2 GB of address space."""
    code = ("import resource, sys; resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30)); "
            "sys.argv = ['epslog', *sys.argv[1:]]; from epslog.cli import main; main()")  # fmt: skip
    full_env = {**os.environ, "PYTHONPATH": str(ROOT), **(env or {})}
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], capture_output=True, text=True,
                          timeout=timeout, env=full_env, cwd=cwd)  # fmt: skip


# ---------------------------------------------------------------------------
# What is not a regular file of bounded size


@pytest.mark.parametrize("option", ["--map", "--params"])
def test_dev_zero_is_refused_at_once_in_bounded_memory(option):
    t0 = time.perf_counter()
    res = epslog("validate", FORMATS / "testbed.parquet", option, "/dev/zero")
    assert res.returncode == 3, res.stderr
    assert res.stderr.strip().splitlines() == [f"Error: /dev/zero: is not a regular file (a device, a FIFO, a socket "
                                               f"or a system file), not a {'mapping' if option == '--map' else 'parameter'}"
                                               " file"], res.stderr  # fmt: skip
    assert time.perf_counter() - t0 < 50  # not the time limit: refused before a byte is read


def test_a_fifo_is_refused_without_waiting_for_a_writer(tmp_path):
    fifo = tmp_path / "map.toml"
    os.mkfifo(fifo)
    res = epslog("info", FORMATS / "testbed.parquet", "--map", fifo, timeout=60)
    assert res.returncode == 3 and f"{fifo}: is not a regular file" in res.stderr, res.stderr


@pytest.mark.parametrize("kind", sorted(SIZE_LIMITS))
def test_a_file_over_its_kinds_limit_is_refused_before_it_is_read(tmp_path, kind):
    big = tmp_path / "big"
    with open(big, "wb") as f:
        f.truncate(SIZE_LIMITS[kind] + 1)  # sparse: no disk used
    with pytest.raises(InputFileError, match=rf"{big}: is .* MiB, more than a {kind} may be \("):
        read_bounded(big, kind=kind, error=InputFileError)
    with open(big, "r+b") as f:
        f.truncate(SIZE_LIMITS[kind])
    assert len(read_bounded(big, kind=kind)) == SIZE_LIMITS[kind]


def test_each_reader_refuses_a_folder_a_device_and_a_missing_file(tmp_path):
    readers = {load_mapping: MappingError, load_params: ParameterError, load_baseline: InputFileError,
               lambda p: load_dbc([p]): InputFileError}  # fmt: skip
    for read, error in readers.items():
        for path, says in ((tmp_path, "is a folder"), ("/dev/null", "is not a regular file"),
                           (tmp_path / "none", "no such" if read is not load_params else "not found")):  # fmt: skip
            with pytest.raises(error, match=says):
                read(path)


@linux_proc
def test_a_system_file_that_claims_to_be_empty_is_refused():
    """``/proc`` files say they are 0 bytes long and read more: no input, whatever their name."""
    with pytest.raises(InputFileError, match="is not a regular file"):
        read_bounded("/proc/self/status", kind="DBC file", error=InputFileError)


# ---------------------------------------------------------------------------
# No file's contents in a message


@linux_proc
def test_the_environment_named_as_a_dbc_reaches_no_output(tmp_path):
    (tmp_path / "m.toml").write_text('dbc = ["/proc/self/environ"]\n' + CHANNELS)
    res = epslog("info", CAN_LOG, "--map", tmp_path / "m.toml", env={"EPSLOG_TEST_TOKEN": TOKEN})
    assert res.returncode == 3
    assert res.stderr.strip() == ("Error: /proc/self/environ: is not a regular file (a device, a FIFO, a socket or a "
                                  "system file), not a DBC file")  # fmt: skip
    assert TOKEN not in res.stdout + res.stderr and "HOME=" not in res.stderr


def _hostile_files(tmp_path) -> dict[str, Path]:
    """A file holding the token under the names users could give: as it is, as a link, up the folders."""
    secret = tmp_path / "secrets" / ".env"
    secret.parent.mkdir()
    secret.write_text(ENV_TEXT)
    (tmp_path / "maps").mkdir()
    (tmp_path / "maps" / "link.dbc").symlink_to(secret)
    return {"plain": secret, "link": tmp_path / "maps" / "link.dbc", "up": Path("../secrets/.env")}


@pytest.mark.parametrize("how", ["plain", "link", "up"])
def test_a_secret_file_named_as_a_dbc_is_never_echoed(tmp_path, how):
    named = _hostile_files(tmp_path)[how]
    (tmp_path / "maps" / "m.toml").write_text(f'dbc = ["{named}"]\n' + CHANNELS)
    line = one_error(run("info", CAN_LOG, "--map", tmp_path / "maps" / "m.toml"),
                     "not a DBC file: it does not begin with a DBC statement")  # fmt: skip
    assert TOKEN not in line and "HOME" not in line


def test_etc_passwd_up_the_folders_is_never_echoed(tmp_path):
    up = "../" * (len(tmp_path.resolve().parts) + 2) + "etc/passwd"
    (tmp_path / "m.toml").write_text(f'dbc = ["{up}"]\n' + CHANNELS)
    line = one_error(run("info", CAN_LOG, "--map", tmp_path / "m.toml"))
    assert "root:" not in line and "/bin/" not in line.split(": ", 2)[-1]


@pytest.mark.parametrize("option", ["--map", "--params", "--sensors", "--baseline", "--dbc"])
def test_a_secret_file_given_to_any_option_is_never_echoed(tmp_path, option):
    secret = _hostile_files(tmp_path)["plain"]
    args = {"--map": ["info", CAN_LOG, "--map", secret], "--params": ["params", "--params", secret],
            "--sensors": ["simulate", "-o", tmp_path / "s.parquet", "--sensors", secret],
            "--baseline": ["batch", CAN_LOG, "--report", tmp_path / "r.json", "--baseline", secret],
            "--dbc": ["info", CAN_LOG, "--dbc", secret]}[option]  # fmt: skip
    res = run(*args)
    assert res.exit_code in (2, 3), res.output
    assert TOKEN not in res.output and "HOME" not in res.output, res.output
    assert len(res.output.strip().splitlines()) == 1 and "Traceback" not in res.output


def test_no_batch_report_carries_a_secret_a_map_names(tmp_path):
    names = _hostile_files(tmp_path)
    (tmp_path / "maps" / "m.toml").write_text(f'dbc = ["{names["link"]}"]\n' + CHANNELS)
    logs = tmp_path / "logs"
    logs.mkdir()
    for name in ("a.blf", "b.blf"):
        shutil.copy(CAN_LOG, logs / name)
    reports = [tmp_path / f"r{suffix}" for suffix in (".json", ".md", ".xml", ".html")]
    res = run("batch", logs, "--map", tmp_path / "maps" / "m.toml", "--jobs", "1",
              *[a for r in reports for a in ("--report", r)])  # fmt: skip
    assert res.exit_code == 3, res.output
    assert res.output.count("not a DBC file") == 2 and TOKEN not in res.output, res.output
    for report in reports:
        text = report.read_text()
        assert "not a DBC file" in text, report
        assert TOKEN not in text and "EPSLOG_TEST_TOKEN" not in text, report


def test_a_dbc_parse_error_shows_the_line_and_a_short_excerpt_of_it(tmp_path):
    dbc = tmp_path / "bad.dbc"
    dbc.write_text((FORMATS / "eps.dbc").read_text() + f"\nFOO_ {TOKEN} and the rest of the line\n")
    line_no = dbc.read_text().splitlines().index(f"FOO_ {TOKEN} and the rest of the line") + 1
    line = one_error(run("info", CAN_LOG, "--dbc", dbc), f"{dbc}: not a readable DBC file: invalid syntax at "
                                                           f"line {line_no}, column 1: 'FOO_ ghp_")  # fmt: skip
    shown = line.split(", column 1: ", 1)[1]
    assert len(shown) <= EXCERPT_CHARS + 2 and TOKEN not in line and "rest" not in line


def test_a_cantools_check_that_quotes_several_lines_is_one_short_line(tmp_path):
    dbc = tmp_path / "unused.dbc"
    dbc.write_text('VERSION ""\n\nBU_: ECU\n\nBO_ 256 A: 8 ECU\n SG_ X : 0|16@1+ (1,0) [0|65535] "" ECU\n\n'
                   f'VAL_ 300 {TOKEN} 0 "a" 1 "b";\n')  # fmt: skip
    line = one_error(run("info", CAN_LOG, "--dbc", dbc), f"{dbc}: not a readable DBC file: unused VAL_ entries")
    assert TOKEN not in line and len(line) < 200


@pytest.mark.parametrize(("length", "ok"), [(8, True), (MAX_MESSAGE_BYTES, True), (1785, False), (100000, False),
                                            ("1" + "0" * 5000, False)])  # fmt: skip
def test_a_message_longer_than_a_can_fd_frame_is_refused_before_cantools(tmp_path, length, ok):
    """cantools lays out a long message in a time growing as its square: 100000 bytes took minutes."""
    dbc = tmp_path / "long.dbc"
    dbc.write_text(f'VERSION ""\n\nBU_: ECU\n\nBO_ 256 Col: {length} ECU\n SG_ A : 0|16@1+ (1,0) [0|65535] "" ECU\n')
    if ok:
        assert load_dbc([dbc]).message(256, False).length == length
        return
    t0 = time.perf_counter()
    with pytest.raises(InputFileError) as caught:
        load_dbc([dbc])
    assert time.perf_counter() - t0 < 5
    assert f"{dbc}, line 5: message 'Col' is " in str(caught.value)
    assert f"bytes long, more than a CAN FD frame carries ({MAX_MESSAGE_BYTES})" in str(caught.value)
    assert len(str(caught.value)) < len(str(dbc)) + 120


def test_info_over_a_map_naming_a_100000_byte_message_ends_at_once(tmp_path):
    dbc = tmp_path / "long.dbc"
    dbc.write_text('VERSION ""\n\nBU_: ECU\n\nBO_ 256 Col: 100000 ECU\n SG_ A : 0|16@1+ (1,0) [0|65535] "" ECU\n')
    (tmp_path / "m.toml").write_text('dbc = ["long.dbc"]\n' + CHANNELS)
    res = epslog("info", CAN_LOG, "--map", tmp_path / "m.toml", timeout=60)
    assert res.returncode == 3 and "message 'Col' is 100000 bytes long" in res.stderr, res.stderr


@pytest.mark.parametrize("loader", ["map", "params", "sensors"])
def test_a_toml_error_names_the_line_and_column_and_none_of_the_text(tmp_path, loader):
    path = tmp_path / "bad.toml"
    path.write_text(f"# a comment\n[sensors.wheel_velocity]\nnoise_std = {TOKEN}\n")
    args = {"map": ["info", CAN_LOG, "--map", path], "params": ["params", "--params", path],
            "sensors": ["simulate", "-o", tmp_path / "s.parquet", "--sensors", path]}[loader]  # fmt: skip
    line = one_error(run(*args), f"{path}: not ", "TOML", "line 3, column 13: Invalid value",
                     code=2 if loader == "sensors" else 3)  # fmt: skip
    assert TOKEN not in line


def test_values_a_message_quotes_are_cut_short(tmp_path):
    long_value = "x" * 10_000 + TOKEN
    path = tmp_path / "m.toml"
    path.write_text(f'[channels]\nwheel_velocity = {{ source = "S", unit = 1, scale = "{long_value}" }}\n')
    with pytest.raises(MappingError) as caught:
        load_mapping(path)
    assert TOKEN not in str(caught.value) and len(str(caught.value)) < len(str(path)) + 150
    path.write_text(f'[plant]\nJ_s = "{long_value}"\n')
    with pytest.raises(ParameterError) as caught:
        load_params(path)
    assert TOKEN not in str(caught.value) and len(str(caught.value)) < len(str(path)) + 150
    path.write_text(f'["{long_value}"]\nx = 1\n')
    with pytest.raises(ParameterError) as caught:
        load_params(path)
    assert TOKEN not in str(caught.value) and len(str(caught.value)) < len(str(path)) + 150


def test_a_binary_map_names_the_byte_and_its_line(tmp_path):
    path = tmp_path / "m.toml"
    path.write_bytes(b"[channels]\n\n" + TOKEN.encode() + b"\xff\n")
    with pytest.raises(MappingError, match=rf"{path}: not a text file, not a mapping file \(byte 59, on line 3, "
                                           "is not UTF-8\\)") as caught:  # fmt: skip
        load_mapping(path)
    assert TOKEN not in str(caught.value)


def test_excerpt_and_toml_error():
    assert excerpt("abc") == "'abc'" and excerpt(True) == "True" and excerpt([1, 2]) == "[1, 2]"
    assert excerpt("a\x00b\x1b[31m") == "'a?b?[31m'"
    assert excerpt("y" * 100) == "'" + "y" * (EXCERPT_CHARS - 1) + "\u2026'"
    import tomllib

    with pytest.raises(tomllib.TOMLDecodeError) as caught:
        tomllib.loads("[a]\n[a]\n")
    assert toml_error(caught.value) == "line 2, column 3: Cannot declare ('a',) twice"
    with pytest.raises(tomllib.TOMLDecodeError) as caught:
        tomllib.loads("a = [1,")
    assert toml_error(caught.value) == "the end of the file: Invalid value"


# ---------------------------------------------------------------------------
# Where a map's DBC is


def test_a_relative_dbc_is_found_beside_the_real_map_from_any_folder(tmp_path):
    """Maps in a configuration folder, DBC files in a shared one, the map linked from a third: all resolve."""
    config, shared, work = tmp_path / "config", tmp_path / "dbc", tmp_path / "work"
    for folder in (config, shared, work):
        folder.mkdir()
    shutil.copy(FORMATS / "eps.dbc", shared / "eps.dbc")
    (config / "can.toml").write_text((FORMATS / "can.toml").read_text().replace('"eps.dbc"', '"../dbc/eps.dbc"'))
    (work / "can.toml").symlink_to(config / "can.toml")
    res = epslog("info", CAN_LOG, "--map", "can.toml", cwd=work)
    assert res.returncode == 0, res.stderr
    assert "4 messages of the DBC" in res.stdout
    assert load_mapping(work / "can.toml").dbc == ((config / "../dbc/eps.dbc"),)


# ---------------------------------------------------------------------------
# The baseline


def test_a_log_given_as_the_baseline_is_named_by_its_format(tmp_path):
    with pytest.raises(InputFileError) as caught:
        load_baseline(FORMATS / "testbed.parquet")
    assert str(caught.value) == (f"baseline {FORMATS / 'testbed.parquet'}: a Parquet file, not a JSON report; a "
                                 "baseline is an earlier JSON report: batch --report FILE.json, or validate --json "
                                 "FILE")  # fmt: skip
    with pytest.raises(InputFileError, match="an MCAP file, not a JSON report; a baseline is"):
        load_baseline(FORMATS / "json.mcap")
    with pytest.raises(InputFileError, match=r"not valid JSON \(Expecting value at line 1\); a baseline is"):
        load_baseline(FORMATS / "canonical.csv")
    res = run("batch", CAN_LOG, "--report", tmp_path / "r.json", "--baseline", FORMATS / "testbed.parquet")
    one_error(res, "a Parquet file, not a JSON report")
    assert "codec" not in res.output
