"""ErrorSums: the sums the metrics are formulas of, block by block and merged."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from epslog import metrics as M
from epslog.metrics import ErrorSums
from epslog.metrics.sums import CHUNK

FORMULAS = ("rmse", "mae", "max_abs", "bias", "nrmse", "nrmse_peak", "r2", "pearson", "in_band", "peak", "range")


def _signals(n, seed, offset=0.0):
    rng = np.random.default_rng(seed)
    t = np.arange(n) * 1e-3
    ref = offset + 40.0 * np.sin(2 * np.pi * 0.7 * t) + rng.normal(size=n)
    est = ref + 0.5 * rng.normal(size=n) + 0.1
    est[n // 3] += 30.0  # one sample far outside the band
    return est, ref


def _agree(a: ErrorSums, b: ErrorSums, rel=1e-12):
    assert (a.n, a.inside, a.last_outside, a.band) == (b.n, b.inside, b.last_outside, b.band)
    assert (a.max_abs, a.ref_min, a.ref_max) == (b.max_abs, b.ref_min, b.ref_max)
    for name in FORMULAS + ("sum_e", "sum_abs", "sum_e2", "mean_est", "mean_ref", "m2_est", "m2_ref", "c_er"):
        assert getattr(a, name) == pytest.approx(getattr(b, name), rel=rel, abs=1e-300), name


@settings(max_examples=40, deadline=None)
@given(n=st.integers(2, 3 * CHUNK + 50), cut=st.floats(0.0, 1.0), seed=st.integers(0, 2**16))
def test_two_halves_merged_equal_the_whole(n, cut, seed):
    est, ref = _signals(n, seed)
    k = int(cut * n)
    whole = ErrorSums.of(est, ref, band=2.0)
    merged = ErrorSums.of(est[:k], ref[:k], band=2.0).merge(ErrorSums.of(est[k:], ref[k:], band=2.0))
    _agree(merged, whole)
    added = ErrorSums(band=2.0).add(est[:k], ref[:k]).add(est[k:], ref[k:])
    _agree(added, whole)


def test_many_blocks_against_numpy():
    est, ref = _signals(5 * CHUNK + 7, 3, offset=5000.0)  # a large offset: the moments keep their digits
    sums = ErrorSums(band=2.0)
    for a in range(0, est.size, 1000):
        sums.merge(ErrorSums.of(est[a : a + 1000], ref[a : a + 1000], band=2.0))
    e = est - ref
    assert sums.n == est.size
    assert sums.rmse == pytest.approx(np.sqrt(np.mean(e * e)), rel=1e-12)
    assert sums.bias == pytest.approx(np.mean(e), rel=1e-12)
    assert sums.mae == pytest.approx(np.mean(np.abs(e)), rel=1e-12)
    assert sums.max_abs == np.max(np.abs(e))
    assert sums.range == np.ptp(ref) and sums.peak == np.max(np.abs(ref))
    assert sums.r2 == pytest.approx(1 - np.sum(e * e) / np.sum((ref - ref.mean()) ** 2), rel=1e-12)
    assert sums.pearson == pytest.approx(np.corrcoef(est, ref)[0, 1], rel=1e-12)
    assert sums.in_band == np.count_nonzero(np.abs(e) <= 2.0) / e.size
    assert sums.last_outside == np.flatnonzero(np.abs(e) > 2.0)[-1]


def test_the_functions_are_the_formulas_of_the_sums():
    est, ref = _signals(2 * CHUNK + 5, 11)
    sums = ErrorSums.of(est, ref, band=1.5)
    assert M.rmse(est, ref) == sums.rmse and M.mae(est, ref) == sums.mae and M.bias(est, ref) == sums.bias
    assert M.max_abs_error(est, ref) == sums.max_abs and M.nrmse(est, ref) == sums.nrmse
    assert M.nrmse_peak(est, ref) == sums.nrmse_peak and M.r2(est, ref) == sums.r2
    assert M.pearson(est, ref) == sums.pearson and M.in_band(est, ref, band=1.5) == sums.in_band
    m = M.compute_metrics(np.arange(est.size) * 1e-3, est, ref, band=1.5)
    for name in FORMULAS:
        assert getattr(m, name) == getattr(sums, name), name


def test_merging_empty_sums_and_other_bands():
    est, ref = _signals(100, 1)
    sums = ErrorSums.of(est, ref, band=1.0)
    _agree(ErrorSums(band=1.0).merge(sums), sums)
    _agree(ErrorSums.of(est, ref, band=1.0).merge(ErrorSums(band=1.0)), sums)
    with pytest.raises(ValueError, match="bands"):
        sums.merge(ErrorSums(band=2.0))
    with pytest.raises(ValueError, match="one shape"):
        ErrorSums().add(np.zeros(3), np.zeros(4))


def test_a_nan_sample_makes_the_extremes_undefined():
    est, ref = _signals(100, 2)
    est[40] = np.nan
    sums = ErrorSums.of(est, ref)
    assert math.isnan(sums.max_abs) and math.isnan(sums.rmse)
    assert math.isnan(M.max_abs_error(est, ref))
