"""Dr.Jit lookup, sampling and pdf of an SD-tree guide (Mueller, Gross & Novak 2017), for use
inside a Mitsuba integrator's symbolic loops.

The sampling DTree of every spatial leaf is rasterized (``SDTree.to_grids``) into a res x res
grid over Mueller's cylindrical square (``tree.dir_to_square``). Per leaf, the grid's CDF is
rounded to float32 once, made non-decreasing, its last entry set to 1.0, and the probabilities are
the differences of that rounded CDF (as ``pipeline.directions.guiding_dr``): the density ``pdf``
reports is exactly the one ``sample`` realizes over the cells. A cell whose float32 probability is
zero is never sampled and has pdf 0 (BSDF sampling in the integrator's mixture covers it).

Everything traces symbolically: the spatial descent is a symbolic loop that starts at a voxel
table's node (``voxels``), the cell choice a search of the leaf's CDF row restricted to the range
of cells the sample's bucket can reach (``cell_ranges``; a full binary search over every cell of
the leaf would dominate a guided vertex's cost). ``sample`` returns ``pdf(leaf, d)`` of the
direction it made, so sampling weights and MIS weights of the integrator use the same function of
the direction (a float32 round trip can move a point within ~1e-7 of a cell edge to the
neighbouring cell; the density is then that cell's). Memory: two float32 and two uint32 tables
of n_leaves * res**2 entries (2048 leaves at res 64: 32 MiB each). Create after
``mitsuba.set_variant``.
"""

from __future__ import annotations

import numpy as np

from pipeline.render.guided.sdtree.tree import FOUR_PI, ONE_MINUS, SDTree
from pipeline.render.guided.sdtree.voxels import VOXEL_LEVELS, start_nodes

INV_TWO_PI = float(1.0 / (2.0 * np.pi))


def dir_to_square_dr(d):
    """mi.Vector3f world unit directions -> mi.Point2f in [0, 1)^2 (float32, clamped)."""
    import drjit as dr
    import mitsuba as mi

    u = dr.clip(dr.fma(d.z, 0.5, 0.5), 0.0, ONE_MINUS)
    v = dr.atan2(d.y, d.x) * INV_TWO_PI
    v = dr.clip(dr.select(v < 0.0, v + 1.0, v), 0.0, ONE_MINUS)
    return mi.Point2f(u, v)


def square_to_dir_dr(uv):
    """mi.Point2f on the square -> mi.Vector3f world unit directions."""
    import drjit as dr
    import mitsuba as mi

    z = dr.fma(uv.x, 2.0, -1.0)
    r = dr.safe_sqrt(dr.fma(-z, z, 1.0))
    s, c = dr.sincos(uv.y * (2.0 * np.pi))
    return mi.Vector3f(r * c, r * s, z)


def cell_of_dr(d, res: int):
    """Cell (mi.UInt32 ``iu * res + iv``) of the res x res grid over the square of world unit
    directions."""
    import drjit as dr
    import mitsuba as mi

    uv = dir_to_square_dr(d)
    iu = dr.minimum(mi.UInt32(uv.x * res), res - 1)
    iv = dr.minimum(mi.UInt32(uv.y * res), res - 1)
    return iu * res + iv


def cell_ranges(cdf32: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row of a (n, cells) float32 CDF and per bucket ``b`` of ``[b / cells, (b + 1) /
    cells)``: the range ``[lo, hi]`` (uint32, each (n, cells)) that holds the cell
    ``#{i: cdf[i] <= s}`` of every ``s`` in the bucket (``lo = #{cdf <= b / cells}``, ``hi =
    #{cdf < (b + 1) / cells}``, at most ``cells - 1``). ``cdf * cells`` is exact in float64
    (cells a power of two), so the bounds are exact too."""
    n, cells = cdf32.shape
    x = cdf32.astype(np.float64) * cells
    rows = np.repeat(np.arange(n, dtype=np.int64) * (cells + 1), cells)
    # cdf <= b / cells  <=>  ceil(x) <= b;   cdf < (b + 1) / cells  <=>  floor(x) <= b.
    up = np.clip(np.ceil(x).astype(np.int64), 0, cells).ravel()
    down = np.clip(np.floor(x).astype(np.int64), 0, cells).ravel()
    lo = np.cumsum(np.bincount(rows + up, minlength=n * (cells + 1)).reshape(n, cells + 1),
                   axis=1)[:, :cells]
    hi = np.cumsum(np.bincount(rows + down, minlength=n * (cells + 1)).reshape(n, cells + 1),
                   axis=1)[:, :cells]
    hi = np.minimum(hi, cells - 1)
    return np.minimum(lo, hi).astype(np.uint32), hi.astype(np.uint32)


class SpatialTreeDr:
    """Dr.Jit tables of an SDTree's spatial binary tree: the leaf of a position, per lane.

    The descent starts at the node a voxel grid gives for the position
    (``voxels``; per axis ``2**ceil(depth / 3)`` voxels, at most 64): usually a leaf, so no
    descent step runs."""

    def __init__(self, tree: SDTree, levels: int | None = None) -> None:
        import drjit as dr
        import mitsuba as mi

        self._dr, self._mi = dr, mi
        self.n_leaves = tree.n_leaves
        self.axis = mi.Int32(tree.axis)
        self.split = mi.Float(tree.split)
        self.child = mi.UInt32(np.maximum(tree.child, 0).astype(np.uint32))
        self.leaf_id = mi.UInt32(np.maximum(tree.leaf_id, 0).astype(np.uint32))
        if levels is None:  # as fine as the tree is deep (a shallow tree: a small table)
            levels = min(max(-(-tree.depth // 3), 1), VOXEL_LEVELS)
        bounds, lo, scale, start = start_nodes(tree, levels)
        self.levels = int(levels)
        self.bounds = mi.Float(bounds.ravel())
        self.lo = [float(x) for x in lo]
        self.scale = [float(x) for x in scale]
        self.start = mi.UInt32(start.astype(np.uint32))

    def _voxel(self, c, a: int, r):
        """Voxel index (mi.Int32) of float32 coordinates ``c`` along axis ``a``; ``r`` the
        (opaque) voxels per axis."""
        dr, mi = self._dr, self._mi
        c = dr.select(dr.isnan(c), dr.inf, c)  # NaN < split is False: the upper side, as +inf
        # Opaque, as r: a literal would compile one kernel per box and per grid resolution.
        x = (c - dr.opaque(mi.Float, self.lo[a])) * dr.opaque(mi.Float, self.scale[a])
        i = mi.Int32(dr.clip(x, 0.0, mi.Float(r - 1)))
        base = a * (r + 1)
        below = c < dr.gather(mi.Float, self.bounds, mi.UInt32(base + i))
        above = c >= dr.gather(mi.Float, self.bounds, mi.UInt32(base + i + 1))
        return dr.clip(i - dr.select(below, 1, 0) + dr.select(above, 1, 0), 0, r - 1)

    def lookup(self, p, active=True):
        """Spatial leaf id (mi.UInt32) of each mi.Point3f; points outside the box go to the leaf
        that the point clamped into the box would (the descent only compares with splits).

        The descent is a symbolic loop, not one unrolled step per tree level: the kernel is the
        same whatever the tree's depth, so a guide refined between training passes does not
        recompile the renderer's kernels."""
        dr, mi = self._dr, self._mi
        axis, split, child = self.axis, self.split, self.child
        r = dr.opaque(mi.Int32, 1 << self.levels)
        voxel = (self._voxel(p.x, 0, r) * r + self._voxel(p.y, 1, r)) * r + self._voxel(p.z, 2, r)
        node0 = dr.gather(mi.UInt32, self.start, mi.UInt32(voxel))

        def body(node, p):
            ax = dr.gather(mi.Int32, axis, node)
            sp = dr.gather(mi.Float, split, node)
            first = dr.gather(mi.UInt32, child, node)
            coord = dr.select(ax == 0, p.x, dr.select(ax == 1, p.y, p.z))
            nxt = first + dr.select(coord < sp, mi.UInt32(0), mi.UInt32(1))
            return dr.select(ax >= 0, nxt, node), p

        node, _ = dr.while_loop(
            state=(node0, p),
            cond=lambda node, p: dr.gather(mi.Int32, axis, node) >= 0,
            body=body, labels=("node", "p"), label="sdtree-lookup")
        return dr.gather(mi.UInt32, self.leaf_id, node, active)


class SDTreeGuideDr:
    """Dr.Jit tables of an SDTree's sampling distributions: lookup, sample and pdf per lane."""

    def __init__(self, tree: SDTree, resolution: int | None = None,
                 min_samples: int = 64) -> None:
        import drjit as dr
        import mitsuba as mi

        self._dr, self._mi = dr, mi
        res = 1 << tree.max_dir_depth if resolution is None else int(resolution)
        grids = tree.to_grids(res)
        n, cells = grids.shape[0], res * res
        self.resolution = res
        self.n_leaves = n
        self.depth = tree.depth
        cdf32 = np.cumsum(grids.reshape(n, cells), axis=1).astype(np.float32)
        cdf32 = np.maximum.accumulate(cdf32, axis=1)
        cdf32[:, -1] = 1.0
        self.probs = np.diff(cdf32.astype(np.float64), axis=1, prepend=0.0)
        """(n_leaves, res * res) float64: the cell probabilities this float32 sampler realizes
        (cell ``k = iu * res + iv``)."""
        self.cdf = mi.Float(cdf32.ravel())
        lo, hi = cell_ranges(cdf32)
        self.bucket_lo = mi.UInt32(lo.ravel())
        self.bucket_hi = mi.UInt32(hi.ravel())
        self.pdf_table = mi.Float((self.probs * (cells / FOUR_PI)).astype(np.float32).ravel())
        edges = np.arange(res + 1, dtype=np.float64) / res
        self.cell_lo = mi.Float(edges[:-1].astype(np.float32))
        # Largest float32 inside each cell: lo + s * size can round up onto the next cell's edge.
        self.cell_hi = mi.Float(np.nextafter(edges[1:].astype(np.float32), np.float32(0.0)))
        self.spatial = SpatialTreeDr(tree)
        self.alpha = tree.alpha.copy()
        """(n_leaves, 2) the tree's selection probabilities per leaf and lobe class when this
        guide was built (``SDTree.alpha``)."""
        self.trained = np.array([(not t.is_uniform) and t.n_samples >= min_samples
                                 for t in tree.sampling], dtype=bool)
        """Per leaf: its sampling distribution was learned from at least ``min_samples`` records
        (an untrained leaf is uniform over the sphere: half of it below any surface)."""

    def lookup(self, p, active=True):
        """Spatial leaf id (mi.UInt32) of each mi.Point3f (``SpatialTreeDr.lookup``)."""
        return self.spatial.lookup(p, active)

    def sample_square(self, leaf, s1, s2, active=True):
        """(UInt32 leaf, Float, Point2f) -> (Point2f uv, UInt32 cell k = iu * res + iv)."""
        dr, mi = self._dr, self._mi
        cells = self.resolution * self.resolution
        base = leaf * cells
        # The cell k = #{i: cdf[i] <= s1} lies in the range of s1's bucket (``cell_ranges``):
        # a search over that range only (most ranges hold 1-2 cells), not over all cells.
        b = base + dr.minimum(mi.UInt32(s1 * float(cells)), cells - 1)
        lo = dr.gather(mi.UInt32, self.bucket_lo, b, active)
        hi = dr.gather(mi.UInt32, self.bucket_hi, b, active)

        def body(lo, hi, s1):
            mid = (lo + hi) >> 1
            le = dr.gather(mi.Float, self.cdf, base + mid, active) <= s1
            return dr.select(le, mid + 1, lo), dr.select(le, hi, mid), s1

        k, _, _ = dr.while_loop(state=(lo, hi, s1), cond=lambda lo, hi, s1: lo < hi, body=body,
                                labels=("lo", "hi", "s1"), label="sdtree-cell")
        iu = k // self.resolution
        iv = k - iu * self.resolution
        size = 1.0 / self.resolution
        u = dr.minimum(dr.fma(s2.x, size, dr.gather(mi.Float, self.cell_lo, iu, active)),
                       dr.gather(mi.Float, self.cell_hi, iu, active))
        v = dr.minimum(dr.fma(s2.y, size, dr.gather(mi.Float, self.cell_lo, iv, active)),
                       dr.gather(mi.Float, self.cell_hi, iv, active))
        return mi.Point2f(u, v), mi.UInt32(k)

    def sample(self, leaf, s1, s2, active=True):
        """(UInt32 leaf, Float s1 for the cell, Point2f s2 in the cell) -> (Vector3f world
        direction, Float solid-angle pdf ``pdf(leaf, d)``)."""
        uv, _ = self.sample_square(leaf, s1, s2, active)
        d = square_to_dir_dr(uv)
        return d, self.pdf(leaf, d, active)

    def cell_of(self, d):
        """Grid cell (UInt32 ``iu * res + iv``) of world directions."""
        return cell_of_dr(d, self.resolution)

    def pdf(self, leaf, d, active=True):
        """Solid-angle pdf (mi.Float) of the leaf's guide at world direction d (0 if inactive)."""
        dr, mi = self._dr, self._mi
        k = self.cell_of(d)
        return dr.gather(mi.Float, self.pdf_table, leaf * (self.resolution ** 2) + k, active)

    def square_pdf_image(self, leaf_id: int) -> np.ndarray:
        """(res, res) float64 density over the square ``[iu, iv]`` of one leaf (for plots)."""
        res = self.resolution
        return self.probs[int(leaf_id)].reshape(res, res) * (res * res)
