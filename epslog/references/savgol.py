"""Savitzky-Golay filtering in plain numpy (no scipy import: it costs over a second at start-up).

:func:`savgol_derivative` and :func:`savgol_smooth` filter a log piecewise
between its restarts (gaps), with the window of :func:`window_samples`.

Same definition as ``scipy.signal.savgol_filter(..., mode="interp")``: a
least-squares polynomial of degree ``polyorder`` is fitted over a centred
window of ``window`` samples, and its value (or ``deriv``-th derivative, per
sample) at the centre is the output; the first and last ``window // 2``
samples take the value of the polynomial fitted to the first and last full
windows.  The tests check it against scipy.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence

import numpy as np

from ..errors import DataError
from ..numerics.stats import median
from .settings import DEFAULT_DERIV_ORDER


@functools.cache  # one window and degree for every block and signal of a log: the pseudo-inverse once
def _design(window: int, polyorder: int) -> tuple[np.ndarray, np.ndarray]:
    half = window // 2
    x = np.arange(-half, half + 1, dtype=np.float64)
    vander = np.vander(x, polyorder + 1, increasing=True)  # (window, polyorder + 1)
    pinv = np.linalg.pinv(vander)  # (polyorder + 1, window): y -> polynomial coefficients
    x.flags.writeable = pinv.flags.writeable = False  # shared by every call: read only
    return x, pinv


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


def window_samples(time: np.ndarray, window_s: float, polyorder: int, *, step: float | None = None) -> tuple[int, float]:
    """The odd window length [samples] nearest ``window_s`` at the median rate of ``time``.

    ``step``, the median sample step [s] where the caller knows it (of the
    whole log, when ``time`` is one block of it), replaces that of ``time``.

    Returns
    -------
    (int, float)
        The window, at least ``polyorder + 2`` (and odd), and the median
        sample rate [Hz].
    """
    if not window_s > 0:
        raise DataError(f"the differentiator window must be positive, got {window_s} s")
    if polyorder < 1:
        raise DataError(f"the differentiator's polynomial order must be at least 1, got {polyorder}")
    if time.size < 2:
        raise DataError("cannot differentiate a log of fewer than 2 samples")
    dt = median(np.diff(time), overwrite_input=True) if step is None else step
    w = int(round(window_s / dt))
    w = max(w, polyorder + 2)
    if w % 2 == 0:
        w += 1
    return w, 1.0 / dt


def _pieces(n: int, restarts: Sequence[int]) -> list[tuple[int, int]]:
    bounds = [0, *sorted({int(r) for r in restarts if 0 < int(r) < n}), n]
    pieces = list(zip(bounds[:-1], bounds[1:]))
    for a, b in pieces:
        if b - a < 3:
            m = b - a
            raise DataError(
                f"cannot differentiate the {m} sample{'s' if m > 1 else ''} between gaps at rows {a + 1} to {b}"
            )
    return pieces


def _check_window(window: int, polyorder: int) -> None:
    if window % 2 == 0 or window <= polyorder:
        raise ValueError(f"window must be odd and greater than polyorder, got {window} and {polyorder}")


def savgol_derivative(
    time: np.ndarray,
    values: np.ndarray,
    *,
    window: int,
    polyorder: int = DEFAULT_DERIV_ORDER,
    restarts: Sequence[int] = (),
) -> np.ndarray:
    """Zero-phase derivative ``d(values)/dt`` by Savitzky-Golay filtering.

    The derivative with respect to the sample index of ``values`` and of
    ``time`` are both taken by the same centred least-squares polynomial fit
    (:func:`epslog.references.savgol.savgol_filter`, which is
    ``scipy.signal.savgol_filter`` with ``mode='interp'`` at the ends) and
    divided, so a slightly irregular time base (sample jitter) is handled.

    Parameters
    ----------
    time : ndarray, shape (n,)
        Sample times [s], strictly increasing.
    values : ndarray, shape (n,)
        The signal.
    window : int
        Window length [samples], odd, greater than ``polyorder``.
    polyorder : int
        Degree of the fitted polynomial.
    restarts : sequence of int
        Sample indices after gaps: each piece between them is differentiated
        on its own (with a shorter odd window where the piece is shorter).

    Returns
    -------
    ndarray, shape (n,)
        The derivative [unit of values / s].

    Raises
    ------
    DataError
        A piece between gaps has fewer than 3 samples.
    """
    _check_window(window, polyorder)
    t = np.asarray(time, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    out = np.empty(t.size)
    for a, b in _pieces(t.size, restarts):
        m = b - a
        w = min(window, m if m % 2 else m - 1)
        p = min(polyorder, w - 1)
        dy = savgol_filter(y[a:b], w, p, deriv=1)
        dt = savgol_filter(t[a:b], w, p, deriv=1)
        out[a:b] = dy / dt
    return out


def savgol_smooth(
    values: np.ndarray,
    *,
    window: int,
    polyorder: int = DEFAULT_DERIV_ORDER,
    restarts: Sequence[int] = (),
) -> np.ndarray:
    """Zero-phase Savitzky-Golay smoothing (the fit's value at each centre), piecewise between gaps.

    Parameters and errors as :func:`savgol_derivative`; returns shape (n,),
    the unit of ``values``.
    """
    _check_window(window, polyorder)
    y = np.asarray(values, dtype=np.float64)
    out = np.empty(y.size)
    for a, b in _pieces(y.size, restarts):
        m = b - a
        w = min(window, m if m % 2 else m - 1)
        p = min(polyorder, w - 1)
        out[a:b] = savgol_filter(y[a:b], w, p)
    return out
