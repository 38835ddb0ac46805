"""Keep freed tensor memory in the process instead of returning it to the OS after every step.

The batched simulator allocates and frees many mid-sized temporaries per step. glibc's default
thresholds hand such blocks back to the kernel (``munmap``/trim) and fault them in again on the next
step: at B = 256 that was ~1100 page faults per ORCA step. Raising the mmap and trim thresholds keeps
them in the heap (the same effect as ``MALLOC_MMAP_THRESHOLD_``/``MALLOC_TRIM_THRESHOLD_``).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
_MMAP_THRESHOLD = 32 * 1024 * 1024  # glibc's maximum on 64-bit
_TRIM_THRESHOLD = 1024 * 1024 * 1024


def tune_allocator() -> bool:
    """Raise glibc's mmap/trim thresholds for this process; returns whether it applied (False on
    non-glibc platforms, or when ``EBCADRL_NO_MALLOPT`` is set)."""
    if os.environ.get("EBCADRL_NO_MALLOPT"):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    ok = mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD) == 1
    return bool(mallopt(_M_TRIM_THRESHOLD, _TRIM_THRESHOLD) == 1 and ok)
