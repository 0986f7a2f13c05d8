"""The Q-network's inputs for blocks of tile states (paper section 5.3, Fig. 8; DESIGN.md 5).

Per block j (a leaf) of a tile, image-space maps over the tile's pixels:

- **G** (26): the R-network's paper channels, standardized with its normalization; the radiance
  gradients come from the state's samples (``reconstruct.radiance_gradients``);
- **R^j** (4): ``log1p(mean / s)`` (RGB) and ``log1p(var / s^2)`` of the block's samples;
- **H^j** (2): ``log1p`` of the samples drawn in B^j, and the deepest hierarchy level inside
  B^j over the maximum depth;
- **R^parent(j)** (4): the same as R^j for the parent block (all the samples inside it).

``s`` is the tile's scale: the mean luminance over its valid pixels of their mean over the
square, so a tile's inputs do not depend on its overall brightness (as the R-network's).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from pipeline.adaptive.reconstruct import radiance_gradients
from pipeline.adaptive.state import Stats, TileState
from pipeline.adaptive.tiles import TileInputs
from pipeline.imaging import LUMINANCE
from pipeline.networks.inputs import (
    G_CHANNELS,
    GRADIENTS,
    SCALE_MIN,
    Normalization,
    gradient_channels,
)

CHANNELS = G_CHANNELS + 4 + 2 + 4


def tile_scale(state: TileState) -> float:
    lum = state.stats[0].mean @ LUMINANCE
    v = state.valid
    return max(float(lum[v].mean()) if v.any() else 0.0, SCALE_MIN)


def _radiance(st: Stats, s: float) -> np.ndarray:
    """(P, 4) log-encoded mean and variance at scale ``s``."""
    return np.concatenate([np.log1p(np.maximum(st.mean, 0) / s),
                           np.log1p(np.maximum(st.var, 0) / s ** 2)[:, None]], 1)


def tile_geometry(tiles: TileInputs, state: TileState, norm: Normalization) -> np.ndarray:
    """(26, H, W) the standardized G channels of ``state``'s tile."""
    h = tiles.size
    s = tile_scale(state)
    g = tiles.g[state.tile][:G_CHANNELS].astype(np.float64)
    grad = radiance_gradients(state, h, tiles.film_width)
    g[GRADIENTS] = gradient_channels(grad, np.full((h, h), s))
    g = (g - norm.mean[:G_CHANNELS, None, None]) / norm.std[:G_CHANNELS, None, None]
    return (g * state.valid.reshape(h, h)).astype(np.float32)


def block_maps(blocks: Sequence[tuple[TileState, int]], size: int) -> np.ndarray:
    """(B, 10, H, W) the block's own channels (R^j, H^j, R^parent(j)) of (state, leaf key)
    pairs: what differs between the blocks of one tile."""
    out = np.zeros((len(blocks), CHANNELS - G_CHANNELS, size, size), np.float32)
    scales: dict[int, float] = {}
    for b, (st, key) in enumerate(blocks):
        if id(st) not in scales:
            scales[id(st)] = tile_scale(st)
        s = scales[id(st)]
        own = st.stats[key]
        hier = np.stack([np.log1p(own.drawn),
                         np.full(st.pixels, st.max_depth_inside(key) / st.limits.max_depth)], 1)
        par = st.parent_stats(key)
        maps = np.concatenate([_radiance(own, s), hier, _radiance(par, s)], 1)  # (P, 10)
        maps *= st.valid[:, None]
        out[b] = maps.T.reshape(-1, size, size)
    return out


def block_features(tiles: TileInputs, blocks: Sequence[tuple[TileState, int]],
                   norm: Normalization, geometry: dict[int, np.ndarray] | None = None
                   ) -> torch.Tensor:
    """(B, CHANNELS, H, W) inputs for (state, leaf key) pairs. ``geometry``: a cache of
    ``tile_geometry`` per state id (filled as it goes)."""
    geometry = {} if geometry is None else geometry
    h = tiles.size
    out = np.zeros((len(blocks), CHANNELS, h, h), np.float32)
    for b, (st, _) in enumerate(blocks):
        if id(st) not in geometry:
            geometry[id(st)] = tile_geometry(tiles, st, norm)
        out[b, :G_CHANNELS] = geometry[id(st)]
    out[:, G_CHANNELS:] = block_maps(blocks, h)
    return torch.from_numpy(out)
