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

The pool (:class:`WorkerPool`) hands each worker one task at a time over a
pipe of its own, so it knows which task each one runs: a worker that dies
(a compiled library aborts the process, the kernel kills it for its memory)
or overruns its task's time limit costs that task alone, and is replaced.
That is what a batch needs of a reader that can crash or spin on a corrupt
file; ``concurrent.futures``' pool, once one worker dies, fails every task
still queued or running.

Workers ignore SIGINT and die quietly on SIGTERM: a Ctrl-C, which the terminal sends to the whole
process group, is the parent's to act on (:mod:`epslog.runtime.interrupts`); the
parent then kills and reaps them (:meth:`WorkerPool.kill`) instead of waiting for their
tasks.

This module imports nothing heavy, so that the command line can decide,
and start the fork server if it must, before it imports numpy itself.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Callable, Iterable, Sequence

from ..errors import EpslogError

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


class WorkerLost(EpslogError):
    """A task whose worker process ended before it answered: it died, or was stopped at its time limit.

    Its message: ``a worker process`` and :attr:`how`.

    Attributes
    ----------
    how : str
        How the worker ended, for a message: ``was aborted (SIGABRT)``,
        ``was killed by SIGKILL (out of memory?)``, ``took longer than 12 s``.
    seconds : float
        Time the task ran [s].
    signum : int or None
        The signal that ended the worker, if one did.
    limit : float or None
        The task's time limit [s], when it was stopped for overrunning it.
    """

    def __init__(self, how: str, *, seconds: float, signum: int | None = None, limit: float | None = None):
        super().__init__(f"a worker process {how}")
        self.how, self.seconds, self.signum, self.limit = how, seconds, signum, limit


def describe_end(exitcode: int | None) -> tuple[str, int | None]:
    """How a process that ended with ``exitcode`` (``Process.exitcode``: minus the signal) ended, and the signal."""
    import signal

    if exitcode is None or exitcode >= 0:
        return f"exited with code {exitcode}", None
    signum = -exitcode
    try:
        name = signal.Signals(signum).name
    except ValueError:
        name = f"signal {signum}"
    if signum == signal.SIGABRT:
        return f"was aborted ({name})", signum
    if signum == getattr(signal, "SIGKILL", None):
        return f"was killed by {name} (out of memory?)", signum
    if signum in (getattr(signal, "SIGSEGV", None), getattr(signal, "SIGBUS", None), getattr(signal, "SIGILL", None),
                  getattr(signal, "SIGFPE", None)):  # fmt: skip
        return f"crashed ({name})", signum
    return f"was killed by {name}", signum


class _Worker:
    """One worker process, the parent's end of its pipe, and the task it runs (its index, its start, its deadline)."""

    def __init__(self, process, conn):
        self.process, self.conn = process, conn
        self.task: int | None = None
        self.run: object | None = None
        self.answered = 0
        self.started = 0.0
        self.deadline: float | None = None

    def end(self) -> None:
        """Kill the process if it runs, reap it, close the pipe."""
        with contextlib.suppress(OSError, ValueError, AttributeError):
            self.process.kill()
        with contextlib.suppress(OSError, ValueError, AttributeError, AssertionError):
            self.process.join(timeout=2.0)
        with contextlib.suppress(OSError):
            self.conn.close()


class WorkerPool:
    """Worker processes that each run one task at a time; a worker that dies or overruns loses only its task.

    The pool knows which task each worker runs.  A worker that dies (a
    native library aborts the process, the kernel kills it for its memory)
    or runs a task past the task's time limit (it is killed then) makes that
    task a :class:`WorkerLost`, and is replaced by a fresh one, forked as
    warm as the first, for the tasks still to run.  Make it with
    :func:`started_pool`.
    """

    def __init__(self, jobs: int, ctx, initializer: Callable, initargs: tuple):
        self.jobs = jobs
        self._ctx = ctx
        self._init = (initializer, tuple(initargs))
        self._workers: list[_Worker] = []

    def _start_worker(self) -> _Worker:
        parent, child = self._ctx.Pipe(duplex=True)
        # a forked worker holds a copy of this process's end of each pipe, its own among them: closed there, so
        # that it sees its pipe end when this process closes its end or dies
        inherited = [parent.fileno(), *(w.conn.fileno() for w in self._workers)] \
            if self._ctx.get_start_method() == "fork" else []  # fmt: skip
        process = self._ctx.Process(target=_worker_main, args=(child, inherited, *self._init), daemon=True)
        with starting():  # the worker starts with SIGINT and SIGTERM blocked; a signal meanwhile waits until it is known
            process.start()
            worker = _Worker(process, parent)
            self._workers.append(worker)
        child.close()
        return worker

    def _drop(self, worker: _Worker) -> None:
        worker.end()
        self._workers.remove(worker)

    def start(self) -> None:
        """Start the workers now (the first tasks would start them anyway)."""
        while len(self._workers) < self.jobs:
            self._start_worker()

    def run(self, fn: Callable, items: Sequence, *, limits: Sequence[float | None] | None = None):
        """``fn(*items[i])`` for each ``i`` in the workers: yields ``(i, ok, value)`` as each one ends.

        ``ok`` and the value returned, or ``ok`` false and the exception the
        task raised or a :class:`WorkerLost`.  ``limits[i]``: the seconds
        task ``i`` may run (``None``: no limit).  A generator: the tasks
        run as it is iterated, one run at a time (the tasks still running
        of a run left unfinished are given up, their workers replaced, when
        it is closed or the next one starts).  ``fn``, the items and what
        ``fn`` returns must be picklable.
        """
        from collections import deque

        for w in [w for w in self._workers if w.task is not None]:  # of a run left unfinished: given up
            self._drop(w)
        pending = deque(range(len(items)))
        run = object()
        try:
            yield from self._run(fn, items, limits, pending, run)
        finally:  # left before the end (an exception, the caller's): a task still running would answer the next run
            for w in [w for w in self._workers if w.task is not None and w.run is run]:
                self._drop(w)

    def _run(self, fn: Callable, items: Sequence, limits, pending, run):
        import time
        from multiprocessing.connection import wait

        while pending or any(w.task is not None for w in self._workers):
            while pending and len(self._workers) < min(self.jobs, len(pending) + self._busy()):
                self._start_worker()
            for w in list(self._workers):
                if w.task is not None or not pending:
                    continue
                if w.answered and not w.process.is_alive():  # died after its last answer: replaced, no task lost
                    self._drop(w)
                    continue
                i = pending.popleft()
                limit = None if limits is None else limits[i]
                w.task, w.run, w.started = i, run, time.monotonic()
                w.deadline = None if limit is None else w.started + limit
                with contextlib.suppress(OSError):  # died meanwhile: its task is lost, as the next wait finds
                    w.conn.send((fn, tuple(items[i])))
            busy = [w for w in self._workers if w.task is not None]
            if not busy:  # idle workers found dead: their replacements first
                continue
            deadlines = [w.deadline for w in busy if w.deadline is not None]
            timeout = None if not deadlines else max(0.0, min(deadlines) - time.monotonic())
            ready = set(wait([w.conn for w in busy] + [w.process.sentinel for w in busy], timeout))
            for w in busy:
                yield from self._check(w, ready, limits)

    def _busy(self) -> int:
        return sum(w.task is not None for w in self._workers)

    def _check(self, w: _Worker, ready: set, limits):
        """The outcome of ``w``'s task if it has one now: its answer, its death, or its overrun."""
        import time

        i, now = w.task, time.monotonic()
        if w.conn in ready:
            try:
                ok, value = w.conn.recv()
            except (EOFError, OSError):  # died while answering, or before
                pass
            else:
                w.task = None
                w.answered += 1
                yield i, ok, value
                return
        elif w.process.sentinel not in ready:
            if w.deadline is None or now < w.deadline:
                return
            self._drop(w)
            limit = limits[i]
            yield i, False, WorkerLost(f"took longer than {limit:.4g} s", seconds=now - w.started, limit=limit)
            return
        with contextlib.suppress(OSError, ValueError, AssertionError):
            w.process.join(timeout=2.0)  # its pipe closed as it died: its exit code, before any kill
        self._drop(w)
        how, signum = describe_end(w.process.exitcode)
        yield i, False, WorkerLost(how, seconds=now - w.started, signum=signum)

    def map(self, fn: Callable, items: Iterable):
        """``fn(item)`` for each item, in order (a generator); a task's exception, or :class:`WorkerLost`, raises."""
        items = [(item,) for item in items]
        done: dict[int, object] = {}
        following = 0
        for i, ok, value in self.run(fn, items):
            if not ok:
                raise value
            done[i] = value
            while following in done:
                yield done.pop(following)
                following += 1

    def close(self) -> None:
        """Let the workers end (their pipe closed, each returns), then reap them; kill any that lingers."""
        from multiprocessing.connection import wait

        try:
            for w in self._workers:
                with contextlib.suppress(OSError):
                    w.conn.close()
            wait([w.process.sentinel for w in self._workers], timeout=1.0)
        finally:  # an interrupt meanwhile too
            self.kill()

    def kill(self) -> None:
        """Kill every worker and reap it, without waiting for its task."""
        for w in self._workers:
            with contextlib.suppress(OSError, ValueError, AttributeError):
                w.process.kill()
        for w in list(self._workers):
            w.end()
        self._workers.clear()


def _worker_main(conn, inherited: list[int], initializer, initargs) -> None:
    """A worker: :func:`~epslog.runtime.interrupts.worker_signals`, ``initializer``, then tasks until the pipe closes.

    ``inherited``: the file descriptors of the parent's ends of the pipes,
    which a forked worker closes.
    """
    from .interrupts import worker_signals

    worker_signals()
    for fd in inherited:
        with contextlib.suppress(OSError):
            os.close(fd)
    initializer(*initargs)
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        fn, args = task
        try:
            reply = (True, fn(*args))
        except Exception as exc:  # the task's error, for the parent to report
            reply = (False, exc)
        try:
            conn.send(reply)
        except Exception as exc:  # what the task returned or raised does not pickle
            conn.send((False, RuntimeError(f"cannot send the task's result back: {type(exc).__name__}: {exc}")))


@contextlib.contextmanager
def started_pool(jobs: int, *, initializer, initargs=(), preload: Sequence[str] = (),
                 warm: Callable[[], None] | None = None):  # fmt: skip
    """A :class:`WorkerPool` of ``jobs`` workers (:func:`pool_context` of ``preload`` and ``warm``), started,
    and stopped however the block ends.

    The workers run ``initializer`` after
    :func:`~epslog.runtime.interrupts.worker_signals`.  If the block ends
    with an exception (an interrupt, an error in this process) the workers
    are killed and reaped at once rather than left to finish their tasks;
    otherwise they end once their pipe is closed.
    """
    pool = WorkerPool(jobs, pool_context(preload, warm), initializer, initargs)
    try:
        pool.start()
        yield pool
    except BaseException:
        pool.kill()
        raise
    pool.close()


@contextlib.contextmanager
def starting():
    """The block in which workers are started (:class:`WorkerPool` starts its own in one).

    SIGINT and SIGTERM are blocked (a worker forked here inherits the block
    until it ignores SIGINT) and held (a signal, to whichever thread it
    comes, takes effect once the worker started is known to the pool, so
    that the pool's clean-up finds it).
    """
    from .interrupts import held_signals, signals_blocked

    with held_signals(), signals_blocked():
        yield
