"""The on-disk form of one groundtruth task (a crop of a variant) and how to read it.

    features.exr     24 G channels + albedo, emitted, valid_fraction, mask (float32, layer.C)
    field.zarr/      zarr v3 group (Blosc zstd):
      pixels         (V, 2) int32 (y, x) in the crop of the V valid pixels (masked ones: nothing)
      tile_of_pixel  (V,) int32;  tile_normals (T, 3) float32;  tile_valid (T,) bool
      vertex_position, vertex_normal   (V, 3) float32: where each field is taken
      gt             (V, G, G, 3): cell means, encoded (see ``encoding``), one chunk per pixel
      gt_scale       (V,) float32: the per-pixel scale of the encoding
      gt_stderr      (V, G, G): standard error of each cell's luminance mean (same encoding)
      gt_count       (G, G) uint16: samples per cell
      buffers/spb{S}_d{D}/  parents (T, K, 3) int32, mean (V, K, 16, 3), var (V, K, 16),
                            radiance_grad (H, W, 2) float32; attrs spb, depth
    meta.json        crop, rays traced, GT error summary
    timing.json      seconds spent (the only file that differs between two runs of a task)

Fields and buffers are traced with ``render.max_depth - 1`` (the camera segment counts as one), so
a guided camera path built on them has the manifest's depth.

``open_crop(folder)`` gives all of it back as numpy arrays::

    crop = open_crop(path)                  # a folder listed in groundtruth/index.json
    crop.features["normal"]                 # (H, W, 3)
    field = crop.gt(0)                      # (G, G, 3) float32 of the first valid pixel
    buf = crop.buffer(spb=4, depth=2)       # mean (V, K, 16, 3), var, parents
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.groundtruth.encoding import decode
from pipeline.storage.exr import read_exr


@dataclass(frozen=True)
class Buffer:
    spb: int
    depth: int
    parents: np.ndarray
    mean: np.ndarray
    var: np.ndarray
    radiance_grad: np.ndarray


class Crop:
    """Read access to one groundtruth task folder."""

    def __init__(self, folder: str | Path) -> None:
        import zarr

        self.folder = Path(folder)
        self.meta: dict[str, Any] = json.loads((self.folder / "meta.json").read_text())
        self.group = zarr.open_group(str(self.folder / "field.zarr"), mode="r")
        self.mode: str = self.group.attrs["store"]

    @cached_property
    def features(self) -> dict[str, np.ndarray]:
        """Layer name -> (H, W) or (H, W, C) float32."""
        chans = read_exr(self.folder / "features.exr")
        layers: dict[str, list[tuple[str, np.ndarray]]] = {}
        for name, arr in chans.items():
            layer, _, c = name.rpartition(".")
            layers.setdefault(layer, []).append((c, arr))
        order = "XYZRGBA"
        out = {}
        for layer, cs in layers.items():
            cs.sort(key=lambda t: order.index(t[0]) if t[0] in order else 99)
            out[layer] = cs[0][1] if len(cs) == 1 else np.stack([a for _, a in cs], -1)
        return out

    @property
    def pixels(self) -> np.ndarray:
        return np.asarray(self.group["pixels"][:])

    @property
    def resolution(self) -> int:
        return int(self.group.attrs["gt_resolution"])

    def gt(self, index: int | slice | np.ndarray) -> np.ndarray:
        """Decoded GT field(s) of valid pixel(s) ``index``: (..., G, G, 3) float32."""
        scale = np.asarray(self.group["gt_scale"][index])
        return decode(np.asarray(self.group["gt"][index]), scale, self.mode)

    def gt_stderr(self, index: int | slice | np.ndarray) -> np.ndarray | None:
        if "gt_stderr" not in self.group:
            return None
        scale = np.asarray(self.group["gt_scale"][index])
        return decode(np.asarray(self.group["gt_stderr"][index]), scale, self.mode)

    def buffer(self, spb: int, depth: int) -> Buffer:
        g = self.group["buffers"][f"spb{spb}_d{depth}"]
        return Buffer(spb, depth, np.asarray(g["parents"][:]), np.asarray(g["mean"][:]),
                      np.asarray(g["var"][:]), np.asarray(g["radiance_grad"][:]))

    def buffers(self) -> list[tuple[int, int]]:
        """The (spb, depth) pairs stored."""
        out = []
        for name in self.group["buffers"].group_keys():
            spb, depth = name[3:].split("_d")
            out.append((int(spb), int(depth)))
        return sorted(out)


def open_crop(folder: str | Path) -> Crop:
    return Crop(folder)
