"""The install's build step for the observer kernels (setuptools ``build_ext``; see ``pyproject.toml``).

Runs in pip's build environment (numba and numpy are build requirements):
compiles :mod:`epslog.observers.kernels` ahead of time into
``epslog.observers._kernels_aot`` (:func:`epslog.observers.aot.build`).  The
extension is optional: where it cannot be built (no C compiler), the
install goes on with a warning and epslog runs the kernels with numba's JIT.
"""

from __future__ import annotations

import sys
from pathlib import Path

from setuptools.command.build_ext import build_ext as _build_ext

KERNELS_EXTENSION = "epslog.observers._kernels_aot"


class build_ext(_build_ext):  # noqa: N801  (the name of the setuptools command it replaces)
    """``build_ext`` that builds the kernels' extension with numba instead of from C sources."""

    def build_extension(self, ext) -> None:
        if ext.name != KERNELS_EXTENSION:
            super().build_extension(ext)
            return
        root = str(Path(__file__).resolve().parents[1])
        sys.path.insert(0, root)  # this source tree's epslog, not an installed one
        try:
            from epslog.observers.aot import build

            build(self.get_ext_fullpath(ext.name))
        except Exception as exc:  # a missing compiler: the JIT still works
            if not ext.optional:
                raise
            self.warn(f"epslog: the observer kernels were not compiled ahead of time ({type(exc).__name__}: "
                      f"{exc}); epslog will run them with numba's JIT, about 0.5 s more per process")  # fmt: skip
        finally:
            sys.path.remove(root)
