"""Numpy arrays handed to Dr.Jit so that its kernel cache hits.

Dr.Jit bakes the alignment of a buffer it reads from numpy into a kernel's loads (``align 64``
or ``align 1``): the same computation fed arrays that happen to start at other addresses
compiles a new kernel (a path tracer's megakernel: most of a second) on every call.
"""

from __future__ import annotations

import numpy as np

JIT_ALIGNMENT = 64
"""Bytes: Dr.Jit bakes the alignment of a buffer it reads from numpy into the kernel's loads
(``align 64`` or ``align 1``), so one kernel fed unaligned views compiles anew on every call."""


def aligned(a: np.ndarray, dtype: type = np.float32) -> np.ndarray:
    """A C-contiguous copy of ``a`` whose data starts on a ``JIT_ALIGNMENT`` boundary: arrays
    made from it hit Dr.Jit's kernel cache whatever buffer the values came from."""
    a = np.asarray(a, dtype)
    item = np.dtype(dtype).itemsize
    raw = np.empty(a.size + JIT_ALIGNMENT // item, dtype)
    skip = (-raw.ctypes.data % JIT_ALIGNMENT) // item
    out = raw[skip:skip + a.size].reshape(a.shape)
    out[...] = a
    return out
