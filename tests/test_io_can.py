"""CAN traces (BLF, ASC, candump, TRC) and MF4 bus logging, decoded with a DBC.

The same recording written as each gives the estimates of the Parquet
original to within the DBC's resolution; the numpy decoder equals cantools'
decode on every frame; the numpy BLF parser equals python-can's reader.
"""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import ChannelError, EpslogError, InputFileError, MappingError
from epslog.io import ReadOptions, open_source, read_log
from epslog.io.can.decode import decode_frames, encode_signal, layout_of
from epslog.io.can.frames import read_with_python_can
from epslog.io.info import describe_file
from epslog.observers import estimate
from epslog.testing.writers import (
    CAN_EXAMPLE_FORMATS,
    MEASURED,
    SAMPLE_DBC,
    Mf4Group,
    encode_recording,
    quantized_time,
    sample_dbc,
    write_can_log,
    write_examples,
    write_mf4_bus_log,
)

CAN_FILES = ("can_blf", "can_asc", "can_candump", "can_trc", "mf4_bus")


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


@pytest.fixture(scope="module")
def truth(params):
    from epslog.sim import simulate

    return simulate("lane_change", params, rng=np.random.default_rng(11), duration=4.0)


@pytest.fixture(scope="module")
def files(tmp_path_factory, truth):
    folder = tmp_path_factory.mktemp("can")
    t = quantized_time(truth.time)
    return write_examples(folder, {c: truth[c] for c in MEASURED}, time=t,
                          formats=("parquet",) + CAN_EXAMPLE_FORMATS)  # fmt: skip


@pytest.fixture(scope="module")
def frames(truth):
    return encode_recording({c: truth[c] for c in MEASURED}, time=quantized_time(truth.time))


def rel_rmse(a, b):
    return float(np.sqrt(np.mean((a - b) ** 2)) / np.max(np.abs(b)))


# --- the same estimates as the Parquet original, and the truth ----------------------------------


@pytest.mark.parametrize("fmt", CAN_FILES)
def test_every_can_format_gives_the_estimates_of_the_parquet_original(files, fmt, truth, params):
    ref_log = read_log(files["parquet"][0], mapping=files["parquet"][1])
    ref = estimate(ref_log, params)
    path, mapping = files[fmt]
    log = read_log(path, mapping=mapping)
    assert len(log) == len(ref_log)
    np.testing.assert_allclose(log.time, ref_log.time - ref_log.time[0], atol=1e-6)  # stamps to the microsecond
    # the DBC's resolution: 0.01 deg/s, 0.001 Nm, 1 mNm
    np.testing.assert_allclose(log["wheel_velocity"], ref_log["wheel_velocity"], atol=np.radians(0.005) + 1e-12)
    np.testing.assert_allclose(log["torsion_bar_torque"], ref_log["torsion_bar_torque"], atol=0.0005 + 1e-12)
    np.testing.assert_allclose(log["motor_torque"], ref_log["motor_torque"], atol=1e-12)
    est = estimate(log, params)
    sel = log.time >= 1.0
    for q in ("driver_torque", "shaft_velocity"):
        assert rel_rmse(getattr(est, q)[sel], getattr(ref, q)[sel]) < 0.01, (fmt, q)
    # and against the simulator's truth, as the other formats are
    idx = np.searchsorted(quantized_time(truth.time) - truth.time[0], log.time - 1e-7)
    t_d, f = truth["driver_torque"][idx][sel], truth["rack_force_true"][idx][sel]
    assert rel_rmse(est.driver_torque[sel], t_d) <= 0.03, fmt
    assert rel_rmse(est.rack_force[sel], f) <= 0.10, fmt  # the lane change's small rack forces, as test_io_formats
    # the rack force sensor at 200 Hz, interpolated onto the 1 kHz samples: within 5 % of its peak
    assert rel_rmse(log["rack_force"], ref_log["rack_force"]) <= 0.05, fmt
    assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(200, rel=0.01)
    assert log.metadata["sample_rates"]["steering_angle"] == pytest.approx(125, rel=0.01)


def test_time_origin_and_details(files):
    path, mapping = files["can_blf"]
    src = open_source(path, mapping=mapping)
    d = src.details()
    assert d["time_origin"] == "2026-01-01T00:00:00+00:00"
    assert d["messages"] == {"EPS_1": 4001, "EPS_2": 4001, "EPS_STAT": 1001, "RACK": 801}
    assert d["unknown_ids"] == {} and d["buses"] == ["1"]


# --- the decoder against cantools ---------------------------------------------------------------


def _cantools_equal(db, msg, data, decoded):
    """Every decoded value equals cantools' decode of the frame; multiplexed signals only where selected."""
    counts = {name: 0 for name in decoded}
    for i in range(len(data)):
        ref = db.decode_message(msg.name, bytes(data[i]), decode_choices=False)
        for name, (rows, values) in decoded.items():
            if rows is not None and not rows[i]:
                assert name not in ref
                continue
            k = i if rows is None else counts[name]
            counts[name] += 1
            want = ref[name]
            if isinstance(want, int) and abs(want) > 2**53:  # cantools' exact integers; float64 holds 53 bits
                assert values[k] == pytest.approx(want, rel=2**-52), (msg.name, name, i)
                continue
            assert values[k] == want or (np.isnan(values[k]) and np.isnan(want)), (msg.name, name, i)


def test_the_decoder_equals_cantools_on_every_frame_of_the_trace(files):
    db = sample_dbc()
    frames = read_with_python_can(files["can_asc"][0], "asc")
    for msg in db.messages:
        rows = (frames.ids == msg.frame_id) & (frames.extended == msg.is_extended_frame)
        assert rows.any()
        _cantools_equal(db, msg, frames.data[rows], decode_frames(msg, frames.data[rows]))


BIT_DBC = '''VERSION ""
NS_ :
BS_:
BU_: A
BO_ 1 WIDE: 64 A
 SG_ Le13 : 3|13@1- (0.5,-3) [0|0] "" A
 SG_ Be13 : 12|13@0+ (1,0) [0|0] "" A
 SG_ Le64 : 64|64@1+ (1,0) [0|0] "" A
 SG_ Le63odd : 133|63@1- (1,0) [0|0] "" A
 SG_ Be61odd : 203|61@0- (2,1) [0|0] "" A
 SG_ D64 : 320|64@1- (1,0) [0|0] "" A
 SG_ Be32f : 391|32@0- (1,0) [0|0] "" A
 SG_ Bit : 511|1@1+ (1,0) [0|0] "" A
BO_ 2147483906 EXTMUX: 8 A
 SG_ Sel M : 0|2@1+ (1,0) [0|3] "" A
 SG_ Sub m1M : 2|2@1+ (1,0) [0|3] "" A
 SG_ OnSub2 m2 : 8|16@0- (0.1,0) [0|0] "" A
 SG_ OnSel0 m0 : 8|16@1- (1,0) [0|0] "" A
 SG_ OnSub0 m0 : 40|8@1- (1,0) [0|0] "" A
 SG_ OnSel2 m2 : 24|8@1+ (1,0) [0|0] "" A
SIG_VALTYPE_ 1 D64 : 2;
SIG_VALTYPE_ 1 Be32f : 1;
SG_MUL_VAL_ 2147483906 Sub Sel 1-1;
SG_MUL_VAL_ 2147483906 OnSub2 Sub 2-2;
SG_MUL_VAL_ 2147483906 OnSub0 Sub 0-0;
SG_MUL_VAL_ 2147483906 OnSel0 Sel 0-0;
SG_MUL_VAL_ 2147483906 OnSel2 Sel 2-2;
'''


def test_the_decoder_on_every_layout_against_cantools(tmp_path):
    """Big- and little-endian, 9-byte windows, signed, 64-bit, IEEE floats, extended multiplexing, an extended ID."""
    import cantools

    (tmp_path / "bits.dbc").write_text(BIT_DBC)
    db = cantools.database.load_file(tmp_path / "bits.dbc", strict=False)  # its signals overlap on purpose
    rng = np.random.default_rng(5)
    wide = db.get_message_by_name("WIDE")
    data = rng.integers(0, 256, (3000, 64), dtype=np.uint8)
    assert {layout_of(s).n_bytes for s in wide.signals} >= {9}
    _cantools_equal(db, wide, data, decode_frames(wide, data))
    ext = db.get_message_by_name("EXTMUX")
    assert ext.is_extended_frame and ext.frame_id == 0x102
    data = rng.integers(0, 256, (3000, 8), dtype=np.uint8)
    data[:, 0] = (data[:, 0] & ~np.uint8(3)) | rng.choice([0, 2], 3000).astype(np.uint8)
    data[::3, 0] = (data[::3, 0] & ~np.uint8(15)) | 1 | (rng.choice([0, 2], 1000).astype(np.uint8) << 2)
    decoded = decode_frames(ext, data)
    assert 0 < decoded["OnSub2"][0].sum() < decoded["Sub"][0].sum() < 3000
    _cantools_equal(db, ext, data, decoded)


def test_the_encoder_writes_what_cantools_encodes():
    db = sample_dbc()
    msg = db.get_message_by_name("RACK")
    values = {"RackForce": np.array([-1.234, 0.5, 32.7]), "MotorSpd": np.array([-1200.5, 0.0, 3000.1])}
    data = np.zeros((3, 8), dtype=np.uint8)
    for s in msg.signals:
        encode_signal(data, s, values[s.name])
    for i in range(3):
        assert bytes(data[i]) == msg.encode({k: v[i] for k, v in values.items()})


# --- BLF: the numpy parser against python-can ---------------------------------------------------


def test_the_blf_parser_equals_python_cans_reader(tmp_path, frames):
    from epslog.io.can.blf import read_blf

    more = replace(frames, buses=["1", "2"], bus=(np.arange(len(frames)) % 7 == 0).astype(np.int16))
    path = write_can_log(tmp_path / "t.blf", more)
    ours, theirs = read_blf(path, []), read_with_python_can(path, "blf")
    assert len(ours) == len(frames) == len(theirs)
    assert ours.buses == theirs.buses == ["1", "2"]
    for name in ("ids", "extended", "length", "data"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)
    np.testing.assert_array_equal(ours.buses, np.asarray(theirs.buses))
    np.testing.assert_array_equal(ours.bus, theirs.bus)
    # python-can's floats lose the nanoseconds of an absolute time: to the microsecond
    np.testing.assert_allclose((ours.time_ns + ours.origin_ns) / 1e9, theirs.time_ns / 1e9, rtol=0, atol=1e-6)


def test_a_truncated_blf_is_read_up_to_the_damage(tmp_path, files):
    path, mapping = files["can_blf"]
    data = path.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: int(len(data) * 0.6)])
    with pytest.warns(Warning, match="truncated BLF file"):
        log = read_log(cut, mapping=mapping, dbc=(path.parent / "eps.dbc",))
    assert 1.0 < log.duration < 3.9
    cut.write_bytes(data[:100])
    res = run("info", cut, "--map", mapping)
    assert res.exit_code == 3 and res.output.count("Error:") == 1 and "Traceback" not in res.output
    assert f"{cut}: " in res.output


@pytest.mark.parametrize(("fmt", "why"), [("can_asc", r"ASC file \(no 'End TriggerBlock' line"),
                                          ("can_candump", r"candump file \(it ends inside a line")])
def test_a_truncated_text_trace_loses_its_last_line_with_a_warning(tmp_path, files, fmt, why):
    # python-can reads a line cut inside a byte ("0A" -> "0") as a frame with another value: only the
    # missing closing line (ASC) or line break (candump, TRC) tells, so the last line is left out, and said.
    path, mapping = files[fmt]
    text = path.read_text()
    whole = read_log(path, mapping=mapping)
    cut_at = text.index("\n", len(text) // 2) - 1  # inside the last data byte of a line
    cut = tmp_path / f"cut{path.suffix}"
    cut.write_text(text[:cut_at])
    with pytest.warns(Warning, match=rf"{cut.name}: truncated {why}"):
        log = read_log(cut, mapping=mapping, dbc=(path.parent / "eps.dbc",))
    n = len(log)
    for name in ("wheel_velocity", "torsion_bar_torque"):
        np.testing.assert_array_equal(log[name], whole[name][:n])  # every sample kept is the file's own
    res = run("info", cut, "--map", mapping)
    assert res.exit_code == 0 and "truncated" in res.output and "Traceback" not in res.output


# --- several buses, unknown IDs ------------------------------------------------------------------


@pytest.fixture()
def two_buses(tmp_path, frames):
    """Bus 1 the recording; bus 2 the same EPS_1 frames and frames of an ID the DBC does not know."""
    eps1 = np.flatnonzero(frames.ids == 0x101)
    other = frames.take(eps1)
    other.ids = other.ids.copy()
    other.ids[::2] = 0x7FF
    cat = {k: np.concatenate([getattr(frames, k), getattr(other, k)])
           for k in ("ids", "extended", "length", "data")}  # fmt: skip
    both = replace(frames, time_ns=np.concatenate([frames.time_ns, other.time_ns + 1000]),
                   bus=np.concatenate([frames.bus, np.ones(len(other), np.int16)]), buses=["1", "2"],
                   **cat)  # fmt: skip
    order = np.argsort(both.time_ns, kind="stable")
    both = both.take(order)
    (tmp_path / "eps.dbc").write_text(SAMPLE_DBC)
    return write_can_log(tmp_path / "two.blf", both), tmp_path / "eps.dbc", len(other)


def test_a_message_on_two_buses_is_ambiguous_without_can_channel(two_buses, files):
    path, _, n = two_buses
    mapping = files["can_blf"][1]
    ambiguous = r"message 'EPS_1' \(0x101\) is on buses 1 and 2; pick one with --can-channel N"
    with pytest.raises(ChannelError, match=ambiguous):
        read_log(path, mapping=mapping)
    log = read_log(path, mapping=mapping, can_channel=1)
    assert len(log) == n
    src = open_source(path, mapping=mapping, can_channel="2")
    assert src.details()["unknown_ids"] == {"0x7FF": (n + 1) // 2}
    assert src.details()["messages"] == {"EPS_1": n // 2}
    with pytest.raises(ChannelError, match=r"no CAN bus 3 in the file \(its buses: 1, 2\)"):
        open_source(path, mapping=mapping, can_channel=3)


def test_info_counts_the_unknown_ids(two_buses, files):
    path, dbc, n = two_buses
    res = run("info", path, "--dbc", dbc, "--can-channel", "2")
    assert res.exit_code == 0, res.output
    first = res.stdout.splitlines()[0]
    assert first.startswith(f"{path}: BLF, 1 messages of the DBC") and f"0x7FF: {(n + 1) // 2} frames" in first
    assert f"unknown ID 0x7FF (not in the DBC: {(n + 1) // 2} frames skipped)" in res.stdout


# --- MF4 bus logging -------------------------------------------------------------------------------


def test_mf4_with_signal_groups_and_bus_logging(tmp_path, frames, files, truth, params):
    t = quantized_time(truth.time)
    group = Mf4Group(time=t, channels={"SWA": (np.degrees(truth["steering_angle"]), "deg")}, comment="angle")
    path = write_mf4_bus_log(tmp_path / "both.mf4", frames, groups=[group])
    res = run("info", path)
    assert res.exit_code == 0, res.output
    assert "raw CAN bus logging, 1 bus, 9804 frames: decode with --dbc" in res.stdout
    assert "SWA  [deg]" in res.stdout and "dtype" not in res.stdout
    mapping = files["mf4_bus"][1]
    res = run("info", path, "--map", mapping)
    assert res.exit_code == 0 and "message EPS_STAT (0x103, 8 bytes, multiplexed by StatMux)" in res.stdout
    log = read_log(path, mapping=mapping)
    np.testing.assert_allclose(log.time, t - t[0], atol=1e-9)  # the bus logging on the file's time base
    mixed = {"channels": {"wheel_velocity": "EPS_1.SteerWhlVel", "torsion_bar_torque": "TorsionBarTrq",
                          "motor_torque": "EPS_2.MotorTrq", "steering_angle": "SWA"},
             "dbc": [str(mapping.parent / "eps.dbc")]}  # fmt: skip
    log = read_log(path, mapping=mixed)
    np.testing.assert_allclose(log["steering_angle"], truth["steering_angle"], atol=1e-9)
    res = run("estimate", path, "--map", mapping, "-o", tmp_path / "est.parquet")
    assert res.exit_code == 0, res.output
    with pytest.raises(EpslogError, match="the MDF file's CAN bus logging needs a DBC"):
        read_log(path, mapping={"channels": {"wheel_velocity": "EPS_1.SteerWhlVel", "torsion_bar_torque": "x",
                                             "motor_torque": "y"}})  # fmt: skip


# --- the errors, through the command line ----------------------------------------------------------


def _one_error(res, *needles):
    assert res.exit_code == 3, res.output
    assert res.output.count("Error:") == 1 and "Traceback" not in res.output, res.output
    for needle in needles:
        assert needle in res.output, res.output


@pytest.mark.parametrize("fmt", CAN_FILES[:3])
def test_no_dbc_is_one_error(files, fmt, tmp_path):
    path, _ = files[fmt]
    _one_error(run("estimate", path, "-o", tmp_path / "e.parquet"),
               "needs a DBC to decode its frames: give --dbc FILE or dbc = [...] in the map")  # fmt: skip
    assert list(tmp_path.iterdir()) == []


def test_info_without_a_dbc_lists_each_ids_frames_on_each_bus(two_buses):
    """What one runs info on a trace for before one has its DBC: which IDs it holds, on which bus, how often;
    counted as python-can's reader reads the frames."""
    from epslog.io.can.frames import read_with_python_can

    path, _, n = two_buses
    res = run("info", path)
    assert res.exit_code == 0, res.output
    ref = read_with_python_can(path, "blf")
    want = {}
    for bus, ident in zip(ref.bus.tolist(), ref.ids.tolist()):
        key = f"0x{ident:X} on bus {ref.buses[bus]}"
        want[key] = want.get(key, 0) + 1
    report = json.loads(run("info", path, "--json").stdout)
    assert {g["name"]: g["clock"]["samples"] for g in report["groups"]} == want
    assert want["0x7FF on bus 2"] == (n + 1) // 2
    first = res.stdout.splitlines()[0]
    assert first == f"{path}: BLF, {len(ref)} frames of {len(want)} IDs on 2 buses (1, 2), not decoded (no DBC)"
    assert "frames 0x101 on bus 1 (" in res.stdout and "needs a DBC to decode its frames" in res.stdout


def test_a_dbc_that_does_not_parse(files, tmp_path):
    bad = tmp_path / "bad.dbc"
    bad.write_text('VERSION ""\nBO_ 257 EPS_1: 8 EPS\n SG_ oops : nonsense\n')
    _one_error(run("info", files["can_blf"][0], "--dbc", bad), f"{bad}: not a readable DBC file")
    _one_error(run("info", files["can_blf"][0], "--dbc", tmp_path / "none.dbc"), "none.dbc: no such DBC file")


def test_a_signal_not_in_the_dbc_lists_the_nearest(files, tmp_path):
    path, mapping = files["can_asc"]
    bad = tmp_path / "bad.toml"
    bad.write_text(mapping.read_text().replace("EPS_1.SteerWhlVel", "EPS_1.SteerWheelVel")
                   .replace('dbc = ["eps.dbc"]', f'dbc = ["{mapping.parent / "eps.dbc"}"]'))  # fmt: skip
    res = run("estimate", path, "--map", bad, "-o", tmp_path / "e.parquet")
    _one_error(res, "no signal in message 'EPS_1' 'SteerWheelVel'", "SteerWhlVel")
    assert not (tmp_path / "e.parquet").exists()


def test_can_options_are_refused_by_other_formats(files):
    path, _ = files["parquet"]
    _one_error(run("info", path, "--dbc", "x.dbc"), "a DBC applies to", "Parquet files hold decoded signals")
    _one_error(run("info", path, "--can-channel", "1"), "a CAN channel applies to")
    with pytest.raises(MappingError, match="a 'dbc' list does not apply to Parquet files"):
        read_log(path, mapping={"channels": {"wheel_velocity": "SWA_Speed"}, "dbc": ["eps.dbc"]})


def test_the_map_dbc_is_relative_to_the_map_and_merged_with_dbc(files, tmp_path):
    path, mapping = files["can_blf"]
    from epslog.io.mapping import load_mapping

    cmap = load_mapping(mapping)
    assert cmap.dbc == (mapping.parent / "eps.dbc",)
    extra = tmp_path / "extra.dbc"
    extra.write_text('VERSION ""\nNS_ :\nBS_:\nBU_: X\nBO_ 2047 DIAG: 8 X\n SG_ Code : 0|8@1+ (1,0) [0|255] "" X\n')
    src = open_source(path, ReadOptions(mapping=mapping, dbc=(extra,)))
    assert [str(p) for p in src.details()["dbc"]] == [str(extra), str(mapping.parent / "eps.dbc")]
    dup = tmp_path / "dup.dbc"
    dup.write_text(SAMPLE_DBC.replace("EPS_1", "COL_1").replace("EPS_2", "MOT_2").replace("EPS_STAT", "S")
                   .replace(" RACK", " R"))  # fmt: skip
    with pytest.raises(InputFileError, match=r"eps.dbc: message 'EPS_1' has the frame ID 0x101 of message 'COL_1' in "):
        open_source(path, ReadOptions(mapping=mapping, dbc=(dup,)))


def test_read_options_normalise_dbc_and_can_channel():
    opts = ReadOptions(dbc="a.dbc", can_channel="2")
    assert opts.dbc == (Path("a.dbc"),) and opts.can_channel == 2
    assert ReadOptions(can_channel="can0").can_channel == "can0"
    with pytest.raises(EpslogError, match="the CAN channel must be a bus number or name"):
        ReadOptions(can_channel="")


@pytest.mark.parametrize("fmt", CAN_FILES)
def test_info_text_on_each_format(files, fmt):
    path, mapping = files[fmt]
    res = run("info", path, "--map", mapping)
    assert res.exit_code == 0, res.output
    text = res.stdout
    assert "message EPS_1 (0x101, 8 bytes)" in text and "message RACK (0x18FF0A01 (extended), 8 bytes)" in text
    assert "EPS_1.SteerWhlVel    [deg/s]" in text
    assert "read as a log: 4001 samples" in text
    for name in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force", "steering_angle"):
        assert any(line.split()[:2] == [name, "found:"] for line in text.splitlines()), (name, text)


def test_info_json_and_describe(files):
    path, mapping = files["can_candump"]
    info = describe_file(path, mapping=mapping)
    assert info.format == "candump" and info.alignment is not None
    assert info.details["time_origin"].startswith("2026-01-01T00:00:00")


def test_the_blf_parser_on_mixed_objects_equals_python_can(tmp_path):
    """CAN FD frames, remote and error frames between classic ones: the gathering path, not the strided one."""
    import can

    from epslog.io.can.blf import read_blf

    path = tmp_path / "mixed.blf"
    rng = np.random.default_rng(2)
    with can.BLFWriter(str(path)) as writer:
        for i in range(3000):
            t = 1_767_225_600.0 + i * 1e-3
            kind = i % 7
            if kind == 3:
                writer.on_message_received(can.Message(timestamp=t, is_error_frame=True, channel=0))
            elif kind == 5:
                writer.on_message_received(can.Message(timestamp=t, arbitration_id=0x55, is_remote_frame=True, dlc=4))
            elif kind == 6:
                data = rng.integers(0, 256, 12, dtype=np.uint8).tobytes()
                writer.on_message_received(can.Message(timestamp=t, arbitration_id=0x1ABCDE, is_extended_id=True,
                                                       is_fd=True, data=data, channel=1))  # fmt: skip
            else:
                data = rng.integers(0, 256, 1 + i % 8, dtype=np.uint8).tobytes()
                writer.on_message_received(can.Message(timestamp=t, arbitration_id=0x100 + kind, data=data, channel=0))
    ours, theirs = read_blf(path, []), read_with_python_can(path, "blf")
    errors, remotes = sum(i % 7 == 3 for i in range(3000)), sum(i % 7 == 5 for i in range(3000))
    assert len(ours) == len(theirs) == 3000 - errors - remotes
    assert ours.skipped == theirs.skipped == {"error frames": errors, "remote frames": remotes}
    assert ours.data.shape == theirs.data.shape == (len(ours), 64)
    for name in ("ids", "extended", "length", "data", "bus"):
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)


def test_a_dbc_unit_epslog_does_not_know_needs_a_map_unit(files, tmp_path):
    from epslog.errors import EpslogWarning, UnitError

    path = files["can_blf"][0]
    odd = tmp_path / "odd.dbc"
    odd.write_text(SAMPLE_DBC.replace('"deg/s"', '"Grad/sek"'))
    entries = {"torsion_bar_torque": "TorsionBarTrq", "motor_torque": "EPS_2.MotorTrq"}
    src = open_source(path, dbc=(odd,))
    assert "EPS_1.SteerWhlVel" in src.names()  # reading the trace does not mind the unit
    with pytest.raises(UnitError, match="Grad/sek"):
        read_log(path, mapping={"channels": {"wheel_velocity": "SteerWhlVel", **entries}}, dbc=(odd,))
    mapping = {"channels": {"wheel_velocity": {"source": "SteerWhlVel", "unit": "deg/s"}, **entries}}
    with pytest.warns(EpslogWarning, match="the unit 'deg/s' of the mapping .* is used, not the unit 'Grad/sek'"):
        log = read_log(path, mapping=mapping, dbc=(odd,))
    ref = read_log(*files["can_blf"][:1], mapping=files["can_blf"][1])
    np.testing.assert_array_equal(log["wheel_velocity"], ref["wheel_velocity"])
