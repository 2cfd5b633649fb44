"""Parquet: float seconds or a timestamp column, units in the field metadata, damage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epslog.errors import InputFileError
from epslog.io import read_log
from epslog.testing.writers import write_parquet_log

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


@pytest.mark.parametrize("typ", ["int8", "int16", "int32", "int64", "uint8", "uint16", "uint32", "uint64",
                                 "float32", "float64"])  # fmt: skip
@pytest.mark.parametrize("chunks", [1, 3])
def test_numeric_column_types_read_as_arrows_own_cast(tmp_path, typ, chunks):
    """Integer and float32 columns (e.g. a raw CAN signal), in one or several row groups, with or without nulls."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    from epslog.io import read_table

    n = 300
    values = (np.arange(n) % 97).astype(typ)
    with_null = pa.array(values, mask=np.arange(n) == 5)
    table = pa.table({"time": np.arange(n) * 1e-3, "a": values, "b": with_null})
    pq.write_table(table, tmp_path / "t.parquet", row_group_size=-(-n // chunks))
    got = read_table(tmp_path / "t.parquet")
    a, b = got.float_column("a"), got.float_column("b")
    assert a.dtype == b.dtype == np.float64 and a.flags.c_contiguous
    np.testing.assert_array_equal(a, table.column("a").cast(pa.float64()).to_numpy())
    want = table.column("b").cast(pa.float64()).to_numpy(zero_copy_only=False)
    np.testing.assert_array_equal(b, want)  # the null is NaN
    assert np.isnan(b[5]) and np.isfinite(np.delete(b, 5)).all()
