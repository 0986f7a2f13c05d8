"""The incident radiance tracer: L_i(x, w) for arrays of points, normals and directions.

Each ray leaves ``x`` (offset along its normal exactly as ``SurfaceInteraction.spawn_ray`` does)
in direction ``w`` and is handed to Mitsuba's C++ ``path`` integrator (``Integrator.sample`` on
custom rays): full path tracing with next-event estimation and MIS, Russian roulette as in
``mi.render``. The returned value is the radiance arriving at ``x`` from ``w``, emission at the
first hit included. Tracing incident radiance this way costs no more than rendering (DESIGN.md
section 10).

``max_depth`` follows Mitsuba's convention for the traced ray: 1 counts only emitters hit by it,
2 adds direct light at its hit, and so on. With ``indirect`` the emission of the first hit is
left out (what next-event estimation at ``x`` samples instead). A first-bounce field of a
camera path of depth D uses D - 1.

Rays go in batches of at most ``rays_per_batch``; batch b of a call with seed s uses the sampler
seed ``uint32_seed(s, "tracer-batch", b)``: the same inputs and seed give the same values (on the
same thread count), whatever else was traced before.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.jit import aligned
from pipeline.seeds import uint32_seed


class IncidentRadianceTracer:
    """Traces L_i (RGB) in a scene; call after ``init_mitsuba``."""

    def __init__(self, scene: Any, max_depth: int, rays_per_batch: int = 1 << 20,
                 rr_depth: int = 5, indirect: bool = False) -> None:
        import drjit as dr
        import mitsuba as mi

        if max_depth < 1:
            raise ValueError(f"max_depth must be >= 1, got {max_depth}")
        self._dr, self._mi = dr, mi
        self.scene = scene
        self.max_depth = int(max_depth)
        self.rays_per_batch = int(rays_per_batch)
        self.indirect = bool(indirect)
        """True: leave out the emission of what each ray hits first (an emitter, the
        environment): the light that next-event estimation at ``x`` samples instead."""
        self.integrator = mi.load_dict(
            {"type": "path", "max_depth": self.max_depth, "rr_depth": int(rr_depth)})
        self.sampler = mi.load_dict({"type": "independent"})

    def trace(self, points: np.ndarray, normals: np.ndarray, directions: np.ndarray,
              seed: int = 0) -> np.ndarray:
        """(N, 3) points, normals, unit directions -> (N, 3) float32 incident radiance.

        The result is a transposed view of a channel-major array (not C-contiguous).
        """
        points = np.asarray(points, dtype=np.float32)
        normals = np.asarray(normals, dtype=np.float32)
        directions = np.asarray(directions, dtype=np.float32)
        n = points.shape[0]
        if points.shape != (n, 3) or normals.shape != (n, 3) or directions.shape != (n, 3):
            raise ValueError("points, normals and directions must all be (N, 3)")
        # Channel-major copies once per call: each batch then reads contiguous slices.
        pt, nt, wt = (np.ascontiguousarray(a.T) for a in (points, normals, directions))
        out = np.empty((3, n), dtype=np.float32)
        for b, start in enumerate(range(0, n, self.rays_per_batch)):
            sl = slice(start, min(start + self.rays_per_batch, n))
            radiance = self._trace_batch(pt[:, sl], nt[:, sl], wt[:, sl],
                                         uint32_seed(seed, "tracer-batch", b))
            for k in range(3):
                out[k, sl] = np.asarray(radiance[k])
        return out.T

    def _trace_batch(self, p: np.ndarray, n: np.ndarray, w: np.ndarray, seed: int) -> Any:
        """Channel-major (3, M) inputs -> evaluated Color3f of M incident radiance values."""
        mi = self._mi
        pv = mi.Point3f(*(mi.Float(aligned(p[k])) for k in range(3)))
        nv = mi.Vector3f(*(mi.Float(aligned(n[k])) for k in range(3)))
        wv = mi.Vector3f(*(mi.Float(aligned(w[k])) for k in range(3)))
        self.sampler.seed(seed, p.shape[1])
        radiance = self.radiance(pv, nv, wv, True, self.sampler)
        self._dr.eval(radiance)  # one kernel for all three channels, not one per channel read
        return radiance

    def radiance(self, p: Any, n: Any, w: Any, active: Any, sampler: Any) -> Any:
        """Dr.Jit form: L_i at points ``p`` (normals ``n``) from directions ``w``; zero where
        ``active`` is False. ``sampler`` must be seeded for the width of the arrays."""
        dr, mi = self._dr, self._mi
        # SurfaceInteraction.offset_p: push the origin off the surface, on the side of w.
        mag = (1.0 + dr.max(dr.abs(p))) * mi.math.RayEpsilon
        mag = dr.mulsign(mag, dr.dot(n, w))
        ray = mi.RayDifferential3f(mi.Ray3f(dr.fma(mag, n, p), w))
        radiance, _, _ = self.integrator.sample(self.scene, sampler, ray, None, active)
        if self.indirect:
            # The path tracer counts the first hit's emission in full: the same intersection
            # (no random number) gives exactly what to take away.
            radiance = radiance - first_hit_emission(self.scene, ray, active)[0]
        return dr.select(active, radiance, 0.0)


def first_hit_emission(scene: Any, ray: Any, active: Any) -> tuple[Any, Any]:
    """(the radiance emitted toward the ray's origin by what it hits first: an area emitter,
    or the environment where it escapes, 0 elsewhere; that first hit's interaction)."""
    import drjit as dr

    si = scene.ray_intersect(ray, active)
    em = si.emitter(scene, active)
    return dr.select(active & (em != None), em.eval(si, active), 0.0), si  # noqa: E711
