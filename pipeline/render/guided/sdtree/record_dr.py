"""A training pass's vertex records binned per spatial leaf in Dr.Jit (Mueller et al. 2017,
sec. 5.1: record ``radiance / pdf`` into the spatial leaf's directional tree).

Every DTree of an ``SDTree`` is at most ``max_dir_depth`` levels deep, so each of its leaves is
a union of the cells of the ``2**max_dir_depth`` square grid: summing the records per (spatial
leaf, cell) with atomic adds on the device and then per DTree leaf (``SDTree.record_grids``)
gives the energies ``SDTree.record`` would, without moving millions of records to numpy (that
transfer and the numpy descent would cost about as much as rendering the pass). The validity
rules are ``SDTree.record``'s: a record with a non-finite position, direction, radiance or
ratio, a negative radiance, a pdf <= 0 or a zero direction is dropped; zero radiance counts.
Import after ``mitsuba.set_variant``.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.render.guided.sdtree.guide_dr import SpatialTreeDr, cell_of_dr
from pipeline.render.guided.sdtree.tree import N_LOBE_CLASSES, SDTree


class PassBins:
    """One pass's records summed on the device per (spatial leaf, cell) over all its chunks,
    deposited into the tree once (``flush``): turning a leaf's grid into DTree energies is done
    in numpy, too slow to repeat for every chunk of a pass."""

    def __init__(self, tree: SDTree, spatial: SpatialTreeDr, moments: bool = False) -> None:
        import drjit as dr
        import mitsuba as mi

        if spatial.n_leaves != tree.n_leaves:
            raise ValueError(f"deposit: lookup of {spatial.n_leaves} leaves for a tree of "
                             f"{tree.n_leaves}")
        self.tree, self.spatial = tree, spatial
        self.res = 1 << tree.max_dir_depth
        self.energy = dr.zeros(mi.Float, tree.n_leaves * self.res * self.res)
        self.counts = dr.zeros(mi.UInt32, tree.n_leaves)
        self.n_valid = 0
        self.moments = self.m_counts = None
        if moments:
            self.moments = dr.zeros(mi.Float,
                                    tree.n_leaves * N_LOBE_CLASSES * tree.alpha_grid.shape[0])
            self.m_counts = dr.zeros(mi.UInt32, tree.n_leaves * N_LOBE_CLASSES)

    def add(self, p: Any, wo: Any, radiance: Any, pdf: Any, valid: Any,
            selection: dict[str, Any] | None = None) -> None:
        """Bin one chunk of records (``deposit``'s arguments); evaluated at once, so the chunk's
        record buffers can go."""
        import drjit as dr
        import mitsuba as mi

        if (selection is None) != (self.moments is None):
            raise ValueError("deposit: selection records given to bins made without moments, "
                             "or the other way round")
        cells = self.res * self.res
        norm = dr.norm(wo)
        w = radiance / pdf
        ok = (valid & dr.all(dr.isfinite(p)) & dr.isfinite(norm) & (norm > 0.0)
              & dr.isfinite(radiance) & (radiance >= 0.0) & dr.isfinite(pdf) & (pdf > 0.0)
              & dr.isfinite(w))
        d = wo / dr.select(ok, norm, 1.0)
        leaf = self.spatial.lookup(p, ok)
        dr.scatter_reduce(dr.ReduceOp.Add, self.energy, w, leaf * cells + cell_of_dr(d, self.res),
                          ok)
        dr.scatter_reduce(dr.ReduceOp.Add, self.counts, mi.UInt32(1), leaf, ok)
        n_valid = dr.count(valid)
        if selection is not None:
            grid = self.tree.alpha_grid
            c2, pg, pb = selection["c2"], selection["pg"], selection["pb"]
            use = ok & selection["eligible"] & dr.isfinite(c2) & (c2 >= 0.0)
            row = leaf * N_LOBE_CLASSES + dr.select(selection["glossy"], mi.UInt32(1),
                                                    mi.UInt32(0))
            c2p = c2 * pdf
            for j, a in enumerate(grid):
                pa = float(a) * pg + (1.0 - float(a)) * pb
                # A candidate that gives the direction no density cannot estimate its light: +inf.
                term = dr.select(pa > 0.0, c2p / pa, dr.select(c2 > 0.0, dr.inf, 0.0))
                dr.scatter_reduce(dr.ReduceOp.Add, self.moments, term,
                                  row * grid.shape[0] + j, use)
            dr.scatter_reduce(dr.ReduceOp.Add, self.m_counts, mi.UInt32(1), row, use)
            dr.schedule(self.moments, self.m_counts)
        dr.eval(self.energy, self.counts, n_valid)
        self.n_valid += int(np.asarray(n_valid).ravel()[0])

    def flush(self) -> tuple[int, int]:
        """Deposit the sums into the tree's building DTrees (and moments); (recorded, dropped)
        of the valid records."""
        tree = self.tree
        counts_np = np.asarray(self.counts).astype(np.int64)
        recorded = int(counts_np.sum())
        dropped = self.n_valid - recorded
        tree.record_grids(np.asarray(self.energy, dtype=np.float64).reshape(
            tree.n_leaves, self.res, self.res), counts_np, dropped)
        if self.moments is not None:
            shape = (tree.n_leaves, N_LOBE_CLASSES, tree.alpha_grid.shape[0])
            tree.record_moments(np.asarray(self.moments, dtype=np.float64).reshape(shape),
                                np.asarray(self.m_counts).astype(np.int64).reshape(shape[:2]))
        return recorded, dropped


def deposit(tree: SDTree, spatial: SpatialTreeDr, p: Any, wo: Any, radiance: Any, pdf: Any,
            valid: Any, selection: dict[str, Any] | None = None) -> tuple[int, int]:
    """Bin the records (mi.Point3f ``p``, mi.Vector3f ``wo``, mi.Float luminance ``radiance``
    and solid-angle ``pdf``, mi.Bool ``valid``) into ``tree``'s building DTrees; ``spatial``
    must be ``tree``'s current spatial structure. Returns (recorded, dropped) of the valid ones.
    Several chunks of one pass: ``PassBins.add`` each, then ``flush`` once.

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
    bins = PassBins(tree, spatial, selection is not None)
    bins.add(p, wo, radiance, pdf, valid, selection)
    return bins.flush()
