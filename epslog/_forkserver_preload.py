"""Imported once by the fork server of ``epslog batch`` (and nowhere else): load the observer kernels.

Loading the kernels costs a millisecond where they were compiled at install
and about half a second where numba's JIT loads them from its cache; done
here, in the single-threaded fork server, every worker forked from it starts
with them ready.  The methods loaded are those whose registry entry says so
(:attr:`epslog.observers.methods.Method.fork_preload`).  Importing this
module has that side effect on purpose; no other module imports it.
"""

from epslog.observers.methods import METHODS

for _method in METHODS.values():
    if _method.fork_preload:
        _method.load()
