"""ROS bags: a ROS 2 bag directory (sqlite3 and MCAP storage), a lone .db3 and a ROS 1 bag read as the Parquet
original does; standard and custom message types, header stamps, and every bad bag as one `Error:` line."""

from __future__ import annotations

import shutil
import sqlite3

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import ChannelError, DataError, InputFileError
from epslog.io import detect_format, open_source, read_log
from epslog.observers import estimate
from epslog.testing.writers import (
    MEASURED,
    McapTopic,
    quantized_time,
    write_examples,
    write_rosbag1_log,
    write_rosbag2_log,
)

BAGS = ("rosbag2_db3", "rosbag2_mcap", "rosbag1")


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def one_error_line(res, *needles):
    """The CLI failed with exit code 3 and one `Error:` line holding each of ``needles``."""
    assert res.exit_code == 3, res.output
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.output
    assert "Traceback" not in res.output
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def rel_rms(a, b):
    """RMS of ``a - b`` relative to the RMS of ``b``."""
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.sqrt(np.mean(b**2)))


@pytest.fixture(scope="module")
def files(tmp_path_factory, short_log):
    folder = tmp_path_factory.mktemp("bags")
    return write_examples(folder, {c: short_log[c] for c in MEASURED}, time=quantized_time(short_log.time),
                          rates={"/testbed/rack": 5}, formats=("parquet", *BAGS))  # fmt: skip


def lone_db3(files):
    return next(files["rosbag2_db3"][0].glob("*.db3"))


def assert_same_estimates(log, ref, params, what):
    """T_d and omega_t of ``log`` equal those of ``ref`` to 1e-6 relative RMS (on the same samples)."""
    np.testing.assert_allclose(log.time, ref.time, rtol=0, atol=1e-12, err_msg=what)
    est, want = estimate(log, params), estimate(ref, params)
    for q in ("driver_torque", "shaft_velocity"):
        assert rel_rms(getattr(est, q), getattr(want, q)) <= 1e-6, (what, q)


# --- the same recording in every bag ------------------------------------------------------------


def test_every_bag_gives_the_estimates_of_the_parquet_original(files, params):
    ref = read_log(files["parquet"][0], mapping=files["parquet"][1])
    cases = {fmt: files[fmt] for fmt in BAGS}
    cases["db3"] = (lone_db3(files), files["rosbag2_db3"][1])
    for what, (path, mapping) in cases.items():
        log = read_log(path, mapping=mapping)
        assert log.metadata["format"] == ("db3" if what == "db3" else what.split("_")[0])
        assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(200, rel=0.01)
        assert_same_estimates(log, ref, params, what)


def test_a_bag_directory_is_detected_by_its_metadata_and_a_plain_folder_is_not(files, tmp_path):
    assert detect_format(files["rosbag2_db3"][0]) == "rosbag2"
    assert detect_format(files["rosbag2_mcap"][0]) == "rosbag2"
    assert detect_format(lone_db3(files)) == "db3"
    assert detect_format(files["rosbag1"][0]) == "rosbag1"
    # the MCAP storage file on its own is an MCAP file, read by the MCAP reader
    assert detect_format(next(files["rosbag2_mcap"][0].glob("*.mcap"))) == "mcap"
    folder = tmp_path / "not_a_bag"
    folder.mkdir()
    (folder / "x.db3").write_bytes(b"")
    one_error_line(run("info", folder), f"{folder}: is a directory, not a log file")


def test_the_sample_bags_are_read_with_the_mcap_mapping():
    from conftest import SAMPLE_LOGS

    formats = SAMPLE_LOGS / "formats"
    ref = read_log(formats / "ros2.mcap", mapping=formats / "mcap.toml")
    for name in ("ros2_sqlite3", "ros2_mcap", "ros1.bag"):
        log = read_log(formats / name, mapping=formats / "mcap.toml")
        np.testing.assert_array_equal(log.time, ref.time, err_msg=name)
        for channel in MEASURED:
            np.testing.assert_array_equal(log[channel], ref[channel], err_msg=f"{name} {channel}")


# --- standard messages, header stamps -----------------------------------------------------------

STANDARD_MAP = {"channels": {
    "wheel_velocity": "/eps/wheel.twist.angular.z",
    "torsion_bar_torque": "/eps/joint_states.effort[0]",
    "motor_torque": "/eps/motor_torque",
    "motor_velocity": "/eps/joint_states.velocity[1]",
}}  # fmt: skip
STAMPED_MAP = {"channels": {**STANDARD_MAP["channels"], "motor_torque": "/eps/joint_states.effort[0]"}}


def standard_topics(short_log, latency: float = 0.0):
    """The measured channels as standard messages; each received ``latency`` [s] after its header stamp."""
    t = quantized_time(short_log.time)
    recv = quantized_time(t + latency)
    ch = {c: short_log[c] for c in MEASURED}
    return [
        McapTopic(topic="/eps/wheel", type_name="geometry_msgs/msg/TwistStamped", time=recv, stamp=t,
                  fields={"twist.angular.z": ch["wheel_velocity"]}),
        McapTopic(topic="/eps/joint_states", type_name="sensor_msgs/msg/JointState", time=recv, stamp=t,
                  fields={"effort[0]": ch["torsion_bar_torque"], "velocity[1]": ch["motor_velocity"],
                          "position[0]": ch["steering_angle"]}),
        McapTopic(topic="/eps/motor_torque", type_name="std_msgs/msg/Float64", time=t,
                  fields={"data": ch["motor_torque"]}),
    ]  # fmt: skip


def write_bag(kind, path, topics):
    if kind == "rosbag1":
        return write_rosbag1_log(path.with_suffix(".bag"), topics)
    return write_rosbag2_log(path, topics, storage="mcap" if kind == "rosbag2_mcap" else "sqlite3")


@pytest.mark.parametrize("kind", BAGS)
def test_standard_messages_give_the_estimates_of_the_parquet_original(tmp_path, short_log, params, kind):
    ref = read_log(write_examples(tmp_path, {c: short_log[c] for c in MEASURED}, time=quantized_time(short_log.time),
                                  formats=("canonical_csv",))["canonical_csv"][0])  # fmt: skip
    path = write_bag(kind, tmp_path / "std", standard_topics(short_log))
    log = read_log(path, mapping=STANDARD_MAP)
    assert_same_estimates(log, ref, params, kind)
    np.testing.assert_allclose(log["motor_velocity"], ref["motor_velocity"], rtol=1e-12)


@pytest.mark.parametrize("kind", BAGS)
def test_time_source_header_takes_the_header_stamps(tmp_path, short_log, params, kind):
    """Received 5 ms late: the receive times are shifted, the header stamps are the recording's."""
    ref = read_log(write_examples(tmp_path, {c: short_log[c] for c in MEASURED}, time=quantized_time(short_log.time),
                                  formats=("canonical_csv",))["canonical_csv"][0])  # fmt: skip
    mapping = STAMPED_MAP
    path = write_bag(kind, tmp_path / "late", standard_topics(short_log, latency=0.005)[:2])
    src = open_source(path, time_source="header")
    try:
        sig = src.signals(["/eps/wheel.twist.angular.z"])[0]
        np.testing.assert_allclose(sig.clock.time, ref.time - ref.time[0], rtol=0, atol=1e-12)
        assert "stamp 'header.stamp'" in sig.clock.label
    finally:
        src.close()
    by_log = open_source(path)
    try:
        first = by_log.bag.start_ns
        stamps = by_log.signals(["/eps/wheel.header.stamp.sec"])[0]
        assert stamps.clock.time[0] == 0.0 and first is not None
    finally:
        by_log.close()
    out = tmp_path / "est.parquet"
    res = run("estimate", path, "--map", write_map(tmp_path, mapping), "--time-source", "header", "-o", out)
    assert res.exit_code == 0, res.output
    res = run("estimate", path, "--map", write_map(tmp_path, mapping), "--time-source", "publish", "-o", out)
    one_error_line(res, "stores one time per message", "log, header or a field path")
    no_header = write_bag(kind, tmp_path / "plain", standard_topics(short_log)[2:])
    with pytest.raises(ChannelError, match=r"topic '/eps/motor_torque' \(std_msgs/msg/Float64\) has no header stamp"):
        read_log(no_header, mapping={"channels": {c: "/eps/motor_torque" for c in
                                                  ("wheel_velocity", "torsion_bar_torque", "motor_torque")}},
                 time_source="header")  # fmt: skip


def write_map(folder, mapping):
    lines = ["[channels]"] + [f'{k} = "{v}"' for k, v in mapping["channels"].items()]
    path = folder / "map.toml"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_a_time_field_path_and_an_array_element_out_of_range(tmp_path, short_log):
    path = write_bag("rosbag2_db3", tmp_path / "std", standard_topics(short_log, latency=0.002))
    by_field = read_log(path, mapping=STAMPED_MAP, time_source="header.stamp")
    by_header = read_log(path, mapping=STAMPED_MAP, time_source="header")
    np.testing.assert_array_equal(by_field.time, by_header.time)
    with pytest.raises(ChannelError) as err:
        read_log(path, mapping=STAMPED_MAP, time_source="header.stamps")
    assert str(err.value).startswith(f"{path}: topic '/eps/wheel' (geometry_msgs/msg/TwistStamped) has no time "
                                     "field 'header.stamps'; did you mean 'header.stamp.sec'")  # fmt: skip
    with pytest.raises(DataError) as err:
        read_log(path, mapping={"channels": {**STANDARD_MAP["channels"],
                                             "torsion_bar_torque": "/eps/joint_states.effort[3]"}})  # fmt: skip
    assert str(err.value) == f"{path}: '/eps/joint_states.effort[3]' has no such element in message 1 of the topic"


# --- custom types: the definitions stored in the bag --------------------------------------------


def test_a_custom_type_is_read_from_the_definition_stored_in_the_bag(files):
    for fmt in BAGS:
        path, mapping = files[fmt]
        res = run("info", path, "--map", mapping)
        assert res.exit_code == 0, res.output
        assert "topic /eps/column (eps_msgs/msg/Column (definition stored in the bag), 3001 messages)" in res.output


def test_without_stored_definitions_standard_types_still_read_custom_ones_fail_clearly(tmp_path, short_log, files):
    column = McapTopic(topic="/eps/column", type_name="Column", time=quantized_time(short_log.time),
                       fields={"wheel_velocity": short_log["wheel_velocity"]})  # fmt: skip
    topics = [*standard_topics(short_log), column]
    bag = write_rosbag2_log(tmp_path / "bag", topics)
    db3 = next(bag.glob("*.db3"))
    with sqlite3.connect(db3) as db:  # an older recorder stored no definitions
        db.execute("DELETE FROM message_definitions")
    log = read_log(db3, mapping=STANDARD_MAP)
    assert log.metadata["reader"]["topics"]["/eps/wheel"]["definition"] == "standard"
    res = run("info", db3, "--map", write_map(tmp_path, STANDARD_MAP))
    assert res.exit_code == 0, res.output
    assert "geometry_msgs/msg/TwistStamped (standard type)" in res.output
    assert "eps_msgs/msg/Column (neither defined in the bag nor a standard ROS message)" in res.output
    bad = {"channels": {**STANDARD_MAP["channels"], "wheel_velocity": "/eps/column.wheel_velocity"}}
    res = run("estimate", db3, "--map", write_map(tmp_path, bad), "-o", tmp_path / "o.parquet")
    one_error_line(res, f"{db3}: topic '/eps/column': message type 'eps_msgs/msg/Column' is neither defined")


# --- info ---------------------------------------------------------------------------------------


@pytest.mark.parametrize("fmt", [*BAGS, "db3"])
def test_info_names_the_bag_kind_topics_types_counts_rates_and_fields(files, fmt):
    path, mapping = files["rosbag2_db3"] if fmt == "db3" else files[fmt]
    if fmt == "db3":
        path = lone_db3(files)
    res = run("info", path, "--map", mapping)
    assert res.exit_code == 0, res.output
    first = res.output.splitlines()[0]
    want = {
        "rosbag2_db3": f"{path}: ROS 2 bag (sqlite3 storage, 1 file: ros2_sqlite3.db3",
        "rosbag2_mcap": f"{path}: ROS 2 bag (mcap storage, 1 file: ros2_mcap.mcap",
        "rosbag1": f"{path}: ROS 1 bag (V2.0, ",
        "db3": f"{path}: ROS 2 db3 file (sqlite3 storage, read without its bag directory)",
    }[fmt]
    assert first.startswith(want), first
    assert "3 topics, 6603 messages, starts 2026-01-01T00:00:00+00:00" in first
    assert "topic /testbed/rack (eps_msgs/msg/Rack (definition stored in the bag), 601 messages)" in res.output
    assert "601 samples, 0 to 2.99" in res.output and "200." in res.output
    assert "    /eps/motor.velocity" in res.output
    assert "/eps/column.header.frame_id         (string, not a signal)" in res.output
    assert "read as a log: 3001 samples" in res.output


# --- bad bags: one line, exit 3 -----------------------------------------------------------------


def test_a_missing_topic_lists_the_nearest(files, tmp_path):
    path, _ = files["rosbag2_mcap"]
    mapping = write_map(tmp_path, {"channels": {"wheel_velocity": "/eps/colum.wheel_velocity",
                                                "torsion_bar_torque": "/eps/column.torsion_bar_torque",
                                                "motor_torque": "/eps/motor.torque"}})  # fmt: skip
    one_error_line(run("estimate", path, "--map", mapping, "-o", tmp_path / "o.parquet"),
                   "no topic for '/eps/colum.wheel_velocity'", "/eps/column")  # fmt: skip
    mapping = write_map(tmp_path, {"channels": {"wheel_velocity": "/eps/column.wheel_velocty",
                                                "torsion_bar_torque": "/eps/column.torsion_bar_torque",
                                                "motor_torque": "/eps/motor.torque"}})  # fmt: skip
    one_error_line(run("estimate", path, "--map", mapping, "-o", tmp_path / "o.parquet"),
                   "has no field 'wheel_velocty'", "wheel_velocity")  # fmt: skip
    assert not (tmp_path / "o.parquet").exists()


def cut(path, dest, keep: float):
    data = path.read_bytes()
    dest.write_bytes(data[: int(len(data) * keep)])
    return dest


BAD_BAGS = {
    "truncated_db3": lambda f, d: cut(lone_db3(f), d / "cut.db3", 0.5),
    "garbage_db3": lambda f, d: cut(lone_db3(f), d / "cut.db3", 0.0005),
    "truncated_ros1": lambda f, d: cut(f["rosbag1"][0], d / "cut.bag", 0.6),
    "headless_ros1": lambda f, d: cut(f["rosbag1"][0], d / "cut.bag", 0.001),
    "truncated_mcap_storage": lambda f, d: _bag_with(f["rosbag2_mcap"][0], d, lambda p: cut(p, p, 0.5)),
    "truncated_sqlite_storage": lambda f, d: _bag_with(f["rosbag2_db3"][0], d, lambda p: cut(p, p, 0.3)),
    "missing_storage_file": lambda f, d: _bag_with(f["rosbag2_db3"][0], d, lambda p: p.unlink()),
    "bad_metadata": lambda f, d: _bag_with(f["rosbag2_db3"][0], d, None, metadata="rosbag2_bagfile_information: [\n"),
}


def _bag_with(bag, dest, damage, metadata=None):
    copy = shutil.copytree(bag, dest / "bag")
    if damage is not None:
        damage(next(p for p in copy.iterdir() if p.name != "metadata.yaml"))
    if metadata is not None:
        (copy / "metadata.yaml").write_text(metadata)
    return copy


@pytest.mark.parametrize("case", sorted(BAD_BAGS))
def test_a_corrupt_or_truncated_bag_is_one_error_line(files, tmp_path, case):
    path = BAD_BAGS[case](files, tmp_path)
    mapping = files["rosbag2_db3"][1]
    for command in (("info", path), ("estimate", path, "--map", mapping, "-o", tmp_path / "o.parquet")):
        line = one_error_line(run(*command), f"Error: {path}")
        assert "corrupt or truncated" in line or "not" in line, line
    assert not (tmp_path / "o.parquet").exists()
    with pytest.raises(InputFileError):
        read_log(path, mapping=mapping)


def test_the_mcap_storage_of_a_truncated_bag_reads_up_to_the_damage_on_its_own(files, tmp_path):
    from epslog.errors import EpslogWarning

    bag = BAD_BAGS["truncated_mcap_storage"](files, tmp_path)
    one_error_line(run("info", bag), "its MCAP storage file alone is read up to the damage")
    storage = next(bag.glob("*.mcap"))
    with pytest.warns(EpslogWarning, match="truncated"):
        log = read_log(storage, mapping=files["rosbag2_mcap"][1])
    assert len(log.time) > 100 and any("truncated" in w for w in log.metadata["warnings"])
