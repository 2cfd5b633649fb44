"""CSV files as DAQ tools and spreadsheets write them: units in the header, UTF-16, a file still being written,
a metadata block shown as written, and suggestions for a missing time among time-like names."""

from __future__ import annotations

import re
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from epslog.cli import cli
from epslog.errors import EpslogError, EpslogWarning, InputFileError
from epslog.io import read_log
from epslog.io.table import header_unit

ROOT = Path(__file__).resolve().parent.parent
LANE = ROOT / "sample_logs" / "lane_change.parquet"
DAQ = ROOT / "sample_logs" / "formats" / "daq_export.csv"
DAQ_MAP = ROOT / "sample_logs" / "formats" / "daq_export.toml"


@pytest.mark.parametrize("header, expected", [
    ("time [s]", ("time", "s")), ("wheel_velocity (deg/s)", ("wheel_velocity", "deg/s")),
    ("motor_torque/Nm", ("motor_torque", "Nm")), ("rack_force [kN]", ("rack_force", "kN")),
    ("a/b", ("a/b", None)), ("plain", ("plain", None)), ("[s]", ("[s]", None)),
])  # fmt: skip
def test_header_unit(header, expected):
    assert header_unit(header) == expected


def test_units_in_the_header_are_matched_to_the_canonical_names_and_applied(tmp_path):
    frame = pd.read_parquet(LANE)
    named = frame.rename(columns={"time": "time [ms]", "wheel_velocity": "wheel_velocity [deg/s]",
                                  "torsion_bar_torque": "torsion_bar_torque (Nm)", "motor_torque": "motor_torque/Nm",
                                  "rack_force": "rack_force [kN]"})  # fmt: skip
    named["time [ms]"] *= 1e3
    named["wheel_velocity [deg/s]"] = np.degrees(named["wheel_velocity [deg/s]"])
    named["rack_force [kN]"] /= 1e3
    named.to_csv(tmp_path / "units.csv", index=False)
    log = read_log(tmp_path / "units.csv")
    original = read_log(LANE)
    np.testing.assert_allclose(log.time, original.time, rtol=1e-12, atol=1e-12)
    for name in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force"):
        np.testing.assert_allclose(log[name], original[name], rtol=1e-12, atol=1e-12)


def test_a_missing_time_suggests_time_like_columns_only(tmp_path):
    frame = pd.read_parquet(LANE).rename(columns={"time": "t"})
    frame.to_csv(tmp_path / "t.csv", index=False)
    with pytest.raises(EpslogError) as info:
        read_log(tmp_path / "t.csv")
    assert "did you mean 't'?" in str(info.value)  # not 'torsion_bar_torque' or 'motor_torque'


@pytest.mark.parametrize("encoding", ["utf-16", "utf-16-le", "utf-16-be"])
def test_a_utf16_csv_reads_as_its_utf8_original(tmp_path, encoding):
    path = tmp_path / "wide.csv"
    path.write_bytes(DAQ.read_text(encoding="utf-8").encode(encoding))
    wide, narrow = CliRunner().invoke(cli, ["validate", str(path), "--map", str(DAQ_MAP)]), \
        CliRunner().invoke(cli, ["validate", str(DAQ), "--map", str(DAQ_MAP)])  # fmt: skip
    assert wide.exit_code == 0, wide.output
    assert wide.stdout.replace(str(path), "X") == narrow.stdout.replace(str(DAQ), "X")
    info = CliRunner().invoke(cli, ["info", str(path)])
    assert encoding.split("-le")[0].split("-be")[0] in info.stdout.splitlines()[0]


def test_a_csv_cut_in_its_last_line_is_read_without_it_with_a_warning(tmp_path):
    text = DAQ.read_text(encoding="utf-8")
    lines = text.splitlines(keepends=True)
    cut = tmp_path / "being_written.csv"
    cut.write_text("".join(lines[:-1]) + lines[-1][: len(lines[-1]) // 3], encoding="utf-8")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", EpslogWarning)  # the sample's sparse rack force is noted too
        whole = read_log(DAQ, mapping=DAQ_MAP)
        caught.clear()
        log = read_log(cut, mapping=DAQ_MAP)
    said = [str(w.message) for w in caught]
    assert any(re.search(r"line \d+, the last, has \d fields? of the header's 7: cut short", s) for s in said), said
    from epslog.io.csv import read_csv

    assert read_csv(cut).num_rows == read_csv(DAQ).num_rows - 1
    np.testing.assert_array_equal(log.time, whole.time[: len(log)])  # the same samples, up to the cut
    assert len(whole) - 6 <= len(log) < len(whole)  # the 200 Hz rack force ends a period earlier


def test_a_bad_line_inside_the_file_is_still_an_error(tmp_path):
    lines = DAQ.read_text(encoding="utf-8").splitlines(keepends=True)
    lines[20] = lines[20].split(",")[0] + "\n"
    bad = tmp_path / "bad.csv"
    bad.write_text("".join(lines), encoding="utf-8")
    with pytest.raises(InputFileError, match="line 21 has 1 field, the header has 7"):
        read_log(bad, mapping=DAQ_MAP)


def test_info_shows_the_metadata_block_as_written():
    r = CliRunner().invoke(cli, ["info", str(DAQ), "--map", str(DAQ_MAP)])
    assert r.exit_code == 0
    assert "  # EPS testbed rig 3, lane change (3 s)" in r.stdout.splitlines()
    assert "rig 3: lane change" not in r.stdout
