"""The reader registry: every format entry wired everywhere, options refused clearly, ReadOptions itself."""

from __future__ import annotations

import json
import pickle
import shutil
import subprocess
import sys
from dataclasses import FrozenInstanceError

import numpy as np
import pytest

from epslog.batch.logs import collect_logs
from epslog.errors import EpslogError, InputFileError, MappingError
from epslog.io import SUFFIXES, ReadOptions, detect_format, open_source, read_log, read_table, suffixes
from epslog.io.info import describe_file
from epslog.io.options import FORMAT_OPTIONS
from epslog.io.registry import FORMATS, Format, format_named, resolve
from epslog.log import REQUIRED
from epslog.testing.writers import (
    McapTopic,
    Mf4Group,
    write_can_log,
    write_csv_log,
    write_mcap_log,
    write_mf4_log,
    write_parquet_log,
    write_rosbag1_log,
    write_rosbag2_log,
)

N = 200
TIME = np.arange(N) / 100.0
CHANNELS = {
    "wheel_velocity": np.sin(TIME),
    "torsion_bar_torque": np.cos(TIME),
    "motor_torque": 0.1 * TIME,
}


def _write_csv(path):
    return write_csv_log(path.with_suffix(".csv"), {"time": TIME, **CHANNELS})


def _write_parquet(path):
    return write_parquet_log(path.with_suffix(".parquet"), {"time": TIME, **CHANNELS})


def _mcap_writer(encoding):
    def write(path):
        topics = [
            McapTopic(topic="/eps/column", type_name="Column", time=TIME,
                      fields={k: CHANNELS[k] for k in ("wheel_velocity", "torsion_bar_torque")}),
            McapTopic(topic="/eps/motor", type_name="Motor", time=TIME,
                      fields={"motor_torque": CHANNELS["motor_torque"]}),
        ]  # fmt: skip
        return write_mcap_log(path.with_suffix(".mcap"), topics, encoding=encoding)

    return write


def _write_mf4(path):
    group = Mf4Group(time=TIME, channels={k: (v, "") for k, v in CHANNELS.items()}, comment="all")
    return write_mf4_log(path.with_suffix(".mf4"), [group])


def _bag_topics():
    return [
        McapTopic(topic="/eps/column", type_name="Column", time=TIME,
                  fields={k: CHANNELS[k] for k in ("wheel_velocity", "torsion_bar_torque")}),
        McapTopic(topic="/eps/motor_torque", type_name="std_msgs/msg/Float64", time=TIME,
                  fields={"data": CHANNELS["motor_torque"]}),
    ]  # fmt: skip


def _rosbag2_writer(storage):
    def write(path):
        return write_rosbag2_log(path.with_name(f"bag_{storage}"), _bag_topics(), storage=storage)

    return write


#: A DBC whose signals have the canonical names, each an IEEE double (no quantisation).
CANONICAL_DBC = """VERSION ""
NS_ :
BS_:
BU_: EPS
BO_ 16 VELOCITY: 8 EPS
 SG_ wheel_velocity : 0|64@1- (1,0) [0|0] "" EPS
BO_ 18 TORSION: 8 EPS
 SG_ torsion_bar_torque : 0|64@1- (1,0) [0|0] "" EPS
BO_ 2147483665 MOTOR: 8 EPS
 SG_ motor_torque : 0|64@1- (1,0) [0|0] "" EPS
SIG_VALTYPE_ 16 wheel_velocity : 2;
SIG_VALTYPE_ 18 torsion_bar_torque : 2;
SIG_VALTYPE_ 2147483665 motor_torque : 2;
"""


def _can_writer(kind):
    """A CAN trace of :data:`CANONICAL_DBC` (one standard and one extended ID), the DBC beside it as ``log.dbc``."""

    def write(path):
        from epslog.io.can.frames import Frames

        path.with_suffix(".dbc").write_text(CANONICAL_DBC)
        names = ("wheel_velocity", "torsion_bar_torque", "motor_torque")
        data = np.stack([CHANNELS[c] for c in names], axis=1).reshape(-1, 1).view(np.uint8)
        frames = Frames(time_ns=np.repeat(np.round(TIME * 1e9).astype(np.int64), 3),
                        ids=np.tile(np.uint32([16, 18, 17]), N),
                        extended=np.tile([False, False, True], N), bus=np.zeros(3 * N, np.int16), buses=["1"],
                        length=np.full(3 * N, 8, np.uint8), data=data, origin_ns=1_767_225_600_000_000_000)  # fmt: skip
        suffix = {"blf": ".blf", "asc": ".asc", "candump": ".log", "trc": ".trc"}[kind]
        return write_can_log(path.with_suffix(suffix), frames, kind=kind)

    return write


def _write_db3(path):
    bag = write_rosbag2_log(path.with_name("bag_db3"), _bag_topics(), storage="sqlite3")
    return next(bag.glob("*.db3"))


def _write_rosbag1(path):
    return write_rosbag1_log(path.with_suffix(".bag"), _bag_topics())


def _write_tdms(path):
    from epslog.testing.tdms import TdmsGroupData, write_tdms_log

    group = TdmsGroupData(name="EPS", increment=0.01, channels={k: (v, None) for k, v in CHANNELS.items()})
    return write_tdms_log(path.with_suffix(".tdms"), [group], segments=2)


def _mat_writer(version):
    """A MAT file of the canonical channels as flat variables, timed by its vector ``time``."""

    def write(path):
        from epslog.testing.matfiles import write_mat_v5, write_mat_v73

        variables = {"time": TIME, **CHANNELS}
        if version == "7.3":
            return write_mat_v73(path.with_suffix(".mat"), variables)
        return write_mat_v5(path.with_suffix(".mat"), variables, version=version)

    return write


#: For each format entry, the writers of small files of it with the canonical channel names.
WRITERS = {
    "csv": {"csv": _write_csv},
    "parquet": {"parquet": _write_parquet},
    "mcap": {f"mcap_{e}": _mcap_writer(e) for e in ("json", "protobuf", "ros2")},
    "mdf": {"mf4": _write_mf4},
    "rosbag2": {f"rosbag2_{s}": _rosbag2_writer(s) for s in ("sqlite3", "mcap")},
    "db3": {"db3": _write_db3},
    "rosbag1": {"rosbag1": _write_rosbag1},
    "tdms": {"tdms": _write_tdms},
    **{k: {k: _can_writer(k)} for k in ("blf", "asc", "candump", "trc")},
    "mat": {"mat_v4": _mat_writer("4"), "mat_v5": _mat_writer("5"), "mat_v73": _mat_writer("7.3")},
}


def _options(fmt, path):
    """The reading options a file of ``fmt`` needs: the DBC a CAN trace's writer put beside it."""
    dbc = path.with_suffix(".dbc")
    return {"dbc": (dbc,)} if "dbc" in fmt.takes and dbc.exists() else {}
CASES = [(fmt, kind, write) for fmt in FORMATS for kind, write in WRITERS.get(fmt.name, {"missing": None}).items()]


def test_every_format_has_a_writer_here():
    """A format added to the registry is added to this test too."""
    assert sorted(WRITERS) == sorted(f.name for f in FORMATS)


@pytest.mark.parametrize("fmt", FORMATS, ids=lambda f: f.name)
def test_every_entry_names_functions_that_exist(fmt):
    assert callable(resolve(fmt.opener)) and callable(resolve(fmt.describer))
    assert fmt.table_reader is None or callable(resolve(fmt.table_reader))
    assert format_named(fmt.name) is fmt


@pytest.mark.parametrize(("fmt", "kind", "write"), CASES, ids=[c[1] for c in CASES])
def test_every_entry_is_wired_everywhere(tmp_path, fmt, kind, write):
    path = write(tmp_path / "log")
    if path.is_dir():  # a ROS 2 bag: a directory with metadata.yaml, whatever its name
        assert detect_format(path) == fmt.name and not fmt.suffixes
    # by magic bytes: whatever the suffix
    if fmt.magic is not None:
        renamed = shutil.copy(path, tmp_path / "log.bin")
        assert detect_format(renamed) == fmt.name
    # by suffix: every suffix of the entry selects it, and batch looks for each in a folder
    folder = tmp_path / "folder"
    folder.mkdir()
    for suffix in fmt.suffixes:
        copy = shutil.copy(path, folder / f"log{suffix.upper() if suffix == fmt.suffixes[-1] else suffix}")
        assert detect_format(copy) == fmt.name
        assert SUFFIXES[suffix] == fmt.name and suffix in suffixes()
    if fmt.suffixes:
        found, errors = collect_logs([folder])
        assert not errors
        assert sorted(found) == sorted(str(p) for p in folder.iterdir())
    # read as a log: the canonical channels, the format in the metadata
    for copy in folder.iterdir():
        log = read_log(copy, **_options(fmt, path))
        assert set(REQUIRED) <= set(log.channels)
        assert log.metadata["format"] == fmt.name
        np.testing.assert_allclose(log["wheel_velocity"], CHANNELS["wheel_velocity"])
    # described for info, as text and JSON
    info = describe_file(path, **_options(fmt, path))
    first = info.to_text().splitlines()[0]
    assert first.startswith(f"{path}: {fmt.display}")
    assert json.loads(info.to_json())["format"] == fmt.name
    assert info.alignment is not None and info.problem is None
    # a raw table only for table formats
    if fmt.table_reader is None:
        with pytest.raises(InputFileError, match=f"an {fmt.display} file is not a table; use read_log"):
            read_table(path)
    else:
        assert set(CHANNELS) <= set(read_table(path).columns)


@pytest.mark.parametrize("fmt", [f for f in FORMATS if f.magic is not None], ids=lambda f: f.name)
def test_a_suffix_without_its_magic_bytes_is_refused(tmp_path, fmt):
    for suffix in fmt.suffixes:
        bad = tmp_path / f"bad{suffix}"
        bad.write_bytes(b"not this format at all")
        with pytest.raises(InputFileError) as err:
            detect_format(bad)
        assert str(err.value) == f"{bad}: {fmt.no_magic}"


def test_an_unknown_suffix_lists_the_known_ones(tmp_path):
    bad = tmp_path / "log.xyz"
    bad.write_text("time\n0\n")
    known = r"\(known: (\.\w+, )*\.csv, (\.\w+, )*\.mcap, "
    with pytest.raises(InputFileError, match=r"unknown log format '\.xyz' " + known):
        detect_format(bad)


REFUSALS = [(fmt, o.name) for fmt in FORMATS for o in FORMAT_OPTIONS if o.name not in fmt.takes]


@pytest.mark.parametrize(("fmt", "option"), REFUSALS, ids=[f"{f.name}-{o}" for f, o in REFUSALS])
def test_an_option_a_format_does_not_take_is_one_clear_error(tmp_path, fmt, option):
    path = next(iter(WRITERS[fmt.name].values()))(tmp_path / "log")
    takers = [f.display for f in FORMATS if option in f.takes]
    takers = ", ".join(takers[:-1]) + " and " + takers[-1] if len(takers) > 1 else takers[0]
    default = f"{fmt.display} files have no comment lines" if option == "comment" else f"{fmt.display} files do not take it"
    why = fmt.refusals.get(option, default)
    if option in ("time_source", "dbc", "can_channel"):
        kwargs = {"time_source": {"time_source": "header"}, "dbc": {"dbc": ("x.dbc",)},
                  "can_channel": {"can_channel": 1}}[option]  # fmt: skip
        error = EpslogError
        what = {"time_source": "a time source", "dbc": "a DBC", "can_channel": "a CAN channel"}[option]
        want = f"{path}: {what} applies to {takers} files; "
    elif option == "comment":
        kwargs, error = {"comment": ";"}, EpslogError
        want = f"{path}: a comment marker applies to {takers} files; "
    else:
        kwargs, error = {"mapping": {"channels": {"time": "time"}}}, MappingError
        want = f"a 'time' entry does not apply to {fmt.display} files, whose time is "
    for call in (read_log, describe_file, open_source):
        with pytest.raises(error) as err:
            call(path, **kwargs)
        message = str(err.value)
        assert want in message and "\n" not in message
        assert message.endswith(why)


def test_time_source_on_a_csv(tmp_path):
    path = _write_csv(tmp_path / "log")
    with pytest.raises(EpslogError) as err:
        read_log(path, ReadOptions(time_source="publish"))
    assert str(err.value) == (
        f"{path}: a time source applies to MCAP, ROS 2 bag, ROS 2 db3 and ROS 1 bag files; the time of a table is "
        "its 'time' column, "
        "or the column the mapping's 'time' entry names"
    )


def test_a_format_entry_checks_itself():
    with pytest.raises(ValueError, match="lower case with a leading dot"):
        Format(name="x", display="X", suffixes=("X",), opener="m:f", describer="m:g")
    with pytest.raises(ValueError, match="need the message"):
        Format(name="x", display="X", suffixes=(".x",), magic=b"X", opener="m:f", describer="m:g")
    with pytest.raises(ValueError, match="unknown reading option 'rate'"):
        Format(name="x", display="X", suffixes=(".x",), opener="m:f", describer="m:g", takes=frozenset({"rate"}))


# --- ReadOptions --------------------------------------------------------------------------------


def test_read_options_are_frozen_keyword_only_and_picklable():
    opts = ReadOptions(mapping="map.toml", rate=100.0, time_source="header", sort=True, fill="hold", gap_factor=3.0)
    assert pickle.loads(pickle.dumps(opts)) == opts
    with pytest.raises(FrozenInstanceError):
        opts.rate = 5.0
    with pytest.raises(TypeError):
        ReadOptions("map.toml")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"fill": "zero"}, "unknown fill policy 'zero' (choose from interpolate, hold)"),
        ({"rate": 0.0}, "the rate must be between 1 Hz and 1e+06 Hz, got 0.0"),
        ({"rate": float("inf")}, "the rate must be between 1 Hz and 1e+06 Hz, got inf"),
        ({"rate": "fast"}, "the rate must be between 1 Hz and 1e+06 Hz, got fast"),
        ({"gap_factor": 1.0}, "the gap factor must be greater than 1, got 1.0"),
    ],
)
def test_read_options_refuse_bad_values(kwargs, message):
    with pytest.raises(EpslogError) as err:
        ReadOptions(**kwargs)
    assert str(err.value) == message


def test_read_log_takes_options_and_overrides(tmp_path):
    path = _write_csv(tmp_path / "log")
    base = ReadOptions(rate=50.0)
    assert read_log(path, base).metadata["time_base"]["rate_hz"] == 50.0
    assert read_log(path, base, rate=25.0).metadata["time_base"]["rate_hz"] == 25.0
    assert read_log(path, **{"mapping": None, "rate": None, "time_source": None, "sort": False, "fill": None})
    for call in (read_log, describe_file):
        with pytest.raises(TypeError, match=rf"{call.__name__}\(\) got an unexpected keyword argument 'map'"):
            call(path, map="m.toml")
    with pytest.raises(TypeError, match="options must be a ReadOptions, not dict"):
        read_log(path, {"rate": 5.0})


def test_importing_the_reader_layer_imports_no_reader_library():
    code = (
        "import sys, epslog.io, epslog.io.registry, epslog.io.options\n"
        "names = ('pyarrow', 'asammdf', 'mcap', 'rerun', 'rerun_bindings', 'rosbags', 'apsw', 'epslog.outputs', 'can',\n"
        "         'cantools', 'nptdms', 'scipy', 'h5py')\n"
        "heavy = [m for m in names if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_the_reader_layer_imports_nothing_from_outputs():
    import ast
    from pathlib import Path

    import epslog.io

    root = Path(epslog.io.__file__).parent
    for path in root.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(node, ast.ImportFrom):
                assert "outputs" not in (node.module or ""), f"{path} imports {node.module}"
