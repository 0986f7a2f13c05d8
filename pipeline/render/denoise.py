"""Intel Open Image Denoise on a rendered image, with its albedo and normal buffers (DESIGN.md
section 9: the image-space competitor of the fast preview and of the irradiance image).

``aux_buffers`` traces the auxiliary images OIDN wants: per pixel, the mean over jittered
sub-pixel camera rays of the first non-specular vertex's albedo (times its delta chain's
throughput, ``firsthit.first_hits``) and of its shading normal (world space). For an
irradiance image the albedo buffer is the pixel's coverage by such vertices instead (its BSDF
is not part of the image). ``denoise`` runs OIDN's ``RT`` filter on HDR input. pyoidn is a
dependency; where it cannot load, ``oidn_error`` says why in one line and the callers skip OIDN.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.seeds import uint32_seed


def oidn_error() -> str | None:
    """None if pyoidn loads and denoises here, else why not (one line)."""
    try:
        import pyoidn

        pyoidn.denoise(np.zeros((2, 2, 3), np.float32), hdr=True)
    except Exception as e:  # an import error, a missing shared library, no CPU support
        return f"Open Image Denoise (pyoidn) is unavailable: {type(e).__name__}: {e}"
    return None


@dataclass(frozen=True)
class AuxBuffers:
    """OIDN's auxiliary images, each (H, W, 3) float32."""

    albedo: np.ndarray
    normal: np.ndarray
    coverage: np.ndarray
    """Share of the pixel's sub-pixel rays that found a non-specular vertex (as RGB)."""


def aux_buffers(mi: Any, scene: Any, spp: int, seed: int, max_chain: int = 8) -> AuxBuffers:
    """The albedo, normal and coverage of ``scene``'s film, ``spp`` jittered rays a pixel."""
    from pipeline.render.firsthit import first_hits

    w, h = (int(x) for x in scene.sensors()[0].film().size())
    n = w * h
    rng = np.random.default_rng(uint32_seed(seed, "aux"))
    pix = np.repeat(np.arange(n), spp)
    xy = np.stack([pix % w, pix // w], -1) + rng.random((n * spp, 2))
    hits = first_hits(mi, scene, xy, uint32_seed(seed, "aux-hits"), max_chain)
    albedo = np.clip(hits.albedo.reshape(n, spp, 3).mean(1), 0.0, 1.0)
    normal = hits.normal.reshape(n, spp, 3).mean(1)
    norm = np.linalg.norm(normal, axis=1, keepdims=True)
    normal = np.where(norm > 1e-6, normal / np.maximum(norm, 1e-6), 0.0)
    cover = hits.valid.reshape(n, spp).mean(1)
    shape = (h, w, 3)
    return AuxBuffers(albedo.reshape(shape).astype(np.float32),
                      normal.reshape(shape).astype(np.float32),
                      np.repeat(cover[:, None], 3, 1).reshape(shape).astype(np.float32))


def denoise(color: np.ndarray, albedo: np.ndarray | None, normal: np.ndarray | None
            ) -> np.ndarray:
    """OIDN (``RT`` filter, HDR, high quality) of ``color`` (H, W, 3) with optional auxiliary
    images; non-finite input pixels are 0 to the filter."""
    import pyoidn

    c = np.ascontiguousarray(np.maximum(np.nan_to_num(color, nan=0.0, posinf=0.0,
                                                      neginf=0.0), 0.0), np.float32)
    a = None if albedo is None else np.ascontiguousarray(albedo, np.float32)
    nm = None if normal is None else np.ascontiguousarray(normal, np.float32)
    if nm is not None and a is None:
        raise ValueError("OIDN takes a normal buffer only together with an albedo buffer")
    return np.asarray(pyoidn.denoise(c, albedo=a, normal=nm, hdr=True), np.float32)
