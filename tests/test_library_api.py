"""The library in a notebook: tables as DataFrames, sources in ``with`` blocks, readers by name, the preset by default."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import epslog
from epslog import api
from epslog.errors import EpslogError, OptionError
from epslog.io import ReadOptions
from epslog.io.read import log_from_source, open_source, read_log
from epslog.params import load_params

PAPER = "sample_logs/paper.parquet"


@pytest.fixture(scope="module")
def log():
    return read_log(PAPER)


def test_every_file_function_is_in_the_api():
    """Each command's library function, found by walking the package, is handed on by ``epslog.api``."""
    import importlib
    import inspect
    import pkgutil

    found = set()
    for info in pkgutil.walk_packages(epslog.__path__, "epslog."):
        if info.name.endswith(("__main__", "_build")) or (
                info.name.startswith(("epslog.io.", "epslog.testing")) and info.name != "epslog.io.info"):
            continue  # the entry point runs the CLI; the readers' helpers (dbc_files) and test writers are no commands
        module = importlib.import_module(info.name)
        found |= {name for name, f in vars(module).items() if inspect.isfunction(f) and f.__module__ == info.name
                  and name.endswith(("_file", "_files"))}  # fmt: skip
    assert found == {"compare_file", "describe_file", "estimate_file", "identify_files", "simulate_file",
                     "tune_files", "validate_file"}  # fmt: skip
    assert found <= set(api.__all__)
    for name in api.__all__:
        assert getattr(api, name) is not None, name


def test_log_to_pandas(log):
    frame = log.to_pandas()
    assert list(frame.columns) == list(log.channels)
    np.testing.assert_array_equal(frame.index.to_numpy(), log.time)
    np.testing.assert_array_equal(frame["rack_force"].to_numpy(), log["rack_force"])
    assert frame.index.name == "time" and frame.attrs["units"]["rack_force"] == "N"
    assert frame.attrs["units"]["time"] == "s"


def test_estimate_defaults_to_the_preset_and_to_pandas(log):
    default = epslog.estimate(log)
    preset = epslog.estimate(log, load_params())
    np.testing.assert_array_equal(default.rack_force, preset.rack_force)
    frame = default.to_pandas()
    assert list(frame.columns) == ["driver_torque_est", "shaft_velocity_est", "rack_force_est", "kappa5"]
    np.testing.assert_array_equal(frame["rack_force_est"].to_numpy(), default.rack_force)
    assert frame.attrs["units"]["rack_force_est"] == "N"


def test_validation_result_to_pandas(log):
    result = epslog.validate(log, settings=epslog.ValidationSettings(segments=["a=5:10"]))
    frame = result.to_pandas()
    assert frame.index.names == ["span", "quantity"]
    assert set(frame.index.get_level_values("span")) == {"window", "a"}
    for (span, q), row in frame.iterrows():
        want = result.metric(q, "rmse", segment=None if span == "window" else span)
        assert row["rmse"] == want
        assert row["unit"] == epslog.quantities.UNITS[q]
    assert frame.loc[("window", "rack_force"), "reference"] == result.references["rack_force"]


def test_validate_defaults_to_the_preset(log):
    a = epslog.validate(log)
    b = epslog.validate(log, load_params())
    assert a.to_dict()["quantities"] == b.to_dict()["quantities"]


def test_a_source_in_a_with_block(tmp_path):
    with open_source(PAPER) as source:
        log = log_from_source(source, ReadOptions(), notes=[])
    np.testing.assert_array_equal(log.time, read_log(PAPER).time)


def test_read_log_by_format_name(tmp_path):
    renamed = tmp_path / "paper.bin"
    renamed.write_bytes(Path(PAPER).read_bytes())
    by_name = read_log(renamed, format="parquet")
    np.testing.assert_array_equal(by_name.time, read_log(PAPER).time)
    with pytest.raises(OptionError, match="unknown log format 'parqet'; did you mean 'parquet'"):
        read_log(renamed, format="parqet")
    with pytest.raises(EpslogError):
        read_log(renamed, format="csv")
