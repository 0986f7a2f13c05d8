"""Aligned inputs keep Dr.Jit's kernel cache hitting (a new kernel per call cost most of a
second each in the adaptive sampler)."""

from __future__ import annotations

import numpy as np

from pipeline.jit import JIT_ALIGNMENT, aligned


def test_aligned_copies_values_on_the_boundary():
    base = np.arange(103, dtype=np.float64)
    for view in (base, base[1:], base[3:50].reshape(1, -1)):
        a = aligned(view)
        assert a.ctypes.data % JIT_ALIGNMENT == 0 and a.flags.c_contiguous
        assert a.dtype == np.float32 and np.array_equal(a, view.astype(np.float32))


def test_the_tracer_reuses_its_kernel_for_unaligned_views(mi):
    import drjit as dr

    from pipeline.render.tracer import IncidentRadianceTracer
    from tests.render.cornell import cornell

    tracer = IncidentRadianceTracer(cornell(mi, "cornell", 8), 4)
    rng = np.random.default_rng(0)
    n = 2001
    pts = np.zeros((n + 3, 3), np.float32)
    pts[:, 1] = 0.5
    nrm = np.tile(np.array([0.0, 1.0, 0.0], np.float32), (n + 3, 1))
    d = rng.normal(size=(n + 3, 3)).astype(np.float32)
    d[:, 1] = np.abs(d[:, 1])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    dr.set_flag(dr.JitFlag.KernelHistory, True)
    try:
        tracer.trace(pts[:n], nrm[:n], d[:n], seed=1)
        dr.kernel_history()
        for k in (1, 2, 3):  # other lengths (channel rows start at other offsets), other seeds
            tracer.trace(pts[:n + k], nrm[:n + k], d[:n + k], seed=2 + k)
        hist = [h for h in dr.kernel_history() if "cache_hit" in h]
    finally:
        dr.set_flag(dr.JitFlag.KernelHistory, False)
    assert hist and all(h["cache_hit"] for h in hist), [h["cache_hit"] for h in hist]
