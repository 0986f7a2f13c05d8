"""Giving freed memory back to the system between the batches of a long build.

glibc's allocator keeps the pages of freed blocks (its heap only shrinks from the top, and its
mmap threshold rises after large frees), so a loop that allocates and frees arrays of many sizes
holds far more resident memory than it uses: 0.8 GB after one learned field of a 256 x 144 film
here, all of it returned by ``malloc_trim``. ``release`` trims where glibc is the allocator and
does nothing elsewhere.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import cache


@cache
def _libc():
    name = ctypes.util.find_library("c")
    try:
        lib = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return lib if lib is not None and hasattr(lib, "malloc_trim") else None


def release() -> bool:
    """Return the allocator's free pages to the system; True where that was possible."""
    lib = _libc()
    if lib is None:
        return False
    lib.malloc_trim(0)
    return True
