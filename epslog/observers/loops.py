"""The compiled observer loop of a discretization: the one built at install, else numba's JIT, loaded."""

from __future__ import annotations


def kernel_for(kernel: str):
    """The compiled loop ``kernel`` (one of :data:`~epslog.observers.layout.KERNEL_METHODS`), loaded.

    The extension module built at install (:mod:`.aot`) where it is there
    and current, else the loop of :mod:`.kernels` compiled by numba's JIT
    (numba is imported only then).
    """
    from . import aot

    compiled = aot.load(kernel)
    if compiled is not None:
        return compiled
    from .kernels import KERNELS, warm_up

    if not KERNELS[kernel].signatures:
        warm_up(kernel)  # the first call in this process: load the kernel without numba's BLAS probe
    return KERNELS[kernel]
