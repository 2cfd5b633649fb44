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
import hashlib
from pathlib import Path

#: Name of the extension module, in this package.
MODULE = "_kernels_aot"
#: The source files the compiled module comes from (the loops, their arrays, this build); their digest is built in.
SOURCES = ("kernels.py", "layout.py", "aot.py")
#: Signature of every kernel: ``t, y1, y2, tm, c, s`` and the four outputs, C-contiguous float64.
SIGNATURE = "void(" + ", ".join(["float64[::1]"] * 10) + ")"


@functools.cache  # the installed files do not change under a running process; every estimate asks
def source_digest() -> int | None:
    """A 63-bit digest of :data:`SOURCES` as they are installed; ``None`` where they are not (bytecode only)."""
    h = hashlib.sha256()
    here = Path(__file__).parent
    try:
        for name in SOURCES:
            h.update((here / name).read_bytes())
    except OSError:
        return None
    return int.from_bytes(h.digest()[:8], "little") >> 1


def build(path: str | Path) -> Path:
    """Compile the kernels into the extension module file ``path`` (``.../_kernels_aot.<EXT_SUFFIX>``).

    Needs numba and a C compiler; takes about 15 s.  The module exports
    ``run_<method>`` for each of :data:`~.layout.KERNEL_METHODS` and
    ``source_digest()``.
    """
    import warnings

    from numba.core.errors import NumbaDeprecationWarning, NumbaPendingDeprecationWarning

    with warnings.catch_warnings():
        # numba.pycc is marked as pending deprecation; it is what numba has for ahead-of-time builds
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        warnings.simplefilter("ignore", NumbaDeprecationWarning)
        from numba.pycc import CC

    from . import kernels
    from .layout import KERNEL_METHODS

    path = Path(path)
    cc = CC(MODULE)
    cc.output_dir = str(path.parent)
    cc.output_file = path.name
    cc.verbose = False
    for method in KERNEL_METHODS:
        cc.export(f"run_{method}", SIGNATURE)(kernels.KERNELS[method].py_func)
    digest = source_digest()
    if digest is None:
        raise FileNotFoundError(f"the sources {', '.join(SOURCES)} are not all in {Path(__file__).parent}")

    def built_from() -> int:
        return digest

    cc.export("source_digest", "int64()")(built_from)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
        warnings.simplefilter("ignore", NumbaDeprecationWarning)
        cc.compile()
    return path


def load(method: str):
    """The ahead-of-time kernel of ``method``, or ``None`` where there is none or it is stale (then a warning)."""
    try:
        from . import _kernels_aot as compiled
    except ImportError:
        return None
    installed = source_digest()
    if installed is not None and compiled.source_digest() != installed:  # no source beside it: nothing to differ
        import warnings

        warnings.warn(
            "the observer kernels compiled at install come from another version of "
            f"epslog/observers/ ({', '.join(SOURCES)}); numba's JIT runs them instead "
            "(rebuild: python -m pip install -e .)",
            RuntimeWarning,
            stacklevel=2,
        )
        return None
    return getattr(compiled, f"run_{method}", None)
