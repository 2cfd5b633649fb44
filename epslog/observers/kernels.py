"""Compiled observer loops: one pass of observers A, B and C over sampled arrays.

These are the only hot loops of epslog.  Each kernel takes the measured
signals at the sample times ``t`` and writes the estimates at the same samples;
the step ``h = t[k+1] - t[k]`` is the actual one, so irregular sampling is
handled.  Everything else (reading, aligning, gaps, output) lives elsewhere.

The kernels carry their state in a small array (:data:`STATE`) from one call
to the next, so that a long log can be run block by block, with the same
floating-point operations in the same order, hence bit for bit the same
estimates as in one call.

Constants are passed packed in one float64 array ``c`` in the order of
:data:`CONSTANTS`, so that one compiled signature serves every parameter set.

Initial state (sample 0, and after every restart): the measured outputs are
taken as exact (``y1_hat = y1``, ``y2_hat = y2``, ``z3 = x2_hat``) and the
unknown inputs start at their quasi-static values, i.e. (1a), (1b) with the
accelerations set to zero: ``T_d_hat = d_s y1 + y2``, ``x2_hat = y1``,
``F_hat = (y2 + r_m T_m - d_m x2_hat) / r_t``; ``k5 = delta``.  This is what an
ECU would do at power-up with the column at rest, and it shortens the transient.

Discretizations (see ``docs/observers.md``):

``euler``
    Forward Euler of (8), (14), (19)-(20) and (23), as in the paper.
``implicit``
    The known drift terms explicitly, the super-twisting terms implicitly
    (backward Euler, set-valued sign) with the closed-form step of
    :func:`sta_implicit_step`, after Brogliato, Polyakov and Efimov (IEEE TAC
    2020).  The correction at step ``k+1`` uses the measurement at ``k+1``,
    which an ECU has at that instant, so the scheme is causal.
"""

from __future__ import annotations

import contextlib
import math
import sys

import numba
import numpy as np

from .layout import CONSTANTS, STATE, new_state, pack_constants  # noqa: F401  (the kernels' array layouts)


@numba.njit(cache=True, inline="always")
def _sign(x):
    if x > 0.0:
        return 1.0
    if x < 0.0:
        return -1.0
    return 0.0


@numba.njit(cache=True, inline="always")
def sta_implicit_step(q, h, ka, kb):
    """Closed-form implicit super-twisting step.

    Solves ``e + h ka sig(e)^(1/2) + h^2 kb s = q`` with ``s`` in ``Sign(e)``
    (``Sign(0) = [-1, 1]``) for ``e`` and ``s``; ``q`` is the error the next
    sample would have without the super-twisting correction.  Returns
    ``(e, s)``.  The integral state then moves by ``h kb s``.
    """
    thr = h * h * kb
    aq = abs(q)
    if aq <= thr:
        return 0.0, q / thr
    r = aq - thr
    # u = sqrt|e| is the positive root of u^2 + h ka u - r = 0, written
    # without cancellation.
    b = h * ka
    u = 2.0 * r / (b + math.sqrt(b * b + 4.0 * r))
    s = 1.0 if q > 0.0 else -1.0
    return s * u * u, s


@numba.njit(cache=True, inline="always")
def _adapt(k5, e3, h, alpha, beta, gamma, delta):
    """One Euler step of the adaptation law (23a), never below ``delta``."""
    if k5 > delta:
        k5 += h * alpha * _sign(abs(e3) - beta)
        if k5 < delta:
            k5 = delta
    else:
        k5 += h * gamma
    return k5


@numba.njit(cache=True, inline="always")
def _initial_state(y1_0, y2_0, tm_0, c):
    """The quasi-static start (module docstring): ``(y1h, w1, y2h, w2, z3, w3)``."""
    J_s, d_s, k_s, J_t, d_m, r_m = c[0], c[1], c[2], c[3], c[4], c[6]
    w1 = (d_s * y1_0 + y2_0) / J_s
    w2 = -k_s * y1_0
    w3 = -(y2_0 + r_m * tm_0 - d_m * y1_0) / J_t
    return y1_0, w1, y2_0, w2, y1_0, w3


@numba.njit(cache=True, nogil=True)
def run_euler(t, y1, y2, tm, c, s, td_hat, x2_hat, f_hat, k5_out):
    """Forward-Euler pass of observers A, B, C over ``t``; writes the four outputs.

    The kernel takes the samples one by one, as an ECU would: each new sample
    advances the observers from the previous one and gives the estimates at
    its instant.  The state ``s`` carries over from one call to the next, so
    that a log can be run in blocks with the same result as in one call.

    Parameters
    ----------
    t, y1, y2, tm : ndarray, shape (n,)
        Sample times [s], wheel velocity [rad/s], torsion bar torque [Nm],
        motor torque [Nm].
    c : ndarray, shape (17,)
        Constants in the order of :data:`CONSTANTS`.
    s : ndarray, shape (13,)
        State in the layout of :data:`STATE`, read and updated in place;
        ``s[0] == 0`` starts the observers at sample 0 (quasi-static start).
    td_hat, x2_hat, f_hat, k5_out : ndarray, shape (n,)
        Outputs: driver torque [Nm], shaft velocity [rad/s], rack force [N],
        adaptive gain k5.
    """
    J_s, d_s, k_s, J_t, d_m, r_t, r_m = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    k1, k2, k3, k4 = c[7], c[8], c[9], c[10]
    alpha, beta, gamma, delta, eps = c[12], c[13], c[14], c[15], c[16]
    n = t.shape[0]
    if n == 0:
        return
    first = 0
    if s[0] == 0.0:
        y1h, w1, y2h, w2, z3, w3 = _initial_state(y1[0], y2[0], tm[0], c)
        k5 = c[11]
        x2 = -w2 / k_s
        td_hat[0] = J_s * w1
        x2_hat[0] = x2
        f_hat[0] = -(J_t / r_t) * w3
        k5_out[0] = k5
        tp, y1p, y2p, tmp = t[0], y1[0], y2[0], tm[0]
        first = 1
    else:
        y1h, w1, y2h, w2, z3, w3, k5, x2 = s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8]
        tp, y1p, y2p, tmp = s[9], s[10], s[11], s[12]
    for k in range(first, n):
        h = t[k] - tp
        # Observer A, (8)
        e1 = y1p - y1h
        y1h += h * (-(d_s * y1p + y2p) / J_s + k1 * math.sqrt(abs(e1)) * _sign(e1) + w1)
        w1 += h * k2 * _sign(e1)
        # Observer B, (14)
        e2 = y2p - y2h
        y2h += h * (k_s * y1p + k3 * math.sqrt(abs(e2)) * _sign(e2) + w2)
        w2 += h * k4 * _sign(e2)
        # Observer C, (19)-(20) with (23)
        e3 = x2 - z3
        z3 += h * ((-d_m * x2 + y2p + r_m * tmp) / J_t + k5 * math.sqrt(abs(e3)) * _sign(e3) + w3)
        w3 += h * 2.0 * eps * k5 * _sign(e3)
        k5 = _adapt(k5, e3, h, alpha, beta, gamma, delta)
        x2 = -w2 / k_s  # the estimate at k, and what drives observer C in the next step
        td_hat[k] = J_s * w1
        x2_hat[k] = x2
        f_hat[k] = -(J_t / r_t) * w3
        k5_out[k] = k5
        tp, y1p, y2p, tmp = t[k], y1[k], y2[k], tm[k]
    s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7] = 1.0, y1h, w1, y2h, w2, z3, w3, k5
    s[8], s[9], s[10], s[11], s[12] = x2, tp, y1p, y2p, tmp


@numba.njit(cache=True, nogil=True)
def run_implicit(t, y1, y2, tm, c, s, td_hat, x2_hat, f_hat, k5_out):
    """Implicit (backward-Euler super-twisting) pass of observers A, B, C.

    Same arguments as :func:`run_euler`.
    """
    J_s, d_s, k_s, J_t, d_m, r_t, r_m = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    k1, k2, k3, k4 = c[7], c[8], c[9], c[10]
    alpha, beta, gamma, delta, eps = c[12], c[13], c[14], c[15], c[16]
    n = t.shape[0]
    if n == 0:
        return
    first = 0
    if s[0] == 0.0:
        y1h, w1, y2h, w2, z3, w3 = _initial_state(y1[0], y2[0], tm[0], c)
        k5 = c[11]
        x2 = z3
        td_hat[0] = J_s * w1
        x2_hat[0] = x2
        f_hat[0] = -(J_t / r_t) * w3
        k5_out[0] = k5
        tp, y1p, y2p, tmp = t[0], y1[0], y2[0], tm[0]
        first = 1
    else:
        y1h, w1, y2h, w2, z3, w3, k5, x2 = s[1], s[2], s[3], s[4], s[5], s[6], s[7], s[8]
        tp, y1p, y2p, tmp = s[9], s[10], s[11], s[12]
    for k in range(first, n):
        h = t[k] - tp
        # Observer A
        q = y1[k] - y1h - h * (-(d_s * y1p + y2p) / J_s + w1)
        e, sg = sta_implicit_step(q, h, k1, k2)
        w1 += h * k2 * sg
        y1h = y1[k] - e
        # Observer B
        q = y2[k] - y2h - h * (k_s * y1p + w2)
        e, sg = sta_implicit_step(q, h, k3, k4)
        w2 += h * k4 * sg
        y2h = y2[k] - e
        x2_prev = x2
        x2 = -w2 / k_s
        # Observer C, driven by the new x2_hat
        k6 = 2.0 * eps * k5
        q = x2 - z3 - h * ((-d_m * x2_prev + y2p + r_m * tmp) / J_t + w3)
        e3, sg = sta_implicit_step(q, h, k5, k6)
        w3 += h * k6 * sg
        z3 = x2 - e3
        k5 = _adapt(k5, e3, h, alpha, beta, gamma, delta)
        td_hat[k] = J_s * w1
        x2_hat[k] = x2
        f_hat[k] = -(J_t / r_t) * w3
        k5_out[k] = k5
        tp, y1p, y2p, tmp = t[k], y1[k], y2[k], tm[k]
    s[0], s[1], s[2], s[3], s[4], s[5], s[6], s[7] = 1.0, y1h, w1, y2h, w2, z3, w3, k5
    s[8], s[9], s[10], s[11], s[12] = x2, tp, y1p, y2p, tmp


KERNELS = {"euler": run_euler, "implicit": run_implicit}


def warm_up(method: str) -> None:
    """Load the compiled kernel of ``method`` from numba's cache (or compile it): a first call on two samples.

    numba's first compilation or cache load in a process loads its typing
    registries, and one of them (``numba.np.arraymath``) probes for a BLAS by
    importing ``scipy.linalg.cython_blas``: all of ``scipy.linalg`` where
    scipy is installed, a third of a second.  The kernels use no BLAS, so the
    probe is answered "no" while this first call runs; the only lasting
    effect is that numba's ``np.convolve`` and ``np.correlate`` use their
    plain loop in this process (``np.dot`` and ``np.linalg`` still find scipy,
    as they look for it again when compiled).
    """
    z = np.zeros(2)
    t = np.array([0.0, 1e-3])
    c = np.ones(len(CONSTANTS))
    out = [np.empty(2) for _ in range(4)]
    with blas_probe_answered_no():
        KERNELS[method](t, z, z, z, c, new_state(), *out)


@contextlib.contextmanager
def blas_probe_answered_no():
    """While numba loads its registries for the first time, ``import scipy.linalg.cython_blas`` fails.

    For the first call of a compiled function that uses no BLAS (see
    :func:`warm_up`); a no-op once numba has probed or scipy is loaded.
    """
    probe = "scipy.linalg.cython_blas"
    if probe in sys.modules or "numba.np.arraymath" in sys.modules:
        yield  # scipy is loaded already, or numba has probed before: nothing to save
        return
    sys.modules[probe] = None  # the import system's "not importable" marker
    try:
        yield
    finally:
        if probe in sys.modules and sys.modules[probe] is None:
            del sys.modules[probe]
