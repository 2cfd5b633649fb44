"""Error metrics: each against a plain-Python computation, and their properties (hypothesis)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from epslog import metrics as M
from epslog.metrics.core import BLOCK_FFT, CHUNK
from epslog.metrics.sums import ConvergenceScan

RNG = np.random.default_rng(20240613)


def _py(x):
    return [float(v) for v in x]


def _pair(n=200):
    ref = RNG.normal(size=n).cumsum()
    est = ref + RNG.normal(scale=0.3, size=n) + 0.1
    return est, ref


# --- each metric against plain Python ---------------------------------------------


def test_rmse_mae_max_bias_against_plain_python():
    est, ref = _pair()
    e = [a - b for a, b in zip(_py(est), _py(ref))]
    n = len(e)
    assert M.rmse(est, ref) == pytest.approx(math.sqrt(sum(x * x for x in e) / n), rel=1e-12)
    assert M.mae(est, ref) == pytest.approx(sum(abs(x) for x in e) / n, rel=1e-12)
    assert M.max_abs_error(est, ref) == pytest.approx(max(abs(x) for x in e), rel=1e-12)
    assert M.bias(est, ref) == pytest.approx(sum(e) / n, rel=1e-12)


def test_nrmse_and_nrmse_peak_against_plain_python():
    est, ref = _pair()
    r = _py(ref)
    rm = math.sqrt(sum((a - b) ** 2 for a, b in zip(_py(est), r)) / len(r))
    assert M.nrmse(est, ref) == pytest.approx(rm / (max(r) - min(r)), rel=1e-12)
    assert M.nrmse_peak(est, ref) == pytest.approx(rm / max(abs(x) for x in r), rel=1e-12)


def test_r2_and_pearson_against_plain_python():
    est, ref = _pair()
    a, b = _py(est), _py(ref)
    mb = sum(b) / len(b)
    ss_res = sum((x - y) ** 2 for x, y in zip(a, b))
    ss_tot = sum((y - mb) ** 2 for y in b)
    assert M.r2(est, ref) == pytest.approx(1 - ss_res / ss_tot, rel=1e-12)
    ma = sum(a) / len(a)
    cov = sum((x - ma) * (y - mb) for x, y in zip(a, b))
    sa = math.sqrt(sum((x - ma) ** 2 for x in a))
    sb = math.sqrt(sum((y - mb) ** 2 for y in b))
    assert M.pearson(est, ref) == pytest.approx(cov / (sa * sb), rel=1e-12)
    assert M.pearson(est, ref) == pytest.approx(np.corrcoef(est, ref)[0, 1], rel=1e-12)


def _py_convergence(t, abs_error, band, hold):
    """The convergence time by its definition, one sample at a time: the first run inside that lasts ``hold``."""
    if all(a <= band for a in abs_error):
        return 0.0
    start = None
    for ti, a in zip(t, abs_error):
        if a <= band:
            start = ti if start is None else start
            if ti - start >= hold:
                return start - t[0]
        else:
            start = None
    return math.nan


def test_in_band_and_convergence_against_plain_python():
    t = np.arange(300) * 0.01
    ref = np.zeros(300)
    est = np.exp(-t / 0.1) * np.cos(40 * t)  # a decaying oscillation
    est[250] = 1.0  # a late excursion does not move the convergence time
    band = 0.05
    inside = [abs(x) <= band for x in _py(est)]
    assert M.in_band(est, ref, band=band) == pytest.approx(sum(inside) / len(inside))
    expected = _py_convergence(list(t), [abs(x) for x in _py(est)], band, 1.0)
    assert 0.2 < expected < 0.3
    assert M.convergence_time(t, est, ref, band=band) == pytest.approx(expected, abs=0)
    assert M.convergence_time(t, est, ref, band=band, hold=0.1) == pytest.approx(
        _py_convergence(list(t), [abs(x) for x in _py(est)], band, 0.1), abs=0)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, st.integers(1, 400), elements=st.floats(0.0, 2.0)), st.integers(1, 97),
       st.floats(0.0, 0.5))  # fmt: skip
def test_convergence_scan_in_chunks_is_the_definition(abs_error, chunk, hold):
    t = np.arange(abs_error.size) * 0.01 + 3.0
    scan = ConvergenceScan(band=1.0, hold=hold)
    for a in range(0, t.size, chunk):
        scan.add(t[a : a + chunk], abs_error[a : a + chunk])
    expected = _py_convergence(list(t), list(abs_error), 1.0, hold)
    assert scan.convergence_s == pytest.approx(expected, abs=1e-12, nan_ok=True)


def test_convergence_edge_cases():
    t = np.linspace(5.0, 8.0, 31)
    zero = np.zeros(31)
    assert M.convergence_time(t, zero, zero, band=0.1) == 0.0  # never outside: converged at the start
    late = zero.copy()
    late[-1] = 1.0
    assert M.convergence_time(t, late, zero, band=0.1) == 0.0  # inside for 1 s from the start: converged there
    noisy = np.where(np.arange(31) % 5 == 0, 1.0, 0.0)  # never 1 s inside: never converged
    assert math.isnan(M.convergence_time(t, noisy, zero, band=0.1))
    step = np.where(t < 5.45, 1.0, 0.0)
    # Relative to the span's first sample (5.0), the first sample of the run inside is t = 5.5.
    assert M.convergence_time(t, step, zero, band=0.1) == pytest.approx(0.5)
    short = np.where(t < 7.45, 1.0, 0.0)  # inside only for the last 0.5 s: not long enough
    assert math.isnan(M.convergence_time(t, short, zero, band=0.1))


def test_lagged_pearson_matches_numpy_corrcoef():
    a = RNG.normal(size=50)
    b = RNG.normal(size=50)
    got = M.lagged_pearson(a, b, 7)
    for k in range(-7, 8):
        x, y = (a[k:], b[: 50 - k]) if k >= 0 else (a[: 50 + k], b[-k:])
        assert got[k + 7] == pytest.approx(np.corrcoef(x, y)[0, 1], rel=1e-9)


def test_lagged_pearson_in_blocks_matches_numpy_corrcoef():
    """A long signal far from zero mean: the blocks correlate it less its mean (round-off), every lag as corrcoef."""
    n, k = 3 * BLOCK_FFT + 11, 300
    rng = np.random.default_rng(7)
    a = 1e3 + rng.normal(size=n).cumsum()
    b = -2e3 + np.roll(a, 5) + rng.normal(size=n)
    got = M.lagged_pearson(a, b, k)
    for lag in (-k, -k + 1, -5, -1, 0, 1, 5, 17, k - 1, k):
        x, y = (a[lag:], b[: n - lag]) if lag >= 0 else (a[: n + lag], b[-lag:])
        assert got[lag + k] == pytest.approx(np.corrcoef(x, y)[0, 1], rel=1e-9), lag


def test_cross_correlation_matches_numpy_correlate():
    a = RNG.normal(size=64)
    b = RNG.normal(size=64)
    full = np.correlate(a, b, "full")  # full[k + n - 1] = sum_n a[n + k] b[n]
    k = 10
    expected = full[64 - 1 - k : 64 + k]
    np.testing.assert_allclose(M.cross_correlation(a, b, k), expected, rtol=1e-10, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(n=st.integers(2, 400), frac=st.floats(0, 1), seed=st.integers(0, 2**16))
def test_cross_correlation_never_wraps_around(n, frac, seed):
    """Any length and any lag up to n - 1: the short transforms must not fold the ends onto each other."""
    rng = np.random.default_rng(seed)
    a, b = rng.normal(size=n), rng.normal(size=n)
    k = int(round(frac * (n - 1)))
    full = np.correlate(a, b, "full")
    np.testing.assert_allclose(M.cross_correlation(a, b, k), full[n - 1 - k : n + k], rtol=1e-9, atol=1e-9 * n)


@pytest.mark.parametrize(("n", "k"), [(40_000, 500), (300_001, 500), (50_000, 4095), (70_000, 1)])
def test_blockwise_cross_correlation_against_direct_sums(n, k):
    """Long signals go through blocks of BLOCK_FFT points: every lag against its plain dot product."""
    rng = np.random.default_rng(n + k)
    a, b = rng.normal(size=n), rng.normal(size=n)
    assert n > 2 * BLOCK_FFT and BLOCK_FFT - 2 * k >= BLOCK_FFT // 2  # the blocks are used
    got = M.cross_correlation(a, b, k)
    lags = np.unique(np.r_[-k, -k + 1, -1, 0, 1, k // 3, k - 1, k, rng.integers(-k, k + 1, size=20)])
    for lag in lags:
        direct = np.dot(a[max(lag, 0) : n + min(lag, 0)], b[max(-lag, 0) : n - max(lag, 0)])
        assert got[lag + k] == pytest.approx(direct, rel=1e-9, abs=1e-9 * n)


def test_lag_brute_force_and_sign():
    # est(t) = ref(t - 0.023): the estimate lags behind by 23 ms.
    dt = 1e-3
    t = np.arange(3000) * dt
    f = lambda x: np.sin(2 * np.pi * 1.3 * x) + 0.5 * np.sin(2 * np.pi * 3.1 * x + 1.0)  # noqa: E731
    ref = f(t)
    est = f(t - 0.023)
    # Brute force over integer lags, plain Python on the mean-removed signals.
    a = est - est.mean()
    b = ref - ref.mean()
    def corr(k):  # Pearson correlation of the overlapping parts
        idx = range(max(0, -k), min(len(a), len(a) - k))
        x = [a[n + k] for n in idx]
        y = [b[n] for n in idx]
        mx, my = sum(x) / len(x), sum(y) / len(y)
        cov = sum((u - mx) * (v - my) for u, v in zip(x, y))
        return cov / math.sqrt(sum((u - mx) ** 2 for u in x) * sum((v - my) ** 2 for v in y))

    best = max(range(-60, 61), key=corr)
    assert best == 23
    assert M.lag(t, est, ref) == pytest.approx(0.023, abs=0.2 * dt)
    assert M.lag(t, ref, est) == pytest.approx(-0.023, abs=0.2 * dt)  # leads: negative


def test_lag_on_irregular_time_base():
    rng = np.random.default_rng(3)
    t = np.arange(4000) * 1e-3 + rng.uniform(-2e-4, 2e-4, 4000)
    t[0] = 0.0
    f = lambda x: np.sin(2 * np.pi * 0.7 * x) + 0.3 * np.sin(2 * np.pi * 2.9 * x)  # noqa: E731
    assert M.lag(t, f(t - 0.0415), f(t)) == pytest.approx(0.0415, abs=3e-4)


@settings(max_examples=40, deadline=None)
@given(st.integers(min_value=2, max_value=3000), st.floats(min_value=0.0, max_value=0.45),
       st.integers(min_value=0, max_value=2**32 - 1))  # fmt: skip
def test_lag_grid_resamples_as_numpy_interp(n, jitter, seed):
    # An irregular clock (each step 1 ms +- up to 45 %), and a uniform one: the grid's
    # resampling is numpy.interp onto t[0] + k * median step, to round-off.
    rng = np.random.default_rng(seed)
    t = np.concatenate(([0.0], np.cumsum(1e-3 * (1 + rng.uniform(-jitter, jitter, n - 1)))))
    x = rng.normal(size=n).cumsum()
    grid = M.lag_grid(t)
    dt = float(np.median(np.diff(t)))
    assert grid.dt == dt and grid.n == n
    points = t[0] + dt * np.arange(int(np.floor((t[-1] - t[0]) / dt)) + 1)
    expected = np.interp(points, t, x)
    got = grid.resample(x)
    if grid.index is None:  # uniform to 1e-9 of a step: the signal itself
        assert jitter < 1e-6 or n == 2
        assert got is x or np.array_equal(got, x)
    else:
        assert got.shape == points.shape
        np.testing.assert_allclose(got, expected, rtol=0, atol=1e-12 * (1 + np.max(np.abs(x))))
    with pytest.raises(ValueError, match="made for"):
        grid.resample(x[:-1])


def test_lag_with_a_shared_grid_equals_lag_without():
    rng = np.random.default_rng(5)
    t = np.arange(6000) * 1e-3 + rng.uniform(-2e-4, 2e-4, 6000)
    t[0] = 0.0
    f = lambda x: np.sin(2 * np.pi * 0.7 * x) + 0.3 * np.sin(2 * np.pi * 2.9 * x)  # noqa: E731
    grid = M.lag_grid(t)
    for delay in (0.0125, -0.031, 0.2):
        own = M.lag(t, f(t - delay), f(t))
        assert own == pytest.approx(delay, abs=3e-4)
        assert M.lag(t, f(t - delay), f(t), grid=grid) == own
        m = M.compute_metrics(t, f(t - delay), f(t), band=0.1, grid=grid)
        assert m.lag_s == own
    with pytest.raises(ValueError, match="made for 6000 samples"):
        M.lag(t[:100], f(t[:100]), f(t[:100]), grid=grid)


def test_undefined_metrics_are_nan_and_none_in_json():
    t = np.arange(10.0)
    ref = np.full(10, 2.0)
    est = ref + np.arange(10.0)
    assert math.isnan(M.r2(est, ref))
    assert math.isnan(M.nrmse(est, ref))
    assert math.isnan(M.pearson(est, ref))
    assert math.isnan(M.lag(t, est, ref))
    m = M.compute_metrics(t, est, ref, band=0.5)
    d = m.to_dict()
    assert d["r2"] is None and d["nrmse"] is None and d["pearson"] is None
    assert m.value("r2") is None
    assert M.QuantityMetrics.from_dict(d).to_dict() == d


def test_compute_metrics_window_and_convergence_span():
    t = np.arange(0, 10, 0.01)
    ref = np.sin(t)
    est = ref + np.where(t < 2.0, 1.0, 0.01)
    m = M.compute_metrics(t, est, ref, band=0.1, window=(3.0, 10.0))
    sel = t >= 3.0
    assert m.n == int(sel.sum())
    assert m.rmse == pytest.approx(0.01)
    assert m.bias == pytest.approx(0.01)
    assert m.in_band == 1.0
    # The convergence time is counted from the first sample, not the window start.
    assert m.convergence_s == pytest.approx(2.0, abs=0.011)
    assert m.peak == pytest.approx(np.max(np.abs(ref[sel])))


@pytest.mark.parametrize("converges", ["in the window", "before the window", "never"])
def test_compute_metrics_in_chunks_against_each_metric(converges):
    """Over many chunks and a window that starts and ends inside one: each field as its own function gives it."""
    n = 5 * CHUNK + 123
    rng = np.random.default_rng(len(converges))
    t = np.cumsum(rng.uniform(0.8e-3, 1.2e-3, n))  # a jittered clock: lag resamples
    ref = 50.0 + np.sin(2 * np.pi * 0.9 * t) + 0.1 * rng.normal(size=n)
    est = ref + 0.05 * rng.normal(size=n) + 0.01
    i0, i1 = CHUNK + 77, n - CHUNK // 3
    outside = {"in the window": i0 + 2 * CHUNK + 5, "before the window": 31, "never": None}[converges]
    if outside is not None:
        est[: outside + 1] += 10.0  # outside the band up to there
    if converges == "never":
        est[i1 - 1] += 10.0  # a last excursion does not undo a convergence
    band = 0.5
    m = M.compute_metrics(t, est, ref, band=band, window=(t[i0], t[i1 - 1]))
    ew, rw, tw = est[i0:i1], ref[i0:i1], t[i0:i1]
    assert m.n == i1 - i0
    for field, value in [("rmse", M.rmse(ew, rw)), ("mae", M.mae(ew, rw)), ("max_abs", M.max_abs_error(ew, rw)),
                         ("bias", M.bias(ew, rw)), ("nrmse", M.nrmse(ew, rw)), ("nrmse_peak", M.nrmse_peak(ew, rw)),
                         ("r2", M.r2(ew, rw)), ("pearson", M.pearson(ew, rw)), ("lag_s", M.lag(tw, ew, rw)),
                         ("in_band", M.in_band(ew, rw, band=band)),
                         ("peak", float(np.max(np.abs(rw)))), ("range", float(np.ptp(rw)))]:  # fmt: skip
        assert getattr(m, field) == pytest.approx(value, rel=1e-11, abs=1e-13), field
    expected = M.convergence_time(t[:i1], est[:i1], ref[:i1], band=band)
    if converges == "never":  # inside for more than 1 s from the start: converged at once
        assert m.convergence_s == expected == 0.0
    else:
        assert m.convergence_s == expected == pytest.approx(t[outside + 1] - t[0])
    assert m.gain == pytest.approx(np.polyfit(rw, ew, 1)[0], rel=1e-9)
    assert m.offset == pytest.approx(np.polyfit(rw, ew, 1)[1], rel=1e-9)


def test_shape_mismatch_is_rejected():
    with pytest.raises(ValueError, match="one shape"):
        M.rmse(np.zeros(3), np.zeros(4))
    with pytest.raises(ValueError, match="no samples"):
        M.rmse(np.zeros(0), np.zeros(0))


# --- properties ------------------------------------------------------------------

finite = st.floats(min_value=-1e3, max_value=1e3, allow_nan=False, allow_infinity=False)


@st.composite
def pairs(draw, min_size=2):
    n = draw(st.integers(min_value=min_size, max_value=60))
    est = draw(arrays(np.float64, n, elements=finite))
    ref = draw(arrays(np.float64, n, elements=finite))
    return est, ref


@settings(max_examples=150, deadline=None)
@given(pairs())
def test_rmse_bounds(p):
    est, ref = p
    r, a, mx, b = M.rmse(est, ref), M.mae(est, ref), M.max_abs_error(est, ref), M.bias(est, ref)
    tol = 1e-9 * (1 + mx)
    assert r + tol >= abs(b)
    assert a <= r + tol
    assert r <= mx + tol


@settings(max_examples=150, deadline=None)
@given(pairs(), st.floats(min_value=1e-3, max_value=1e3) | st.floats(min_value=-1e3, max_value=-1e-3))
def test_nrmse_invariant_under_common_scaling(p, c):
    est, ref = p
    assume(np.ptp(ref) > 1e-6)
    assert M.nrmse(c * est, c * ref) == pytest.approx(M.nrmse(est, ref), rel=1e-9, abs=1e-12)
    assert M.r2(c * est, c * ref) == pytest.approx(M.r2(est, ref), rel=1e-7, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, st.integers(3, 60), elements=finite))
def test_perfect_estimate(ref):
    assume(np.ptp(ref) > 1e-6)
    t = np.arange(ref.size) * 1e-3
    m = M.compute_metrics(t, ref.copy(), ref, band=1e-9)
    assert m.rmse == m.mae == m.max_abs == m.bias == 0.0
    assert m.r2 == 1.0
    assert m.pearson == pytest.approx(1.0, abs=1e-12)
    assert m.in_band == 1.0 and m.convergence_s == 0.0
    assert m.lag_s == pytest.approx(0.0, abs=1e-3)


@settings(max_examples=60, deadline=None)
@given(st.integers(min_value=-40, max_value=40), st.integers(min_value=0, max_value=2**32 - 1))
def test_lag_recovered_for_shifted_signal(shift, seed):
    # A smooth random signal (low-passed noise), and the same delayed by `shift` samples.
    rng = np.random.default_rng(seed)
    n = 1500
    base = np.convolve(rng.normal(size=n + 200), np.hanning(41), "same")
    dt = 2e-3
    ref = base[100 : 100 + n]
    est = base[100 - shift : 100 - shift + n]  # est[i] = ref[i - shift]
    t = np.arange(n) * dt
    assert M.lag(t, est, ref, max_lag_s=0.2) == pytest.approx(shift * dt, abs=0.5 * dt)


@settings(max_examples=100, deadline=None)
@given(pairs(), st.floats(min_value=0.0, max_value=2e3))
def test_in_band_and_convergence_consistent(p, band):
    est, ref = p
    t = np.arange(est.size) * 0.01
    share = M.in_band(est, ref, band=band)
    conv = M.convergence_time(t, est, ref, band=band)
    assert 0.0 <= share <= 1.0
    if share == 1.0:
        assert conv == 0.0
    if not math.isnan(conv):
        # From the convergence time on, the samples of the next second are inside the band.
        held = (t - t[0] >= conv - 1e-12) & (t - t[0] <= conv + 1.0 + 1e-12)
        assert np.all(np.abs(est - ref)[held] <= band)
