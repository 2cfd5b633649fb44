"""The worker processes of ``epslog batch``: forked from a server that has loaded epslog and its kernels.

This module imports nothing heavy, so that the command line can start the
fork server (:func:`start_server`) before it imports numpy and the rest
itself: the server's start-up (an interpreter, the imports of
:data:`PRELOAD` and numba's cached kernels, about 1 s) then overlaps with
the parent's.
"""

from __future__ import annotations

import os

#: Modules the fork server imports once, so that each worker forked from it
#: starts with them loaded instead of importing them itself; the last one
#: also loads the compiled observer kernels there (numba's cache, half a
#: second), which the forked workers then inherit.
PRELOAD = ["numpy", "pyarrow.parquet", "epslog.io", "epslog.validate", "epslog.gates", "epslog.batch",
           "epslog._forkserver_preload"]  # fmt: skip


#: Environment the fork server starts with, and so every worker: one thread
#: for OpenBLAS and for Arrow's CPU pool (which follows ``OMP_NUM_THREADS``),
#: so that N workers on N cores run N threads, not N times the cores.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def default_jobs() -> int:
    """The number of cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def pool_context():
    """The multiprocessing context of the batch's worker pool.

    forkserver: workers are forked from a clean single-threaded server, not
    from a parent that may run pyarrow's or numba's threads (where fork is
    unsafe); spawn where there is no fork server.
    """
    import multiprocessing as mp

    if "forkserver" in mp.get_all_start_methods():
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(PRELOAD)  # takes effect when the server starts (once per process)
        return ctx
    return mp.get_context("spawn")


def start_server() -> None:
    """Start the fork server now, without waiting for it; a no-op where there is none or it runs already.

    The first worker of a pool would start it anyway; started early, its
    imports run while the caller does its own.
    """
    ctx = pool_context()
    if ctx.get_start_method() != "forkserver":
        return
    from multiprocessing import forkserver

    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)  # the server process copies the environment when it starts, here
    try:
        forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
