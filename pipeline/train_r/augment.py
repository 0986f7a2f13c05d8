"""Augmentations of the R-network's training batches (paper section 6.1).

- **Image flips** (the x- or y-gradient channels of G change sign) and an **RGB permutation**
  per example: radiance stays physically valid.
- **Stripes** (``dark_stripes``): a random line of pixels, 1-5 pixels wide, whose whole incident
  field is scaled by one factor ``k = 10^(+-[0.5, 2.5])``, darker or brighter with equal odds (a
  one-sided darkening taught the network that a pixel is darker than its neighbours more often
  than it is, and biased the field dark), in the inputs (child means times ``k``, variances times
  ``k^2``, counts kept) and in the target alike. A gap between two objects, a crevice or a
  shadowed strip inside a lit tile looks like this: pixels whose own samples agree with each other
  and not with their neighbours. The procedural training scenes have few of them (0.5 % of their
  pixels are darker than a tenth of their crop's median, against 1-2 % on living-room), and a
  network that never saw one gives such pixels the radiance of their tile. The field scaled by
  ``k`` is what a pixel behind a partial occluder of constant transmittance would see; the
  geometric channels are left as they are (the radiance gradients at the stripe's edge then
  understate it, which teaches the network to trust the pixel's own samples over G there).
"""

from __future__ import annotations

import numpy as np

# Channels of G whose sign an image flip reverses: x- and y-gradients (examples.geometry order:
# normal, normal_var, normal_dx, normal_dy, position, position_var, position_dx, position_dy,
# depth, depth_var, depth_grad (x, y), then the radiance gradients (x, y)).
FLIP_X = [4, 5, 6, 14, 15, 16, 22, 24]
FLIP_Y = [7, 8, 9, 17, 18, 19, 23, 25]
MAPS = ("g", "r", "target", "coverage", "mask", "tiles", "reference", "counts")
DARK_LOG10 = (-2.5, -0.5)
"""The range of log10 of a darkening stripe's factor; a brightening one is its inverse."""
DARK_HALF_WIDTH = (0.5, 2.5)
"""The range of a stripe's half width in pixels."""


def dark_stripe(shape: tuple[int, int], rng: np.random.Generator) -> np.ndarray:
    """(H, W) bool: the pixels within a random half width of a random line through the crop."""
    h, w = shape
    yy, xx = np.mgrid[:h, :w]
    angle = rng.uniform(0.0, np.pi)
    dist = np.abs((yy - rng.uniform(0, h)) * np.cos(angle) - (xx - rng.uniform(0, w))
                  * np.sin(angle))
    return dist < rng.uniform(*DARK_HALF_WIDTH)


def darken(r: np.ndarray, target: np.ndarray, reference: np.ndarray, region: np.ndarray,
           k: float) -> None:
    """Scale one example's field by ``k`` on ``region`` (H, W), in place: ``r`` (16, C, H, W)
    log1p-encoded means (channels 0-2) and variance (channel 3), ``target`` (16, 3, H, W)
    and ``reference`` (H, W) linear."""
    mean = r[:, :3]
    mean[:, :, region] = np.log1p(k * np.expm1(mean[:, :, region]))
    var = r[:, 3]
    var[:, region] = np.log1p(k * k * np.expm1(var[:, region]))
    target[:, :, region] *= k
    reference[region] *= k


def augment(b: dict[str, np.ndarray], rng: np.random.Generator, dark: float = 0.0
            ) -> dict[str, np.ndarray]:
    """Flips and an RGB permutation per example, and with probability ``dark`` a dark
    stripe; returns new arrays (``b`` is not changed)."""
    a = {k: b[k].copy() for k in MAPS if k in b}
    g, r, t = a["g"], a["r"], a["target"]
    for e in range(len(g)):
        if rng.random() < 0.5:
            for k in a:
                a[k][e] = a[k][e][..., ::-1]
            g[e][FLIP_X] *= -1
        if rng.random() < 0.5:
            for k in a:
                a[k][e] = a[k][e][..., ::-1, :]
            g[e][FLIP_Y] *= -1
        perm = rng.permutation(3)
        r[e][:, :3] = r[e][:, perm]
        t[e] = t[e][:, perm]
        if dark and rng.random() < dark:
            darken(r[e], t[e], a["reference"][e], dark_stripe(a["mask"].shape[1:], rng),
                   float(10 ** (rng.uniform(*DARK_LOG10) * rng.choice((-1.0, 1.0)))))
    return {**b, **a}
