"""The observer kernels compiled ahead of time: an extension module that numba builds at install.

A process that runs the kernels through numba's JIT pays about half a
second to import numba and load its typing registries and the cached
machine code, more than the observers take on a five-minute log, and in
every process: each ``epslog`` command, each batch worker.  So the install
also compiles the same loops, :mod:`.kernels`, with ``numba.pycc`` into the
extension module ``epslog.observers._kernels_aot`` (:func:`build`, run by
the ``build_ext`` step of ``epslog/_build.py`` with the C compiler that
``numba.pycc`` needs, about 15 s), which imports in a millisecond and
without numba.  It is the same source compiled by the same LLVM, so the
estimates are bit for bit those of the JIT (tested).

Where the module is missing (no C compiler at install) or was built from
another source than the installed one (an edited checkout: the module
carries the digest of :data:`SOURCES` as it was built), :func:`load` gives
``None`` and the observers run with numba's JIT and its on-disk cache.
"""

from __future__ import annotations

import functools

from ..runtime.aot import AotModule

#: Name of the extension module, in this package.
MODULE = "_kernels_aot"
#: The source files the compiled module comes from (the loops, their arrays, this build); their digest is built in.
SOURCES = ("kernels.py", "layout.py", "aot.py")
#: Signature of every kernel: ``t, y1, y2, tm, c, s`` and the four outputs, C-contiguous float64.
SIGNATURE = "void(" + ", ".join(["float64[::1]"] * 10) + ")"
#: The discretizations that have a compiled loop (as :data:`.layout.KERNEL_METHODS`, without importing numpy).
METHODS = ("euler", "implicit")


@functools.cache
def module() -> AotModule:
    """The extension module's declaration: ``run_<method>`` of :data:`METHODS` (what ``epslog/_build.py`` builds)."""
    return AotModule(package="epslog.observers", name=MODULE, kernels="epslog.observers.kernels",
                     exports={f"run_{m}": (f"run_{m}", SIGNATURE) for m in METHODS}, sources=SOURCES)  # fmt: skip


def source_digest() -> int | None:
    """A 63-bit digest of :data:`SOURCES` as they are installed; ``None`` where they are not (bytecode only)."""
    return module().source_digest()


def build(path):
    """Compile the kernels into the extension module file ``path`` (``.../_kernels_aot.<EXT_SUFFIX>``).

    Needs numba and a C compiler; takes about 15 s.  The module exports
    ``run_<method>`` for each of :data:`METHODS` and ``source_digest()``.
    """
    return module().build(path)


def load(method: str):
    """The ahead-of-time kernel of ``method``, or ``None`` where there is none or it is stale (then a warning)."""
    return module().load(f"run_{method}", digest=source_digest(), stale_message=(
        "the observer kernels compiled at install come from another version of "
        f"epslog/observers/ ({', '.join(SOURCES)}); numba's JIT runs them instead "
        "(rebuild: python -m pip install -e .)"))  # fmt: skip
