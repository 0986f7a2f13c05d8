"""The on-disk form of one groundtruth task (a crop of a variant) and how to read it.

    features.exr     24 G channels + albedo, emitted, valid_fraction, mask (float32, layer.C);
                     the gradient layers (normal_dx/dy, position_dx/dy, depth_grad) are per unit
                     of normalized image coordinate (per-pixel differences times the film width)
    field.zarr/      zarr v3 group (Blosc zstd):
      pixels         (V, 2) int32 (y, x) in the crop of the V valid pixels (masked ones: nothing)
      tile_of_pixel  (V,) int32;  tile_normals (T, 3) float32;  tile_valid (T,) bool
      vertex_position, vertex_normal   (V, 3) float32: where each field is taken
      gt             (V, G, G, 3): cell means, encoded (see ``encoding``), one chunk per pixel
      gt_scale       (V,) float32: the per-pixel scale of the encoding
      gt_stderr      (V, G, G): standard error of each cell's luminance mean (same encoding)
      gt_count       (G, G) uint16: samples per cell
      buffers/spb{S}_d{D}/  parents (T, K, 3) int32 (depth D - 1 blocks; -1 rows pad),
                            mean (V, K, 16, 3), var (V, K, 16), count (V, K, 16) uint16,
                            radiance_grad (H, W, 2) float32 (same unit as the G gradients);
                            attrs spb, depth
      attrs          store, gt_resolution, gt_samples_per_cell, crop, image, tile_size,
                     gradient_unit, gradient_scale (the film width the gradients were scaled by)
    meta.json        task, variant, base_scene, split (train / validation / test), crop, image,
                     rays traced, bytes, the GT's relative standard error of irradiance and per
                     block depth (``gt_rel_stderr_by_depth``, see ``field.gt_error_by_depth``)
    timing.json      seconds spent (the only file that differs between two runs of a task)

Buffers (``buffers``): for each tile's parents, the children's sample mean, sample variance
(averaged over RGB) and ``count``, the samples traced in the child, i.e. those above the pixel's
own surface. The mean divides by spb (directions below the surface are zero, as in the GT), so a
child entirely below has count 0 and mean 0, exactly. The variance (over all spb samples, the
zeros below the surface included) is 0 both where a block's samples agree and where spb = 1 (one
sample has no variance estimate): ``Buffer.spb`` tells them apart (spb = 1: unknown), and
``count`` tells a block known to be 0 (count 0: all below the surface) from one whose samples saw
nothing. Densities are nested: the spb-k buffer is the first k samples of
the largest one, so ``buffer(1, d)`` is the first sample of every ``buffer(16, d)`` block.
Parents chain: the depth-(d+1) buffer's parents are among the children of the depth-d buffer's
parents, drawn from the depth-d buffer's sample means (never from the GT).

Fields and buffers are traced with ``render.max_depth - 1`` (the camera segment counts as one), so
a guided camera path built on them has the manifest's depth.

``open_crop(folder)`` gives all of it back as numpy arrays::

    crop = open_crop(path)                  # a folder listed in groundtruth/index.json
    crop.split                              # "train", "validation" or "test"
    crop.features["normal"]                 # (H, W, 3)
    field = crop.gt(0)                      # (G, G, 3) float32 of the first valid pixel
    buf = crop.buffer(spb=4, depth=2)       # mean (V, K, 16, 3), var, count, parents
    tf = crop.tile_frame()                  # per valid pixel: tile normal, normal and position
                                            # in the tile frame
    crop.to_image(tf.normal)                # (H, W, 3) map, zeros at masked pixels

``split_crops(groundtruth_outputs, "train")`` lists the task folders of a split.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.errors import InputError
from pipeline.groundtruth.encoding import decode
from pipeline.manifest.schema import SPLITS
from pipeline.runner.stage import INDEX, StageOutputs
from pipeline.storage.exr import read_exr


@dataclass(frozen=True)
class Buffer:
    spb: int
    """Samples drawn per child block."""
    depth: int
    """Depth of the children (their parents are depth - 1)."""
    parents: np.ndarray
    """(T, K, 3) int32 parent ids (depth, iu, iv) per tile; rows of -1 pad."""
    mean: np.ndarray
    """(V, K, 16, 3) float32 child sample means (0 for padding parents)."""
    var: np.ndarray
    """(V, K, 16) float32 sample variance averaged over RGB (0 where spb = 1: no estimate)."""
    radiance_grad: np.ndarray
    """(H, W, 2) float32 x/y image gradients of the mean radiance over all blocks."""
    count: np.ndarray | None = None
    """(V, K, 16) uint16 samples traced per child (above the pixel's surface; 0 for a child
    entirely below it and for padding parents); None for crops written before it was stored."""


@dataclass(frozen=True)
class TileFrame:
    """Where each valid pixel sits in its tile's frame (the frame its field and blocks use)."""

    tile_normal: np.ndarray
    """(V, 3) float32 world-space normal of the pixel's tile (the frame's z axis)."""
    normal: np.ndarray
    """(V, 3) float32 the pixel's shading normal in the tile frame (s, t, n); z = cos of its
    angle to the tile normal."""
    position: np.ndarray
    """(V, 3) float32 the pixel's vertex relative to the tile's origin, in the tile frame, in
    world units."""
    origin: np.ndarray
    """(T, 3) float32 each tile's origin: the mean vertex position of its valid pixels (0 for a
    tile without any)."""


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
    def split(self) -> str:
        """The task's split: "train", "validation" or "test" (train for older crops)."""
        return str(self.meta.get("split", "train"))

    @cached_property
    def pixels(self) -> np.ndarray:
        """(V, 2) int32 (y, x) of the valid pixels (read once: the crop is read-only)."""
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

    @property
    def has_gt2(self) -> bool:
        """The crop has a second GT of an independent seed (``groundtruth.second_gt``)."""
        return "gt2" in self.group

    def gt2(self, index: int | slice | np.ndarray) -> np.ndarray:
        """The second GT field(s), like ``gt`` (KeyError where the crop has none)."""
        scale = np.asarray(self.group["gt2_scale"][index])
        return decode(np.asarray(self.group["gt2"][index]), scale, self.mode)

    @property
    def gt_samples_per_cell(self) -> int:
        return int(self.group.attrs["gt_samples_per_cell"])

    def buffer(self, spb: int, depth: int) -> Buffer:
        g = self.group["buffers"][f"spb{spb}_d{depth}"]
        count = np.asarray(g["count"][:]) if "count" in g else None
        return Buffer(spb, depth, np.asarray(g["parents"][:]), np.asarray(g["mean"][:]),
                      np.asarray(g["var"][:]), np.asarray(g["radiance_grad"][:]), count)

    def tile_frame(self) -> TileFrame:
        """Each valid pixel's tile normal, and its normal and position in the tile frame
        (``mitsuba.Frame3f`` of the tile normal, as the fields use), from the stored tile normals
        and vertices."""
        from pipeline.directions.frames import to_local

        tile = np.asarray(self.group["tile_of_pixel"][:])
        tn = np.asarray(self.group["tile_normals"][:]).astype(np.float64)
        pos = np.asarray(self.group["vertex_position"][:]).astype(np.float64)
        nrm = np.asarray(self.group["vertex_normal"][:]).astype(np.float64)
        n_tiles = len(tn)
        counts = np.bincount(tile, minlength=n_tiles)
        origin = np.stack([np.bincount(tile, weights=pos[:, c], minlength=n_tiles)
                           for c in range(3)], -1) / np.maximum(counts, 1)[:, None]
        frame = tn[tile]
        return TileFrame(frame.astype(np.float32), to_local(nrm, frame).astype(np.float32),
                         to_local(pos - origin[tile], frame).astype(np.float32),
                         origin.astype(np.float32))

    def tile_geometry(self, ref_depth: float) -> np.ndarray:
        """(6, H, W) each pixel's shading normal and position in its tile's frame (position over
        ``ref_depth``, the crop's mean depth), 0 outside the valid pixels: the extended
        inputs' geometry, read by training and by the adaptive sampler alike."""
        tf = self.tile_frame()
        a = np.concatenate([tf.normal, tf.position / ref_depth], -1)
        return np.nan_to_num(self.to_image(a.astype(np.float32)).transpose(2, 0, 1))

    def to_image(self, values: np.ndarray, fill: float = 0.0) -> np.ndarray:
        """Per-valid-pixel ``values`` (V, ...) scattered into the crop: (H, W, ...)."""
        h, w = self.features["mask"].shape
        out = np.full((h, w) + values.shape[1:], fill, values.dtype)
        pix = self.pixels
        out[pix[:, 0], pix[:, 1]] = values
        return out

    def buffers(self) -> list[tuple[int, int]]:
        """The (spb, depth) pairs stored."""
        out = []
        for name in self.group["buffers"].group_keys():
            spb, depth = name[3:].split("_d")
            out.append((int(spb), int(depth)))
        return sorted(out)


def open_crop(folder: str | Path) -> Crop:
    return Crop(folder)


def _index_tasks(outputs: str | Path | StageOutputs) -> dict[str, Path]:
    if isinstance(outputs, StageOutputs):
        return dict(outputs.tasks)
    p = Path(outputs)
    if p.is_dir() and not (p / INDEX).is_file() and (p / "groundtruth" / INDEX).is_file():
        p = p / "groundtruth"  # a run folder
    index = p if p.name == INDEX else p / INDEX
    try:
        doc = json.loads(index.read_text())
    except FileNotFoundError:
        raise InputError(f"{index}: no groundtruth index (run the groundtruth stage)") from None
    return {tid: index.parent / folder for tid, folder in doc["tasks"].items()}


def crop_splits(outputs: str | Path | StageOutputs) -> dict[str, str]:
    """Task id -> split of every crop of a groundtruth index (``outputs``: the stage's
    ``StageOutputs``, its folder, its ``index.json``, or the run folder above it)."""
    return {tid: str(json.loads((f / "meta.json").read_text()).get("split", "train"))
            for tid, f in sorted(_index_tasks(outputs).items())}


def split_crops(outputs: str | Path | StageOutputs, split: str) -> list[Path]:
    """The task folders of the crops of ``split`` ("train", "validation" or "test"), in task id
    order (``outputs`` as ``crop_splits`` takes it)."""
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r} (expected one of {', '.join(SPLITS)})")
    tasks = _index_tasks(outputs)
    return [tasks[tid] for tid, sp in crop_splits(outputs).items() if sp == split]
