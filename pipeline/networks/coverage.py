"""How much of a block of the tile's square lies above a pixel's own surface (DESIGN.md 3).

A tile's hierarchy lives in the tile frame, but a pixel's incident field is zero (not traced)
in directions below its own surface: the "uncovered domain" where the two hemispheres differ.
The GT value of a block is therefore ``c * (mean radiance over the part above the surface)``
with ``c`` the block's covered fraction in square measure, a fact of geometry. Pixels on a
surface tilted against their tile (a crease, an object's edge inside a tile) have most blocks
at ``c`` near 0; a reconstruction that multiplies by ``c`` gets those zeros exactly instead of
spreading the tile's radiance into them.

``covered_fraction`` is exact along the zenith and a midpoint rule along the azimuth: for a
fixed azimuth ``phi`` the direction ``(sin t cos phi, sin t sin phi, cos t)`` is above the
surface of normal ``n`` where ``a sin t + n_z cos t > 0`` with ``a = n_x cos phi + n_y sin
phi``, i.e. ``|t - beta| < pi / 2`` with ``beta = atan2(a, n_z)``: one interval of ``t``, so one
interval of ``u = sin^2 t`` per azimuth.
"""

from __future__ import annotations

import numpy as np

from pipeline.directions.blocks import block_bounds

AZIMUTHS = 16
"""Midpoints along a block's azimuth extent."""


def covered_fraction(normal: np.ndarray, depth, iu, iv, azimuths: int = AZIMUTHS) -> np.ndarray:
    """The fraction of each block above the surface of ``normal``.

    ``normal`` (..., 3): the pixel's unit shading normal in its tile's frame (a zero vector,
    as padding pixels have, counts as fully covered); ``depth``, ``iu``, ``iv`` (..., B)
    broadcast against ``normal[..., None, 0]``. Returns (..., B) float32 in [0, 1].
    """
    n = np.asarray(normal, np.float64)
    u0, u1, v0, v1 = block_bounds(depth, iu, iv)
    k = (np.arange(azimuths) + 0.5) / azimuths
    phi = 2.0 * np.pi * (v0[..., None] + (v1 - v0)[..., None] * k)  # (..., B, A)
    nx, ny, nz = (n[..., i, None, None] for i in range(3))
    a = nx * np.cos(phi) + ny * np.sin(phi)
    # The interval |t - beta| < pi / 2 clipped to [0, pi / 2], in u = sin^2 t, without the
    # angles: where it is cut, its end is at sin^2 = cos^2 beta = nz^2 / (a^2 + nz^2); the
    # lower end is cut for beta >= pi / 2 (a >= 0 > nz), the upper one for beta < 0 (a < 0), and
    # there is nothing left for beta < -pi / 2 (a < 0, nz < 0).
    nz2 = np.broadcast_to(nz * nz, a.shape)
    with np.errstate(invalid="ignore", divide="ignore"):
        c2 = np.where(a * a + nz2 > 0, nz2 / (a * a + nz2), 1.0)
    neg_z = np.broadcast_to(nz < 0, a.shape)
    s_lo = np.where((a >= 0) & neg_z, c2, 0.0)
    s_hi = np.where(a >= 0, 1.0, np.where(neg_z, 0.0, c2))
    lo = np.maximum(s_lo, u0[..., None])
    hi = np.minimum(s_hi, u1[..., None])
    frac = (np.maximum(hi - lo, 0.0) / (u1 - u0)[..., None]).mean(-1)
    degenerate = (np.abs(n).sum(-1) == 0)[..., None]
    return np.where(degenerate, 1.0, np.clip(frac, 0.0, 1.0)).astype(np.float32)
