"""The degenerate-variant checks of scenegen (the preview itself is ``pipeline.render.preview``).

A variant is rejected (and redrawn) when it has no emitter, when its camera sits inside geometry
(most camera rays hit back faces), or when the path tracer sees a black or non-finite image at
``preview_spp``. ``measure_frame`` gives the randomizers their step sizes.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from pipeline.scenegen.randomize import SceneFrame
from pipeline.scenes.model import SceneDesc, Transform, camera_frame

INSIDE_FRACTION = 0.5
_GRID = 24


def _camera_rays(mi: Any, scene: Any, n: int = _GRID):
    import drjit as dr

    sensor = scene.sensors()[0]
    idx = dr.arange(mi.UInt32, n * n)
    uv = mi.Point2f((mi.Float(idx % n) + 0.5) / n, (mi.Float(idx // n) + 0.5) / n)
    ray, _ = sensor.sample_ray(0.0, 0.5, uv, mi.Point2f(0.5, 0.5))
    return ray, scene.ray_intersect(ray)


def measure_frame(mi: Any, scene: Any, desc: SceneDesc) -> SceneFrame:
    """Scene diagonal, distance to what the camera looks at, and the up vector."""
    bbox = scene.bbox()
    diag = float(np.linalg.norm(np.asarray(bbox.max) - np.asarray(bbox.min)))
    if not np.isfinite(diag) or diag <= 0:
        diag = 1.0
    _, si = _camera_rays(mi, scene, 3)
    t = np.asarray(si.t)
    hit = np.isfinite(t) & np.asarray(si.is_valid())
    focus = float(t[4]) if hit[4] else (float(np.median(t[hit])) if hit.any() else diag / 2)
    sensor = desc.sensor()
    up = (0.0, 1.0, 0.0)
    if sensor is not None and isinstance(sensor.props.get("to_world"), Transform):
        up = tuple(float(x) for x in camera_frame(sensor.props["to_world"].matrix)[2])
    return SceneFrame(diag, max(focus, 1e-3 * diag), up)  # type: ignore[arg-type]


def back_face_fraction(mi: Any, scene: Any) -> float:
    """Fraction of a grid of camera rays whose first hit is a back face."""
    import drjit as dr

    ray, si = _camera_rays(mi, scene)
    back = si.is_valid() & (dr.dot(si.n, ray.d) > 0)
    valid = np.asarray(si.is_valid())
    if not valid.any():
        return 0.0
    return float(np.asarray(back).sum() / valid.sum())


def degenerate_reason(mi: Any, desc: SceneDesc, scene: Any, image: np.ndarray | None,
                      black_threshold: float) -> str | None:
    """Why a variant is unusable, or None."""
    if not desc.emitters() or not scene.emitters():
        return "no emitter"
    inside = back_face_fraction(mi, scene)
    if inside > INSIDE_FRACTION:
        return f"camera inside geometry ({inside:.0%} of camera rays hit back faces)"
    if image is not None:
        if not np.all(np.isfinite(image)):
            return "non-finite pixels in the preview"
        mean = float(image.mean())
        if mean <= black_threshold:
            return f"black to the path tracer (mean {mean:.3g} <= {black_threshold:g})"
    return None
