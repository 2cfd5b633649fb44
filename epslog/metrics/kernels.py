"""Compiled loops of the streamed lag: a block's points on the lag's uniform grid, and signals interpolated there.

Both give, bit for bit, what the numpy of :class:`~epslog.metrics.core.LagGrid`
gives (the same floating-point operations in the same order), in one pass
instead of ten: on a long log fed block by block they ran for every block
and every signal.  Compiled at install with the observers' loops' machinery
(:mod:`epslog.runtime.aot`, :mod:`.aot`); numba's JIT where that build is
missing.
"""

from __future__ import annotations

import numba
import numpy as np


@numba.njit(cache=True, nogil=True)
def plan_grid(t, t0, dt, k_start, k_stop, t_prev, head, index, weight, counts):
    """The grid points ``t0 + dt k``, ``k_start <= k < k_stop``, before ``t[-1]``, on the samples ``t``.

    Those before ``t[0]`` get their weight between ``t_prev`` (the sample
    before the block) and ``t[0]`` in ``head``; the others the sample ``j``
    with ``t[j] <= grid < t[j + 1]`` in ``index`` and ``(grid - t[j]) /
    (t[j + 1] - t[j])`` in ``weight``.  ``counts`` receives the number of
    head points and of the others.
    """
    n = t.shape[0]
    last = t[n - 1]
    j = 0
    cut = 0
    rest = 0
    for k in range(k_start, k_stop):
        g = t0 + dt * np.float64(k)
        if not g < last:
            break
        if g < t[0]:
            head[cut] = (g - t_prev) / (t[0] - t_prev)
            cut += 1
            continue
        while t[j + 1] <= g:
            j += 1
        index[rest] = j
        weight[rest] = (g - t[j]) / (t[j + 1] - t[j])
        rest += 1
    counts[0] = cut
    counts[1] = rest


@numba.njit(cache=True, nogil=True)
def interpolate(x, index, weight, out):
    """``out[i] = (x[j + 1] - x[j]) * weight[i] + x[j]``, ``j = index[i]``: ``x`` on the grid points."""
    for i in range(index.shape[0]):
        j = index[i]
        lo = x[j]
        out[i] = (x[j + 1] - lo) * weight[i] + lo


KERNELS = {"plan_grid": plan_grid, "interpolate": interpolate}
