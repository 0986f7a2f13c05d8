"""G-buffer features of a crop (paper section 4.1; DESIGN.md section 4).

``feature_spp`` sub-pixel samples per pixel are traced to their first non-specular vertex
(``pipeline.render.firsthit``); sample 0 is the pixel centre and is the vertex the pixel's field is
computed at. Per pixel: mean and variance (averaged over components) of the shading normal, the
position and the depth; x/y image gradients of the three means; the albedo;
the radiance emitted toward the camera along the path (lights seen directly or in mirrors); the
fraction of samples that found a vertex. A pixel is valid when its centre sample found one.

That is 24 of the 26 geometric channels; the last two (x/y gradients of the mean radiance over all
blocks) depend on the sample buffer and are stored with each buffer.

Gradients are per unit of normalized image coordinate, not per pixel: central differences times
the film width W (``GRADIENT_UNIT``), i.e. d/d(x / W) and d/d(y / W), the same unit on both axes.
A per-pixel difference shrinks with the pixel footprint, so the same surface seen by films of
different widths (training crops and evaluation images differ) would give the network inputs
apart by the ratio of the widths; per normalized coordinate they agree on smooth surfaces. Across
a discontinuity (a silhouette, a crease) the difference is a jump at any resolution, so there the
normalized value grows with W. The variances over sub-pixel samples still scale with the
footprint: they measure it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.render.firsthit import FirstHits, first_hits

# layer name -> channel names, in the order of the 24 G channels.
G_LAYERS: dict[str, str] = {
    "normal": "XYZ", "normal_var": "Y", "normal_dx": "XYZ", "normal_dy": "XYZ",
    "position": "XYZ", "position_var": "Y", "position_dx": "XYZ", "position_dy": "XYZ",
    "depth": "Y", "depth_var": "Y", "depth_grad": "XY",
}
GRADIENT_UNIT = "image_width"
"""Gradient layers are differences per pixel times the film width (see the module docstring)."""
EXTRA_LAYERS: dict[str, str] = {"albedo": "RGB", "emitted": "RGB", "valid_fraction": "Y",
                                "mask": "Y"}


@dataclass(frozen=True)
class CropFeatures:
    layers: dict[str, np.ndarray]
    """Layer name -> (H, W) or (H, W, C) float32 (see G_LAYERS, EXTRA_LAYERS)."""
    valid: np.ndarray
    """(H, W) bool: the centre sample found a non-specular vertex."""
    centre: FirstHits
    """The centre-sample vertices, row-major over the crop."""


def _stats(values: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and component-averaged variance over axis 1 where ``ok`` (P, S)."""
    w = ok[..., None].astype(np.float64)
    n = np.maximum(w.sum(1), 1.0)
    mean = (values * w).sum(1) / n
    var = (((values - mean[:, None]) ** 2) * w).sum(1) / n
    return mean, var.mean(-1)


def image_gradients(img: np.ndarray, film_width: int) -> tuple[np.ndarray, np.ndarray]:
    """x and y gradients of (H, W, ...) ``img`` per unit of normalized image coordinate:
    central differences (one-sided at the crop's edges) times ``film_width``; zero for a crop
    thinner than 2 pixels."""
    if img.shape[0] < 2 or img.shape[1] < 2:
        z = np.zeros_like(img)
        return z, z
    gy, gx = np.gradient(img, axis=(0, 1))
    return gx * film_width, gy * film_width


def crop_features(mi: Any, scene: Any, x0: int, y0: int, size_x: int, size_y: int,
                  spp: int, rng: np.random.Generator, seed: int, max_chain: int) -> CropFeatures:
    film_width = int(scene.sensors()[0].film().size()[0])
    ys, xs = np.mgrid[y0:y0 + size_y, x0:x0 + size_x]
    px = np.stack([xs.ravel(), ys.ravel()], -1).astype(np.float64)  # (P, 2)
    jitter = rng.random((px.shape[0], spp, 2))
    jitter[:, 0] = 0.5  # sample 0: the pixel centre
    film = (px[:, None, :] + jitter).reshape(-1, 2)
    hits = first_hits(mi, scene, film, seed=seed, max_chain=max_chain)
    p, s = px.shape[0], spp
    ok = hits.valid.reshape(p, s)
    nrm, nvar = _stats(hits.normal.reshape(p, s, 3), ok)
    pos, pvar = _stats(hits.position.reshape(p, s, 3), ok)
    dep, dvar = _stats(hits.depth.reshape(p, s, 1), ok)
    alb, _ = _stats(hits.albedo.reshape(p, s, 3), ok)
    emitted = hits.emitted.reshape(p, s, 3).mean(1)
    nlen = np.linalg.norm(nrm, axis=-1, keepdims=True)
    nrm = np.where(nlen > 1e-12, nrm / np.maximum(nlen, 1e-12), 0.0)

    def img(a: np.ndarray) -> np.ndarray:
        return a.reshape(size_y, size_x, -1).astype(np.float32)

    normal, position, depth = img(nrm), img(pos), img(dep)
    layers: dict[str, np.ndarray] = {"normal": normal, "normal_var": img(nvar)[..., 0]}
    layers["normal_dx"], layers["normal_dy"] = image_gradients(normal, film_width)
    layers["position"], layers["position_var"] = position, img(pvar)[..., 0]
    layers["position_dx"], layers["position_dy"] = image_gradients(position, film_width)
    layers["depth"], layers["depth_var"] = depth[..., 0], img(dvar)[..., 0]
    gx, gy = image_gradients(depth, film_width)
    layers["depth_grad"] = np.concatenate([gx, gy], -1)
    valid = ok[:, 0].reshape(size_y, size_x)
    layers["albedo"] = img(alb)
    layers["emitted"] = img(emitted)
    layers["valid_fraction"] = img(ok.mean(1, dtype=np.float64))[..., 0]
    layers["mask"] = valid.astype(np.float32)
    centre = FirstHits(*(getattr(hits, f).reshape(p, s, *getattr(hits, f).shape[1:])[:, 0]
                         for f in ("position", "normal", "depth", "valid", "albedo", "emitted")))
    return CropFeatures(layers, valid, centre)

