"""MCAP: JSON, protobuf and ROS 2 messages; compressions; with and without summary, chunks, indexes;
time sources; message paths; damage."""

from __future__ import annotations

import json

import numpy as np
import pytest

from epslog.errors import ChannelError, DataError, EpslogWarning, InputFileError
from epslog.io import read_log
from epslog.io.mcap import McapSource
from epslog.testing.writers import DEFAULT_ORIGIN_NS, McapTopic, write_mcap_log

N = 400
MAP = {"channels": {
    "wheel_velocity": "/eps/column.wheel_velocity",
    "torsion_bar_torque": "/eps/column.torsion_bar_torque",
    "motor_torque": "/eps/motor.torque",
    "rack_force": "/testbed/rack.force",
}}  # fmt: skip


def make_topics(n=N, rack_every=4):
    rng = np.random.default_rng(42)
    t = np.round(np.arange(n) * 1e-3 * 1e9 + rng.integers(-20_000, 20_000, n)) / 1e9
    t[0] = 0.0
    column = {"wheel_velocity": rng.normal(size=n), "torsion_bar_torque": rng.normal(size=n)}
    motor = {"torque": rng.normal(size=n)}
    rack = {"force": 100 * t[::rack_every]}
    return t, [
        McapTopic(topic="/eps/column", type_name="Column", time=t, fields=column),
        McapTopic(topic="/eps/motor", type_name="Motor", time=t, fields=motor),
        McapTopic(topic="/testbed/rack", type_name="Rack", time=t[::rack_every], fields=rack),
    ]


def check(log, t, topics):
    """The log holds the written samples exactly (the rack force, linear in t, interpolated exactly)."""
    np.testing.assert_array_equal(log.time, t[: len(log)])
    np.testing.assert_array_equal(log["wheel_velocity"], topics[0].fields["wheel_velocity"][: len(log)])
    np.testing.assert_array_equal(log["motor_torque"], topics[1].fields["torque"][: len(log)])
    np.testing.assert_allclose(log["rack_force"], 100 * log.time, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("encoding", ["json", "protobuf", "ros2"])
@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_every_encoding_and_compression(tmp_path, encoding, compression):
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding=encoding, compression=compression, chunk_size=4096)
    log = read_log(path, mapping=MAP)
    # the rack topic runs at a quarter of the rate: the common span ends at its last message
    assert log.time[-1] <= topics[2].time[-1] and len(log) == int(np.sum(t <= topics[2].time[-1]))
    check(log, t, topics)
    r = log.metadata["reader"]
    assert r["engine"] == "rerun" and r["complete"] and r["summary"]
    assert r["compression"] == [compression]
    assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(250.0, rel=0.01)
    assert r["time_origin"] == "2026-01-01T00:00:00+00:00"


@pytest.mark.parametrize("encoding", ["json", "protobuf", "ros2"])
@pytest.mark.parametrize(
    "layout, engine",
    [
        (dict(summary=False), "rerun (recovering)"),  # a killed recorder: chunks and their indexes, no summary
        (dict(summary=False, message_indexes=False), "python"),
        (dict(chunked=False), "python"),  # messages outside chunks
    ],
)
def test_files_without_summary_chunks_or_indexes(tmp_path, encoding, layout, engine):
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding=encoding, chunk_size=4096, **layout)
    log = read_log(path, mapping=MAP)
    check(log, t, topics)
    assert log.metadata["reader"]["engine"] == engine


def test_time_sources(tmp_path):
    t, topics = make_topics()
    for tp in topics:
        tp.stamp = tp.time + 0.5  # stamped half a second before it was logged... after, rather
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="ros2")
    by_log = read_log(path, mapping=MAP)
    by_stamp = read_log(path, mapping=MAP, time_source="header")
    by_field = read_log(path, mapping=MAP, time_source=".header.stamp")
    np.testing.assert_array_equal(by_log.time, t[: len(by_log)])
    # header stamps count from the first stamp: the same offsets
    np.testing.assert_allclose(by_stamp.time, by_log.time, atol=2e-9)
    np.testing.assert_array_equal(by_stamp.time, by_field.time)
    assert by_stamp.metadata["reader"]["time_source"] == "header"
    assert read_log(path, mapping=MAP, time_source="publish").metadata["time_base"]["samples"] == len(by_log)
    with pytest.raises(ChannelError, match=r"topic '/eps/column' has no time field 'header.stmp'; did you mean 'header.stamp"):
        read_log(path, mapping=MAP, time_source="header.stmp")


def test_message_paths_and_their_mistakes(tmp_path):
    _, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="protobuf", empty_topics=["/eps/quiet"])
    bad = dict(MAP["channels"])
    bad["motor_torque"] = "/eps/motr.torque"
    with pytest.raises(ChannelError, match=r"no topic for '/eps/motr.torque' \(the source of 'motor_torque'.*did you mean '/eps/motor'"):
        read_log(path, mapping={"channels": bad})
    bad["motor_torque"] = "/eps/motor.torqe"
    with pytest.raises(ChannelError, match=r"'/eps/motor' has no field 'torqe'; did you mean 'torque'"):
        read_log(path, mapping={"channels": bad})
    bad["motor_torque"] = "/eps/quiet.torque"
    with pytest.raises(ChannelError, match="topic '/eps/quiet' has no messages"):
        read_log(path, mapping={"channels": bad})
    bad["motor_torque"] = "/eps/motor.header.stamp"
    with pytest.raises(DataError, match=r"signal '/eps/motor.header.stamp' is of type struct<sec: int64.*not a number"):
        read_log(path, mapping={"channels": bad})
    bad["motor_torque"] = "/eps/motor"  # a topic with one number field (besides its stamp) is not enough
    with pytest.raises(ChannelError, match="is a topic, not a field"):
        read_log(path, mapping={"channels": bad})


def test_canonical_field_names_are_found_without_a_mapping(tmp_path):
    t, topics = make_topics()
    topics[1].fields = {"motor_torque": topics[1].fields["torque"]}
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="json")
    log = read_log(path)
    assert {"wheel_velocity", "torsion_bar_torque", "motor_torque"} <= set(log.channels)
    np.testing.assert_array_equal(log["motor_torque"], topics[1].fields["motor_torque"])
    topics[2].fields["motor_torque"] = topics[2].fields["force"]
    path = write_mcap_log(tmp_path / "y.mcap", topics, encoding="json")
    with pytest.raises(ChannelError, match=r"channel 'motor_torque' could be any of /eps/motor.motor_torque, /testbed/rack.motor_torque"):
        read_log(path)


def raw_mcap(path, messages, *, encoding="json", topic="/x"):
    from mcap.writer import Writer

    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(name="x", encoding="jsonschema", data=b"{}")
        cid = w.register_channel(topic=topic, message_encoding=encoding, schema_id=sid)
        for i, (t_ns, data) in enumerate(messages):
            w.add_message(cid, log_time=t_ns, publish_time=t_ns, data=data, sequence=i)
        w.finish()
    return path


def test_json_arrays_nested_fields_and_nulls(tmp_path):
    msgs = [(i * 1_000_000, json.dumps({"v": [i, 2 * i, 3 * i], "s": {"a": {"b": i / 2}}, "n": None if i == 3 else i}).encode())
            for i in range(10)]  # fmt: skip
    path = raw_mcap(tmp_path / "a.mcap", msgs)
    m = {"channels": {"wheel_velocity": "/x.v[1]", "torsion_bar_torque": "/x.s.a.b", "motor_torque": "/x.v[2]",
                      "rack_force": "/x.n"}}  # fmt: skip
    log = read_log(path, mapping=m)
    np.testing.assert_array_equal(log["wheel_velocity"], 2 * np.arange(10))
    np.testing.assert_array_equal(log["torsion_bar_torque"], np.arange(10) / 2)
    assert np.isnan(log["rack_force"][3]) and log["rack_force"][4] == 4
    m["channels"]["motor_torque"] = "/x.v[3]"
    with pytest.raises(DataError, match=r"'/x.v' has no element \[3\] in some messages"):
        read_log(path, mapping=m)


def test_bad_json_message_is_named(tmp_path):
    msgs = [(i * 1_000_000, b'{"v": %d}' % i) for i in range(5)]
    msgs[3] = (3_000_000, b'{"v": 3')
    path = raw_mcap(tmp_path / "a.mcap", msgs)
    m = {"channels": {"wheel_velocity": "/x.v", "torsion_bar_torque": "/x.v", "motor_torque": "/x.v"}}
    with pytest.raises(DataError, match=r"topic '/x', message 4: not valid JSON"):
        read_log(path, mapping=m)


def test_unsupported_encoding(tmp_path):
    path = raw_mcap(tmp_path / "a.mcap", [(0, b"\xa1"), (1000, b"\xa1")], encoding="cbor")
    m = {"channels": {"wheel_velocity": "/x.v", "torsion_bar_torque": "/x.v", "motor_torque": "/x.v"}}
    with pytest.raises(InputFileError, match="message encoding 'cbor' is not supported"):
        read_log(path, mapping=m)


def test_duplicate_log_times(tmp_path):
    msgs = [(t, b'{"v": %d}' % i) for i, t in enumerate([0, 1000, 2000, 2000, 3000])]
    path = raw_mcap(tmp_path / "a.mcap", msgs)
    m = {"channels": {"wheel_velocity": "/x.v", "torsion_bar_torque": "/x.v", "motor_torque": "/x.v"}}
    with pytest.raises(DataError, match=r"topic '/x' \(log time\): duplicate timestamp at message 4 of topic '/x'"):
        read_log(path, mapping=m)
    with pytest.warns(EpslogWarning, match="1 samples with a duplicate timestamp dropped"):
        log = read_log(path, mapping=m, sort=True)
    np.testing.assert_array_equal(log["wheel_velocity"], [0, 1, 2, 4])


@pytest.mark.parametrize("chunked", [True, False])
def test_a_truncated_file_is_read_up_to_the_damage(tmp_path, chunked):
    t, topics = make_topics(n=2000)
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="ros2", chunk_size=8192, chunked=chunked)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.warns(EpslogWarning) as rec:
        log = read_log(cut, mapping=MAP)
    (w,) = [str(r.message) for r in rec]
    assert w.startswith(f"{cut}: truncated MCAP file (it ends inside a")
    assert "; lost the last " in w and " bytes" in w
    assert log.metadata["warnings"] == [w]
    assert 0.4 * t[-1] < log.time[-1] < 0.62 * t[-1]
    check(log, t, topics)  # what was read is right


def test_corrupt_and_foreign_files(tmp_path):
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="json")
    data = bytearray(path.read_bytes())
    data[8] = 0x77  # the first record's opcode
    bad = tmp_path / "bad.mcap"
    bad.write_bytes(bytes(data[: len(data) // 2]))
    with pytest.raises(InputFileError, match=r"corrupt MCAP file: no valid record at byte 8"):
        McapSource(bad)
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    with pytest.raises(InputFileError, match="not an MCAP file"):
        read_log(empty, mapping=MAP)
    foreign = tmp_path / "z.mcap"
    foreign.write_bytes(b"PK\x03\x04 a zip file")
    with pytest.raises(InputFileError, match="not an MCAP file"):
        read_log(foreign, mapping=MAP)


def test_summary_statistics_are_checked_against_what_rerun_returns(tmp_path):
    """The file declares its message counts; the fast path must return them all."""
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="protobuf")
    src = McapSource(path)
    assert {k: v.count for k, v in src.topics.items()} == {"/eps/column": N, "/eps/motor": N, "/testbed/rack": N // 4}
    src.load()
    assert src.engine == "rerun"
    assert all(len(src._data[k].log_ns) == v.count for k, v in src.topics.items())
    assert src.layout.channel_counts is not None and sum(src.layout.channel_counts.values()) == 2 * N + N // 4
    assert DEFAULT_ORIGIN_NS == src.file_start_ns


def test_odd_topic_names(tmp_path):
    """Topics rerun would file under one entity path, or whose names need escaping, stay apart."""
    from mcap.writer import Writer

    topics = ["imu", "/imu", "/with space", "/x:y", "/a.b/c", "/a.b/c/"]
    path = tmp_path / "odd.mcap"
    with open(path, "wb") as fh:
        w = Writer(fh)
        w.start()
        sid = w.register_schema(name="x", encoding="jsonschema", data=b"{}")
        ids = [w.register_channel(topic=t, message_encoding="json", schema_id=sid) for t in topics]
        for i in range(20):
            for k, cid in enumerate(ids):
                w.add_message(cid, log_time=i * 1_000_000, publish_time=i * 1_000_000, data=b'{"v": %d}' % (100 * k + i))
        w.finish()
    src = McapSource(path)
    sigs = src.signals([f"{t}.v" for t in topics])
    for k, s in enumerate(sigs):
        np.testing.assert_array_equal(s.values, 100 * k + np.arange(20), err_msg=topics[k])


@pytest.mark.parametrize("encoding", ["json", "protobuf", "ros2"])
def test_two_time_slices_read_the_same_as_one(tmp_path, monkeypatch, encoding):
    import epslog.io.mcap.engine_rerun as engine_rerun

    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding=encoding, chunk_size=4096)
    serial = read_log(path, mapping=MAP)
    monkeypatch.setattr(engine_rerun, "PARALLEL_MESSAGES", 10)
    split = read_log(path, mapping=MAP)
    assert split.metadata["reader"]["engine"] == "rerun"
    np.testing.assert_array_equal(split.time, serial.time)
    for name in serial.channels:
        np.testing.assert_array_equal(split[name], serial[name])


def test_falls_back_to_the_python_reader_when_messages_are_missing(tmp_path, monkeypatch):
    """If the fast reader returned fewer messages than the file declares, the strict one reads it."""
    import epslog.io.mcap.engine_rerun as engine_rerun
    from epslog.io.mcap import TopicData

    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="ros2")
    fast = engine_rerun.read_rerun

    def lossy(*args, **kwargs):
        out = fast(*args, **kwargs)
        d = out["/eps/motor"]
        out["/eps/motor"] = TopicData(d.log_ns[:-5], d.publish_ns[:-5], d.messages.slice(0, len(d.log_ns) - 5))
        return out

    monkeypatch.setattr(engine_rerun, "read_rerun", lossy)
    log = read_log(path, mapping=MAP)
    assert log.metadata["reader"]["engine"] == "python"
    check(log, t, topics)


def test_cut_inside_the_last_message_index(tmp_path):
    """The chunk is whole, its index is not: rerun would drop the chunk, the strict reader keeps it."""
    from epslog.io.mcap import read_layout

    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="json")  # one chunk
    data = path.read_bytes()
    assert read_layout(path, data).chunk_indexes == 1
    at = 8  # after the magic: walk the records to the end of the chunk
    while data[at] != 0x06:
        at += 9 + int.from_bytes(data[at + 1 : at + 9], "little")
    chunk_end = at + 9 + int.from_bytes(data[at + 1 : at + 9], "little")
    assert data[chunk_end] == 0x07  # a message index follows
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: chunk_end + 20])
    with pytest.warns(EpslogWarning, match="it ends inside a message index"):
        log = read_log(cut, mapping=MAP)
    assert log.metadata["reader"]["engine"] == "python"
    check(log, t, topics)
    assert len(log) == int(np.sum(t <= topics[2].time[-1]))  # every message was read
