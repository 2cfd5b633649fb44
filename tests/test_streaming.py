"""Validation block by block (the one path, a log fed as many blocks) against the same log as one block."""

from __future__ import annotations

import math
import tempfile

import numpy as np
import pytest

import epslog
from epslog.errors import DataError
from epslog.io.blocks import ReadWhole, open_blocks
from epslog.log import Log
from epslog.numerics.stats import median
from epslog.observers.run import run_observers
from epslog.observers.streams import SlidingModeStream
from epslog.outputs.tables import write_table
from epslog.validation import validate as streaming
from epslog.validation.blocks import CHANNELS, scan_time
from epslog.validation.settings import DEFAULT_TRACE_POINTS
from epslog.validation.validate import validate_file, validate_log

SETTINGS = epslog.ValidationSettings(skip=1.0, segments=["a=3.2:9.7", "b=12:20.5"])


@pytest.fixture(scope="module")
def gappy_log() -> Log:
    """The paper log with two gaps (its observers restart after them), one of them inside segment a."""
    log = epslog.read_log("sample_logs/paper.parquet")
    keep = np.ones(len(log), bool)
    keep[5000:5100] = False
    keep[12345:12400] = False
    t = log.time[keep]
    restarts = (int(np.searchsorted(t, log.time[5100])), int(np.searchsorted(t, log.time[12400])))
    return Log(time=t, channels={k: v[keep] for k, v in log.channels.items()}, source="gappy", restarts=restarts)


def _assert_same(whole, blocks, rel=1e-9):
    assert whole.window == blocks.window and whole.window_samples == blocks.window_samples
    assert whole.references == blocks.references and whole.missing == blocks.missing
    tables = [(whole.quantities, blocks.quantities)]
    tables += [(whole.segments[k].quantities, blocks.segments[k].quantities) for k in whole.segments]
    if whole.reconstruction is not None:
        tables.append(({"r": whole.reconstruction.metrics}, {"r": blocks.reconstruction.metrics}))
    checked = 0
    for a, b in tables:
        assert a.keys() == b.keys()
        for q in a:
            for field, va in a[q].to_dict().items():
                vb = b[q].to_dict()[field]
                if va is None:
                    assert vb is None, (q, field)
                else:
                    # the lag: a sub-sample peak of a correlation curve, whose round-off scale is the 1 ms
                    # step, not the lag (the Kalman filter's rack force lags by 0.05 of a step)
                    tol = 1e-9 * 1e-3 if field == "lag_s" else 1e-300
                    assert vb == pytest.approx(va, rel=rel, abs=tol), (q, field)
                    checked += 1
    assert checked > 100


@pytest.mark.parametrize("block", [1000, 4097])
def test_blocks_give_the_whole_log_metrics(gappy_log, block):
    params = epslog.load_params()
    whole = validate_log(gappy_log, params, settings=SETTINGS)
    blocks = validate_log(gappy_log, params, settings=SETTINGS, block=block)
    assert whole.segments.keys() == blocks.segments.keys() == {"a", "b"}
    _assert_same(whole, blocks)
    assert blocks.estimates is None  # nothing of the log's length is kept
    _assert_same_traces(whole, blocks)


def _assert_same_traces(whole, blocks):
    """The block path's traces are the whole-log traces decimated for a report, sample for sample."""
    assert blocks.traces.keys() == whole.traces.keys() == whole.quantities.keys()
    for q, trace in blocks.traces.items():
        want = whole.traces[q].decimated(DEFAULT_TRACE_POINTS)
        assert 0 < trace.time.size <= DEFAULT_TRACE_POINTS < whole.traces[q].time.size
        for field in ("time", "estimate", "reference"):
            np.testing.assert_array_equal(getattr(trace, field), getattr(want, field))


def test_a_parquet_log_read_in_batches_gives_the_whole_log_metrics(tmp_path, gappy_log, monkeypatch):
    path = tmp_path / "gappy.parquet"
    write_table(path, {"time": gappy_log.time, **gappy_log.channels})
    params = epslog.load_params()
    whole = validate_file(path, params=params, settings=SETTINGS)
    assert whole.estimates is not None  # read whole: a log of fewer than STREAM_ROWS rows
    monkeypatch.setattr(streaming, "STREAM_ROWS", 0)
    monkeypatch.setattr(streaming, "BLOCK", 3000)
    blocks = validate_file(path, params=params, settings=SETTINGS, json_path=tmp_path / "m.json")
    assert blocks.estimates is None  # block by block
    _assert_same(whole, blocks)
    _assert_same_traces(whole, blocks)
    assert (tmp_path / "m.json").exists()


def test_a_column_with_holes_is_read_whole(tmp_path, gappy_log):
    """Holes in a reference are read around over the whole column: the block path declines."""
    rack = gappy_log["rack_force"].copy()
    rack[7000] = np.nan
    path = tmp_path / "holes.parquet"
    write_table(path, {"time": gappy_log.time, **{**gappy_log.channels, "rack_force": rack}})
    reader = open_blocks(path, min_rows=0, block=3000, channels=CHANNELS)
    with pytest.raises(ReadWhole, match="non-finite values"):
        list(reader.blocks())


def test_a_bad_reference_is_one_error_naming_its_row_and_leaves_no_file(tmp_path, monkeypatch, gappy_log):
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path))
    bad = dict(gappy_log.channels)
    bad["rack_force_true"] = bad["rack_force_true"].copy()
    bad["rack_force_true"][15000] = np.inf
    log = Log(time=gappy_log.time, channels=bad, source="bad", restarts=gappy_log.restarts)
    with pytest.raises(DataError, match="row 15001"):
        validate_log(log, epslog.load_params(), settings=SETTINGS, block=2000)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("n", [50, 1000, 5001])
def test_scan_time_medians_are_exact(n):
    rng = np.random.default_rng(n)
    t = 5.0 + np.cumsum(rng.choice([0.9e-3, 1e-3, 1.1e-3, 1.0000001e-3], size=n) + rng.uniform(0, 1e-7, n))
    seg = epslog.ValidationSettings(segments=[f"s={t[n // 3]}:{t[-1]}"]).segments

    def blocks():
        return (t[a : a + 97] for a in range(0, n, 97))

    facts = scan_time(blocks, n=n, skip=0.0, segments=seg, gap_factor=math.inf, source="x")
    assert facts.step == median(np.diff(t))
    span = facts.segments["s"]
    assert span.step == median(np.diff(t[span.start : span.stop]))
    assert (span.start, span.stop) == (int(np.searchsorted(t, t[n // 3])), n)


def test_observer_stream_is_bit_for_bit_the_whole_run(gappy_log):
    params = epslog.load_params()
    args = (gappy_log.time, gappy_log["wheel_velocity"], gappy_log["torsion_bar_torque"], gappy_log["motor_torque"])
    whole = run_observers(*args, params, restarts=gappy_log.restarts)
    stream = SlidingModeStream(params, method="implicit", kernel="implicit")
    parts = []
    for a in range(0, len(gappy_log), 777):
        local = [r - a for r in gappy_log.restarts if a <= r < a + 777]
        parts.append(stream.feed(*(x[a : a + 777] for x in args), restarts=[0, *local] if a == 0 else local).rack_force)
    np.testing.assert_array_equal(np.concatenate(parts), whole.rack_force)


@pytest.fixture(scope="module")
def paper_log() -> Log:
    return epslog.read_log("sample_logs/paper.parquet")


@pytest.mark.parametrize("method", ["kalman", "smoother"])
@pytest.mark.parametrize("block", [1000, 4097])
def test_kalman_in_blocks_gives_the_whole_log_metrics(paper_log, block, method):
    params = epslog.load_params()
    whole = validate_log(paper_log, params, method=method, settings=SETTINGS)
    blocks = validate_log(paper_log, params, method=method, settings=SETTINGS, block=block)
    assert whole.estimates is not None and blocks.estimates is None
    _assert_same(whole, blocks)


@pytest.mark.parametrize("method", ["kalman", "smoother"])
def test_kalman_of_a_parquet_log_read_in_batches_gives_the_whole_log_metrics(tmp_path, paper_log, monkeypatch,
                                                                              method):  # fmt: skip
    path = tmp_path / "paper.parquet"
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"time": paper_log.time, **paper_log.channels}), path, row_group_size=2500)
    params = epslog.load_params()
    whole = validate_file(path, params=params, method=method, settings=SETTINGS)
    monkeypatch.setattr(streaming, "STREAM_ROWS", 0)
    monkeypatch.setattr(streaming, "BLOCK", 1000)
    monkeypatch.setattr(tempfile, "tempdir", str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    blocks = validate_file(path, params=params, method=method, settings=SETTINGS)
    assert list((tmp_path / "tmp").iterdir()) == []  # the smoother's file is gone
    assert whole.estimates is not None and blocks.estimates is None
    _assert_same(whole, blocks)


def test_kalman_stream_is_bit_for_bit_the_whole_run(paper_log):
    from epslog.observers.kalman import KalmanStream, run_kalman

    params = epslog.load_params()
    args = (paper_log.time, paper_log["wheel_velocity"], paper_log["torsion_bar_torque"], paper_log["motor_torque"])
    whole = run_kalman(*args, params)
    stream = KalmanStream(params, whole.noise, median(np.diff(paper_log.time)))
    out = np.concatenate([stream.run(*(x[a : a + 777] for x in args)) for a in range(0, len(paper_log), 777)], axis=1)
    for i, q in enumerate(("driver_torque", "shaft_velocity", "rack_force")):
        ref = getattr(whole, q)
        np.testing.assert_array_equal(out[i], ref)


def test_smoother_stream_is_bit_for_bit_the_whole_smoother(paper_log):
    """Checkpoints of the filter at each block's start, then each block again from the last, smoothed."""
    from epslog.observers.kalman import SmootherStream, run_kalman

    params = epslog.load_params()
    args = (paper_log.time, paper_log["wheel_velocity"], paper_log["torsion_bar_torque"], paper_log["motor_torque"])
    whole = run_kalman(*args, params, smoother=True)
    stream = SmootherStream(params, whole.noise, median(np.diff(paper_log.time)))
    starts = range(0, len(paper_log), 1234)
    for a in starts:
        stream.forward(*(x[a : a + 1234] for x in args))
    parts = {i: stream.backward(i, *(x[a : a + 1234] for x in args)) for i, a in reversed(list(enumerate(starts)))}
    out = np.concatenate([parts[i] for i in range(len(starts))], axis=1)
    for i, q in enumerate(("driver_torque", "shaft_velocity", "rack_force")):
        np.testing.assert_array_equal(out[i], getattr(whole, q))


@pytest.mark.parametrize("method", ["kalman", "smoother"])
def test_the_kalman_methods_on_a_file_with_gaps_are_run_whole(tmp_path, gappy_log, method, monkeypatch):
    """Each gap-free segment has a nominal step of its own: a file with gaps is read whole for them."""
    path = tmp_path / "gappy.parquet"
    import pyarrow as pa
    import pyarrow.parquet as pq

    pq.write_table(pa.table({"time": gappy_log.time, **gappy_log.channels}), path, row_group_size=2500)
    monkeypatch.setattr(streaming, "STREAM_ROWS", 0)
    monkeypatch.setattr(streaming, "BLOCK", 1000)
    params = epslog.load_params()
    result = validate_file(path, params=params, method=method, settings=SETTINGS)
    assert result.estimates is not None  # read whole
    # a log in memory runs them in one go and feeds the blocks their slices: the same metrics
    blocks = validate_log(gappy_log, params, method=method, settings=SETTINGS, block=1000)
    assert blocks.estimates is None
    _assert_same(validate_log(gappy_log, params, method=method, settings=SETTINGS), blocks)
