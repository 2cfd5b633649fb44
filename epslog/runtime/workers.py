"""The worker processes of ``epslog batch`` and ``epslog tune``: forked with epslog and its kernels loaded.

Starting a worker that then imports numpy, pyarrow and epslog and loads the
observer kernels costs a good part of a second (more where the kernels run
on numba's JIT rather than the module built at install, see
:mod:`epslog.observers.aot`), as much as the work of several short logs.  So the workers are forked from a process that has done all that
once, and start with it done:

- from this process itself (:func:`pool_context`) when it runs a single
  thread, as the command line does (it keeps OpenBLAS and jemalloc from
  starting theirs: :data:`QUIET_ENV`): forking a process with other threads
  running may copy a lock that one of them holds, and deadlock the child;
- otherwise from a fork server (:func:`start_server`): a clean
  single-threaded process that imports the caller's ``preload`` modules
  (the last of which may load the kernels), and forks the workers from
  there.

What to import and which kernels to load is the caller's to say (the batch
and the search name their modules and pass a ``warm`` function): this
module knows nothing of the stages above it.

Workers ignore SIGINT and die quietly on SIGTERM: a Ctrl-C, which the terminal sends to the whole
process group, is the parent's to act on (:mod:`epslog.runtime.interrupts`); the
parent then stops them (:func:`stop_pool`) instead of waiting for their
tasks.

This module imports nothing heavy, so that the command line can decide,
and start the fork server if it must, before it imports numpy itself.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Sequence

#: Environment the fork server starts with, and so every worker: one thread
#: for OpenBLAS and for Arrow's CPU pool (which follows ``OMP_NUM_THREADS``),
#: so that N workers on N cores run N threads, not N times the cores.
WORKER_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}

#: Set by the command line (where the user has not) before numpy and pyarrow
#: are loaded: no OpenBLAS thread pool (epslog's linear algebra is a few
#: 3-by-N products, which a pool only slows down) and no jemalloc background
#: thread (the command line has Arrow allocate with the system allocator, so
#: jemalloc has nothing to purge).  The process then runs one thread until
#: it reads a log, and ``batch`` can fork its workers from it.
QUIET_ENV = {"OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "JE_ARROW_MALLOC_CONF": "background_thread:false"}


def default_jobs() -> int:
    """The number of cores this process may run on."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def thread_count() -> int | None:
    """The threads this process runs (native ones included), ``None`` where the system does not tell."""
    try:
        return len(os.listdir("/proc/self/task"))
    except OSError:
        return None


def can_fork() -> bool:
    """Whether workers may be forked from this process now: fork exists and this process runs one thread."""
    import multiprocessing as mp

    return "fork" in mp.get_all_start_methods() and thread_count() == 1


def pool_context(preload: Sequence[str] = (), warm: Callable[[], None] | None = None):
    """The multiprocessing context of a worker pool, ready to start workers.

    fork, from this process, once it has imported ``preload`` but its last
    module (what the fork server would import) and run ``warm`` (the
    caller's kernels loaded), where it runs a single thread
    before and after that; otherwise the fork server (:func:`start_server`,
    started here with ``preload`` if it is not running); spawn where there
    is neither.
    """
    import multiprocessing as mp

    if can_fork():
        import importlib

        for name in preload[:-1]:
            importlib.import_module(name)
        if warm is not None:
            warm()
        if can_fork():
            return mp.get_context("fork")
    if "forkserver" in mp.get_all_start_methods():
        start_server(preload)
        return _server_context(preload)
    return mp.get_context("spawn")


def _server_context(preload: Sequence[str]):
    import multiprocessing as mp

    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(preload))  # takes effect when the server starts (once per process)
    return ctx


def start_server(preload: Sequence[str] = ()) -> None:
    """Start the fork server now, without waiting for it; a no-op where there is none or it runs already.

    ``preload``: the modules it imports once, so that each worker forked
    from it starts with them loaded instead of importing them itself (the
    last one may load the compiled observer kernels there, which the forked
    workers then inherit).  The first worker of a pool would start it
    anyway; started early, its imports run while the caller does its own.
    """
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods():
        return
    from multiprocessing import forkserver, resource_tracker

    from .interrupts import signals_blocked

    _server_context(preload)  # the preload list, which the server reads when it starts
    saved = {k: os.environ.get(k) for k in WORKER_ENV}
    os.environ.update(WORKER_ENV)  # the server process copies the environment when it starts, here
    try:
        # The resource tracker first: starting it unblocks SIGINT and SIGTERM (they are its to ignore).  Its
        # stderr is /dev/null: all it would say is that it removes the semaphores of a pool whose workers were
        # killed (an interrupted batch), which it does anyway, a line the user has no use for.
        with _stderr_to_devnull():
            resource_tracker.ensure_running()
        with signals_blocked():  # the server, and every worker it forks, start with SIGINT and SIGTERM blocked
            forkserver.ensure_running()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


@contextlib.contextmanager
def _stderr_to_devnull():
    """File descriptor 2 on /dev/null within the block (a process started meanwhile inherits it)."""
    import sys

    with contextlib.suppress(AttributeError, ValueError, OSError):
        sys.stderr.flush()
    saved = os.dup(2)
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)


@contextlib.contextmanager
def started_pool(jobs: int, *, initializer, initargs=(), preload: Sequence[str] = (),
                 warm: Callable[[], None] | None = None):  # fmt: skip
    """A ``ProcessPoolExecutor`` of ``jobs`` workers (:func:`pool_context` of ``preload`` and ``warm``), stopped
    however the block ends.

    The workers run ``initializer`` after
    :func:`~epslog.runtime.interrupts.worker_signals`.  If the
    block ends with an exception (an interrupt, an error in this process)
    the workers are killed and reaped at once (:func:`stop_pool`) rather
    than left to finish their tasks; otherwise the pool shuts down as usual.
    Submit the tasks within :func:`starting`, so that the workers start
    with the signals blocked.
    """
    from concurrent.futures import ProcessPoolExecutor

    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=pool_context(preload, warm), initializer=_quiet_initializer,
                               initargs=(initializer, tuple(initargs)))  # fmt: skip
    try:
        yield pool
        pool.shutdown()  # an interrupt while it waits for the workers to end stops them too
    except BaseException:
        stop_pool(pool)
        raise


@contextlib.contextmanager
def starting():
    """The block in which a pool's tasks are submitted, and so its workers started.

    SIGINT and SIGTERM are blocked (a worker forked here inherits the block
    until it ignores SIGINT) and held (a signal, to whichever thread it
    comes, takes effect once every worker started is known to the pool, so
    that :func:`stop_pool` finds it).
    """
    from .interrupts import held_signals, signals_blocked

    with held_signals(), signals_blocked():
        yield


def _quiet_initializer(initializer, initargs) -> None:
    from .interrupts import worker_signals

    worker_signals()
    initializer(*initargs)


def stop_pool(pool) -> None:
    """Kill the worker processes of a ``ProcessPoolExecutor`` and reap them, without waiting for their tasks.

    ``shutdown`` alone waits for the tasks already queued, which is what an
    interrupted batch must not do; nor is the pool's manager thread waited
    for (it ends by itself once it finds the pool broken).
    """
    processes = list((getattr(pool, "_processes", None) or {}).values())
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError):
            p.kill()
    for p in processes:
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            p.join(timeout=0.5)
    # The workers gone, this process holds the last writing end of the results pipe: closed, a manager
    # thread waiting for the rest of a result reads its end instead, finds the pool broken and ends, so that
    # the interpreter's exit (which joins it) does not wait for ever.
    with contextlib.suppress(Exception):
        pool._result_queue._writer.close()
    with contextlib.suppress(Exception):
        pool.shutdown(wait=False, cancel_futures=True)


