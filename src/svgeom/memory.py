"""How the process allocator treats a bake's short-lived large arrays.

A light's bake allocates and frees the same few tens of megabytes of temporaries again and again. glibc
serves arrays above its mmap threshold with fresh pages (a page fault each, on first touch) and returns
freed heap memory to the system past its trim threshold, so every light pays for memory the previous one
just gave back. ``keep_freed_memory`` raises those thresholds (``mallopt``): freed memory stays in the
process for the next light. `bench/batch.py --half 0` (32 of zdm2's lights on one thread): 1.66 s → 1.40 s.
The price is that the process keeps its peak memory until it exits — right for a bake or a worker.
"""

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_TOP_PAD, M_MMAP_THRESHOLD = -1, -2, -3
_done: list = []


def keep_freed_memory() -> bool:
    """Tune glibc's allocator once per process (see above); False where there is no glibc to tune."""
    if _done:
        return _done[0]
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        _done.append(False)
        return False
    ok = bool(mallopt(M_MMAP_THRESHOLD, 32 << 20) and mallopt(M_TRIM_THRESHOLD, 1 << 30)
              and mallopt(M_TOP_PAD, 256 << 20))
    _done.append(ok)
    return ok
