"""Giving freed memory back to the system between the batches of a long build.

glibc's allocator keeps the pages of freed blocks (its heap only shrinks from the top, and its
mmap threshold rises after large frees), so a loop that allocates and frees arrays of many sizes
holds far more resident memory than it uses: 0.8 GB after one learned field of a 256 x 144 film
here, all of it returned by ``malloc_trim``. ``release`` trims where glibc is the allocator and
does nothing elsewhere; ``resident`` and ``reset_peak`` read and restart what the system counts.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import cache
from pathlib import Path


@cache
def _libc():
    name = ctypes.util.find_library("c")
    try:
        lib = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return lib if lib is not None and hasattr(lib, "malloc_trim") else None


def resident(field: str = "VmRSS") -> int:
    """This process's resident set (``VmRSS``) or its peak (``VmHWM``) in bytes; 0 where
    ``/proc`` does not say (not Linux)."""
    try:
        lines = Path("/proc/self/status").read_text().splitlines()
    except OSError:
        return 0
    for line in lines:
        if line.startswith(field + ":"):
            return int(line.split()[1]) * 1024
    return 0


def reset_peak() -> bool:
    """Restart the peak resident set (``VmHWM``) from the current one; True where possible."""
    try:
        Path("/proc/self/clear_refs").write_text("5")
        return True
    except OSError:
        return False


def release() -> bool:
    """Return the allocator's free pages to the system; True where that was possible."""
    lib = _libc()
    if lib is None:
        return False
    lib.malloc_trim(0)
    return True
