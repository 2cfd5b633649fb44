"""Damage that raised a library's exception (a traceback, exit 1) in the BLF, ROS 1 bag, DBC, DAQ CSV, CSV and TDMS
readers: each is one error line naming the file (exit 3), or a read with a warning."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from epslog.errors import InputFileError
from epslog.io import read_log

REPO = Path(__file__).resolve().parent.parent
SAMPLES = REPO / "sample_logs" / "formats"


def mutant(tmp_path: Path, name: str, edits: dict[int, int] | None = None, zero: tuple[int, int] | None = None,
           cut: int | None = None) -> Path:  # fmt: skip
    data = bytearray((SAMPLES / name).read_bytes())
    for at, value in (edits or {}).items():
        data[at] = value
    if zero is not None:
        data[zero[0] : zero[1]] = bytes(zero[1] - zero[0])
    if cut is not None:
        del data[cut:]
    out = tmp_path / name
    out.write_bytes(bytes(data))
    return out


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "epslog", *args], capture_output=True, text=True, cwd=REPO,
                          timeout=120)  # fmt: skip


@pytest.mark.parametrize(
    ("edits", "why"),
    [({144 + 40: 0x00, 144 + 41: 0x00}, "does not decompress"),  # the first container's zlib header
     ({15398: 0x8F}, "corrupt BLF file")],
)  # fmt: skip
def test_a_corrupt_blf_container_is_one_error_not_a_buffer_error(tmp_path, edits, why):
    """The error was raised while views of the memory map were alive: closing the map raised BufferError."""
    path = mutant(tmp_path, "can.blf", edits)
    with pytest.raises(InputFileError, match=why):
        read_log(path, mapping=SAMPLES / "can.toml")


def test_a_blf_cut_inside_a_container_header_is_read_as_truncated(tmp_path):
    from epslog.io.can.blf import read_blf

    notes: list[str] = []
    frames = read_blf(mutant(tmp_path, "can.blf", cut=164), notes)
    assert len(frames) == 0
    assert notes == [f"{tmp_path / 'can.blf'}: truncated BLF file (164 bytes): the log container at byte 144 is "
                     "cut short in its header; read the 0 frames before it"]  # fmt: skip


@pytest.mark.parametrize(
    ("edits", "zero", "says"),
    [({71954: 0x69}, None, "LZ4F_decompress failed"),  # inside an lz4 chunk
     (None, (226178, 229273), "a record does not match the bag's index")],  # a chunk's records vs the index
)  # fmt: skip
def test_a_corrupt_ros1_chunk_is_one_error(tmp_path, edits, zero, says):
    path = mutant(tmp_path, "ros1.bag", edits, zero)
    with pytest.raises(InputFileError, match=rf"corrupt or truncated ROS 1 bag \(rosbags says: {says}"):
        read_log(path, mapping=SAMPLES / "mcap.toml")


def test_a_corrupt_zstd_chunk_in_a_ros2_bag_mcap_storage_is_one_error(tmp_path):
    bag = tmp_path / "ros2_mcap"
    bag.mkdir()
    (bag / "metadata.yaml").write_bytes((SAMPLES / "ros2_mcap" / "metadata.yaml").read_bytes())
    data = bytearray((SAMPLES / "ros2_mcap" / "ros2_mcap.mcap").read_bytes())
    data[39028] = 0x63  # inside the first chunk's zstd frame
    (bag / "ros2_mcap.mcap").write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=r"corrupt or truncated ROS 2 bag \(rosbags says: .*(?i:zstandard)"):
        read_log(bag, mapping=SAMPLES / "mcap.toml")


def test_a_float_value_type_on_a_16_bit_signal_is_one_error(tmp_path):
    dbc = (SAMPLES / "eps.dbc").read_text() + "SIG_VALTYPE_ 257 TorsionBarTrq : 1;\n"
    (tmp_path / "eps.dbc").write_text(dbc)
    (tmp_path / "can.toml").write_text((SAMPLES / "can.toml").read_text())
    res = run("info", str(SAMPLES / "can.blf"), "--map", str(tmp_path / "can.toml"))
    assert res.returncode == 3, res.stderr
    assert "Traceback" not in res.stderr
    assert res.stderr.strip().splitlines()[-1] == (
        f"Error: {tmp_path / 'eps.dbc'}: signal 'EPS_1.TorsionBarTrq' is an IEEE float (SIG_VALTYPE_) of 16 bits; "
        "a float has 32 or 64"
    )


def test_info_on_a_daq_export_with_two_rows_of_the_slow_channel_swapped(tmp_path):
    """The rack force's finite samples go back in time: info describes the column and names the row."""
    lines = (SAMPLES / "daq_export.csv").read_text().split("\n")
    first = next(k for k, line in enumerate(lines) if line[:1].isdigit())
    rack = [k for k in range(first, len(lines)) if lines[k].split(",")[4:5] not in ([""], [])]
    a, b = rack[20], rack[21]
    lines[a], lines[b] = lines[b], lines[a]
    path = tmp_path / "daq.csv"
    path.write_text("\n".join(lines))
    res = run("info", str(path), "--map", str(SAMPLES / "daq_export.toml"))
    assert "Traceback" not in res.stderr and res.returncode in (0, 3), res.stderr
    out = res.stdout + res.stderr
    assert "the times of its finite samples do not increase" in out
    assert "time goes backwards at row" in out


def test_mutants_of_the_blf_end_in_an_error_or_frames(tmp_path):
    """Seeded flips over the whole file, in process (the fuzz suite runs them as commands)."""
    from epslog.errors import EpslogError

    data = (SAMPLES / "can.blf").read_bytes()
    rng = np.random.default_rng(7)
    for k in range(40):
        b = bytearray(data)
        at = int(rng.integers(0, len(b)))
        b[at] = int(rng.integers(0, 256))
        path = tmp_path / f"m{k}.blf"
        path.write_bytes(bytes(b))
        try:
            read_log(path, mapping=SAMPLES / "can.toml")
        except EpslogError:
            pass
        except Exception as exc:  # noqa: BLE001  (what the test is for: nothing else escapes)
            pytest.fail(f"b[{at}]={b[at]:#x}: {type(exc).__name__}: {exc}")


def test_a_csv_row_that_is_not_utf8_gives_only_the_error_of_its_line(tmp_path):
    """pyarrow decodes a bad row for its handler and printed the decoding error as "Exception ignored"."""
    data = bytearray((SAMPLES / "canonical.csv").read_bytes())
    comma = data.index(b",", 6000)
    data[comma] = 0xFF  # one field fewer, and a byte that is not UTF-8
    path = tmp_path / "bad.csv"
    path.write_bytes(bytes(data))
    line = data[:comma].count(b"\n") + 1
    res = run("info", str(path))
    assert res.returncode == 3
    (only,) = res.stderr.splitlines()
    assert only.startswith(f"Error: {path}: line {line} has 6 fields, the header has 7 (truncated or corrupt file")


def test_a_number_with_an_underscore_is_not_a_number(tmp_path):
    """Python's float reads 0.11_5, Arrow's cast does not: the cell is named, not a traceback."""
    from epslog.errors import DataError

    text = (SAMPLES / "daq_export.csv").read_text().replace("0.057295779513082325", "0.0572957795_13082325", 1)
    path = tmp_path / "daq.csv"
    path.write_text(text)
    with pytest.raises(DataError, match=r"column 'SWA_Speed', row 1 \(line 10\): '0.0572957795_13082325' is not"):
        read_log(path, mapping=SAMPLES / "daq_export.toml")


@pytest.mark.parametrize(
    ("field", "value", "says"),
    [(4, 0x7777, r"its metadata do not parse \(npTDMS: 'Unrecognised data type'\)"),  # the channel's data type
     (8, 3, r"its metadata do not parse \(npTDMS: 'Data dimension is not 1'\)")],  # its dimension
)  # fmt: skip
def test_a_corrupt_tdms_raw_data_index_is_one_error(tmp_path, field, value, says):
    """npTDMS raises a KeyError or a ValueError of its own from the metadata: one error line, no traceback."""
    import struct

    data = bytearray((SAMPLES / "daq_waveforms.tdms").read_bytes())
    at = data.index(b"/'DAQ'/'SWA_Speed'") + len(b"/'DAQ'/'SWA_Speed'") + field
    data[at : at + 4] = struct.pack("<I", value)
    path = tmp_path / "daq_waveforms.tdms"
    path.write_bytes(bytes(data))
    res = run("estimate", str(path), "--map", str(SAMPLES / "daq_waveforms.toml"), "-o", str(tmp_path / "e.csv"))
    assert res.returncode == 3
    (only,) = res.stderr.splitlines()
    assert re.fullmatch(rf"Error: {re.escape(str(path))}: corrupt TDMS file: {says}", only), only
    assert not (tmp_path / "e.csv").exists()


def test_a_mat_array_of_a_class_scipy_does_not_know_is_one_error(tmp_path):
    """An array's flags zeroed: scipy's reader stops with an UnboundLocalError of its own."""
    path = mutant(tmp_path, "mat_simulink.mat", zero=(145256, 145264))
    with pytest.raises(InputFileError, match=r"mat_simulink.mat: not a readable MAT file \(cut short or corrupt\?\): "
                                             r"an array of a class scipy does not know"):  # fmt: skip
        read_log(path, mapping=SAMPLES / "mat_simulink.toml")
