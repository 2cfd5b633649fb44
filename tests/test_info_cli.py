"""`epslog info`, the reading options of `epslog estimate`, and every bad input of the reader layer,
through click's CliRunner: one `Error:` line, exit code 3, nothing written."""

from __future__ import annotations

import json

import numpy as np
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.io import read_log
from epslog.observers import estimate
from epslog.testing.writers import (
    MEASURED,
    McapTopic,
    Mf4Group,
    quantized_time,
    write_csv_log,
    write_examples,
    write_mf4_log,
)


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def files(tmp_path_factory, short_log):
    folder = tmp_path_factory.mktemp("formats")
    return write_examples(folder, {c: short_log[c] for c in MEASURED}, time=quantized_time(short_log.time))


def files_in(folder):
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("fmt", ["semicolon_csv", "comma_csv", "parquet", "mcap_json", "mcap_protobuf", "mcap_ros2", "mf4",
                                 "rosbag2_db3", "rosbag2_mcap", "rosbag1"])
def test_info_text_and_json(files, fmt):
    path, mapping = files[fmt]
    res = run("info", path, "--map", mapping)
    assert res.exit_code == 0, res.output
    text = res.stdout
    assert text.startswith(f"{path}: ")
    assert "canonical channels" in text
    for name in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force"):
        assert any(line.split()[:2] == [name, "found:"] for line in text.splitlines()), (name, text)
    assert "driver_torque       missing (optional)" in text
    assert "read as a log: 3001 samples" in text and "no gaps" in text
    res = run("info", path, "--map", mapping, "--json")
    report = json.loads(res.stdout)
    assert report["path"] == str(path)
    status = {c["channel"]: c for c in report["channels"]}
    assert status["wheel_velocity"]["found"] and status["wheel_velocity"]["si_unit"] == "rad/s"
    assert not status["shaft_velocity"]["found"]
    assert report["alignment"]["time_base"]["samples"] == 3001
    assert report["alignment"]["gaps"] == []
    clocks = [g["clock"] for g in report["groups"] if g["clock"]]
    assert clocks and all(c["rate_hz"] == pytest.approx(1000, rel=0.01) for c in clocks)
    assert all(c["start"] == 0.0 and c["end"] == pytest.approx(3.0, abs=1e-3) for c in clocks)


def test_info_lists_topics_and_fields(files):
    path, mapping = files["mcap_ros2"]
    report = json.loads(run("info", path, "--json").stdout)  # without a mapping: what is there
    topics = {g["name"]: g for g in report["groups"]}
    assert set(topics) == {"/eps/column", "/eps/motor", "/testbed/rack"}
    fields = {f["name"]: f for f in topics["/eps/motor"]["fields"]}
    assert fields["/eps/motor.torque"]["type"] == "double" and fields["/eps/motor.torque"]["numeric"]
    assert fields["/eps/motor.header.stamp.sec"]["type"] == "int32"
    assert not fields["/eps/motor.header.frame_id"]["numeric"]
    status = {c["channel"]: c for c in report["channels"]}
    assert status["wheel_velocity"]["found"] and status["wheel_velocity"]["source"] == "/eps/column.wheel_velocity"
    assert not status["motor_torque"]["found"]  # its field is called 'torque'
    assert report["alignment"] is None and "missing required channel 'motor_torque'" in report["problem"]


def test_info_reports_gaps_and_missing_channels(tmp_path):
    t = np.arange(2000) * 1e-3
    t = t[(t < 0.8) | (t > 1.2)]
    path = write_csv_log(tmp_path / "g.csv", {"time": t, "wheel_velocity": np.sin(t), "torsion_bar_torque": t,
                                               "motor_torque": t})  # fmt: skip
    res = run("info", path)
    assert res.exit_code == 0
    assert "1 gap (longest 0.402 s)" in res.stdout
    assert "gap 0.799 to 1.201 s (0.402 s) in wheel_velocity, torsion_bar_torque, motor_torque" in res.stdout
    report = json.loads(run("info", path, "--json").stdout)
    assert report["alignment"]["restarts"] == [800]
    path = write_csv_log(tmp_path / "m.csv", {"time": t, "wheel_velocty": t, "torsion_bar_torque": t})
    report = json.loads(run("info", path, "--json").stdout)
    status = {c["channel"]: c for c in report["channels"]}
    assert not status["wheel_velocity"]["found"] and not status["motor_torque"]["found"]
    assert "missing required channel 'wheel_velocity'; did you mean 'wheel_velocty'?" in report["problem"]


def test_a_missing_input_is_shown_the_signals_in_a_unit_of_its_kind(tmp_path):
    """A rig's own names say nothing epslog can match, but their units say which could be which: info lists,
    under each missing input and the rack force, the signals whose unit measures what it measures, those a
    channel already took left out, whether the file has a time column or not."""
    units_row = "Zeit;SWA_Speed;TBT;MotTrq;RackForce;SWA;Note\nms;deg/s;Nm;mNm;kN;deg;furlong\n"
    rows = "".join(f"{i};{i * 0.5};{i * 0.01};{i * 3};{i * 0.2};{i};{i}\n" for i in range(50))
    path = tmp_path / "rig.csv"
    path.write_text(units_row + rows)
    status = {c["channel"]: c for c in json.loads(run("info", path, "--json").stdout)["channels"]}
    assert status["wheel_velocity"]["candidates"] == [["SWA_Speed", "deg/s"]]
    assert status["torsion_bar_torque"]["candidates"] == status["motor_torque"]["candidates"] == [
        ["TBT", "Nm"], ["MotTrq", "mNm"]]  # fmt: skip
    assert status["rack_force"]["candidates"] == [["RackForce", "kN"]]
    assert status["steering_angle"]["candidates"] == []  # listed for the inputs and the rack force only
    text = run("info", path).stdout
    assert "in a unit of its kind: SWA_Speed [deg/s]" in text
    # once a map names one, it is no one else's candidate
    (tmp_path / "map.toml").write_text('[channels]\ntime = { source = "Zeit", unit = "ms" }\n'
                                       'torsion_bar_torque = "TBT"\n')  # fmt: skip
    status = {c["channel"]: c for c in json.loads(run("info", path, "--map", tmp_path / "map.toml", "--json").stdout)[
        "channels"]}  # fmt: skip
    assert status["torsion_bar_torque"]["found"] and status["motor_torque"]["candidates"] == [["MotTrq", "mNm"]]


def test_estimate_with_a_mapping_writes_what_the_library_computes(files, tmp_path, params):
    path, mapping = files["semicolon_csv"]
    out = tmp_path / "est.parquet"
    res = run("estimate", path, "--map", mapping, "-o", out)
    assert res.exit_code == 0, res.output
    table = pq.read_table(out)
    want = estimate(read_log(path, mapping=mapping), params)
    np.testing.assert_array_equal(table["rack_force_est"].to_numpy(), want.rack_force)
    assert res.stderr.strip().startswith(f"{out}: 3001 samples")


def test_estimate_at_a_fixed_rate(files, tmp_path):
    path, mapping = files["mcap_protobuf"]
    out = tmp_path / "est.csv"
    res = run("estimate", path, "--map", mapping, "--rate", 500, "-o", out)
    assert res.exit_code == 0, res.output
    import pyarrow.csv as pacsv

    t = pacsv.read_csv(out)["time"].to_numpy()
    np.testing.assert_allclose(np.diff(t), 1 / 500, rtol=1e-9)


def test_warnings_are_one_line_each_on_stderr(files, tmp_path, short_log):
    from epslog.testing.writers import write_mcap_log

    mapping = files["mcap_ros2"][1]
    t = quantized_time(short_log.time)
    fields = {n: short_log[n] for n in ("wheel_velocity", "steering_angle", "torsion_bar_torque")}
    motor = {"torque": short_log["motor_torque"], "velocity": short_log["motor_velocity"]}
    topics = [McapTopic(topic="/eps/column", type_name="Column", time=t, fields=fields),
              McapTopic(topic="/eps/motor", type_name="Motor", time=t, fields=motor),
              McapTopic(topic="/testbed/rack", type_name="Rack", time=t, fields={"force": short_log["rack_force"]})]  # fmt: skip
    path = write_mcap_log(tmp_path / "small_chunks.mcap", topics, encoding="ros2", chunk_size=16384)
    cut = tmp_path / "cut.mcap"
    data = path.read_bytes()
    cut.write_bytes(data[: int(len(data) * 0.7)])
    out = tmp_path / "est.parquet"
    res = run("estimate", cut, "--map", mapping, "-o", out)
    assert res.exit_code == 0, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 2, res.stderr
    assert lines[0].startswith(f"Warning: {cut}: truncated MCAP file") and "lost the last" in lines[0]
    assert lines[1].startswith(f"{out}: ")
    assert out.exists()


def test_sort_and_fill_options(tmp_path):
    path = tmp_path / "messy.csv"
    path.write_text("time,wheel_velocity,torsion_bar_torque,motor_torque\n0,1,1,1\n0.002,1,,1\n0.001,1,1,1\n0.003,1,1,1\n")
    out = tmp_path / "e.parquet"
    res = run("estimate", path, "-o", out)
    assert res.exit_code == 3 and "time goes backwards at row 3 (line 4)" in res.output and not out.exists()
    res = run("estimate", path, "--sort", "-o", out)
    assert res.exit_code == 3 and "channel 'torsion_bar_torque', row 2 (line 3): missing value" in res.output
    res = run("estimate", path, "--sort", "--fill", "interpolate", "-o", out)
    assert res.exit_code == 0, res.output
    assert res.stderr.startswith(f"Warning: {path}: column 'time': 2 samples out of time order (first at row 3 (line 4)) sorted")
    assert pq.read_table(out).num_rows == 4
    from epslog.align import FILL_POLICIES

    assert FILL_POLICIES == ("interpolate", "hold")
    assert all(f"--fill [{'|'.join(FILL_POLICIES)}]" in run(c, "--help").output for c in ("estimate", "info"))


def truncated(path, tmp_path, fraction=0.5):
    cut = tmp_path / f"cut{path.suffix}"
    cut.write_bytes(path.read_bytes()[: int(path.stat().st_size * fraction)])
    return cut


def corrupt(path, tmp_path):
    data = bytearray(path.read_bytes())
    data[8:40] = b"\xee" * 32
    bad = tmp_path / f"bad{path.suffix}"
    bad.write_bytes(bytes(data))
    return bad


def bytes_file(tmp_path, name, data):
    path = tmp_path / name
    path.write_bytes(data)
    return path


def text(tmp_path, name, body):
    path = tmp_path / name
    path.write_text(body, encoding="utf-8")
    return path


BAD = {
    "binary CSV": (lambda f, d: (bytes_file(d, "b.csv", bytes(range(256)) * 8), None), "not a text file (a zero byte at byte 0)"),
    "undecodable CSV": (lambda f, d: (bytes_file(d, "u.csv", b"time,x\n0,\x81\x8d\x8f\n" * 3000 + b"\x90"), None),
                        "not a text file in cp1252"),
    "corrupt Parquet": (lambda f, d: (corrupt(f["parquet"][0], d), f["parquet"][1]), "not a readable Parquet file"),
    "truncated Parquet": (lambda f, d: (truncated(f["parquet"][0], d), f["parquet"][1]),
                          "not a readable Parquet file (truncated or corrupt?)"),
    "truncated MF4": (lambda f, d: (truncated(f["mf4"][0], d), f["mf4"][1]), ("truncated", "MDF file")),
    "corrupt MF4": (lambda f, d: (corrupt(f["mf4"][0], d), f["mf4"][1]), "not a readable MDF file"),
    "corrupt MCAP": (lambda f, d: (corrupt(f["mcap_json"][0], d), f["mcap_json"][1]), "corrupt MCAP file"),
    "truncated MCAP header": (lambda f, d: (truncated(f["mcap_json"][0], d, 0.0001), f["mcap_json"][1]),
                              ("no topic for '/eps/column.wheel_velocity'", "the file is truncated")),
    "empty MCAP": (lambda f, d: (text(d, "e.mcap", ""), None), "not an MCAP file"),
    "missing channel": (lambda f, d: (text(d, "m.csv", "time,wheel_velocity,torque,motor_torque\n0,1,2,3\n"), None),
                        "missing required channel 'torsion_bar_torque'; did you mean"),
    "misspelt mapped column": (
        lambda f, d: (f["semicolon_csv"][0], text(d, "m.toml", f["semicolon_csv"][1].read_text().replace('"SWA_Speed"', '"SWA_Sped"'))),
        "no column 'SWA_Sped' (the source of 'wheel_velocity' in"),
    "misspelt topic": (
        lambda f, d: (f["mcap_ros2"][0], text(d, "m.toml", f["mcap_ros2"][1].read_text().replace("/eps/motor.", "/eps/motr."))),
        "did you mean '/eps/motor'"),
    "misspelt field": (
        lambda f, d: (f["mcap_protobuf"][0], text(d, "m.toml", f["mcap_protobuf"][1].read_text().replace(".torque", ".torqe"))),
        "has no field 'torqe'; did you mean 'torque'?"),
    "misspelt MF4 channel": (
        lambda f, d: (f["mf4"][0], text(d, "m.toml", f["mf4"][1].read_text().replace('"MotTrq"', '"MotTrk"'))),
        "no channel 'MotTrk' (the source of 'motor_torque' in"),
    "wrong unit": (
        lambda f, d: (f["semicolon_csv"][0], text(d, "m.toml", f["semicolon_csv"][1].read_text().replace('"kN"', '"rpm"'))),
        "unit 'rpm' measures angular velocity, but channel 'rack_force' is force"),
    "unknown unit": (
        lambda f, d: (f["semicolon_csv"][0], text(d, "m.toml", f["semicolon_csv"][1].read_text().replace('"mNm"', '"mNn"'))),
        "unknown unit 'mNn'; did you mean"),
    "bad mapping key": (lambda f, d: (f["mf4"][0], text(d, "m.toml", "[channels]\nwheel_velocity = { src = 'x' }\n")),
                        "unknown key 'src'"),
    "time entry for MCAP": (lambda f, d: (f["mcap_json"][0], text(d, "m.toml", "[channels]\ntime = 'x'\n")),
                            "a 'time' entry does not apply to MCAP files"),
    "NaN in a required channel": (
        lambda f, d: (text(d, "n.csv", "time,wheel_velocity,torsion_bar_torque,motor_torque\n0,1,2,3\n0.001,1,nan,3\n"), None),
        "channel 'torsion_bar_torque', row 2 (line 3): missing value"),
}


def empty_topic_case(files, tmp_path):
    from epslog.testing.writers import McapTopic, write_mcap_log

    t = np.arange(10) * 1e-3
    topic = McapTopic(topic="/eps/column", type_name="Column", time=t,
                      fields={"wheel_velocity": t, "torsion_bar_torque": t, "torque": t})  # fmt: skip
    path = write_mcap_log(tmp_path / "quiet.mcap", [topic], encoding="json", empty_topics=["/eps/motor"])
    mapping = text(tmp_path, "q.toml", "[channels]\nwheel_velocity = '/eps/column.wheel_velocity'\n"
                   "torsion_bar_torque = '/eps/column.torsion_bar_torque'\nmotor_torque = '/eps/motor.torque'\n")  # fmt: skip
    return path, mapping


@pytest.mark.parametrize("case", [*BAD, "empty topic"])
def test_bad_input_is_one_line_exit_3_nothing_written(files, tmp_path, case):
    work = tmp_path / "work"
    work.mkdir()
    if case == "empty topic":
        (log, mapping), message = empty_topic_case(files, work), "topic '/eps/motor' has no messages"
    else:
        make, message = BAD[case]
        log, mapping = make(files, work)
    before = files_in(work)
    args = ["estimate", log, "-o", work / "out.parquet"] + (["--map", mapping] if mapping else [])
    res = run(*args)
    assert res.exit_code == 3, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.output
    for part in (message,) if isinstance(message, str) else message:
        assert part in lines[0], lines[0]
    assert "Traceback" not in res.output
    assert files_in(work) == before
    res = run("info", *args[1:2], *(["--map", mapping] if mapping else []))
    if res.exit_code:  # info reports what it can; a file it cannot open at all is the same error
        assert res.exit_code == 3 and res.output.startswith("Error: ") and len(res.output.strip().splitlines()) == 1


def test_time_source_is_for_mcap_only(files, tmp_path):
    path, mapping = files["semicolon_csv"]
    res = run("estimate", path, "--map", mapping, "--time-source", "header", "-o", tmp_path / "o.parquet")
    assert res.exit_code == 3 and "a time source applies to MCAP, ROS 2 bag" in res.output


def test_mf4_group_names_in_info(tmp_path):
    t = np.arange(100) * 1e-3
    path = write_mf4_log(tmp_path / "a.mf4", [Mf4Group(time=t, comment="fast", channels={"W": (t, "rad/s")}),
                                              Mf4Group(time=t[::2], comment="slow", channels={"F": (t[::2], "kN")})])  # fmt: skip
    report = json.loads(run("info", path, "--json").stdout)
    assert [(g["name"], g["description"]) for g in report["groups"]] == [("0", "fast"), ("1", "slow")]
    assert report["groups"][1]["fields"][0] == {"name": "F", "unit": "kN", "type": "number", "numeric": True,
                                                   "empty": None, "note": ""}
    assert report["groups"][1]["clock"]["rate_hz"] == pytest.approx(500.0)
