"""Keep freed memory in the process (glibc), for the batched loop's many short-lived arrays.

A batch of 1000 vehicles makes arrays of 40-300 KB at every numpy operation and frees them at the
next. glibc's defaults give memory above 128 KB back to the kernel at once (mmap threshold, heap
trim), so the next array of that size faults its pages in again. Measured here, 2026-12-13, the
two runs taken in turn three times: `scripts/study --draws 500 --batch 500 --workers 2` took 45.8 s
with this and 52.2 s without (median; ratio 0.875, system time 1.0 s against 11.0 s). This sets both
thresholds high for the calling process; elsewhere than glibc it does nothing."""

from __future__ import annotations

import ctypes
import ctypes.util

M_TRIM_THRESHOLD, M_MMAP_THRESHOLD = -1, -3
_done = False


def keep_freed_memory(trim: int = 1 << 30, mmap: int = 32 << 20) -> bool:
    """mallopt(M_TRIM_THRESHOLD, trim) and mallopt(M_MMAP_THRESHOLD, mmap) (32 MB: glibc's maximum);
    True when glibc took both."""
    global _done
    if _done:
        return True
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name or "libc.so.6")
        ok = bool(libc.mallopt(M_TRIM_THRESHOLD, trim)) and bool(libc.mallopt(M_MMAP_THRESHOLD, mmap))
    except (OSError, AttributeError):
        return False
    _done = ok
    return ok
