"""numba kernels compiled ahead of time, at install, into an extension module beside them.

A process that runs kernels through numba's JIT pays about half a second to
import numba and load its typing registries and the cached machine code,
more than a kernel takes on a five-minute log, and in every process: each
``epslog`` command, each batch worker.  So the install also compiles the
same loops with ``numba.pycc`` into an extension module of their package
(:meth:`AotModule.build`, run by the ``build_ext`` step of
``epslog/_build.py`` with the C compiler that ``numba.pycc`` needs), which
imports in a millisecond and without numba.  It is the same source compiled
by the same LLVM, so the results are bit for bit those of the JIT (tested).

Where the module is missing (no C compiler at install) or was built from
other sources than the installed ones (an edited checkout: the module
carries the digest of :attr:`AotModule.sources` as it was built),
:meth:`AotModule.load` gives ``None`` and the caller runs the kernel with
numba's JIT and its on-disk cache.

Standard library only: a package declares its module as an :class:`AotModule`
value; numba is imported only to build or by the JIT fallback.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import importlib
import importlib.util
import warnings
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True, kw_only=True)
class AotModule:
    """The kernels of one package compiled ahead of time.

    Attributes
    ----------
    package : str
        The package (``"epslog.metrics"``); the extension module is built in its folder.
    name : str
        The extension module's name in it (``"_kernels_aot"``).
    kernels : str
        The module of the numba functions (``"epslog.metrics.kernels"``).
    exports : mapping of str to (str, str)
        Each name the extension module exports: the kernel function it is
        (a name in :attr:`kernels`) and its numba signature.
    sources : tuple of str
        The files of the package the kernels come from (their digest is
        built into the module, to tell a stale build).
    """

    package: str
    name: str
    kernels: str
    exports: Mapping[str, tuple[str, str]] = field(default_factory=dict)
    sources: tuple[str, ...] = ()

    @property
    def folder(self) -> Path:
        spec = importlib.util.find_spec(self.package)
        return Path(next(iter(spec.submodule_search_locations)))

    def source_digest(self) -> int | None:
        """A 63-bit digest of :attr:`sources` as they are installed; ``None`` where they are not (bytecode only)."""
        return _digest(str(self.folder), self.sources)

    def build(self, path: str | Path) -> Path:
        """Compile the kernels into the extension module file ``path`` (``.../<name>.<EXT_SUFFIX>``).

        Needs numba and a C compiler.  The module exports every name of
        :attr:`exports` and ``source_digest()``.  Its functions release the
        GIL while they run, as the JIT's ``nogil=True`` kernels do, so that a
        kernel in one thread (a long log's next block estimated) and Python
        in another (the metrics of the block before) run at once.
        """
        from numba.core.errors import NumbaDeprecationWarning, NumbaPendingDeprecationWarning

        with warnings.catch_warnings():
            # numba.pycc is marked as pending deprecation; it is what numba has for ahead-of-time builds
            warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
            warnings.simplefilter("ignore", NumbaDeprecationWarning)
            from numba.pycc import CC

        kernels = importlib.import_module(self.kernels)
        path = Path(path)
        cc = CC(self.name)
        cc.output_dir = str(path.parent)
        cc.output_file = path.name
        cc.verbose = False
        for exported, (function, signature) in self.exports.items():
            cc.export(exported, signature)(getattr(kernels, function).py_func)
        digest = self.source_digest()
        if digest is None:
            raise FileNotFoundError(f"the sources {', '.join(self.sources)} are not all in {self.folder}")

        def built_from() -> int:
            return digest

        cc.export("source_digest", "int64()")(built_from)
        with warnings.catch_warnings(), _releasing_the_gil():
            warnings.simplefilter("ignore", NumbaPendingDeprecationWarning)
            warnings.simplefilter("ignore", NumbaDeprecationWarning)
            cc.compile()
        return path

    def load(self, exported: str, *, digest: int | None = None, stale_message: str = ""):
        """The compiled function ``exported``, or ``None`` where there is no module or it is stale (then a warning).

        ``digest``: the installed sources' digest to check against (by
        default :meth:`source_digest`).
        """
        try:
            compiled = importlib.import_module(f"{self.package}.{self.name}")
        except ImportError:
            return None
        installed = self.source_digest() if digest is None else digest
        if installed is not None and compiled.source_digest() != installed:  # no source beside it: nothing to differ
            warnings.warn(stale_message or (
                f"the kernels compiled at install come from another version of {self.package.replace('.', '/')}/ "
                f"({', '.join(self.sources)}); numba's JIT runs them instead (rebuild: python -m pip install -e .)"),
                RuntimeWarning, stacklevel=3)  # fmt: skip
            return None
        return getattr(compiled, exported, None)


@contextlib.contextmanager
def _releasing_the_gil():
    """``numba.pycc`` builds its Python wrappers with the GIL held throughout (it compiles with default flags,
    and offers no option): for the build, its flags are those of ``nogil=True``."""
    from numba.pycc import compiler

    plain = compiler.Flags

    class NoGil(plain):
        def __init__(self, *args, **kwargs):
            super().__init__(*args, **kwargs)
            self.release_gil = True

    compiler.Flags = NoGil
    try:
        yield
    finally:
        compiler.Flags = plain


@functools.cache  # the installed files do not change under a running process; every kernel asks
def _digest(folder: str, sources: tuple[str, ...]) -> int | None:
    h = hashlib.sha256()
    try:
        for name in sources:
            h.update((Path(folder) / name).read_bytes())
    except OSError:
        return None
    return int.from_bytes(h.digest()[:8], "little") >> 1
