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


@numba.njit(cache=True, error_model="numpy", inline="always")
def predict_fixed(v, dh, tt, tiny, out, n):
    """``out = sum_j dh^j tt[j]' v`` with ``v = [x; u]`` for ``n`` states (see :func:`taylor_terms`); ``|dh| <= tiny``
    counts as 0.  Inlined where ``n`` is a constant, so that its loops unroll."""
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
def _predict(v, dh, tt, tiny, out):
    """:func:`predict_fixed` for the :data:`NX` states."""
    predict_fixed(v, dh, tt, tiny, out, NX)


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
    ri = np.empty((2, 2))
    det = r[0, 0] * r[1, 1] - r[0, 1] * r[1, 0]
    ri[0, 0] = r[1, 1] / det
    ri[0, 1] = -r[0, 1] / det
    ri[1, 0] = -r[1, 0] / det
    ri[1, 1] = r[0, 0] / det
    for i in range(n):
        for j in range(n):
            a_k[i, j] = phi[j, i]
            q_k[i, j] = qd[i, j]
            acc = 0.0
            for p_ in range(2):
                for q in range(2):
                    acc += hm[p_, i] * ri[p_, q] * hm[q, j]
            g_k[i, j] = acc
    w = np.empty((n, n))
    wa = np.empty((n, n))
    wg = np.empty((n, n))
    tmp = np.empty((n, n))
    a_new = np.empty((n, n))
    for it in range(64):
        # W = I + G Q
        _matmul(g_k, q_k, w)
        for i in range(n):
            w[i, i] += 1.0
        if not _solve_general(w, a_k, wa):  # W^-1 A
            return -1
        _matmul_bt(g_k, a_k, tmp)  # G A'
        if not _solve_general(w, tmp, wg):  # W^-1 G A'
            return -1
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
        # keep the iterates symmetric
        for i in range(n):
            for j in range(i):
                v = 0.5 * (q_k[i, j] + q_k[j, i])
                q_k[i, j] = v
                q_k[j, i] = v
                v = 0.5 * (g_k[i, j] + g_k[j, i])
                g_k[i, j] = v
                g_k[j, i] = v
        if not (size < np.inf):
            return -1
        if change <= 1e-15 * size:
            for i in range(n):
                for j in range(n):
                    p_out[i, j] = q_k[i, j]
            return it + 1
    return -1


# One loop with its arrays as plain arguments, on purpose: written as step functions taking tuples of
# arrays, the full covariance recursion (after a restart, off the nominal step, and every pass of the
# noise fit) ran twice as slowly, and the fit of the process noise 1.5 times as slowly.
@numba.njit(cache=True, nogil=True, error_model="numpy")
def kalman_forward(t, y1, y2, tm, a, b, gqg, sig_tm2, hm, r, h0, tol, tt0, phi0, qd0, kss, pss_post, sss,
                   x0, p0, conv_tol, sel, scale, smooth, out, xf, flags, gbuf, xpbuf, stats, p_last, lik_start,
                   x_last, steady0, nis, nis_window):
    """One forward pass of the Kalman filter over a segment (no restarts inside).

    Parameters
    ----------
    t, y1, y2, tm : ndarray, shape (m,)
        Sample times [s], wheel velocity [rad/s], torsion bar torque [Nm],
        motor torque at the motor shaft [Nm] (held from each sample to the next).
    a, b, gqg : ndarray, shapes (nx, nx), (nx,), (nx, nx)
        Continuous model ``dx/dt = A x + B T_m + w``, ``E[w w'] = GQG' dt``.
    sig_tm2 : float
        Variance of the noise of ``T_m`` [Nm^2].
    hm, r : ndarray, shapes (2, nx), (2, 2)
        Measurement matrix and measurement noise covariance.
    h0, tol : float
        Nominal step [s] and the relative tolerance of a nominal step.
    tt0 : ndarray, shape (4, nx + 1, nx)
        :func:`taylor_terms` of the nominal step.
    phi0, qd0, kss, pss_post, sss : ndarray
        Transition and process noise at ``h0``, and its steady state: gain
        (nx, 2), filtered covariance, innovation covariance (2, 2).
    x0, p0 : ndarray, shapes (nx,), (nx, nx)
        Initial state and covariance, at ``t[0]``.
    conv_tol : float
        Relative gain difference below which the filter switches to the
        steady-state gain on nominal steps.
    sel : ndarray of int64, shape (3,); scale : ndarray, shape (3,)
        The states written to ``out`` and the factors that unscale them.
    smooth : bool
        Also keep what the smoother needs (``xf``, ``flags``, ``gbuf``, ``xpbuf``).
    out : ndarray, shape (3, m)
        Output: the filtered states ``sel``, unscaled.
    xf : ndarray, shape (m, nx)
        Output, if ``smooth``: the filtered states (scaled).
    flags : ndarray of int8, shape (m,)
        Output, if ``smooth``: 1 where the step into that sample ran the full
        recursion; its smoother gain and prediction are then the next entries
        of ``gbuf`` and ``xpbuf``.
    gbuf, xpbuf : ndarray, shapes (cap, nx, nx), (cap, nx)
        Buffers for the non-steady smoother gains and predictions; grown as needed.
    stats : ndarray, shape (5,)
        Output, in the order of :data:`STATS`: steps with the full covariance
        recursion, exact discretizations computed, sum of ``e' S^-1 e``, sum
        of ``log det S`` over the measurement updates, number of updates (on
        a breakdown: the sample where it happened).
    p_last : ndarray, shape (nx, nx)
        Output: the filtered covariance at the last sample.
    lik_start : int
        First sample whose innovation counts in the likelihood sums of
        ``stats`` (to leave out the start-up transient).
    x_last : ndarray, shape (nx,)
        Output: the filtered state at the last sample (scaled), with
        ``p_last`` what a pass over the samples that follow starts from.
    steady0 : bool
        Start on the steady-state gain (``p0`` must then be ``pss_post``):
        a pass that continues one that ended on it (``p_last`` equal to
        ``pss_post``), so that the two give what one pass over both would.
    nis : ndarray, shape (2, w)
        Output (added to): the normalised innovation squared of each
        channel, ``e_i^2 / S_ii``, summed over consecutive windows of
        ``nis_window`` updates (window ``j`` holds the updates
        ``1 + j nis_window ..``); updates past the last window are not
        counted.  Shape (2, 0) to leave it out.
    nis_window : int
        Updates per window of ``nis`` (positive).

    Returns
    -------
    gbuf, xpbuf : ndarray
        The (possibly reallocated) buffers.
    count : int
        Number of entries written to them; -1 if the predicted and -2 if the
        innovation covariance lost positive definiteness (numerical
        breakdown), -3 if the arrays do not have :data:`NX` states.
    """
    n = NX
    if x0.shape[0] != n:
        return gbuf, xpbuf, -3
    mlen = t.shape[0]
    for i in range(stats.shape[0]):
        stats[i] = 0.0
    if mlen == 0:
        return gbuf, xpbuf, 0
    tiny = 1e-12 * h0
    mm = np.zeros((n + 1, n + 1))
    for i in range(n):
        for j in range(n):
            mm[i, j] = a[i, j]
        mm[i, n] = b[i]
    # local (off-nominal) discretization, computed on demand
    phi1 = np.empty((n, n))
    gam1 = np.empty(n)
    qd1 = np.empty((n, n))
    tt1 = np.empty((4, n + 1, n))
    h1 = -1.0
    have1 = False
    x = np.zeros(n + 1)  # [state; T_m of the step]
    pp = np.empty((n, n))
    ppost = np.empty((n, n))
    for i in range(n):
        x[i] = x0[i]
        for j in range(n):
            ppost[i, j] = p0[i, j]
    tmp = np.empty((n, n))
    tmp2 = np.empty((n, n))
    ikh = np.empty((n, n))
    k_gain = np.empty((n, 2))
    pht = np.empty((n, 2))
    s = np.empty((2, 2))
    si = np.empty((2, 2))
    lwork = np.zeros((n, n))
    xpred = np.empty(n)
    count = 0
    steady = steady0
    det_ss = sss[0, 0] * sss[1, 1] - sss[0, 1] * sss[1, 0]
    si00 = sss[1, 1] / det_ss
    si01 = -sss[0, 1] / det_ss
    si11 = sss[0, 0] / det_ss
    logdet_ss = math.log(det_ss)
    kmax = 0.0
    for i in range(n):
        for j in range(2):
            if abs(kss[i, j]) > kmax:
                kmax = abs(kss[i, j])
    quad = 0.0
    logdet = 0.0
    nsteady = 0
    inv0_ss = 1.0 / sss[0, 0]
    inv1_ss = 1.0 / sss[1, 1]
    nwin = nis.shape[1]
    win = 0
    in_win = 0
    for c in range(3):
        out[c, 0] = x[sel[c]] * scale[c]
    if smooth:
        for i in range(n):
            xf[0, i] = x[i]
        flags[0] = 0
    for k in range(1, mlen):
        h = t[k] - t[k - 1]
        nominal = abs(h - h0) <= tol * h0
        if steady and nominal:
            # steady state: prediction, innovation, constant gain
            x[n] = tm[k - 1]
            _predict(x, h - h0, tt0, tiny, xpred)
            e0 = y1[k]
            e1 = y2[k]
            for i in range(n):
                e0 -= hm[0, i] * xpred[i]
                e1 -= hm[1, i] * xpred[i]
            for i in range(n):
                x[i] = xpred[i] + kss[i, 0] * e0 + kss[i, 1] * e1
            if k >= lik_start:
                quad += e0 * (si00 * e0 + si01 * e1) + e1 * (si01 * e0 + si11 * e1)
                nsteady += 1
            if win < nwin:
                nis[0, win] += e0 * e0 * inv0_ss
                nis[1, win] += e1 * e1 * inv1_ss
                in_win += 1
                if in_win == nis_window:
                    win += 1
                    in_win = 0
            if smooth:
                flags[k] = 0
        else:
            if nominal:
                phic = phi0
                qdc = qd0
                ttc = tt0
                href = h0
            else:
                steady = False
                if not (have1 and abs(h - h1) <= tol * h1):
                    discretize_exact(a, b, gqg, sig_tm2, h, phi1, gam1, qd1)
                    taylor_terms(phi1, gam1, mm, tt1)
                    h1 = h
                    have1 = True
                    stats[1] += 1.0
                phic = phi1
                qdc = qd1
                ttc = tt1
                href = h1
            x[n] = tm[k - 1]
            _predict(x, h - href, ttc, tiny, xpred)
            e0 = y1[k]
            e1 = y2[k]
            for i in range(n):
                e0 -= hm[0, i] * xpred[i]
                e1 -= hm[1, i] * xpred[i]
            stats[0] += 1.0
            # P- = Phi P+ Phi' + Qd
            _matmul(phic, ppost, tmp)
            _matmul_bt(tmp, phic, pp)
            for i in range(n):
                for j in range(n):
                    pp[i, j] += qdc[i, j]
            for i in range(n):
                for j in range(i):
                    avg = 0.5 * (pp[i, j] + pp[j, i])
                    pp[i, j] = avg
                    pp[j, i] = avg
            if smooth:
                # G = P+ Phi' inv(P-), i.e. G' = inv(P-) (Phi P+), with tmp = Phi P+
                if not _chol_solve(pp, tmp, lwork, tmp2):
                    stats[4] = k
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
                        gbuf[count, i, j] = tmp2[j, i]
                    xpbuf[count, i] = xpred[i]
                count += 1
                flags[k] = 1
            # S = H P- H' + R,  K = P- H' S^-1
            _matmul_bt(pp, hm, pht)
            for i in range(2):
                for j in range(2):
                    acc = r[i, j]
                    for q in range(n):
                        acc += hm[i, q] * pht[q, j]
                    s[i, j] = acc
            det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
            if not det > 0.0:
                stats[4] = k
                return gbuf, xpbuf, -2
            si[0, 0] = s[1, 1] / det
            si[0, 1] = -s[0, 1] / det
            si[1, 0] = -s[1, 0] / det
            si[1, 1] = s[0, 0] / det
            _matmul(pht, si, k_gain)
            for i in range(n):
                x[i] = xpred[i] + k_gain[i, 0] * e0 + k_gain[i, 1] * e1
            if k >= lik_start:
                quad += e0 * (si[0, 0] * e0 + si[0, 1] * e1) + e1 * (si[1, 0] * e0 + si[1, 1] * e1)
                logdet += math.log(det)
            if win < nwin:
                nis[0, win] += e0 * e0 / s[0, 0]
                nis[1, win] += e1 * e1 / s[1, 1]
                in_win += 1
                if in_win == nis_window:
                    win += 1
                    in_win = 0
            # Joseph form: P+ = (I - K H) P- (I - K H)' + K R K'
            for i in range(n):
                for j in range(n):
                    ikh[i, j] = (1.0 if i == j else 0.0) - k_gain[i, 0] * hm[0, j] - k_gain[i, 1] * hm[1, j]
            _matmul(ikh, pp, tmp)
            _matmul_bt(tmp, ikh, tmp2)
            for i in range(n):
                for j in range(n):
                    kr = 0.0
                    for p_ in range(2):
                        for q in range(2):
                            kr += k_gain[i, p_] * r[p_, q] * k_gain[j, q]
                    ppost[i, j] = tmp2[i, j] + kr
            for i in range(n):
                for j in range(i):
                    avg = 0.5 * (ppost[i, j] + ppost[j, i])
                    ppost[i, j] = avg
                    ppost[j, i] = avg
            if nominal:
                diff = 0.0
                for i in range(n):
                    for j in range(2):
                        if abs(k_gain[i, j] - kss[i, j]) > diff:
                            diff = abs(k_gain[i, j] - kss[i, j])
                if diff <= conv_tol * kmax:
                    steady = True
                    for i in range(n):
                        for j in range(n):
                            ppost[i, j] = pss_post[i, j]
        for c in range(3):
            out[c, k] = x[sel[c]] * scale[c]
        if smooth:
            for i in range(n):
                xf[k, i] = x[i]
    stats[2] = quad
    stats[3] = logdet + nsteady * logdet_ss
    stats[4] = mlen - max(lik_start, 1)
    for i in range(n):
        x_last[i] = x[i]
        for j in range(n):
            p_last[i, j] = ppost[i, j]
    return gbuf, xpbuf, count


@numba.njit(cache=True, nogil=True, error_model="numpy")
def rts_backward(t, tm, h0, tt0, xf, flags, gbuf, xpbuf, count, gss_t, sel, scale, out, xs_first):
    """Rauch-Tung-Striebel pass over a segment: writes the smoothed states ``sel`` to ``out``.

    ``x_s[k] = x_f[k] + G_k (x_s[k+1] - x_p[k+1])``.  Where ``flags[k+1]`` is 0
    the step was a steady-state one: ``G_k`` is the steady-state gain (passed
    transposed, ``gss_t``) and the prediction ``x_p[k+1]`` is recomputed from ``x_f[k]`` as the
    forward pass made it; where it is 1 both are the next entries of
    ``gbuf`` and ``xpbuf``, taken from the end.  ``out`` as in
    :func:`kalman_forward` (unscaled); ``xs_first`` (nx,), output: the
    smoothed state at the first sample (scaled), with which a pass over the
    samples before it starts (in place of their last filtered state).
    """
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
    for i in range(n):
        xs_first[i] = xs[i]
