"""Observer gains from the bounds, eqs. (11)-(12) and (16)-(17).

Derivation of the scaling
-------------------------
Levant's super-twisting differentiator

    de/dt = -k_a sig(e)^(1/2) + z,    dz/dt = -k_b sign(e) + rho(t),   |rho| <= L

converges in finite time with ``k_a = 1.5 sqrt(L)``, ``k_b = 1.1 L``.  The
bound ``L`` must be that of the perturbation *in the coordinates of the error
system*, which differ from the physical bounds of (11) and (16):

Observer A.  With ``e1 = y1 - y1_hat`` and (7), (8)::

    de1/dt = T_d/J_s - k1 sig(e1)^(1/2) - w1
    z1    := T_d/J_s - w1,   dz1/dt = (dT_d/dt)/J_s - k2 sign(e1)

so ``rho = (dT_d/dt)/J_s`` and ``|dT_d/dt| <= L1`` gives ``L = L1/J_s``::

    k1 = 1.5 sqrt(L1/J_s),    k2 = 1.1 L1/J_s                         (12)

and ``T_d_hat = J_s w1``.

Observer B.  With ``e2 = y2 - y2_hat`` and (13), (14)::

    de2/dt = -k_s x2 - k3 sig(e2)^(1/2) - w2
    z2    := -k_s x2 - w2,      dz2/dt = -k_s dx2/dt - k4 sign(e2)

so ``rho = -k_s dx2/dt`` and ``|dx2/dt| <= L2`` gives ``L = k_s L2``::

    k3 = 1.5 sqrt(k_s L2),    k4 = 1.1 k_s L2                          (17)

and ``x2_hat = -w2/k_s`` (18).

Observer C has no fixed gains: ``k5`` adapts by (23a) and ``k6 = 2 epsilon k5``
(23b), after Shtessel, Taleb and Plestan (Automatica 48, 2012).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ..params import Params


@dataclass(frozen=True, kw_only=True)
class Gains:
    """Gains of the three observers.

    Attributes
    ----------
    k1, k2 : float
        Observer A, (12): ``k1`` [(rad/s)^(1/2)/s], ``k2`` [rad/s^3].
    k3, k4 : float
        Observer B, (17): ``k3`` [Nm^(1/2)/s], ``k4`` [Nm/s^2].
    k5_0 : float
        Initial adaptive gain of observer C (= ``delta``).
    alpha, beta, gamma, delta, epsilon : float
        Adaptation law (23), copied from the parameters.
    """

    k1: float
    k2: float
    k3: float
    k4: float
    k5_0: float
    alpha: float
    beta: float
    gamma: float
    delta: float
    epsilon: float


def observer_gains(params: Params) -> Gains:
    """Compute the gains (12), (17) and the adaptation constants (23) of ``params``."""
    plant, obs = params.plant, params.observer
    L_a = obs.L1 / plant.J_s
    L_b = plant.k_s * obs.L2
    return Gains(
        k1=1.5 * math.sqrt(L_a),
        k2=1.1 * L_a,
        k3=1.5 * math.sqrt(L_b),
        k4=1.1 * L_b,
        k5_0=obs.delta,
        alpha=obs.alpha,
        beta=obs.beta,
        gamma=obs.gamma,
        delta=obs.delta,
        epsilon=obs.epsilon,
    )
