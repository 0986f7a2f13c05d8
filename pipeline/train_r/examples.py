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
from pipeline.groundtruth import G_LAYERS, block_means, open_crop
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
           "select_inputs"]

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
    tiles: np.ndarray
    """(N, H, W) int16 each masked pixel's tile, -1 elsewhere: the conserving output mixes
    only pixels of one tile (they share the parent and the scale)."""
    wrap: np.ndarray
    """(N,) bool: the parent is the root (the children's azimuth wraps around)."""
    spb: np.ndarray
    """(N,) int32 samples per block of the example's buffer."""
    depth: np.ndarray
    """(N,) int32 depth of the children."""
    target_var: np.ndarray
    """(N, 16, H, W) float32 the variance of each GT child's luminance over the scale squared
    (from the cells' standard errors; 0 where the GT has one sample a cell): what the scores
    subtract (``evaluate``)."""
    reference_var: np.ndarray
    """(N, H, W) float32 the variance of ``reference``, likewise."""
    target2: np.ndarray
    """(N, 16, 3, H, W) float32 the children's means in the crop's second GT (independent seed,
    ``groundtruth.second_gt``), over the scale; shape (0,) where the crop has none."""
    reference2: np.ndarray
    """(N, H, W) float32 ``reference`` of the second GT; shape (0,) where there is none."""

    def save(self, path: Path) -> None:
        np.savez(path, **{k: getattr(self, k) for k in self.__dataclass_fields__})

    @classmethod
    def load(cls, path: Path, half: bool = False) -> CropExamples:
        """The examples saved at ``path``; arrays stored in half precision stay so with
        ``half`` (half the memory of a training cache), else become float32."""
        with np.load(path) as f:
            return cls(**{k: (f[k].astype(np.float32) if f[k].dtype == np.float16 and not half
                              else f[k]) for k in cls.__dataclass_fields__})


def block_variance(cell_var: np.ndarray, depth: int) -> np.ndarray:
    """The variance of each depth-``depth`` block's GT mean from its cells' (P, G, G): the mean
    of n independent cells has variance ``mean(var) / n``; a block finer than a cell takes its
    cell's (the cell's value is its estimate)."""
    g = cell_var.shape[1]
    n = 4 ** int(depth)
    if n <= g:
        f = g // n
        return cell_var.reshape(cell_var.shape[0], n, f, n, f).mean(axis=(2, 4)) / (f * f)
    r = n // g
    return np.repeat(np.repeat(cell_var, r, axis=1), r, axis=2)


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
    extra = crop.tile_geometry(reference_depth(feats))
    field = crop.gt(slice(None))  # (V, G, G, 3), decoded once
    field2 = crop.gt2(slice(None)) if crop.has_gt2 else None
    err = crop.gt_stderr(slice(None))
    cell_var = (np.zeros(field.shape[:3]) if err is None
                else err.astype(np.float64) ** 2)  # (V, G, G) luminance
    pyramid: dict[int, np.ndarray] = {}
    pyramid2: dict[int, np.ndarray] = {}
    var_pyramid: dict[int, np.ndarray] = {}
    lum = LUMINANCE.astype(np.float64)
    level = field.astype(np.float64).mean((1, 2)) @ lum  # (V,) cells have equal measure
    level_var = cell_var.mean((1, 2)) / (cell_var.shape[1] * cell_var.shape[2])
    level2 = None if field2 is None else field2.astype(np.float64).mean((1, 2)) @ lum
    out: dict[str, list[np.ndarray]] = {k: [] for k in CropExamples.__dataclass_fields__}
    brightest = 0.0
    bufs = [crop.buffer(spb, d) for spb, d in crop.buffers()]
    for b in bufs:
        brightest = max(brightest, float(np.max(b.mean.astype(np.float64) @ lum, initial=0.0)))
    for b in bufs:
        if b.depth not in pyramid:
            pyramid[b.depth] = block_means(field, b.depth)  # (V, 4^d, 4^d, 3)
            var_pyramid[b.depth] = block_variance(cell_var, b.depth)
            if field2 is not None:
                pyramid2[b.depth] = block_means(field2, b.depth)
        grid = pyramid[b.depth]
        pid = b.parents[tile]  # (V, K, 3) each pixel's tile's parents
        has = pid[..., 0] >= 0
        cd, cu, cv = B.children(np.maximum(pid[..., 0], 0), np.maximum(pid[..., 1], 0),
                                np.maximum(pid[..., 2], 0))  # (V, K, 16)
        cover = covered_fraction(normal[:, None], cd, cu, cv)  # (V, K, 16)
        v_idx = np.arange(len(pix))[:, None, None]
        target = grid[v_idx, cu, cv]  # (V, K, 16, 3)
        target_var = var_pyramid[b.depth][v_idx, cu, cv]  # (V, K, 16)
        target2 = None if field2 is None else pyramid2[b.depth][v_idx, cu, cv]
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
            out["target_var"].append(crop.to_image(target_var[:, k] / s[:, k, :, 0] ** 2)
                                     .transpose(2, 0, 1))
            out["reference_var"].append(crop.to_image(level_var / scale[:, k] ** 2))
            if target2 is not None:
                out["target2"].append(crop.to_image(target2[:, k] / s[:, k])
                                      .transpose(2, 3, 0, 1))
                out["reference2"].append(crop.to_image(level2 / scale[:, k]))
            out["mask"].append(crop.to_image(ok))
            out["tiles"].append(crop.to_image(np.where(ok, tile, -1).astype(np.int16), fill=-1))
            root = bool((pid[ok, k, 0] == 0).all())
            out["wrap"].append(np.array(root))
            out["spb"].append(np.array(b.spb, np.int32))
            out["depth"].append(np.array(b.depth, np.int32))
    if not out["g"]:
        return None
    arrays = {k: np.stack(v) if v else np.zeros(0, np.float32) for k, v in out.items()}
    for k in ("g", "r", "target", "scale", "reference", "coverage", "target_var",
              "reference_var", "target2", "reference2"):
        arrays[k] = np.nan_to_num(arrays[k].astype(np.float32), nan=0.0, posinf=0.0)
    return CropExamples(**arrays)
