"""Imported once by the fork server of ``epslog batch`` (and nowhere else): load the observer kernels.

Loading numba's cached machine code costs about half a second per process;
done here, in the single-threaded fork server, every worker forked from it
starts with the kernels ready.  Importing this module has that side effect
on purpose; no other module imports it.
"""

from epslog.observers.run import load_kernels

for _method in ("implicit", "euler"):
    load_kernels(_method)
