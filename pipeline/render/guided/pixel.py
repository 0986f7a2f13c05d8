"""``PixelGuide``: a per-pixel ``DirectionGuide`` of a film (one leaf distribution a pixel).

Each film pixel has a piecewise-constant distribution over its square (``LeafDistributionDr``),
the frame normal that maps the square to directions, and a selection probability. A guide
direction is ``Frame3f(n).to_world(square_to_local(uv))``, its solid-angle density
``p_square(uv(w)) * max(cos(w), 0) / pi`` (0 below the frame's horizon). The frame is the
pixel's own normal, or (``vertex_frame``) each path's vertex where its normal agrees with the
pixel's within ``VERTEX_GATE``. Create after ``mitsuba.set_variant``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import drjit as dr
import mitsuba as mi
import numpy as np

from pipeline.directions.guiding import LeafDistribution
from pipeline.directions.guiding_dr import LeafDistributionDr
from pipeline.directions.square import INV_PI, local_to_square, square_to_local
from pipeline.jit import aligned

VERTEX_GATE = 0.95
"""Cosine between a path's vertex normal and its pixel's above which a per-vertex-frame guide
is used (``PixelGuide.vertex_frame``)."""


@dataclass
class PixelGuide:
    """Per-pixel guide of a film: leaf distributions, tile-frame normals and selection alpha."""

    dist: LeafDistributionDr
    """Rows are film pixels, row = y * width + x."""
    normals: Any
    """mi.Vector3f of width * height unit tile-frame normals (world space)."""
    alpha: Any
    """mi.Float of width * height guide selection probabilities in [0, 1)."""
    width: int
    height: int
    vertex_frame: bool = False
    """False: the guide's square lives in the frame of ``normals`` (the pixel centre's vertex,
    or its tile). True: in the frame of each path's own vertex, and only where that vertex's
    normal is within ``VERTEX_GATE`` of the pixel's (elsewhere alpha is 0): a pixel whose
    footprint spans two surfaces guides only the paths on the surface its guide was built on."""
    per_pixel = True

    def at(self, si: Any, pixel: Any, active: Any) -> Any:
        n_pix = dr.gather(mi.Vector3f, self.normals, pixel, active)
        if not self.vertex_frame:
            return pixel, mi.Frame3f(n_pix), mi.Bool(True)
        n = si.sh_frame.n
        n = dr.select(dr.dot(n, si.to_world(si.wi)) < 0, -n, n)
        return pixel, mi.Frame3f(n), dr.dot(n, n_pix) >= VERTEX_GATE

    def alpha_at(self, ctx: Any, active: Any) -> Any:
        return dr.select(ctx[2], dr.gather(mi.Float, self.alpha, ctx[0], active), 0.0)

    def sample(self, ctx: Any, s_leaf: Any, s_uv: Any, active: Any) -> Any:
        pixel, frame, _ = ctx
        uv, _ = self.dist.sample(pixel, s_leaf, s_uv, active)
        x, y, z = square_to_local(uv.x, uv.y)
        return frame.to_world(mi.Vector3f(x, y, z))

    def pdf(self, ctx: Any, d: Any, active: Any) -> Any:
        pixel, frame, _ = ctx
        local = frame.to_local(d)
        u, v, valid = local_to_square(local.x, local.y, local.z)
        active = active & valid
        p_sq = self.dist.pdf(pixel, mi.Point2f(u, v), active)
        return dr.select(active, p_sq * dr.maximum(local.z, 0.0) * INV_PI, 0.0)

    @classmethod
    def from_numpy(cls, dist: LeafDistribution | LeafDistributionDr, normals: np.ndarray,
                   alpha: np.ndarray | float, width: int, height: int,
                   vertex_frame: bool = False) -> PixelGuide:
        """Build from numpy: ``normals`` (P, 3) or (3,), ``alpha`` (P,) or a scalar.

        Normals are normalized; alpha is clipped to [0, 1] (NaN -> 0). alpha = 1 is unbiased only
        where the tile hemisphere covers the BSDF's support.
        """
        p = int(width) * int(height)
        if isinstance(dist, LeafDistribution):
            dist = LeafDistributionDr(dist)
        if dist.pixels != p:
            raise ValueError(f"the guide must have {p} rows (width * height), got {dist.pixels}")
        n = np.broadcast_to(np.asarray(normals, dtype=np.float64), (p, 3))
        norm = np.linalg.norm(n, axis=1, keepdims=True)
        if not np.all(np.isfinite(n)) or np.any(norm == 0):
            raise ValueError("tile normals must be finite and non-zero")
        n = (n / norm).astype(np.float32)
        a = np.broadcast_to(np.asarray(alpha, dtype=np.float64), (p,))
        a = np.clip(np.nan_to_num(a, nan=0.0), 0.0, 1.0).astype(np.float32)
        return cls(dist=dist, normals=mi.Vector3f(*(mi.Float(aligned(n[:, k])) for k in range(3))),
                   alpha=mi.Float(aligned(a)),
                   width=int(width), height=int(height), vertex_frame=bool(vertex_frame))
