"""Savitzky-Golay filtering in plain numpy (no scipy import: it costs over a second at start-up).

Same definition as ``scipy.signal.savgol_filter(..., mode="interp")``: a
least-squares polynomial of degree ``polyorder`` is fitted over a centred
window of ``window`` samples, and its value (or ``deriv``-th derivative, per
sample) at the centre is the output; the first and last ``window // 2``
samples take the value of the polynomial fitted to the first and last full
windows.  The tests check it against scipy.
"""

from __future__ import annotations

import math

import numpy as np


def _design(window: int, polyorder: int) -> tuple[np.ndarray, np.ndarray]:
    half = window // 2
    x = np.arange(-half, half + 1, dtype=np.float64)
    vander = np.vander(x, polyorder + 1, increasing=True)  # (window, polyorder + 1)
    return x, np.linalg.pinv(vander)  # (polyorder + 1, window): y -> polynomial coefficients


def savgol_filter(y: np.ndarray, window: int, polyorder: int, *, deriv: int = 0) -> np.ndarray:
    """Savitzky-Golay filter of ``y`` (shape (n,), n >= window), derivative per sample for ``deriv > 0``."""
    y = np.asarray(y, dtype=np.float64)
    n = y.shape[0]
    if window % 2 == 0 or window <= polyorder or n < window:
        raise ValueError(f"need an odd window > polyorder and <= len(y), got {window}, {polyorder}, {n}")
    half = window // 2
    x, pinv = _design(window, polyorder)
    # Value of the deriv-th derivative at the centre: deriv! times the coefficient of x**deriv.
    centre = pinv[deriv] * math.factorial(deriv) if deriv <= polyorder else np.zeros(window)
    out = np.empty(n)
    out[half : n - half] = np.convolve(y, centre[::-1], mode="valid")
    # Ends: evaluate the fitted polynomial of the first / last window off-centre.
    powers = np.arange(polyorder + 1)
    dcoef = np.array([math.perm(int(k), deriv) if k >= deriv else 0 for k in powers], dtype=np.float64)
    dpow = np.maximum(powers - deriv, 0)
    ends = (
        (slice(0, window), x[:half], slice(0, half)),
        (slice(n - window, n), x[half + 1 :], slice(n - half, n)),
    )
    for fit, xs, target in ends:
        coef = pinv @ y[fit]
        basis = dcoef * xs[:, None] ** dpow  # (half, polyorder + 1)
        out[target] = basis @ coef
    return out
