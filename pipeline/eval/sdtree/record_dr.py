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
from pipeline.eval.sdtree.tree import SDTree


def _finite(x: Any) -> Any:
    import drjit as dr

    return dr.isfinite(x)


def deposit(tree: SDTree, spatial: SpatialTreeDr, p: Any, wo: Any, radiance: Any, pdf: Any,
            valid: Any) -> tuple[int, int]:
    """Bin the records (mi.Point3f ``p``, mi.Vector3f ``wo``, mi.Float luminance ``radiance``
    and solid-angle ``pdf``, mi.Bool ``valid``) into ``tree``'s building DTrees; ``spatial``
    must be ``tree``'s current spatial structure. Returns (recorded, dropped) of the valid ones.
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
    ok = (valid & _finite(p.x) & _finite(p.y) & _finite(p.z) & _finite(norm) & (norm > 0.0)
          & _finite(radiance) & (radiance >= 0.0) & _finite(pdf) & (pdf > 0.0) & _finite(w))
    d = wo / dr.select(ok, norm, 1.0)
    leaf = spatial.lookup(p, ok)
    energy = dr.zeros(mi.Float, tree.n_leaves * cells)
    counts = dr.zeros(mi.UInt32, tree.n_leaves)
    dr.scatter_reduce(dr.ReduceOp.Add, energy, w, leaf * cells + cell_of_dr(d, res), ok)
    dr.scatter_reduce(dr.ReduceOp.Add, counts, mi.UInt32(1), leaf, ok)
    n_valid = dr.count(valid)
    dr.eval(energy, counts, n_valid)
    counts_np = np.asarray(counts).astype(np.int64)
    recorded = int(counts_np.sum())
    dropped = int(np.asarray(n_valid).ravel()[0]) - recorded
    tree.record_grids(np.asarray(energy, dtype=np.float64).reshape(tree.n_leaves, res, res),
                      counts_np, dropped)
    return recorded, dropped
