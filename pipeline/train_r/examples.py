"""Training examples of the R-network from one groundtruth crop (paper sections 4.1 and 6.1).

An example is one (sample buffer, parent slot) of a crop: for every pixel, the 26 geometric
channels G, the 16 children's radiance features R^j of the parent its tile holds in that slot,
and the GT means of those children (the target), all as image-space maps over the crop.

Normalization: ``pipeline.networks.inputs`` (DESIGN.md section 4), the one definition that
training and every user of a trained network share; the per-tile scale ``s`` of a parent is the
mean luminance of the tile's sample means in that parent, and the loss compares the network's
output with ``GT / s`` (``loss``). Both input sets are prepared (``networks.inputs.INPUTS``).

The GT block means come from one block-mean pyramid per crop (``block_means`` of each depth the
buffers use), decoded once: a training step never touches the G x G fields.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from pipeline.directions import blocks as B
from pipeline.groundtruth import G_LAYERS, Crop, block_means, open_crop
from pipeline.imaging import LUMINANCE
from pipeline.networks.coverage import covered_fraction
from pipeline.networks.inputs import (
    INPUTS,
    encode_children,
    geometry,
    gradient_channels,
    reference_depth,
    scale_floor,
    select_inputs,
)

__all__ = ["G_CHANNELS", "INPUTS", "R_CHANNELS", "CropExamples", "crop_examples", "geometry",
           "select_inputs", "tile_geometry"]

G_CHANNELS, R_CHANNELS = INPUTS["extended"]
"""The channels prepared: the extended set, of which the paper's are the first."""


@dataclass(frozen=True)
class CropExamples:
    """Every example of one crop, stacked over N = buffers x parent slots."""

    g: np.ndarray
    """(N, 32, H, W) float32 normalized geometric channels, the extended set (the radiance
    gradients differ by buffer, so G is per example)."""
    r: np.ndarray
    """(N, 16, 5, H, W) float32 normalized radiance features, the extended set (0 where the
    pixel has no parent)."""
    target: np.ndarray
    """(N, 16, 3, H, W) float32 GT child means divided by the scale."""
    scale: np.ndarray
    """(N, H, W) float32 the per-tile scale of each pixel."""
    reference: np.ndarray
    """(N, H, W) float32 the pixel's GT mean radiance over the whole square (luminance; its
    irradiance over pi) divided by the scale: the evaluation's reference level, the same for
    every buffer and depth of a pixel."""
    coverage: np.ndarray
    """(N, 16, H, W) float32 the fraction of each child above the pixel's own surface
    (``networks.coverage``): the GT is 0 on the rest, so the network's value is multiplied
    by it (training and every reconstruction)."""
    mask: np.ndarray
    """(N, H, W) bool: a valid pixel whose tile holds a parent in this slot."""
    wrap: np.ndarray
    """(N,) bool: the parent is the root (the children's azimuth wraps around)."""
    spb: np.ndarray
    """(N,) int32 samples per block of the example's buffer."""
    depth: np.ndarray
    """(N,) int32 depth of the children."""

    def save(self, path: Path) -> None:
        np.savez(path, **{k: getattr(self, k) for k in self.__dataclass_fields__})

    @classmethod
    def load(cls, path: Path, half: bool = False) -> CropExamples:
        """The examples saved at ``path``; arrays stored in half precision stay so with
        ``half`` (half the memory of a training cache), else become float32."""
        with np.load(path) as f:
            return cls(**{k: (f[k].astype(np.float32) if f[k].dtype == np.float16 and not half
                              else f[k]) for k in cls.__dataclass_fields__})


def tile_geometry(crop: Crop, ref_depth: float) -> np.ndarray:
    """(6, H, W) each pixel's shading normal and position in its tile's frame (position over
    the crop's mean depth), 0 outside the valid pixels."""
    tf = crop.tile_frame()
    a = np.concatenate([tf.normal, tf.position / ref_depth], -1)
    return np.nan_to_num(crop.to_image(a.astype(np.float32)).transpose(2, 0, 1))


def crop_examples(folder: str | Path) -> CropExamples | None:
    """Every (buffer, parent slot) example of the groundtruth crop in ``folder``; None when it
    has none (no valid pixel)."""
    crop = open_crop(folder)
    if len(crop.pixels) == 0:
        return None
    feats = crop.features
    pix = crop.pixels
    tile = np.asarray(crop.group["tile_of_pixel"][:])
    normal = crop.tile_frame().normal  # (V, 3) each pixel's normal in its tile's frame
    geo = geometry(feats, G_LAYERS)
    extra = tile_geometry(crop, reference_depth(feats))
    field = crop.gt(slice(None))  # (V, G, G, 3), decoded once
    pyramid: dict[int, np.ndarray] = {}
    lum = LUMINANCE.astype(np.float64)
    level = field.astype(np.float64).mean((1, 2)) @ lum  # (V,) cells have equal measure
    out: dict[str, list[np.ndarray]] = {k: [] for k in CropExamples.__dataclass_fields__}
    brightest = 0.0
    bufs = [crop.buffer(spb, d) for spb, d in crop.buffers()]
    for b in bufs:
        brightest = max(brightest, float(np.max(b.mean.astype(np.float64) @ lum, initial=0.0)))
    for b in bufs:
        if b.depth not in pyramid:
            pyramid[b.depth] = block_means(field, b.depth)  # (V, 4^d, 4^d, 3)
        grid = pyramid[b.depth]
        pid = b.parents[tile]  # (V, K, 3) each pixel's tile's parents
        has = pid[..., 0] >= 0
        cd, cu, cv = B.children(np.maximum(pid[..., 0], 0), np.maximum(pid[..., 1], 0),
                                np.maximum(pid[..., 2], 0))  # (V, K, 16)
        cover = covered_fraction(normal[:, None], cd, cu, cv)  # (V, K, 16)
        v_idx = np.arange(len(pix))[:, None, None]
        target = grid[v_idx, cu, cv]  # (V, K, 16, 3)
        # The tile's scale: the mean luminance of its pixels' sample means in the parent.
        mean = b.mean.astype(np.float64)
        lum_mean = (mean @ lum).mean(-1)  # (V, K)
        n_tiles = int(tile.max()) + 1 if len(tile) else 0
        sums = np.zeros((n_tiles, lum_mean.shape[1]))
        np.add.at(sums, tile, lum_mean)
        counts = np.bincount(tile, minlength=n_tiles)[:, None]
        tile_scale = sums / np.maximum(counts, 1)
        scale = np.maximum(tile_scale[tile], scale_floor(brightest))  # (V, K)
        s = scale[..., None, None]
        count = (b.count if b.count is not None else np.full(b.var.shape, b.spb))
        r = encode_children(mean, b.var.astype(np.float64), count, scale)  # (V, K, 16, 5)
        grad = b.radiance_grad.transpose(2, 0, 1)  # (2, H, W)
        for k in range(pid.shape[1]):
            ok = has[:, k]
            if not ok.any():
                continue
            grad_k = gradient_channels(grad, crop.to_image(scale[:, k].astype(np.float64)))
            out["g"].append(np.concatenate([geo, grad_k, extra], 0))
            out["r"].append(crop.to_image(r[:, k]).transpose(2, 3, 0, 1))
            out["target"].append(crop.to_image(target[:, k] / s[:, k])
                                 .transpose(2, 3, 0, 1))
            out["coverage"].append(crop.to_image(cover[:, k]).transpose(2, 0, 1))
            out["scale"].append(crop.to_image(scale[:, k]))
            out["reference"].append(crop.to_image(level / scale[:, k]))
            out["mask"].append(crop.to_image(ok))
            root = bool((pid[ok, k, 0] == 0).all())
            out["wrap"].append(np.array(root))
            out["spb"].append(np.array(b.spb, np.int32))
            out["depth"].append(np.array(b.depth, np.int32))
    if not out["g"]:
        return None
    arrays = {k: np.stack(v) for k, v in out.items()}
    for k in ("g", "r", "target", "scale", "reference", "coverage"):
        arrays[k] = np.nan_to_num(arrays[k].astype(np.float32), nan=0.0, posinf=0.0)
    return CropExamples(**arrays)
