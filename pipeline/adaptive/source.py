"""New samples of the incident radiance field, traced on demand (DESIGN.md sections 3 and 6).

A request asks for ``n`` more uniform samples inside one block of one tile, at some of the tile's
pixels; all the requests of a step go to the renderer as one batch of Dr.Jit kernels (lane ->
request, pixel, sample). Directions live in the tile's frame; a direction below the pixel's own
surface carries zero radiance and is not traced (as in the GT and the training buffers). Nothing
is drawn from a stored pool: at render time there is none, and training runs this same code.

Call ``k`` of a source with seed ``s`` uses the sampler seed ``uint32_seed(s, "adaptive", k,
rays so far)`` for its first batch of lanes and adds the batch index for the others: the same
sequence of requests gives the same samples. A call returns per-pixel sums (``Sums``), reduced
batch by batch, not the samples.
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


@dataclass(frozen=True)
class Sums:
    """What a request's samples add to its block, per pixel of the tile (P)."""

    sum: np.ndarray
    """(P, 3) float64 sum of the radiance of the samples drawn."""
    sq: np.ndarray
    """(P, 3) float64 sum of its squares."""
    traced: np.ndarray
    """(P,) samples above the pixel's surface (traced)."""
    drawn: np.ndarray
    """(P,) samples drawn (``n`` at the pixels asked for, 0 elsewhere)."""


class SampleSource:
    """Traces requests at the first vertices of ``tiles`` (call after ``init_mitsuba``)."""

    def __init__(self, tracer: IncidentRadianceTracer, tiles: TileInputs, seed: int) -> None:
        self.tracer, self.tiles, self.seed = tracer, tiles, int(seed)
        self.calls = 0
        self.rays = 0
        self.seconds = 0.0

    def trace(self, requests: list[Request]) -> list[Sums]:
        """Per request: the sums of its new samples (zeros at pixels not asked for and below
        their surface). The lanes (request, pixel, sample) are made and traced
        ``tracer.rays_per_batch`` at a time and reduced into per-pixel sums as they come, so a
        step's memory does not grow with its samples."""
        t0 = time.perf_counter()
        tiles = self.tiles
        pix_of, starts = [], [0]
        for r in requests:
            pix_of.append(np.flatnonzero(r.pixels & tiles.valid[r.tile]))
            starts.append(starts[-1] + len(pix_of[-1]))
        slots = starts[-1]
        acc = np.zeros((7, slots))  # sum RGB, squares RGB, traced
        step = self.tracer.rays_per_batch
        parts: list[tuple[int, int, int]] = []  # (request, first lane, end lane)
        held, batch = 0, 0
        for i, r in enumerate(requests):
            lanes, lo = len(pix_of[i]) * r.n, 0
            while lo < lanes:
                hi = min(lanes, lo + step - held)
                parts.append((i, lo, hi))
                held += hi - lo
                lo = hi
                if held == step:
                    self._batch(requests, pix_of, starts, parts, acc, batch)
                    parts, held, batch = [], 0, batch + 1
        if parts:
            self._batch(requests, pix_of, starts, parts, acc, batch)
        traced = int(acc[6].sum())
        self.calls += 1
        self.rays += traced
        out = []
        p = tiles.pixels
        for i, r in enumerate(requests):
            pix, sl = pix_of[i], slice(starts[i], starts[i + 1])
            sm, sq = np.zeros((p, 3)), np.zeros((p, 3))
            tr, dn = np.zeros(p), np.zeros(p)
            sm[pix], sq[pix], tr[pix] = acc[0:3, sl].T, acc[3:6, sl].T, acc[6, sl]
            dn[pix] = r.n
            out.append(Sums(sm, sq, tr, dn))
        self.seconds += time.perf_counter() - t0
        return out

    def _batch(self, requests: list[Request], pix_of: list[np.ndarray], starts: list[int],
               parts: list[tuple[int, int, int]], acc: np.ndarray, batch: int) -> None:
        """Trace the lanes ``parts`` (one batch) and add them into ``acc``."""
        tiles = self.tiles
        lt, lp, ls, lu, lv, lz = [], [], [], [], [], []
        for i, lo, hi in parts:
            r = requests[i]
            k = np.arange(lo, hi) // r.n  # the lane's pixel among the request's
            u0, _, v0, _ = B.block_bounds(r.depth, r.iu, r.iv)
            m = hi - lo
            lt.append(np.full(m, r.tile, np.int64))
            lp.append(pix_of[i][k])
            ls.append(starts[i] + k)
            lu.append(np.full(m, float(u0)))
            lv.append(np.full(m, float(v0)))
            lz.append(np.full(m, float(np.ldexp(1.0, -2 * r.depth))))
        t, px, slot = (np.concatenate(a) for a in (lt, lp, ls))
        rad, act = self._trace(tiles.points[t, px], tiles.normals[t, px], tiles.frames[t],
                               np.concatenate(lu), np.concatenate(lv), np.concatenate(lz),
                               batch)
        x = rad.astype(np.float64)
        n = acc.shape[1]
        for c in range(3):
            acc[c] += np.bincount(slot, weights=x[:, c], minlength=n)
            acc[3 + c] += np.bincount(slot, weights=x[:, c] * x[:, c], minlength=n)
        acc[6] += np.bincount(slot, weights=act.astype(np.float64), minlength=n)

    def _trace(self, points, normals, frames, u0, v0, size, batch: int = 0
               ) -> tuple[np.ndarray, np.ndarray]:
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
        # new kernel on every call. Each batch of a call has its own seed.
        sampler.seed(dr.opaque(mi.UInt32, uint32_seed(self.seed, "adaptive", self.calls,
                                                      self.rays, *((batch,) if batch else ()))),
                     n)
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
