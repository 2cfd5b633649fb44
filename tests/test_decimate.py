"""Min/max-per-bucket decimation: extremes kept exactly, block by block as in one call, honest report plots."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog.outputs.decimate import MinMaxBuckets, buckets_for, decimate


def per_bucket_extremes(y: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray]:
    """Plain numpy: the min and max of each bucket of ``size`` samples (the last one shorter)."""
    edges = np.arange(0, y.size, size)
    return np.minimum.reduceat(y, edges), np.maximum.reduceat(y, edges)


def test_a_single_spike_survives_decimation():
    n = 1_000_003
    t = np.arange(n) * 1e-3
    estimate = np.sin(t)
    reference = estimate.copy()
    reference[654_321] -= 60.43  # the error is zero but for one sample
    kept = decimate(t, (estimate, reference, estimate - reference), max_points=1000)
    assert kept.index.size <= 1000
    error = kept.values[:, 0] - kept.values[:, 1]
    assert error.max() == 60.43 == np.max(np.abs(estimate - reference))
    assert kept.time[np.argmax(error)] == t[654_321]
    assert kept.index[0] == 0 and kept.index[-1] == n - 1  # the span is the signal's


def test_every_bucket_keeps_each_series_min_and_max():
    rng = np.random.default_rng(5)
    n = 12_345
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))
    series = [rng.standard_normal(n), np.cumsum(rng.standard_normal(n))]
    kept = decimate(t, series, max_points=200)
    size = kept.bucket
    assert size == -(-n // buckets_for(200, 2))
    assert kept.index.size <= 200 and np.all(np.diff(kept.index) > 0)
    np.testing.assert_array_equal(kept.time, t[kept.index])
    for j, y in enumerate(series):
        np.testing.assert_array_equal(kept.values[:, j], y[kept.index])  # every series at every kept sample
        lo, hi = per_bucket_extremes(y, size)
        bucket = kept.index // size
        np.testing.assert_array_equal([kept.values[bucket == k, j].min() for k in range(lo.size)], lo)
        np.testing.assert_array_equal([kept.values[bucket == k, j].max() for k in range(hi.size)], hi)


@pytest.mark.parametrize("block", [1, 7, 1000, 4096])
def test_block_by_block_equals_one_call(block):
    rng = np.random.default_rng(6)
    n = 5000
    t = np.arange(n, dtype=float)
    v = rng.integers(-3, 4, size=(n, 3)).astype(float)  # many ties: the earliest sample wins in both
    v[100:300, 1] = np.nan
    acc = MinMaxBuckets(n, buckets=37, width=3)
    for a in range(0, n, block):
        acc.add(a, t[a : a + block], v[a : a + block])
    whole = MinMaxBuckets(n, buckets=37, width=3)
    whole.add(0, t, v)
    a, b = acc.result(), whole.result()
    np.testing.assert_array_equal(a.index, b.index)
    np.testing.assert_array_equal(a.values, b.values)
    assert np.nanmax(a.values[:, 1]) == np.nanmax(v[:, 1])  # NaN passed over


def test_short_signals_are_kept_whole():
    t = np.arange(10.0)
    kept = decimate(t, (t**2,), max_points=10)
    assert kept.bucket == 1 and kept.index.size == 10


@pytest.fixture(scope="module")
def long_batch(params):
    """Ten minutes of the paper scenario, validated and decimated as a batch keeps it."""
    from epslog.batch.run import BatchResult, LogOutcome
    from epslog.batch.settings import BatchSettings
    from epslog.sim import simulate
    from epslog.validation.validate import validate_log

    log = simulate("paper", params, rng=np.random.default_rng(4), duration=600.0)
    full = validate_log(log, params, name="long.parquet")
    settings = BatchSettings(jobs=1)
    outcome = LogOutcome(path="long.parquet", status="passed", exit_code=0,
                         result=full.decimated(settings.trace_points))  # fmt: skip
    return full, BatchResult(outcomes=[outcome], settings=settings, params_source="preset", jobs=1, seconds=0.0)


def test_the_html_error_plots_span_the_tables_max_abs_on_a_long_log(long_batch):
    from epslog.batch.reports import render_html

    full, batch = long_batch
    result = batch.outcomes[0].result
    page = render_html(batch)
    assert len(page) < 2_000_000  # small: never the 600 001 samples
    import json

    plotted = {}  # the error series each plot of the page holds
    for data in re.findall(r'<script type="application/json">(.*?)</script>', page, re.S):
        spec = json.loads(data.replace("<\\/", "</"))
        label = re.match(r"(\w+): error, estimate - reference", spec["title"])
        if label:
            values = [v for v in spec["series"][0]["values"] if v is not None]
            plotted[label.group(1)] = (min(values), max(values))
    assert set(plotted) == set(full.quantities)
    for q, m in full.quantities.items():
        tr = result.traces[q]
        assert tr.time.size <= 1002 and tr.time[0] == full.window[0]
        error = tr.estimate - tr.reference
        assert np.max(np.abs(error)) == m.max_abs  # exactly the table's
        lo, hi = plotted[q]
        assert max(-lo, hi) == pytest.approx(m.max_abs, rel=1e-6)  # and so is the plotted series'
        whole = full.traces[q]
        for kept, y in ((tr.estimate, whole.estimate), (tr.reference, whole.reference)):  # the signals' extremes too
            assert (kept.min(), kept.max()) == (y.min(), y.max())


@settings(max_examples=40, deadline=None)
@given(n=st.integers(20, 5000), block=st.integers(1, 700), width=st.integers(1, 5), points=st.integers(10, 400),
       nans=st.integers(0, 3), seed=st.integers(0, 2**32 - 1))
def test_block_by_block_keeps_each_buckets_first_extremes(n, block, width, points, nans, seed):
    """Fed block by block (the validation's traces, a long recording's overview), the kept samples are, per
    bucket and series, the first smallest and the first largest value with NaN passed over (plain numpy over
    the whole signal), the first and last samples, and nothing else; every series at each."""
    from epslog.validation.accumulate import BucketExtremes

    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5, 1.5, n))
    v = rng.standard_normal((n, width)).round(1)  # ties: the first is kept
    for _ in range(nans):  # a stretch of NaN in one series, a bucket NaN throughout among them
        a = int(rng.integers(0, n))
        v[a : a + int(rng.integers(1, n // 4 + 2)), int(rng.integers(0, width))] = np.nan
    acc = BucketExtremes(n, points, width)
    for a in range(0, n, block):
        acc.add(t[a : a + block], tuple(v[a : a + block, j] for j in range(width)))
    time, rows = acc.result()
    if n <= points:
        np.testing.assert_array_equal(time, t)
        np.testing.assert_array_equal(rows, v)
        return
    size = -(-n // buckets_for(max(points, 10), width))
    want = {0, n - 1}
    for k in range(0, n, size):
        for j in range(width):
            part = v[k : k + size, j]
            if np.isfinite(part).any():
                want |= {k + int(np.nanargmin(part)), k + int(np.nanargmax(part))}
    index = np.array(sorted(want))
    np.testing.assert_array_equal(time, t[index])
    np.testing.assert_array_equal(rows, v[index])
