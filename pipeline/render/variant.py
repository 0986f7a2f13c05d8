"""Choosing and activating a Mitsuba variant (llvm_ad_rgb by default, cuda_ad_rgb on request)."""

from __future__ import annotations

import os

from pipeline.errors import InputError
from pipeline.render.llvm import INSTALL_HINT, configure_libllvm

SUPPORTED = ("llvm_ad_rgb", "cuda_ad_rgb")
MIN_THREADS = 2


def init_mitsuba(variant: str = "llvm_ad_rgb", threads: int | None = None, source: str = "variant"):
    """Import mitsuba, activate ``variant`` and return the module.

    ``source`` names where the variant came from (e.g. ``--variant`` or a manifest field) so the
    error says what to change. Raises InputError when the variant cannot run on this machine.
    """
    if variant not in SUPPORTED:
        raise InputError(f"{source}: unknown variant {variant!r} (expected one of {SUPPORTED})")
    if variant.startswith("llvm") and not configure_libllvm():
        raise InputError(f"{source} = {variant!r}: {INSTALL_HINT}")
    import drjit as dr
    import mitsuba as mi

    if variant.startswith("cuda"):
        if not dr.has_backend(dr.JitBackend.CUDA):
            raise InputError(f"{source} = {variant!r}: no CUDA GPU or driver is available on this "
                             "machine; use llvm_ad_rgb")
    try:
        mi.set_variant(variant)
    except (ImportError, AttributeError, RuntimeError) as e:
        raise InputError(f"{source} = {variant!r}: Mitsuba cannot use this variant here: {e}"
                         ) from None
    if threads is not None and variant.startswith("llvm"):
        # Measured with mitsuba 3.9.1 / drjit 1.5.0: with a thread count of 1, reading any EXR
        # (mi.Bitmap, an envmap) deadlocks in OpenEXR's thread pool. Two is the floor.
        dr.set_thread_count(max(MIN_THREADS, int(threads)))
    return mi


def threads_per_worker(workers: int) -> int:
    """Dr.Jit threads for each of ``workers`` processes sharing this machine's cores."""
    return max(1, (os.cpu_count() or 1) // max(1, workers))
