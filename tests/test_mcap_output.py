"""The MCAP output's records against the ``mcap`` package's own ``Writer`` fed one message at a time.

epslog makes a block's message records at once and writes the chunks, message
indexes and summary itself (``epslog/outputs/mcap.py``); the reference here is
the plain way, ``Writer.add_message`` per message with the same JSON texts.
Read back by the package's seeking and streaming readers (CRCs checked), the
two files must hold the same schemas, channels, messages (sequence, times,
bytes, order), metadata, statistics and chunk spans, and every message index
must point at its messages.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import zstandard
from click.testing import CliRunner
from mcap.reader import NonSeekingReader, make_reader

from epslog.cli import cli
from epslog.errors import DataError
from epslog.io import ReadOptions, read_log
from epslog.log import REQUIRED
from epslog.outputs.formats import OutputColumn
from epslog.outputs.mcap import BATCH_ROWS, open_mcap, schema_of, topic_of

NS = 1_000_000_000
ORIGIN = 1_767_225_600 * NS  # 2026-01-01 00:00:00 UTC
FORMATS = Path(__file__).resolve().parents[1] / "sample_logs" / "formats"
MCAP_LOG, MCAP_MAP = FORMATS / "json.mcap", FORMATS / "mcap.toml"
COLUMNS = [
    OutputColumn(name="time", unit="s", comment="time", group=""),
    OutputColumn(name="driver_torque_est", unit="Nm", comment="estimated driver torque", group="estimates"),
    OutputColumn(name="rack_force_est", unit="N", comment="estimated rack force", group="estimates"),
    OutputColumn(name="kappa5", unit="", comment="an adaptive gain, never computed here", group="estimates"),
    OutputColumn(name="wheel_velocity", unit="rad/s", comment="the log's wheel velocity", group="log"),
]
SPECIAL = [0.0, -0.0, 0.1, 1e-300, 5e-324, 1.7976931348623157e308, -123456789.0, 1e21, 2.5e-7]


def blocks(rng: np.random.Generator) -> list[dict[str, np.ndarray]]:
    """Three blocks of a jittered 1 kHz log: 12 000 rows, 9 000 rows, then 100 rows of nothing but NaN.

    Some values are NaN or infinite (no message), one column is NaN
    throughout (a channel without messages), and the first block holds
    values whose JSON text is awkward (signed zero, subnormal, the largest
    float).
    """
    sizes, out, t0 = (12_000, 9_000, 100), [], 0.0
    for n in sizes:
        time = t0 + np.arange(n) * 1e-3 + rng.uniform(0, 2e-4, n)
        t0 = float(time[-1]) + 1e-3
        block = {"time": time, "kappa5": np.full(n, np.nan)}
        for name, scale in (("driver_torque_est", 3.0), ("rack_force_est", 4e3), ("wheel_velocity", 2.0)):
            v = rng.normal(0.0, scale, n)
            v[rng.random(n) < 0.05] = np.nan
            v[rng.random(n) < 0.01] = np.inf
            block[name] = v
        if n == sizes[-1]:
            block |= {c.name: np.full(n, np.nan) for c in COLUMNS[1:]}
        out.append(block)
    out[0]["driver_torque_est"][: len(SPECIAL)] = SPECIAL
    return out


def reference(path: Path, blocks: list[dict], metadata: dict[str, str], columns=COLUMNS, origin_ns=ORIGIN) -> None:
    """The rows written by the mcap package's ``Writer``, one ``add_message`` a message, in log-time order."""
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as fh:
        w = Writer(fh, compression=CompressionType.ZSTD)
        w.start(profile="", library="epslog")
        ids = []
        for c in columns[1:]:
            sid = w.register_schema(name=f"epslog.{c.group}.{c.name}", encoding="jsonschema",
                                    data=json.dumps(schema_of(c)).encode())  # fmt: skip
            ids.append(w.register_channel(topic=topic_of(c), message_encoding="json", schema_id=sid,
                                          metadata={"unit": c.unit, "description": c.comment}))  # fmt: skip
        seq = [0] * len(ids)
        for block in blocks:
            ns = (origin_ns + np.round(block["time"] * 1e9).astype(np.int64)).tolist()
            values = [block[c.name] for c in columns[1:]]
            texts = [pa.array(np.nan_to_num(v, posinf=0.0)).cast(pa.string()).to_pylist() for v in values]
            for i, t in enumerate(ns):
                for k, cid in enumerate(ids):
                    if np.isfinite(values[k][i]):
                        data = f'{{"timestamp":{{"sec":{t // NS},"nsec":{t % NS}}},"value":{texts[k][i]}}}'
                        w.add_message(cid, log_time=t, publish_time=t, data=data.encode(), sequence=seq[k])
                        seq[k] += 1
        w.add_metadata("epslog", metadata)
        w.finish()


def contents(path: Path) -> dict:
    """What the mcap package's seeking reader (chunk CRCs checked) finds in ``path``."""
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        header = reader.get_header()
        return {
            "header": (header.profile, header.library),
            "schemas": summary.schemas,
            "channels": summary.channels,
            "statistics": summary.statistics,
            "chunks": [(c.message_start_time, c.message_end_time, c.uncompressed_size) for c in summary.chunk_indexes],
            "messages": [(c.topic, s.name, m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)
                         for s, c, m in reader.iter_messages(log_time_order=False)],  # fmt: skip
            "metadata": [(m.name, m.metadata) for m in reader.iter_metadata()],
        }


def window(path: Path, start: int, end: int) -> list:
    """The messages in ``[start, end)`` [ns], by a query that picks chunks by their indexes."""
    with open(path, "rb") as fh:
        return [(m.channel_id, m.sequence, m.log_time, m.data)
                for _, _, m in make_reader(fh).iter_messages(starting_at=start, ending_before=end)]  # fmt: skip


def check_crcs_and_indexes(path: Path) -> int:
    """Check the data section and summary CRCs and every chunk's message indexes; the chunks' count.

    Read with ``struct`` from the MCAP spec's layout: each message index entry
    must point at a Message record of its channel and log time in the
    decompressed chunk, and the entries must name every message of it.
    """
    data = path.read_bytes()
    with open(path, "rb") as fh:  # the streaming reader checks every chunk's CRC and the data section's
        streamed = sum(1 for _ in NonSeekingReader(fh, validate_crcs=True).iter_messages())
    footer = len(data) - 8 - 29
    assert data[footer] == 0x02
    summary_start, summary_offsets, summary_crc = struct.unpack_from("<QQI", data, footer + 9)
    assert summary_crc == zlib.crc32(data[summary_start:footer + 25]) and summary_offsets > summary_start
    assert data[summary_start - 13] == 0x0F  # the data end record, its CRC that of every byte before it
    assert struct.unpack_from("<I", data, summary_start - 4)[0] == zlib.crc32(data[:summary_start - 13]) != 0
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    indexed = 0
    for ci in summary.chunk_indexes:
        at = ci.chunk_start_offset
        assert data[at] == 0x06 and ci.compression == "zstd"
        (clen,) = struct.unpack_from("<I", data, at + 37)
        (n,) = struct.unpack_from("<Q", data, at + 41 + clen)
        records = zstandard.ZstdDecompressor().decompress(data[at + 49 + clen:at + 49 + clen + n])
        assert len(records) == ci.uncompressed_size and ci.chunk_length == 49 + clen + n
        messages, pos = set(), 0
        while pos < len(records):  # the chunk's records: the first chunk opens with the schemas and channels
            op, length = struct.unpack_from("<BQ", records, pos)
            if op == 0x05:
                messages.add(pos)
            pos += 9 + length
        assert pos == len(records)
        pointed = set()
        for cid, offset in ci.message_index_offsets.items():
            op, _, ch, n = struct.unpack_from("<BQHI", data, offset)
            assert op == 0x07 and ch == cid
            entries = np.frombuffer(data, dtype="<u8", count=n // 8, offset=offset + 15).reshape(-1, 2)
            for t, o in entries.tolist():
                assert struct.unpack_from("<BQHIQ", records, o)[::2] == (0x05, cid, t)
                pointed.add(o)
            indexed += len(entries)
        assert pointed == messages
    assert indexed == streamed == summary.statistics.message_count
    return len(summary.chunk_indexes)


def test_a_long_log_holds_what_the_mcap_writer_writes_message_by_message(tmp_path):
    rows = blocks(np.random.default_rng(7))
    meta = {"method": "the observer", "params": "a.toml"}
    ours, ref = tmp_path / "ours.mcap", tmp_path / "ref.mcap"
    with open_mcap(ours, COLUMNS, metadata=meta, origin_ns=ORIGIN) as out:
        for block in rows:
            out.write(block)
    reference(ref, rows, meta)
    got, want = contents(ours), contents(ref)
    assert got == want
    assert sum(b["time"].size for b in rows) > BATCH_ROWS  # blocks sent in batches, chunks across them
    assert len(got["chunks"]) > 3
    stats = got["statistics"]
    assert stats.message_count == len(got["messages"]) == sum(
        int(np.isfinite(b[c.name]).sum()) for b in rows for c in COLUMNS[1:])  # fmt: skip
    assert 3 not in stats.channel_message_counts  # kappa5: a channel, no message
    assert got["messages"][0][6].startswith(b'{"timestamp":{"sec":1767225600,"nsec":')
    for _, _, _, _, t, _, payload in got["messages"][:50]:
        msg = json.loads(payload)
        assert msg["timestamp"]["sec"] * NS + msg["timestamp"]["nsec"] == t
    first = [m[6] for m in got["messages"] if m[0] == "/estimates/driver_torque_est"][: len(SPECIAL)]
    assert [json.loads(m)["value"] for m in first] == SPECIAL  # exact: shortest round-trip texts
    assert first[1].endswith(b',"value":-0}')  # the sign of zero is in the text (Python's json reads it as 0)
    assert check_crcs_and_indexes(ours) == len(got["chunks"])
    times = [m[4] for m in got["messages"]]
    assert times == sorted(times)
    for a, b in ((times[0], times[0] + 1), (times[5000], times[30_000]), (times[-100], times[-1] + 1)):
        assert window(ours, a, b) == window(ref, a, b) == [(m[2], m[3], m[4], m[6]) for m in got["messages"]
                                                           if a <= m[4] < b]  # fmt: skip


def test_a_file_of_no_message_is_still_complete(tmp_path):
    ours, ref = tmp_path / "ours.mcap", tmp_path / "ref.mcap"
    empty = {"time": np.arange(10) * 1e-3} | {c.name: np.full(10, np.nan) for c in COLUMNS[1:]}
    with open_mcap(ours, COLUMNS, metadata={"a": "b"}, origin_ns=ORIGIN) as out:
        out.write(empty)
    reference(ref, [empty], {"a": "b"})
    got = contents(ours)
    assert got == contents(ref)
    assert got["messages"] == [] and got["statistics"].chunk_count == 0 and len(got["channels"]) == 4


@pytest.fixture(scope="module")
def estimated(tmp_path_factory):
    """``estimate -o`` of the MCAP sample log with ``--with-inputs``, to Parquet and to MCAP (several blocks)."""
    tmp = tmp_path_factory.mktemp("mcap")
    mp = pytest.MonkeyPatch()
    mp.setattr("epslog.outputs.tables.ROW_GROUP_ROWS", 700)
    for suffix in (".parquet", ".mcap"):
        res = CliRunner().invoke(cli, ["estimate", str(MCAP_LOG), "--map", str(MCAP_MAP), "-o",
                                       str(tmp / f"est{suffix}"), "--with-inputs"], catch_exceptions=False)  # fmt: skip
        assert res.exit_code == 0, res.output
    mp.undo()
    return pq.read_table(tmp / "est.parquet"), tmp / "est.mcap"


def test_estimate_with_inputs_writes_the_messages_the_mcap_writer_would(tmp_path, estimated):
    table, ours = estimated
    got = contents(ours)
    by_topic = {c.topic: c for c in got["channels"].values()}
    columns = [COLUMNS[0]] + [OutputColumn(name=c.topic.rsplit("/", 1)[1], unit=c.metadata["unit"],
                                           comment=c.metadata["description"], group=c.topic.split("/")[1])
                              for c in by_topic.values()]  # fmt: skip
    origin = int(table.schema.metadata[b"epslog.time_origin_ns"])
    rows = {"time": table["time"].to_numpy()} | {c.name: table[c.name].to_numpy() for c in columns[1:]}
    ref = tmp_path / "ref.mcap"
    reference(ref, [rows], got["metadata"][0][1], columns, origin)
    want = contents(ref)
    assert got["messages"] == want["messages"] and got["statistics"] == want["statistics"]
    assert got["schemas"] == want["schemas"] and got["channels"] == want["channels"]
    assert {"/log/wheel_velocity", "/estimates/driver_torque_est"} <= set(by_topic)
    check_crcs_and_indexes(ours)


def test_epslog_reads_its_mcap_back_with_the_checks_of_its_reader(tmp_path, estimated):
    table, ours = estimated
    mapping = tmp_path / "map.toml"
    mapping.write_text("[channels]\n" + "".join(f'{n} = "/log/{n}.value"\n' for n in REQUIRED)
                       + 'rack_force = "/estimates/rack_force_est.value"\n')  # fmt: skip
    log = read_log(ours, ReadOptions(mapping=mapping), channels=("rack_force",))
    for n in REQUIRED:
        assert np.array_equal(log[n], table[n].to_numpy())
    assert np.array_equal(log["rack_force"], table["rack_force_est"].to_numpy())


def test_an_error_while_chunks_are_being_written_leaves_no_file_nor_thread(tmp_path):
    import threading

    rows = blocks(np.random.default_rng(3))[0]
    before = threading.active_count()
    late = {name: v[:10] for name, v in rows.items()} | {"time": np.arange(10) * 1e-3 - 1e3}  # before 1970
    with pytest.raises(DataError, match="comes before MCAP's time 0"):
        with open_mcap(tmp_path / "est.mcap", COLUMNS, origin_ns=500 * NS) as out:
            out.write(rows)  # several chunks handed to the writing thread
            out.write(late)
    assert list(tmp_path.iterdir()) == [] and threading.active_count() == before
