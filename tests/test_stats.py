"""epslog.numerics.stats.median against numpy.median, bit for bit."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import array_shapes, arrays

from epslog.numerics.stats import median


@given(arrays(np.float64, array_shapes(min_dims=1, max_dims=2, max_side=40),
              elements=st.floats(allow_nan=False, allow_infinity=False, width=64, min_value=-1e300, max_value=1e300)))  # fmt: skip
def test_median_is_numpys(x):
    expected = float(np.median(x))
    assert median(x) == expected or (math.isnan(expected) and math.isnan(median(x)))
    before = x.copy()
    median(x)
    np.testing.assert_array_equal(x, before)  # left as it was
    scratch = x.copy()
    assert median(scratch, overwrite_input=True) == median(x)  # reordered in place, the same value
    np.testing.assert_array_equal(np.sort(scratch, axis=None), np.sort(before, axis=None))


def test_median_edges():
    assert median(np.array([3.0])) == 3.0
    assert median(np.array([1.0, 4.0])) == 2.5
    assert median(np.array([5.0, 1.0, 3.0, 2.0])) == 2.5
    assert median(np.array([2, 9, 4])) == 4.0  # integers as float64
    assert math.isnan(median(np.array([1.0, np.nan, 3.0])))
    assert math.isnan(median(np.array([np.nan])))
    assert math.isnan(median(np.array([])))
    assert median(np.array([-np.inf, 1.0, np.inf])) == 1.0
