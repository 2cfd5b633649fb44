"""CSV: delimiters, decimal commas, units rows, time in s, ms or as date-time, encodings, damage."""

from __future__ import annotations

import math

import numpy as np
import pytest

from epslog.errors import ChannelError, DataError, InputFileError, UnitError, WheelVelocityWarning
from epslog.io import read_log, read_table
from epslog.testing.writers import write_csv_log

HEADER = "time,wheel_velocity,torsion_bar_torque,motor_torque"


def text_file(tmp_path, text, name="log.csv", encoding="utf-8"):
    path = tmp_path / name
    path.write_bytes(text.encode(encoding))
    return path


def test_a_canonical_csv_reads_as_before(canonical_csv, short_log):
    log = read_log(canonical_csv)
    np.testing.assert_array_equal(log.time, short_log.time)
    for name in ("wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force"):
        np.testing.assert_array_equal(log[name], short_log[name])
    assert log.restarts == ()
    assert log.metadata["reader"]["delimiter"] == "," and log.metadata["reader"]["units_row"] is False


def test_semicolon_decimal_comma_units_row_time_in_ms(tmp_path):
    text = (
        "Zeit;SWA_Speed;TBT;MT\n"
        "ms;deg/s;Nm;mNm\n"
        "0;180,0;0,5;1500\n"
        "1,5;-90;-0,25;-1,5e3\n"
        "3;0;0;0\n"
    )
    m = {"channels": {"time": "Zeit", "wheel_velocity": "SWA_Speed", "torsion_bar_torque": "TBT", "motor_torque": "MT"}}
    log = read_log(text_file(tmp_path, text), mapping=m)
    np.testing.assert_array_equal(log.time, [0.0, 0.0015, 0.003])
    np.testing.assert_allclose(log["wheel_velocity"], [math.pi, -math.pi / 2, 0.0], rtol=1e-15)
    np.testing.assert_array_equal(log["torsion_bar_torque"], [0.5, -0.25, 0.0])
    np.testing.assert_array_equal(log["motor_torque"], [1.5, -1.5, 0.0])
    r = log.metadata["reader"]
    assert (r["delimiter"], r["decimal"], r["units_row"]) == (";", ",", True)
    assert log.metadata["channels"]["wheel_velocity"]["unit"] == "deg/s"


def test_tab_delimited_with_a_units_row_and_canonical_names(tmp_path):
    text = "time\twheel_velocity\ttorsion_bar_torque\tmotor_torque\n[s]\t[rpm]\t[Nm]\t[Nm]\n0\t60\t1\t2\n0.001\t30\t1\t2\n"
    log = read_log(text_file(tmp_path, text, "log.tsv"))
    np.testing.assert_allclose(log["wheel_velocity"], [2 * math.pi, math.pi], rtol=1e-15)


def test_both_writer_dialects_round_trip_exactly(tmp_path):
    rng = np.random.default_rng(5)
    cols = {"time": np.arange(50) * 1e-3, "wheel_velocity": rng.normal(size=50) * 1e3,
            "torsion_bar_torque": rng.normal(size=50) * 1e-7, "motor_torque": rng.normal(size=50)}  # fmt: skip
    for dialect in ("comma", "semicolon"):
        path = write_csv_log(tmp_path / f"{dialect}.csv", cols, dialect=dialect, units={"time": "s"})
        with pytest.warns(WheelVelocityWarning, match="no steering wheel turns faster"):  # 1000 rad/s: no wheel's
            log = read_log(path)
        for name, values in cols.items():
            np.testing.assert_array_equal(log.time if name == "time" else log[name], values)


def test_a_date_time_column_is_the_time_base(tmp_path):
    text = (
        "Timestamp,SWA,TBT,MT\n"
        "2026-03-01T12:00:00.000000000,1,2,3\n"
        "2026-03-01T12:00:00.001000000,1,2,3\n"
        "2026-03-01T12:00:00.002500000,1,2,3\n"
    )
    m = {"channels": {"time": "Timestamp", "wheel_velocity": "SWA", "torsion_bar_torque": "TBT", "motor_torque": "MT"}}
    log = read_log(text_file(tmp_path, text), mapping=m)
    np.testing.assert_array_equal(log.time, [0.0, 0.001, 0.0025])
    assert log.metadata["reader"]["time_unit"] == "date-time"
    # a unit makes no sense for date-times
    m["channels"]["time"] = {"source": "Timestamp", "unit": "ms"}
    with pytest.raises(UnitError, match="holds date-times"):
        read_log(text_file(tmp_path, text), mapping=m)


def test_german_date_times_with_a_decimal_comma(tmp_path):
    text = "Zeit;SWA;TBT;MT\n2026-03-01 12:00:00,000;1;2;3\n2026-03-01 12:00:00,004;1,5;2;3\n"
    m = {"channels": {"time": "Zeit", "wheel_velocity": "SWA", "torsion_bar_torque": "TBT", "motor_torque": "MT"}}
    log = read_log(text_file(tmp_path, text), mapping=m)
    np.testing.assert_array_equal(log.time, [0.0, 0.004])
    np.testing.assert_array_equal(log["wheel_velocity"], [1.0, 1.5])


def test_windows_1252_and_bom(tmp_path):
    text = "Zeit;Lenkwinkel °/s;TBT;MT\ns;°/s;Nm;Nm\n0;180;1;2\n0,001;90;1;2\n"
    m = {"channels": {"time": "Zeit", "wheel_velocity": "Lenkwinkel °/s", "torsion_bar_torque": "TBT", "motor_torque": "MT"}}
    log = read_log(text_file(tmp_path, text, encoding="cp1252"), mapping=m)
    np.testing.assert_allclose(log["wheel_velocity"], [math.pi, math.pi / 2], rtol=1e-15)
    log = read_log(text_file(tmp_path, "\ufeff" + text, "bom.csv"), mapping=m)
    assert log.metadata["reader"]["encoding"] == "utf8"


def test_trailing_delimiters_and_extra_text_columns(tmp_path):
    text = "time;wheel_velocity;torsion_bar_torque;motor_torque;gear;\n0;1;2;3;D;\n0,001;1;2;3;N;\n"
    log = read_log(text_file(tmp_path, text))
    assert set(log.channels) == {"wheel_velocity", "torsion_bar_torque", "motor_torque"}  # the text column is not a channel


def test_units_row_detection_leaves_numbers_alone(tmp_path):
    table = read_table(text_file(tmp_path, HEADER + "\n0,1,2,3\n0.001,1,2,3\n"))
    assert table.units == {} and table.num_rows == 2


@pytest.mark.parametrize(
    "text, error, message",
    [
        (HEADER + "\n0,1,2,3\n0.001,1,2\n0.002,1,2,3", InputFileError,
         "line 3 has 3 fields, the header has 4 (truncated or corrupt file?)"),
        (HEADER + "\n0,1,2,3\n0.001,1,2,3,4,5\n", InputFileError, "line 3 has 6 fields"),
        ("time,a,a\n0,1,2\n", InputFileError, "the header has column 'a' twice"),
        ("Zeit;SWA\nms;deg/s\n", InputFileError, "no data rows below the units row"),
        (HEADER + "\n0,1,2,3\n0.001,1,2,x3\n", DataError, "column 'motor_torque', row 2 (line 3): 'x3' is not a number"),
        ("t,wheel_velocity,torsion_bar_torque,motor_torque\n0,1,2,3\n", ChannelError,
         "missing time column 'time'; did you mean 't'?"),
        ("time,wheel_velocity,torsion_bar_torque,motor_torque\ns,kN,Nm,Nm\n0,1,2,3\n", UnitError,
         "unit 'kN' measures force, but channel 'wheel_velocity' is angular velocity"),
    ],
)
def test_bad_files_are_one_line_errors(tmp_path, text, error, message):
    with pytest.raises(error) as err:
        read_log(text_file(tmp_path, text))
    assert message in str(err.value)
    assert "\n" not in str(err.value)
    assert str(err.value).startswith(str(tmp_path / "log.csv"))


def test_a_mapped_column_that_is_not_there(tmp_path):
    path = text_file(tmp_path, "Zeit,SWA_Speed,TBT,MT\n0,1,2,3\n1,1,2,3\n")
    m = {"channels": {"time": "Zeit", "wheel_velocity": "SWA_Sped", "torsion_bar_torque": "TBT", "motor_torque": "MT"}}
    with pytest.raises(ChannelError) as err:
        read_log(path, mapping=m)
    assert "no column 'SWA_Sped' (the source of 'wheel_velocity' in <mapping>); did you mean 'SWA_Speed'?" in str(err.value)
    m["channels"]["time"] = "Ziet"
    with pytest.raises(ChannelError, match=r"no time column 'Ziet' \(the source of 'time' in <mapping>\); did you mean 'Zeit'"):
        read_log(path, mapping=m)


def test_a_unit_in_the_mapping_overrides_the_file_with_a_warning(tmp_path):
    from epslog.errors import EpslogWarning

    path = text_file(tmp_path, "time,SWA,TBT,MT\ns,rad/s,Nm,Nm\n0,1,2,3\n0.001,1,2,3\n")
    m = {"channels": {"wheel_velocity": {"source": "SWA", "unit": "deg/s"}, "torsion_bar_torque": "TBT",
                      "motor_torque": "MT"}}  # fmt: skip
    with pytest.warns(EpslogWarning, match=r"column 'SWA' \(channel 'wheel_velocity'\): the unit 'deg/s' of the mapping"):
        log = read_log(path, mapping=m)
    np.testing.assert_allclose(log["wheel_velocity"], [math.pi / 180] * 2)
