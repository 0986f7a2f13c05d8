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


REL_ERROR_EDGES = np.concatenate([[0.0], 10.0 ** ((np.arange(-100, 62) - 0.5) / 20), [np.inf]])
"""Bin edges of the relative-error histograms (``gt_error_by_depth``): 20 bins per decade centred
on 10^(k / 20) for k = -100..60 (so r = 1, one of two samples non-zero, is a centre), below them
[0, 10^-5.025), above [10^3.025, inf). Fixed, so histograms of many tasks add up."""


def _block_stats(lum: np.ndarray, stderr: np.ndarray, depth: int
                 ) -> tuple[np.ndarray, np.ndarray, int]:
    """Per pixel and depth-``depth`` block: luminance mean, its standard error, and the depth it
    is really computed at (the grid's, for blocks finer than a cell)."""
    g = lum.shape[1]
    n = min(4 ** int(depth), g)
    f = g // n
    shape = (lum.shape[0], n, f, n, f)
    value = lum.reshape(shape).mean(axis=(2, 4), dtype=np.float64)
    se = np.sqrt((stderr.astype(np.float64) ** 2).reshape(shape).sum(axis=(2, 4))) / (f * f)
    return value, se, int(round(np.log(n) / np.log(4)))


def gt_error_by_depth(values: np.ndarray, stderr: np.ndarray, depths: list[int]
                      ) -> dict[str, dict]:
    """The GT's relative error per block depth: for every pixel and every depth-d block whose
    GT luminance is positive, r = (standard error of the block's luminance mean) / (its mean).

    A block of depth <= the grid's averages its cells, whose errors are independent: its standard
    error is sqrt(sum of the cells' squared errors) / cells. A block finer than a cell takes the
    cell's value (DESIGN.md section 3), so its r is the cell's (``of_depth`` says which depth the
    numbers really are; the error of that approximation is not in them). Per depth: the number of
    blocks with a positive value (``blocks``) and without (``zero_blocks``, not in the
    statistics), the median and 90th percentile of r over blocks, the luminance-weighted mean of r
    over blocks (sum of standard errors / sum of values, all blocks of a depth having the same
    area), its two sums, and a histogram of r over ``REL_ERROR_EDGES`` (for merging tasks).
    """
    lum = (values @ LUMINANCE.astype(np.float32)).astype(np.float32)
    out: dict[str, dict] = {}
    for d in depths:
        value, se, of = _block_stats(lum, stderr, d)
        pos = value > 0
        r = se[pos] / value[pos]
        sum_se, sum_v = float(se[pos].sum()), float(value[pos].sum())
        out[str(d)] = {
            "of_depth": of, "blocks": int(pos.sum()), "zero_blocks": int((~pos).sum()),
            "median": float(np.median(r)) if r.size else None,
            "p90": float(np.percentile(r, 90)) if r.size else None,
            "weighted_mean": sum_se / sum_v if sum_v > 0 else None,
            "sum_stderr": sum_se, "sum_value": sum_v,
            "histogram": np.histogram(r, REL_ERROR_EDGES)[0].astype(int).tolist()}
    return out


def merge_error_by_depth(parts: list[dict[str, dict]]) -> dict[str, dict]:
    """``gt_error_by_depth`` of many tasks combined: counts, sums and histograms add; the
    weighted mean is exact; the median and p90 come from the merged histogram (the geometric
    centre of the bin they fall in: within 6 % at 20 bins per decade; 0 for the lowest bin)."""
    out: dict[str, dict] = {}
    for d in sorted({d for p in parts for d in p}, key=int):
        ps = [p[d] for p in parts if d in p]
        hist = np.sum([p["histogram"] for p in ps], axis=0)
        blocks = int(sum(p["blocks"] for p in ps))
        sum_se, sum_v = sum(p["sum_stderr"] for p in ps), sum(p["sum_value"] for p in ps)
        out[d] = {"of_depth": ps[0]["of_depth"], "blocks": blocks,
                  "zero_blocks": int(sum(p["zero_blocks"] for p in ps)),
                  "median": _hist_quantile(hist, 0.5), "p90": _hist_quantile(hist, 0.9),
                  "weighted_mean": sum_se / sum_v if sum_v > 0 else None}
    return out


def _hist_quantile(hist: np.ndarray, q: float) -> float | None:
    total = int(hist.sum())
    if total == 0:
        return None
    i = int(np.searchsorted(np.cumsum(hist), q * total, side="left"))
    lo, hi = REL_ERROR_EDGES[i], REL_ERROR_EDGES[i + 1]
    if lo == 0:
        return 0.0
    return float(lo) if not np.isfinite(hi) else float(np.sqrt(lo * hi))
