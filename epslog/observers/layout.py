"""The arrays the observer kernels take, beside the kernels and without numba: packed constants, carried state.

:mod:`.kernels` (numba's JIT) and the same loops compiled ahead of time
(:mod:`.aot`) take the plant parameters and gains packed in one float64
array in the order of :data:`CONSTANTS`, and carry their state from one
call to the next in an array laid out as :data:`STATE`.
"""

from __future__ import annotations

import numpy as np

#: The discretizations of the paper's observers that have a compiled loop.
KERNEL_METHODS = ("euler", "implicit")

#: Order of the constants in the packed array ``c`` passed to the kernels.
CONSTANTS = (
    "J_s", "d_s", "k_s", "J_t", "d_m", "r_t", "r_m",
    "k1", "k2", "k3", "k4", "k5_0", "alpha", "beta", "gamma", "delta", "epsilon",
)  # fmt: skip


#: Layout of the state array ``s`` a kernel carries from one call to the next:
#: whether the observers have started, their states, the adaptive gain, the
#: last shaft-velocity estimate, and the last sample's time and inputs (which
#: the next step needs).  ``s[0] == 0`` starts (or restarts) the observers at
#: the first sample of the next call.
STATE = ("started", "y1_hat", "w1", "y2_hat", "w2", "z3", "w3", "k5", "x2_hat", "t", "y1", "y2", "tm")


def new_state() -> np.ndarray:
    """A state array (see :data:`STATE`) for observers that have not started."""
    return np.zeros(len(STATE), dtype=np.float64)


def pack_constants(params, gains) -> np.ndarray:
    """Pack plant parameters and gains into the array ``c`` the kernels take."""
    p = params.plant
    values = dict(
        J_s=p.J_s, d_s=p.d_s, k_s=p.k_s, J_t=p.J_t, d_m=p.d_m, r_t=p.r_t, r_m=p.r_m,
        k1=gains.k1, k2=gains.k2, k3=gains.k3, k4=gains.k4, k5_0=gains.k5_0,
        alpha=gains.alpha, beta=gains.beta, gamma=gains.gamma, delta=gains.delta,
        epsilon=gains.epsilon,
    )  # fmt: skip
    return np.array([values[name] for name in CONSTANTS], dtype=np.float64)
