"""The numpy parsers of ASC, candump and TRC traces against python-can's readers, frame by frame.

Seeded traces over the frame space (standard and extended IDs, CAN FD
lengths, remote and error frames, several channels) are written with
python-can's writers and read by both; lines python-can's writers do not
write (CANoe's trailing fields, symbolic names, statistics, ``base dec``,
relative time stamps, the TRC versions, candump error classes) are written
here.  Then the errors (one line naming the line number), the cut traces,
reading in chunks, and the memory a trace takes.
"""

from __future__ import annotations

import re
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import InputFileError
from epslog.io import read_log
from epslog.io.can import read_frames, text
from epslog.io.can.frames import read_with_python_can

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs" / "formats"
FIELDS = ("ids", "extended", "length", "data")


def messages(seed: int, n: int, *, fd: bool = True, special: bool = True, names=(0, 1, 2)):
    """``n`` python-can messages of a seeded mix: classic and FD, standard and extended, remote, error frames."""
    import can

    rng = np.random.default_rng(seed)
    t = 1_767_225_600.0 + np.cumsum(rng.integers(1, 2000, n)) * 1e-6
    out = []
    for i in range(n):
        kind = rng.choice(["std", "ext", "fd", "remote", "error"], p=[0.45, 0.25, 0.14, 0.08, 0.08])
        kind = kind if fd or kind != "fd" else "std"
        kind = kind if special or kind not in ("remote", "error") else "ext"
        ch = names[int(rng.integers(0, len(names)))]
        ext = kind == "ext" or (kind in ("fd", "remote") and rng.random() < 0.5)
        ident = int(rng.integers(0, 1 << 29)) if ext else int(rng.integers(0, 0x800))
        if kind == "error":
            out.append(can.Message(timestamp=float(t[i]), is_error_frame=True, channel=ch))
        elif kind == "remote":
            out.append(can.Message(timestamp=float(t[i]), arbitration_id=ident, is_extended_id=ext, channel=ch,
                                   is_remote_frame=True, dlc=int(rng.integers(0, 9))))  # fmt: skip
        else:
            size = int(rng.choice([0, 1, 2, 3, 4, 5, 6, 7, 8, 12, 16, 20, 24, 32, 48, 64])) if kind == "fd" else \
                int(rng.integers(0, 9))  # fmt: skip
            data = rng.integers(0, 256, size, dtype=np.uint8).tobytes()
            out.append(can.Message(timestamp=float(t[i]), arbitration_id=ident, is_extended_id=ext, channel=ch,
                                   is_fd=kind == "fd", bitrate_switch=bool(rng.random() < 0.5), data=data,
                                   is_rx=bool(rng.random() < 0.7)))  # fmt: skip
    return out


def write(path: Path, msgs, kind: str) -> Path:
    import can

    writers = {"asc": can.ASCWriter, "candump": can.CanutilsLogWriter, "trc": can.TRCWriter}
    writer = writers[kind](str(path))
    try:
        for m in msgs:
            writer.on_message_received(m)
    finally:
        writer.stop()
    return path


def same_frames(ours, theirs, *, time_atol_ns: int = 0):
    assert len(ours) == len(theirs)
    assert ours.buses == theirs.buses
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs, name), err_msg=name)
    np.testing.assert_array_equal(np.asarray(ours.buses)[ours.bus], np.asarray(theirs.buses)[theirs.bus])
    assert ours.skipped == theirs.skipped
    if len(ours):
        ours_t, theirs_t = ours.time_ns - ours.time_ns[0], theirs.time_ns - theirs.time_ns[0]
        np.testing.assert_allclose(ours_t, theirs_t, rtol=0, atol=time_atol_ns)


# --- generated traces: the numpy parsers equal python-can's readers -------------------------------


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_asc_equals_python_can_on_generated_traces(tmp_path, seed):
    path = write(tmp_path / "t.asc", messages(seed, 3000), "asc")
    ours, theirs = read_frames(path, "asc", []), read_with_python_can(path, "asc")
    assert ours.data.shape[1] == 64 and ours.skipped["error frames"] > 100 and len(ours.buses) == 3
    same_frames(ours, theirs)
    np.testing.assert_array_equal(ours.time_ns, theirs.time_ns)  # to the nanosecond, from the start


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_candump_equals_python_can_on_generated_traces(tmp_path, seed):
    path = write(tmp_path / "t.log", messages(seed, 3000, names=("can0", "can1", "vcan10")), "candump")
    ours, theirs = read_frames(path, "candump", []), read_with_python_can(path, "candump")
    assert ours.buses == ["can0", "can1", "vcan10"] and ours.skipped["remote frames"] > 100
    same_frames(ours, theirs)
    assert ours.origin_ns == theirs.origin_ns == 0
    np.testing.assert_array_equal(ours.time_ns, theirs.time_ns)  # seconds since 1970, to the microsecond written


@pytest.mark.parametrize("seed", [0, 1])
def test_trc_equals_python_can_on_generated_traces(tmp_path, seed):
    # python-can's TRC writer writes version 2.1 data frames (no FD, remote or error frames)
    path = write(tmp_path / "t.trc", messages(seed, 3000, fd=False, special=False, names=(0, 1)), "trc")
    ours, theirs = read_frames(path, "trc", []), read_with_python_can(path, "trc")
    assert ours.buses == ["1", "2"] and ours.extended.any() and not ours.extended.all()
    # python-can adds the start time to each offset in float: its stamps are off by a fraction of a microsecond
    same_frames(ours, theirs, time_atol_ns=1000)


def test_the_sample_traces_give_python_cans_frames_and_signals(monkeypatch):
    for name, kind in (("can.asc", "asc"), ("can.log", "candump"), ("can.trc", "trc")):
        ours, theirs = read_frames(SAMPLES / name, kind, []), read_with_python_can(SAMPLES / name, kind)
        same_frames(ours, theirs, time_atol_ns=0 if kind != "trc" else 1000)
        if kind != "trc":
            np.testing.assert_array_equal(ours.time_ns, theirs.time_ns)
    logs = {name: read_log(SAMPLES / name, mapping=SAMPLES / "can.toml") for name in ("can.asc", "can.log", "can.trc")}
    monkeypatch.setattr(text, "read_text", lambda path, fmt, notes, parser: read_with_python_can(path, fmt))
    for name in ("can.asc", "can.log"):
        ref = read_log(SAMPLES / name, mapping=SAMPLES / "can.toml")  # the signals python-can's frames decode to
        for channel in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force", "steering_angle"):
            np.testing.assert_array_equal(logs[name][channel], ref[channel], err_msg=(name, channel))
            # python-can adds TRC offsets to an absolute start in float, moving the stamps by up to 0.2 us and the
            # interpolated channels with them; read exactly, the TRC trace's stamps (us from the start) are the ASC's
            np.testing.assert_array_equal(logs["can.trc"][channel], logs["can.asc"][channel], err_msg=channel)


# --- lines python-can's writers do not write --------------------------------------------------------

ASC_CANOE = """date Sat Sep 30 15:06:13.191 2017
base hex  timestamps absolute
internal events logged
// version 9.0.0
Begin Triggerblock Sat Sep 30 15:06:13.191 2017
   0.000000 Start of measurement
   0.015991 CAN 1 Status:chip status error passive - TxErr: 132 RxErr: 0
   1.015991 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%
   2.501000 1 ErrorFrame
   2.501020 2 ErrorFrame Flags = 0xe CodeExt = 0x20a2 Code = 0x82 ID = 0 DLC = 0 Position = 5 Length = 11300
   2.510001 2 100 Tx r
   2.584921 4 300 Rx r 8 Length = 1704000 BitCount = 145 ID = 88888888x
   3.098426 1  18EBFF00x       Rx   d 8 01 A0 0F A6 60 3B D1 40  Length = 273910 BitCount = 141 ID = 418119424x
   3.297743 1  J1939TP FEE3p        6    0  0   -   Rx   d 23 A0 0F A6 60 3B D1 40 1F DE 80 25 DF C0 2B E1 00
   4.000000 1  3FF             Tx   d D 55 AA 01 02 03 04 05 06  Length = 232016 BitCount = 119 ID = 1023
   4.100000 1  66              Rx   d 1 02  Length = 0 BitCount = 0 ID = 102
  30.005071 CANFD   2 Rx        300  Generic_Name_12                  1 0 8  8 01 02 03 04 05 06 07 08   102203  133
  30.300981 CANFD   3 Tx     50005x                                0 0 5 0 140000 73 200050 7a60 46500250 460a0250
  30.506898 CANFD   4 Rx        4EE                                   0 1 9 12 a1 02 03 04 05 06 07 08 09 0a 0b 0c 64 1
  30.806898 CANFD   5 Tx ErrorFrame Not Acknowledge error, dominant error flag fffe c7 31ca Arb. 556 44 0 0 f 64 00
 113.016026 2  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%
End TriggerBlock
"""


def test_asc_lines_of_canoe_equal_python_can(tmp_path):
    path = tmp_path / "canoe.asc"
    path.write_text(ASC_CANOE)
    ours, theirs = read_frames(path, "asc", []), read_with_python_can(path, "asc")
    same_frames(ours, theirs)
    assert len(ours) == 5 and ours.skipped == {"error frames": 3, "remote frames": 3}
    assert ours.buses == ["1", "2", "4"]
    assert ours.length.tolist() == [8, 8, 1, 8, 12]  # a DLC of 0xD: 8 bytes of classic CAN
    assert ours.data[4, :12].tolist() == [0xA1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12]


def test_asc_in_base_dec_and_with_relative_time_stamps(tmp_path):
    lines = [" 0.001000 1  257             Rx   d 8 6 0 255 252 0 0 0 0",
             " 0.002500 1  419300865x      Rx   d 3 1 2 3",
             " 0.001250 2  17              Tx   d 0"]  # fmt: skip
    body = "\n".join(lines)
    dec = tmp_path / "dec.asc"
    dec.write_text(f"date Thu Jan 01 00:00:00.0 2026\nbase dec  timestamps absolute\ninternal events logged\n"
                   f"Begin Triggerblock Thu Jan 01 00:00:00.0 2026\n{body}\nEnd TriggerBlock\n")  # fmt: skip
    ours, theirs = read_frames(dec, "asc", []), read_with_python_can(dec, "asc")
    same_frames(ours, theirs)
    assert ours.ids.tolist() == [257, 419300865, 17] and ours.data[0, :3].tolist() == [6, 0, 255]
    assert ours.time_ns.tolist() == [1_000_000, 2_500_000, 1_250_000]
    rel = tmp_path / "rel.asc"
    rel.write_text(dec.read_text().replace("timestamps absolute", "timestamps relative"))
    ours, theirs = read_frames(rel, "asc", []), read_with_python_can(rel, "asc")
    # each stamp counts from the one before; python-can takes them as they are
    np.testing.assert_array_equal(ours.time_ns, np.cumsum(theirs.time_ns))
    assert ours.time_ns.tolist() == [1_000_000, 3_500_000, 4_750_000]


CANDUMP = """(1767225600.000100) can0 123#DEADBEEF
(1767225600.000200) can0 18FF0A01#0102030405060708 R
(1767225600.000300) can1 456#R
(1767225600.000400) can1 00000789#R4 T
(1767225600.000500) can0 20000080#0000000000000000
(1767225600.000600) can0 20000004#0004000000000000
(1767225600.000700) can0 321##1000102030405060708090A0B
(1767225600.000800) vcan0 0AB##0
(1767225600.000900) can0 7FF#
"""


def test_candump_lines_equal_python_can_but_every_error_class(tmp_path):
    path = tmp_path / "c.log"
    path.write_text(CANDUMP)
    ours, theirs = read_frames(path, "candump", []), read_with_python_can(path, "candump")
    # python-can counts only bus errors (0x20000080) as error frames; SocketCAN's error flag marks them all
    assert theirs.skipped == {"error frames": 1, "remote frames": 2} and 0x4 in theirs.ids.tolist()
    assert ours.skipped == {"error frames": 2, "remote frames": 2}
    keep = ~((theirs.ids == 0x4) & theirs.extended)
    for name in FIELDS:
        np.testing.assert_array_equal(getattr(ours, name), getattr(theirs.take(keep), name), err_msg=name)
    assert ours.ids.tolist() == [0x123, 0x18FF0A01, 0x321, 0xAB, 0x7FF]
    assert ours.extended.tolist() == [False, True, False, False, False]
    assert ours.length.tolist() == [4, 8, 12, 0, 0] and ours.data[2, :12].tolist() == list(range(12))
    assert ours.buses == ["can0", "vcan0"]
    assert ours.time_ns[0] == 1_767_225_600_000_100_000


TRC = {
    "1.0": """;##########################################################################
     1)     17535  00000100  8  00 11 22 33 44 55 66 77
     2)     17540  FFFFFFFF  4  00 00 00 08 -- -- -- -- BUSHEAVY
     3)     17700      0704  1  RTR
     4)     19295      0123  3  0A 0B 0C
""",
    "1.1": """;$FILEVERSION=1.1
;$STARTTIME=44548.6028595139
     1)     17535.4  Tx     00000100  8  00 11 22 33 44 55 66 77
     2)     17540.3  Warng  FFFFFFFF  4  00 00 00 08  BUSHEAVY
     3)     17700.3  Rx         0704  1  RTR
     4)     19295.4  Tx         0123  3  0A 0B 0C
""",
    "1.3": """;$FILEVERSION=1.3
;$STARTTIME=44548.6028595139
     1)     17535.400 1  Tx    00000100 -  8    00 11 22 33 44 55 66 77
     2)     17540.300 1  Warng FFFFFFFF -  4    00 00 00 08 BUSHEAVY
     3)     17700.300 2  Rx        0704 -  1    RTR
     4)     19295.400 2  Tx        0123 -  3    0A 0B 0C
""",
    "2.0": """;$FILEVERSION=2.0
;$STARTTIME=44548.6028595139
;$COLUMNS=N,O,T,I,d,l,D
      1     17535.400 DT 00000100 Tx 8  00 11 22 33 44 55 66 77
      2     17540.300 ST          Rx    00 00 00 08
      3     17700.300 RR     0704 Rx 1
      4     19295.400 DT     0123 Tx 3  0A 0B 0C
      5     19296.400 FD     0124 Tx 12 00 01 02 03 04 05 06 07 08 09 0A 0B
""",
    "2.1": """;$FILEVERSION=2.1
;$STARTTIME=44548.6028595139
;$COLUMNS=N,O,T,B,I,d,R,L,D
      1     17535.400 DT 1  00000100 Tx -  8    00 11 22 33 44 55 66 77
      2     17540.300 ST 1         - Rx -  4    00 00 00 08
      3     17700.300 RR 2      0704 Rx -  1
      4     19295.400 DT 2      0123 Tx -  3    0A 0B 0C
      5     19296.400 ER 2         - Rx -  5    04 00 00 00 00
""",
}


@pytest.mark.parametrize("version", list(TRC))
def test_each_trc_version_equals_python_can(tmp_path, version):
    path = tmp_path / "v.trc"
    path.write_text(TRC[version])
    ours, theirs = read_frames(path, "trc", []), read_with_python_can(path, "trc")
    assert ours.skipped.pop("error frames", 0) == (1 if version == "2.1" else 0)  # python-can skips ER lines
    same_frames(ours, theirs, time_atol_ns=1000)
    assert ours.ids.tolist()[:2] == [0x100, 0x123] and ours.extended.tolist()[:2] == [True, False]
    assert ours.time_ns[1] - ours.time_ns[0] == 1_760_000_000 and ours.data[1, :3].tolist() == [10, 11, 12]


def test_trc_1_2_has_a_bus_column(tmp_path):
    # python-can reads 1.2 as 1.0 (its bus column taken for the ID); the format's columns are read here
    path = tmp_path / "v12.trc"
    path.write_text(";$FILEVERSION=1.2\n;$STARTTIME=44548.6\n     1)      1059.900 1  Rx        0300  2  0A 0B\n"
                    "     2)      1060.900 2  Tx    18FF0A01  1  FF\n")  # fmt: skip
    f = read_frames(path, "trc", [])
    assert f.ids.tolist() == [0x300, 0x18FF0A01] and f.extended.tolist() == [False, True]
    assert f.buses == ["1", "2"] and f.bus.tolist() == [0, 1] and f.time_ns.tolist() == [1_059_900_000, 1_060_900_000]
    assert f.data[:, :2].tolist() == [[10, 11], [255, 0]]
    path.write_text(";$FILEVERSION=3.0\n")
    with pytest.raises(InputFileError, match=r"v12.trc: TRC file version 3.0 is not read \(1.0 to 2.1 are\)"):
        read_frames(path, "trc", [])


# --- bad lines, cut traces, chunks, memory ---------------------------------------------------------------


@pytest.mark.parametrize(("name", "kind", "bad", "why"), [
    ("can.asc", "asc", " 1.000000 1  1G1             Rx   d 8 06 00 FF FC 00 00 00 00", "no CAN ID"),
    ("can.asc", "asc", " 1.000000 1  101             Rx   d 8 06 00 FF FC 00 0Z 00 00", "a data byte that does not parse"),
    ("can.log", "candump", "(1767225601.000000) can0 101 0600FFFC00000000", "not '(TIME) IFACE ID#DATA'"),
    ("can.log", "candump", "(1767225601.000000) can0 101#0600FFFC0000000", "data that are not hex bytes"),
    ("can.log", "candump", "1767225601.000000 can0 101#0600FFFC00000000", "no time stamp"),
    ("can.trc", "trc", "    99         1.000 DT 1      0101 Rx -  8    06 00 FG", "a data byte that is not a hex"),
    ("can.trc", "trc", "    99         1.0x0 DT 1      0101 Rx -  1    06", "no time offset"),
])  # fmt: skip
def test_a_line_that_does_not_parse_is_one_error_naming_it(tmp_path, name, kind, bad, why, monkeypatch):
    lines = (SAMPLES / name).read_text().split("\n")
    at = len(lines) // 2
    lines.insert(at, bad)
    path = tmp_path / name
    path.write_text("\n".join(lines))
    monkeypatch.setattr(text, "CHUNK", 8192)  # the line in a later chunk: its number counted over the chunks
    with pytest.raises(InputFileError, match=rf"{path.name}: line {at + 1}: {re.escape(why)}.*not a readable"):
        read_frames(path, kind, [])
    res = CliRunner().invoke(cli, ["info", str(path), "--map", str(SAMPLES / "can.toml")])
    assert res.exit_code == 3 and res.output.count("Error:") == 1 and "Traceback" not in res.output
    assert f"line {at + 1}:" in res.output


@pytest.mark.parametrize(("name", "kind"), [("can.log", "candump"), ("can.trc", "trc")])
def test_a_trace_cut_inside_its_last_time_stamp_is_read_without_it(tmp_path, name, kind):
    data = (SAMPLES / name).read_bytes()
    cut_at = data.index(b"\n", len(data) // 2) + 6  # a few bytes into a line (python-can fails on such a candump line)
    path = tmp_path / name
    path.write_bytes(data[:cut_at])
    notes = []
    ours = read_frames(path, kind, notes)
    whole = read_frames(SAMPLES / name, kind, [])
    assert notes and "it ends inside a line): read the" in notes[0] and "the last line, which may be cut, left out" \
        in notes[0]  # fmt: skip
    for field in FIELDS + ("time_ns",):
        np.testing.assert_array_equal(getattr(ours, field), getattr(whole, field)[: len(ours)], err_msg=field)
    lines = tmp_path / f"lines{path.suffix}"
    lines.write_bytes(data[: data.rindex(b"\n", 0, cut_at) + 1])
    assert len(ours) == len(read_frames(lines, kind, [])) > 1000  # every whole line's frame


def test_an_asc_without_its_closing_line_but_whole_lines_keeps_every_frame(tmp_path):
    data = (SAMPLES / "can.asc").read_bytes()
    cut_at = data.index(b"\n", len(data) // 2) + 1
    path = tmp_path / "whole_lines.asc"
    path.write_bytes(data[:cut_at])
    notes = []
    ours = read_frames(path, "asc", notes)
    assert notes == [f"{path}: truncated ASC file (no 'End TriggerBlock' line at its end): read its {len(ours)} "
                     f"frames up to t = {(ours.time_ns[-1] - ours.time_ns[0]) / 1e9:.6g} s, up to its last line "
                     "break"]  # fmt: skip
    same_frames(ours, read_with_python_can(path, "asc"))


@pytest.mark.parametrize(("name", "kind"), [("can.asc", "asc"), ("can.log", "candump"), ("can.trc", "trc")])
def test_chunks_of_any_size_give_the_same_frames(monkeypatch, name, kind):
    whole = read_frames(SAMPLES / name, kind, [])
    for size in (1000, 4093, 65536):
        monkeypatch.setattr(text, "CHUNK", size)
        part = read_frames(SAMPLES / name, kind, [])
        for field in FIELDS + ("time_ns", "bus"):
            np.testing.assert_array_equal(getattr(part, field), getattr(whole, field), err_msg=(size, field))


def test_a_long_trace_takes_about_its_frames_memory_not_the_files(tmp_path, monkeypatch):
    """Read in chunks: the peak is the frames as arrays (24 bytes each, twice while joined) and a chunk's work."""
    lines = (SAMPLES / "can.log").read_bytes().split(b"\n")[:-1]
    big = tmp_path / "big.log"
    with open(big, "wb") as fh:
        for _ in range(8):  # 60,000 frames, 3 MB
            fh.write(b"\n".join(lines) + b"\n")
    monkeypatch.setattr(text, "CHUNK", 1 << 18)
    tracemalloc.start()
    try:
        frames = read_frames(big, "candump", [])
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert len(frames) == 8 * len(lines)
    assert peak < 2 * big.stat().st_size, (peak, big.stat().st_size)


def test_a_file_without_line_breaks_is_refused_not_read_whole(tmp_path, monkeypatch):
    monkeypatch.setattr(text, "CHUNK", 1 << 16)
    path = tmp_path / "one.log"
    path.write_bytes(b"(1.0) can0 1#00 " * ((text.MAX_LINE >> 4) + 10))
    with pytest.raises(InputFileError, match=r"one.log: line 1: longer than 1 MB, not a line of a candump trace"):
        read_frames(path, "candump", [])
