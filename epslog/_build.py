"""The install's build step for the compiled kernels (setuptools ``build_ext``; see ``pyproject.toml``).

Runs in pip's build environment (numba and numpy are build requirements):
compiles each package's numba loops ahead of time into an extension module
beside them (:mod:`epslog.runtime.aot`): the observers' loops into
``epslog.observers._kernels_aot``, the streamed lag's into
``epslog.metrics._kernels_aot``.  The extensions are optional: where one
cannot be built (no C compiler), the install goes on with a warning and
epslog runs those kernels with numba's JIT.
"""

from __future__ import annotations

import importlib
import sys
from pathlib import Path

from setuptools.command.build_ext import build_ext as _build_ext

#: Each extension module and the ``module:function`` that gives its :class:`~epslog.runtime.aot.AotModule`.
KERNEL_EXTENSIONS = {
    "epslog.observers._kernels_aot": "epslog.observers.aot:module",
    "epslog.metrics._kernels_aot": "epslog.metrics.aot:module",
}


class build_ext(_build_ext):  # noqa: N801  (the name of the setuptools command it replaces)
    """``build_ext`` that builds the kernels' extensions with numba instead of from C sources."""

    def build_extension(self, ext) -> None:
        target = KERNEL_EXTENSIONS.get(ext.name)
        if target is None:
            super().build_extension(ext)
            return
        root = str(Path(__file__).resolve().parents[1])
        sys.path.insert(0, root)  # this source tree's epslog, not an installed one
        try:
            module, _, function = target.partition(":")
            getattr(importlib.import_module(module), function)().build(self.get_ext_fullpath(ext.name))
        except Exception as exc:  # a missing compiler: the JIT still works
            if not ext.optional:
                raise
            self.warn(f"epslog: the kernels of {ext.name} were not compiled ahead of time ({type(exc).__name__}: "
                      f"{exc}); epslog will run them with numba's JIT, about 0.5 s more per process")  # fmt: skip
        finally:
            sys.path.remove(root)
