"""Packages whose public names are imported on first use (module ``__getattr__``, PEP 562).

``import epslog`` and the light halves of some subpackages (the method
registry, the metric names) must not load numpy, pyarrow or numba: the
command line reads them while it parses its options.  Such a package lists
its names and the modules that define them, and gets its ``__getattr__`` and
``__dir__`` from :func:`exports`.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Callable, Mapping


def exports(package: str, names: Mapping[str, str],
            aliases: Mapping[str, str] | None = None) -> tuple[Callable[[str], object], Callable[[], list[str]]]:  # fmt: skip
    """``(__getattr__, __dir__)`` for ``package``, which exports ``names`` (name -> the module defining it).

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    names : mapping of str to str
        Each public name and the module it comes from, absolute
        (``"epslog.io"``) or relative to the package (``".run"``).
    aliases : mapping of str to str, optional
        Public names that the defining module calls otherwise.
    """
    aliases = dict(aliases or {})

    def __getattr__(name: str):
        module = names.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module, package), aliases.get(name, name))
        setattr(sys.modules[package], name, value)  # found at once the next time
        return value

    def __dir__() -> list[str]:
        return sorted([*vars(sys.modules[package]), *names])

    return __getattr__, __dir__
