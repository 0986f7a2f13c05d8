"""Camera rays of film pixels, for integrator calls made outside ``mi.render``.

A training pass (or a diagnosis) calls an integrator's ``sample`` on its own lanes: lane ``i`` of
a film rendered at ``spp`` paths a pixel belongs to pixel ``i // spp``. ``pixel_paths`` makes
those camera rays (a uniform point in the pixel, as a box filter) with the pixel of each lane,
so the integrator can be told which pixel every path belongs to.
"""

from __future__ import annotations

from typing import Any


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
