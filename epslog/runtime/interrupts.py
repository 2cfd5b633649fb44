"""Stopping on SIGINT (Ctrl-C) and SIGTERM (``kill``, CI runners, ``timeout``): one line, a documented code.

The command line turns either signal into :class:`~epslog.errors.Interrupted`
(:func:`signals_raise`), which unwinds the command: a batch kills and reaps
its workers (:meth:`epslog.runtime.workers.WorkerPool.kill`), temporary files are removed,
and ``epslog`` prints ``Error: interrupted (SIGINT)`` and exits 130 (143 for
SIGTERM), as a shell does for a process killed by the signal.

A compiled library's call that may not return is the exception
(:func:`native_call`): there the signals end the process at once, killed by
the signal (a shell reports 130 or 143 all the same), with no line printed.

Two helpers keep the stop clean:

- :func:`held_signals` holds the signals back while a set of outputs is
  renamed into place, so that either every one of them is written or none;
- workers started while the signals are blocked (:func:`signals_blocked`)
  inherit the block and, once they run, ignore SIGINT and die quietly on
  SIGTERM (:func:`worker_signals`): a Ctrl-C, which the terminal sends to
  the whole process group, is acted on by the parent alone, which stops
  them, and no worker prints a traceback.

This module imports nothing heavy: the command line installs its handlers
before it imports numpy.
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading
from collections.abc import Iterator

from ..errors import Interrupted

#: The signals that stop a command.
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def signals_raise() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise :class:`~epslog.errors.Interrupted` in the main thread.

    Only the first signal raises: one arriving while the command unwinds
    (a second Ctrl-C) would cut its clean-up short, and is ignored.  Where
    Python ignores the exception, because the handler ran inside a
    ``__del__`` or a weak reference's callback (the garbage collector's
    work), the signal is delivered again, to raise in the code that follows.
    """
    if not _main_thread():
        yield
        return
    fired: list[int] = []

    def handler(signum, frame):
        if not fired:
            fired.append(signum)
            raise Interrupted(signum)

    unraisable = sys.unraisablehook

    def again(info):
        if isinstance(info.exc_value, Interrupted):  # ignored where it was raised: not stopped yet
            fired.clear()
            # sent from another thread a moment later, so that it raises once the ignoring code is left
            # (sent from here, it would run the handler here, and be ignored again)
            threading.Timer(0.01, os.kill, (os.getpid(), info.exc_value.signum)).start()
        else:
            unraisable(info)

    previous = {s: signal.signal(s, handler) for s in STOP_SIGNALS}
    sys.unraisablehook = again
    try:
        yield
    finally:
        sys.unraisablehook = unraisable
        for s, h in previous.items():
            signal.signal(s, h)


@contextlib.contextmanager
def held_signals(*, detail: str | None = None) -> Iterator[None]:
    """Hold SIGINT and SIGTERM back within the block; act on the first one caught when it ends.

    The handler that was in place then runs as the signal would have run
    it; an :class:`~epslog.errors.Interrupted` it raises carries ``detail``
    if given (what the block completed, such as ``every report written``).
    Unlike :func:`signals_blocked` this holds a signal that another thread
    of the process receives too (its Python handler runs in the main
    thread whichever thread the signal reaches).  A default
    handler (SIG_DFL) is re-delivered the signal, which ends the process.
    Outside the main thread, where handlers cannot be set, the block runs
    as it is.
    """
    if not _main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum, frame):
        caught.append(signum)

    previous = {s: signal.signal(s, hold) for s in STOP_SIGNALS}
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)
    if caught:
        signum = caught[0]
        handler = previous[signum]
        if callable(handler):
            try:
                handler(signum, None)
            except Interrupted as exc:
                if detail is not None:
                    exc.detail = detail
                raise
        elif handler == signal.SIG_DFL:
            signal.raise_signal(signum)


@contextlib.contextmanager
def signals_blocked() -> Iterator[None]:
    """SIGINT and SIGTERM blocked in this thread within the block (processes started meanwhile inherit it).

    A signal arriving meanwhile waits, and is delivered when the block ends.
    A no-op outside the main thread or where the system has no signal masks.
    """
    if not _main_thread() or not hasattr(signal, "pthread_sigmask"):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, set(STOP_SIGNALS))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


@contextlib.contextmanager
def native_call() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM end the process at once (their default action), where Python handles them.

    Python runs a signal's handler in the main thread between two bytecodes:
    a main thread inside a compiled library's call runs none until the call
    returns.  A reader whose own threads spin on a corrupt file, the main
    thread waiting for them with the GIL held (rerun's MCAP reader does),
    would leave the command deaf to both signals, for ever.  So within the
    block the kernel acts on them as a process with no handler: it ends,
    killed by the signal, which a shell or a CI runner reports as 130 or
    143, as for :class:`~epslog.errors.Interrupted`; no ``Error:`` line is
    printed and nothing is unwound.  Call it only where no output is open
    (every command reads its logs before it makes its outputs' temporary
    files), so that no temporary file is left behind.  A signal the process
    ignores (a worker's SIGINT, :func:`worker_signals`) stays ignored; a
    signal caught before the block raises as usual.  A no-op outside the
    main thread, where the handlers are the main thread's to set.
    """
    if not _main_thread():
        yield
        return
    with signals_blocked():  # a signal meanwhile waits, and is delivered with the default action (or the handler)
        previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}
        handled = {s: h for s, h in previous.items() if callable(h)}
        for s in handled:
            signal.signal(s, signal.SIG_DFL)
    try:
        yield
    finally:
        with signals_blocked():  # one arriving now is delivered to the handler restored
            for s, h in handled.items():
                signal.signal(s, h)


def worker_signals() -> None:
    """In a worker process: ignore SIGINT (the parent stops the workers), SIGTERM ends it; unblock both.

    A worker forked from the command line inherits its handlers, which
    would raise :class:`~epslog.errors.Interrupted` in the worker; a worker
    started blocked (:func:`signals_blocked`) has them reset first, which
    discards a SIGINT that waited meanwhile.
    """
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, set(STOP_SIGNALS))
