"""The streamed lag's loops (:mod:`.kernels`) compiled at install into ``epslog.metrics._kernels_aot``.

See :mod:`epslog.runtime.aot`; where the build is missing or stale,
:func:`kernel` gives numba's JIT of the same loop.
"""

from __future__ import annotations

import functools

from ..runtime.aot import AotModule

#: The kernels and their signatures (C-contiguous arrays).
SIGNATURES = {
    "plan_grid": "void(float64[::1], float64, float64, int64, int64, float64, float64[::1], int64[::1], "
                 "float64[::1], int64[::1])",
    "interpolate": "void(float64[::1], int64[::1], float64[::1], float64[::1])",
}  # fmt: skip

MODULE = AotModule(package="epslog.metrics", name="_kernels_aot", kernels="epslog.metrics.kernels",
                   exports={name: (name, signature) for name, signature in SIGNATURES.items()},
                   sources=("kernels.py", "aot.py"))  # fmt: skip


def module() -> AotModule:
    """The extension module's declaration (what ``epslog/_build.py`` builds)."""
    return MODULE


@functools.cache
def kernel(name: str):
    """The compiled loop ``name``: the one built at install, else numba's JIT (numba is imported only then)."""
    compiled = MODULE.load(name)
    if compiled is not None:
        return compiled
    from .kernels import KERNELS

    return KERNELS[name]
