"""Freed memory goes back to the system between batches (``pipeline.memory``)."""

from __future__ import annotations

import numpy as np


def test_release_returns_the_pages_of_freed_small_arrays():
    from pipeline.memory import release, resident

    # 100 KB arrays live on glibc's heap (below its mmap threshold); keeping every 8th pins
    # the heap's top, so freeing the others returns nothing by itself.
    blocks = [np.ones(12_500) for _ in range(3000)]  # 300 MB, every page touched
    keep = blocks[::8]
    del blocks
    before = resident()
    assert release()
    after = resident()
    assert before - after > 100 * 2**20, (before, after)
    assert all(float(k[0]) == 1.0 for k in keep)
