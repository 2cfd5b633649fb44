"""``estimate -o`` to MF4 and MCAP (the overlay tools' formats), ``--with-inputs``, ``-o -``: read back with the
tools' own readers (asammdf, the mcap package) and with epslog's, against the Parquet output of the same run."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.io import ReadOptions, read_log
from epslog.log import OPTIONAL, REQUIRED, UNITS
from epslog.observers.estimates import Estimates
from epslog.observers.methods import METHODS
from epslog.outputs.formats import OUTPUT_FORMATS, output_format, suffixes_text, time_origin_ns

FORMATS = Path(__file__).resolve().parents[1] / "sample_logs" / "formats"
MCAP_LOG, MCAP_MAP = FORMATS / "json.mcap", FORMATS / "mcap.toml"  # 3 s, its log times from 2026-01-01
ESTIMATES = [c for c in Estimates.COLUMNS if c != "time"]
NO_GAIN = next(m.name for m in METHODS.values() if not m.has_adaptive_gain)


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def estimate(log, out, *extra, blocks=True, monkeypatch=None):
    """``epslog estimate`` of ``log`` to ``out``; with ``monkeypatch``, in blocks of 700 rows (several per log)."""
    if monkeypatch is not None:
        monkeypatch.setattr("epslog.outputs.tables.ROW_GROUP_ROWS", 700)
    mapping = ["--map", MCAP_MAP] if Path(log) == MCAP_LOG else []
    res = run("estimate", log, *mapping, "-o", out, *extra)
    assert res.exit_code == 0, res.output
    return out


def mcap_messages(path, topic):
    """``(log times [ns], decoded JSON messages, schema, channel)`` of ``topic``, by the mcap package's reader."""
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        got = [(m.log_time, m.publish_time, json.loads(m.data), s, c)
               for s, c, m in make_reader(fh).iter_messages(topics=[topic], log_time_order=True)]  # fmt: skip
    assert got, topic
    assert all(log == pub for log, pub, *_ in got)
    return np.array([g[0] for g in got], dtype=np.int64), [g[2] for g in got], got[0][3], got[0][4]


@pytest.fixture(scope="module")
def parquet(tmp_path_factory):
    """The Parquet output of the MCAP sample log, estimates and inputs, written whole (not in blocks)."""
    out = tmp_path_factory.mktemp("pq") / "est.parquet"
    res = run("estimate", MCAP_LOG, "--map", MCAP_MAP, "-o", out, "--with-inputs")
    assert res.exit_code == 0, res.output
    return pq.read_table(out)


def test_the_registry_picks_the_format_by_suffix_and_lists_them_in_its_message():
    assert list(OUTPUT_FORMATS) == [".parquet", ".csv", ".mf4", ".mcap"]
    assert output_format("a/B.MF4").display == "MF4" and output_format("-").suffix == ".csv"
    assert suffixes_text() == ".parquet, .csv, .mf4 or .mcap"


def test_mf4_reads_back_in_asammdf_as_the_parquet_output(tmp_path, parquet, monkeypatch):
    from asammdf import MDF

    out = estimate(MCAP_LOG, tmp_path / "est.mf4", "--with-inputs", monkeypatch=monkeypatch)
    mdf = MDF(out)
    try:
        assert len(mdf.groups) == 1  # one data group, grown block by block
        group = mdf.groups[0]
        names = [ch.name for ch in group.channels]
        assert names == parquet.column_names  # the master channel "time", then every column in order
        assert group.channels[0].unit == "s"
        for ch in group.channels[1:]:
            signal = mdf.get(ch.name, group=0)
            assert np.array_equal(signal.samples, parquet[ch.name].to_numpy(), equal_nan=True), ch.name
            assert np.array_equal(signal.timestamps, parquet["time"].to_numpy())
            assert signal.unit == (Estimates.UNITS | UNITS)[ch.name]
            assert signal.comment  # what the channel is, shown beside it in the GUI
        # the header's start time: the MCAP log's first log time, the instant of the log's time 0
        assert int(mdf.header.start_time.timestamp()) == mcap_messages(MCAP_LOG, "/eps/column")[0][0] // 10**9
        assert "epslog.method" in mdf.header.comment
    finally:
        mdf.close()
    log = read_log(out)  # epslog's MF4 reader takes it as a log (the inputs under their canonical names)
    assert np.array_equal(log.time, parquet["time"].to_numpy())
    for name in (*REQUIRED, "rack_force"):
        assert np.array_equal(log[name], parquet[name].to_numpy())
    res = run("info", out)
    assert res.exit_code == 0 and "driver_torque_est" in res.output and "[Nm]" in res.output


def test_mcap_reads_back_with_the_mcap_reader_at_the_logs_own_instants(tmp_path, parquet, monkeypatch):
    out = estimate(MCAP_LOG, tmp_path / "est.mcap", "--with-inputs", monkeypatch=monkeypatch)
    source_ns = mcap_messages(MCAP_LOG, "/eps/column")[0]  # the wheel velocity's topic: the log's time base
    assert int(parquet.schema.metadata[b"epslog.time_origin_ns"]) == source_ns[0]  # the table keeps it too
    for name in parquet.column_names[1:]:
        topic = f"/estimates/{name}" if name in Estimates.UNITS else f"/log/{name}"
        ns, messages, schema, channel = mcap_messages(out, topic)
        assert np.array_equal(ns, source_ns)  # the input's own log times, origin kept, to the ns
        assert [m["timestamp"]["sec"] * 10**9 + m["timestamp"]["nsec"] for m in messages] == ns.tolist()
        assert np.array_equal([m["value"] for m in messages], parquet[name].to_numpy())  # exact: shortest repr
        unit = (Estimates.UNITS | UNITS)[name]
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert channel.metadata["unit"] == unit
        assert json.loads(schema.data)["properties"]["value"]["unit"] == unit


def test_epslog_reads_the_mcap_back_as_a_log(tmp_path, parquet, monkeypatch):
    out = estimate(MCAP_LOG, tmp_path / "est.mcap", "--with-inputs", monkeypatch=monkeypatch)
    mapping = tmp_path / "map.toml"
    mapping.write_text("[channels]\n" + "".join(f'{n} = "/log/{n}.value"\n' for n in REQUIRED)
                       + 'driver_torque = "/estimates/driver_torque_est.value"\n')  # fmt: skip
    log = read_log(out, ReadOptions(mapping=mapping), channels=("driver_torque",))
    assert np.allclose(log.time, parquet["time"].to_numpy(), rtol=0, atol=1e-9)  # the origin is the first message
    for n in REQUIRED:
        assert np.array_equal(log[n], parquet[n].to_numpy())
    assert np.array_equal(log["driver_torque"], parquet["driver_torque_est"].to_numpy())
    assert time_origin_ns(log.metadata["reader"]) == mcap_messages(MCAP_LOG, "/eps/column")[0][0]
    res = run("info", out)
    assert res.exit_code == 0 and "/estimates/driver_torque_est.value" in res.output


def test_an_mcap_has_no_topic_for_a_gain_the_method_does_not_compute(tmp_path, canonical_csv):
    from mcap.reader import make_reader

    out = estimate(canonical_csv, tmp_path / "est.mcap", "--method", NO_GAIN)
    with open(out, "rb") as fh:
        topics = sorted(c.topic for c in make_reader(fh).get_summary().channels.values())
    assert topics == sorted(f"/estimates/{n}" for n in ESTIMATES if n != "kappa5")
    ns, _, _, _ = mcap_messages(out, "/estimates/driver_torque_est")
    assert np.array_equal(ns, np.round(read_log(canonical_csv).time * 1e9).astype(np.int64))  # seconds as read


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_with_inputs_the_tables_hold_the_logs_channels(tmp_path, canonical_csv, suffix, monkeypatch):
    out = estimate(canonical_csv, tmp_path / f"est{suffix}", "--with-inputs", monkeypatch=monkeypatch)
    table = pq.read_table(out) if suffix == ".parquet" else pacsv.read_csv(out)
    log = read_log(canonical_csv)
    kept = [n for n in (*REQUIRED, *OPTIONAL) if n in log]
    assert table.column_names == list(Estimates.COLUMNS) + kept
    assert np.array_equal(table["time"].to_numpy(), log.time)
    for n in kept:
        assert np.array_equal(table[n].to_numpy(), log[n]), n
    alone = pq.read_table(estimate(canonical_csv, tmp_path / "alone.parquet"))  # the estimates as without inputs
    for n in Estimates.COLUMNS:
        assert np.array_equal(table[n].to_numpy(), alone[n].to_numpy(), equal_nan=True)


def test_with_inputs_needs_an_output(tmp_path, canonical_csv):
    res = run("estimate", canonical_csv, "--rrd", tmp_path / "r.rrd", "--with-inputs")
    assert res.exit_code == 2 and "--with-inputs" in res.output and "-o/--output" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]


def test_dash_writes_the_csv_to_stdout_and_nothing_else(tmp_path, canonical_csv):
    file = estimate(canonical_csv, tmp_path / "est.csv")
    proc = subprocess.run([sys.executable, "-m", "epslog", "estimate", str(canonical_csv), "-o", "-"],
                          capture_output=True, timeout=120, cwd=tmp_path)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout == file.read_bytes()  # the same CSV, byte for byte, and nothing else
    assert b"standard output: " in proc.stderr
    assert sorted(p.name for p in tmp_path.iterdir()) == ["est.csv", "log.csv"]


def test_a_reader_that_stops_reading_ends_the_command_quietly_with_141(tmp_path):
    """``estimate -o - | head -1``: once the reader has gone, nothing more is written, no traceback, and the
    exit code is SIGPIPE's (141), not 1, which says a gate failed."""
    log = Path(__file__).resolve().parents[1] / "sample_logs" / "paper.parquet"
    proc = subprocess.Popen([sys.executable, "-m", "epslog", "estimate", str(log), "-o", "-"], cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)  # fmt: skip
    assert proc.stdout.readline().startswith(b"time,driver_torque_est")
    proc.stdout.close()  # as head does after its line
    with proc.stderr:
        err = proc.stderr.read().decode()
    assert proc.wait(timeout=120) == 141
    assert "Traceback" not in err and "Error" not in err
    assert list(tmp_path.iterdir()) == []


def test_an_unknown_suffix_is_one_error_line_naming_the_formats(tmp_path, canonical_csv):
    res = run("estimate", canonical_csv, "-o", tmp_path / "est.mf3")
    assert res.exit_code == 2
    assert "unknown output format '.mf3' (use .parquet, .csv, .mf4 or .mcap)" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]


@pytest.mark.parametrize("suffix", [".mf4", ".mcap"])
def test_never_over_the_input(tmp_path, suffix):
    log = tmp_path / f"log{suffix}"
    log.write_bytes((MCAP_LOG if suffix == ".mcap" else FORMATS / "testbed.mf4").read_bytes())
    before = log.read_bytes()
    res = run("estimate", log, "-o", log)
    assert res.exit_code == 4 and "refusing to overwrite the input file" in res.output
    assert log.read_bytes() == before and [p.name for p in tmp_path.iterdir()] == [log.name]


def _small_files():  # each file the child writes ends at 256 kB: a disk that fills while the output is written
    import resource
    import signal

    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails (EFBIG) instead of killing
    resource.setrlimit(resource.RLIMIT_FSIZE, (256 << 10, 256 << 10))


@pytest.mark.parametrize("suffix", [".mf4", ".mcap"])
def test_a_full_disk_is_one_error_line_and_leaves_nothing(tmp_path, suffix):
    proc = subprocess.run([sys.executable, "-m", "epslog", "estimate", str(MCAP_LOG), "--map", str(MCAP_MAP),
                           "-o", f"est{suffix}", "--with-inputs"], cwd=tmp_path, capture_output=True, text=True,
                          timeout=120, preexec_fn=_small_files)  # fmt: skip
    assert proc.returncode == 4, proc.stderr
    assert proc.stderr.strip().splitlines() == [proc.stderr.strip()]  # one line, no traceback
    assert proc.stderr.startswith(f"Error: est{suffix}: cannot write")
    assert list(tmp_path.iterdir()) == []  # nor the temporary file, nor asammdf's store of samples


def test_with_a_recording_an_mf4_that_fails_leaves_neither(tmp_path, canonical_csv, monkeypatch):
    from epslog.outputs import mf4

    def full(self, block):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(mf4.Mf4Writer, "write", full)
    res = run("estimate", canonical_csv, "-o", tmp_path / "est.mf4", "--rrd", tmp_path / "est.rrd")
    assert res.exit_code == 4 and "No space left on device" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]


def test_a_log_before_mcaps_time_zero_is_refused_and_leaves_nothing(tmp_path, short_log):
    from epslog.outputs.tables import write_table

    log = write_table(tmp_path / "log.csv", {"time": short_log.time - 1.0, **{n: short_log[n] for n in REQUIRED}})
    res = run("estimate", log, "-o", tmp_path / "est.mcap")
    assert res.exit_code == 3 and "before MCAP's time 0" in res.output
    assert sorted(p.name for p in tmp_path.iterdir()) == ["log.csv"]
    estimate(log, tmp_path / "est.mf4", "--with-inputs")  # MF4 takes negative times: the log's time as read
    assert np.array_equal(read_log(tmp_path / "est.mf4").time, short_log.time - 1.0)


@pytest.mark.parametrize("suffix", [".mcap", ".mf4"])
def test_written_whole_or_block_by_block_the_file_holds_the_same(tmp_path, suffix, monkeypatch):
    from epslog.api import estimate_file

    monkeypatch.setattr("epslog.outputs.mcap.BATCH_ROWS", 1000)  # the whole run sent in batches too
    whole = tmp_path / f"whole{suffix}"
    estimate_file(MCAP_LOG, output=whole, read=ReadOptions(mapping=MCAP_MAP), with_inputs=True)
    streamed = estimate(MCAP_LOG, tmp_path / f"streamed{suffix}", "--with-inputs", monkeypatch=monkeypatch)
    if suffix == ".mcap":
        from mcap.reader import make_reader

        def messages(path):
            with open(path, "rb") as fh:
                return [(c.topic, m.log_time, m.sequence, m.data) for _, c, m in make_reader(fh).iter_messages()]

        assert messages(whole) == messages(streamed)
    else:
        a, b = read_log(whole), read_log(streamed)
        assert np.array_equal(a.time, b.time) and a.channels.keys() == b.channels.keys()
        assert all(np.array_equal(a[n], b[n]) for n in a.channels)
