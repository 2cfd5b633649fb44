"""Compiled loops of the Kalman filter and smoother over measurements on clocks of their own.

The model is that of :mod:`epslog.observers.kalman` (``n`` states: the seven
of :data:`~epslog.observers.kalman.STATES`, and the steering-wheel angle as
an eighth where ``y1`` is an angle); the driver is
:mod:`epslog.observers.kalman_events`, the derivation ``docs/kalman.md``
("Inputs on their own clocks").  The pass walks the union of four sorted
clocks: the output instants (the log's time base), the samples of ``y1``,
the samples of ``y2`` and the samples of the input ``T_m``:

* between two instants the state is predicted over the actual step with
  ``T_m`` held at its last sample (as the ECU holds it);
* at a sample of ``y1`` or ``y2`` (or both at once) the covariance is
  propagated from the previous measurement and the channels measured
  there are taken in (a scalar or a 2 x 2 update);
* at an output instant the state is written out; at a sample of ``T_m``
  the held input changes.

Steady state: the measurement instants of CAN messages repeat with a
period (``L`` measurement instants a cycle, each with its channels and its
step from the one before, the *slots*), and the gains converge to a
periodic solution of the Riccati recursion.  The driver solves it
(:func:`periodic_steady_state`); the pass follows the slots, and on a
measurement whose channels and step (within ``tol``) are those of the
next slot it uses the slot's gain once its own gain has converged to it,
as the single-rate pass does with its one steady-state gain.  Anything
else (a lost or extra message, a step out of tolerance) runs the full
recursion until the slots are found again.

Steps of any length: the state prediction over a step ``h`` uses the
Taylor terms (:func:`~epslog.observers.kalman_kernels.taylor_terms`) of
the nearest of a geometric ladder of reference steps (ratio ``r``, so the
step is within ``(1 - r) / 2`` of its rung), computed on first use, and the
cubic Taylor series of the remainder: exact to ``((A h)(1 - r)/2)^4 / 24``.
Off the slots, the covariance uses the rung's discretization.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from .kalman_kernels import _chol_solve, _matmul, _matmul_bt, discretize_exact, predict_fixed, taylor_terms

#: Rungs of the ladder the pass keeps at hand: a schedule's few steps, each on one rung or (jittered across the
#: middle between two) on two.
RUNG_CACHE = 8
#: Entries of the ``stats`` array written by :func:`kalman_events`.
EVENT_STATS = ("full_steps", "rungs", "quad", "logdet", "components", "breakdown_at")


@numba.njit(cache=True, error_model="numpy", inline="always")
def _predict_n(v, dh, tt, tiny, out):
    """:func:`~.kalman_kernels.predict_fixed` for ``out.shape[0]`` states, the seven and eight of the two models
    with constant bounds."""
    n = out.shape[0]
    if n == 7:
        predict_fixed(v, dh, tt, tiny, out, 7)
    elif n == 8:
        predict_fixed(v, dh, tt, tiny, out, 8)
    else:
        predict_fixed(v, dh, tt, tiny, out, n)


@numba.njit(cache=True, error_model="numpy")
def _rung(h, tab_h, log_top, log_ratio):
    """The rung of the ladder nearest to the step ``h`` (clamped to the ladder)."""
    nb = tab_h.shape[0]
    if not h > 0.0:
        return nb - 1
    b = int(round((math.log(h) - log_top) / log_ratio))
    if b < 0:
        return 0
    if b >= nb:
        return nb - 1
    return b


@numba.njit(cache=True, error_model="numpy")
def _lookup_rung(dt, state, cache_b, cache_h, tol_rung, a, bm, gqg, sig_u2, mm, tab_h, log_top, log_ratio,
                 tab_tt, tab_phi, tab_qd, tab_have):
    """The rung of a step ``dt`` that is none of the few cached: the ladder's (computed on first use), cached in
    place of the oldest.  ``state`` holds the next cache slot to replace and the rungs computed."""
    b = _rung(dt, tab_h, log_top, log_ratio)
    if _ensure_rung(b, a, bm, gqg, sig_u2, mm, tab_h, tab_tt, tab_phi, tab_qd, tab_have):
        state[1] += 1
    q = state[0]
    cache_b[q] = b
    cache_h[q] = tab_h[b]
    state[0] = (q + 1) % cache_b.shape[0]
    return b


@numba.njit(cache=True, error_model="numpy", inline="always")
def _near_rung(h, cache_b, cache_h, state, tol_rung, a, bm, gqg, sig_u2, mm, tab_h, log_top, log_ratio, tab_tt,
               tab_phi, tab_qd, tab_have):
    """The rung of the step ``h``: one of the cached (:data:`RUNG_CACHE`) if ``h`` is within its tolerance, else
    the ladder's (:func:`_lookup_rung`, which caches it)."""
    for q in range(cache_b.shape[0]):
        if abs(h - cache_h[q]) <= tol_rung * cache_h[q]:
            return cache_b[q]
    return _lookup_rung(h, state, cache_b, cache_h, tol_rung, a, bm, gqg, sig_u2, mm, tab_h, log_top, log_ratio,
                        tab_tt, tab_phi, tab_qd, tab_have)


@numba.njit(cache=True, error_model="numpy")
def _ensure_rung(b, a, bm, gqg, sig_u2, mm, tab_h, tab_tt, tab_phi, tab_qd, tab_have):
    """Compute the discretization and Taylor terms of rung ``b`` if not done yet; True if it was computed now."""
    if tab_have[b] != 0:
        return False
    n = a.shape[0]
    gam = np.empty(n)
    discretize_exact(a, bm, gqg, sig_u2, tab_h[b], tab_phi[b], gam, tab_qd[b])
    taylor_terms(tab_phi[b], gam, mm, tab_tt[b])
    tab_have[b] = 1
    return True


@numba.njit(cache=True, error_model="numpy")
def _measure(mask, hm, r, pp, k_gain, s, si):
    """Innovation covariance ``s`` of the channels in ``mask`` (bit 0: y1, bit 1: y2), its inverse ``si`` and the
    gain ``k_gain`` (n, 2; the column of an unmeasured channel 0) from the prediction covariance ``pp``.

    Returns ``log det s`` of the measured block, or ``nan`` if it is not positive definite.
    """
    n = pp.shape[0]
    pht = np.empty((n, 2))
    _matmul_bt(pp, hm, pht)
    for i in range(2):
        for j in range(2):
            acc = r[i, j]
            for q in range(n):
                acc += hm[i, q] * pht[q, j]
            s[i, j] = acc
    for i in range(2):
        for j in range(2):
            si[i, j] = 0.0
    if mask == 3:
        det = s[0, 0] * s[1, 1] - s[0, 1] * s[1, 0]
        if not det > 0.0:
            return math.nan
        si[0, 0] = s[1, 1] / det
        si[0, 1] = -s[0, 1] / det
        si[1, 0] = -s[1, 0] / det
        si[1, 1] = s[0, 0] / det
        logdet = math.log(det)
    else:
        c = 0 if mask == 1 else 1
        if not s[c, c] > 0.0:
            return math.nan
        si[c, c] = 1.0 / s[c, c]
        logdet = math.log(s[c, c])
    _matmul(pht, si, k_gain)
    return logdet


@numba.njit(cache=True, error_model="numpy")
def _joseph(pp, k_gain, hm, r, mask, ppost):
    """``ppost = (I - K H) pp (I - K H)' + K R K'`` over the channels in ``mask`` (``K`` zero elsewhere), symmetrised."""
    n = pp.shape[0]
    ikh = np.empty((n, n))
    tmp = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            ikh[i, j] = (1.0 if i == j else 0.0) - k_gain[i, 0] * hm[0, j] - k_gain[i, 1] * hm[1, j]
    _matmul(ikh, pp, tmp)
    _matmul_bt(tmp, ikh, ppost)
    for i in range(n):
        for j in range(n):
            kr = 0.0
            for p_ in range(2):
                for q in range(2):
                    if ((mask >> p_) & 1) and ((mask >> q) & 1):
                        kr += k_gain[i, p_] * r[p_, q] * k_gain[j, q]
            ppost[i, j] += kr
    for i in range(n):
        for j in range(i):
            avg = 0.5 * (ppost[i, j] + ppost[j, i])
            ppost[i, j] = avg
            ppost[j, i] = avg


@numba.njit(cache=True, error_model="numpy")
def _propagate(phi, ppost, qd, pp):
    """``pp = phi ppost phi' + qd``, symmetrised."""
    n = phi.shape[0]
    tmp = np.empty((n, n))
    _matmul(phi, ppost, tmp)
    _matmul_bt(tmp, phi, pp)
    for i in range(n):
        for j in range(n):
            pp[i, j] += qd[i, j]
    for i in range(n):
        for j in range(i):
            avg = 0.5 * (pp[i, j] + pp[j, i])
            pp[i, j] = avg
            pp[j, i] = avg


@numba.njit(cache=True, error_model="numpy")
def periodic_steady_state(slot_mask, slot_phi, slot_qd, hm, r, p_init, tol, max_cycles,
                          slot_k, slot_ppost, slot_pprior, slot_s):
    """The periodic solution of the Riccati recursion over a cycle of measurement slots.

    Slot ``j`` measures the channels ``slot_mask[j]`` after a step whose
    transition and process noise are ``slot_phi[j]``, ``slot_qd[j]``.  The
    recursion runs cycle after cycle from ``p_init`` (a filtered covariance)
    until no gain of the cycle changes by more than ``tol`` of the largest
    gain from one cycle to the next.  Writes each slot's gain ``slot_k``
    (L, n, 2), filtered and predicted covariances ``slot_ppost``,
    ``slot_pprior`` (L, n, n) and innovation covariance ``slot_s`` (L, 2, 2);
    returns the cycles it took, or -1 if it did not converge in
    ``max_cycles`` or a covariance lost positive definiteness.
    """
    nslots = slot_mask.shape[0]
    n = p_init.shape[0]
    ppost = p_init.copy()
    pp = np.empty((n, n))
    kg = np.empty((n, 2))
    s = np.empty((2, 2))
    si = np.empty((2, 2))
    for cycle in range(max_cycles):
        change = 0.0
        size = 0.0
        for j in range(nslots):
            _propagate(slot_phi[j], ppost, slot_qd[j], pp)
            if math.isnan(_measure(slot_mask[j], hm, r, pp, kg, s, si)):
                return -1
            _joseph(pp, kg, hm, r, slot_mask[j], ppost)
            for i in range(n):
                for c in range(2):
                    change = max(change, abs(kg[i, c] - slot_k[j, i, c]))
                    size = max(size, abs(kg[i, c]))
                    slot_k[j, i, c] = kg[i, c]
                for q in range(n):
                    slot_ppost[j, i, q] = ppost[i, q]
                    slot_pprior[j, i, q] = pp[i, q]
            for i in range(2):
                for q in range(2):
                    slot_s[j, i, q] = s[i, q]
        if not (size < np.inf):
            return -1
        if cycle > 0 and change <= tol * size:
            return cycle + 1
    return -1


# One loop with its arrays as plain arguments, as kalman_forward is (see there why).
@numba.njit(cache=True, nogil=True, error_model="numpy")
def kalman_events(t_out, t1, v1, t2, v2, tu, vu, u0, a, bm, gqg, sig_u2, hm, r,
                  tab_h, log_top, log_ratio, tab_tt, tab_phi, tab_qd, tab_have,
                  slot_mask, slot_prev, slot_dt, slot_phi, slot_qd, slot_k, slot_ppost, slot_s,
                  tol, conv_tol, x0, p0, sel, scale, out, stats, nis, nis_window, lik_t,
                  smooth, ev_t, ev_x, ev_xp, ev_io, ev_iu, ev_slot, ev_cov, fb_pinv, fb_ppost, p_last):
    """One forward pass of the Kalman filter over a segment whose measurements and input have clocks of their own.

    Parameters
    ----------
    t_out : ndarray, shape (m,)
        The output instants [s] (the log's time base over the segment);
        the pass starts at ``t_out[0]`` from ``x0``, ``p0`` and ends at
        ``t_out[-1]``.
    t1, v1, t2, v2 : ndarray
        The samples of ``y1`` and ``y2`` after ``t_out[0]``, each on its
        clock (times [s] strictly increasing); a sample at the same instant
        as another channel's (the same float) is one update of both.
    tu, vu : ndarray
        The samples of ``T_m`` after ``t_out[0]``; ``u0`` the one in effect at
        ``t_out[0]``.  Each holds until the next.
    a, bm, gqg, sig_u2, hm, r
        The model in scaled coordinates (as :func:`~.kalman_kernels.kalman_forward`'s).
    tab_h, log_top, log_ratio, tab_tt, tab_phi, tab_qd, tab_have
        The ladder of reference steps (B,), ``log`` of its top and of its
        ratio, and its rungs' Taylor terms (B, 4, n+1, n), transitions and
        process noise (B, n, n), computed on first use (``tab_have`` 0/1).
    slot_mask, slot_prev, slot_dt, slot_phi, slot_qd, slot_k, slot_ppost, slot_s
        The cycle of measurement slots (L of them; L = 0: none): channels,
        the channels of the slot before, the step from the measurement
        before [s], its transition and process noise, and the periodic
        steady state (:func:`periodic_steady_state`).
    tol, conv_tol : float
        Relative tolerance of a slot's step; gain convergence tolerance
        (negative: never take the steady-state gains).
    x0, p0, sel, scale
        Initial state and covariance (scaled), the states written out and
        their unscaling factors.
    out : ndarray, shape (3, m)
        Output: the filtered states ``sel`` at each output instant.
    stats : ndarray, shape (6,)
        Output, in the order of :data:`EVENT_STATS`.
    nis : ndarray, shape (2, w); nis_window : int
        Output (added to): each channel's NIS summed over windows of
        ``nis_window`` of its own updates at or after ``lik_t``.
    lik_t : float
        Updates before this time [s] count neither in the likelihood nor in ``nis``.
    smooth : bool
        Keep what the smoother needs: per measurement instant ``j`` (0 the
        start) its time ``ev_t``, the filtered and predicted states
        ``ev_x``, ``ev_xp``, the output and input positions ``ev_io``,
        ``ev_iu`` (the first output and the first input sample at or after
        it), the slot whose steady state it ran on (``ev_slot``; -1 after a
        full recursion, whose inverse prediction covariance and filtered
        covariance are the next entries of ``fb_pinv``, ``fb_ppost``; the
        start is one, its prediction covariance left 0) and the transition
        its covariance step used (``ev_cov``: the slot, or ``-1 - rung``).
    p_last : ndarray, shape (n, n)
        Output: the filtered covariance at the last measurement (scaled).

    Returns
    -------
    fb_pinv, fb_ppost : ndarray
        The (possibly reallocated) buffers of the full recursion.
    count : int
        Measurement instants processed (the start included); -1 if a
        covariance lost positive definiteness (``stats[5]``: the time).
    """
    n = x0.shape[0]
    m = t_out.shape[0]
    n1 = t1.shape[0]
    n2 = t2.shape[0]
    nu = tu.shape[0]
    nslots = slot_mask.shape[0]
    for i in range(stats.shape[0]):
        stats[i] = 0.0
    mm = np.zeros((n + 1, n + 1))
    for i in range(n):
        for j in range(n):
            mm[i, j] = a[i, j]
        mm[i, n] = bm[i]
    x = np.zeros(n + 1)
    for i in range(n):
        x[i] = x0[i]
    x[n] = u0
    xpred = np.empty(n)
    ppost = p0.copy()
    pp = np.empty((n, n))
    kg = np.empty((n, 2))
    s = np.empty((2, 2))
    si = np.empty((2, 2))
    lwork = np.zeros((n, n))
    eye = np.zeros((n, n))
    for i in range(n):
        eye[i, i] = 1.0
    slot_si = np.zeros((max(nslots, 1), 2, 2))
    slot_logdet = np.zeros(max(nslots, 1))
    slot_kmax = np.zeros(max(nslots, 1))
    for j in range(nslots):
        sj = slot_s[j]
        for i in range(2):
            for q in range(2):
                slot_si[j, i, q] = 0.0
        if slot_mask[j] == 3:
            det = sj[0, 0] * sj[1, 1] - sj[0, 1] * sj[1, 0]
            slot_si[j, 0, 0] = sj[1, 1] / det
            slot_si[j, 0, 1] = -sj[0, 1] / det
            slot_si[j, 1, 0] = -sj[1, 0] / det
            slot_si[j, 1, 1] = sj[0, 0] / det
            slot_logdet[j] = math.log(det)
        else:
            c = 0 if slot_mask[j] == 1 else 1
            slot_si[j, c, c] = 1.0 / sj[c, c]
            slot_logdet[j] = math.log(sj[c, c])
        for i in range(n):
            for c in range(2):
                slot_kmax[j] = max(slot_kmax[j], abs(slot_k[j, i, c]))
    tiny = 1e-12 * tab_h[tab_h.shape[0] - 1]
    # the last few rungs met (a schedule's steps take few values): looked up before the ladder
    cache_b = np.full(RUNG_CACHE, -1, dtype=np.int64)
    cache_h = np.full(RUNG_CACHE, -1.0)
    rstate = np.zeros(2, dtype=np.int64)  # next cache slot, rungs computed
    rung_last = 0
    h_last = -1.0
    tol_rung = 0.5 * (1.0 - math.exp(log_ratio)) * 1.0001
    nwin = nis.shape[1]
    win = np.zeros(2, dtype=np.int64)
    in_win = np.zeros(2, dtype=np.int64)
    quad = 0.0
    logdet = 0.0
    comps = 0
    full = 0
    rungs = 0
    steady = False
    synced = False
    jslot = -1
    last_mask = 0
    t_prev = t_out[0]
    t_meas = t_out[0]
    count = 1
    nfb = 0
    if smooth:
        ev_t[0] = t_out[0]
        for i in range(n):
            ev_x[0, i] = x[i]
            ev_xp[0, i] = x[i]
        ev_io[0] = 0
        ev_iu[0] = 0
        ev_slot[0] = -1
        ev_cov[0] = 0
        if nfb == fb_pinv.shape[0]:
            fb_pinv = np.empty((16, n, n))
            fb_ppost = np.empty((16, n, n))
        for i in range(n):
            for j in range(n):
                fb_pinv[0, i, j] = 0.0
                fb_ppost[0, i, j] = ppost[i, j]
        nfb = 1
    for c in range(3):
        out[c, 0] = x[sel[c]] * scale[c]
    io = 1
    i1 = 0
    i2 = 0
    iu = 0
    inf = np.inf
    while io < m:
        tb = t1[i1] if i1 < n1 else inf
        tc = t2[i2] if i2 < n2 else inf
        td = tu[iu] if iu < nu else inf
        t_next = min(min(tb, tc), td)
        # the output instants before the next sample of an input: predictions only.  The rung is found by the
        # cache scan written out here and below rather than by a call of _near_rung: with inputs in phases of their
        # own the step changes at nearly every event, and the call's many arguments cost more than the scan.
        while io < m and t_out[io] < t_next:
            te = t_out[io]
            dt = te - t_prev
            if dt > 0.0:
                if not abs(dt - h_last) <= tol_rung * h_last:
                    rung_last = -1
                    for q in range(RUNG_CACHE):
                        if abs(dt - cache_h[q]) <= tol_rung * cache_h[q]:
                            rung_last = cache_b[q]
                            break
                    if rung_last < 0:
                        rung_last = _lookup_rung(dt, rstate, cache_b, cache_h, tol_rung, a, bm, gqg, sig_u2, mm, tab_h,
                                                 log_top, log_ratio, tab_tt, tab_phi, tab_qd, tab_have)
                    h_last = tab_h[rung_last]
                _predict_n(x, dt - h_last, tab_tt[rung_last], tiny, xpred)
                for i in range(n):
                    x[i] = xpred[i]
            for c in range(3):
                out[c, io] = x[sel[c]] * scale[c]
            io += 1
            t_prev = te
        if io >= m:
            break
        ta = t_out[io]
        te = min(ta, t_next)
        dt = te - t_prev
        if dt > 0.0:
            if not abs(dt - h_last) <= tol_rung * h_last:
                rung_last = -1
                for q in range(RUNG_CACHE):
                    if abs(dt - cache_h[q]) <= tol_rung * cache_h[q]:
                        rung_last = cache_b[q]
                        break
                if rung_last < 0:
                    rung_last = _lookup_rung(dt, rstate, cache_b, cache_h, tol_rung, a, bm, gqg, sig_u2, mm, tab_h,
                                             log_top, log_ratio, tab_tt, tab_phi, tab_qd, tab_have)
                h_last = tab_h[rung_last]
            _predict_n(x, dt - h_last, tab_tt[rung_last], tiny, xpred)
            for i in range(n):
                x[i] = xpred[i]
        mask = (1 if tb == te else 0) + (2 if tc == te else 0)
        if mask != 0:
            hcov = te - t_meas
            nominal = False
            if nslots > 0:
                if synced:
                    jn = jslot + 1 if jslot + 1 < nslots else 0
                    if slot_mask[jn] == mask and abs(hcov - slot_dt[jn]) <= tol * slot_dt[jn]:
                        jslot = jn
                        nominal = True
                    else:
                        synced = False
                        steady = False
                if not synced:
                    found = -1
                    for j in range(nslots):
                        if (slot_mask[j] == mask and slot_prev[j] == last_mask
                                and abs(hcov - slot_dt[j]) <= tol * slot_dt[j]):
                            found = j
                            break
                    if found >= 0:
                        synced = True
                        jslot = found
                        nominal = True
            e0 = 0.0
            e1 = 0.0
            if mask & 1:
                e0 = v1[i1]
                for i in range(n):
                    e0 -= hm[0, i] * x[i]
            if mask & 2:
                e1 = v2[i2]
                for i in range(n):
                    e1 -= hm[1, i] * x[i]
            if smooth:
                for i in range(n):
                    ev_xp[count, i] = x[i]
            counts = te >= lik_t
            fast = steady and nominal
            cov_ref = jslot
            if fast:
                for i in range(n):
                    x[i] += slot_k[jslot, i, 0] * e0 + slot_k[jslot, i, 1] * e1
                ssi = slot_si[jslot]
                if counts:
                    quad += e0 * (ssi[0, 0] * e0 + ssi[0, 1] * e1) + e1 * (ssi[1, 0] * e0 + ssi[1, 1] * e1)
                    logdet += slot_logdet[jslot]
                s00 = slot_s[jslot, 0, 0]
                s11 = slot_s[jslot, 1, 1]
            else:
                full += 1
                if nominal:
                    _propagate(slot_phi[jslot], ppost, slot_qd[jslot], pp)
                    cov_ref = jslot
                else:
                    b = _rung(hcov, tab_h, log_top, log_ratio)
                    if _ensure_rung(b, a, bm, gqg, sig_u2, mm, tab_h, tab_tt, tab_phi, tab_qd, tab_have):
                        rungs += 1
                    _propagate(tab_phi[b], ppost, tab_qd[b], pp)
                    cov_ref = -1 - b
                ld = _measure(mask, hm, r, pp, kg, s, si)
                if math.isnan(ld):
                    stats[5] = te
                    return fb_pinv, fb_ppost, -1
                for i in range(n):
                    x[i] += kg[i, 0] * e0 + kg[i, 1] * e1
                if counts:
                    quad += e0 * (si[0, 0] * e0 + si[0, 1] * e1) + e1 * (si[1, 0] * e0 + si[1, 1] * e1)
                    logdet += ld
                s00 = s[0, 0]
                s11 = s[1, 1]
                _joseph(pp, kg, hm, r, mask, ppost)
                if smooth:
                    if nfb == fb_pinv.shape[0]:
                        bigger = np.empty((2 * nfb + 16, n, n))
                        bigger2 = np.empty((2 * nfb + 16, n, n))
                        for c in range(nfb):
                            for i in range(n):
                                for j in range(n):
                                    bigger[c, i, j] = fb_pinv[c, i, j]
                                    bigger2[c, i, j] = fb_ppost[c, i, j]
                        fb_pinv = bigger
                        fb_ppost = bigger2
                    if not _chol_solve(pp, eye, lwork, fb_pinv[nfb]):
                        stats[5] = te
                        return fb_pinv, fb_ppost, -1
                if nominal and conv_tol >= 0.0:
                    diff = 0.0
                    for i in range(n):
                        for c in range(2):
                            diff = max(diff, abs(kg[i, c] - slot_k[jslot, i, c]))
                    if diff <= conv_tol * slot_kmax[jslot]:
                        steady = True
                        for i in range(n):
                            for j in range(n):
                                ppost[i, j] = slot_ppost[jslot, i, j]
                if smooth:
                    for i in range(n):
                        for j in range(n):
                            fb_ppost[nfb, i, j] = ppost[i, j]
            if counts:
                for c in range(2):
                    if (mask >> c) & 1:
                        comps += 1
                        if nwin > 0 and win[c] < nwin:
                            ec = e0 if c == 0 else e1
                            nis[c, win[c]] += ec * ec / (s00 if c == 0 else s11)
                            in_win[c] += 1
                            if in_win[c] == nis_window:
                                win[c] += 1
                                in_win[c] = 0
            if smooth:
                ev_t[count] = te
                for i in range(n):
                    ev_x[count, i] = x[i]
                ev_io[count] = io
                ev_iu[count] = iu
                ev_cov[count] = jslot if fast else cov_ref
                if fast:
                    ev_slot[count] = jslot
                else:
                    ev_slot[count] = -1
                    nfb += 1
            count += 1
            last_mask = mask
            t_meas = te
            if mask & 1:
                i1 += 1
            if mask & 2:
                i2 += 1
        if ta == te:
            for c in range(3):
                out[c, io] = x[sel[c]] * scale[c]
            io += 1
        if td == te:
            x[n] = vu[iu]
            iu += 1
        t_prev = te
    stats[0] = full
    stats[1] = rungs + rstate[1]
    stats[2] = quad
    stats[3] = logdet
    stats[4] = comps
    for i in range(n):
        for j in range(n):
            p_last[i, j] = slot_ppost[jslot, i, j] if (steady and jslot >= 0) else ppost[i, j]
    return fb_pinv, fb_ppost, count


@numba.njit(cache=True, error_model="numpy")
def _transition(w, dh, tt, out, transpose):
    """``out = Phi(h + dh) w`` (or ``Phi(h + dh)' w``), ``Phi`` from the Taylor terms ``tt`` of the rung ``h``: the
    same series the state prediction uses, without the input."""
    n = out.shape[0]
    d1 = dh
    d2 = dh * dh
    d3 = d2 * dh
    for i in range(n):
        out[i] = 0.0
    if transpose:
        for c in range(n):
            acc = 0.0
            for i in range(n):
                acc += (tt[0, c, i] + d1 * tt[1, c, i] + d2 * tt[2, c, i] + d3 * tt[3, c, i]) * w[i]
            out[c] = acc
    else:
        for c in range(n):
            wc = w[c]
            for i in range(n):
                out[i] += (tt[0, c, i] + d1 * tt[1, c, i] + d2 * tt[2, c, i] + d3 * tt[3, c, i]) * wc


@numba.njit(cache=True, error_model="numpy")
def _noise_rate(qd, phi, tt, a, bm, gqg, sig_u2, out):
    """``out = dQd/dh`` at the rung of ``qd``, ``phi`` and Taylor terms ``tt``:
    ``A Qd + Qd A' + GQG' + sig_u2 (Phi B Gam' + Gam (Phi B)')`` (the first-order term of ``Qd`` off the rung)."""
    n = out.shape[0]
    pb = np.empty(n)
    _matvec(phi, bm, pb)
    for i in range(n):
        for j in range(n):
            acc = gqg[i, j] + sig_u2 * (pb[i] * tt[0, n, j] + tt[0, n, i] * pb[j])
            for k in range(n):
                acc += a[i, k] * qd[k, j] + qd[i, k] * a[j, k]
            out[i, j] = acc


@numba.njit(cache=True, error_model="numpy")
def _matvec_t(mat, v, out):
    """``out = mat' v``."""
    n = mat.shape[0]
    for j in range(n):
        acc = 0.0
        for i in range(n):
            acc += mat[i, j] * v[i]
        out[j] = acc


@numba.njit(cache=True, error_model="numpy")
def _matvec(mat, v, out):
    """``out = mat v``."""
    n = mat.shape[0]
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += mat[i, j] * v[j]
        out[i] = acc


@numba.njit(cache=True, nogil=True, error_model="numpy")
def rts_events(t_out, tu, vu, u0, a, bm, gqg, sig_u2, tab_h, log_top, log_ratio, tab_tt, tab_phi, tab_qd, tab_have,
               slot_phi, slot_ppost, slot_pinv, count, ev_t, ev_x, ev_xp, ev_io, ev_iu, ev_slot, ev_cov,
               fb_pinv, fb_ppost, sel, scale, out):
    """Rauch-Tung-Striebel pass over the measurement instants of :func:`kalman_events` (``smooth=True``).

    From the last measurement back: ``x_s[j] = x_f[j] + P_j Phi' lam``,
    ``lam = inv(P-[j+1]) (x_s[j+1] - x_p[j+1])``, with ``Phi`` and the
    covariances those of the forward pass (the slot's in its steady state,
    the stored ones after a full recursion).  An output instant ``tau``
    between the measurements ``j`` and ``j + 1`` gets
    ``x_f(tau) + P(tau) Phi(t[j+1] - tau)' lam``, ``x_f(tau)`` the forward
    prediction from ``x_f[j]`` (recomputed, the input held as forward) and
    ``P(tau) = Phi(d) P_j Phi(d)' + Qd(d)``, ``d = tau - t[j]`` (the
    transitions from the rungs' Taylor terms, as the prediction's; ``Qd``
    from the rung's to first order in the step's distance from it,
    :func:`_noise_rate`).  Outputs
    after the last measurement keep their filtered values.  Overwrites
    ``out`` (3, m) from the first output on.
    """
    n = ev_x.shape[1]
    nu = tu.shape[0]
    if count < 2:
        return
    mm = np.zeros((n + 1, n + 1))
    for i in range(n):
        for j in range(n):
            mm[i, j] = a[i, j]
        mm[i, n] = bm[i]
    tiny = 1e-12 * tab_h[tab_h.shape[0] - 1]
    # the full recursions' buffer index of each instant
    fidx = np.empty(count, dtype=np.int64)
    f = 0
    for j in range(count):
        if ev_slot[j] < 0:
            fidx[j] = f
            f += 1
        else:
            fidx[j] = -1
    xs = np.empty(n)
    for i in range(n):
        xs[i] = ev_x[count - 1, i]
    d = np.empty(n)
    lam = np.empty(n)
    w = np.empty(n)
    w2 = np.empty(n)
    w3 = np.empty(n)
    v = np.zeros(n + 1)
    xp = np.empty(n)
    work = np.empty(n)
    tab_dqd = np.empty(tab_qd.shape)  # each rung's dQd/dh, computed on first use
    dhave = np.zeros(tab_qd.shape[0], dtype=np.int8)
    # the rungs met: the walk's steps and the distances to the measurements on either side take a few values
    cache_b = np.full(4 * RUNG_CACHE, -1, dtype=np.int64)
    cache_h = np.full(4 * RUNG_CACHE, -1.0)
    cstate = np.zeros(2, dtype=np.int64)
    tol_rung = 0.5 * (1.0 - math.exp(log_ratio)) * 1.0001
    for j in range(count - 2, -1, -1):
        # lam from the measurement after
        k = j + 1
        for i in range(n):
            d[i] = xs[i] - ev_xp[k, i]
        pinv = slot_pinv[ev_slot[k]] if ev_slot[k] >= 0 else fb_pinv[fidx[k]]
        _matvec(pinv, d, lam)
        ref = ev_cov[k]
        if ref >= 0:
            phi = slot_phi[ref]
        else:
            b = -1 - ref
            _ensure_rung(b, a, bm, gqg, sig_u2, mm, tab_h, tab_tt, tab_phi, tab_qd, tab_have)
            phi = tab_phi[b]
        pj = slot_ppost[ev_slot[j]] if ev_slot[j] >= 0 else fb_ppost[fidx[j]]
        _matvec_t(phi, lam, w)
        _matvec(pj, w, w2)
        for i in range(n):
            xs[i] = ev_x[j, i] + w2[i]
        # the outputs from this measurement to the next
        t_j = ev_t[j]
        t_k = ev_t[k]
        iu = ev_iu[j]
        if iu < nu and tu[iu] == t_j:
            u = vu[iu]
            iu += 1
        else:
            u = vu[iu - 1] if iu > 0 else u0
        for i in range(n):
            v[i] = ev_x[j, i]
        v[n] = u
        t_prev = t_j
        io = ev_io[j]
        io_end = ev_io[k]
        while io < io_end:
            tau = t_out[io]
            tin = tu[iu] if iu < nu else np.inf
            te = min(tau, tin)
            dt = te - t_prev
            if dt > 0.0:
                b = _near_rung(dt, cache_b, cache_h, cstate, tol_rung, a, bm, gqg, sig_u2, mm, tab_h, log_top,
                               log_ratio, tab_tt, tab_phi, tab_qd, tab_have)
                _predict_n(v, dt - tab_h[b], tab_tt[b], tiny, xp)
                for i in range(n):
                    v[i] = xp[i]
            if tin == te:
                v[n] = vu[iu]
                iu += 1
            if tau == te:
                dl = tau - t_j
                if dl <= 0.0:
                    for c in range(3):
                        out[c, io] = xs[sel[c]] * scale[c]
                else:
                    # P(tau) Phi(t_k - tau)' lam, P(tau) = Phi(dl) P_j Phi(dl)' + Qd(dl)
                    rest = t_k - tau
                    bf = _near_rung(rest, cache_b, cache_h, cstate, tol_rung, a, bm, gqg, sig_u2, mm, tab_h,
                                    log_top, log_ratio, tab_tt, tab_phi, tab_qd, tab_have)
                    _transition(lam, rest - tab_h[bf], tab_tt[bf], w, True)
                    bd = _near_rung(dl, cache_b, cache_h, cstate, tol_rung, a, bm, gqg, sig_u2, mm, tab_h,
                                    log_top, log_ratio, tab_tt, tab_phi, tab_qd, tab_have)
                    _transition(w, dl - tab_h[bd], tab_tt[bd], w2, True)
                    _matvec(pj, w2, w3)
                    _transition(w3, dl - tab_h[bd], tab_tt[bd], w2, False)
                    if dhave[bd] == 0:
                        _noise_rate(tab_qd[bd], tab_phi[bd], tab_tt[bd], a, bm, gqg, sig_u2, tab_dqd[bd])
                        dhave[bd] = 1
                    _matvec(tab_qd[bd], w, w3)
                    _matvec(tab_dqd[bd], w, work)
                    ddl = dl - tab_h[bd]
                    for i in range(n):
                        w3[i] += ddl * work[i]
                    for c in range(3):
                        q = sel[c]
                        out[c, io] = (v[q] + w2[q] + w3[q]) * scale[c]
                io += 1
            t_prev = te
