"""Units written beside the values: the estimate Parquet's field metadata, ``epslog params``' comments."""

from __future__ import annotations

import tomllib

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import UnitError
from epslog.io import read_log
from epslog.io.info import describe_file
from epslog.observers.estimates import Estimates
from epslog.params import PARAM_UNITS, load_params, with_kalman


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


@pytest.fixture(scope="module")
def sim(tmp_path_factory):
    from epslog.sim.files import simulate_file

    return simulate_file(tmp_path_factory.mktemp("units") / "sim.parquet", seed=3, duration=2.0).output


@pytest.mark.parametrize("lean", [True, False])  # written block by block, or whole (with a recording)
def test_the_estimate_parquet_carries_its_units(sim, tmp_path, lean):
    out = tmp_path / "e.parquet"
    args = ["estimate", sim, "-o", out] + ([] if lean else ["--rrd", tmp_path / "e.rrd"])
    assert run(*args).exit_code == 0
    schema = pq.read_schema(out)
    assert {f.name: (f.metadata or {}).get(b"unit", b"").decode() for f in schema} == Estimates.UNITS
    info = describe_file(out, mapping=None)  # what epslog's Parquet reader reads from the file
    assert {f.name: f.unit for f in info.groups[0].fields} == Estimates.UNITS


def test_a_round_trip_through_read_log_keeps_the_units(sim, tmp_path):
    out = tmp_path / "e.parquet"
    assert run("estimate", sim, "-o", out).exit_code == 0
    cmap = tmp_path / "map.toml"
    cmap.write_text('[channels]\nwheel_velocity = "shaft_velocity_est"\ntorsion_bar_torque = "driver_torque_est"\n'
                    'motor_torque = "driver_torque_est"\nrack_force = "rack_force_est"\n')  # fmt: skip
    log = read_log(out, mapping=cmap)
    units = {name: info["unit"] for name, info in log.metadata["channels"].items()}
    assert units == {"wheel_velocity": "rad/s", "torsion_bar_torque": "Nm", "motor_torque": "Nm", "rack_force": "N"}
    # the reader holds the file to its units: a torque column mapped as a velocity is refused
    cmap.write_text('[channels]\nwheel_velocity = "driver_torque_est"\ntorsion_bar_torque = "driver_torque_est"\n'
                    'motor_torque = "driver_torque_est"\n')  # fmt: skip
    with pytest.raises(UnitError, match="Nm"):
        read_log(out, mapping=cmap)


def test_the_simulated_log_carries_its_units(sim):
    schema = pq.read_schema(sim)
    assert (schema.field("rack_force").metadata, schema.field("wheel_velocity").metadata) == (
        {b"unit": b"N"}, {b"unit": b"rad/s"})  # fmt: skip


def _params_file(tmp_path, *args):
    r = run("params", *args)
    assert r.exit_code == 0
    path = tmp_path / "p.toml"
    path.write_text(r.output)
    return path, r.output


def test_params_writes_each_units_beside_its_key_and_loads_back_equal(tmp_path):
    path, text = _params_file(tmp_path)
    assert load_params(path).to_dict() == load_params().to_dict()
    data = tomllib.loads(text)
    for table, values in data.items():
        if isinstance(values, dict):
            for key in values:
                unit, _ = PARAM_UNITS[table][key]
                line = next(ln for ln in text.splitlines() if ln.startswith(f"{key} = "))
                assert line.split("#", 1)[1].split()[0] == unit.split()[0], line
    assert "L1 = 50.0" in text and "# Nm/s" in text and "# kg m^2" in text


def test_params_with_kalman_levels_set_loads_back_equal(tmp_path):
    given = with_kalman(load_params(), torque_noise=0.02, rack_force_q=1e4)
    mine = tmp_path / "mine.toml"
    mine.write_text(given.to_toml())
    path, text = _params_file(tmp_path, "--params", mine)
    assert load_params(path).to_dict() == given.to_dict()
    assert "torque_noise = 0.02" in text and "# wheel_velocity_noise = ..." in text  # the unset ones as comments


def test_params_explains_preset_in_the_file_and_its_help(tmp_path):
    _, text = _params_file(tmp_path)
    assert '"paper"' in text and '"none"' in text and "preset:" in text
    help_text = run("params", "--help").output
    assert '"paper"' in help_text and '"none"' in help_text and "Table I" in help_text
    # what the file says of "none" holds: a [plant] key left out is refused
    path = tmp_path / "cut.toml"
    path.write_text("\n".join(ln for ln in text.splitlines() if not ln.startswith("J_s")))
    r = run("params", "--params", path)
    assert r.exit_code == 3 and "missing key 'J_s' in [plant]" in r.output
