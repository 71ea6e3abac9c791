"""Keep freed tensor memory in the process (glibc malloc) instead of returning it to the kernel.

By default glibc serves every allocation above a (dynamic) threshold with a fresh ``mmap`` and
gives memory at the top of the heap back to the kernel as soon as it is freed. A network forward
on the CPU allocates and frees the same multi-megabyte temporaries every frame, so each frame
pays the kernel's page faults again: on 2 cores this made the map decoder's BEV cross-attention
about twice as slow as the arithmetic needs. :func:`tune_cpu_allocator` raises both thresholds
once, so a steady stream of frames reuses the heap (the process then keeps its peak working set,
a few hundred MB for the shipped configs). Without glibc (macOS, musl) it does nothing.
"""
from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD = -1      # from glibc's malloc.h
M_MMAP_THRESHOLD = -3
MMAP_THRESHOLD_MAX = 32 << 20     # glibc's cap on 64-bit (HEAP_MAX_SIZE / 2)

_done = None


def tune_cpu_allocator(trim_threshold: int = 1 << 30, mmap_threshold: int = MMAP_THRESHOLD_MAX
                       ) -> bool:
    """Raise glibc's trim and mmap thresholds (bytes) for this process. Idempotent; returns True
    when the allocator was tuned, False where there is no glibc ``mallopt``."""
    global _done
    if _done is None:
        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            mallopt = libc.mallopt
        except (OSError, AttributeError):
            _done = False
        else:
            mallopt.argtypes, mallopt.restype = [ctypes.c_int, ctypes.c_int], ctypes.c_int
            _done = bool(mallopt(M_TRIM_THRESHOLD, trim_threshold)) and \
                bool(mallopt(M_MMAP_THRESHOLD, min(mmap_threshold, MMAP_THRESHOLD_MAX)))
    return _done
