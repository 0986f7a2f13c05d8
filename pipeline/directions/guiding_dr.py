"""The leaf guiding distribution of ``guiding`` in Dr.Jit, for use inside Mitsuba integrators.

Same distribution, sampled in O(1): each pixel's leaves get an alias table (``alias``), one
32-bit word a leaf holding its threshold and its alias. A leaf is drawn with two reads (the
word, then the leaf's box) and the point inside it from the same numbers; the threshold's
uniform number is reused, rescaled, for the point's u. The quantized thresholds define the
probabilities (``probs``): ``pdf`` is exactly what ``sample`` realizes, up to float32 rounding
of the density (a leaf whose realized probability is zero is never sampled and has pdf 0; BSDF
sampling in the MIS mixture covers it). Point location is one read of a finest-cell -> leaf
table (hierarchies of depth <= ``CELL_TABLE_DEPTH``) or a descent of the node table, one read a
level. Call after ``mitsuba.set_variant``.
"""

from __future__ import annotations

import numpy as np

from pipeline.directions import blocks as B
from pipeline.directions.alias import AliasTables, alias_bits, alias_tables
from pipeline.directions.guiding import DEFAULT_FLOOR, LeafDistribution, leaf_probabilities
from pipeline.directions.hierarchy import Hierarchy
from pipeline.jit import aligned

CELL_TABLE_DEPTH = 3
"""Hierarchies at most this deep locate points by one read of a (4^d)^2-cell leaf table."""
_ROWS = 1 << 16
"""Pixels whose alias tables are built at once (bounds the build's float64 scratch)."""


class LeafDistributionDr:
    """Dr.Jit arrays of a LeafDistribution: sample and pdf per lane, pixel index per lane."""

    def __init__(self, dist: LeafDistribution) -> None:
        self._setup(dist.hierarchy, lambda rows: dist.probs[rows], dist.pixels)

    @classmethod
    def from_values(cls, hierarchy: Hierarchy, values: np.ndarray,
                    floor: float = DEFAULT_FLOOR) -> LeafDistributionDr:
        """``LeafDistributionDr(LeafDistribution(hierarchy, values, floor))`` without the float64
        tables of the whole film, a block of pixels at a time."""
        areas = B.block_area(hierarchy.leaves[0])
        values = np.asarray(values)
        if values.ndim != 2 or values.shape[1] != hierarchy.n_leaves:
            raise ValueError(f"values must be (pixels, {hierarchy.n_leaves}), got {values.shape}")
        obj = cls.__new__(cls)
        obj._setup(hierarchy, lambda rows: leaf_probabilities(values[rows], areas, floor),
                   values.shape[0])
        return obj

    def _setup(self, hierarchy: Hierarchy, prob_rows, pixels: int) -> None:
        """Float32 tables from the float64 probability rows ``prob_rows(slice)``."""
        import drjit as dr
        import mitsuba as mi

        self._dr, self._mi = dr, mi
        k = hierarchy.n_leaves
        depth, iu, iv = hierarchy.leaves
        areas = B.block_area(depth)
        abits = alias_bits(k)
        words = np.empty((pixels, 1 << abits), np.uint32)
        density = np.empty((pixels, k), np.float32)
        for r0 in range(0, pixels, _ROWS):
            rows = slice(r0, min(r0 + _ROWS, pixels))
            tables = alias_tables(prob_rows(rows))
            words[rows] = tables.words
            density[rows] = tables.realized() / areas[None, :]
        self._tables = AliasTables(words, abits, k)
        self.pixels = int(pixels)
        self.n_leaves = k
        self.abits = abits
        self.max_depth = hierarchy.max_depth
        self.words = mi.UInt32(aligned(words.ravel(), np.uint32))
        self.density = mi.Float(aligned(density.ravel()))
        inv_n = np.ldexp(1.0, -2 * depth.astype(np.int64))
        self.leaf_u0 = mi.Float(aligned(iu * inv_n))
        self.leaf_v0 = mi.Float(aligned(iv * inv_n))
        self.leaf_size = mi.Float(aligned(inv_n))
        # Largest float32 inside each leaf: u0 + s * size can round up onto the next leaf's edge.
        below = np.float32(0.0)
        self.leaf_u1 = mi.Float(aligned(np.nextafter(((iu + 1) * inv_n).astype(np.float32), below)))
        self.leaf_v1 = mi.Float(aligned(np.nextafter(((iv + 1) * inv_n).astype(np.float32), below)))
        self.table = mi.Int32(hierarchy.node_table.ravel())
        self.cells = None
        if self.max_depth <= CELL_TABLE_DEPTH:
            m = int(B.blocks_per_axis(self.max_depth))
            c = (np.arange(m) + 0.5) / m
            cu, cv = (a.ravel() for a in np.meshgrid(c, c, indexing="ij"))
            self.cells_per_axis = m
            self.cells = mi.UInt32(aligned(hierarchy.leaf_of(cu, cv), np.uint32))

    @property
    def probs(self) -> np.ndarray:
        """(pixels, leaves) float64: the probabilities this float32 sampler realizes."""
        return self._tables.realized()

    def sample(self, pixel, s_leaf, s_uv, active=True):
        """(UInt32 pixel, Float, Point2f) -> (Point2f uv, Float pdf over the square)."""
        dr, mi = self._dr, self._mi
        kp = 1 << self.abits
        j = dr.minimum(mi.UInt32(s_leaf * float(kp)), kp - 1)
        word = dr.gather(mi.UInt32, self.words, pixel * kp + j, active)
        t = mi.Float(word >> self.abits) * float(np.ldexp(1.0, -(31 - self.abits)))
        take = s_uv.x < t
        k = dr.select(take, j, word & (kp - 1))
        # The threshold's number, rescaled, is uniform on [0, 1) given the choice.
        su = dr.select(take, s_uv.x / t, (s_uv.x - t) / (1.0 - t))
        size = dr.gather(mi.Float, self.leaf_size, k, active)
        u0 = dr.gather(mi.Float, self.leaf_u0, k, active)
        v0 = dr.gather(mi.Float, self.leaf_v0, k, active)
        u1 = dr.gather(mi.Float, self.leaf_u1, k, active)
        v1 = dr.gather(mi.Float, self.leaf_v1, k, active)
        uv = mi.Point2f(dr.minimum(dr.fma(dr.clip(su, 0.0, 1.0), size, u0), u1),
                        dr.minimum(dr.fma(s_uv.y, size, v0), v1))
        pdf = dr.gather(mi.Float, self.density, pixel * self.n_leaves + k, active)
        return uv, pdf

    def leaf_of(self, uv, active=True):
        """Leaf index (UInt32) of each point of the square."""
        dr, mi = self._dr, self._mi
        if self.cells is not None:
            m = self.cells_per_axis
            a = mi.UInt32(dr.clip(dr.floor(uv.x * m), 0, m - 1))
            b = mi.UInt32(dr.clip(dr.floor(uv.y * m), 0, m - 1))
            return dr.gather(mi.UInt32, self.cells, a * m + b, active)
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
