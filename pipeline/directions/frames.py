"""Local frames, the tile partition of an image, and tile frames (DESIGN.md section 3).

``frame_from_normal`` builds the same orthonormal basis as ``mitsuba.Frame3f(n)`` (Duff et al.,
"Building an Orthonormal Basis, Revisited", JCGT 2017), so directions converted here and inside a
Mitsuba integrator agree. A tile's frame is built on the normalized mean of its valid pixels'
shading normals; all pixels of a tile share that frame and its block hierarchy.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def frame_from_normal(n: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Tangents (s, t) of unit normals ``n`` (..., 3), as ``mitsuba.Frame3f`` makes them."""
    n = np.asarray(n)
    x, y, z = n[..., 0], n[..., 1], n[..., 2]
    sign = np.copysign(1.0, z).astype(n.dtype)  # sign bit, as dr::mulsign uses it
    a = -1.0 / (sign + z)
    b = x * y * a
    s = np.stack([sign * x * x * a + 1.0, sign * b, -sign * x], axis=-1)
    t = np.stack([b, sign + y * y * a, -y], axis=-1)
    return s.astype(n.dtype), t.astype(n.dtype)


def to_local(d: np.ndarray, n: np.ndarray) -> np.ndarray:
    """World directions ``d`` (..., 3) into the frame of normals ``n`` (broadcast)."""
    s, t = frame_from_normal(n)
    return np.stack([(d * s).sum(-1), (d * t).sum(-1), (d * n).sum(-1)], axis=-1)


def to_world(local: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Local directions (..., 3) in the frame of ``n`` back to world space."""
    s, t = frame_from_normal(n)
    return local[..., :1] * s + local[..., 1:2] * t + local[..., 2:3] * n


@dataclass(frozen=True)
class TilePartition:
    """An image of ``height x width`` pixels cut into ``tile x tile`` tiles (edge tiles smaller)."""

    height: int
    width: int
    tile: int

    @property
    def rows(self) -> int:
        return -(-self.height // self.tile)

    @property
    def cols(self) -> int:
        return -(-self.width // self.tile)

    @property
    def count(self) -> int:
        return self.rows * self.cols

    def tile_of_pixels(self) -> np.ndarray:
        """(height, width) int array: the tile index (row-major) of each pixel."""
        r = np.arange(self.height) // self.tile
        c = np.arange(self.width) // self.tile
        return r[:, None] * self.cols + c[None, :]

    def bounds(self, index: int) -> tuple[int, int, int, int]:
        """(y0, y1, x0, x1) pixel bounds of tile ``index``."""
        r, c = divmod(index, self.cols)
        y0, x0 = r * self.tile, c * self.tile
        return y0, min(y0 + self.tile, self.height), x0, min(x0 + self.tile, self.width)


def tile_frames(
    normals: np.ndarray, valid: np.ndarray, tile: int
) -> tuple[TilePartition, np.ndarray, np.ndarray]:
    """Tile normals from per-pixel shading normals.

    ``normals`` (H, W, 3), ``valid`` (H, W) bool. Returns the partition, the tile normals
    (n_tiles, 3, float32) and a (n_tiles,) bool mask of tiles that have at least one valid pixel.
    A tile whose valid normals cancel out (mean shorter than 1e-3, e.g. the two sides of a thin
    sheet) takes the normal of its first valid pixel; a tile with no valid pixel gets +z.
    """
    h, w = valid.shape
    part = TilePartition(h, w, tile)
    idx = part.tile_of_pixels().ravel()
    m = valid.ravel().astype(bool)
    n = np.asarray(normals, dtype=np.float64).reshape(-1, 3)
    sums = np.stack([np.bincount(idx[m], weights=n[m, k], minlength=part.count)
                     for k in range(3)], axis=-1)
    count = np.bincount(idx[m], minlength=part.count)
    length = np.linalg.norm(sums, axis=-1)
    mean_len = length / np.maximum(count, 1)
    out = np.zeros((part.count, 3))
    out[:, 2] = 1.0
    good = (count > 0) & (mean_len >= 1e-3)
    out[good] = sums[good] / length[good, None]
    weak = (count > 0) & ~good
    if weak.any():
        order = np.flatnonzero(m)
        first = np.full(part.count, -1)
        # First valid pixel of each tile, in raster order: reverse so earlier pixels win.
        first[idx[order[::-1]]] = order[::-1]
        fb = n[first[weak]]
        out[weak] = fb / np.maximum(np.linalg.norm(fb, axis=-1, keepdims=True), 1e-30)
    return part, out.astype(np.float32), count > 0
