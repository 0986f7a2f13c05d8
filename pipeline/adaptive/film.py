"""A whole film cut into the tiles the adaptive sampler works on (DESIGN.md sections 3 and 4).

At render time there is no groundtruth crop: the G-buffer features of every film pixel are
traced here (``groundtruth.crop_features``, the same code and sub-pixel samples as the
dataset), the film is cut into ``tile x tile`` tiles (edge tiles padded with invalid pixels), and
each tile gets what ``tiles.TileInputs`` holds for a crop: its frame (the tile normal of
``directions.frames.tile_frames``), its pixels' first vertices and normals, and the R-network's G
maps, normalized per tile as the training crops were normalized per crop (the training crops
are one tile each).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from pipeline.adaptive.tiles import TileInputs


@dataclass(frozen=True)
class FilmTiles:
    """The tiles of a film and where their pixels lie in it."""

    inputs: TileInputs
    film_index: np.ndarray
    """(T, P) int64 each tile pixel's film pixel ``y * width + x`` (-1: padding)."""
    width: int
    height: int

    def to_film(self, values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """Per tile pixel ``values`` (T, P, ...) -> per film pixel (width * height, ...)."""
        out = np.full((self.width * self.height,) + values.shape[2:], fill, values.dtype)
        ok = self.film_index >= 0
        out[self.film_index[ok]] = values[ok]
        return out


def film_tiles(mi: Any, scene: Any, tile: int, feature_spp: int, seed: int,
               max_chain: int = 8) -> FilmTiles:
    """The tiles of ``scene``'s film (call after ``init_mitsuba``)."""
    from pipeline.directions.frames import tile_frames, to_local
    from pipeline.groundtruth import G_LAYERS, crop_features
    from pipeline.networks.inputs import geometry, reference_depth

    width, height = (int(x) for x in scene.sensors()[0].film().size())
    feats = crop_features(mi, scene, 0, 0, width, height, feature_spp,
                          np.random.default_rng(seed), seed, max_chain)
    part, tile_normals, _ = tile_frames(feats.layers["normal"], feats.valid, tile)
    t_n = part.count
    pos = feats.centre.position.reshape(height, width, 3)
    nrm = feats.centre.normal.reshape(height, width, 3)
    g = np.zeros((t_n, 32, tile, tile), np.float32)
    idx = np.full((t_n, tile, tile), -1, np.int64)
    points = np.zeros((t_n, tile, tile, 3), np.float32)
    normals = np.zeros((t_n, tile, tile, 3), np.float32)
    local = np.zeros((t_n, tile, tile, 3), np.float32)
    film = np.arange(width * height).reshape(height, width)
    for t in range(t_n):  # a few dozen tiles a film; each step is vectorized over its pixels
        y0, y1, x0, x1 = part.bounds(t)
        win = {k: v[y0:y1, x0:x1] for k, v in feats.layers.items()}
        ok = feats.valid[y0:y1, x0:x1]
        h, w = ok.shape
        tn = np.broadcast_to(tile_normals[t].astype(np.float64), (h, w, 3))
        p, n = pos[y0:y1, x0:x1].astype(np.float64), nrm[y0:y1, x0:x1].astype(np.float64)
        origin = p[ok].mean(0) if ok.any() else np.zeros(3)
        n_loc = to_local(n.reshape(-1, 3), tn.reshape(-1, 3)).reshape(h, w, 3)
        p_loc = to_local((p - origin).reshape(-1, 3), tn.reshape(-1, 3)).reshape(h, w, 3)
        extra = np.concatenate([n_loc, p_loc / reference_depth(win)], -1)
        extra = np.where(ok[..., None], np.nan_to_num(extra), 0.0).transpose(2, 0, 1)
        g[t, :24, :h, :w] = geometry(win, G_LAYERS)
        g[t, 26:, :h, :w] = extra
        idx[t, :h, :w] = np.where(ok, film[y0:y1, x0:x1], -1)
        points[t, :h, :w] = np.where(ok[..., None], p, 0.0)
        normals[t, :h, :w] = np.where(ok[..., None], n, 0.0)
        local[t, :h, :w] = np.where(ok[..., None], n_loc, 0.0)
    valid = idx.reshape(t_n, -1) >= 0
    crop_index = np.where(valid, np.cumsum(valid, axis=1) - 1, -1)
    inputs = TileInputs(
        g=g * valid.reshape(t_n, 1, tile, tile), valid=valid,
        points=points.reshape(t_n, -1, 3), normals=normals.reshape(t_n, -1, 3),
        frames=tile_normals.astype(np.float32),
        local_normals=np.ascontiguousarray(local.transpose(0, 3, 1, 2)),
        crop_index=crop_index, film_width=width, size=tile)
    return FilmTiles(inputs, idx.reshape(t_n, -1), width, height)
