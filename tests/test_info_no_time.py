"""``epslog info`` on a table without a time column: every column listed, and the likely time column named."""

from __future__ import annotations

import json

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from click.testing import CliRunner

from epslog.cli import cli
from epslog.io import read_log
from epslog.io.info import describe_file


def run(*args):
    return CliRunner().invoke(cli, list(map(str, args)))


def _raw_csv(path, *, units_row: bool):
    t = np.arange(50) * 0.001
    head = "Messzeit;SWA_Speed;TBT;Mot_Trq;Zaehler;Kommentar\n" + ("s;deg/s;Nm;Nm;;\n" if units_row else "")
    rows = [f"{x:.3f};{np.sin(x):.4f};{0.5 * x:.4f};{1 - x:.4f};{i % 7};ok" for i, x in enumerate(t)]
    rows[10] = rows[10].replace(f";{1 - t[10]:.4f};", ";;")  # one empty cell of Mot_Trq
    path.write_text(head + "\n".join(rows) + "\n")
    return path


def test_info_lists_every_column_of_a_csv_without_canonical_names(tmp_path):
    path = _raw_csv(tmp_path / "raw.csv", units_row=True)
    r = run("info", path)
    assert r.exit_code == 0, r.output
    for line in ("Messzeit           [s]", "SWA_Speed          [deg/s]", "Mot_Trq            [Nm]  1 empty",
                 "Kommentar          (string, not a signal)"):  # fmt: skip
        assert line.replace("  ", "") in r.output.replace("  ", ""), r.output
    assert "columns (50 rows, no time column)" in r.output
    # Messzeit: increasing and named like a time (German, its unit in the units row); Zaehler wraps around
    assert "the time is probably column 'Messzeit' (strictly increasing, named like a time)" in r.output
    info = describe_file(path)
    assert info.details["time_candidates"] == ["Messzeit", "SWA_Speed", "TBT"]  # named like a time first
    assert [f.name for f in info.groups[0].fields] == ["Messzeit", "SWA_Speed", "TBT", "Mot_Trq", "Zaehler", "Kommentar"]
    assert [f.empty for f in info.groups[0].fields][:5] == [0, 0, 0, 1, 0]
    assert "missing time column 'time'" in info.problem


def test_the_suggested_time_column_is_the_increasing_one_named_like_a_time(tmp_path):
    n = 40
    path = tmp_path / "named.csv"
    cols = {"counter": np.arange(n), "Time [s]": np.arange(n) * 0.01, "angle [deg]": np.cos(np.arange(n)),
            "t_ecu": np.arange(n)[::-1] * 1.0}  # fmt: skip
    path.write_text(",".join(cols) + "\n" + "\n".join(",".join(f"{cols[c][i]:g}" for c in cols) for i in range(n)))
    info = describe_file(path)
    assert info.details["time_candidates"] == ["Time [s]", "counter"]  # t_ecu decreases: no candidate
    assert info.groups[0].fields[1].unit == "s" and info.groups[0].fields[2].unit == "deg"  # from the header
    r = run("info", path)
    assert "the time is probably column 'Time [s]' (strictly increasing, named like a time)" in r.output
    assert "[channels] time = \"Time [s]\"" in r.output and "also increasing: 'counter'" in r.output


def test_the_suggestion_makes_a_map_that_reads(tmp_path):
    path = _raw_csv(tmp_path / "raw.csv", units_row=True)
    info = describe_file(path)
    best = info.details["time_candidates"][0]
    cmap = tmp_path / "map.toml"
    cmap.write_text(f'[channels]\ntime = "{best}"\nwheel_velocity = "SWA_Speed"\ntorsion_bar_torque = "TBT"\n'
                    'motor_torque = "Mot_Trq"\n')  # fmt: skip
    log = read_log(path, mapping=cmap, fill="interpolate")
    np.testing.assert_allclose(log.time, np.arange(50) * 0.001)
    np.testing.assert_allclose(log["wheel_velocity"], np.deg2rad(np.sin(np.arange(50) * 0.001)), atol=1e-5)


def test_info_on_a_parquet_file_without_time(tmp_path):
    path = tmp_path / "raw.parquet"
    field = pa.field("speed", pa.float64(), metadata={"unit": "deg/s"})
    table = pa.table({"stamp": pa.array(np.arange(5) * 0.1), "speed": pa.array(np.ones(5))},
                     schema=pa.schema([pa.field("stamp", pa.float64()), field]))  # fmt: skip
    pq.write_table(table, path)
    r = run("info", path, "--json")
    assert r.exit_code == 0, r.output
    data = json.loads(r.output)
    assert [(f["name"], f["unit"]) for f in data["groups"][0]["fields"]] == [("stamp", None), ("speed", "deg/s")]
    assert data["details"]["time_candidates"] == ["stamp"]


def test_a_table_with_no_increasing_column_says_so(tmp_path):
    path = tmp_path / "flat.csv"
    path.write_text("a,b\n1,2\n1,3\n0,1\n")
    r = run("info", path)
    assert r.exit_code == 0
    assert "no column holds strictly increasing numbers" in r.output
