"""The method registry: every entry is wired everywhere that depends on the method."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import fields

import click
import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import EpslogError
from epslog.observers import iter_estimate
from epslog.observers.methods import DEFAULT_METHOD, METHODS, OUTPUTS, get_method
from epslog.observers.run import estimate
from epslog.outputs.rrd import panels_for
from epslog.params import with_kalman
from epslog.tune.run import search
from epslog.tune.settings import SearchSettings
from epslog.validation.compare import compare_methods

NAMES = tuple(METHODS)


@pytest.fixture(scope="module")
def log(params):
    from epslog.sim import simulate

    return simulate("paper", params, rng=np.random.default_rng(5), duration=8.0)


@pytest.mark.parametrize("command", ["estimate", "view", "validate", "batch", "tune"])
def test_every_method_is_a_choice_of_every_command(command):
    option = next(p for p in cli.commands[command].params if p.name == "method")
    assert isinstance(option.type, click.Choice)
    assert set(NAMES) <= set(option.type.choices)
    assert option.default == DEFAULT_METHOD


def test_entries_are_consistent(params):
    assert DEFAULT_METHOD in METHODS
    for name, m in METHODS.items():
        assert m.name == name and m.summary and "\n" not in m.summary
        assert set(m.outputs) <= set(OUTPUTS) and {"driver_torque", "shaft_velocity", "rack_force"} <= set(m.outputs)
        assert m.tune_table in m.reads
        table = {f.name for f in fields(getattr(params, m.tune_table))}
        assert set(m.default_vary) <= set(m.tunable) <= table


@pytest.mark.parametrize("name", NAMES)
def test_every_method_runs_whole_and_block_by_block(name, log, params):
    m = get_method(name)
    whole = estimate(log, params, method=name)
    assert whole.method == name
    for q in ("driver_torque", "shaft_velocity", "rack_force"):
        assert np.all(np.isfinite(getattr(whole, q)))
    # the adaptive gain is there exactly for the methods that declare it
    assert np.all(np.isfinite(whole.kappa5)) == m.has_adaptive_gain
    assert np.all(np.isnan(whole.kappa5)) == (not m.has_adaptive_gain)
    blocks = list(iter_estimate(log, params, method=name, block=1000))
    assert len(blocks) == -(-len(log) // 1000)
    for q in ("time", *OUTPUTS):
        assert np.array_equal(np.concatenate([getattr(b, q) for b in blocks]), getattr(whole, q), equal_nan=True)


@pytest.mark.parametrize("name", NAMES)
def test_recording_panels_follow_the_registry(name):
    assert ("/adaptive_gain" in panels_for(name)) == get_method(name).has_adaptive_gain


def test_validate_all_marks_the_causal_methods(log, params):
    cmp = compare_methods(log, params)
    assert list(cmp.results) == list(NAMES)
    causal = {m for m in NAMES if get_method(m).causal}
    assert set(cmp.causal_best.values()) <= causal
    assert not get_method("smoother").causal and get_method("kalman").causal
    table = cmp.format_table()
    for m in NAMES:
        assert (f"{m}: offline only" in table) == (m not in causal)


def test_unknown_method_says_what_there_is():
    with pytest.raises(EpslogError, match=r"unknown method 'kalmann'; did you mean 'kalman'.*choose from implicit"):
        get_method("kalmann")


def test_the_fork_server_preloads_what_the_registry_says():
    code = ("import sys; import epslog.observers.preload; "
            "print('numba' in sys.modules)")  # fmt: skip
    wanted = [m for m in METHODS.values() if m.fork_preload]
    assert wanted and all(m.options for m in wanted)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    from epslog.observers.run import kernel_source

    # loops built at install load without numba; only the JIT fallback needs it
    assert out == ("False" if kernel_source() == "ahead-of-time" else "True")


def test_tune_defaults_follow_the_method():
    assert SearchSettings().keys_for("implicit") == get_method("implicit").default_vary
    assert SearchSettings().keys_for("kalman") == ("driver_torque_q", "rack_force_q")
    with pytest.raises(EpslogError, match=r"cannot tune 'L1'.*method 'kalman' varies keys of \[kalman\]"):
        SearchSettings(vary=("L1",)).keys_for("kalman")


def test_tune_search_of_the_kalman_filter_varies_its_noise_levels(log, params):
    # Start from noise levels off by a factor 30 from those the log gives: the search must move them
    # and improve the objective, and leave [observer] alone.
    from epslog.observers.run import kalman_start

    derived = kalman_start([log], params, ("driver_torque_q", "rack_force_q"))
    start = with_kalman(params, driver_torque_q=derived["driver_torque_q"] / 30,
                        rack_force_q=derived["rack_force_q"] * 30)  # fmt: skip
    r = search([log], start, method="kalman", settings=SearchSettings(budget=12, sigma=1.0),
               rng=np.random.default_rng(0))  # fmt: skip
    assert set(r.best) == {"driver_torque_q", "rack_force_q"} and r.table == "kalman"
    assert r.start == {"driver_torque_q": derived["driver_torque_q"] / 30, "rack_force_q": derived["rack_force_q"] * 30}
    assert r.objective_best < r.objective_start
    assert r.params.observer == params.observer
    assert (r.params.kalman.driver_torque_q, r.params.kalman.rack_force_q) == (r.best["driver_torque_q"],
                                                                              r.best["rack_force_q"])


def test_tune_search_of_the_kalman_filter_from_the_cli(tmp_path, log):
    from epslog.outputs.tables import write_table

    path = write_table(tmp_path / "log.parquet", {"time": log.time, **log.channels})
    # no held-out blocks: four evaluations from the noise levels the log gives move them by noise only, which the
    # held-out check may find worse (and then writes no file)
    res = CliRunner().invoke(cli, ["tune", str(path), "--search", "--method", "kalman", "--budget", "4", "-j", "1",
                                   "--holdout", "0", "-o", str(tmp_path / "k.toml")])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "search (kalman" in res.output and "driver_torque_q" in res.output and "L1" not in res.output
    text = (tmp_path / "k.toml").read_text()
    assert "driver_torque_q = " in text and "rack_force_q = " in text
    res = CliRunner().invoke(cli, ["tune", str(path), "--search", "--method", "kalman", "--vary", "L1"])
    assert res.exit_code == 2 and "cannot tune 'L1'" in res.output and "Traceback" not in res.output
