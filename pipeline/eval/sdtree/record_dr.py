"""A training pass's vertex records binned per spatial leaf in Dr.Jit (Mueller et al. 2017,
sec. 5.1: record ``radiance / pdf`` into the spatial leaf's directional tree).

Every DTree of an ``SDTree`` is at most ``max_dir_depth`` levels deep, so each of its leaves is
a union of the cells of the ``2**max_dir_depth`` square grid: summing the records per (spatial
leaf, cell) with atomic adds on the device and then per DTree leaf (``SDTree.record_grids``)
gives the energies ``SDTree.record`` would, without moving millions of records to numpy (that
transfer and the numpy descent cost as much as the pass's rendering, measured). The validity
rules are ``SDTree.record``'s: a record with a non-finite position, direction, radiance or
ratio, a negative radiance, a pdf <= 0 or a zero direction is dropped; zero radiance counts.
Import after ``mitsuba.set_variant``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.eval.sdtree.guide_dr import SpatialTreeDr, cell_of_dr
from pipeline.eval.sdtree.tree import N_LOBE_CLASSES, SDTree


def deposit(tree: SDTree, spatial: SpatialTreeDr, p: Any, wo: Any, radiance: Any, pdf: Any,
            valid: Any, selection: dict[str, Any] | None = None) -> tuple[int, int]:
    """Bin the records (mi.Point3f ``p``, mi.Vector3f ``wo``, mi.Float luminance ``radiance``
    and solid-angle ``pdf``, mi.Bool ``valid``) into ``tree``'s building DTrees; ``spatial``
    must be ``tree``'s current spatial structure. Returns (recorded, dropped) of the valid ones.

    ``selection`` (optional: ``c2`` the squared contribution of the vertex's sampled direction
    to its pixel's sample, weighted as the pixel's error is, ``pg``/``pb`` the guide's and the
    BSDF's pdf of the direction, Bool
    ``eligible`` (the guide could guide there) and ``glossy``) adds, per leaf and lobe class, the
    second moment that estimator would have with each selection probability ``a`` of
    ``tree.alpha_grid``, estimated from the eligible records (importance sampled by the mixture
    ``pdf`` they were drawn from, whatever its alpha was):
    ``E[c2 * pdf / (a * pg + (1 - a) * pb)]`` (``SDTree.record_moments``): the part of the
    pixels' error that the choice of ``a`` at these vertices changes.
    """
    import drjit as dr
    import mitsuba as mi

    if spatial.n_leaves != tree.n_leaves:
        raise ValueError(f"deposit: lookup of {spatial.n_leaves} leaves for a tree of "
                         f"{tree.n_leaves}")
    res = 1 << tree.max_dir_depth
    cells = res * res
    norm = dr.norm(wo)
    w = radiance / pdf
    ok = (valid & dr.all(dr.isfinite(p)) & dr.isfinite(norm) & (norm > 0.0)
          & dr.isfinite(radiance) & (radiance >= 0.0) & dr.isfinite(pdf) & (pdf > 0.0)
          & dr.isfinite(w))
    d = wo / dr.select(ok, norm, 1.0)
    leaf = spatial.lookup(p, ok)
    energy = dr.zeros(mi.Float, tree.n_leaves * cells)
    counts = dr.zeros(mi.UInt32, tree.n_leaves)
    dr.scatter_reduce(dr.ReduceOp.Add, energy, w, leaf * cells + cell_of_dr(d, res), ok)
    dr.scatter_reduce(dr.ReduceOp.Add, counts, mi.UInt32(1), leaf, ok)
    n_valid = dr.count(valid)
    moments = m_counts = None
    if selection is not None:
        grid = tree.alpha_grid
        c2, pg, pb = selection["c2"], selection["pg"], selection["pb"]
        use = ok & selection["eligible"] & dr.isfinite(c2) & (c2 >= 0.0)
        row = leaf * N_LOBE_CLASSES + dr.select(selection["glossy"], mi.UInt32(1), mi.UInt32(0))
        moments = dr.zeros(mi.Float, tree.n_leaves * N_LOBE_CLASSES * grid.shape[0])
        m_counts = dr.zeros(mi.UInt32, tree.n_leaves * N_LOBE_CLASSES)
        c2p = c2 * pdf
        for j, a in enumerate(grid):
            pa = float(a) * pg + (1.0 - float(a)) * pb
            # A candidate that gives the direction no density cannot estimate its light: +inf.
            term = dr.select(pa > 0.0, c2p / pa, dr.select(c2 > 0.0, dr.inf, 0.0))
            dr.scatter_reduce(dr.ReduceOp.Add, moments, term, row * grid.shape[0] + j, use)
        dr.scatter_reduce(dr.ReduceOp.Add, m_counts, mi.UInt32(1), row, use)
        dr.schedule(moments, m_counts)
    dr.eval(energy, counts, n_valid)
    counts_np = np.asarray(counts).astype(np.int64)
    recorded = int(counts_np.sum())
    dropped = int(np.asarray(n_valid).ravel()[0]) - recorded
    tree.record_grids(np.asarray(energy, dtype=np.float64).reshape(tree.n_leaves, res, res),
                      counts_np, dropped)
    if moments is not None:
        shape = (tree.n_leaves, N_LOBE_CLASSES, tree.alpha_grid.shape[0])
        tree.record_moments(np.asarray(moments, dtype=np.float64).reshape(shape),
                            np.asarray(m_counts).astype(np.int64).reshape(shape[:2]))
    return recorded, dropped
