"""Sparse sample buffers: the R-network's radiance inputs (paper sections 4.1 and 6.1).

A buffer at (samples per block ``spb``, depth d) holds, for every valid pixel and for each sampled
parent block of depth d - 1, the 16 children's features R^j: mean RGB radiance of ``spb`` uniform
samples inside the child (in the tile frame, like the GT), their sample variance (averaged over
RGB; 0 when spb = 1, where it is unknown, not zero) and ``count``, the samples that were traced:
those above the pixel's own surface. Directions below it carry zero radiance by definition (as in
the GT), so the mean divides by ``spb``; a block entirely below has count 0 and mean 0, and a
padding parent row (id -1) has count 0 too. Samples are independent of the GT samples.

Nested densities: per depth the largest ``spb`` of the manifest is traced once, and the spb-k
buffer is the statistics of the first k samples of each block. Buffers at different densities are
refinements of one another (the spb-1 buffer is the first sample of every larger one), as the
runtime's "resample" action makes them, not independent draws.

Which parents (never from the GT, which is the training target: a GT firefly must not choose its
own parent): depth 1 has one, the root. The depth-(d+1) buffer's parents are depth-d blocks drawn
among those the depth-d buffer sampled (the children of its parents), so every stored parent's
ancestors are stored parents and refinement chains exist in the data. All of them while there are
at most ``parents_per_tile``; else each tile draws ``parents_per_tile`` without replacement from a
mixture: with weight ``1 - uniform_fraction`` proportional to the tile's energy in the candidate in
the depth-d buffer at the largest spb (sum over the tile's pixels of the luminance of the sample
mean), with weight ``uniform_fraction`` uniformly. The chosen ids are stored with the buffer.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.directions import blocks as B
from pipeline.directions.square import square_to_local
from pipeline.groundtruth.field import pixel_rays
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
    count: np.ndarray
    """(P, K, 16) uint16 samples traced in each child (above the pixel's surface; <= spb)."""
    rays: int
    """Rays traced for this buffer; buffers that share samples (nested spb) count them once, in
    the largest."""
    samples: np.ndarray | None = None
    """(P, K, 16, spb, 3) float32 the radiance of every sample (only when asked for)."""


def choose_parents(prev: SampleBuffer | None, tile_of_pixel: np.ndarray, n_tiles: int,
                   depth: int, per_tile: int, uniform_fraction: float,
                   rng: np.random.Generator) -> np.ndarray:
    """(T, K, 3) parent ids for depth-``depth`` buffers (see the module docstring).

    ``prev`` is the depth-``depth - 1`` buffer (ignored at depth 1); its children are the
    candidates and its means their energy. Draws without replacement, all tiles at once, by the
    Gumbel-top-k trick (the same distribution as successive proportional draws)."""
    if depth == 1:
        return np.zeros((n_tiles, 1, 3), np.int32)
    if prev is None or prev.depth != depth - 1:
        raise ValueError(f"depth-{depth} parents need the depth-{depth - 1} buffer")
    kp = prev.parents.shape[1]
    pid = prev.parents  # (T, Kp, 3)
    cd, ciu, civ = B.children(np.maximum(pid[..., 0], 0), np.maximum(pid[..., 1], 0),
                              np.maximum(pid[..., 2], 0))  # (T, Kp, 16)
    cand = np.stack([cd, ciu, civ], -1).reshape(n_tiles, kp * 16, 3)
    ok = np.broadcast_to((pid[..., 0] >= 0)[..., None], cd.shape).reshape(n_tiles, kp * 16)
    n_ok = ok.sum(1)
    k = min(per_tile, kp * 16)
    lum = prev.mean @ LUMINANCE.astype(np.float32)  # (P, Kp, 16)
    energy = np.zeros((n_tiles, kp * 16))
    np.add.at(energy, tile_of_pixel, lum.reshape(len(lum), kp * 16).astype(np.float64))
    energy = np.where(ok, np.maximum(np.nan_to_num(energy), 0.0), 0.0)
    total = energy.sum(1, keepdims=True)
    uniform = ok / np.maximum(n_ok, 1)[:, None]
    prob = np.where(total > 0, (1 - uniform_fraction) * energy / np.where(total > 0, total, 1)
                    + uniform_fraction * uniform, uniform)
    # Draw among candidates with positive probability only (mixture weights can be exactly 0);
    # where a tile has at most k candidates, all of them are taken.
    with np.errstate(divide="ignore"):
        keys = np.log(prob) + rng.gumbel(size=prob.shape)
    keys = np.where(prob > 0, keys, -np.inf)
    keys = np.where(ok & (n_ok <= k)[:, None], np.inf, keys)
    order = np.argsort(-keys, axis=1, kind="stable")[:, :k]
    picked = np.take_along_axis(cand, order[..., None], 1)  # (T, k, 3)
    live = np.take_along_axis(keys, order, 1) > -np.inf
    # Sorted by (iu, iv) within a tile, padding rows last.
    n_side = B.blocks_per_axis(depth - 1)
    flat = np.where(live, picked[..., 1].astype(np.int64) * n_side + picked[..., 2],
                    np.iinfo(np.int64).max)
    srt = np.argsort(flat, axis=1, kind="stable")
    picked = np.take_along_axis(picked, srt[..., None], 1)
    live = np.take_along_axis(live, srt, 1)
    return np.where(live[..., None], picked, -1).astype(np.int32)


def _flat(a: np.ndarray, sl: slice, kind: type = np.float32) -> np.ndarray:
    return np.ascontiguousarray(a[sl].ravel().astype(kind))


def _prefix_stats(radiance: np.ndarray, active: np.ndarray, k: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Mean (..., 3), RGB-averaged sample variance (...) and count (...) of the first ``k``
    samples of (..., S, 3) ``radiance`` (``active``: (..., S) traced)."""
    x = radiance[..., :k, :].astype(np.float64)
    # A non-finite sample makes non-finite statistics, which the stage reports; no warnings.
    with np.errstate(invalid="ignore", over="ignore"):
        mean = x.mean(-2)
        if k > 1:
            # Two-pass about the mean: no cancellation for very bright blocks.
            var = ((x - mean[..., None, :]) ** 2).sum((-2, -1)) / (3 * (k - 1))
        else:
            var = np.zeros(x.shape[:-2])
        count = active[..., :k].sum(-1)
        return mean.astype(np.float32), var.astype(np.float32), count.astype(np.uint16)


def trace_buffers(tracer: IncidentRadianceTracer, points: np.ndarray, normals: np.ndarray,
                  frame_normals: np.ndarray, tile_of_pixel: np.ndarray, parents: np.ndarray,
                  depth: int, spbs: Sequence[int], seed: int,
                  keep_samples: bool = False) -> list[SampleBuffer]:
    """The nested buffers (one per ``spbs``, ascending) of children of ``parents`` (from
    ``choose_parents`` for ``depth``): ``max(spbs)`` samples per child are traced once and each
    buffer holds the statistics of a prefix of them.

    One Dr.Jit kernel per batch of pixels: lane -> (pixel, parent, child, sample); every random
    number comes from ``seed``. ``keep_samples`` also returns every sample's radiance.
    """
    dr, mi = tracer._dr, tracer._mi
    spbs = sorted(int(s) for s in spbs)
    s_max = spbs[-1]
    p, k = len(points), parents.shape[1]
    pid = parents[tile_of_pixel]  # (P, K, 3)
    present = pid[..., 0] >= 0
    cd, ciu, civ = B.children(np.maximum(pid[..., 0], 0), np.maximum(pid[..., 1], 0),
                              np.maximum(pid[..., 2], 0))  # (P, K, 16)
    u0, _, v0, _ = B.block_bounds(cd, ciu, civ)
    size = np.ldexp(1.0, -2 * cd.astype(np.int64))
    live_block = np.broadcast_to(present[..., None], cd.shape)
    mean = {s: np.zeros((p, k, 16, 3), np.float32) for s in spbs}
    var = {s: np.zeros((p, k, 16), np.float32) for s in spbs}
    count = {s: np.zeros((p, k, 16), np.uint16) for s in spbs}
    samples = np.zeros((p, k, 16, s_max, 3), np.float32) if keep_samples else None
    per_pixel = k * 16 * s_max
    chunk = max(1, tracer.rays_per_batch // per_pixel)
    rays = 0
    for c, start in enumerate(range(0, p, chunk)):
        sl = slice(start, min(start + chunk, p))
        n = sl.stop - sl.start
        _, pt, nrm, frame, sampler = pixel_rays(
            tracer, points[sl], normals[sl], frame_normals[sl], per_pixel,
            uint32_seed(seed, "buffer", depth, c))
        block = dr.arange(mi.UInt32, n * per_pixel) // s_max  # (pixel, parent, child) index

        bu = dr.gather(mi.Float, mi.Float(_flat(u0, sl)), block)
        bv = dr.gather(mi.Float, mi.Float(_flat(v0, sl)), block)
        bs = dr.gather(mi.Float, mi.Float(_flat(size, sl)), block)
        live = dr.gather(mi.Bool, mi.Bool(_flat(live_block, sl, bool)), block)
        xi = sampler.next_2d()
        w = frame.to_world(mi.Vector3f(*square_to_local(dr.fma(xi.x, bs, bu),
                                                         dr.fma(xi.y, bs, bv))))
        active = live & (dr.dot(w, nrm) > 0)
        radiance = tracer.radiance(pt, nrm, w, active, sampler)
        dr.eval(radiance, active)
        shape = (n, k, 16, s_max)
        r = np.stack([np.asarray(radiance[ch]) for ch in range(3)], -1).reshape(*shape, 3)
        act = np.asarray(active).reshape(shape)
        rays += int(act.sum())
        for s in spbs:
            mean[s][sl], var[s][sl], count[s][sl] = _prefix_stats(r, act, s)
        if samples is not None:
            samples[sl] = r
    return [SampleBuffer(s, depth, parents, mean[s], var[s], count[s],
                         rays if s == s_max else 0,
                         samples[..., :s, :] if samples is not None else None)
            for s in spbs]


def trace_buffer(tracer: IncidentRadianceTracer, points: np.ndarray, normals: np.ndarray,
                 frame_normals: np.ndarray, tile_of_pixel: np.ndarray, parents: np.ndarray,
                 depth: int, spb: int, seed: int) -> SampleBuffer:
    """One buffer alone (``trace_buffers`` with a single density)."""
    return trace_buffers(tracer, points, normals, frame_normals, tile_of_pixel, parents, depth,
                         [spb], seed)[0]
