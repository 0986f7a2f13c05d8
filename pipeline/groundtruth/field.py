"""Ground-truth incident radiance fields (paper sections 3 and 6.1; DESIGN.md sections 2-3).

For each valid pixel, the cosine-weighted mean incident radiance on a G x G grid over the square of
its *tile's* frame: each cell (row i over u, column j over v) gets ``spc`` stratified uniform
samples, mapped to directions in the tile frame. A direction below the pixel's own surface (the
"uncovered domain" where the pixel and tile hemispheres differ) carries zero integrand and is not
traced, so ``pi * mean(field)`` is the pixel's irradiance. With ``spc >= 2`` each cell also gets the
standard error of its mean (of the luminance).

Everything per ray runs in one Dr.Jit kernel per batch (sample positions from the ray index,
directions, tracing, the reduction to cells); only cell values come back to numpy.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.directions.square import square_to_local
from pipeline.imaging import LUMINANCE
from pipeline.render.tracer import IncidentRadianceTracer
from pipeline.seeds import uint32_seed


@dataclass(frozen=True)
class Fields:
    values: np.ndarray
    """(P, G, G, 3) float32 cell means."""
    stderr: np.ndarray | None
    """(P, G, G) float32 standard error of each cell's luminance mean (None if spc == 1)."""
    rays: int
    """Rays actually traced (directions below a pixel's surface are not)."""


def _vec3(mi: Any, a: np.ndarray, cls: Any) -> Any:
    a = np.ascontiguousarray(np.asarray(a, dtype=np.float32).T)
    return cls(*(mi.Float(a[k]) for k in range(3)))


def pixel_rays(tracer: IncidentRadianceTracer, points: np.ndarray, normals: np.ndarray,
               frame_normals: np.ndarray, per_pixel: int, seed: int):
    """Dr.Jit context for ``per_pixel`` rays of each of P pixels: (pixel index per lane, points,
    normals, frames per lane, a seeded sampler), P * per_pixel lanes."""
    dr, mi = tracer._dr, tracer._mi
    n = len(points) * per_pixel
    idx = dr.arange(mi.UInt32, n)
    pix = idx // per_pixel
    p = dr.gather(mi.Point3f, _vec3(mi, points, mi.Point3f), pix)
    nrm = dr.gather(mi.Vector3f, _vec3(mi, normals, mi.Vector3f), pix)
    frame = mi.Frame3f(dr.gather(mi.Vector3f, _vec3(mi, frame_normals, mi.Vector3f), pix))
    sampler = tracer.sampler
    sampler.seed(seed, n)
    return idx % per_pixel, p, nrm, frame, sampler


def trace_fields(tracer: IncidentRadianceTracer, points: np.ndarray, normals: np.ndarray,
                 frame_normals: np.ndarray, resolution: int, spc: int, seed: int) -> Fields:
    """Fields of P pixels at ``points`` (P, 3) with shading ``normals`` and tile-frame normals;
    every random number comes from ``seed``."""
    dr, mi = tracer._dr, tracer._mi
    g, p = int(resolution), len(points)
    per_pixel = g * g * spc
    chunk = max(1, tracer.rays_per_batch // per_pixel)
    values = np.zeros((p, g, g, 3), np.float32)
    stderr = np.zeros((p, g, g), np.float32) if spc >= 2 else None
    lum_w = [float(x) for x in LUMINANCE]
    rays = 0
    for k, start in enumerate(range(0, p, chunk)):
        sl = slice(start, min(start + chunk, p))
        n = sl.stop - sl.start
        local_idx, pt, nrm, frame, sampler = pixel_rays(
            tracer, points[sl], normals[sl], frame_normals[sl], per_pixel,
            uint32_seed(seed, "field", k))
        cell = local_idx // spc
        xi = sampler.next_2d()
        u = (mi.Float(cell // g) + xi.x) / g
        v = (mi.Float(cell % g) + xi.y) / g
        w = frame.to_world(mi.Vector3f(*square_to_local(u, v)))
        active = dr.dot(w, nrm) > 0
        radiance = tracer.radiance(pt, nrm, w, active, sampler)
        mean = dr.block_sum(radiance, spc) / spc
        outs = [mean, dr.count(active)]
        if stderr is not None:
            lum = radiance[0] * lum_w[0] + radiance[1] * lum_w[1] + radiance[2] * lum_w[2]
            # Two-pass variance about the cell mean: sum(x^2) - n mean^2 loses everything to
            # cancellation (or overflows float32) for very bright cells.
            m_lum = dr.block_sum(lum, spc) / spc
            dev = lum - dr.gather(mi.Float, m_lum, dr.arange(mi.UInt32, dr.width(lum)) // spc)
            var = dr.block_sum(dev * dev, spc) / (spc - 1)
            outs.append(dr.sqrt(var / spc))
        dr.eval(*outs)
        values[sl] = np.stack([np.asarray(mean[c]) for c in range(3)], -1).reshape(n, g, g, 3)
        rays += int(outs[1][0])
        if stderr is not None:
            stderr[sl] = np.asarray(outs[2]).reshape(n, g, g)
    return Fields(values, stderr, rays)


def irradiance(values: np.ndarray) -> np.ndarray:
    """pi * sum(value * area) per pixel: (P, G, G, 3) -> (P, 3)."""
    return np.pi * values.mean(axis=(1, 2), dtype=np.float64)


def irradiance_stderr(stderr: np.ndarray) -> np.ndarray:
    """Standard error of the luminance irradiance per pixel, from per-cell errors."""
    g2 = stderr.shape[1] * stderr.shape[2]
    return np.pi * np.sqrt((stderr.astype(np.float64) ** 2).sum(axis=(1, 2))) / g2


def block_means(values: np.ndarray, depth: int) -> np.ndarray:
    """GT means of all depth-``depth`` blocks: (P, G, G, C) -> (P, 4^d, 4^d, C).

    A block coarser than the grid averages its cells; a finer one takes its cell's value (the
    stated limitation of a depth-4 GT for depth-5 blocks, DESIGN.md section 3).
    """
    g = values.shape[1]
    n = 4 ** int(depth)
    if n <= g:
        f = g // n
        return values.reshape(values.shape[0], n, f, n, f, *values.shape[3:]).mean(axis=(2, 4))
    r = n // g
    return np.repeat(np.repeat(values, r, axis=1), r, axis=2)
