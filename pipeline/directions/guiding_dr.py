"""The leaf guiding distribution of ``guiding`` in Dr.Jit, for use inside Mitsuba integrators.

Same distribution, float32: the CDF is rounded to float32 once, and the probabilities are the
differences of that rounded CDF, so ``pdf`` is exactly what ``sample`` realizes (a leaf whose
float32 probability rounds to zero is never sampled and has pdf 0; BSDF sampling in the MIS
mixture covers it). Leaf selection is one ``dr.binary_search`` over the pixel's CDF row; point
location descends the node table, one gather per depth level. Call after ``mitsuba.set_variant``.
"""

from __future__ import annotations

import numpy as np

from pipeline.directions import blocks as B
from pipeline.directions.guiding import LeafDistribution, probabilities_from_cdf


class LeafDistributionDr:
    """Dr.Jit arrays of a LeafDistribution: sample and pdf per lane, pixel index per lane."""

    def __init__(self, dist: LeafDistribution) -> None:
        import drjit as dr
        import mitsuba as mi

        self._dr, self._mi = dr, mi
        k = dist.hierarchy.n_leaves
        cdf32 = dist.cdf.astype(np.float32)
        cdf32 = np.maximum.accumulate(cdf32, axis=1)
        cdf32[:, -1] = 1.0
        probs = probabilities_from_cdf(cdf32)
        self.probs = probs
        """(pixels, leaves) float64: the probabilities this float32 sampler realizes."""
        density = (probs / dist.areas[None, :]).astype(np.float32)
        inv_n = np.ldexp(1.0, -2 * dist.depth.astype(np.int64))
        self.n_leaves = k
        self.max_depth = dist.hierarchy.max_depth
        self.cdf = mi.Float(cdf32.ravel())
        self.density = mi.Float(density.ravel())
        self.leaf_u0 = mi.Float((dist.iu * inv_n).astype(np.float32))
        self.leaf_v0 = mi.Float((dist.iv * inv_n).astype(np.float32))
        self.leaf_size = mi.Float(inv_n.astype(np.float32))
        # Largest float32 inside each leaf: u0 + s * size can round up onto the next leaf's edge.
        below = np.float32(0.0)
        self.leaf_u1 = mi.Float(np.nextafter(((dist.iu + 1) * inv_n).astype(np.float32), below))
        self.leaf_v1 = mi.Float(np.nextafter(((dist.iv + 1) * inv_n).astype(np.float32), below))
        self.table = mi.Int32(dist.hierarchy.node_table.ravel())

    def sample(self, pixel, s_leaf, s_uv, active=True):
        """(UInt32 pixel, Float, Point2f) -> (Point2f uv, Float pdf over the square)."""
        dr, mi = self._dr, self._mi
        base = pixel * self.n_leaves
        k = dr.binary_search(
            0, self.n_leaves - 1,
            lambda i: dr.gather(mi.Float, self.cdf, base + i, active) <= s_leaf,
        )
        size = dr.gather(mi.Float, self.leaf_size, k, active)
        u0 = dr.gather(mi.Float, self.leaf_u0, k, active)
        v0 = dr.gather(mi.Float, self.leaf_v0, k, active)
        u1 = dr.gather(mi.Float, self.leaf_u1, k, active)
        v1 = dr.gather(mi.Float, self.leaf_v1, k, active)
        uv = mi.Point2f(dr.minimum(dr.fma(s_uv.x, size, u0), u1),
                        dr.minimum(dr.fma(s_uv.y, size, v0), v1))
        pdf = dr.gather(mi.Float, self.density, base + k, active)
        return uv, pdf

    def leaf_of(self, uv, active=True):
        """Leaf index (UInt32) of each point of the square."""
        dr, mi = self._dr, self._mi
        entry = mi.Int32(0)
        for level in range(1, self.max_depth + 1):
            n = float(1 << (2 * level))
            a = mi.Int32(dr.clip(dr.floor(uv.x * n), 0, n - 1)) % B.SPLIT
            b = mi.Int32(dr.clip(dr.floor(uv.y * n), 0, n - 1)) % B.SPLIT
            inside = entry >= 0
            nxt = dr.gather(mi.Int32, self.table, dr.maximum(entry, 0) * B.CHILDREN
                            + a * B.SPLIT + b, active & inside)
            entry = dr.select(inside, nxt, entry)
        return mi.UInt32(-(entry + 1))

    def pdf(self, pixel, uv, active=True):
        """Density over the square at ``uv`` for each lane's pixel."""
        dr, mi = self._dr, self._mi
        k = self.leaf_of(uv, active)
        return dr.gather(mi.Float, self.density, pixel * self.n_leaves + k, active)
