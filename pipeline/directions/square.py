"""The cosine-weighted unit square and local directions (DESIGN.md section 2).

Local frame: z is the normal, ``z = cos(theta)``. Square coordinates::

    u = sin^2(theta) = x^2 + y^2          v = atan2(y, x) / (2 pi)  wrapped to [0, 1)
    inverse:  phi = 2 pi v,  (cos(phi) sqrt(u), sin(phi) sqrt(u), sqrt(1 - u))

The map is area-preserving for the cosine-weighted measure: uniform (u, v) is cosine-weighted
hemisphere sampling, and a density over the square converts to solid angle by
``p_omega = p_square * cos(theta) / pi``. ``u`` is computed as ``x^2 + y^2`` (not ``1 - z^2``) so
that directions near the pole keep their precision in float32.

Every function works on numpy arrays and on Dr.Jit arrays alike.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

INV_PI = 1.0 / math.pi
INV_TWO_PI = 0.5 / math.pi
# Largest float32 below 1: keeps v (and u) inside [0, 1) after rounding.
ONE_MINUS_EPS = float(np.nextafter(np.float32(1.0), np.float32(0.0)))


class _Ops:
    """The few elementwise operations the maps need, for numpy or Dr.Jit."""

    def __init__(self, x: Any) -> None:
        if isinstance(x, (np.ndarray, np.generic, float, int)):
            self.sqrt, self.cos, self.sin, self.atan2 = np.sqrt, np.cos, np.sin, np.arctan2
            self.select, self.minimum, self.maximum = np.where, np.minimum, np.maximum
            self.floor = np.floor
        else:
            import drjit as dr

            self.sqrt, self.cos, self.sin, self.atan2 = dr.sqrt, dr.cos, dr.sin, dr.atan2
            self.select, self.minimum, self.maximum = dr.select, dr.minimum, dr.maximum
            self.floor = dr.floor


def square_to_local(u: Any, v: Any) -> tuple[Any, Any, Any]:
    """(u, v) in [0, 1]^2 -> unit local direction (x, y, z) with z >= 0."""
    op = _Ops(u)
    u = op.minimum(op.maximum(u, 0.0), 1.0)
    r = op.sqrt(u)
    phi = (2.0 * math.pi) * v
    return r * op.cos(phi), r * op.sin(phi), op.sqrt(1.0 - u)


def local_to_square(x: Any, y: Any, z: Any) -> tuple[Any, Any, Any]:
    """Unit local direction -> (u, v, valid); ``valid`` is False below the horizon (z <= 0).

    For invalid directions (u, v) is the mirror image in the upper hemisphere and must not be used.
    """
    op = _Ops(x)
    u = op.minimum(x * x + y * y, ONE_MINUS_EPS)
    v = op.atan2(y, x) * INV_TWO_PI
    v = v - op.floor(v)  # wrap (-0.5, 0.5] to [0, 1)
    v = op.minimum(op.maximum(v, 0.0), ONE_MINUS_EPS)
    return u, v, z > 0.0

