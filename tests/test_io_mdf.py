"""MDF 4 (.mf4): channels by name, data groups at different rates, the units stored in the file, damage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epslog.errors import ChannelError, InputFileError, UnitError
from epslog.io import read_log
from epslog.testing.writers import Mf4Group, write_mf4_log

MAP = {"channels": {"wheel_velocity": "SWA_Speed", "torsion_bar_torque": "TBT", "motor_torque": "MotTrq",
                    "rack_force": "RackForce"}}  # fmt: skip


def two_groups(tmp_path, *, unit="deg/s", slow_every=5, name="log.mf4"):
    t = np.arange(1000) * 1e-3
    ts = t[::slow_every]
    groups = [
        Mf4Group(time=t, comment="1 kHz", channels={"SWA_Speed": (180 * np.sin(t), unit), "TBT": (np.cos(t), "Nm"),
                                                    "MotTrq": (1000 * t, "mNm")}),
        Mf4Group(time=ts, comment="slow", channels={"RackForce": (2 * ts, "kN")}),
    ]  # fmt: skip
    return t, ts, write_mf4_log(tmp_path / name, groups)


def test_groups_at_different_rates_and_the_units_of_the_file(tmp_path):
    t, ts, path = two_groups(tmp_path)
    log = read_log(path, mapping=MAP)
    keep = t <= ts[-1]  # the slow group ends first: the common span
    np.testing.assert_array_equal(log.time, t[keep])
    np.testing.assert_allclose(log["wheel_velocity"], math.pi * np.sin(t[keep]), rtol=1e-15)
    np.testing.assert_allclose(log["motor_torque"], t[keep], rtol=1e-15)
    np.testing.assert_allclose(log["rack_force"], 2000 * log.time, rtol=1e-12)  # kN, linear, interpolated
    assert log.metadata["channels"]["rack_force"]["unit"] == "kN"
    assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(200.0)
    assert log.metadata["reader"]["data_groups"] == 2


def test_canonical_channel_names_need_no_mapping(tmp_path):
    t = np.arange(100) * 1e-3
    g = Mf4Group(time=t, channels={"wheel_velocity": (np.sin(t), "rad/s"), "torsion_bar_torque": (t, "Nm"),
                                   "motor_torque": (t, "Nm")})  # fmt: skip
    log = read_log(write_mf4_log(tmp_path / "c.mf4", [g]))
    np.testing.assert_array_equal(log.time, t)
    assert log.metadata["time_base"]["mode"] == "shared"  # one group: its samples as they are


def test_a_wrong_unit_in_the_file(tmp_path):
    _, _, path = two_groups(tmp_path, unit="Nm")
    with pytest.raises(UnitError, match=r"channel 'SWA_Speed' \(data group 0\) \(channel 'wheel_velocity'\): unit 'Nm' measures torque"):
        read_log(path, mapping=MAP)


def test_a_name_in_two_groups_is_picked_by_group(tmp_path):
    t = np.arange(100) * 1e-3
    groups = [Mf4Group(time=t, channels={"X": (t, "Nm"), "W": (t, "rad/s")}),
              Mf4Group(time=t[::2], channels={"X": (2 * t[::2], "Nm")})]  # fmt: skip
    path = write_mf4_log(tmp_path / "d.mf4", groups)
    m = {"channels": {"wheel_velocity": "W", "torsion_bar_torque": "X", "motor_torque": "X@1"}}
    with pytest.raises(ChannelError, match=r"channel 'X' is in 2 data groups; write 'X@0' or 'X@1'"):
        read_log(path, mapping=m)
    m["channels"]["torsion_bar_torque"] = "X@0"
    log = read_log(path, mapping=m)
    np.testing.assert_allclose(log["motor_torque"], 2 * log["torsion_bar_torque"], rtol=1e-12)


def test_a_misspelt_channel(tmp_path):
    _, _, path = two_groups(tmp_path)
    m = {"channels": {**MAP["channels"], "motor_torque": "MotTorq"}}
    with pytest.raises(ChannelError, match=r"no channel 'MotTorq' \(the source of 'motor_torque' in <mapping>\); did you mean 'MotTrq'"):
        read_log(path, mapping=m)


@pytest.mark.parametrize("fraction", [0.05, 0.5, 0.97])
def test_truncated_files(tmp_path, fraction):
    _, _, path = two_groups(tmp_path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mf4"
    cut.write_bytes(data[: int(len(data) * fraction)])
    with pytest.raises(InputFileError) as err:
        read_log(cut, mapping=MAP)
    assert "truncated" in str(err.value) and str(err.value).startswith(str(cut))


def test_corrupt_and_foreign_files(tmp_path):
    _, _, path = two_groups(tmp_path)
    data = bytearray(path.read_bytes())
    data[64:68] = b"XXXX"  # the header block's id
    bad = tmp_path / "bad.mf4"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match="corrupt MDF file: no valid block at byte 64"):
        read_log(bad, mapping=MAP)
    foreign = tmp_path / "foreign.mf4"
    foreign.write_bytes(b"not an mdf file at all")
    with pytest.raises(InputFileError, match="not an MDF file"):
        read_log(foreign, mapping=MAP)
