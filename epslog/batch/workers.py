"""The batch's worker processes: what they load before their first log (:mod:`epslog.runtime.workers`).

Standard library only: the command line starts the fork server with
:func:`start_server` before it imports numpy itself.
"""

from __future__ import annotations

import functools

from ..runtime import workers

#: Modules the fork server imports once, so that each worker forked from it starts with them loaded; the last
#: one loads the compiled observer kernels there, which the forked workers then inherit.
PRELOAD = ("numpy", "pyarrow.parquet", "epslog.io", "epslog.validation.validate", "epslog.validation.gates",
           "epslog.batch.run", "epslog.observers.preload")  # fmt: skip


def start_server() -> None:
    """Start the workers' fork server now (:func:`epslog.runtime.workers.start_server`), with :data:`PRELOAD`."""
    workers.start_server(PRELOAD)


def started_pool(jobs: int, method: str, *, initializer, initargs=()):
    """A pool of ``jobs`` workers that start with :data:`PRELOAD` imported and the kernel of ``method`` loaded."""
    return workers.started_pool(jobs, initializer=initializer, initargs=initargs, preload=PRELOAD,
                                warm=functools.partial(_load_kernels, method))  # fmt: skip


def _load_kernels(method: str) -> None:
    from ..observers.run import load_kernels

    load_kernels(method)
