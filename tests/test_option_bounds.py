"""Every numeric option of every command, over its whole space: never a traceback, never exit code 1 (a gate's),
and never more memory than a 2 GB address space gives (the run then refuses, exit code 2, with what fits)."""

from __future__ import annotations

import resource
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from epslog.cli import cli

ROOT = Path(__file__).resolve().parent.parent
#: Numbers that break code: signs, zero, the edges of float64, non-finite values, huge integers.
EDGES = ["-1", "0", "1e-300", "5e-324", "1e300", "1.8e308", "nan", "inf", "-inf", "1e9", "-0", "9223372036854775808",
         "1e6", "0.5", "3"]  # fmt: skip


def _number(kind: str):
    if kind == "int":
        return st.one_of(st.integers(min_value=-(2**70), max_value=2**70).map(str), st.sampled_from(EDGES))
    return st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr), st.sampled_from(EDGES))


@pytest.fixture(scope="module")
def short(tmp_path_factory) -> Path:
    from epslog.api import simulate_file

    path = tmp_path_factory.mktemp("bounds") / "short.parquet"
    simulate_file(path, duration=2.0, seed=3)
    return path


def _cases(log: Path, out: Path) -> list[tuple[list[str], str, str]]:
    """``(command and its arguments, option, kind)`` for every numeric option."""
    est = ["estimate", str(log), "-o", str(out / "e.parquet")]
    val = ["validate", str(log)]
    sim = ["simulate", "-o", str(out / "s.parquet"), "--duration", "1"]
    bat = ["batch", str(log), "--report", str(out / "r.json")]
    tun = ["tune", str(log), "--search", "--budget", "2", "--population", "1", "--skip", "0.5"]
    bnd = ["tune", str(log), "--bounds"]
    ide = ["identify", str(log), "-o", str(out / "id.toml")]
    return [
        (est, "--rate", "float"), (est, "--rrd-max-samples", "int"),
        (["simulate", "-o", str(out / "s.parquet")], "--duration", "float"), (sim, "--seed", "int"),
        (sim, "--noise-scale", "float"), (sim, "--resample", "float"),
        (val, "--skip", "float"), (val, "--band", "float"), (val, "--deriv-window", "float"),
        (val, "--deriv-order", "int"), (val, "--rate", "float"),
        (bat, "--jobs", "int"), (bat, "--log-timeout", "float"), (bat, "--regression-tol", "float"),
        (bnd, "--margin", "float"), (bnd, "--percentile", "float"),
        (tun, "--holdout", "float"), (tun, "--time-limit", "float"), (tun, "--seed", "int"),
        (tun, "--population", "int"), (tun, "--jobs", "int"), (tun, "--budget", "int"),
        (ide, "--deriv-window", "float"),
    ]  # fmt: skip


@st.composite
def _invocation(draw, log: Path, out: Path):
    base, option, kind = draw(st.sampled_from(_cases(log, out)))
    if option == "--budget":  # a valid budget runs that many evaluations: keep the valid ones small
        value = draw(st.one_of(st.sampled_from(["-1", "0", "nan", "1e300", "2.5"]), st.integers(1, 3).map(str)))
    else:
        value = draw(_number(kind))
    return [*base, option, value]


@settings(max_examples=120, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(data=st.data())
def test_no_option_value_gives_a_traceback_or_a_gate_exit(short, tmp_path, data):
    args = data.draw(_invocation(short, tmp_path))
    if "--duration" in args and args[-2] == "--duration":  # a valid one simulates: a few seconds at most
        value = args[-1]
        try:
            if 0 < float(value) and float(value) > 5 and float(value) < 1e12:
                args[-1] = "5"
        except ValueError:
            pass
    r = CliRunner().invoke(cli, args)
    assert r.exception is None or isinstance(r.exception, SystemExit), (args, r.exception)
    assert r.exit_code in (0, 2, 3), (args, r.exit_code, r.output)
    assert "Traceback" not in r.output
    if r.exit_code:
        assert r.stderr.count("Error:") == 1, (args, r.stderr)


def _limited() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


@pytest.mark.parametrize("args", [
    ["estimate", "{log}", "-o", "{out}/e.parquet", "--rate", "1e6"],
    ["validate", "{log}", "--rate", "1e6"],
    ["validate", "{log}", "--deriv-window", "10", "--deriv-order", "12"],
    ["simulate", "-o", "{out}/s.parquet", "--duration", "1e9"],
    ["simulate", "-o", "{out}/s.parquet", "--duration", "2", "--resample", "1e6"],
    ["batch", "{log}", "{log}", "--report", "{out}/r.json", "--jobs", "256"],
    ["tune", "{log}", "--search", "--budget", "2", "--population", "1024", "--skip", "0.5"],
])  # fmt: skip
def test_the_largest_values_fit_in_2_gb_or_are_refused(args, short, tmp_path):
    args = [a.format(log=short, out=tmp_path) for a in args]
    r = subprocess.run([sys.executable, "-m", "epslog", *args], capture_output=True, text=True, timeout=300,
                       preexec_fn=_limited)  # fmt: skip
    assert "Traceback" not in r.stderr, r.stderr[-2000:]
    assert r.returncode in (0, 2, 3), (r.returncode, r.stderr[-2000:])
    if r.returncode == 2:
        assert r.stderr.startswith("Error:") and ("at most" in r.stderr or "more than" in r.stderr), r.stderr
