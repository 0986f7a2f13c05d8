"""The prepared example files of the R-network's training: one ``.npz`` per groundtruth crop.

``examples.crop_examples`` turns a crop into its examples; this module stores them (half
precision where that is exact enough, atomically) and finds them again. The train_r stage names
its cache of prepared files by the code of this module and of ``examples`` only, so a change to
the training loop or the loss reuses the 5 GB of prepared crops.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from pipeline.storage import atomic_write_bytes
from pipeline.train_r.examples import crop_examples

HALF = ("g", "r", "target", "coverage")


def storable(name: str, a: np.ndarray) -> np.ndarray:
    """``a`` as stored in a prepared file: half precision for the inputs (log-encoded) and
    the targets (half the disk and the cache), unless a value would overflow it (a GT block
    above 65504 times its tile's scale: a light the samples missed), then float32."""
    if name not in HALF:
        return a
    with np.errstate(over="ignore"):
        half = a.astype(np.float16)
    return half if np.isfinite(half).all() or not np.isfinite(a).all() else a


def prepare(crops: list[Path], folder: Path) -> list[Path]:
    """Prepared example files of ``crops`` in ``folder`` (made where missing; atomic). A crop
    with no example (no valid pixel: sky, or an emitter seen directly) is left out, and a marker
    file remembers that so a rerun does not prepare it again."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    for c in crops:
        path = folder / f"{Path(c).name}.npz"
        empty = folder / f"{Path(c).name}.empty"
        if not path.is_file() and not empty.is_file():
            ex = crop_examples(c)
            if ex is None:
                atomic_write_bytes(empty, b"")
                continue
            buf = io.BytesIO()
            np.savez(buf, **{k: storable(k, getattr(ex, k)) for k in ex.__dataclass_fields__})
            atomic_write_bytes(path, buf.getvalue())
        if path.is_file():
            out.append(path)
    return out
