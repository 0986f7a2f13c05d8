"""The first non-specular vertex of camera paths (paper section 4.1; DESIGN.md section 7).

Camera rays through given film positions are traced through chains of delta (mirror, smooth glass)
BSDFs, sampling the delta lobe at each vertex, up to ``max_chain`` bounces, and stop at the first
vertex whose BSDF has a non-delta component. That vertex is where the incident radiance field of
a pixel lives. Rays that escape, hit an emitter first, or are still on a delta chain after
``max_chain`` bounces have no such vertex (``valid`` False).

Returned per ray (numpy): position, shading normal (flipped to the side the path arrives from),
path length from the camera (the "depth" feature), the chain's throughput, a Monte Carlo estimate
of the BSDF albedo at the vertex, and the radiance emitted toward the camera along the chain
(emitters seen directly or through mirrors).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class FirstHits:
    position: np.ndarray
    """(N, 3) float32."""
    normal: np.ndarray
    """(N, 3) float32 shading normal facing the incoming path."""
    depth: np.ndarray
    """(N,) float32 path length from the camera to the vertex."""
    valid: np.ndarray
    """(N,) bool: a non-specular vertex was found."""
    albedo: np.ndarray
    """(N, 3) float32 chain throughput x BSDF albedo at the vertex (0 where invalid)."""
    emitted: np.ndarray
    """(N, 3) float32 radiance reaching the camera directly along the chain (emitters hit)."""


def _np3(v: Any) -> np.ndarray:
    return np.stack([np.asarray(v[k]) for k in range(3)], axis=-1).astype(np.float32)


@dataclass
class FirstVertexDr:
    """Dr.Jit form of the first non-specular vertex (``first_vertex``), one lane per ray."""

    si: Any
    """mi.SurfaceInteraction3f at the vertex (zeros where not ``found``); ``si.wi`` is local."""
    throughput: Any
    """mi.Spectrum of the delta chain before the vertex."""
    found: Any
    """mi.Bool: a non-specular vertex was found."""
    depth: Any
    """mi.Float path length from the camera."""
    emitted: Any
    """mi.Spectrum reaching the camera directly along the chain."""


def first_vertex(mi: Any, scene: Any, film_uv: Any, sampler: Any,
                 max_chain: int = 8) -> FirstVertexDr:
    """Trace camera rays through film positions ``film_uv`` (mi.Point2f in [0, 1]^2) to their
    first non-specular vertex, in Dr.Jit (nothing is evaluated). ``sampler`` must be seeded for
    the width of ``film_uv``; it draws the delta-lobe choices."""
    sensor = scene.sensors()[0]
    ray, _ = sensor.sample_ray(0.0, 0.5, film_uv, mi.Point2f(0.5, 0.5))
    return chain_vertex(mi, scene, ray, sampler, max_chain)


def chain_vertex(mi: Any, scene: Any, ray: Any, sampler: Any, max_chain: int = 8,
                 active: Any = True, environment: bool = False) -> FirstVertexDr:
    """``first_vertex`` of given camera rays (``ray``; lanes where ``active``). With
    ``environment``, ``emitted`` also holds the environment's radiance where the chain escapes
    (what the camera sees of the sky; the dataset's features leave it out)."""
    import drjit as dr

    ray = mi.Ray3f(ray)
    n = dr.width(ray.o)
    throughput = mi.Spectrum(1.0)
    emitted = mi.Spectrum(0.0)
    depth = mi.Float(0.0)
    active = mi.Bool(active)
    found = mi.Bool(False)
    ctx = mi.BSDFContext()
    si_found = dr.zeros(mi.SurfaceInteraction3f, n)
    for _ in range(max_chain + 1):
        si = scene.ray_intersect(ray, active)
        hit = active & si.is_valid()
        seen = active if environment else hit  # on a miss, ``si.emitter`` is the environment
        emitter = si.emitter(scene, seen)
        emitted += dr.select(seen & (emitter != None), throughput * emitter.eval(si, seen), 0.0)  # noqa: E711
        # An emitter hit ends the chain: the field of a pixel that sees a light is not guided.
        hit &= emitter == None  # noqa: E711
        depth = dr.select(hit, depth + si.t, depth)
        bsdf = si.bsdf(ray)
        delta = mi.has_flag(bsdf.flags(), mi.BSDFFlags.Delta) & ~mi.has_flag(
            bsdf.flags(), mi.BSDFFlags.Smooth)
        done = hit & ~delta
        si_found = dr.select(done, si, si_found)
        found |= done
        go_on = hit & delta
        bs, w = bsdf.sample(ctx, si, sampler.next_1d(go_on), sampler.next_2d(go_on), go_on)
        throughput *= dr.select(go_on, w, 1.0)
        ray = dr.select(go_on, si.spawn_ray(si.to_world(bs.wo)), ray)
        active = go_on & dr.any(throughput != 0)
    return FirstVertexDr(si_found, throughput, found, depth, emitted)


def first_hits(mi: Any, scene: Any, film_xy: np.ndarray, seed: int, max_chain: int = 8,
               albedo_samples: int = 4) -> FirstHits:
    """Trace camera rays through film positions ``film_xy`` (N, 2) in pixels (x right, y down).

    ``seed`` seeds the sampler of the delta-lobe choices and of the albedo estimate.
    """
    import drjit as dr

    sensor = scene.sensors()[0]
    width, height = (int(x) for x in sensor.film().size())
    n = len(film_xy)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(int(seed), n)
    xy = np.ascontiguousarray(np.asarray(film_xy, dtype=np.float32).T)
    uv = mi.Point2f(mi.Float(xy[0] / width), mi.Float(xy[1] / height))
    fv = first_vertex(mi, scene, uv, sampler, max_chain)
    si_found, throughput, found, depth, emitted = (fv.si, fv.throughput, fv.found, fv.depth,
                                                   fv.emitted)
    ctx = mi.BSDFContext()
    # Albedo at the vertex: mean BSDF sampling weight (f cos / pdf), which is exact in
    # expectation for any BSDF (eval_diffuse_reflectance is not an albedo for glossy ones).
    bsdf = si_found.bsdf()
    albedo = mi.Spectrum(0.0)
    for _ in range(max(1, albedo_samples)):
        _, w = bsdf.sample(ctx, si_found, sampler.next_1d(found), sampler.next_2d(found), found)
        albedo += dr.select(found, w, 0.0)
    albedo *= throughput / max(1, albedo_samples)
    nrm = si_found.sh_frame.n
    nrm = dr.select(dr.dot(nrm, si_found.to_world(si_found.wi)) < 0, -nrm, nrm)
    dr.eval(si_found.p, nrm, depth, found, albedo, emitted)
    valid = np.asarray(found).astype(bool)
    zero3 = np.zeros((n, 3), np.float32)
    return FirstHits(
        position=np.where(valid[:, None], _np3(si_found.p), zero3),
        normal=np.where(valid[:, None], _np3(nrm), zero3),
        depth=np.where(valid, np.asarray(depth, dtype=np.float32), 0.0).astype(np.float32),
        valid=valid,
        # No nan_to_num: a NaN from the renderer must reach the stage's checks and fail the task.
        albedo=np.where(valid[:, None], _np3(albedo), zero3),
        emitted=_np3(emitted),
    )
