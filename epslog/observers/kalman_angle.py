"""The angle a wheel velocity was differenced from, rebuilt exactly from the velocity: what the Kalman methods measure.

An ECU's wheel velocity over a window of ``m`` of its samples is
``v_k = (phi_k - phi_(k-m)) / w``, ``phi`` the angle it read (quantised in
steps ``a``) and ``w`` the window [s].  So ``phi_k = phi_(k-m) + w v_k``: the
running sum of ``w v`` over every ``m``-th sample is the angle itself, not
the window's mean of it, up to one constant per residue class ``k mod m``
(the angles before the first sample).  The ``m - 1`` relative constants are
whole steps ``a``; they are found from the start of each stretch, as an ECU
would at start-up, by asking the interleaved sequences to join smoothly:
the mean increment from one sample to the next must be the same whatever
the residue class (a least-squares fit of the rebuilt angle's first
differences, rounded to whole steps).  What is left is the angle's own
rounding, ``a / sqrt(12)``, uncorrelated over samples, which the filter's
white measurement noise describes (``docs/kalman.md``, "A velocity
differenced from an angle").

A step of the velocity's clock off its median by more than
:data:`~epslog.observers.kalman.STEP_TOLERANCE` (a lost sample, a gap)
breaks the interleaving: the sums start again after it, joined to the angle
before by the velocity over the step.  Where the constants fitted at the
start and at the end of a stretch disagree by half a step or more, the
velocity was not a difference of the clock's own samples (an angle taken
exactly ``w`` before a jittered instant, samples lost unseen), and there
is no exact angle to rebuild: :func:`rebuilt_angle` says so.
"""

from __future__ import annotations

import numpy as np

from ..numerics.stats import median

#: Samples at the start (and the end) of a stretch the residue classes' constants are fitted on.
JOIN_SAMPLES = 2000
#: Fewest cycles of the window a stretch needs for its constants to be fitted (shorter ones keep 0).
JOIN_CYCLES = 4


def class_constants(angle: np.ndarray, m: int, step: float) -> np.ndarray:
    """The constant of each residue class ``k mod m`` that makes ``angle`` (the interleaved running sums) join
    smoothly [rad], shape (m,), the first 0, each a whole number of ``step``.

    With ``c_r`` added to the class ``r``, the rebuilt angle's increment from
    sample ``k - 1`` to ``k`` is ``D_k + c_r - c_(r-1)``; a smooth angle's
    mean increment is the same in every class, so ``c_r - c_(r-1)`` is the
    mean of the classes' mean increments less class ``r``'s own (the least-
    squares solution; the differences sum to zero over a cycle).
    """
    d = np.diff(angle)
    means = np.array([np.mean(d[(r - 1) % m :: m]) for r in range(m)])  # d[k - 1] is the increment into sample k
    c = np.concatenate([[0.0], np.cumsum(np.mean(means) - means[1:])])
    return step * np.round(c / step) if step > 0 else c


def rebuilt_angle(t: np.ndarray, v: np.ndarray, *, step: float, window: float,
                  tolerance: float) -> np.ndarray | None:  # fmt: skip
    """The angle ``v`` was differenced from, at its instants [rad], shape (n,), up to one constant; ``None`` where
    ``v`` is not a difference of its own clock's samples.

    Parameters
    ----------
    t, v : ndarray, shape (n,)
        The velocity's sample instants [s] and values [rad/s].
    step : float
        The angle's quantisation step ``a`` [rad] (the constants are whole steps of it; 0: not rounded).
    window : float
        The window ``w`` [s] the velocity is differenced over: ``m`` sample steps.
    tolerance : float
        Relative deviation of a step from the median step beyond which the clock broke.
    """
    if t.size < 2:
        return window * np.cumsum(v)
    h = float(median(np.diff(t)))
    m = max(1, int(round(window / h)))
    breaks = np.flatnonzero(np.abs(np.diff(t) - h) > tolerance * h) + 1
    out = np.empty(v.size)
    for a, b in zip([0, *breaks.tolist()], [*breaks.tolist(), v.size]):
        x = window * v[a:b]
        part = np.empty(x.size)
        for r in range(m):
            part[r::m] = np.cumsum(x[r::m])
        if m > 1 and x.size >= JOIN_CYCLES * m:
            n = min(x.size, JOIN_SAMPLES)
            first = class_constants(part[:n], m, step)
            tail = x.size - n - (x.size - n) % m  # the end's classes in the same order as the start's
            last = class_constants(part[tail:], m, step)
            if np.max(np.abs(first - last)) >= 0.5 * max(step, 1e-12):
                return None
            for r in range(m):
                part[r::m] += first[r]
        if a > 0:  # joined to the angle before by the velocity over the step
            join = out[a - 1] + v[a] * (t[a] - t[a - 1]) - part[0]
            part += step * np.round(join / step) if step > 0 else join
        out[a:b] = part
    return out
