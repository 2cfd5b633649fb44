"""A plain-Python reference of the observer steps, written independently of the kernels.

Each observer is a small class with the paper's equations in their own
notation; the compiled kernels of :mod:`epslog.observers.kernels` must agree
with it sample by sample.  Also used by ``benchmarks/`` as the baseline.
"""

from __future__ import annotations

import math


def sig(x: float, p: float) -> float:
    """sig(x)^p = |x|^p sign(x); sig(x)^0 = sign(x) with sign(0) = 0."""
    if x == 0.0:
        return 0.0
    return math.copysign(math.sqrt(abs(x)) if p == 0.5 else abs(x) ** p, x)


def implicit_sta(q: float, h: float, ka: float, kb: float) -> tuple[float, float]:
    """Solve e + h ka sig(e)^(1/2) + h^2 kb s = q, s in Sign(e).

    Outside the sliding set, u = sqrt|e| is the positive root of
    u^2 + h ka u - r = 0 with r = |q| - h^2 kb, taken as 2r / (b + sqrt(b^2 + 4r)),
    b = h ka (the textbook (-b + sqrt(b^2 + 4r)) / 2 cancels for small r).
    """
    thr = h * h * kb
    if abs(q) <= thr:
        return 0.0, q / thr
    s = 1.0 if q > 0 else -1.0
    r = abs(q) - thr
    b = h * ka
    u = 2.0 * r / (b + math.sqrt(b * b + 4.0 * r))
    return s * u * u, s


class SuperTwistingObserver:
    """d(yh)/dt = f + ka sig(y - yh)^(1/2) + w,  dw/dt = kb sig(y - yh)^0."""

    def __init__(self, yh: float, w: float) -> None:
        self.yh = yh
        self.w = w

    def euler(self, y: float, f: float, h: float, ka: float, kb: float) -> float:
        e = y - self.yh
        self.yh = self.yh + h * (f + ka * sig(e, 0.5) + self.w)
        self.w = self.w + h * kb * sig(e, 0.0)
        return e

    def implicit(self, y_next: float, f: float, h: float, ka: float, kb: float) -> float:
        q = y_next - self.yh - h * (f + self.w)
        e, s = implicit_sta(q, h, ka, kb)
        self.w = self.w + h * kb * s
        self.yh = y_next - e
        return e


def adapt(k5: float, e3: float, h: float, alpha: float, beta: float, gamma: float, delta: float) -> float:
    """Euler step of (23a): grow outside |e3| <= beta, shrink inside, never below delta."""
    if k5 > delta:
        rate = alpha if abs(e3) > beta else (-alpha if abs(e3) < beta else 0.0)
        return max(k5 + h * rate, delta)
    return k5 + h * gamma


def reference_run(t, y1, y2, tm, params, gains, method):
    """Run A, B, C in plain Python; returns four lists (T_d_hat, x2_hat, F_hat, k5).

    The floating-point operations are written in the kernels' order: observer C
    at its minimum gain amplifies round-off (its error stays bounded, but two
    orderings drift apart), so the comparison is made bit for bit.
    """
    p = params.plant
    J_s, d_s, k_s, d_m, r_t, r_m = p.J_s, p.d_s, p.k_s, p.d_m, p.r_t, p.r_m
    J_t = p.I_c + r_m**2 * p.I_m + r_t**2 * p.m
    g = gains
    # quasi-static start: (1a) and (1b) with zero accelerations
    A = SuperTwistingObserver(y1[0], (d_s * y1[0] + y2[0]) / J_s)
    B = SuperTwistingObserver(y2[0], -k_s * y1[0])
    C = SuperTwistingObserver(y1[0], -(y2[0] + r_m * tm[0] - d_m * y1[0]) / J_t)
    k5 = g.delta
    out = ([], [], [], [])

    def record():
        out[0].append(J_s * A.w)
        out[1].append(-B.w / k_s)
        out[2].append(-(J_t / r_t) * C.w)
        out[3].append(k5)

    record()
    for k in range(len(t) - 1):
        h = t[k + 1] - t[k]
        fA = -(d_s * y1[k] + y2[k]) / J_s
        fB = k_s * y1[k]
        x2_k = -B.w / k_s
        fC = (-d_m * x2_k + y2[k] + r_m * tm[k]) / J_t
        k6 = 2.0 * g.epsilon * k5
        if method == "euler":
            A.euler(y1[k], fA, h, g.k1, g.k2)
            B.euler(y2[k], fB, h, g.k3, g.k4)
            e3 = C.euler(x2_k, fC, h, k5, k6)
        else:
            A.implicit(y1[k + 1], fA, h, g.k1, g.k2)
            B.implicit(y2[k + 1], fB, h, g.k3, g.k4)
            e3 = C.implicit(-B.w / k_s, fC, h, k5, k6)
        k5 = adapt(k5, e3, h, g.alpha, g.beta, g.gamma, g.delta)
        record()
    return out
