"""The C allocator's hold on freed memory: kept for the next arrays while a run goes on, given back between passes.

Standard library only (``ctypes`` over glibc's ``mallopt`` and
``malloc_trim``); where the C library is not glibc both are no-ops.
"""

from __future__ import annotations

#: glibc ``mallopt`` parameters (``malloc.h``) and the values set by
#: :func:`retain_freed_memory`: freed memory at the top of the heap is
#: returned to the kernel only beyond 1 GiB, and blocks up to 32 MiB (a
#: channel of a 70-minute 1 kHz log) come from the heap rather than from a
#: mapping of their own that is unmapped when freed; one arena for every
#: thread, so that the arrays a prefetching thread makes and the main thread
#: frees (:mod:`epslog.runtime.prefetch`) go back to one heap rather than
#: leaving each thread's arena to grow on its own.
MALLOC_OPTIONS = {"M_TRIM_THRESHOLD": (-1, 1 << 30), "M_MMAP_THRESHOLD": (-3, 32 << 20), "M_ARENA_MAX": (-8, 1)}


def retain_freed_memory() -> bool:
    """Have the C allocator keep freed memory for the next arrays instead of giving it back to the kernel.

    By default glibc maps each large array (a channel, an estimate, a
    temporary of the metrics) on its own and unmaps it when freed, and
    trims the heap as soon as its top is free: the next array of the same
    size is faulted in again, page by page, and zeroed by the kernel.  A
    5-minute log's validation did about 55 000 such page faults, a fifth of
    its time, and more when two processes share the memory bus.  With the
    settings of :data:`MALLOC_OPTIONS` the memory freed by one step or one
    log is reused by the next; the peak stays the same, the process just
    keeps it until it ends.

    Returns
    -------
    bool
        Whether the settings took effect: ``False`` where the C library is
        not glibc (no ``mallopt``), which only costs that speed.
    """
    import ctypes

    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    return all(mallopt(param, value) == 1 for param, value in MALLOC_OPTIONS.values())


def release_freed_memory() -> bool:
    """Give the memory the C allocator holds free back to the kernel now (glibc's ``malloc_trim``).

    :func:`retain_freed_memory` has the allocator keep what a step frees for
    the next; between two passes over a long log whose arrays differ (the
    time column's scan, then the blocks), what the first left scattered in
    the heap would only add to the second's peak.

    Returns
    -------
    bool
        Whether the C library has ``malloc_trim`` (glibc).
    """
    import ctypes

    try:
        trim = ctypes.CDLL(None).malloc_trim
    except (OSError, AttributeError):
        return False
    trim.argtypes = (ctypes.c_size_t,)
    trim(0)
    return True


def resident_bytes() -> int | None:
    """This process's resident memory now [bytes] (``/proc/self/statm``); ``None`` where the system does not tell."""
    import os

    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return None


class HeapWatch:
    """Gives the allocator's free memory back to the kernel when the process has grown since its first blocks.

    Giving it back after every block keeps a long run's peak flat but costs
    the page faults of taking it again (a fifth of a validation's time);
    giving it back only when the resident memory has grown by ``growth``
    over what it was after the first ``settle`` blocks keeps the peak as
    flat at a fraction of that.  Where the system does not tell the
    resident memory, it gives it back after every block.
    """

    def __init__(self, *, settle: int = 8, growth: float = 1.12):
        self.settle, self.growth = settle, growth
        self.seen = 0
        self.baseline = 0

    def block_done(self) -> None:
        """Call after each block."""
        self.seen += 1
        now = resident_bytes()
        if now is None:
            release_freed_memory()
            return
        if self.seen <= self.settle:  # what a block takes at most while the heap is given back after each
            self.baseline = max(self.baseline, now)
            release_freed_memory()
        elif now > self.growth * self.baseline:
            release_freed_memory()


def memory_budget() -> int:
    """The bytes one array of a run may take [bytes]: half of what this process may still allocate.

    That is the smaller of the machine's physical memory and the address
    space left under the process's limit (``ulimit -v``, ``RLIMIT_AS``): a
    grid that would not fit is refused with one error before it is made,
    rather than killed by the kernel or failed deep inside numpy.
    """
    import os

    limits = []
    try:
        limits.append(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (OSError, ValueError, AttributeError):
        pass
    try:
        import resource

        soft, _ = resource.getrlimit(resource.RLIMIT_AS)
        if soft != resource.RLIM_INFINITY:
            limits.append(max(0, soft - _virtual_bytes()))
    except (ImportError, OSError, ValueError):
        pass
    return max(1 << 20, min(limits) // 2) if limits else 1 << 34


def _virtual_bytes() -> int:
    """This process's address space in use now [bytes] (``/proc/self/statm``; 0 where the system does not tell)."""
    import os

    try:
        with open("/proc/self/statm", "rb") as f:
            return int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (OSError, ValueError, IndexError):
        return 0


def format_bytes(n: float) -> str:
    """``n`` bytes as a short text (``1.5 GB``)."""
    for unit in ("bytes", "kB", "MB", "GB", "TB"):
        if abs(n) < 1000 or unit == "TB":
            return f"{n:.0f} {unit}" if unit == "bytes" else f"{n:.3g} {unit}"
        n /= 1000
    return f"{n:.3g} TB"
