"""MATLAB .mat (v4, v5, v7.3): the shipped samples read as their Parquet original, each layout's names, objects
no Python reader decodes, damage."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import ChannelError, DataError, InputFileError
from epslog.io import ReadOptions, detect_format, open_source, read_log
from epslog.io.info import describe_file
from epslog.observers.run import estimate
from epslog.testing.matfiles import (
    MAT_EXAMPLES,
    MatObject,
    dspace_recording,
    simulink_structure,
    write_mat_v5,
    write_mat_v73,
)

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs" / "formats"
N = 401  # the slower vectors (every 2nd, 4th, 5th sample) end on the last sample
T = np.arange(N) / 200.0
W = {"wheel_velocity": np.sin(T), "torsion_bar_torque": np.cos(T), "motor_torque": 0.1 * T}
CANONICAL = {c: c for c in W}
WRITERS = {"4": lambda p, v, **kw: write_mat_v5(p, v, version="4", **kw), "5": write_mat_v5, "7.3": write_mat_v73}


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args])


def one_error(res, *needles):
    assert res.exit_code == 3, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.output
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


# --- the samples: the Parquet original's estimates ------------------------------------------------


@pytest.fixture(scope="module")
def parquet_original(params):
    log = read_log(SAMPLES / "testbed.parquet", mapping=SAMPLES / "testbed_parquet.toml")
    return log, estimate(log, params)


@pytest.mark.parametrize("key", list(MAT_EXAMPLES))
def test_each_sample_gives_the_estimates_of_the_parquet_original(key, params, parquet_original):
    ref_log, ref = parquet_original
    file, mapping = MAT_EXAMPLES[key]
    log = read_log(SAMPLES / file, mapping=SAMPLES / mapping)
    assert log.metadata["format"] == "mat"
    np.testing.assert_array_equal(log.time, ref_log.time)
    est = estimate(log, params)
    for q in ("driver_torque", "shaft_velocity", "rack_force", "kappa5"):
        want = getattr(ref, q)
        np.testing.assert_allclose(getattr(est, q), want, rtol=1e-6, atol=1e-6 * np.max(np.abs(want)), err_msg=q)
    # the units: from the map, or from the file (dSPACE's Unit fields, the map gives none)
    units = {c: info["unit"] for c, info in log.metadata["channels"].items()}
    assert units["wheel_velocity"] == "deg/s" and units["motor_torque"] == "mNm" and units["rack_force"] == "kN"


@pytest.mark.parametrize("key", ["mat_struct", "mat_dspace"])
def test_a_rack_force_at_200_hz_validates_as_the_full_rate_one(key):
    """The validate reference, sampled at 1/5 of the rate and interpolated: its metrics within 2 %."""
    from epslog.api import validate_file

    ref = validate_file(SAMPLES / "testbed.parquet", read=ReadOptions(mapping=SAMPLES / "testbed_parquet.toml"))
    file, mapping = MAT_EXAMPLES[key]
    got = validate_file(SAMPLES / file, read=ReadOptions(mapping=SAMPLES / mapping))
    want, have = ref.to_dict()["quantities"], got.to_dict()["quantities"]
    for metric in ("rmse", "mae", "r2"):
        assert have["rack_force"][metric] == pytest.approx(want["rack_force"][metric], rel=0.02), metric
        assert have["driver_torque"][metric] == pytest.approx(want["driver_torque"][metric], rel=1e-6), metric
    assert got.to_dict()["quantities"]["rack_force"]["n"] == want["rack_force"]["n"]


def test_info_lists_variables_signals_rasters_units_and_lengths():
    res = run("info", SAMPLES / "mat_dspace.mat", "--map", SAMPLES / "mat_dspace.toml", "--json")
    assert res.exit_code == 0, res.output
    report = json.loads(res.output)
    assert report["format"] == "mat" and report["details"]["version"] == "5"
    rasters = {g["name"]: g for g in report["groups"] if g["kind"] == "raster"}
    assert {n: g["clock"]["samples"] for n, g in rasters.items()} == {"eps_rec.X(1)": 3001, "eps_rec.X(2)": 601}
    assert rasters["eps_rec.X(2)"]["clock"]["rate_hz"] == pytest.approx(200, rel=0.01)
    fields = {f["name"]: f for g in rasters.values() for f in g["fields"]}
    assert fields["Model Root/Testbed/Rack/RackForce"]["unit"] == "kN"
    assert "'RackForce'" in fields["Model Root/Testbed/Rack/RackForce"]["note"]
    text = run("info", SAMPLES / "mat_simulink.mat", "--map", SAMPLES / "mat_simulink.toml").output
    assert text.splitlines()[0].startswith(f"{SAMPLES / 'mat_simulink.mat'}: MATLAB 5.0 MAT-file, 2 variables: "
                                           "Simulink structure with time 'eps_log'")  # fmt: skip
    assert "structure with time rack_log (Simulink, block 'eps_rig/Rack Scope')" in text
    assert "601 samples, 0 to 2.99999 s, 200.016 Hz" in text
    assert "time vector 'Time'" in run("info", SAMPLES / "mat_v73.mat", "--map", SAMPLES / "mat_flat.toml").output


# --- versions and naming rules --------------------------------------------------------------------


@pytest.mark.parametrize("version", ["4", "5", "7.3"])
@pytest.mark.parametrize("oned_as", ["row", "column"])
def test_flat_variables_rows_or_columns_timed_by_t(tmp_path, version, oned_as):
    path = WRITERS[version](tmp_path / "flat.mat", {"t": T, **W, "note": "rig 3"} if version != "4" else {"t": T, **W},
                            oned_as=oned_as)  # fmt: skip
    assert detect_format(path) == "mat"
    log = read_log(path)  # the canonical names need no map
    np.testing.assert_array_equal(log.time, T)
    for c, v in W.items():
        np.testing.assert_array_equal(log[c], v)
    assert log.metadata["reader"]["version"] == version


def test_the_maps_time_entry_with_its_unit_and_a_matrix_of_columns(tmp_path):
    data = np.column_stack([1000 * T, W["wheel_velocity"], W["torsion_bar_torque"], W["motor_torque"]])
    path = write_mat_v5(tmp_path / "array.mat", {"data": data, "rows": data.T.copy()})
    m = {"channels": {"time": {"source": "data(:,1)", "unit": "ms"}, "wheel_velocity": "data(:,2)",
                      "torsion_bar_torque": "rows(3,:)", "motor_torque": "data(:,4)"}}  # fmt: skip
    log = read_log(path, mapping=m)
    np.testing.assert_allclose(log.time, T, rtol=1e-15)
    np.testing.assert_array_equal(log["torsion_bar_torque"], W["torsion_bar_torque"])
    assert log.metadata["time"]["label"] == "time vector 'data(:,1)' (the mapping's time)"
    with pytest.raises(ChannelError, match=r"no time vector 'dat\(:,1\)' \(the source of 'time' in <mapping>\); "
                                           r"did you mean 'data\(:,1\)'"):  # fmt: skip
        read_log(path, mapping={"channels": {**m["channels"], "time": "dat(:,1)"}})


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_structs_nested_and_in_arrays_each_timed_by_its_nearest_time(tmp_path, version):
    slow = T[::4]
    rig = {"time": T, "column": {"SWA": W["wheel_velocity"], "TBT": W["torsion_bar_torque"]},
           "motor": [{"Trq": W["motor_torque"]}, {"Trq": 2 * W["motor_torque"]}],
           "rack": {"time": slow, "Force": 3 * slow}}  # fmt: skip
    path = WRITERS[version](tmp_path / "rig.mat", {"rig": rig})
    m = {"channels": {"wheel_velocity": "rig.column.SWA", "torsion_bar_torque": "rig.column.TBT",
                      "motor_torque": "rig.motor(2).Trq", "rack_force": {"source": "rig.rack.Force", "unit": "kN"}}}
    log = read_log(path, mapping=m)
    np.testing.assert_array_equal(log.time, T)
    np.testing.assert_array_equal(log["motor_torque"], 2 * W["motor_torque"])
    np.testing.assert_allclose(log["rack_force"], 3000 * T, rtol=1e-12)  # linear: interpolation exact
    assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(50)
    with open_source(path, mapping=m) as src:
        assert src.names() == ["rig.column.SWA", "rig.column.TBT", "rig.motor(1).Trq", "rig.motor(2).Trq",
                               "rig.rack.Force"]  # fmt: skip
        assert [g.clock.label for g in src.groups(5.0)] == ["time vector 'rig.time'", "time vector 'rig.rack.time'"]


def test_a_signal_without_a_time_of_its_length(tmp_path):
    path = write_mat_v5(tmp_path / "x.mat", {"t": T, **W, "late": np.ones(N - 1)})
    with pytest.raises(DataError, match=r"x.mat: variable 'late' has no time: no vector t, time or Time with as many "
                                        r"samples in its struct or above it; name the time vector in the map"):  # fmt: skip
        read_log(path, mapping={"channels": {**CANONICAL, "rack_force": "late"}})
    path = write_mat_v5(tmp_path / "y.mat", {"stamp": T, **W, "late": np.ones(N - 1)})
    with pytest.raises(DataError, match=r"variable 'late' has 400 samples and its time 'stamp' 401; name the time"):
        read_log(path, mapping={"channels": {"time": "stamp", **CANONICAL, "rack_force": "late"}})


def _simulink(version, tmp_path):
    eps = simulink_structure(T, [("steer", np.column_stack([W["wheel_velocity"], -W["wheel_velocity"]])),
                                 ("TBT", W["torsion_bar_torque"]), ("", W["motor_torque"])], block="m/To Workspace")
    other = simulink_structure(T[::2], [("TBT", 5 * T[::2]), ("Force", T[::2])], block="m/Scope")
    return WRITERS[version](tmp_path / "sim.mat", {"eps_log": eps, "scope": other})


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_simulink_structures_with_time(tmp_path, version):
    path = _simulink(version, tmp_path)
    m = {"channels": {"wheel_velocity": "eps_log.steer(1)", "steering_angle": "steer(2)",
                      "torsion_bar_torque": "eps_log.TBT", "motor_torque": "eps_log.signals(3).values",
                      "rack_force": "Force"}}  # fmt: skip
    log = read_log(path, mapping=m)
    np.testing.assert_array_equal(log["steering_angle"], -W["wheel_velocity"])
    np.testing.assert_array_equal(log["motor_torque"], W["motor_torque"])
    np.testing.assert_allclose(log["rack_force"], T, rtol=1e-12)
    with open_source(path) as src:
        assert src.names()[:4] == ["eps_log.steer(1)", "eps_log.steer(2)", "eps_log.TBT",
                                   "eps_log.signals(3).values"]  # fmt: skip
        assert "eps_log.signals(1).values(:,2)" in src.names() and "steer(1)" in src.names()
    # TBT is the label of a signal of both structures: alone, it names neither
    with pytest.raises(ChannelError, match=r"signal 'TBT' could be any of eps_log.TBT, scope.TBT; name one in the map"):
        read_log(path, mapping={"channels": {**m["channels"], "torsion_bar_torque": "TBT"}})


def test_a_structure_saved_without_time(tmp_path):
    eps = simulink_structure(T, [("y", T)], block="m/To Workspace")
    eps["time"] = np.zeros((0, 0))
    path = write_mat_v5(tmp_path / "s.mat", {"eps": eps, **W, "t": T})
    with pytest.raises(DataError, match="'eps.time' is empty: the structure was saved without time; log it as "
                                        "'Structure With Time'"):  # fmt: skip
        read_log(path, mapping={"channels": {**CANONICAL, "rack_force": "eps.y"}})


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_dspace_recordings(tmp_path, version):
    slow = T[::5]
    rec = dspace_recording(
        [("Periodic Task 1", T), ("Periodic Task 5", slow)],
        [("Model Root/EPS/Sensors/SWA_Speed", np.degrees(W["wheel_velocity"]), "deg/s", 1),
         ("Model Root/EPS/Sensors/TBT", W["torsion_bar_torque"], "Nm", 1),
         ("Model Root/EPS/Motor/Trq", 1000 * W["motor_torque"], "mNm", 1),
         ("Model Root/Rack/Force", slow, "kN", 2), ("Model Root/Other/TBT", slow, "Nm", 2)])  # fmt: skip
    for y in rec["Y"]:
        del y["XIndex"]  # on the raster its Raster names
    path = WRITERS[version](tmp_path / "rec.mat", {"rec": rec})
    m = {"channels": {"wheel_velocity": "SWA_Speed", "torsion_bar_torque": "Model Root/EPS/Sensors/TBT",
                      "motor_torque": "Trq", "rack_force": "rec.Y(4)"}}  # fmt: skip
    log = read_log(path, mapping=m)
    np.testing.assert_allclose(log["wheel_velocity"], W["wheel_velocity"], rtol=1e-14)  # the file's deg/s
    np.testing.assert_allclose(log["motor_torque"], W["motor_torque"], rtol=1e-14)  # the file's mNm
    np.testing.assert_allclose(log["rack_force"], 1000 * T, rtol=1e-12)  # kN, on raster 2 (50 Hz)
    assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(40)
    with pytest.raises(ChannelError, match=r"signal 'TBT' could be any of Model Root/EPS/Sensors/TBT, "
                                           r"Model Root/Other/TBT"):  # fmt: skip
        read_log(path, mapping={"channels": {**m["channels"], "torsion_bar_torque": "TBT"}})


def test_the_same_variables_in_v5_and_v73_give_the_same_signals(tmp_path):
    variables = {"rig": {"time": T, "a": {"b": T**2}, "arr": [{"x": T}, {"x": -T}], "cell": [T, "text"]},
                 "t": T, "m": np.column_stack([T, 2 * T])}  # fmt: skip
    sources = [open_source(WRITERS[v](tmp_path / f"v{v}.mat", variables)) for v in ("5", "7.3")]
    try:
        v5, v73 = sources
        names = v5.names()  # HDF5 lists the variables by name, v5 in the file's order; a struct's fields in theirs
        assert sorted(v73.names()) == sorted(names) and "rig.arr(2).x" in names and "m(:,2)" in names
        for a, b in zip(v5.signals(names), v73.signals(names)):
            np.testing.assert_array_equal(a.values, b.values)
            np.testing.assert_array_equal(a.clock.time, b.clock.time)
        others = [{f.name: f.type for g in s.groups(5.0) if g.kind == "other" for f in g.fields} for s in sources]
        assert others[0] == others[1] == {"rig.cell": "1x2 cell"}
    finally:
        for s in sources:
            s.close()


def _scipy_test_data() -> Path:
    import scipy.io.matlab

    return Path(scipy.io.matlab.__file__).parent / "tests" / "data"


@pytest.mark.skipif(not (_scipy_test_data() / "testhdf5_7.4_GLNX86.mat").exists(), reason="scipy without its tests")
def test_files_matlab_itself_wrote():
    """The MAT files of scipy's tests that MATLAB wrote: a v7.3 (HDF5) file of MATLAB 7.4, v5 nested structs."""
    data = _scipy_test_data()
    with open_source(data / "testhdf5_7.4_GLNX86.mat") as src:
        assert src.version == "7.3" and src.names() == ["testdouble"]
        np.testing.assert_allclose(src.catalogue.entry("testdouble").vector.values(), np.linspace(0, 2 * np.pi, 9))
    with open_source(data / "teststructnest_7.4_GLNX86.mat") as src:
        assert src.catalogue.others == [("teststructnest.one", "1x1 uint8"), ("teststructnest.two.three", "char")]


# --- objects no Python reader decodes -------------------------------------------------------------


@pytest.mark.parametrize("version", ["5", "7.3"])
def test_a_timeseries_object_is_one_line_with_how_to_export_it(tmp_path, version):
    path = WRITERS[version](tmp_path / "ts.mat", {"t": T, **W, "ts": MatObject("timeseries")})
    log = read_log(path)  # the arrays beside it read as ever
    assert set(W) <= set(log.channels)
    with pytest.raises(ChannelError) as err:
        read_log(path, mapping={"channels": {**CANONICAL, "rack_force": "ts.Data"}})
    assert str(err.value) == (f"{path}: variable 'ts' is a MATLAB timeseries object, which no Python reader decodes; "
                              "in MATLAB, save its time and values as arrays (t = ts.Time; x = ts.Data; save('f.mat', "
                              "'t', 'x', '-v7')) or log the signals in the 'Structure With Time' format")  # fmt: skip
    info = describe_file(path)
    (obj,) = [g for g in info.groups if g.kind == "object"]
    assert obj.name == "ts" and "no Python reader decodes" in obj.description
    assert "undecoded objects: ts (timeseries)" in info.to_text().splitlines()[0]


def test_a_file_of_a_dataset_object_alone_says_so(tmp_path):
    path = write_mat_v5(tmp_path / "out.mat", {"logsout": MatObject("Simulink.SimulationData.Dataset")})
    one_error(run("estimate", path, "-o", tmp_path / "e.csv"),
              f"{path}: variable 'logsout' is a MATLAB Simulink.SimulationData.Dataset object",
              "take each element's timeseries (ts = ds{1}.Values)")  # fmt: skip
    assert not (tmp_path / "e.csv").exists()


# --- what is not a MAT file, and damage -----------------------------------------------------------


def test_an_hdf5_file_that_is_not_a_mat_file(tmp_path):
    import h5py

    plain = tmp_path / "plain.mat"
    with h5py.File(plain, "w") as f:
        f["x"] = T
    one_error(run("info", plain), f"{plain}: an HDF5 file, not a MAT file")
    path = write_mat_v73(tmp_path / "blocked.mat", {"t": T}, header=b"my own user block".ljust(512, b"\0"))
    one_error(run("info", path), "an HDF5 file, not a MAT file: its 512-byte user block holds no 'MATLAB 7.3")


def test_a_file_that_is_no_mat_file_of_any_version(tmp_path):
    bad = tmp_path / "notes.mat"
    bad.write_text("these are my notes, not a MAT file\n" * 4)
    one_error(run("info", bad), f"{bad}: not a MAT file: no MATLAB 5.0 or 7.3 header, and no version 4 matrix "
                                "header either")  # fmt: skip
    empty = tmp_path / "empty.mat"
    empty.write_bytes(b"")
    assert run("info", empty).exit_code == 3


@pytest.mark.parametrize("name", ["mat_v4.mat", "mat_simulink.mat", "mat_dspace.mat", "mat_v73_struct.mat"])
@pytest.mark.parametrize("fraction", [0.003, 0.3, 0.9])
def test_a_cut_file_is_one_error_naming_it(tmp_path, name, fraction):
    data = (SAMPLES / name).read_bytes()
    cut = tmp_path / name
    cut.write_bytes(data[: int(len(data) * fraction)])
    mapping = SAMPLES / MAT_EXAMPLES[name.removesuffix(".mat")][1]
    with pytest.raises(InputFileError) as err:
        read_log(cut, mapping=mapping)
    assert str(err.value).startswith(f"{cut}: ") and "\n" not in str(err.value)
    assert "cut short" in str(err.value) or "corrupt" in str(err.value), str(err.value)


def test_references_shared_or_in_a_cycle_are_read_once(tmp_path):
    """A corrupt v7.3 file whose cells refer to each other (a chain of cells of two references to the next,
    the last back to the first) would be 2**depth values followed naively."""
    import h5py

    path = write_mat_v73(tmp_path / "cells.mat", {"t": T, **W, "c": [0.0] * 2})
    with h5py.File(path, "r+") as f:
        chain = [f.create_dataset(f"#refs#/chain{k}", shape=(2, 1), dtype=h5py.ref_dtype) for k in range(40)]
        for k, ds in enumerate(chain):
            ds.attrs["MATLAB_class"] = np.bytes_("cell")
            ds[0, 0] = ds[1, 0] = chain[(k + 1) % len(chain)].ref
        f["c"][0, 0] = chain[0].ref
    log = read_log(path)
    assert set(W) <= set(log.channels)
    others = {f.name: f.type for g in describe_file(path).groups if g.kind == "other" for f in g.fields}
    assert others == {"c": "1x2 cell"}


def test_scipy_and_h5py_are_imported_only_to_read_a_mat_file():
    code = ("import sys; import epslog.cli, epslog.io.mat, epslog.io.registry; "
            "print(sorted(m for m in ('scipy', 'h5py') if m in sys.modules))")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"
