"""Numbers that are not numbers: a diverged estimator, an overflowing sample or parameter, NaN in a JSON result."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import DataError, ParameterError
from epslog.estimation.estimate import estimate_file
from epslog.files import NON_FINITE_LISTED, json_text
from epslog.observers import methods
from epslog.observers.estimates import Estimates
from epslog.observers.streams import EstimatorStream
from epslog.outputs.tables import write_table
from epslog.params import load_params

SAMPLES = Path(__file__).resolve().parents[1] / "sample_logs"
DIVERGES_AT = 1200


def _diverging(time, wheel_velocity, torsion_bar_torque, motor_torque):
    """The torsion bar torque as the driver's, until the estimate blows up at sample DIVERGES_AT (of the log)."""
    t = np.asarray(time, dtype=float)
    rack = np.where(t >= _diverging.at, np.inf, 0.0)
    return Estimates(time=t, driver_torque=np.asarray(torsion_bar_torque, dtype=float),
                     shaft_velocity=np.asarray(wheel_velocity, dtype=float), rack_force=rack,
                     kappa5=np.full(t.shape, np.nan), method="diverging")  # fmt: skip


def run_diverging(time, y1, y2, tm, params, *, method, restarts, source, recorded=None):
    return _diverging(time, y1, y2, tm)


class _Stream(EstimatorStream):
    method = "diverging"

    def feed(self, time, wheel_velocity, torsion_bar_torque, motor_torque, *, restarts=()):
        return _diverging(time, wheel_velocity, torsion_bar_torque, motor_torque)


def open_diverging(params, access, *, method):
    return _Stream()


def load_diverging():
    """Nothing compiled to load."""


def start_diverging(logs, params, keys):
    return {}


DIVERGING = methods.Method(name="diverging", summary="blows up: for the test of a diverged run", causal=True,
                           outputs=("driver_torque", "shaft_velocity", "rack_force"), reads=("plant",),
                           tune_table="plant", tunable=(), default_vary=(), runner=f"{__name__}:run_diverging",
                           stream=f"{__name__}:open_diverging", loader=f"{__name__}:load_diverging",
                           tune_start=f"{__name__}:start_diverging")  # fmt: skip


@pytest.fixture()
def log_file(tmp_path, short_log):
    _diverging.at = float(short_log.time[DIVERGES_AT])
    return write_table(tmp_path / "log.parquet", {"time": short_log.time, **short_log.channels})


@pytest.mark.parametrize("output", ["est.parquet", "est.csv"])
@pytest.mark.parametrize("keep", [False, True])  # written a row group at a time, or whole
def test_a_diverged_estimate_is_refused_and_nothing_written(monkeypatch, tmp_path, log_file, output, keep):
    from epslog.outputs import tables

    monkeypatch.setitem(methods.METHODS, "diverging", DIVERGING)
    monkeypatch.setattr(tables, "ROW_GROUP_ROWS", 500)  # the divergence in the third block written
    out = tmp_path / output
    with pytest.raises(DataError, match=rf"estimate 'rack_force', row {DIVERGES_AT + 1}: inf .*estimator diverged"):
        estimate_file(log_file, output=out, method="diverging", keep_estimates=keep)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.parquet"]


def test_json_results_stay_valid_json_and_say_where_a_number_was_not_finite():
    data = {"quantities": {"rack_force": {"rmse": math.nan, "lag_s": 0.01}},
            "trace": [1.0, math.inf, np.float64(-np.inf)] + [math.nan] * 30, "n": np.int64(3)}  # fmt: skip
    text = json_text(data)

    def refuse(name):
        raise AssertionError(f"{name} in the JSON")

    back = json.loads(text, parse_constant=refuse)  # strict: NaN and Infinity are not JSON
    assert back["quantities"]["rack_force"] == {"rmse": None, "lag_s": 0.01}
    assert back["trace"][:3] == [1.0, None, None] and back["n"] == 3
    note = back["non_finite"]
    assert note["count"] == 33 and len(note["paths"]) == NON_FINITE_LISTED
    assert note["paths"][:3] == ["quantities.rack_force.rmse", "trace[1]", "trace[2]"]


@pytest.mark.parametrize("channel", ["rack_force", "wheel_velocity"])  # a reference, an input
def test_a_sample_beyond_any_sensors_range_is_one_error_naming_channel_and_row(tmp_path, channel):
    frame = pd.read_csv(SAMPLES / "formats" / "canonical.csv").astype(float)
    frame.loc[1700, channel] = 1e308
    path = tmp_path / "log.csv"
    frame.to_csv(path, index=False)
    for command in (["validate", str(path), "--json", str(tmp_path / "r.json")], ["estimate", str(path), "-o",
                                                                                  str(tmp_path / "e.parquet")]):
        r = CliRunner().invoke(cli, command)
        if channel == "rack_force" and command[0] == "estimate":  # not read by the estimate
            assert r.exit_code == 0, r.output
            continue
        assert r.exit_code == 3, r.output
        assert f"channel '{channel}', row 1701" in r.output and "beyond any sensor's range" in r.output
        assert "Traceback" not in r.output and not (tmp_path / "r.json").exists()


def test_a_parameter_near_the_float_range_is_refused(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text("[plant]\nF_c = 1e308\n")
    with pytest.raises(ParameterError, match=r"'plant.F_c' = 1e\+308 is beyond what a steering system has"):
        load_params(path)
