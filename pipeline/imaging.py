"""Colour helpers shared by every stage: Rec. 709 luminance, the sRGB curve and the one tone map.

Reports, scene previews and imported-scene previews all turn linear RGB into 8-bit PNGs through
``tonemap``, so a PNG means the same thing wherever it was written. The module depends on numpy
only, so any layer may import it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

LUMINANCE = np.array([0.2126, 0.7152, 0.0722])
"""Rec. 709 luminance weights of linear RGB."""

NONFINITE_RGB = (255, 0, 255)
"""The 8-bit colour of non-finite pixels in every tone-mapped image."""

MIDDLE_GREY = 0.18
"""The mean luminance ``auto_exposure`` scales an image to."""


def luminance(rgb: Any) -> Any:
    """Rec. 709 luminance.

    A numpy array (..., 3) gives (...) (float32 stays float32); anything else indexed by channel,
    ``rgb[0..2]`` (a Dr.Jit colour, a tuple), gives the weighted sum of its channels.
    """
    if isinstance(rgb, np.ndarray):
        return rgb @ LUMINANCE.astype(np.result_type(rgb.dtype, np.float32))
    w = [float(x) for x in LUMINANCE]
    return rgb[0] * w[0] + rgb[1] * w[1] + rgb[2] * w[2]


def linear_to_srgb(x: np.ndarray) -> np.ndarray:
    """Linear values clamped to [0, 1], through the sRGB transfer curve."""
    x = np.clip(x, 0.0, 1.0)
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(x, 1 / 2.4) - 0.055)


def auto_exposure(image: np.ndarray) -> float:
    """The scale that brings the mean luminance of the finite pixels (negatives as 0) to
    ``MIDDLE_GREY``; 1 for an image with no finite light."""
    x = np.asarray(image, dtype=np.float64)
    good = np.all(np.isfinite(x), axis=-1)
    if not good.any():
        return 1.0
    mean = float(np.mean(np.maximum(x[good], 0.0) @ LUMINANCE))
    return MIDDLE_GREY / mean if mean > 0 else 1.0


def tonemap(image: np.ndarray, exposure: float = 1.0) -> np.ndarray:
    """(H, W, 3) linear RGB -> (H, W, 3) uint8 sRGB.

    The image is scaled by ``exposure`` (``auto_exposure(image)`` for a preview; reports keep 1 so
    that every method is shown alike), negative values become 0, then Reinhard on luminance,
    ``rgb / (1 + L)``, clamp to [0, 1] and the sRGB curve. Non-finite pixels become
    ``NONFINITE_RGB``.
    """
    x = np.asarray(image, dtype=np.float64)
    bad = ~np.all(np.isfinite(x), axis=2)
    x = np.maximum(np.where(bad[..., None], 0.0, x) * float(exposure), 0.0)
    y = x / (1.0 + x @ LUMINANCE)[..., None]
    out = np.round(linear_to_srgb(y) * 255.0).astype(np.uint8)
    out[bad] = NONFINITE_RGB
    return out
