"""Sparse sample buffers: the R-network's radiance inputs (paper sections 4.1 and 6.1).

A buffer at (samples per block ``spb``, depth d) holds, for every valid pixel and for each sampled
parent block of depth d - 1, the 16 children's features R^j: mean RGB radiance of ``spb`` uniform
samples inside the child (in the tile frame, like the GT), their sample variance (averaged over
RGB; 0 when spb = 1) and the count. Samples are independent of the GT samples.

Which parents: all of them while a depth has at most ``parents_per_tile`` (depth 1: the root;
depth 2: the 16 depth-1 blocks with the default 16). Deeper, each tile draws ``parents_per_tile``
parents without replacement from a mixture: with weight ``1 - uniform_fraction`` proportional to
the tile's GT energy in the parent (sum over the tile's pixels of luminance x area), with weight
``uniform_fraction`` uniformly. The chosen ids are stored with the buffer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.directions import blocks as B
from pipeline.directions.square import square_to_local
from pipeline.groundtruth.field import block_means, pixel_rays
from pipeline.imaging import LUMINANCE
from pipeline.render.tracer import IncidentRadianceTracer
from pipeline.seeds import uint32_seed


@dataclass(frozen=True)
class SampleBuffer:
    spb: int
    depth: int
    parents: np.ndarray
    """(T, K, 3) int32 parent ids (depth, iu, iv) per tile; rows of -1 pad tiles with fewer."""
    mean: np.ndarray
    """(P, K, 16, 3) float32 child means (pixel P uses its tile's parents)."""
    var: np.ndarray
    """(P, K, 16) float32 sample variance of the child samples, averaged over RGB."""
    rays: int


def choose_parents(gt: np.ndarray, tile_of_pixel: np.ndarray, n_tiles: int, depth: int,
                   per_tile: int, uniform_fraction: float,
                   rng: np.random.Generator) -> np.ndarray:
    """(T, K, 3) parent ids for depth-``depth`` buffers (see the module docstring)."""
    pd = depth - 1
    n_side = 4 ** pd
    total = n_side * n_side
    k = min(total, per_tile)
    out = np.full((n_tiles, k, 3), -1, dtype=np.int32)
    if k == total:
        iu, iv = np.divmod(np.arange(total), n_side)
        out[:] = np.stack([np.full(total, pd), iu, iv], -1)
        return out
    lum = gt @ LUMINANCE.astype(np.float32)  # (P, G, G)
    energy = block_means(lum[..., None], pd)[..., 0].reshape(len(gt), total)
    for t in range(n_tiles):
        e = energy[tile_of_pixel == t].sum(0) if np.any(tile_of_pixel == t) else np.zeros(total)
        e = np.maximum(np.nan_to_num(e), 0.0)
        prob = np.full(total, 1.0 / total)
        if e.sum() > 0:
            prob = (1 - uniform_fraction) * e / e.sum() + uniform_fraction * prob
        # Draw among blocks with positive probability only (mixture weights can be exactly 0).
        nz = np.flatnonzero(prob > 0)
        pick = rng.choice(nz, size=min(k, len(nz)), replace=False, p=prob[nz] / prob[nz].sum())
        pick.sort()
        iu, iv = np.divmod(pick, n_side)
        out[t, :len(pick)] = np.stack([np.full(len(pick), pd), iu, iv], -1)
    return out


def _flat(a: np.ndarray, sl: slice, kind: type = np.float32) -> np.ndarray:
    return np.ascontiguousarray(a[sl].ravel().astype(kind))


def trace_buffer(tracer: IncidentRadianceTracer, points: np.ndarray, normals: np.ndarray,
                 frame_normals: np.ndarray, tile_of_pixel: np.ndarray, parents: np.ndarray,
                 depth: int, spb: int, seed: int) -> SampleBuffer:
    """Trace the buffer of children of ``parents`` (from ``choose_parents`` for ``depth``).

    One Dr.Jit kernel per batch of pixels: lane -> (pixel, parent, child, sample); every random
    number comes from ``seed``.
    """
    dr, mi = tracer._dr, tracer._mi
    p, k = len(points), parents.shape[1]
    pid = parents[tile_of_pixel]  # (P, K, 3)
    present = pid[..., 0] >= 0
    cd, ciu, civ = B.children(np.maximum(pid[..., 0], 0), np.maximum(pid[..., 1], 0),
                              np.maximum(pid[..., 2], 0))  # (P, K, 16)
    u0, _, v0, _ = B.block_bounds(cd, ciu, civ)
    size = np.ldexp(1.0, -2 * cd.astype(np.int64))
    live_block = np.broadcast_to(present[..., None], cd.shape)
    mean = np.zeros((p, k, 16, 3), np.float32)
    var = np.zeros((p, k, 16), np.float32)
    per_pixel = k * 16 * spb
    chunk = max(1, tracer.rays_per_batch // per_pixel)
    rays = 0
    for c, start in enumerate(range(0, p, chunk)):
        sl = slice(start, min(start + chunk, p))
        n = sl.stop - sl.start
        _, pt, nrm, frame, sampler = pixel_rays(
            tracer, points[sl], normals[sl], frame_normals[sl], per_pixel,
            uint32_seed(seed, "buffer", spb, depth, c))
        block = dr.arange(mi.UInt32, n * per_pixel) // spb  # (pixel, parent, child) index

        bu = dr.gather(mi.Float, mi.Float(_flat(u0, sl)), block)
        bv = dr.gather(mi.Float, mi.Float(_flat(v0, sl)), block)
        bs = dr.gather(mi.Float, mi.Float(_flat(size, sl)), block)
        live = dr.gather(mi.Bool, mi.Bool(_flat(live_block, sl, bool)), block)
        xi = sampler.next_2d()
        w = frame.to_world(mi.Vector3f(*square_to_local(dr.fma(xi.x, bs, bu),
                                                         dr.fma(xi.y, bs, bv))))
        active = live & (dr.dot(w, nrm) > 0)
        radiance = tracer.radiance(pt, nrm, w, active, sampler)
        m = dr.block_sum(radiance, spb) / spb
        outs = [m, dr.count(active)]
        if spb > 1:
            # Two-pass variance about the block mean (no cancellation, no float32 overflow of
            # sum(x^2) for very bright blocks).
            dev = radiance - dr.gather(mi.Color3f, m, dr.arange(mi.UInt32, dr.width(radiance))
                                       // spb)
            sq = dr.block_sum(dev * dev, spb)
            outs.append((sq[0] + sq[1] + sq[2]) / (3 * (spb - 1)))
        dr.eval(*outs)
        mean[sl] = np.stack([np.asarray(m[ch]) for ch in range(3)], -1).reshape(n, k, 16, 3)
        rays += int(outs[1][0])
        if spb > 1:
            var[sl] = np.asarray(outs[2]).reshape(n, k, 16)
    return SampleBuffer(spb, depth, parents, mean, var, rays)
