"""Imported once by a fork server of worker processes (and nowhere else): load the observer kernels.

Loading the kernels costs a millisecond where they were compiled at install
and about half a second where numba's JIT loads them from its cache; done
here, in the single-threaded fork server, every worker forked from it starts
with them ready.  The methods loaded are those whose registry entry says so
(:attr:`epslog.observers.methods.Method.fork_preload`).  Importing this
module has that side effect on purpose; the pools of ``epslog batch`` and
``epslog tune`` name it last in their fork server's preload list.
"""

from .methods import METHODS

for _method in METHODS.values():
    if _method.fork_preload:
        _method.load()
