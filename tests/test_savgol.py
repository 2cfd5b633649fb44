"""Our numpy Savitzky-Golay filter against scipy's, and on polynomials it must reproduce."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.signal import savgol_filter as scipy_savgol

from epslog.references.savgol import savgol_filter


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(7, 300),
    half=st.integers(1, 20),
    polyorder=st.integers(0, 5),
    deriv=st.integers(0, 2),
    seed=st.integers(0, 2**32 - 1),
)
def test_matches_scipy_interp_mode(n, half, polyorder, deriv, seed):
    window = 2 * half + 1
    if window > n or polyorder >= window:
        return
    y = np.random.default_rng(seed).normal(size=n).cumsum()
    want = scipy_savgol(y, window, polyorder, deriv=deriv, mode="interp")
    got = savgol_filter(y, window, polyorder, deriv=deriv)
    np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-9 * max(1.0, np.abs(y).max()))


@pytest.mark.parametrize("window", [5, 13, 41])
def test_signal_as_long_as_the_window(window):
    y = np.random.default_rng(window).normal(size=window)
    for deriv in (0, 1):
        np.testing.assert_allclose(savgol_filter(y, window, 3, deriv=deriv),
                                   scipy_savgol(y, window, 3, deriv=deriv, mode="interp"), atol=1e-12)  # fmt: skip


def test_exact_on_polynomials():
    x = np.arange(200, dtype=float)
    y = 0.5 - 2.0 * x + 0.03 * x**2 - 1e-4 * x**3
    np.testing.assert_allclose(savgol_filter(y, 41, 3), y, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(savgol_filter(y, 41, 3, deriv=1), -2.0 + 0.06 * x - 3e-4 * x**2, atol=1e-8)


def test_rejects_bad_windows():
    with pytest.raises(ValueError):
        savgol_filter(np.zeros(10), 4, 2)
    with pytest.raises(ValueError):
        savgol_filter(np.zeros(10), 11, 2)
