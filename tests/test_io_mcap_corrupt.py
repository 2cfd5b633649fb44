"""MCAP damage: bytes that are there but wrong are one error before any reader sees them; indexes that do not
match their sound records are read around with a warning; a hostile length never reaches an allocation."""

from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np
import pytest
from test_io_mcap import MAP, check, make_topics

from epslog.errors import EpslogWarning, InputFileError
from epslog.io import read_log
from epslog.io.mcap import McapSource
from epslog.testing.writers import write_mcap_log

SAMPLES = Path(__file__).resolve().parent.parent / "sample_logs" / "formats"


def records(data: bytes) -> list[tuple[int, int, int]]:
    """``(offset, opcode, length)`` of the records of an MCAP file, up to its footer (the spec's framing)."""
    out, at = [], 8
    while at + 9 <= len(data):
        op, length = struct.unpack_from("<BQ", data, at)
        out.append((at, op, length))
        if op == 0x02:
            break
        at += 9 + length
    return out


def first(data: bytes, op: int) -> tuple[int, int]:
    return next((at, length) for at, o, length in records(data) if o == op)


@pytest.mark.parametrize(("offset", "value"), [(561, 0x45), (35693, 0x50)])
def test_the_flips_that_aborted_and_hung_the_compiled_reader_are_one_error(tmp_path, offset, value):
    """A record length inside a chunk (an allocation of 7e18 bytes) and a zstd frame that does not decompress
    (a reader spinning for ever): both in the first chunk of the sample, at byte 31."""
    data = bytearray((SAMPLES / "json.mcap").read_bytes())
    data[offset] = value
    bad = tmp_path / "a.mcap"
    bad.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=r"^.*a\.mcap: corrupt MCAP file \(a .*chunk.*, at byte 31\)$"):
        McapSource(bad)


@pytest.mark.parametrize(("encoding", "compression"), [("json", "zstd"), ("protobuf", "lz4"), ("ros2", "zstd")])
def test_a_chunk_that_does_not_match_its_crc_is_one_error(tmp_path, encoding, compression):
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding=encoding, compression=compression, chunk_size=4096)
    data = bytearray(path.read_bytes())
    at, length = first(bytes(data), 0x06)
    data[at + 9 + length - 40] ^= 0x01  # a bit of the compressed records, near the chunk's end
    path.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=rf"corrupt MCAP file \(a .*chunk.*, at byte {at}\)"):
        read_log(path, mapping=MAP)


def test_a_hostile_record_length_inside_an_uncompressed_chunk_without_crc(tmp_path):
    """Without a CRC the records themselves are walked: a length past the chunk is caught, not allocated."""
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="json", compression="none", chunk_size=4096)
    data = bytearray(path.read_bytes())
    at, _ = first(bytes(data), 0x06)
    body = at + 9
    struct.pack_into("<I", data, body + 24, 0)  # no CRC
    (n,) = struct.unpack_from("<I", data, body + 28)
    recs = body + 32 + n + 8
    inner = [(k, op) for k, op, _ in records(b"\x00" * 8 + bytes(data[recs:]))]
    msg = next(k for k, op in inner if op == 0x05) - 8 + recs  # the chunk's first message
    struct.pack_into("<Q", data, msg + 1, (1 << 63) - 1)
    path.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=rf"corrupt MCAP file \(.*at byte {at}\)"):
        read_log(path, mapping=MAP)


def test_a_chunk_declaring_a_huge_uncompressed_size_is_one_error(tmp_path):
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="ros2", chunk_size=4096)
    data = bytearray(path.read_bytes())
    at, _ = first(bytes(data), 0x06)
    struct.pack_into("<Q", data, at + 9 + 16, 1 << 40)
    path.write_bytes(bytes(data))
    with pytest.raises(InputFileError, match=rf"a chunk that declares {1 << 40} uncompressed bytes, at byte {at}"):
        read_log(path, mapping=MAP)


@pytest.mark.parametrize("encoding", ["json", "protobuf", "ros2"])
def test_a_damaged_message_index_is_read_around_with_a_warning(tmp_path, encoding):
    """The chunks are sound: every message is read, by the pure-Python engine, and the warning says why."""
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding=encoding, chunk_size=4096)
    data = bytearray(path.read_bytes())
    at, _ = first(bytes(data), 0x07)
    struct.pack_into("<Q", data, at + 9 + 6 + 8, 1 << 33)  # the first entry's offset, past its chunk
    path.write_bytes(bytes(data))
    with pytest.warns(EpslogWarning, match=rf"corrupt MCAP index \(a message index .*, at byte {at}\)"):
        log = read_log(path, mapping=MAP)
    assert log.metadata["reader"]["engine"] == "python"
    check(log, t, topics)
    assert len(log) == int(np.sum(t <= topics[2].time[-1]))


def test_a_summary_that_does_not_match_its_crc_is_read_around_with_a_warning(tmp_path):
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="json", chunk_size=4096)
    data = bytearray(path.read_bytes())
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)
    assert struct.unpack_from("<I", data, len(data) - 8 - 4)[0] != 0  # the writer set the summary CRC
    data[summary_start + 20] ^= 0x10  # inside the first schema of the summary
    path.write_bytes(bytes(data))
    with pytest.warns(EpslogWarning, match="summary section that does not match its CRC"):
        log = read_log(path, mapping=MAP)
    check(log, t, topics)


def test_a_summary_whose_chunk_index_points_elsewhere(tmp_path):
    """A chunk index that names no chunk (its CRC recomputed, as a careless tool would): read without it."""
    t, topics = make_topics()
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="protobuf", chunk_size=4096)
    data = bytearray(path.read_bytes())
    (summary_start,) = struct.unpack_from("<Q", data, len(data) - 8 - 20)
    index = next(at for at, op, _ in records(bytes(data)) if op == 0x08 and at >= summary_start)
    struct.pack_into("<Q", data, index + 9 + 16, 12345)  # chunk_start_offset
    footer = len(data) - 8 - 29
    struct.pack_into("<I", data, footer + 25, zlib.crc32(bytes(data[summary_start : footer + 25])))
    path.write_bytes(bytes(data))
    with pytest.warns(EpslogWarning, match=rf"a chunk index that points at no chunk \(byte 12345\), at byte {index}"):
        log = read_log(path, mapping=MAP)
    check(log, t, topics)


@pytest.mark.parametrize("chunked", [True, False])
def test_a_hostile_length_in_the_last_record_of_a_truncated_file(tmp_path, chunked):
    """The record the file ends in declares 2^62 bytes: read up to it (the pure-Python engine reads only the
    complete records the check walked), with the truncation warning."""
    t, topics = make_topics(n=2000)
    path = write_mcap_log(tmp_path / "x.mcap", topics, encoding="ros2", chunk_size=8192, chunked=chunked,
                          message_indexes=False)  # fmt: skip
    data = bytearray(path.read_bytes()[: int(path.stat().st_size * 0.6)])
    last = records(bytes(data))[-1][0]
    struct.pack_into("<Q", data, last + 1, 1 << 62)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(bytes(data))
    with pytest.warns(EpslogWarning, match=rf"truncated MCAP file \(it ends inside a .* at byte {last} of"):
        log = read_log(cut, mapping=MAP)
    assert 0 < len(log) < len(t)
    check(log, t, topics)
