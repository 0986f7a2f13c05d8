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
from pipeline.directions.guiding import (
    DEFAULT_FLOOR,
    LeafDistribution,
    leaf_probabilities,
    probabilities_from_cdf,
)
from pipeline.directions.hierarchy import Hierarchy
from pipeline.jit import aligned


class LeafDistributionDr:
    """Dr.Jit arrays of a LeafDistribution: sample and pdf per lane, pixel index per lane."""

    def __init__(self, dist: LeafDistribution) -> None:
        self._setup(dist.hierarchy, lambda rows: dist.cdf[rows], dist.pixels)

    @classmethod
    def from_values(cls, hierarchy: Hierarchy, values: np.ndarray,
                    floor: float = DEFAULT_FLOOR) -> LeafDistributionDr:
        """``LeafDistributionDr(LeafDistribution(hierarchy, values, floor))`` without the float64
        tables, a block of pixels at a time (a depth-3 guide of a 96 x 54 film has 21 M leaves:
        whole-array passes cost seconds, mostly in fresh memory)."""
        depth = hierarchy.leaves[0]
        areas = B.block_area(depth)
        values = np.asarray(values)
        if values.ndim != 2 or values.shape[1] != hierarchy.n_leaves:
            raise ValueError(f"values must be (pixels, {hierarchy.n_leaves}), got {values.shape}")

        def cdf(rows: slice) -> np.ndarray:
            w = leaf_probabilities(values[rows], areas, floor)
            return np.cumsum(w, axis=1, out=w)

        obj = cls.__new__(cls)
        obj._setup(hierarchy, cdf, values.shape[0])
        return obj

    def _setup(self, hierarchy: Hierarchy, cdf_rows, pixels: int) -> None:
        """Float32 tables from the float64 CDF rows ``cdf_rows(slice)`` (non-decreasing)."""
        import drjit as dr
        import mitsuba as mi

        self._dr, self._mi = dr, mi
        k = hierarchy.n_leaves
        depth, iu, iv = hierarchy.leaves
        areas = B.block_area(depth)
        cdf32 = np.empty((pixels, k), np.float32)
        density = np.empty((pixels, k), np.float32)
        step = max(1, (1 << 20) // k)
        for r0 in range(0, pixels, step):
            rows = slice(r0, min(r0 + step, pixels))
            # Rounding to float32 is monotone: the CDF stays non-decreasing.
            c32 = np.minimum(cdf_rows(rows).astype(np.float32), np.float32(1.0))
            c32[:, -1] = 1.0
            cdf32[rows] = c32
            density[rows] = probabilities_from_cdf(c32) / areas[None, :]
        self._cdf32 = cdf32
        inv_n = np.ldexp(1.0, -2 * depth.astype(np.int64))
        self.n_leaves = k
        self.max_depth = hierarchy.max_depth
        self.cdf = mi.Float(aligned(cdf32.ravel()))
        self.density = mi.Float(aligned(density.ravel()))
        self.leaf_u0 = mi.Float(aligned(iu * inv_n))
        self.leaf_v0 = mi.Float(aligned(iv * inv_n))
        self.leaf_size = mi.Float(aligned(inv_n))
        # Largest float32 inside each leaf: u0 + s * size can round up onto the next leaf's edge.
        below = np.float32(0.0)
        self.leaf_u1 = mi.Float(aligned(np.nextafter(((iu + 1) * inv_n).astype(np.float32), below)))
        self.leaf_v1 = mi.Float(aligned(np.nextafter(((iv + 1) * inv_n).astype(np.float32), below)))
        self.table = mi.Int32(hierarchy.node_table.ravel())

    @property
    def probs(self) -> np.ndarray:
        """(pixels, leaves) float64: the probabilities this float32 sampler realizes."""
        return probabilities_from_cdf(self._cdf32)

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
