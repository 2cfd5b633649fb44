"""Parquet: float seconds or a timestamp column, units in the field metadata, damage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epslog.errors import InputFileError
from epslog.io import read_log
from epslog.io.writers import write_parquet_log

MAP = {"channels": {"time": "t", "wheel_velocity": "SWA", "torsion_bar_torque": "TBT", "motor_torque": "MT"}}


def columns(n=300):
    t = np.arange(n) * 1e-3
    return t, {"t": t, "SWA": 90 * np.sin(t), "TBT": np.cos(t), "MT": 500 * t}


def test_float_seconds_and_units_from_the_field_metadata(tmp_path):
    t, cols = columns()
    path = write_parquet_log(tmp_path / "a.parquet", cols, units={"t": "s", "SWA": "deg/s", "MT": "mNm"})
    log = read_log(path, mapping=MAP)
    np.testing.assert_array_equal(log.time, t)
    np.testing.assert_allclose(log["wheel_velocity"], math.pi / 2 * np.sin(t), rtol=1e-15)
    np.testing.assert_allclose(log["motor_torque"], 0.5 * t, rtol=1e-15)
    np.testing.assert_array_equal(log["torsion_bar_torque"], np.cos(t))


def test_a_timestamp_column(tmp_path):
    t, cols = columns()
    origin = 1_767_225_600_123_456_789
    path = write_parquet_log(tmp_path / "b.parquet", cols, time_column="t", origin_ns=origin)
    log = read_log(path, mapping=MAP)
    np.testing.assert_allclose(log.time, t, atol=1e-15)
    assert log.metadata["reader"]["time_unit"] == "date-time"


def test_canonical_parquet_keeps_every_column(tmp_path):
    t, _ = columns()
    cols = {"time": t, "wheel_velocity": t, "torsion_bar_torque": t, "motor_torque": t, "rack_force_true": 2 * t}
    log = read_log(write_parquet_log(tmp_path / "c.parquet", cols))
    np.testing.assert_array_equal(log["rack_force_true"], 2 * t)


def test_truncated_and_corrupt(tmp_path):
    _, cols = columns()
    path = write_parquet_log(tmp_path / "a.parquet", cols)
    data = path.read_bytes()
    for name, blob in (("cut.parquet", data[: len(data) // 2]), ("tail.parquet", data[:4] + b"\0" * 64 + data[-8:])):
        bad = tmp_path / name
        bad.write_bytes(blob)
        with pytest.raises(InputFileError, match="not a readable Parquet file"):
            read_log(bad, mapping=MAP)
