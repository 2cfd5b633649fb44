"""A clock that jumps: memory sized by the samples, never by the time span; the jump is a gap."""

from __future__ import annotations

import json
import resource
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from epslog.align import Clock, Series, align
from epslog.errors import OptionError
from epslog.io import read_log
from epslog.params import default_params
from epslog.sim import simulate
from epslog.validation.validate import validate_log

PARAMS = default_params()
COLUMNS = ["wheel_velocity", "torsion_bar_torque", "motor_torque", "rack_force", "motor_velocity"]


@pytest.fixture(scope="module")
def run():
    log = simulate("lane_change", PARAMS, rng=np.random.default_rng(5), duration=4.0)
    # times on a binary raster, so that a jump of a power of two moves each one exactly, and the steps the
    # observers take are the same whatever the jump (a sliding-mode observer's chattering amplifies any change)
    return pd.DataFrame({"time": np.arange(log.time.size) / 1024.0, **{c: log[c] for c in COLUMNS}})


def _jumped(frame: pd.DataFrame, jump: float, at: int = 2000) -> pd.DataFrame:
    out = frame.copy()
    out.loc[at:, "time"] += jump
    return out


def _limited():  # the child's address space: 4 GB, as a shared CI machine may give
    resource.setrlimit(resource.RLIMIT_AS, (4 << 30, 4 << 30))


@pytest.mark.parametrize("jump", [2.0**20, 2.0**32])  # twelve days; 136 years (1970 -> 2106)
def test_a_jump_in_time_validates_as_a_gap_in_bounded_memory(tmp_path, run, jump):
    short, long = tmp_path / "short.csv", tmp_path / "long.csv"
    _jumped(run, 16.0).to_csv(short, index=False)
    _jumped(run, jump).to_csv(long, index=False)
    results = {}
    for path in (short, long):
        out = path.with_suffix(".json")
        proc = subprocess.run([sys.executable, "-m", "epslog", "validate", str(path), "--json", str(out)],
                              capture_output=True, text=True, timeout=60, preexec_fn=_limited)  # fmt: skip
        assert proc.returncode == 0, proc.stderr
        results[path.stem] = json.loads(out.read_text())
    # the jump closed like any gap: every metric but the times of day equal those of a 16 s gap, to the
    # round-off of times that large (4e9 s holds a microsecond's precision)
    for name, q in results["short"]["quantities"].items():
        other = results["long"]["quantities"][name]
        for metric in ("rmse", "nrmse_peak", "in_band"):
            assert other[metric] == pytest.approx(q[metric], rel=1e-5, abs=1e-12), (name, metric)
        assert other["lag_s"] == pytest.approx(q["lag_s"], abs=1e-6), name


def test_a_jump_gives_the_same_metrics_read_whole_or_in_blocks(tmp_path, run):
    path = tmp_path / "jump.csv"
    _jumped(run, 2.0**20).to_csv(path, index=False)
    log = read_log(path)
    assert len(log.restarts) == 1
    whole = validate_log(log, PARAMS)
    blocks = validate_log(log, PARAMS, block=512)
    for name, q in whole.quantities.items():
        assert blocks.quantities[name].lag_s == pytest.approx(q.lag_s, abs=1e-12), name
        assert blocks.quantities[name].rmse == pytest.approx(q.rmse, rel=1e-9), name


def _channels(t: np.ndarray) -> list[Series]:
    c = Clock(time=t, label="column 'time'")
    return [Series(n, f(t), c, required=True)
            for n, f in [("wheel_velocity", np.sin), ("torsion_bar_torque", np.cos), ("motor_torque", np.tanh)]]


def test_a_rate_grid_over_a_jump_holds_the_instants_of_the_recorded_pieces():
    t = np.concatenate((np.arange(0, 2.0, 1e-3), 5e5 + np.arange(0, 1.0, 1e-3)))
    log = align(_channels(t), source="jump", rate=500.0)
    # plain numpy over the pieces: start + k / rate, up to each piece's end, from the gap's end on
    expected = 0.0 + np.arange(0, int(1.999 * 500) + 1) / 500.0
    after = 0.0 + np.arange(int(5e5 * 500), int((5e5 + 0.999) * 500) + 1) / 500.0
    expected = np.concatenate((expected, after[after >= 5e5]))
    np.testing.assert_array_equal(log.time, expected)
    assert list(log.restarts) == [expected.size - after[after >= 5e5].size]


def test_a_rate_that_needs_more_memory_than_the_machine_has_is_refused_with_what_fits():
    t = np.arange(0, 3000.0, 1e-2)
    with pytest.raises(OptionError, match=r"a rate of 1e\+06 Hz makes 3e\+09 samples .* at most .* Hz fits"):
        align(_channels(t), source="log.csv", rate=1e6)


def test_validate_and_estimate_say_where_the_log_has_a_gap(tmp_path, run, monkeypatch):
    from click.testing import CliRunner

    from epslog.cli import cli
    from epslog.outputs.tables import write_table
    from epslog.validation import validate as validation
    from epslog.validation.validate import validate_file

    frame = _jumped(run, 2.0**20)
    t = frame["time"].to_numpy()
    path = write_table(tmp_path / "jump.parquet", {c: frame[c].to_numpy() for c in frame.columns})
    whole = validate_file(path, params=PARAMS)
    monkeypatch.setattr(validation, "STREAM_ROWS", 0)  # read in blocks of 1000 rows, the gap inside the third
    monkeypatch.setattr(validation, "BLOCK", 1000)
    blocks = validate_file(path, params=PARAMS)
    assert whole.estimates is not None and blocks.estimates is None
    assert whole.gaps == blocks.gaps == [(t[1999], t[2000])]
    assert whole.to_dict()["gaps"] == [{"start": t[1999], "end": t[2000], "duration": t[2000] - t[1999]}]
    line = f"1 gap in the log's time (the longest {t[2000] - t[1999]:.6g} s, from t = {t[1999]:.6g} s)"
    assert line in whole.format_table()
    r = CliRunner().invoke(cli, ["estimate", str(path), "-o", str(tmp_path / "e.parquet")])
    assert r.exit_code == 0 and line in r.output
