"""A groundtruth crop cut into the tiles the adaptive sampler works on (DESIGN.md section 3).

Each tile is a ``tile x tile`` square of pixel maps (edge tiles padded with invalid pixels), with
its pixels' first vertices (where new samples start), their normals in the world and in the tile
frame, and the G maps of the R-network (the 24 scale-free G-buffer channels and the 6 extended
ones; the 2 radiance-gradient channels are made from the live samples, ``state``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.directions.frames import TilePartition


@dataclass(frozen=True)
class TileInputs:
    """T tiles of one crop, each an H x W map (P = H * W pixels, row-major)."""

    g: np.ndarray
    """(T, 32, H, W) float32 G channels as the R-network's ``RadianceReconstructor`` takes them;
    channels 24-25 (the radiance gradients) are 0 here."""
    valid: np.ndarray
    """(T, P) bool: a pixel with a first vertex (padding and masked pixels: False)."""
    points: np.ndarray
    """(T, P, 3) float32 first vertices (0 where invalid)."""
    normals: np.ndarray
    """(T, P, 3) float32 world shading normals."""
    frames: np.ndarray
    """(T, 3) float32 tile normals (the frame of every tile's directions)."""
    local_normals: np.ndarray
    """(T, 3, H, W) float32 each pixel's normal in its tile frame (0 where invalid)."""
    crop_index: np.ndarray
    """(T, P) int64 each pixel's index among the crop's valid pixels (-1: none)."""
    film_width: int
    """The gradient unit of the G channels (per normalized image coordinate)."""
    size: int
    """H = W, the tile side."""

    @property
    def tiles(self) -> int:
        return int(self.valid.shape[0])

    @property
    def pixels(self) -> int:
        return int(self.valid.shape[1])


def crop_tiles(folder: str | Path, tile: int) -> TileInputs:
    """The tiles of the groundtruth crop in ``folder`` (``tile``: the manifest's tile size, the
    one the crop's tile frames were built with)."""
    from pipeline.groundtruth import G_LAYERS, open_crop
    from pipeline.networks.inputs import geometry, reference_depth

    crop = open_crop(folder)
    feats = crop.features
    h, w = feats["mask"].shape
    part = TilePartition(h, w, tile)
    geo = geometry(feats, G_LAYERS)  # (24, h, w)
    extra = crop.tile_geometry(reference_depth(feats))  # (6, h, w)
    full = np.concatenate([geo, np.zeros((2, h, w), np.float32), extra], 0)
    pix = crop.pixels
    index = np.full((h, w), -1, np.int64)
    index[pix[:, 0], pix[:, 1]] = np.arange(len(pix))
    pos = np.asarray(crop.group["vertex_position"][:], np.float32)
    nrm = np.asarray(crop.group["vertex_normal"][:], np.float32)
    tn = np.asarray(crop.group["tile_normals"][:], np.float32)
    tf = crop.tile_frame().normal
    t_n = part.count
    g = np.zeros((t_n, full.shape[0], tile, tile), np.float32)
    idx = np.full((t_n, tile, tile), -1, np.int64)
    for t in range(t_n):  # a handful of tiles per crop
        y0, y1, x0, x1 = part.bounds(t)
        g[t, :, :y1 - y0, :x1 - x0] = full[:, y0:y1, x0:x1]
        idx[t, :y1 - y0, :x1 - x0] = index[y0:y1, x0:x1]
    idx = idx.reshape(t_n, -1)
    ok = idx >= 0
    safe = np.maximum(idx, 0)
    if len(pos) == 0:  # no valid pixel (sky, or an emitter seen directly): nothing to index
        pos = nrm = tf = np.zeros((1, 3), np.float32)
    points = np.where(ok[..., None], pos[safe], 0).astype(np.float32)
    normals = np.where(ok[..., None], nrm[safe], 0).astype(np.float32)
    local = np.where(ok[..., None], tf[safe], 0).astype(np.float32)
    local = local.reshape(t_n, tile, tile, 3).transpose(0, 3, 1, 2)
    g *= ok.reshape(t_n, 1, tile, tile)
    width = int(crop.group.attrs.get("gradient_scale", crop.meta.get("image", [w])[0]))
    return TileInputs(g=g, valid=ok, points=points, normals=normals, frames=tn[:t_n],
                      local_normals=np.ascontiguousarray(local), crop_index=idx,
                      film_width=width, size=tile)


def crop_scene(folder: str | Path) -> Path:
    """The scene file a groundtruth crop was traced in (its scenegen variant's ``scene.xml``)."""
    import json

    from pipeline.errors import InputError

    folder = Path(folder)
    task = json.loads((folder / "task.json").read_text())
    scene = folder.parent.parent / "scenegen" / task["upstream"]["scene"] / "scene.xml"
    if not scene.is_file():
        raise InputError(f"{folder}: its scene {scene} is missing (rerun scenegen)")
    return scene
