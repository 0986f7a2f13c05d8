"""Procedural textures (numpy), written as 8-bit sRGB PNG or float EXR with OpenImageIO.

Patterns: checker, stripes, bricks, fBm value noise, wood rings. Each takes a generator so a
texture is determined by the seed it was drawn with. Values are linear RGB in [0, 1].
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from pipeline.imaging import linear_to_srgb

Pattern = Callable[[np.random.Generator, int], np.ndarray]


def _grid(size: int) -> tuple[np.ndarray, np.ndarray]:
    t = (np.arange(size) + 0.5) / size
    return np.meshgrid(t, t, indexing="xy")


def _two_colours(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    a = rng.uniform(0.05, 0.9, 3)
    b = np.clip(a * rng.uniform(0.2, 0.6) + rng.uniform(0.0, 0.2, 3), 0.02, 0.95)
    return a, b


def checker(rng: np.random.Generator, size: int) -> np.ndarray:
    x, y = _grid(size)
    n = int(rng.integers(2, 12))
    a, b = _two_colours(rng)
    m = ((np.floor(x * n) + np.floor(y * n)) % 2)[..., None]
    return a * m + b * (1 - m)


def stripes(rng: np.random.Generator, size: int) -> np.ndarray:
    x, y = _grid(size)
    n = int(rng.integers(3, 20))
    ang = rng.uniform(0, np.pi)
    s = np.cos(ang) * x + np.sin(ang) * y
    a, b = _two_colours(rng)
    m = (0.5 + 0.5 * np.sin(2 * np.pi * n * s))[..., None]
    return a * m + b * (1 - m)


def bricks(rng: np.random.Generator, size: int) -> np.ndarray:
    x, y = _grid(size)
    rows = int(rng.integers(4, 12))
    yy = y * rows
    xx = x * rows / 2 + 0.5 * (np.floor(yy) % 2)
    mortar = (np.minimum(yy % 1, 1 - yy % 1) < 0.06) | (np.minimum(xx % 1, 1 - xx % 1) < 0.03)
    brick, mort = _two_colours(rng)
    jitter = 1 + 0.15 * (noise(rng, size)[..., :1] - 0.5)
    return np.where(mortar[..., None], mort, brick * jitter)


def noise(rng: np.random.Generator, size: int, octaves: int = 5) -> np.ndarray:
    """fBm of bilinearly interpolated value noise, tinted between two colours."""
    acc = np.zeros((size, size))
    amp, total = 1.0, 0.0
    for o in range(octaves):
        n = 2 ** (o + 2)
        lattice = rng.random((n + 1, n + 1))
        t = np.linspace(0, n, size, endpoint=False)
        i = t.astype(int)
        f = t - i
        f = f * f * (3 - 2 * f)
        g = lattice[i][:, i] * (1 - f)[:, None] * (1 - f)[None, :]
        g += lattice[i + 1][:, i] * f[:, None] * (1 - f)[None, :]
        g += lattice[i][:, i + 1] * (1 - f)[:, None] * f[None, :]
        g += lattice[i + 1][:, i + 1] * f[:, None] * f[None, :]
        acc += amp * g
        total += amp
        amp *= 0.5
    m = (acc / total)[..., None]
    a, b = _two_colours(rng)
    return a * m + b * (1 - m)


def wood(rng: np.random.Generator, size: int) -> np.ndarray:
    x, y = _grid(size)
    cx, cy = rng.uniform(-1, 2, 2)
    r = np.hypot(x - cx, (y - cy) * 0.2) * rng.uniform(10, 30)
    r += 2 * noise(rng, size, 3)[..., 0]
    m = (0.5 + 0.5 * np.sin(2 * np.pi * r))[..., None] ** 3
    light = np.array([0.55, 0.35, 0.18]) * rng.uniform(0.7, 1.2)
    dark = light * 0.45
    return np.clip(light * (1 - m) + dark * m, 0, 1)


PATTERNS: dict[str, Pattern] = {
    "checker": checker, "stripes": stripes, "bricks": bricks, "noise": noise, "wood": wood,
}


def write_texture(path: str | Path, rgb: np.ndarray) -> None:
    """Write linear RGB (H, W, 3): ``.png`` as 8-bit sRGB, ``.exr`` as float (atomic)."""
    from pipeline.storage.images import write_image

    path = Path(path)
    rgb = np.asarray(rgb, dtype=np.float32)
    if not np.all(np.isfinite(rgb)) or rgb.min() < 0:
        raise ValueError(f"{path}: texture values must be finite and >= 0")
    if path.suffix.lower() == ".png":
        write_image(path, np.round(linear_to_srgb(rgb) * 255).astype(np.uint8))
    else:
        write_image(path, rgb)


def make_texture(pattern: str, rng: np.random.Generator, size: int = 256) -> np.ndarray:
    return np.clip(PATTERNS[pattern](rng, size), 0.0, 1.0)
