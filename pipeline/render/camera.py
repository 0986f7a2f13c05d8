"""First hits of camera rays: where the first-bounce incident fields live.

``primary_hits`` samples ``spp`` camera rays per pixel (uniform sub-pixel positions, seeded),
intersects them and returns numpy arrays of hit points, shading normals flipped to face the camera
(two-sided surfaces), and a validity mask (a miss, e.g. background, is invalid).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass(frozen=True)
class PrimaryHits:
    points: np.ndarray
    """(N, 3) float32 hit points, N = width * height * spp, pixel-major."""
    normals: np.ndarray
    """(N, 3) float32 shading normals facing the camera."""
    valid: np.ndarray
    """(N,) bool: the ray hit a surface."""
    pixel: np.ndarray
    """(N,) int64 linear pixel index (row-major)."""


def primary_hits(scene: Any, spp: int = 1, seed: int = 0, sensor_index: int = 0) -> PrimaryHits:
    import drjit as dr
    import mitsuba as mi

    sensor = scene.sensors()[sensor_index]
    width, height = (int(x) for x in sensor.film().crop_size())
    n = width * height * spp
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n)
    idx = dr.arange(mi.UInt32, n)
    pix = idx // spp
    pos = mi.Vector2f(mi.Float(pix % width), mi.Float(pix // width))
    film_uv = (pos + sampler.next_2d()) / mi.Vector2f(width, height)
    ray, _ = sensor.sample_ray(0.0, 0.5, film_uv, mi.Point2f(0.5, 0.5))
    si = scene.ray_intersect(ray)
    nrm = si.sh_frame.n
    nrm = dr.select(dr.dot(nrm, ray.d) > 0, -nrm, nrm)

    dr.eval(si.p, nrm, si.t)  # one kernel, not one per component read

    def np3(v: Any) -> np.ndarray:
        return np.stack([np.asarray(v[k]) for k in range(3)], axis=-1).astype(np.float32)

    return PrimaryHits(np3(si.p), np3(nrm), np.asarray(si.is_valid()).astype(bool),
                       np.asarray(pix).astype(np.int64))


def pixel_paths(mi: Any, sensor: Any, start: int, n: int, spp: int, seed: int
                ) -> tuple[Any, Any, Any]:
    """Camera rays of lanes ``start .. start + n`` of a film rendered at ``spp`` paths a pixel
    (lane // spp is the row-major pixel; a uniform point in it, as a box filter): (ray, pixel,
    sampler seeded with ``seed``). The lane offset and spp are opaque, so every chunk of a
    pass shares one kernel (literals would compile one megakernel per spp and chunk)."""
    import drjit as dr

    w, h = (int(x) for x in sensor.film().size())
    idx = dr.arange(mi.UInt32, n) + dr.opaque(mi.UInt32, start)
    pix = idx // dr.opaque(mi.UInt32, spp)
    sampler = mi.load_dict({"type": "independent"})
    sampler.seed(seed, n)
    fx = (mi.Float(pix % w) + sampler.next_1d()) / w
    fy = (mi.Float(pix // w) + sampler.next_1d()) / h
    ray, _ = sensor.sample_ray(0.0, sampler.next_1d(), mi.Point2f(fx, fy), sampler.next_2d())
    return ray, pix, sampler
