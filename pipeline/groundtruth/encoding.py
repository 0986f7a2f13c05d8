"""How GT fields are stored: float16 of log1p(value / scale), with a float32 scale per pixel.

Incident radiance spans many orders of magnitude inside one pixel's field (a 1e5 light beside a
1e-4 shadow) and across scenes (near-black ones), and half floats overflow above 65504 (DESIGN.md
section 10). Dividing by the pixel's own mean and taking log1p keeps every value in half range with
at most 1 % relative error from 1e-4 to 1e8 times the scale (measured in the tests); below that the
absolute error is under 1e-7 of the scale. ``float32`` mode stores values as they are.
"""

from __future__ import annotations

import numpy as np

TINY = 1e-30


def pixel_scale(values: np.ndarray) -> np.ndarray:
    """Per-pixel scale (P,) of fields (P, ...): the mean value, or 1 for an all-zero field."""
    flat = values.reshape(values.shape[0], -1)
    m = flat.mean(axis=1, dtype=np.float64)
    return np.where(m > TINY, m, 1.0).astype(np.float32)


def encode(values: np.ndarray, scale: np.ndarray, mode: str) -> np.ndarray:
    """values (P, ...) >= 0 -> stored array."""
    if mode == "float32":
        return values.astype(np.float32)
    s = scale.reshape((-1,) + (1,) * (values.ndim - 1)).astype(np.float64)
    return np.log1p(np.maximum(values, 0.0) / s).astype(np.float16)


def decode(stored: np.ndarray, scale: np.ndarray | float, mode: str) -> np.ndarray:
    """Stored array -> float32 values."""
    if mode == "float32":
        return np.asarray(stored, dtype=np.float32)
    s = np.asarray(scale, dtype=np.float32)
    s = s.reshape(s.shape + (1,) * (np.ndim(stored) - s.ndim))
    return (np.expm1(np.asarray(stored, dtype=np.float32)) * s).astype(np.float32)
