"""Running and writing block by block: the same estimates and the same files as in one go, bit for bit."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pyarrow.parquet as pq
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog.estimation.estimate import estimate_file
from epslog.observers import iter_observers, run_observers
from epslog.observers.kernels import STATE, new_state
from epslog.outputs.tables import open_table, write_table


def _signals(log, n=None):
    n = len(log.time) if n is None else n
    return log.time[:n], log["wheel_velocity"][:n], log["torsion_bar_torque"][:n], log["motor_torque"][:n]


def _joined(blocks):
    blocks = list(blocks)
    return {name: np.concatenate([b.columns()[name] for b in blocks]) for name in blocks[0].columns()}, blocks


@settings(max_examples=25, deadline=None)
@given(
    method=st.sampled_from(["implicit", "euler"]),
    block=st.integers(1, 700),
    restarts=st.lists(st.integers(0, 2999), max_size=4),
)
def test_blocks_equal_one_pass_bit_for_bit(short_log, params, method, block, restarts):
    args = _signals(short_log)
    whole = run_observers(*args, params, method=method, restarts=restarts)
    joined, blocks = _joined(iter_observers(*args, params, method=method, restarts=restarts, block=block))
    for name, values in whole.columns().items():
        np.testing.assert_array_equal(joined[name], values, err_msg=name)
    assert max(len(b.time) for b in blocks) <= block
    # a block never spans a restart: each restart is the first sample of a block
    starts = np.cumsum([0] + [len(b.time) for b in blocks[:-1]])
    assert {r for r in restarts if 0 < r < len(args[0])} <= set(starts.tolist())


def test_kalman_blocks_are_slices_of_the_whole_run(short_log, params):
    args = _signals(short_log, 1200)
    whole = run_observers(*args, params, method="kalman")
    joined, blocks = _joined(iter_observers(*args, params, method="kalman", block=500))
    assert [len(b.time) for b in blocks] == [500, 500, 200]
    for name, values in whole.columns().items():
        np.testing.assert_array_equal(joined[name], values)


def test_the_state_carries_the_observers_across_calls(short_log, params):
    """Two calls of the kernel, the second picking up the first one's state, make one run."""
    from epslog.observers.gains import observer_gains
    from epslog.observers.kernels import pack_constants, run_implicit

    t, y1, y2, tm = _signals(short_log, 1000)
    c = pack_constants(params, observer_gains(params))
    one = [np.empty(1000) for _ in range(4)]
    run_implicit(t, y1, y2, tm, c, new_state(), *one)
    s = new_state()
    first = [np.empty(400) for _ in range(4)]
    second = [np.empty(600) for _ in range(4)]
    run_implicit(t[:400], y1[:400], y2[:400], tm[:400], c, s, *first)
    assert s[STATE.index("started")] == 1.0 and s[STATE.index("t")] == t[399]
    assert s[STATE.index("k5")] == first[3][-1] and s[STATE.index("x2_hat")] == first[1][-1]
    run_implicit(t[400:], y1[400:], y2[400:], tm[400:], c, s, *second)
    for whole, a, b in zip(one, first, second):
        np.testing.assert_array_equal(whole, np.concatenate([a, b]))


def test_bad_block_size(short_log, params):
    with pytest.raises(ValueError, match="block must be positive"):
        next(iter_observers(*_signals(short_log, 10), params, block=0))


@pytest.mark.parametrize("suffix", [".parquet", ".csv"])
def test_estimate_written_in_blocks_is_the_same_file(tmp_path, monkeypatch, suffix):
    """The CLI's lean path writes the same table as the in-memory one, restarts and all."""
    from epslog.params import default_params
    from epslog.sim import simulate

    log = simulate("paper", default_params(), rng=np.random.default_rng(5), duration=2.0)
    keep = np.ones(len(log.time), dtype=bool)
    keep[700:1200] = False  # a half-second gap: the observers restart after it
    cols = {"time": log.time[keep], **{n: log[n][keep] for n in ("wheel_velocity", "torsion_bar_torque", "motor_torque")}}
    src = write_table(tmp_path / "gap.parquet", cols)
    monkeypatch.setattr("epslog.outputs.tables.ROW_GROUP_ROWS", 256)  # many blocks, one cut by the restart
    whole = estimate_file(src, output=tmp_path / f"whole{suffix}")
    lean = estimate_file(src, output=tmp_path / f"lean{suffix}", keep_estimates=False)
    assert lean.estimates is None and whole.log.restarts == (700,)
    if suffix == ".csv":
        assert (tmp_path / f"lean{suffix}").read_bytes() == (tmp_path / f"whole{suffix}").read_bytes()
    else:
        a, b = pq.read_table(tmp_path / "whole.parquet"), pq.read_table(tmp_path / "lean.parquet")
        assert a.equals(b) and a.schema.metadata == b.schema.metadata
        n = len(cols["time"])
        groups = -(-700 // 256) + -(-(n - 700) // 256)  # one per block; a block ends at the restart
        assert pq.ParquetFile(tmp_path / "lean.parquet").metadata.num_row_groups == groups
        np.testing.assert_array_equal(b.column("rack_force_est").to_numpy(), whole.estimates.rack_force)


def test_open_table_appends_blocks_and_checks_columns(tmp_path):
    rng = np.random.default_rng(0)
    a, b = rng.normal(size=10), rng.normal(size=10)
    with open_table(tmp_path / "t.parquet", ["a", "b"], metadata={"k": "v"}) as table:
        table.write({"b": b[:4], "a": a[:4]})
        table.write({"a": a[4:], "b": b[4:]})
        with pytest.raises(ValueError, match="do not match"):
            table.write({"a": a})
    assert table.rows == 10
    back = pq.read_table(tmp_path / "t.parquet")
    assert back.column_names == ["a", "b"] and back.schema.metadata == {b"k": b"v"}
    np.testing.assert_array_equal(back.column("a").to_numpy(), a)


def test_a_nan_is_written_as_a_value_not_a_null(tmp_path):
    write_table(tmp_path / "n.parquet", {"x": np.array([1.0, np.nan, -np.inf])})
    col = pq.read_table(tmp_path / "n.parquet").column("x")
    assert col.null_count == 0 and np.isnan(col.to_numpy()[1]) and col.to_numpy()[2] == -np.inf


def test_estimate_and_validate_import_only_what_they_need(tmp_path):
    """What start-up costs: an estimate loads the libraries it needs only (pandas and scipy take a third of a second
    each; numba half a second, and the kernels built at install run without it), and neither it nor validate
    loads numpy.ma (15 ms, which numpy.median imports on its first call)."""
    log, out = str(tmp_path / "log.parquet"), str(tmp_path / "o.parquet")
    code = (
        "import sys\n"
        "from epslog.cli import cli\n"
        f"cli(['estimate', {log!r}, '-o', {out!r}], standalone_mode=False)\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'pandas', 'rerun', 'asammdf', 'mcap', 'numba'}),"
        " 'scipy.linalg' in sys.modules, 'numpy.ma' in sys.modules)\n"
        f"cli(['validate', {log!r}], standalone_mode=False)\n"
        "print('numpy.ma' in sys.modules)\n"
    )
    from epslog.sim.files import simulate_file

    simulate_file(tmp_path / "log.parquet", duration=2.0, seed=1)
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    lines = res.stdout.splitlines()
    assert lines[0].split() == ["[]", "False", "False"]
    assert lines[-1] == "False"


def test_after_warm_up_scipy_and_numba_linear_algebra_still_work():
    code = (
        "from epslog.observers.kernels import warm_up\n"
        "warm_up('implicit')\n"
        "import numba, numpy as np, scipy.linalg.cython_blas\n"
        "f = numba.njit(lambda a: np.dot(a, a))\n"
        "print(f(np.arange(3.0)))\n"
    )
    pytest.importorskip("scipy")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    assert res.returncode == 0, res.stderr
    assert res.stdout.strip() == "5.0"
