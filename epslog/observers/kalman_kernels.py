"""Compiled loops of the Kalman filter and the Rauch-Tung-Striebel smoother.

The model, its discretization and the steady-state shortcut are described in
:mod:`epslog.observers.kalman` and ``docs/kalman.md``; this module holds only
the per-sample recursions, written for small dense matrices (``nx`` states,
two measurements) with explicit loops and preallocated work arrays, so that
nothing is allocated per sample.

All matrices arrive in *scaled* coordinates ``x = D x_s`` chosen by the caller
(``D`` the steady-state prediction standard deviations), so that every state
is of order one and the covariances stay well conditioned.

Per step ``k-1 -> k`` of length ``h``:

* the step is *nominal* when ``|h - h0| <= tol h0``: the covariance and gain
  are those of the nominal step ``h0`` (``Phi0``, ``Qd0``), and once the gain
  has converged to the steady-state gain ``Kss`` (relative difference below
  ``conv_tol``) the covariance recursion is skipped altogether;
* otherwise the exact discretization at ``h`` (matrix exponential, Van Loan
  for the noise) is computed here and the full covariance recursion runs (the
  matrices are reused for the following steps within ``tol`` of that ``h``);
* the state prediction is always that of the actual step: the exponential of
  the nominal (or local) step times a third-order Taylor series of
  ``expm(M (h - h_ref))``, ``M = [[A, B], [0, 0]]`` with ``T_m`` held over the
  step (zero-order hold).

The covariance update is in Joseph form and symmetrised after every step.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np

#: Number of states of the model (a compile-time constant, so that the small
#: loops of the steady-state path unroll).
NX = 7
#: Entries of the ``stats`` array written by :func:`kalman_forward`.
STATS = ("full_steps", "exact_discretizations", "quad", "logdet", "updates")


@numba.njit(cache=True, error_model="numpy")
def _matmul(a, b, out):
    n, m = a.shape
    p = b.shape[1]
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += a[i, k] * b[k, j]
            out[i, j] = s


@numba.njit(cache=True, error_model="numpy")
def _matmul_bt(a, b, out):
    """``out = a @ b.T``."""
    n, m = a.shape
    p = b.shape[0]
    for i in range(n):
        for j in range(p):
            s = 0.0
            for k in range(m):
                s += a[i, k] * b[j, k]
            out[i, j] = s


@numba.njit(cache=True, error_model="numpy")
def expm_small(m_in):
    """Matrix exponential of a small dense matrix (scaling and squaring, Taylor degree 12).

    The matrix is scaled by ``2^-s`` until its infinity norm is at most 0.25,
    where the truncated series is accurate to about ``1e-18`` relative, then
    squared ``s`` times.  Used only off the steady-state path.
    """
    n = m_in.shape[0]
    norm = 0.0
    for i in range(n):
        row = 0.0
        for j in range(n):
            row += abs(m_in[i, j])
        if row > norm:
            norm = row
    s = 0
    f = 1.0
    while norm > 0.25:
        norm *= 0.5
        f *= 0.5
        s += 1
    x = np.empty((n, n))
    e = np.zeros((n, n))
    term = np.zeros((n, n))
    tmp = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            x[i, j] = m_in[i, j] * f
        e[i, i] = 1.0
        term[i, i] = 1.0
    for k in range(1, 13):
        _matmul(term, x, tmp)
        for i in range(n):
            for j in range(n):
                term[i, j] = tmp[i, j] / k
                e[i, j] += term[i, j]
    for _ in range(s):
        _matmul(e, e, tmp)
        for i in range(n):
            for j in range(n):
                e[i, j] = tmp[i, j]
    return e


@numba.njit(cache=True, error_model="numpy")
def discretize_exact(a, b, gqg, sig_tm2, h, phi, gam, qd):
    """Exact zero-order-hold discretization of ``dx/dt = A x + B T_m + w`` over ``h``.

    ``Phi = expm(A h)``, ``Gam = int_0^h expm(A s) ds B`` from one exponential of
    ``[[A, B], [0, 0]] h``; the process noise ``Qd = int_0^h expm(A s) GQG'
    expm(A' s) ds`` by Van Loan's method, plus ``sig_tm2 Gam Gam'`` for the
    noise of the held input ``T_m``.  Writes ``phi``, ``gam``, ``qd``.
    """
    n = a.shape[0]
    m = np.zeros((n + 1, n + 1))
    for i in range(n):
        for j in range(n):
            m[i, j] = a[i, j] * h
        m[i, n] = b[i] * h
    e = expm_small(m)
    for i in range(n):
        for j in range(n):
            phi[i, j] = e[i, j]
        gam[i] = e[i, n]
    v = np.zeros((2 * n, 2 * n))
    for i in range(n):
        for j in range(n):
            v[i, j] = -a[i, j] * h
            v[i, n + j] = gqg[i, j] * h
            v[n + i, n + j] = a[j, i] * h
    ev = expm_small(v)
    # Qd = Phi @ F12 with Phi = F22'
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += ev[n + k, n + i] * ev[k, n + j]
            qd[i, j] = s
    for i in range(n):
        for j in range(i + 1):
            v_ij = 0.5 * (qd[i, j] + qd[j, i]) + sig_tm2 * gam[i] * gam[j]
            qd[i, j] = v_ij
            qd[j, i] = v_ij


@numba.njit(cache=True, error_model="numpy")
def taylor_terms(phi, gam, m, out):
    """``out[j] = ([Phi Gam] M^j / j!)'`` for ``j = 0..3``, shape (4, nx + 1, nx).

    With these, the prediction over a step ``h_ref + dh`` is
    ``sum_j dh^j out[j]' [x; u]``: the exact ``expm(M h_ref)`` times the
    cubic Taylor series of ``expm(M dh)``.
    """
    n = phi.shape[0]
    cur = np.zeros((n, n + 1))
    for i in range(n):
        for j in range(n):
            cur[i, j] = phi[i, j]
        cur[i, n] = gam[i]
    nxt = np.empty((n, n + 1))
    for order in range(4):
        for i in range(n):
            for j in range(n + 1):
                out[order, j, i] = cur[i, j]
        _matmul(cur, m, nxt)
        for i in range(n):
            for j in range(n + 1):
                cur[i, j] = nxt[i, j] / (order + 1)


@numba.njit(cache=True, error_model="numpy")
def _predict(v, dh, tt, tiny, out):
    """``out = sum_j dh^j tt[j]' v`` with ``v = [x; u]`` (see :func:`taylor_terms`); ``|dh| <= tiny`` counts as 0."""
    n = NX
    for i in range(n):
        out[i] = 0.0
    if abs(dh) > tiny:
        d2 = dh * dh
        d3 = d2 * dh
        for j in range(n + 1):
            vj = v[j]
            for i in range(n):
                out[i] += (tt[0, j, i] + dh * tt[1, j, i] + d2 * tt[2, j, i] + d3 * tt[3, j, i]) * vj
    else:
        for j in range(n + 1):
            vj = v[j]
            for i in range(n):
                out[i] += tt[0, j, i] * vj


@numba.njit(cache=True, error_model="numpy")
def _chol_solve(p, rhs, low, out):
    """``out = inv(p) @ rhs`` for a symmetric positive definite ``p`` by Cholesky; ``low`` is work space.

    Returns False (and leaves ``out`` undefined) if ``p`` is not positive definite.
    """
    n = p.shape[0]
    for j in range(n):
        s = p[j, j]
        for k in range(j):
            s -= low[j, k] * low[j, k]
        if not s > 0.0:
            return False
        low[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = p[i, j]
            for k in range(j):
                s -= low[i, k] * low[j, k]
            low[i, j] = s / low[j, j]
    for c in range(rhs.shape[1]):
        # L z = rhs[:, c], then L' out[:, c] = z (z kept in out[:, c])
        for i in range(n):
            s = rhs[i, c]
            for k in range(i):
                s -= low[i, k] * out[k, c]
            out[i, c] = s / low[i, i]
        for i in range(n - 1, -1, -1):
            s = out[i, c]
            for k in range(i + 1, n):
                s -= low[k, i] * out[k, c]
            out[i, c] = s / low[i, i]
    return True


@numba.njit(cache=True, error_model="numpy")
def _solve_general(a, b, out):
    """``out = inv(a) @ b`` by Gaussian elimination with partial pivoting; False if ``a`` is singular."""
    n = a.shape[0]
    m = b.shape[1]
    lu = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            lu[i, j] = a[i, j]
        for j in range(m):
            out[i, j] = b[i, j]
    for c in range(n):
        piv = c
        big = abs(lu[c, c])
        for i in range(c + 1, n):
            if abs(lu[i, c]) > big:
                big = abs(lu[i, c])
                piv = i
        if not big > 0.0:
            return False
        if piv != c:
            for j in range(n):
                tmp = lu[c, j]
                lu[c, j] = lu[piv, j]
                lu[piv, j] = tmp
            for j in range(m):
                tmp = out[c, j]
                out[c, j] = out[piv, j]
                out[piv, j] = tmp
        for i in range(c + 1, n):
            f = lu[i, c] / lu[c, c]
            if f != 0.0:
                for j in range(c, n):
                    lu[i, j] -= f * lu[c, j]
                for j in range(m):
                    out[i, j] -= f * out[c, j]
    for i in range(n - 1, -1, -1):
        for j in range(m):
            acc = out[i, j]
            for k in range(i + 1, n):
                acc -= lu[i, k] * out[k, j]
            out[i, j] = acc / lu[i, i]
    return True


@numba.njit(cache=True, error_model="numpy")
def _inv2(m, out):
    """``out = inv(m)`` of a 2 x 2 matrix; returns ``det(m)`` (``out`` is meaningless unless it is nonzero)."""
    det = m[0, 0] * m[1, 1] - m[0, 1] * m[1, 0]
    out[0, 0] = m[1, 1] / det
    out[0, 1] = -m[0, 1] / det
    out[1, 0] = -m[1, 0] / det
    out[1, 1] = m[0, 0] / det
    return det


@numba.njit(cache=True, error_model="numpy")
def _symmetrize(m):
    """Replace ``m`` by ``(m + m') / 2`` in place, so that round-off does not make a covariance asymmetric."""
    n = m.shape[0]
    for i in range(n):
        for j in range(i):
            avg = 0.5 * (m[i, j] + m[j, i])
            m[i, j] = avg
            m[j, i] = avg


@numba.njit(cache=True, error_model="numpy")
def _doubling_start(phi, hm, qd, r, a_k, g_k, q_k):
    """The doubling algorithm's start: ``A = Phi'``, ``G = H' R^-1 H``, ``Q = Qd``."""
    n = phi.shape[0]
    ri = np.empty((2, 2))
    _inv2(r, ri)
    for i in range(n):
        for j in range(n):
            a_k[i, j] = phi[j, i]
            q_k[i, j] = qd[i, j]
            acc = 0.0
            for p_ in range(2):
                for q in range(2):
                    acc += hm[p_, i] * ri[p_, q] * hm[q, j]
            g_k[i, j] = acc


@numba.njit(cache=True, error_model="numpy")
def _doubling_step(a_k, g_k, q_k, w, wa, wg, tmp, a_new):
    """One doubling of :func:`dare_doubling` in place; ``w, wa, wg, tmp, a_new`` are work space.

    Returns ``(change, size)``, the largest entry of the increment of ``Q``
    and of the new ``Q``; ``change`` is -1 if a matrix was singular.
    """
    n = a_k.shape[0]
    # W = I + G Q
    _matmul(g_k, q_k, w)
    for i in range(n):
        w[i, i] += 1.0
    if not _solve_general(w, a_k, wa):  # W^-1 A
        return -1.0, 0.0
    _matmul_bt(g_k, a_k, tmp)  # G A'
    if not _solve_general(w, tmp, wg):  # W^-1 G A'
        return -1.0, 0.0
    change = 0.0
    size = 0.0
    # Q+ = Q + A' Q W^-1 A
    _matmul(q_k, wa, tmp)
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += a_k[k, i] * tmp[k, j]
            a_new[i, j] = acc
    for i in range(n):
        for j in range(n):
            q_k[i, j] += a_new[i, j]
            change = max(change, abs(a_new[i, j]))
            size = max(size, abs(q_k[i, j]))
    # G+ = G + A W^-1 G A'
    _matmul(a_k, wg, tmp)
    for i in range(n):
        for j in range(n):
            g_k[i, j] += tmp[i, j]
    # A+ = A W^-1 A
    _matmul(a_k, wa, a_new)
    for i in range(n):
        for j in range(n):
            a_k[i, j] = a_new[i, j]
    _symmetrize(q_k)
    _symmetrize(g_k)
    return change, size


@numba.njit(cache=True, error_model="numpy")
def dare_doubling(phi, hm, qd, r, p_out):
    """Prediction covariance of the steady-state Kalman filter, by the structure-preserving doubling algorithm.

    Solves the discrete algebraic Riccati equation
    ``P = Phi P Phi' - Phi P H' (H P H' + R)^-1 H P Phi' + Qd``, written as
    ``X = A' X (I + G X)^-1 A + Q`` with ``A = Phi'``, ``G = H' R^-1 H``, by the
    iteration of Chu, Fan and Lin (2005)::

        A+ = A (I + G Q)^-1 A,   G+ = G + A (I + G Q)^-1 G A',   Q+ = Q + A' Q (I + G Q)^-1 A

    whose ``Q`` after ``k`` steps is the Riccati recursion's after ``2^k``
    steps from zero, so it converges quadratically.  Writes ``p_out``;
    returns the number of doublings, or -1 if it did not converge in 64
    (no stabilizing solution) or a matrix became singular.
    """
    n = phi.shape[0]
    a_k = np.empty((n, n))
    g_k = np.zeros((n, n))
    q_k = np.empty((n, n))
    _doubling_start(phi, hm, qd, r, a_k, g_k, q_k)
    w = np.empty((n, n))
    wa = np.empty((n, n))
    wg = np.empty((n, n))
    tmp = np.empty((n, n))
    a_new = np.empty((n, n))
    for it in range(64):
        change, size = _doubling_step(a_k, g_k, q_k, w, wa, wg, tmp, a_new)
        if change < 0.0 or not (size < np.inf):
            return -1
        if change <= 1e-15 * size:
            for i in range(n):
                for j in range(n):
                    p_out[i, j] = q_k[i, j]
            return it + 1
    return -1


class KernelModel(NamedTuple):
    """The continuous model ``dx/dt = A x + B T_m + w``, ``y = H x + v``, in scaled coordinates.

    Attributes
    ----------
    a, b : ndarray, shapes (nx, nx), (nx,)
        ``A`` and ``B``.
    gqg : ndarray, shape (nx, nx)
        Intensity of ``w``: ``E[w w'] = GQG' dt``.
    sig_tm2 : float
        Variance of the noise of the held ``T_m`` [Nm^2].
    hm, r : ndarray, shapes (2, nx), (2, 2)
        Measurement matrix and measurement noise covariance.
    """

    a: np.ndarray
    b: np.ndarray
    gqg: np.ndarray
    sig_tm2: float
    hm: np.ndarray
    r: np.ndarray


class NominalStep(NamedTuple):
    """The nominal step, its discretization and its steady state, in scaled coordinates.

    Attributes
    ----------
    h0 : float
        Nominal step [s].
    tol : float
        Relative tolerance of a nominal step.
    tt : ndarray, shape (4, nx + 1, nx)
        :func:`taylor_terms` of the nominal step.
    phi, qd : ndarray, shape (nx, nx)
        Transition and process noise covariance at ``h0``.
    k : ndarray, shape (nx, 2)
        Steady-state gain.
    p_post : ndarray, shape (nx, nx)
        Steady-state filtered covariance.
    s : ndarray, shape (2, 2)
        Steady-state innovation covariance.
    """

    h0: float
    tol: float
    tt: np.ndarray
    phi: np.ndarray
    qd: np.ndarray
    k: np.ndarray
    p_post: np.ndarray
    s: np.ndarray


class FilterOutput(NamedTuple):
    """What a forward pass writes besides the smoother's store.

    Attributes
    ----------
    sel : ndarray of int64, shape (3,)
        The states written to ``out``.
    scale : ndarray, shape (3,)
        The factors that unscale them.
    out : ndarray, shape (3, m)
        The states ``sel`` at every sample, unscaled.
    stats : ndarray, shape (5,)
        In the order of :data:`STATS`: steps with the full covariance
        recursion, exact discretizations computed, sum of ``e' S^-1 e``, sum
        of ``log det S`` over the measurement updates, number of updates (on
        a breakdown: the sample where it happened).
    p_last : ndarray, shape (nx, nx)
        The filtered covariance at the last sample (scaled).
    """

    sel: np.ndarray
    scale: np.ndarray
    out: np.ndarray
    stats: np.ndarray
    p_last: np.ndarray


class SmootherStore(NamedTuple):
    """What the forward pass keeps for :func:`rts_backward` (empty arrays when not smoothing).

    Attributes
    ----------
    xf : ndarray, shape (m, nx)
        The filtered states (scaled).
    flags : ndarray of int8, shape (m,)
        1 where the step into that sample ran the full recursion; its
        smoother gain and prediction are then the next entries of ``gbuf``
        and ``xpbuf``.
    gbuf, xpbuf : ndarray, shapes (cap, nx, nx), (cap, nx)
        The non-steady smoother gains and predictions; the forward pass
        returns them grown as needed.
    """

    xf: np.ndarray
    flags: np.ndarray
    gbuf: np.ndarray
    xpbuf: np.ndarray


class _FullWork(NamedTuple):
    """Work arrays of a step of the full recursion."""

    pp: np.ndarray  # P-, (nx, nx)
    tmp: np.ndarray  # (nx, nx); Phi P+ after the covariance prediction
    tmp2: np.ndarray  # (nx, nx)
    ikh: np.ndarray  # I - K H, (nx, nx)
    lwork: np.ndarray  # Cholesky factor, (nx, nx)
    k_gain: np.ndarray  # K, (nx, 2)
    pht: np.ndarray  # P- H', (nx, 2)
    s: np.ndarray  # S, (2, 2)
    si: np.ndarray  # S^-1, (2, 2)


class _LocalStep(NamedTuple):
    """The discretization of the last off-nominal step, reused within the tolerance of it."""

    mm: np.ndarray  # [[A, B], [0, 0]], (nx + 1, nx + 1)
    phi: np.ndarray  # (nx, nx)
    gam: np.ndarray  # (nx,)
    qd: np.ndarray  # (nx, nx)
    tt: np.ndarray  # (4, nx + 1, nx)
    h: np.ndarray  # [its step (-1 before the first), 1 once computed], (2,)


@numba.njit(cache=True, error_model="numpy")
def _work_arrays(model, x0, p0):
    """``(work, local, x, ppost, xpred)``: work arrays, and the state ``[x0; T_m]`` and covariance to start from."""
    n = NX
    x = np.zeros(n + 1)
    x[:n] = x0
    mm = np.zeros((n + 1, n + 1))
    for i in range(n):
        for j in range(n):
            mm[i, j] = model.a[i, j]
        mm[i, n] = model.b[i]
    local = _LocalStep(mm, np.empty((n, n)), np.empty(n), np.empty((n, n)), np.empty((4, n + 1, n)),
                       np.array([-1.0, 0.0]))  # fmt: skip
    work = _FullWork(np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.empty((n, n)), np.zeros((n, n)),
                     np.empty((n, 2)), np.empty((n, 2)), np.empty((2, 2)), np.empty((2, 2)))  # fmt: skip
    return work, local, x, p0.copy(), np.empty(n)


@numba.njit(cache=True, error_model="numpy")
def _innovation(hm, xpred, z0, z1):
    """``z - H x_pred`` of the measurements ``(z0, z1)``."""
    e0 = z0
    e1 = z1
    for i in range(NX):
        e0 -= hm[0, i] * xpred[i]
        e1 -= hm[1, i] * xpred[i]
    return e0, e1


@numba.njit(cache=True, error_model="numpy")
def _apply_gain(x, xpred, k_gain, e0, e1):
    """The measurement update of the state, ``x = x_pred + K e``."""
    for i in range(NX):
        x[i] = xpred[i] + k_gain[i, 0] * e0 + k_gain[i, 1] * e1


@numba.njit(cache=True, inline="always", error_model="numpy")
def _quad(e0, e1, a00, a01, a10, a11):
    """``e' S^-1 e`` with ``S^-1 = [[a00, a01], [a10, a11]]``."""
    return e0 * (a00 * e0 + a01 * e1) + e1 * (a10 * e0 + a11 * e1)


@numba.njit(cache=True, error_model="numpy")
def _discretization(h, nominal_step, nominal, model, local, stats):
    """``(Phi, Qd, Taylor terms, reference step)`` for a step ``h``: the nominal ones, else the local ones.

    The local discretization is computed anew (and counted in ``stats[1]``)
    unless the last one is within the tolerance of ``h``.
    """
    if nominal_step:
        return nominal.phi, nominal.qd, nominal.tt, nominal.h0
    h1 = local.h[0]
    if not (local.h[1] > 0.0 and abs(h - h1) <= nominal.tol * h1):
        discretize_exact(model.a, model.b, model.gqg, model.sig_tm2, h, local.phi, local.gam, local.qd)
        taylor_terms(local.phi, local.gam, local.mm, local.tt)
        local.h[0] = h
        local.h[1] = 1.0
        stats[1] += 1.0
    return local.phi, local.qd, local.tt, local.h[0]


@numba.njit(cache=True, error_model="numpy")
def _covariance_prediction(phi, qd, ppost, w):
    """``P- = Phi P+ Phi' + Qd`` into ``w.pp``, symmetrised; leaves ``Phi P+`` in ``w.tmp``."""
    n = NX
    _matmul(phi, ppost, w.tmp)
    _matmul_bt(w.tmp, phi, w.pp)
    for i in range(n):
        for j in range(n):
            w.pp[i, j] += qd[i, j]
    _symmetrize(w.pp)


@numba.njit(cache=True, error_model="numpy")
def _keep_smoother_step(w, xpred, gbuf, xpbuf, count):
    """Append the smoother gain ``G = P+ Phi' inv(P-)`` and the prediction to the (grown) buffers.

    Needs :func:`_covariance_prediction` just before.  Returns ``(gbuf, xpbuf,
    count)``, ``count`` the entries now in the buffers, or -1 if ``P-`` is
    not positive definite.
    """
    n = NX
    # G' = inv(P-) (Phi P+), with w.tmp = Phi P+
    if not _chol_solve(w.pp, w.tmp, w.lwork, w.tmp2):
        return gbuf, xpbuf, -1
    if count == gbuf.shape[0]:
        bigger = np.empty((2 * count + 16, n, n))
        biggerx = np.empty((2 * count + 16, n))
        for c in range(count):
            for i in range(n):
                biggerx[c, i] = xpbuf[c, i]
                for j in range(n):
                    bigger[c, i, j] = gbuf[c, i, j]
        gbuf = bigger
        xpbuf = biggerx
    for i in range(n):
        for j in range(n):
            gbuf[count, i, j] = w.tmp2[j, i]
        xpbuf[count, i] = xpred[i]
    return gbuf, xpbuf, count + 1


@numba.njit(cache=True, error_model="numpy")
def _gain(hm, r, w):
    """``S = H P- H' + R`` and ``K = P- H' S^-1`` into ``w.s``, ``w.si``, ``w.k_gain``; returns ``det S``.

    ``K`` is not computed when ``det S`` is not positive.
    """
    n = NX
    _matmul_bt(w.pp, hm, w.pht)
    for i in range(2):
        for j in range(2):
            acc = r[i, j]
            for q in range(n):
                acc += hm[i, q] * w.pht[q, j]
            w.s[i, j] = acc
    det = _inv2(w.s, w.si)
    if det > 0.0:
        _matmul(w.pht, w.si, w.k_gain)
    return det


@numba.njit(cache=True, error_model="numpy")
def _joseph_update(hm, r, w, ppost):
    """``P+ = (I - K H) P- (I - K H)' + K R K'`` into ``ppost``, symmetrised."""
    n = NX
    k_gain = w.k_gain
    for i in range(n):
        for j in range(n):
            w.ikh[i, j] = (1.0 if i == j else 0.0) - k_gain[i, 0] * hm[0, j] - k_gain[i, 1] * hm[1, j]
    _matmul(w.ikh, w.pp, w.tmp)
    _matmul_bt(w.tmp, w.ikh, w.tmp2)
    for i in range(n):
        for j in range(n):
            kr = 0.0
            for p_ in range(2):
                for q in range(2):
                    kr += k_gain[i, p_] * r[p_, q] * k_gain[j, q]
            ppost[i, j] = w.tmp2[i, j] + kr
    _symmetrize(ppost)


@numba.njit(cache=True, error_model="numpy")
def _gain_converged(k_gain, kss, bound):
    """Whether every entry of ``K`` is within ``bound`` of the steady-state gain's."""
    diff = 0.0
    for i in range(NX):
        for j in range(2):
            if abs(k_gain[i, j] - kss[i, j]) > diff:
                diff = abs(k_gain[i, j] - kss[i, j])
    return diff <= bound


@numba.njit(cache=True, inline="always", error_model="numpy")
def _write_sample(k, x, out, sel, scale, smooth, xf, flags, full):
    """Sample ``k``: the states ``sel`` to ``out`` (unscaled); if ``smooth``, ``x`` to ``xf``, ``full`` to ``flags``."""
    for c in range(3):
        out[c, k] = x[sel[c]] * scale[c]
    if smooth:
        for i in range(NX):
            xf[k, i] = x[i]
        flags[k] = full


@numba.njit(cache=True, error_model="numpy")
def _pass_constants(nominal, conv_tol):
    """``(si00, si01, si11, log det S, bound, tiny)`` of a pass.

    The entries of the steady-state ``S^-1`` and its log-determinant, the
    bound on the gain difference of convergence, and the difference of a
    step from the nominal one below which it counts as nominal exactly.
    """
    si = np.empty((2, 2))
    logdet_ss = math.log(_inv2(nominal.s, si))
    kmax = 0.0
    for i in range(NX):
        for j in range(2):
            if abs(nominal.k[i, j]) > kmax:
                kmax = abs(nominal.k[i, j])
    return si[0, 0], si[0, 1], si[1, 1], logdet_ss, conv_tol * kmax, 1e-12 * nominal.h0


@numba.njit(cache=True, error_model="numpy")
def _full_step(h, nominal_step, x, xpred, ppost, z0, z1, model, nominal, local, work, stats, tiny, smooth,
               gbuf, xpbuf, count):  # fmt: skip
    """A step of the full recursion: prediction, covariance, smoother gain (if ``smooth``), Joseph update.

    Updates ``x``, ``xpred`` and ``ppost`` in place.  Returns ``(gbuf, xpbuf,
    count, e0, e1, det)``: the smoother's buffers and entries
    (:func:`_keep_smoother_step`; ``count`` -1 if ``P-`` is not positive
    definite), the innovation and ``det S`` (not positive: a breakdown).  On
    a breakdown nothing more is computed.
    """
    phi, qd, tt, href = _discretization(h, nominal_step, nominal, model, local, stats)
    _predict(x, h - href, tt, tiny, xpred)
    e0, e1 = _innovation(model.hm, xpred, z0, z1)
    stats[0] += 1.0
    _covariance_prediction(phi, qd, ppost, work)
    if smooth:
        gbuf, xpbuf, count = _keep_smoother_step(work, xpred, gbuf, xpbuf, count)
        if count < 0:
            return gbuf, xpbuf, count, e0, e1, 0.0
    det = _gain(model.hm, model.r, work)
    if det > 0.0:
        _apply_gain(x, xpred, work.k_gain, e0, e1)
        _joseph_update(model.hm, model.r, work, ppost)
    return gbuf, xpbuf, count, e0, e1, det


@numba.njit(cache=True, nogil=True, error_model="numpy")
def kalman_forward(signals, model, nominal, start, conv_tol, lik_start, output, store):
    """One forward pass of the Kalman filter over a segment (no restarts inside).

    Parameters
    ----------
    signals : (t, y1, y2, tm), ndarrays of shape (m,)
        Sample times [s], wheel velocity [rad/s], torsion bar torque [Nm], motor
        torque at the motor shaft [Nm] (held from each sample to the next).
    model, nominal : KernelModel, NominalStep
    start : (x0, p0), ndarrays of shapes (nx,), (nx, nx)
        Initial state and covariance, at ``t[0]``.
    conv_tol : float
        Relative gain difference below which the steady-state gain is taken on nominal steps.
    lik_start : int
        First sample whose innovation counts in the likelihood sums (the start-up transient left out).
    output : FilterOutput
        Written: the estimates, the statistics, the last covariance.
    store : SmootherStore
        Written if ``store.flags`` has an entry a sample (smoothing); empty arrays otherwise.

    Returns
    -------
    (gbuf, xpbuf, count)
        ``store.gbuf``, ``store.xpbuf`` (possibly reallocated) and the entries written to them; ``count`` is
        -1 (-2) if the predicted (innovation) covariance is no longer positive definite, -3 if not :data:`NX` states.
    """
    # locals, not tuple fields, on the steady-state path: a field would be reference-counted at every sample
    (t, y1, y2, tm), (x0, p0) = signals, start
    hm, h0, tol, tt0, kss = model.hm, nominal.h0, nominal.tol, nominal.tt, nominal.k
    out, sel, scale, stats = output.out, output.sel, output.scale, output.stats
    xf, flags, gbuf, xpbuf = store
    n, mlen = NX, t.shape[0]
    smooth = flags.shape[0] == mlen and mlen > 0
    if x0.shape[0] != n:
        return gbuf, xpbuf, -3
    stats[:] = 0.0
    if mlen == 0:
        return gbuf, xpbuf, 0
    work, local, x, ppost, xpred = _work_arrays(model, x0, p0)  # x = [state; T_m of the step]
    si00, si01, si11, logdet_ss, converged, tiny = _pass_constants(nominal, conv_tol)
    count, steady, quad, logdet, nsteady = 0, False, 0.0, 0.0, 0
    _write_sample(0, x, out, sel, scale, smooth, xf, flags, 0)
    for k in range(1, mlen):
        h = t[k] - t[k - 1]
        nominal_step = abs(h - h0) <= tol * h0
        x[n] = tm[k - 1]
        on_steady_path = steady and nominal_step
        if on_steady_path:  # constant gain, no covariance arithmetic
            _predict(x, h - h0, tt0, tiny, xpred)
            e0, e1 = y1[k], y2[k]
            for i in range(n):
                e0 -= hm[0, i] * xpred[i]
                e1 -= hm[1, i] * xpred[i]
            for i in range(n):
                x[i] = xpred[i] + kss[i, 0] * e0 + kss[i, 1] * e1
            if k >= lik_start:
                quad += _quad(e0, e1, si00, si01, si01, si11)
                nsteady += 1
        else:
            steady = False  # it was not, or this step is off nominal
            gbuf, xpbuf, count, e0, e1, det = _full_step(h, nominal_step, x, xpred, ppost, y1[k], y2[k], model, nominal,
                                                         local, work, stats, tiny, smooth, gbuf, xpbuf, count)
            if count < 0 or not det > 0.0:
                stats[4] = k
                return gbuf, xpbuf, -1 if count < 0 else -2
            if k >= lik_start:
                quad += _quad(e0, e1, work.si[0, 0], work.si[0, 1], work.si[1, 0], work.si[1, 1])
                logdet += math.log(det)
            if nominal_step and _gain_converged(work.k_gain, kss, converged):
                steady = True
                ppost[:, :] = nominal.p_post
        for c in range(3):
            out[c, k] = x[sel[c]] * scale[c]
        if smooth:
            for i in range(n):
                xf[k, i] = x[i]
            flags[k] = 0 if on_steady_path else 1
    stats[2], stats[3], stats[4] = quad, logdet + nsteady * logdet_ss, mlen - max(lik_start, 1)
    output.p_last[:, :] = ppost
    return gbuf, xpbuf, count


@numba.njit(cache=True, nogil=True, error_model="numpy")
def rts_backward(t, tm, nominal, store, count, gss_t, output):
    """Rauch-Tung-Striebel pass over a segment: writes the smoothed states ``output.sel`` to ``output.out``.

    ``x_s[k] = x_f[k] + G_k (x_s[k+1] - x_p[k+1])``.  Where ``store.flags[k+1]``
    is 0 the step was a steady-state one: ``G_k`` is the steady-state gain
    (passed transposed, ``gss_t``) and the prediction ``x_p[k+1]`` is
    recomputed from ``x_f[k]`` as the forward pass made it; where it is 1
    both are the next entries of ``store.gbuf`` and ``store.xpbuf`` (``count``
    of them), taken from the end.  ``store`` and ``output`` as in
    :func:`kalman_forward` (the estimates unscaled).
    """
    xf, flags, gbuf, xpbuf = store
    sel, scale, out = output.sel, output.scale, output.out
    h0, tt0 = nominal.h0, nominal.tt
    mlen = xf.shape[0]
    n = NX
    if mlen == 0:
        return
    tiny = 1e-12 * h0
    j = count - 1
    xs = np.empty(n)
    for i in range(n):
        xs[i] = xf[mlen - 1, i]
    v = np.empty(n + 1)
    xp = np.empty(n)
    d = np.empty(n)
    nxt = np.empty(n)
    for c in range(3):
        out[c, mlen - 1] = xs[sel[c]] * scale[c]
    for k in range(mlen - 2, -1, -1):
        if flags[k + 1] != 0:
            for i in range(n):
                d[i] = xs[i] - xpbuf[j, i]
            for i in range(n):
                acc = xf[k, i]
                for q in range(n):
                    acc += gbuf[j, i, q] * d[q]
                nxt[i] = acc
            j -= 1
        else:
            for i in range(n):
                v[i] = xf[k, i]
            v[n] = tm[k]
            _predict(v, t[k + 1] - t[k] - h0, tt0, tiny, xp)
            for i in range(n):
                d[i] = xs[i] - xp[i]
            for i in range(n):
                nxt[i] = xf[k, i]
            for q in range(n):
                dq = d[q]
                for i in range(n):
                    nxt[i] += gss_t[q, i] * dq
        for i in range(n):
            xs[i] = nxt[i]
        for c in range(3):
            out[c, k] = xs[sel[c]] * scale[c]
