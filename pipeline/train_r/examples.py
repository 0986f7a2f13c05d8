"""Training examples of the R-network from one groundtruth crop (paper sections 4.1 and 6.1).

An example is one (sample buffer, parent slot) of a crop: for every pixel, the 26 geometric
channels G, the 16 children's radiance features R^j of the parent its tile holds in that slot,
and the GT means of those children (the target), all as image-space maps over the crop.

Normalization (DESIGN.md section 4): radiance is divided by a per-tile scale ``s``, the mean
luminance of the tile's sample means in that parent (from the inputs only, never from the GT, so
that the scale is known at render time), floored at ``SCALE_FLOOR`` times the crop's brightest
sample mean (and at ``SCALE_MIN``, far below any radiance a float32 render holds, so that the
normalized inputs of a scene do not depend on its overall brightness). The network sees
``log1p(R / s)`` and ``log1p(var / s^2)``; its output is the children's values divided by
``s``, linear, and the loss compares it with ``GT / s`` (``loss``). Geometry is made scale-free
per crop: positions relative to the crop's mean position and, like depths and their gradients,
divided by the crop's mean depth.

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

G_CHANNELS = 26
"""The paper's geometric channels: 24 from the G-buffer, the 2 radiance gradients."""
R_CHANNELS = 4
"""Per child: mean RGB of its samples and their variance."""
SCALE_MIN = 1e-30
SCALE_FLOOR = 1e-6
_POSITION = ("position",)
_DEPTH_LIKE = ("position_var", "position_dx", "position_dy", "depth", "depth_grad")


@dataclass(frozen=True)
class CropExamples:
    """Every example of one crop, stacked over N = buffers x parent slots."""

    g: np.ndarray
    """(N, 26, H, W) float32 normalized geometric channels (the radiance gradients differ by
    buffer, so G is per example)."""
    r: np.ndarray
    """(N, 16, 4, H, W) float32 normalized radiance features (0 where the pixel has no parent)."""
    target: np.ndarray
    """(N, 16, 3, H, W) float32 GT child means divided by the scale."""
    scale: np.ndarray
    """(N, H, W) float32 the per-tile scale of each pixel."""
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
    def load(cls, path: Path) -> CropExamples:
        with np.load(path) as f:
            return cls(**{k: (f[k].astype(np.float32) if f[k].dtype == np.float16 else f[k])
                          for k in cls.__dataclass_fields__})


def geometry(features: dict[str, np.ndarray]) -> np.ndarray:
    """(24, H, W) scale-free G-buffer channels of a crop (the order of ``G_LAYERS``)."""
    mask = features["mask"] > 0
    depth = features["depth"]
    ref_depth = float(depth[mask].mean()) if mask.any() else 1.0
    ref_depth = ref_depth if np.isfinite(ref_depth) and ref_depth > 0 else 1.0
    centre = features["position"][mask].mean(0) if mask.any() else np.zeros(3)
    chans = []
    for name in G_LAYERS:
        a = np.asarray(features[name], np.float64)
        a = a[..., None] if a.ndim == 2 else a
        if name in _POSITION:
            a = (a - centre) / ref_depth
        elif name in _DEPTH_LIKE:
            a = a / (ref_depth ** 2 if name.endswith("_var") else ref_depth)
        chans.append(np.where(mask[..., None], a, 0.0))
    out = np.concatenate(chans, -1).transpose(2, 0, 1)
    return np.nan_to_num(out, nan=0.0, posinf=0.0, neginf=0.0).astype(np.float32)


def crop_examples(folder: str | Path) -> CropExamples | None:
    """Every (buffer, parent slot) example of the groundtruth crop in ``folder``; None when it
    has none (no valid pixel)."""
    crop = open_crop(folder)
    if len(crop.pixels) == 0:
        return None
    feats = crop.features
    pix = crop.pixels
    tile = np.asarray(crop.group["tile_of_pixel"][:])
    geo = geometry(feats)
    field = crop.gt(slice(None))  # (V, G, G, 3), decoded once
    pyramid: dict[int, np.ndarray] = {}
    lum = LUMINANCE.astype(np.float64)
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
        _, cu, cv = B.children(np.maximum(pid[..., 0], 0), np.maximum(pid[..., 1], 0),
                               np.maximum(pid[..., 2], 0))  # (V, K, 16)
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
        scale = np.maximum(tile_scale[tile], max(SCALE_FLOOR * brightest, SCALE_MIN))  # (V, K)
        s = scale[..., None, None]
        r = np.concatenate([np.log1p(np.maximum(mean, 0) / s),
                            np.log1p(np.maximum(b.var.astype(np.float64), 0)[..., None]
                                     / s ** 2)], -1)  # (V, K, 16, 4)
        grad = b.radiance_grad.transpose(2, 0, 1)  # (2, H, W)
        for k in range(pid.shape[1]):
            ok = has[:, k]
            if not ok.any():
                continue
            out["g"].append(np.concatenate([geo, _grad_channels(crop, grad, scale[:, k])], 0))
            out["r"].append(crop.to_image(r[:, k]).transpose(2, 3, 0, 1))
            out["target"].append(crop.to_image(target[:, k] / s[:, k])
                                 .transpose(2, 3, 0, 1))
            out["scale"].append(crop.to_image(scale[:, k]))
            out["mask"].append(crop.to_image(ok))
            root = bool((pid[ok, k, 0] == 0).all())
            out["wrap"].append(np.array(root))
            out["spb"].append(np.array(b.spb, np.int32))
            out["depth"].append(np.array(b.depth, np.int32))
    if not out["g"]:
        return None
    arrays = {k: np.stack(v) for k, v in out.items()}
    for k in ("g", "r", "target", "scale"):
        arrays[k] = np.nan_to_num(arrays[k].astype(np.float32), nan=0.0, posinf=0.0)
    return CropExamples(**arrays)


def _grad_channels(crop: Crop, grad: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The buffer's radiance gradients, in units of the pixel's scale (2, H, W)."""
    s = crop.to_image(scale.astype(np.float64))
    g = np.where(s > 0, grad / np.where(s > 0, s, 1.0), 0.0)
    return np.sign(g) * np.log1p(np.abs(g))
