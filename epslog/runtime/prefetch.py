"""Items made ahead in a background thread: the next block of a long log read and filtered while this one is used.

numpy's and pyarrow's heavy steps (decoding a row group, a convolution, a
transform) release the GIL, so that a producer thread and the caller run
on two cores at once; where there is one core, the thread costs a little
switching.  The batch's workers, one a core, run without it
(:data:`ENV`).
"""

from __future__ import annotations

import os
import queue
import threading
from collections.abc import Iterable, Iterator
from typing import TypeVar

T = TypeVar("T")

#: Set (to anything but ``0``) to make the items in the caller's thread instead (one thread a process).
ENV = "EPSLOG_NO_PREFETCH"

_DONE = object()


def prefetched(items: Iterable[T], *, depth: int = 1) -> Iterator[T]:
    """The items of ``items`` in order, each made in a background thread while the caller has the one before.

    At most ``depth`` items wait made.  An exception of the producer is
    raised here, where its item would have come.  When the caller stops
    early (or on an error or an interrupt), the producer stops at its next
    item and its thread ends.
    """
    if os.environ.get(ENV, "0") != "0":
        yield from items
        return
    ready: queue.Queue = queue.Queue(maxsize=max(1, depth))
    stop = threading.Event()

    def produce() -> None:
        try:
            for item in items:
                if stop.is_set():
                    return
                _put(ready, (True, item), stop)
            _put(ready, (True, _DONE), stop)
        except BaseException as exc:  # handed to the caller, who raises it where the item would have come
            _put(ready, (False, exc), stop)

    thread = threading.Thread(target=produce, name="epslog-prefetch", daemon=True)
    thread.start()
    try:
        while True:
            ok, item = ready.get()
            if not ok:
                raise item
            if item is _DONE:
                return
            yield item
    finally:
        stop.set()
        while thread.is_alive():  # free a producer blocked on a full queue, then let it end
            try:
                ready.get(timeout=0.05)
            except queue.Empty:
                pass


def _put(ready: queue.Queue, entry, stop: threading.Event) -> None:
    while not stop.is_set():
        try:
            ready.put(entry, timeout=0.1)
            return
        except queue.Full:
            continue
