"""NI TDMS (.tdms): GROUP/CHANNEL names, waveform timing and time channels, groups at two rates, many segments,
the units of the file, a cut or corrupt file, the .tdms_index beside it."""

from __future__ import annotations

import struct
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from epslog.errors import ChannelError, DataError, EpslogError, EpslogWarning, InputFileError, MappingError, UnitError
from epslog.io import read_log
from epslog.io.info import describe_file
from epslog.observers.run import estimate
from epslog.testing.tdms import TdmsGroupData, tdms_timestamp, write_tdms_log
from epslog.testing.writers import DEFAULT_ORIGIN_NS, MEASURED, write_parquet_log

REPO = Path(__file__).resolve().parent.parent
SAMPLES = REPO / "sample_logs" / "formats"
QUANTITIES = ("driver_torque", "shaft_velocity", "rack_force", "kappa5")
MAP = {"channels": {"wheel_velocity": "Fast/W", "torsion_bar_torque": "T", "motor_torque": "M",
                    "rack_force": "Slow/F"}}  # fmt: skip


def run(*args) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "epslog", *map(str, args)], capture_output=True, text=True,
                          cwd=REPO, timeout=120)  # fmt: skip


def two_rates(tmp_path, *, name="log.tdms", slow_start_ns=DEFAULT_ORIGIN_NS, segments=1, unit="rad/s", **kw):
    """1 kHz waveforms (W, T, M) from 5 ms after DEFAULT_ORIGIN_NS, a 200 Hz waveform F from ``slow_start_ns``."""
    t = 0.005 + np.arange(1000) * 1e-3
    fast = TdmsGroupData(name="Fast", increment=1e-3, start_ns=DEFAULT_ORIGIN_NS + 5_000_000,
                         channels={"W": (np.sin(t), unit), "T": (np.cos(t), "Nm"), "M": (1000 * t, "mNm")})
    ts = np.arange(205) * 5e-3
    slow = TdmsGroupData(name="Slow", increment=5e-3, start_ns=slow_start_ns, channels={"F": (2 * ts, "kN")})
    return t, ts, write_tdms_log(tmp_path / name, [fast, slow], segments=segments, **kw)


# --- the shipped samples against their Parquet originals ------------------------------------------------------------


@pytest.fixture(scope="module")
def daq_recording(params):
    """The recording of ``daq_waveforms.tdms`` (``make_samples.py``): the lane change, seed 3, without jitter."""
    from epslog.sim import SimulationSettings, recording_sensors, simulate

    sensors = {channel: replace(sensor, jitter=0.0) for channel, sensor in recording_sensors().items()}
    return simulate("lane_change", params, rng=np.random.default_rng(3), duration=3.0,
                    settings=SimulationSettings(rate=1000.0, sensors=sensors))  # fmt: skip


def assert_same_estimates(log, ref, params):
    a, b = estimate(log, params), estimate(ref, params)
    for q in QUANTITIES:
        want = getattr(b, q)
        np.testing.assert_allclose(getattr(a, q), want, rtol=1e-6, atol=1e-6 * np.max(np.abs(want)), err_msg=q)


def test_the_waveform_sample_gives_the_estimates_of_its_parquet_original(tmp_path, daq_recording, params):
    """Two groups at 1 kHz and 100 Hz, started 5 ms apart: the 1 kHz samples as they are, the rack force within 2 %."""
    log = read_log(SAMPLES / "daq_waveforms.tdms", mapping=SAMPLES / "daq_waveforms.toml")
    # the original: every channel at 1 kHz from the 1 kHz group's first sample, 5 ms after the 100 Hz group's
    t = 0.005 + np.arange(len(daq_recording.time) - 5) * 1e-3
    columns = {"time": t, **{c: daq_recording[c][5:] for c in MEASURED}}
    original = write_parquet_log(tmp_path / "original.parquet", columns)
    ref = read_log(original)
    np.testing.assert_array_equal(log.time, ref.time)
    for name in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "steering_angle"):
        np.testing.assert_allclose(log[name], ref[name], rtol=1e-15, atol=1e-300, err_msg=name)
    assert_same_estimates(log, ref, params)
    F, F_ref = log["rack_force"], ref["rack_force"]  # the 100 Hz samples interpolated: their noise differs
    assert np.sqrt(np.mean((F - F_ref) ** 2)) <= 0.02 * np.max(np.abs(F_ref))
    assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(100.0)
    assert log.metadata["channels"]["motor_torque"]["unit"] == "mNm"  # the file's unit_string
    assert log.metadata["reader"]["start_time"] == "2026-01-01T00:00:00Z"  # the 100 Hz group's start


def test_the_logging_loop_sample_gives_the_samples_of_the_parquet_sample(params):
    """A time channel written in 30 segments: ``testbed.parquet``'s samples to the last bit."""
    log = read_log(SAMPLES / "loop_segments.tdms", mapping=SAMPLES / "loop_segments.toml")
    ref = read_log(SAMPLES / "testbed.parquet", mapping=SAMPLES / "testbed_parquet.toml")
    assert log.metadata["reader"]["segments"] == 30
    np.testing.assert_array_equal(log.time, ref.time)
    for name in MEASURED:
        np.testing.assert_array_equal(log[name], ref[name], err_msg=name)
    assert_same_estimates(log, ref, params)


# --- timing ---------------------------------------------------------------------------------------------------------


def test_groups_at_two_rates_started_apart_share_one_time_base(tmp_path):
    t, ts, path = two_rates(tmp_path)
    log = read_log(path, mapping=MAP)
    np.testing.assert_allclose(log.time, t, rtol=0, atol=1e-12)  # seconds from the earliest start (the slow group)
    np.testing.assert_allclose(log["rack_force"], 2000 * log.time, rtol=1e-12)  # kN, linear: interpolated exactly
    np.testing.assert_allclose(log["motor_torque"], t, rtol=1e-15)
    # the slow group started 3 ms after the fast one, which is now the origin: its first 3 samples precede the span
    _, _, late = two_rates(tmp_path, name="late.tdms", slow_start_ns=DEFAULT_ORIGIN_NS + 8_000_000)
    log = read_log(late, mapping=MAP)
    assert log.time[0] == pytest.approx(0.003, abs=1e-12)
    np.testing.assert_allclose(log["torsion_bar_torque"], np.cos(t[3 : 3 + len(log.time)]), rtol=1e-15)
    np.testing.assert_allclose(log["rack_force"], 2000 * (log.time - 0.003), rtol=1e-12)


def test_many_segments_read_as_one_channel(tmp_path):
    t, _, one = two_rates(tmp_path, name="one.tdms")
    _, _, many = two_rates(tmp_path, name="many.tdms", segments=25)
    a, b = read_log(one, mapping=MAP), read_log(many, mapping=MAP)
    assert b.metadata["reader"]["segments"] == 25
    np.testing.assert_array_equal(a.time, b.time)
    for name in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force"):
        np.testing.assert_array_equal(a[name], b[name])


def test_a_zero_start_time_is_no_start_and_the_start_offset_counts(tmp_path):
    """LabVIEW's unset time stamp (1904-01-01) starts a waveform at the origin, moved by wf_start_offset."""
    n = 500
    g = TdmsGroupData(name="G", increment=2e-3, start_ns=-2_082_844_800 * 10**9, offset=0.25,
                      channels={"wheel_velocity": (np.zeros(n), None), "torsion_bar_torque": (np.ones(n), None),
                                "motor_torque": (np.ones(n), None)})  # fmt: skip
    log = read_log(write_tdms_log(tmp_path / "z.tdms", [g]))
    np.testing.assert_allclose(log.time, 0.25 + np.arange(n) * 2e-3, rtol=0, atol=1e-12)
    assert log.metadata["reader"]["start_time"] is None


def test_a_time_stamp_channel_times_its_group_on_the_origin_of_the_waveforms(tmp_path):
    """A logging loop's time stamps in one group, a DAQ's waveforms in another, started 10 ms later."""
    t = np.arange(300) * 1e-2 + np.array([0.0, 3e-4] * 150)  # a software loop's clock
    stamps = np.datetime64(DEFAULT_ORIGIN_NS, "ns") + np.round(t * 1e9).astype("timedelta64[ns]")
    loop = TdmsGroupData(name="Loop", time=("Time", stamps, None), channels={"F": (np.sin(t), "kN")})
    tw = 0.01 + np.arange(2900) * 1e-3
    daq = TdmsGroupData(name="DAQ", increment=1e-3, start_ns=DEFAULT_ORIGIN_NS + 10_000_000,
                        channels={"W": (tw, "rad/s"), "T": (tw, "Nm"), "M": (tw, "Nm")})  # fmt: skip
    path = write_tdms_log(tmp_path / "ts.tdms", [loop, daq], segments=6)
    log = read_log(path, mapping={"channels": {"wheel_velocity": "W", "torsion_bar_torque": "T",
                                               "motor_torque": "M", "rack_force": "F"}})  # fmt: skip
    np.testing.assert_allclose(log.time, tw, rtol=0, atol=1e-12)
    np.testing.assert_allclose(log["rack_force"], 1000 * np.interp(tw, t, np.sin(t)), rtol=1e-9)
    assert log.metadata["time"]["label"].startswith("channel 'Loop/Time'")


def test_the_map_names_a_time_channel_in_its_unit(tmp_path):
    n = 400
    t_ms = np.cumsum(np.full(n, 1.0)) - 1.0  # ms
    g = TdmsGroupData(name="Log", time=("Stamp", t_ms, None),
                      channels={"W": (np.zeros(n), "rad/s"), "T": (np.ones(n), "Nm"), "M": (np.ones(n), "Nm")})
    path = write_tdms_log(tmp_path / "ms.tdms", [g], segments=4)
    cmap = {"channels": {"time": {"source": "Log/Stamp", "unit": "ms"}, "wheel_velocity": "W",
                         "torsion_bar_torque": "T", "motor_torque": "M"}}  # fmt: skip
    log = read_log(path, mapping=cmap)
    np.testing.assert_allclose(log.time, t_ms / 1000, rtol=1e-15)
    # without it the group has no time: the message says what to write
    with pytest.raises(DataError, match=r"channel 'Log/W' has no time: no waveform properties \(wf_increment\), "
                                        r"and its group 'Log' no time channel; name its time channel in the map "
                                        r"\(time = \"Log/<channel>\"\)"):  # fmt: skip
        read_log(path, mapping={"channels": {k: v for k, v in cmap["channels"].items() if k != "time"}})


def test_a_time_channel_named_time_needs_no_map(tmp_path):
    n = 300
    t = np.arange(n) * 1e-3
    g = TdmsGroupData(name="Log", time=("Time", t, "s"),
                      channels={"wheel_velocity": (np.zeros(n), None), "torsion_bar_torque": (np.ones(n), None),
                                "motor_torque": (np.ones(n), None)})  # fmt: skip
    log = read_log(write_tdms_log(tmp_path / "t.tdms", [g]))
    np.testing.assert_array_equal(log.time, t)


def test_bad_waveform_properties(tmp_path):
    n = 100
    g = TdmsGroupData(name="G", increment=-1e-3, channels={"W": (np.zeros(n), "rad/s"), "T": (np.ones(n), "Nm"),
                                                          "M": (np.ones(n), "Nm")})  # fmt: skip
    path = write_tdms_log(tmp_path / "bad.tdms", [g])
    m = {"channels": {"wheel_velocity": "W", "torsion_bar_torque": "T", "motor_torque": "M"}}
    with pytest.raises(DataError, match=r"channel 'G/W': wf_increment -0.001 is not a positive number of seconds"):
        read_log(path, mapping=m)


def test_timestamp_conversion_agrees_with_numpy():
    """The exact conversion of the 2^-64 s fractions against numpy's datetime64 of the same instant."""
    from epslog.io.tdms import timestamp_ns

    for ns in (DEFAULT_ORIGIN_NS, DEFAULT_ORIGIN_NS + 123_456_789, 0, -1_500_000_001, 4_102_444_800_999_999_999):
        ts = tdms_timestamp(ns)
        assert timestamp_ns(ts) == ns
        assert int(ts.as_datetime64("ns").astype(np.int64)) in (ns, ns - 1)  # npTDMS truncates


# --- names and units ------------------------------------------------------------------------------------------------


def test_a_channel_in_two_groups_is_written_with_its_group(tmp_path):
    n = 200
    t = np.arange(n) * 1e-3
    a = TdmsGroupData(name="A", increment=1e-3, channels={"X": (t, "Nm"), "W": (t, "rad/s")})
    b = TdmsGroupData(name="B", increment=1e-3, channels={"X": (2 * t, "Nm")})
    path = write_tdms_log(tmp_path / "two.tdms", [a, b])
    m = {"channels": {"wheel_velocity": "W", "torsion_bar_torque": "X", "motor_torque": "B/X"}}
    with pytest.raises(ChannelError, match=r"channel 'X' is in 2 groups; write 'A/X' or 'B/X'"):
        read_log(path, mapping=m)
    m["channels"]["torsion_bar_torque"] = "A/X"
    log = read_log(path, mapping=m)
    np.testing.assert_allclose(log["motor_torque"], 2 * log["torsion_bar_torque"], rtol=1e-15)
    with pytest.raises(ChannelError, match=r"no channel 'A/Y' \(the source of 'motor_torque' in <mapping>\); "
                                           r"did you mean 'A/X'"):  # fmt: skip
        read_log(path, mapping={"channels": {**m["channels"], "motor_torque": "A/Y"}})


def test_the_unit_of_the_file_is_checked(tmp_path):
    _, _, path = two_rates(tmp_path, unit="Nm")
    with pytest.raises(UnitError, match=r"channel 'Fast/W' \(channel 'wheel_velocity'\): unit 'Nm' measures torque"):
        read_log(path, mapping=MAP)


def test_options_a_tdms_file_does_not_take(tmp_path):
    _, _, path = two_rates(tmp_path)
    with pytest.raises(EpslogError, match=r"a time source applies to .* files; TDMS channels are timed by their "
                                          r"waveform properties or their group's time channel"):  # fmt: skip
        read_log(path, mapping=MAP, time_source="header")
    with pytest.raises(MappingError, match=r"a 'dbc' list does not apply to TDMS files; TDMS files hold decoded"):
        read_log(path, mapping={**MAP, "dbc": ["eps.dbc"]})


# --- damage ---------------------------------------------------------------------------------------------------------


def segment_starts(data: bytes) -> list[int]:
    starts, at = [], 0
    while at + 28 <= len(data):
        starts.append(at)
        at += 28 + struct.unpack_from("<Q", data, at + 12)[0]
    return starts


def test_a_cut_file_is_read_up_to_its_last_whole_segment(tmp_path):
    t, _, path = two_rates(tmp_path, segments=4)
    data = path.read_bytes()
    starts = segment_starts(data)
    assert len(starts) == 4
    cut = tmp_path / "cut.tdms"
    cut.write_bytes(data[: starts[3] + 100])
    with pytest.warns(EpslogWarning, match=rf"truncated TDMS file \({starts[3] + 100} bytes\): the segment at byte "
                                           rf"{starts[3]} needs \d+ bytes, the file ends 100 bytes after its start; "
                                           rf"read the 3 whole segments before it \({starts[3]} bytes\)"):  # fmt: skip
        log = read_log(cut, mapping=MAP)
    np.testing.assert_allclose(log.time, t[:750], rtol=0, atol=1e-12)
    np.testing.assert_allclose(log["torsion_bar_torque"], np.cos(t[:750]), rtol=1e-15)
    cut.write_bytes(data[: starts[1] - 7])
    with pytest.raises(InputFileError, match=r"truncated TDMS file \(\d+ bytes\): the segment at byte 0 needs \d+ "
                                             r"bytes, .*; no whole segment to read"):  # fmt: skip
        read_log(cut, mapping=MAP)


def test_a_segment_never_finished_is_left_out(tmp_path):
    _, _, path = two_rates(tmp_path, segments=2)
    data = bytearray(path.read_bytes())
    second = segment_starts(bytes(data))[1]
    data[second + 12 : second + 20] = b"\xff" * 8  # the length LabVIEW leaves when it stops mid-segment
    (tmp_path / "crash.tdms").write_bytes(bytes(data))
    with pytest.warns(EpslogWarning, match=rf"the segment at byte {second} was never finished \(its length is unset\)"):
        log = read_log(tmp_path / "crash.tdms", mapping=MAP)
    assert len(log.time) == 500


def test_corrupt_files_are_one_error(tmp_path):
    _, _, path = two_rates(tmp_path, segments=3)
    data = path.read_bytes()
    second = segment_starts(data)[1]
    bad = tmp_path / "bad.tdms"
    bad.write_bytes(data[:second] + b"XXXX" + data[second + 4 :])
    with pytest.raises(InputFileError, match=rf"corrupt TDMS file: no segment lead-in \('TDSm'\) at byte {second}, "
                                             r"where segment 2 should start"):  # fmt: skip
        read_log(bad, mapping=MAP)
    # a channel's value count far past what the file holds (a corrupt raw data index): no huge allocation
    at = data.index(b"/'Fast'/'W'") + len(b"/'Fast'/'W'") + 4 + 8  # path, index length, type and dimension
    assert struct.unpack_from("<Q", data, at)[0] == 1000 // 3 + 1
    bad.write_bytes(data[:at] + struct.pack("<Q", 1 << 40) + data[at + 8 :])
    with pytest.raises(InputFileError, match=r"corrupt TDMS file: channel 'Fast/W' cannot be read "
                                             r"\(npTDMS: 'seek out of range'\)"):  # fmt: skip
        read_log(bad, mapping=MAP)
    bad.write_bytes(b"TDSm" + bytes(10))
    with pytest.raises(InputFileError, match=r"truncated TDMS file \(14 bytes, not even a segment lead-in\)"):
        read_log(bad, mapping=MAP)


def test_the_index_file_beside_is_not_read_and_no_log(tmp_path):
    """LabVIEW's .tdms_index repeats the metadata: a stale one changes nothing, and batch takes only the .tdms."""
    from epslog.batch.logs import collect_logs

    t, _, path = two_rates(tmp_path, index=True)
    index = path.with_name(path.name + "_index")
    assert index.read_bytes()[:4] == b"TDSh"
    ref = read_log(path, mapping=MAP)
    index.write_bytes(b"TDSh" + bytes(100))  # stale or damaged
    log = read_log(path, mapping=MAP)
    np.testing.assert_array_equal(log["wheel_velocity"], ref["wheel_velocity"])
    found, errors = collect_logs([tmp_path])
    assert found == [str(path)] and not errors
    res = run("estimate", index, "--map", SAMPLES / "daq_waveforms.toml", "-o", tmp_path / "e.csv")
    assert res.returncode == 3
    assert res.stderr.strip().splitlines() == [f"Error: {index}: unknown log format '.tdms_index' (known: "
                                               + res.stderr.split("(known: ", 1)[1].strip()]  # fmt: skip


# --- info and the command line --------------------------------------------------------------------------------------


def test_info_lists_groups_channels_rates_and_units():
    info = describe_file(SAMPLES / "daq_waveforms.tdms", mapping=SAMPLES / "daq_waveforms.toml")
    text = info.to_text()
    assert text.splitlines()[0] == (f"{SAMPLES / 'daq_waveforms.tdms'}: TDMS 2.0 'EPS testbed, lane change', "
                                    "2 groups, 6 channels in 3 segments, starts 2026-01-01T00:00:00Z")  # fmt: skip
    groups = {g.name: g for g in info.groups}
    assert groups["DAQ"].clock.rate_hz == pytest.approx(1000.0)
    assert groups["CAN"].clock.rate_hz == pytest.approx(100.0)
    assert groups["DAQ"].clock.start == pytest.approx(0.005)
    assert {f.name: f.unit for f in groups["CAN"].fields} == {"CAN/RackForce": "kN", "CAN/MotSpd": "rpm"}
    assert "group DAQ (waveforms at 1000 Hz, wf_start_time 2026-01-01T00:00:00.005Z)" in text
    loop = describe_file(SAMPLES / "loop_segments.tdms").to_text()
    assert "group Log (timed by channel 'Log/Time')" in loop
    assert "Log/Time       [s]  (float64, not a signal)" in loop


def test_batch_takes_the_tdms_files_of_a_folder(tmp_path):
    import shutil

    for name in ("daq_waveforms.tdms", "daq_waveforms.tdms_index", "loop_segments.tdms"):
        shutil.copy(SAMPLES / name, tmp_path / name)
    from epslog.batch.logs import collect_logs

    found, errors = collect_logs([tmp_path])
    assert [Path(f).name for f in found] == ["daq_waveforms.tdms", "loop_segments.tdms"] and not errors


def test_a_misspelt_time_channel_in_the_map(tmp_path):
    n = 300
    g = TdmsGroupData(name="Log", time=("Time", np.arange(n) * 1e-3, "s"),
                      channels={"wheel_velocity": (np.zeros(n), None), "torsion_bar_torque": (np.ones(n), None),
                                "motor_torque": (np.ones(n), None)})  # fmt: skip
    path = write_tdms_log(tmp_path / "t.tdms", [g])
    cmap = {"channels": {"time": "Log/Tme", **{c: c for c in ("wheel_velocity", "torsion_bar_torque", "motor_torque")}}}
    with pytest.raises(ChannelError, match=r"no channel 'Log/Tme' \(the source of 'time' in <mapping>\); did you mean "
                                           r"'Log/Time'"):  # fmt: skip
        read_log(path, mapping=cmap)
    info = describe_file(path, mapping=cmap)  # the file is described all the same
    assert [f.name for f in info.groups[0].fields][0] == "Log/Time"
    assert "no channel 'Log/Tme'" in info.problem


def test_segments_of_raw_data_only_as_labview_appends_them(tmp_path):
    """After its first segment LabVIEW writes the next samples as raw data only (the metadata unchanged), also
    interleaved or big-endian: the segments' channels read on as one."""
    n, k = 100, 4
    t = np.arange(n * k) * 1e-3
    values = {"wheel_velocity": np.sin(t), "torsion_bar_torque": np.cos(t), "motor_torque": t}
    g = TdmsGroupData(name="G", increment=1e-3, channels={c: (v[:n], "") for c, v in values.items()})
    path = write_tdms_log(tmp_path / "raw.tdms", [g])
    raw_data, interleaved, big_endian = 1 << 3, 1 << 5, 1 << 6
    with open(path, "ab") as fh:
        for j, toc in enumerate((raw_data, raw_data | interleaved, raw_data | big_endian), start=1):
            block = np.stack([v[j * n : (j + 1) * n] for v in values.values()])
            order = ">" if toc & big_endian else "<"
            data = (block.T if toc & interleaved else block).astype(f"{order}f8").tobytes()
            fh.write(b"TDSm" + struct.pack("<I", toc) + struct.pack(f"{order}IQQ", 4713, len(data), 0) + data)
    log = read_log(path)
    assert log.metadata["reader"]["segments"] == k
    np.testing.assert_allclose(log.time, t, rtol=0, atol=1e-12)
    for c, v in values.items():
        np.testing.assert_array_equal(log[c], v, err_msg=c)


def test_info_says_which_group_has_no_time(tmp_path):
    n = 100
    log = TdmsGroupData(name="Log", channels={"A": (np.zeros(n), "Nm"), "S": (np.zeros(n), None)})
    wave = TdmsGroupData(name="W", increment=1e-3, channels={"wheel_velocity": (np.zeros(n), None)})
    groups = describe_file(write_tdms_log(tmp_path / "untimed.tdms", [log, wave])).groups
    assert [(g.name, [f.name for f in g.fields]) for g in groups] == [("Log", ["Log/A", "Log/S"]),
                                                                      ("W", ["W/wheel_velocity"])]  # fmt: skip
    assert groups[0].clock is None
    assert groups[0].description == ('no time: no waveform properties (wf_increment) and no time channel; name one '
                                     'in the map (time = "Log/<channel>")')  # fmt: skip
    assert groups[1].clock.samples == n
