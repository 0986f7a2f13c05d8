"""Ordinary images (PNG previews, textures) written atomically with OpenImageIO."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from pipeline.storage.atomic import tmp_sibling


def write_image(path: str | Path, pixels: np.ndarray) -> None:
    """Write (H, W, C) pixels: uint8 as 8-bit, float as 32-bit float (for EXR/HDR formats)."""
    import OpenImageIO as oiio

    path = Path(path)
    pixels = np.ascontiguousarray(pixels)
    fmt = oiio.UINT8 if pixels.dtype == np.uint8 else oiio.FLOAT
    if fmt == oiio.FLOAT:
        pixels = pixels.astype(np.float32)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = tmp_sibling(path).with_suffix(path.suffix)
    out = oiio.ImageOutput.create(str(tmp))
    spec = oiio.ImageSpec(pixels.shape[1], pixels.shape[0], pixels.shape[2], fmt)
    # OpenImageIO stamps EXRs with the wall-clock time (capDate) unless DateTime is set; an empty
    # one leaves it out, so the same inputs give byte-identical files (scenegen determinism).
    spec.attribute("DateTime", "")
    if out is None or not out.open(str(tmp), spec):
        raise OSError(f"{path}: cannot write image: {oiio.geterror()}")
    try:
        if not out.write_image(pixels):
            raise OSError(f"{path}: cannot write image: {out.geterror()}")
    finally:
        out.close()
    os.replace(tmp, path)
