"""The parts of the block path, each against the whole-array computation it stands for.

The streamed lag against :func:`epslog.metrics.core.lag`, its compiled loops
against numba's JIT and numpy, the tolerance band decided at the end
against the metrics of the final band, and the prefetching thread's order,
errors and early stop.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog.metrics import aot as metrics_aot
from epslog.metrics.core import convergence_time, in_band, lag, lag_grid
from epslog.metrics.kernels import KERNELS
from epslog.metrics.stream import LagGridStream, LagGroup
from epslog.numerics.stats import median
from epslog.runtime import prefetch
from epslog.runtime.prefetch import prefetched
from epslog.validation.accumulate import BandScan


def _signals(n: int, seed: int, *, uniform: bool):
    rng = np.random.default_rng(seed)
    steps = np.full(n - 1, 1e-3) if uniform else rng.uniform(0.6e-3, 1.4e-3, n - 1)
    t = 3.0 + np.concatenate(([0.0], np.cumsum(steps)))
    ref = 40.0 + np.sin(2 * np.pi * 0.9 * t) + 0.3 * np.sin(2 * np.pi * 3.1 * t) + 0.02 * rng.normal(size=n)
    late = np.interp(t - 0.0123, t, ref) + 0.01 * rng.normal(size=n)  # 12.3 ms behind, about a large mean
    early = -5.0 + np.interp(t + 0.004, t, ref)
    return t, {"late": late, "early": early, "ref": ref}


def _cuts(n: int, seed: int) -> list[int]:
    rng = np.random.default_rng(seed)
    return [0, *sorted(set(rng.integers(1, n - 1, size=7).tolist())), n]


@pytest.mark.parametrize("uniform", [True, False])
@pytest.mark.parametrize("n", [900, 20_000])
def test_the_streamed_lag_of_each_pair_is_the_whole_signal_lag(n, uniform):
    t, x = _signals(n, seed=n, uniform=uniform)
    steps = np.diff(t)
    dt = median(steps)
    is_uniform = bool(steps.max() - dt <= 1e-9 * dt and dt - steps.min() <= 1e-9 * dt)
    assert is_uniform == uniform
    grid = LagGridStream(t0=t[0], t_end=t[-1], dt=dt, uniform=is_uniform, n=n)
    group = LagGroup(grid, max_lag_s=0.05, pairs={"l": ("late", "ref"), "e": ("early", "ref")})
    cuts = _cuts(n, seed=n + 1)
    for a, b in zip(cuts[:-1], cuts[1:]):
        group.add(grid.plan(t[a:b]), {k: v[a:b] for k, v in x.items()})
    got = group.results()
    for name, est in (("l", "late"), ("e", "early")):
        want = lag(t, x[est], x["ref"], max_lag_s=0.05)
        assert got[name] == pytest.approx(want, abs=1e-9 * dt), name
    assert got["l"] == pytest.approx(0.0123, abs=0.3 * dt) and got["e"] == pytest.approx(-0.004, abs=0.3 * dt)


def test_the_metric_loops_are_built_at_install_and_equal_the_jit_and_numpy():
    assert metrics_aot.MODULE.load("plan_grid") is not None, "the install builds epslog.metrics._kernels_aot"
    t, x = _signals(5000, seed=4, uniform=False)
    dt = median(np.diff(t))
    m = int(np.floor((t[-1] - t[0]) / dt)) + 1
    runs = []
    for loops in ({k: metrics_aot.MODULE.load(k) for k in KERNELS}, KERNELS):
        head, index, weight = np.empty(m), np.empty(m, np.int64), np.empty(m)
        counts = np.zeros(2, np.int64)
        loops["plan_grid"](t, t[0], dt, 0, m, np.nan, head, index, weight, counts)
        out = np.empty(int(counts[1]))
        loops["interpolate"](x["ref"], index[: counts[1]], weight[: counts[1]], out)
        runs.append((counts.copy(), index[: counts[1]].copy(), weight[: counts[1]].copy(), out))
    for a, b in zip(runs[0], runs[1]):
        np.testing.assert_array_equal(a, b)
    # numpy: the points of lag_grid before the last sample, interpolated as LagGrid does
    whole = lag_grid(t)
    points = t[0] + dt * np.arange(m)
    before = points < t[-1]
    assert runs[0][0].tolist() == [0, int(before.sum())]
    np.testing.assert_array_equal(runs[0][3], whole.resample(x["ref"])[before])


@settings(max_examples=60, deadline=None)
@given(n=st.integers(5, 400), seed=st.integers(0, 2**32 - 1), hold=st.sampled_from([0.0, 0.004, 0.03]),
       blocks=st.integers(1, 9), skip=st.floats(0.0, 0.5))  # fmt: skip
def test_the_band_decided_at_the_end_gives_the_metrics_of_the_final_band(n, seed, hold, blocks, skip):
    """Each block comes with the band so far (a growing lower bound of the final one), as the peak of the
    reference so far gives it; in_band (over the window from ``skip`` of the samples) and the convergence
    time (from the first sample) equal those of the final band."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, n))
    ref = rng.normal(size=n) * np.linspace(0.2, 1.0, n)
    est = ref + rng.normal(size=n) * np.exp(-np.linspace(0, rng.uniform(0, 6), n)) * 0.3
    abs_error = np.abs(est - ref)
    share = 0.05
    final = share * float(np.abs(ref).max())
    scan = BandScan(band=None, hold=hold)
    cuts = sorted({0, n, *rng.integers(1, n, size=blocks - 1).tolist()})
    w0 = int(skip * n)
    for a, b in zip(cuts[:-1], cuts[1:]):
        band_now = share * float(np.abs(ref[:b]).max())
        window = (min(max(w0 - a, 0), b - a), b - a)
        scan.add(a, t[a:b], abs_error[a:b], window=window, scan=(0, b - a), band_now=band_now)
    assert scan.in_band(final) == in_band(est[w0:], ref[w0:], band=final)
    want = convergence_time(t, est, ref, band=final, hold=hold)
    got = scan.convergence_s(final)
    assert (np.isnan(got) and np.isnan(want)) or got == pytest.approx(want, abs=1e-12)


def test_prefetched_gives_the_items_in_order_in_another_thread():
    threads = []

    def items():
        for i in range(50):
            threads.append(threading.current_thread().name)
            yield i

    assert list(prefetched(items(), depth=2)) == list(range(50))
    assert set(threads) == {"epslog-prefetch"}


def test_prefetched_raises_the_producers_error_where_its_item_would_come():
    def items():
        yield 1
        yield 2
        raise ValueError("row 3 is bad")

    got = []
    with pytest.raises(ValueError, match="row 3 is bad"):
        for item in prefetched(items()):
            got.append(item)
    assert got == [1, 2]


def test_a_consumer_that_stops_early_stops_the_producer():
    made = []
    started = threading.active_count()

    def items():
        for i in range(10_000):
            made.append(i)
            yield i

    for i in prefetched(items(), depth=1):
        if i == 3:
            break
    assert threading.active_count() == started  # the producer's thread has ended
    assert len(made) <= 6


def test_prefetching_can_be_switched_off(monkeypatch):
    monkeypatch.setenv(prefetch.ENV, "1")
    names = []

    def items():
        names.append(threading.current_thread().name)
        yield 1

    assert list(prefetched(items())) == [1]
    assert names == [threading.current_thread().name]
