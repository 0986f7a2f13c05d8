"""EXR images and feature maps with ``layer.C`` channel names (OpenEXR 3.x Python bindings).

Pitfalls handled here (DESIGN.md section 10): strided numpy views are written wrong silently, so
every array is made contiguous; half floats overflow above 65504, so float32 is the default and a
half-float channel is refused when a value would overflow. Writes are atomic.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import OpenEXR

from pipeline.storage.atomic import tmp_sibling

HALF_MAX = 65504.0
_COLOR_NAMES = ("R", "G", "B", "A")


def _channels_of(name: str, arr: np.ndarray) -> dict[str, np.ndarray]:
    """Split an (H, W) or (H, W, C) array into EXR channels named ``name.C``."""
    if arr.ndim == 2:
        return {name if "." in name else f"{name}.Y": arr}
    if arr.ndim != 3:
        raise ValueError(f"EXR layer {name!r}: expected (H, W) or (H, W, C), got {arr.shape}")
    c = arr.shape[2]
    names = _COLOR_NAMES[:c] if c <= 4 else tuple(str(i) for i in range(c))
    return {f"{name}.{n}": arr[:, :, i] for i, n in enumerate(names)}


def write_exr(path: str | Path, layers: Mapping[str, np.ndarray], *, half: bool = False) -> None:
    """Write named layers to one EXR file atomically.

    ``layers`` maps a layer name to an (H, W) or (H, W, C) array (C <= 4 gives R, G, B, A; more
    gives 0, 1, ...). Values are stored as float32 unless ``half`` is set; non-finite values are
    refused, since a NaN in a dataset is a bug to report, not a value to keep.
    """
    path = Path(path)
    channels: dict[str, np.ndarray] = {}
    shape = None
    for name, arr in layers.items():
        arr = np.asarray(arr)
        for cname, ch in _channels_of(name, arr).items():
            if shape is None:
                shape = ch.shape
            elif ch.shape != shape:
                raise ValueError(f"{path}: channel {cname} has shape {ch.shape}, expected {shape}")
            if not np.all(np.isfinite(ch)):
                raise ValueError(f"{path}: channel {cname} has non-finite values")
            if half and np.abs(ch).max(initial=0.0) > HALF_MAX:
                raise ValueError(f"{path}: channel {cname} overflows half float (> {HALF_MAX})")
            channels[cname] = np.ascontiguousarray(ch, dtype=np.float16 if half else np.float32)
    if not channels:
        raise ValueError(f"{path}: no layers to write")
    header = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage}
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_sibling(path).with_suffix(".exr")
    try:
        OpenEXR.File(header, channels).write(str(tmp))
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def read_exr(path: str | Path) -> dict[str, np.ndarray]:
    """Read every channel of an EXR file: ``{"layer.C": (H, W) array}``."""
    f = OpenEXR.File(str(path), separate_channels=True)
    return {name: np.array(ch.pixels) for name, ch in f.channels().items()}


def read_layer(path: str | Path, layer: str) -> np.ndarray:
    """Read one layer as (H, W, C) in channel order R, G, B, A (or 0, 1, ...), or (H, W) for Y."""
    chans = read_exr(path)
    if f"{layer}.Y" in chans:
        return chans[f"{layer}.Y"]
    names = [n for n in _COLOR_NAMES if f"{layer}.{n}" in chans]
    if not names:
        idx = sorted(int(k.split(".")[-1]) for k in chans if k.startswith(f"{layer}."))
        names = [str(i) for i in idx]
    if not names:
        raise KeyError(f"{path}: no layer {layer!r}")
    return np.stack([chans[f"{layer}.{n}"] for n in names], axis=-1)
