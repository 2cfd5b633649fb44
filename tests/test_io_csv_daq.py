"""CSV files as DAQs export them: comment lines, a metadata block above the header, a slower channel
merged into the table (its cells empty between its samples); through the library and the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import DataError, EpslogError, EpslogWarning, InputFileError
from epslog.io import ReadOptions, open_source, read_log, read_table
from epslog.io.info import describe_file
from epslog.log import Log
from epslog.params import default_params
from epslog.testing.writers import (
    DAQ_PREAMBLE,
    MEASURED,
    TESTBED_NAMES,
    quantized_time,
    write_csv_log,
    write_daq_example,
    write_examples,
)
from epslog.validation.validate import validate_log

HEADER = "time,wheel_velocity,torsion_bar_torque,motor_torque"
ROWS = ["0,1,2,3", "0.001,1.5,2,3", "0.002,2,2,3", "0.003,2.5,2,3"]
OWN_RATE = "read at its own rate"


def text_file(tmp_path, text, name="log.csv"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def run(*args):
    return CliRunner().invoke(cli, [str(a) for a in args], catch_exceptions=False)


def one_error_line(res, code=3):
    assert res.exit_code == code, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("Error: "), res.stderr
    assert "Traceback" not in res.output
    return lines[0]


# --- preambles ----------------------------------------------------------------------------------


def test_comment_lines_above_the_header_are_the_files_metadata(tmp_path):
    text = "# Device: EPS rig 3\n#   Sample rate: 1000 Hz\n# free text\n\n" + HEADER + "\n" + "\n".join(ROWS) + "\n"
    path = text_file(tmp_path, text)
    log = read_log(path)
    np.testing.assert_array_equal(log.time, [0.0, 0.001, 0.002, 0.003])
    np.testing.assert_array_equal(log["wheel_velocity"], [1.0, 1.5, 2.0, 2.5])
    r = log.metadata["reader"]
    assert r["header_line"] == 5 and r["comment"] == "#"
    assert r["metadata"] == {"Device": "EPS rig 3", "Sample rate": "1000 Hz"}
    assert r["notes"] == ["free text"]
    assert r["preamble"] == ["# Device: EPS rig 3", "#   Sample rate: 1000 Hz", "# free text"]
    # rows still name their file lines
    with pytest.raises(DataError, match=r"column 'motor_torque', row 2 \(line 7\): 'x' is not a number"):
        read_log(text_file(tmp_path, text.replace("0.001,1.5,2,3", "0.001,1.5,2,x"), "bad.csv"))


def test_a_vendor_metadata_block_without_markers(tmp_path):
    # a semicolon export with decimal commas and a units row under a block of
    # 'key: value', 'key;value' and single-field lines (more of them than data rows)
    block = ["EPS testbed export", "Device: EPS-HIL rack 3", "Sample rate;1000 Hz;;", "Operator;J. Doe",
             "Channels;4", "Start = 2026-03-01 12:00:00", "Comment;first run, new shaft"]  # fmt: skip
    text = "\n".join(block) + "\nZeit;SWA;TBT;MT\nms;deg/s;Nm;Nm\n0;180,0;0,5;1\n1,5;-90;-0,25;2\n3;0;0;3\n"
    m = {"channels": {"time": "Zeit", "wheel_velocity": "SWA", "torsion_bar_torque": "TBT", "motor_torque": "MT"}}
    log = read_log(text_file(tmp_path, text), mapping=m)
    np.testing.assert_array_equal(log.time, [0.0, 0.0015, 0.003])
    np.testing.assert_allclose(log["wheel_velocity"], [np.pi, -np.pi / 2, 0.0], rtol=1e-15)
    r = log.metadata["reader"]
    assert (r["delimiter"], r["decimal"], r["units_row"], r["header_line"]) == (";", ",", True, 8)
    assert r["metadata"] == {"Device": "EPS-HIL rack 3", "Sample rate": "1000 Hz", "Operator": "J. Doe",
                             "Channels": "4", "Start": "2026-03-01 12:00:00",
                             "Comment": "first run, new shaft"}  # fmt: skip
    assert r["notes"] == ["EPS testbed export"]
    info = describe_file(tmp_path / "log.csv", mapping=m).to_text()
    assert "header on line 8" in info.splitlines()[0]
    shown = "\n".join(f"  {line}" for line in block)  # as written, in the file's order
    assert f"\nmetadata (the lines above the header on line 8)\n{shown}\n" in info


def test_another_comment_marker_and_none(tmp_path):
    text = "; exported by rig 3\n; rate: 1 kHz\n" + HEADER + "\n" + ROWS[0] + "\n; pause\n" + "\n".join(ROWS[1:]) + "\n"
    path = text_file(tmp_path, text)
    log = read_log(path, comment=";")
    assert log.metadata["reader"]["metadata"] == {"rate": "1 kHz"}
    assert log.metadata["reader"]["comment_lines"] == 1 and len(log) == 4
    # with the default marker, the lines above the header still are a preamble,
    # but the one in the data is a line of the wrong length
    with pytest.raises(InputFileError) as err:
        read_log(path)
    assert str(err.value) == (f"{path}: line 5 has 1 field, the header has 4 (truncated or corrupt file, "
                              "or a comment line without the marker '#'?)")  # fmt: skip
    # no comment lines at all: '#' is data
    hashed = text_file(tmp_path, HEADER + "\n" + ROWS[0] + "\n# pause\n" + ROWS[1] + "\n", "hash.csv")
    assert len(read_log(hashed)) == 2
    with pytest.raises(InputFileError, match="line 3 has 1 field, .* or a comment line without a comment marker"):
        read_log(hashed, comment=None)


def test_comment_lines_inside_the_data(tmp_path):
    # one with fewer fields, one with as many as the header, one between header and data
    lines = [HEADER, "# first row next", ROWS[0], ROWS[1], "# note,a,b,c", ROWS[2], "  # pause", ROWS[3]]
    path = text_file(tmp_path, "\n".join(lines) + "\n")
    log = read_log(path)
    np.testing.assert_array_equal(log.time, [0.0, 0.001, 0.002, 0.003])
    np.testing.assert_array_equal(log["motor_torque"], [3.0] * 4)
    assert log.metadata["reader"]["comment_lines"] == 3
    assert "3 comment lines in the data" in describe_file(path).to_text().splitlines()[0]
    # the rows after them still name their lines
    lines[7] = "0.003,2.5,2,y"
    with pytest.raises(DataError, match=r"row 4 \(line 8\): 'y' is not a number"):
        read_log(text_file(tmp_path, "\n".join(lines) + "\n", "bad.csv"))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        # a short last line after a preamble: truncated
        ("# rig 3\nDevice: x\n" + HEADER + "\n0,1,2,3\n0.001,1,2,3\n0.002,1,2\n0.003,1,2,3", "line 6 has 3 fields, "
         "the header has 4 (truncated or corrupt file?)"),
        # a ragged row in the middle
        ("# rig 3\n" + HEADER + "\n0,1,2,3\n0.001,1,2,3,4\n0.002,1,2,3\n0.003,1,2,3\n", "line 4 has 5 fields, "
         "the header has 4 (truncated or corrupt file?)"),
        # a header one field wider than the data: not a preamble above the first data line
        ("time,a,b,\n0,1,2\n0.001,1,2\n0.002,1,2\n",
         "line 2 has 3 fields, the header has 4 (truncated or corrupt file?)"),
        ("# only comments\n# here\n", "no header row, only comment lines ('#')"),
        ("# rig 3\n" + HEADER + "\n", "no data rows below the header"),
    ],
)
def test_damage_is_still_called_damage(tmp_path, text, message):
    path = text_file(tmp_path, text)
    with pytest.raises(InputFileError) as err:
        read_log(path)
    assert str(err.value) == f"{path}: {message}"


def test_a_delimiter_inside_quotes_does_not_move_the_header(tmp_path):
    text = '"time","wheel, velocity","torsion_bar_torque","motor_torque"\n0,1,2,3\n0.001,1,2,3\n'
    table = read_table(text_file(tmp_path, text))
    assert list(table.columns) == ["time", "wheel, velocity", "torsion_bar_torque", "motor_torque"]
    assert "header_line" not in table.details


def test_comment_markers_are_checked():
    for bad, message in [("", "one or more characters"), (" #", "without blanks"), ("a\nb", "without blanks"),
                         ("-", "must not start like a number"), ("5", "must not start like a number")]:  # fmt: skip
        with pytest.raises(EpslogError, match=message):
            ReadOptions(comment=bad)
    assert ReadOptions(comment="//").comment == "//" and ReadOptions(comment=None).comment is None


# --- sparse columns -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recording(tmp_path_factory, short_log):
    """The DAQ export of ``short_log`` (rack force at 200 Hz in the 1 kHz table), and the MCAP and
    Parquet files of the same samples (the MCAP's rack force topic at 200 Hz too)."""
    folder = tmp_path_factory.mktemp("daq")
    channels = {c: short_log[c] for c in MEASURED}
    time = quantized_time(short_log.time)
    files = write_examples(folder, channels, time=time, rates={"/testbed/rack": 5}, formats=["mcap_json", "parquet"])
    files["daq"] = write_daq_example(folder, channels, time=time, every=5)
    return files


def read_quietly(path, **kwargs):
    with pytest.warns(EpslogWarning, match=OWN_RATE):
        return read_log(path, **kwargs)


def test_a_slower_channel_merged_into_the_table_is_read_at_its_own_rate(recording):
    (daq, daq_map), (mcap, mcap_map), (pq, pq_map) = recording["daq"], recording["mcap_json"], recording["parquet"]
    # the rack force column: its 601 samples on their own clock
    src = open_source(daq, mapping=daq_map)
    (sig,) = src.signals([TESTBED_NAMES["rack_force"][0]])
    full = read_table(pq).float_column(TESTBED_NAMES["rack_force"][0])
    t = read_table(pq).float_column("t")
    np.testing.assert_array_equal(sig.clock.time, t[::5])
    np.testing.assert_array_equal(sig.values, full[::5])
    # the log: as the MCAP file with its 200 Hz rack force topic gives it, bit for bit
    log = read_quietly(daq, mapping=daq_map)
    ref = read_log(mcap, mapping=mcap_map)
    np.testing.assert_array_equal(log.time, ref.time)
    assert sorted(log.channels) == sorted(ref.channels)
    for name in log.channels:
        np.testing.assert_array_equal(log[name], ref[name], err_msg=name)
    # and against the Parquet original: the 1 kHz channels the same, the rack force its samples interpolated
    original = read_log(pq, mapping=pq_map)
    np.testing.assert_array_equal(log.time, original.time)
    for name in MEASURED:
        if name != "rack_force":
            np.testing.assert_array_equal(log[name], original[name], err_msg=name)
    np.testing.assert_allclose(log["rack_force"], np.interp(t, t[::5], original["rack_force"][::5]), rtol=1e-12)
    assert log.metadata["sample_rates"]["rack_force"] == pytest.approx(200, rel=0.01)
    assert any(OWN_RATE in w and "every 5th row" in w for w in log.metadata["warnings"])
    # the same estimates and metrics as the original with that rack force
    params = default_params()
    got = validate_log(log, params).to_dict()["quantities"]
    thinned = Log(time=original.time, channels={**original.channels, "rack_force": log["rack_force"]})
    want = validate_log(thinned, params).to_dict()["quantities"]
    assert got.keys() == want.keys() and "rack_force" in got
    for q in got:
        for metric, value in want[q].items():
            if isinstance(value, float):
                assert got[q][metric] == pytest.approx(value, rel=1e-6, abs=1e-12), (q, metric)


def test_info_counts_the_empty_cells_and_shows_the_metadata(recording):
    daq, daq_map = recording["daq"]
    res = run("info", daq, "--map", daq_map)
    assert res.exit_code == 0, res.output
    text = res.stdout
    assert "metadata (the lines above the header on line 8)" in text
    assert "  Device: EPS-HIL rack 3\n" in text and "  Sample rate: 1000 Hz\n" in text
    lines = {line.split()[0]: line for line in text.splitlines() if line.strip()}
    assert "2400 of 3001 cells empty or not finite, on a regular pattern (every 5th row" in lines["RackForce"]
    assert "found: RackForce" in lines["rack_force"] and "2400 of 3001 cells empty" in lines["rack_force"]
    assert "cells empty" not in lines["wheel_velocity"]
    assert "read as a log: 3001 samples" in text
    report = json.loads(run("info", daq, "--map", daq_map, "--json").stdout)
    fields = {f["name"]: f for g in report["groups"] for f in g["fields"]}
    assert fields["RackForce"]["empty"] == 2400 and fields["SWA_Speed"]["empty"] == 0
    assert report["details"]["metadata"]["Rack force sample rate"] == "200 Hz"
    assert report["details"]["preamble"] == list(DAQ_PREAMBLE)
    assert report["details"]["empty_cells"]["RackForce"]["own_clock"] is True


def test_validate_works_on_the_daq_export(recording, tmp_path):
    daq, daq_map = recording["daq"]
    mcap, mcap_map = recording["mcap_json"]
    out = tmp_path / "daq.json"
    res = run("validate", daq, "--map", daq_map, "--json", out)
    assert res.exit_code == 0, res.output
    assert OWN_RATE in res.stderr
    ref = tmp_path / "mcap.json"
    assert run("validate", mcap, "--map", mcap_map, "--json", ref).exit_code == 0
    got, want = json.loads(out.read_text())["quantities"], json.loads(ref.read_text())["quantities"]
    assert got == want


def columns(n=400, seed=2):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    return t, {"time": t, "wheel_velocity": np.sin(t * 9), "torsion_bar_torque": rng.normal(size=n),
               "motor_torque": rng.normal(size=n), "rack_force": 1e3 * np.cos(t * 7)}  # fmt: skip


def test_an_optional_channel_with_short_irregular_gaps(tmp_path):
    t, cols = columns()
    cols["rack_force"] = cols["rack_force"].copy()
    cols["rack_force"][[17, 18, 101, 250]] = np.nan  # dropouts: no pattern, no gap
    path = write_csv_log(tmp_path / "log.csv", cols)
    with pytest.warns(EpslogWarning, match=r"4 of 400 cells empty or not finite, irregular .*: read at its own rate"):
        log = read_log(path)
    good = np.isfinite(cols["rack_force"])
    np.testing.assert_allclose(log["rack_force"], np.interp(t, t[good], cols["rack_force"][good]), rtol=1e-12)
    assert len(log) == 400 and log.restarts == ()


def test_an_optional_channel_with_a_long_gap_is_left_as_it_is(tmp_path):
    t, cols = columns()
    cols["rack_force"] = cols["rack_force"].copy()
    cols["rack_force"][100:200] = np.nan
    path = write_csv_log(tmp_path / "log.csv", cols)
    log = read_log(path)  # no warning: nothing is made of them
    assert np.isnan(log["rack_force"]).sum() == 100
    info = describe_file(path)
    status = {c.channel: c for c in info.channels}
    assert "100 of 400 cells empty or not finite, irregular" in status["rack_force"].note
    assert OWN_RATE not in status["rack_force"].note
    # validate stops on them with one line
    line = one_error_line(run("validate", path, "--skip", "0.1"))
    assert "rack_force" in line and "missing value" in line


def test_a_required_channel(tmp_path):
    t, cols = columns()
    # a regular pattern: read at its own rate, like any other channel
    every_other = dict(cols, motor_torque=np.where(np.arange(t.size) % 2 == 0, cols["motor_torque"], np.nan))
    with pytest.warns(EpslogWarning, match=r"column 'motor_torque': 200 of 400 cells .*every 2nd row, 500 Hz"):
        log = read_log(write_csv_log(tmp_path / "regular.csv", every_other))
    assert len(log) == 399  # up to its last sample: nothing is extrapolated
    np.testing.assert_array_equal(log["motor_torque"][::2], cols["motor_torque"][::2])
    # no pattern: the error it always was, or filled on request
    dropout = dict(cols, motor_torque=cols["motor_torque"].copy())
    dropout["motor_torque"][[30, 31, 200]] = np.nan
    path = write_csv_log(tmp_path / "dropout.csv", dropout)
    with pytest.raises(DataError, match=r"channel 'motor_torque', row 31 \(line 32\): missing value \(3 non-finite"):
        read_log(path)
    assert len(read_log(path, fill="interpolate")) == 400
    line = one_error_line(run("estimate", path, "-o", tmp_path / "e.csv"))
    assert "pass --fill interpolate" in line and not (tmp_path / "e.csv").exists()


def test_a_parquet_column_with_nulls_on_a_pattern_too(tmp_path):
    from epslog.testing.writers import write_parquet_log

    t, cols = columns()
    cols["rack_force"] = np.where(np.arange(t.size) % 4 == 0, cols["rack_force"], np.nan)
    path = write_parquet_log(tmp_path / "log.parquet", cols)
    with pytest.warns(EpslogWarning, match=r"every 4th row, 250 Hz\): read at its own rate"):
        log = read_log(path)
    good = slice(0, 397, 4)
    np.testing.assert_allclose(log["rack_force"], np.interp(log.time, t[good], cols["rack_force"][good]), rtol=1e-12)


# --- the command line ---------------------------------------------------------------------------


def test_the_comment_option_through_the_cli(tmp_path, recording):
    text = "; rig 3\n" + HEADER + "\n" + "\n".join(ROWS) + "\n"
    path = text_file(tmp_path, text)
    res = run("info", path, "--comment", ";", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["details"]["comment"] == ";"
    mcap, _ = recording["mcap_json"]
    line = one_error_line(run("info", mcap, "--comment", ";"))
    assert line == f"Error: {mcap}: a comment marker applies to CSV files; MCAP files have no comment lines"
    line = one_error_line(run("info", path, "--comment", "-"))
    assert line == "Error: the comment marker must not start like a number, got '-'"
    # the empty marker: no comment lines, '#' is data
    hashed = text_file(tmp_path, HEADER + "\n" + ROWS[0] + "\n# x\n" + ROWS[1] + "\n", "h.csv")
    assert run("info", hashed).exit_code == 0
    line = one_error_line(run("estimate", hashed, "--comment", "", "-o", tmp_path / "e.csv"))
    assert "line 3 has 1 field, the header has 4" in line and not (tmp_path / "e.csv").exists()


def test_the_writer_round_trips_a_preamble_and_sparse_columns(tmp_path):
    t, cols = columns(50)
    path = write_csv_log(tmp_path / "w.csv", cols, dialect="semicolon", preamble=["# a", "Rate: 1 kHz"],
                         every={"rack_force": 4})  # fmt: skip
    table = read_table(path)
    assert (table.details["metadata"], table.details["notes"]) == ({"Rate": "1 kHz"}, ["a"])
    rack = table.float_column("rack_force")
    np.testing.assert_array_equal(rack[::4], cols["rack_force"][::4])
    assert np.isnan(rack).sum() == 50 - 13
