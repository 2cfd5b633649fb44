"""Imported once by the fork server of ``epslog batch`` (and nowhere else): load the observer kernels.

Loading the kernels costs a millisecond where they were compiled at install
and about half a second where numba's JIT loads them from its cache; done
here, in the single-threaded fork server, every worker forked from it starts
with them ready.  Importing this module has that side effect
on purpose; no other module imports it.
"""

from epslog.observers.run import load_kernels

for _method in ("implicit", "euler"):
    load_kernels(_method)
