"""Channel mapping files: a map like the README's example, the shorthand, and every kind of mistake."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epslog.errors import ChannelError, MappingError, UnitError
from epslog.io import read_log
from epslog.io.mapping import ChannelMap, as_mapping, load_mapping, parse_mapping
from epslog.testing.writers import write_csv_log

README_EXAMPLE = """
[channels]
time = { source = "Zeit", unit = "ms" }
wheel_velocity = { source = "SWA_Speed", unit = "deg/s" }
torsion_bar_torque = "TBT_Nm"                      # shorthand: source only, SI unit
motor_torque = { source = "/eps/motor.torque", unit = "mNm" }
rack_force = { source = "RackForce", unit = "kN" }
motor_velocity = { source = "MotSpd", unit = "rpm" }
"""


def write(tmp_path, text, name="map.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_the_readme_example_parses(tmp_path):
    m = load_mapping(write(tmp_path, README_EXAMPLE))
    assert m.get("time").source == "Zeit" and m.get("time").unit == "ms"
    assert m.get("torsion_bar_torque").source == "TBT_Nm" and m.get("torsion_bar_torque").unit is None
    assert m.get("motor_torque").source == "/eps/motor.torque"
    assert m.get("steering_angle") is None
    assert m.path == str(tmp_path / "map.toml")
    assert m.to_dict()["channels"]["rack_force"] == {"source": "RackForce", "unit": "kN", "scale": 1.0, "offset": 0.0}


def test_as_mapping_accepts_dicts_paths_and_maps(tmp_path):
    path = write(tmp_path, README_EXAMPLE)
    from_path = as_mapping(path)
    assert as_mapping(str(path)).channels == from_path.channels
    assert as_mapping(from_path) is from_path
    assert as_mapping({"channels": {"time": "t"}}).get("time").source == "t"
    assert as_mapping(None) is None
    with pytest.raises(TypeError):
        as_mapping(42)


@pytest.mark.parametrize(
    "text, message",
    [
        ("[channels]\nwheel_velocty = 'SWA'\n", "'wheel_velocty' is not a canonical channel; did you mean 'wheel_velocity'"),
        ("[channels]\nwheel_velocity = { sorce = 'SWA' }\n", "channel 'wheel_velocity': unknown key 'sorce'; did you mean 'source'"),
        ("[channels]\nwheel_velocity = { unit = 'deg/s' }\n", "'source' must be a non-empty string"),
        ("[channels]\nwheel_velocity = 3\n", "expected a source name or a table"),
        ("[channels]\nwheel_velocity = { source = 'S', scale = 0 }\n", "'scale' must not be zero"),
        ("[channels]\nwheel_velocity = { source = 'S', offset = 'x' }\n", "'offset' must be a finite number"),
        ("[channels]\nwheel_velocity = { source = 'S', unit = 5 }\n", "'unit' must be a string"),
        ("[chanels]\nwheel_velocity = 'S'\n", "unknown table 'chanels'"),
        ("[options]\n", "unknown table 'options'"),
        ("title = 'x'\n", "unknown table 'title'"),
        ("", "no [channels] table"),
        ("[channels\nwheel_velocity = 'S'\n", "not a valid TOML file"),
    ],
)
def test_mistakes_are_named(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(MappingError) as err:
        load_mapping(path)
    assert str(path) in str(err.value)
    assert message in str(err.value)
    assert "\n" not in str(err.value)


def test_units_are_checked_when_the_mapping_is_read(tmp_path):
    with pytest.raises(UnitError, match=r"channel 'rack_force'.*unknown unit 'kNN'; did you mean 'kN'"):
        load_mapping(write(tmp_path, "[channels]\nrack_force = { source = 'F', unit = 'kNN' }\n"))
    with pytest.raises(UnitError, match=r"unit 'rpm' measures angular velocity, but channel 'rack_force' is force"):
        load_mapping(write(tmp_path, "[channels]\nrack_force = { source = 'F', unit = 'rpm' }\n"))


def test_missing_and_unreadable_files(tmp_path):
    with pytest.raises(MappingError, match="no such mapping file"):
        load_mapping(tmp_path / "nope.toml")
    with pytest.raises(MappingError, match="is a folder, not a mapping file"):
        load_mapping(tmp_path)
    bad = tmp_path / "bin.toml"
    bad.write_bytes(b"\xff\xfe\x00")
    with pytest.raises(MappingError, match="not a text file"):
        load_mapping(bad)


def test_scale_offset_and_unit_reach_the_log(tmp_path):
    """raw * scale + offset in the unit, then SI: checked against plain numpy."""
    t = np.arange(200) / 100.0
    raw = np.linspace(0, 4000, 200)
    cols = {"t_ms": t * 1000, "SWA": raw, "TBT": np.cos(t), "MT": np.sin(t)}
    log_path = write_csv_log(tmp_path / "raw.csv", cols)
    mapping = parse_mapping({"channels": {
        "time": {"source": "t_ms", "unit": "ms"},
        "wheel_velocity": {"source": "SWA", "unit": "deg/s", "scale": 0.1, "offset": -200.0},
        "torsion_bar_torque": "TBT",
        "motor_torque": {"source": "MT", "unit": "mNm"},
    }})  # fmt: skip
    log = read_log(log_path, mapping=mapping)
    np.testing.assert_allclose(log.time, t, rtol=1e-15)
    np.testing.assert_allclose(log["wheel_velocity"], (raw * 0.1 - 200.0) * math.pi / 180, rtol=1e-14)
    np.testing.assert_allclose(log["motor_torque"], np.sin(t) / 1000, rtol=1e-15)
    np.testing.assert_array_equal(log["torsion_bar_torque"], np.cos(t))
    assert set(log.channels) == {"wheel_velocity", "torsion_bar_torque", "motor_torque"}  # only what is mapped
    assert log.metadata["channels"]["wheel_velocity"]["unit"] == "deg/s"
    assert log.metadata["mapping"] == "<mapping>"


def test_a_mapping_without_a_required_channel(tmp_path):
    log_path = write_csv_log(tmp_path / "x.csv", {"time": np.arange(3.0), "wheel_velocity": np.zeros(3),
                                                  "torsion_bar_torque": np.zeros(3), "motor_torque": np.zeros(3)})  # fmt: skip
    m = ChannelMap(channels=parse_mapping({"channels": {"wheel_velocity": "wheel_velocity"}}).channels, path="m.toml")
    with pytest.raises(ChannelError, match=r"required channel 'torsion_bar_torque' is not in the mapping m.toml"):
        read_log(log_path, mapping=m)
