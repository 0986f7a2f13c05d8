"""New samples of the incident radiance field, traced on demand (DESIGN.md sections 3 and 6).

A request asks for ``n`` more uniform samples inside one block of one tile, at some of the tile's
pixels; all the requests of a step go to the renderer as one batch of Dr.Jit kernels (lane ->
request, pixel, sample). Directions live in the tile's frame; a direction below the pixel's own
surface carries zero radiance and is not traced (as in the GT and the training buffers). Nothing
is drawn from a stored pool: at render time there is none, and training runs this same code.

Call ``k`` of a source with seed ``s`` uses the sampler seed ``uint32_seed(s, "adaptive", k)``:
the same sequence of requests gives the same samples.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from pipeline.adaptive.tiles import TileInputs
from pipeline.directions import blocks as B
from pipeline.directions.square import square_to_local
from pipeline.jit import aligned
from pipeline.render.tracer import IncidentRadianceTracer
from pipeline.seeds import uint32_seed


@dataclass(frozen=True)
class Request:
    tile: int
    depth: int
    iu: int
    iv: int
    pixels: np.ndarray
    """(P,) bool: the pixels that get samples."""
    n: int
    """Samples per pixel."""


class SampleSource:
    """Traces requests at the first vertices of ``tiles`` (call after ``init_mitsuba``)."""

    def __init__(self, tracer: IncidentRadianceTracer, tiles: TileInputs, seed: int) -> None:
        self.tracer, self.tiles, self.seed = tracer, tiles, int(seed)
        self.calls = 0
        self.rays = 0
        self.seconds = 0.0

    def trace(self, requests: list[Request]) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per request: (radiance (P, n, 3) float32, active (P, n) bool); zeros at pixels not
        asked for and below their surface."""
        t0 = time.perf_counter()
        tiles = self.tiles
        p = tiles.pixels
        lane_tile, lane_pix, lane_u0, lane_v0, lane_size, sizes = [], [], [], [], [], []
        for r in requests:
            pix = np.flatnonzero(r.pixels & tiles.valid[r.tile])
            sizes.append((pix, r.n))
            u0, _, v0, _ = B.block_bounds(r.depth, r.iu, r.iv)
            m = len(pix) * r.n
            lane_tile.append(np.full(m, r.tile, np.int64))
            lane_pix.append(np.repeat(pix, r.n))
            lane_u0.append(np.full(m, float(u0)))
            lane_v0.append(np.full(m, float(v0)))
            lane_size.append(np.full(m, float(np.ldexp(1.0, -2 * r.depth))))
        total = int(sum(len(x) for x in lane_tile))
        rad = np.zeros((total, 3), np.float32)
        act = np.zeros(total, bool)
        if total:
            t = np.concatenate(lane_tile)
            px = np.concatenate(lane_pix)
            u0, v0, size = (np.concatenate(a) for a in (lane_u0, lane_v0, lane_size))
            step = self.tracer.rays_per_batch
            for start in range(0, total, step):
                sl = slice(start, min(start + step, total))
                rad[sl], act[sl] = self._trace(tiles.points[t[sl], px[sl]],
                                               tiles.normals[t[sl], px[sl]], tiles.frames[t[sl]],
                                               u0[sl], v0[sl], size[sl])
        self.calls += 1
        self.rays += int(act.sum())
        out, at = [], 0
        for (pix, n) in sizes:
            r3 = np.zeros((p, n, 3), np.float32)
            a2 = np.zeros((p, n), bool)
            m = len(pix) * n
            r3[pix] = rad[at:at + m].reshape(len(pix), n, 3)
            a2[pix] = act[at:at + m].reshape(len(pix), n)
            at += m
            out.append((r3, a2))
        self.seconds += time.perf_counter() - t0
        return out

    def _trace(self, points, normals, frames, u0, v0, size) -> tuple[np.ndarray, np.ndarray]:
        dr, mi = self.tracer._dr, self.tracer._mi

        def vec(a, cls):
            a = aligned(np.asarray(a, np.float32).T)
            return cls(*(mi.Float(a[k]) for k in range(3)))

        n = len(u0)
        p = vec(points, mi.Point3f)
        nrm = vec(normals, mi.Vector3f)
        frame = mi.Frame3f(vec(frames, mi.Vector3f))
        sampler = self.tracer.sampler
        # An opaque seed, and aligned inputs (``aligned``): either would otherwise compile a
        # new kernel on every call.
        sampler.seed(dr.opaque(mi.UInt32, uint32_seed(self.seed, "adaptive", self.calls,
                                                      self.rays)), n)
        xi = sampler.next_2d()
        bs = mi.Float(aligned(size))
        u = dr.fma(xi.x, bs, mi.Float(aligned(u0)))
        v = dr.fma(xi.y, bs, mi.Float(aligned(v0)))
        w = frame.to_world(mi.Vector3f(*square_to_local(u, v)))
        active = dr.dot(w, nrm) > 0
        radiance = self.tracer.radiance(p, nrm, w, active, sampler)
        dr.eval(radiance, active)
        r = np.stack([np.asarray(radiance[c]) for c in range(3)], -1)
        a = np.asarray(active).astype(bool)
        r = np.where(a[:, None] & np.isfinite(r).all(-1, keepdims=True), r, 0.0)
        return r.astype(np.float32), a
