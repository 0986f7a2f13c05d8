"""The piecewise-constant guiding distribution over the leaves of a hierarchy (DESIGN.md section 7).

One hierarchy (a tile's), one row of leaf values per pixel. A leaf k is chosen with probability

    P_k = (max(value_k, 0) * area_k + floor * E * area_k) / ((1 + floor) * E),   E = sum max(v, 0) a

(a mixture of the energy-proportional choice and a uniform-by-area floor, so no leaf has zero
probability; a row of zeros or non-finite values is uniform), then a uniform point inside it. The
density over the square is ``P_k / area_k`` on leaf k.

Probabilities are defined by the float CDF the sampler searches, so ``pdf`` is exactly the density
``sample`` realizes, in float64 here and in float32 in the Dr.Jit version (``guiding_dr``).
"""

from __future__ import annotations

import numpy as np

from pipeline.directions import blocks as B
from pipeline.directions.hierarchy import Hierarchy

DEFAULT_FLOOR = 0.01


def leaf_probabilities(values: np.ndarray, areas: np.ndarray, floor: float) -> np.ndarray:
    """Selection probabilities (P, K) from leaf values (P, K) and areas (K,)."""
    if floor < 0:
        raise ValueError(f"floor must be >= 0, got {floor}")
    v = np.nan_to_num(np.asarray(values, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    energy = np.maximum(v, 0.0) * areas
    total = energy.sum(axis=1, keepdims=True)
    w = energy + floor * total * areas
    w = np.where(total > 0, w, areas)  # nothing to guide toward: uniform over the square
    return w / w.sum(axis=1, keepdims=True)


def cdf_from_probabilities(probs: np.ndarray, dtype: type = np.float64) -> np.ndarray:
    """Row-wise inclusive CDF in ``dtype``, monotone, ending at exactly 1."""
    cdf = np.cumsum(probs, axis=1).astype(dtype)
    cdf = np.maximum.accumulate(cdf, axis=1)
    cdf[:, -1] = 1.0
    return np.minimum(cdf, dtype(1.0))


def probabilities_from_cdf(cdf: np.ndarray) -> np.ndarray:
    """The probabilities a CDF realizes (differences computed in float64)."""
    c = np.asarray(cdf, dtype=np.float64)
    return np.diff(c, axis=1, prepend=0.0)


def search_cdf(cdf: np.ndarray, rows: np.ndarray, s: np.ndarray) -> np.ndarray:
    """First k with ``cdf[row, k] > s`` (vectorized bisection, ceil(log2 K) passes)."""
    k_max = cdf.shape[1] - 1
    lo = np.zeros(s.shape, dtype=np.int64)
    hi = np.full(s.shape, k_max, dtype=np.int64)
    for _ in range(max(1, int(np.ceil(np.log2(k_max + 1))) + 1)):
        mid = (lo + hi) // 2
        right = cdf[rows, mid] <= s
        lo = np.where(right, mid + 1, lo)
        hi = np.where(right, hi, mid)
    return np.minimum(lo, k_max)


class LeafDistribution:
    """Guiding distributions of the pixels of one tile over its hierarchy's leaves."""

    def __init__(self, hierarchy: Hierarchy, values: np.ndarray,
                 floor: float = DEFAULT_FLOOR) -> None:
        values = np.asarray(values, dtype=np.float64)
        if values.ndim == 1:
            values = values[None, :]
        if values.ndim != 2 or values.shape[1] != hierarchy.n_leaves:
            raise ValueError(f"values must be (pixels, {hierarchy.n_leaves}), got {values.shape}")
        self.hierarchy = hierarchy
        self.floor = float(floor)
        self.depth, self.iu, self.iv = hierarchy.leaves
        self.areas = B.block_area(self.depth)
        self.cdf = cdf_from_probabilities(leaf_probabilities(values, self.areas, self.floor))
        self.probs = probabilities_from_cdf(self.cdf)

    @property
    def pixels(self) -> int:
        return self.cdf.shape[0]

    def sample(self, s_leaf: np.ndarray, s_u: np.ndarray, s_v: np.ndarray,
               pixel: np.ndarray | int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Three uniform numbers per sample -> (u, v, pdf over the square)."""
        s_leaf = np.asarray(s_leaf, dtype=np.float64)
        rows = np.broadcast_to(np.asarray(pixel, dtype=np.int64), s_leaf.shape)
        k = search_cdf(self.cdf, rows, s_leaf)
        u0, u1, v0, v1 = B.block_bounds(self.depth[k], self.iu[k], self.iv[k])
        u = np.minimum(u0 + np.asarray(s_u) * (u1 - u0), np.nextafter(u1, 0.0))
        v = np.minimum(v0 + np.asarray(s_v) * (v1 - v0), np.nextafter(v1, 0.0))
        return u, v, self.probs[rows, k] / self.areas[k]

    def pdf(self, u: np.ndarray, v: np.ndarray, pixel: np.ndarray | int = 0) -> np.ndarray:
        """Density over the square at (u, v)."""
        k = self.hierarchy.leaf_of(u, v)
        rows = np.broadcast_to(np.asarray(pixel, dtype=np.int64), k.shape)
        return self.probs[rows, k] / self.areas[k]
