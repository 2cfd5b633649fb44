"""Parameter files: the preset, overrides, eq. (2), and every kind of bad file."""

from __future__ import annotations

import pytest

from epslog.errors import ParameterError
from epslog.params import default_params, load_params


def write(tmp_path, text, name="p.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_preset_is_table_one():
    p = default_params()
    assert (p.plant.J_s, p.plant.I_c, p.plant.I_m, p.plant.m) == (0.039, 0.008, 0.0004, 4.7)
    assert (p.plant.d_s, p.plant.d_m, p.plant.k_s, p.plant.r_t, p.plant.r_m) == (0.6645, 0.08, 200.0, 0.0115, 18.0)
    assert (p.tyre.d, p.tyre.k) == (5000.0, 54000.0)


def test_J_t_is_eq_2():
    p = default_params().plant
    assert p.J_t == pytest.approx(0.008 + 18.0**2 * 0.0004 + 0.0115**2 * 4.7)
    assert p.J_t == pytest.approx(0.13822157)


def test_file_overrides_a_subset(tmp_path):
    path = write(tmp_path, "[plant]\nk_s = 180\n[observer]\nL1 = 70\n")
    p = load_params(path)
    assert p.plant.k_s == 180.0 and p.observer.L1 == 70.0
    base = default_params()
    assert p.plant.J_s == base.plant.J_s and p.observer.L2 == base.observer.L2
    assert p.source == str(path)


def test_round_trip_through_toml(tmp_path):
    p = load_params(write(tmp_path, "[plant]\nr_m = 16.5\n[observer]\nbeta = 0.05\n"))
    again = load_params(write(tmp_path, p.to_toml(), "again.toml"))
    assert again.to_dict() == p.to_dict()


@pytest.mark.parametrize(
    "text, message",
    [
        ("[plant]\nk_z = 1.0\n", "unknown key 'k_z' in [plant]; did you mean 'k_s'?"),
        ("[observr]\nL1 = 1.0\n", "unknown table [observr]; did you mean 'observer'"),
        ("[sensors.torsion_bar_torqe]\noffset = 0.1\n",
         "unknown channel [sensors.torsion_bar_torqe]; did you mean 'torsion_bar_torque'"),
        ("[sensors.motor_torque]\ndelai = 0.002\n", "unknown key 'delai' in [sensors.motor_torque]; did you mean 'delay'"),
        ("[sensors.motor_torque]\nresolution = 0\n", "'sensors.motor_torque.resolution' must be positive, got 0.0"),
        ("[sensors.motor_torque]\njitter = -1e-6\n", "'sensors.motor_torque.jitter' must not be negative"),
        ("[sensors]\nmotor_torque = 3\n", "'sensors.motor_torque' must be a table [sensors.motor_torque]"),
        ("[plant]\nJ_s = \"heavy\"\n", "'plant.J_s' must be a number, got 'heavy'"),
        ("[plant]\nJ_s = true\n", "'plant.J_s' must be a number, got True"),
        ("[plant]\nk_s = -200\n", "'plant.k_s' must be positive, got -200.0"),
        ("[observer]\nL1 = 0\n", "'observer.L1' must be positive, got 0.0"),
        ("[plant]\nm = nan\n", "'plant.m' must be finite"),
        ('preset = "none"\n[plant]\nJ_s = 0.04\n', "missing key 'd_s' in [plant]"),
        ('preset = "mini"\n', "'preset' must be \"paper\" or \"none\""),
        ("[plant\nJ_s = 1\n", "not valid TOML"),
        ("plant = 3\n", "'plant' must be a table"),
    ],
)
def test_bad_files_name_the_key_and_file(tmp_path, text, message):
    path = write(tmp_path, text)
    with pytest.raises(ParameterError) as info:
        load_params(path)
    assert message in str(info.value)
    assert str(path) in str(info.value)
    assert "\n" not in str(info.value)


def test_missing_file(tmp_path):
    with pytest.raises(ParameterError, match="parameter file not found"):
        load_params(tmp_path / "nope.toml")


def test_preset_none_with_complete_plant(tmp_path):
    plant = default_params().plant
    lines = [f"{k} = {v}" for k, v in default_params().to_dict()["plant"].items()]
    p = load_params(write(tmp_path, 'preset = "none"\n[plant]\n' + "\n".join(lines) + "\n"))
    assert p.plant == plant


def test_sensor_tables_round_trip_and_default_to_a_plain_recording(tmp_path):
    path = write(tmp_path, "[sensors.torsion_bar_torque]\noffset = -0.08\nresolution = 0.01\n"
                           "[sensors.motor_torque]\ndelay = 0.002\n")  # fmt: skip
    params = load_params(path)
    assert params.sensor("torsion_bar_torque").offset == -0.08
    assert params.sensor("torsion_bar_torque").resolution == 0.01
    assert params.sensor("motor_torque").delay == 0.002
    plain = params.sensor("wheel_velocity")
    assert (plain.offset, plain.delay, plain.resolution) == (0.0, 0.0, None)
    text = params.to_toml()
    assert "[sensors.torsion_bar_torque]" in text and "# Nm  what the sensor adds to the true value" in text
    again = load_params(write(tmp_path, text, name="again.toml"))
    assert again.sensors == params.sensors
    assert "[sensors" not in load_params(None).to_toml()  # the preset knows no sensor


def test_a_file_over_another_changes_only_the_sensor_keys_it_gives(tmp_path):
    from epslog.params import _build

    base = load_params(write(tmp_path, "[sensors.motor_torque]\ndelay = 0.002\nresolution = 0.001\n"))
    over = _build({"sensors": {"motor_torque": {"delay": 0.004}}}, base=base, source="x")
    assert over.sensor("motor_torque").delay == 0.004 and over.sensor("motor_torque").resolution == 0.001
