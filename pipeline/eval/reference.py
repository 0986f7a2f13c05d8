"""The reference image: Mitsuba's ``path`` at high spp, in rounds, cached (DESIGN.md section 8);
the irradiance reference the same way with the irradiance estimator.

The cache key is the scene file's bytes (and the files it names, by name and content), the
resolution, spp, max depth, variant and seed; the cached ``.npz`` holds the rounds, so the
reference's own error (``rmse_estimate``) and the unbiasedness tests come with it. A cache entry
is written atomically and only once it is complete: an interrupted reference render is redone.
"""

from __future__ import annotations

import hashlib
import io
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from pipeline.eval.budget import render_image
from pipeline.seeds import uint32_seed
from pipeline.storage.atomic import atomic_write_bytes


def scene_digest(scene_xml: Path, files: list[Path]) -> str:
    """The sha256 of a scene file's bytes and of the files it names (by name and content)."""
    h = hashlib.sha256()
    h.update(Path(scene_xml).read_bytes())
    for f in sorted(files, key=lambda p: p.name):
        # By content, not modification time: the importer copies a scene's files into each
        # run's folder, and the same scene evaluated into another folder is the same reference.
        content = hashlib.sha256()
        with open(f, "rb") as fh:
            for chunk in iter(lambda: fh.read(1 << 20), b""):
                content.update(chunk)
        h.update(f"{f.name}:{content.hexdigest()}".encode())
    return h.hexdigest()


def reference_key(digest: str, resolution: tuple[int, int], spp: int, max_depth: int,
                  variant: str, seed: int) -> str:
    """The cache key of a reference of the scene of ``digest`` (``scene_digest``)."""
    h = hashlib.sha256(digest.encode())
    h.update(json.dumps([list(resolution), spp, max_depth, variant, seed]).encode())
    return h.hexdigest()[:24]


def reference_rounds(mi: Any, scene: Any, spp: int, max_depth: int, seed: int,
                     cache: Path | None, key: str, rounds: int = 16,
                     on_round: Callable[[int], None] | None = None, integrator: Any = None
                     ) -> tuple[np.ndarray, int, bool]:
    """(rounds (K, H, W, 3) float32, spp per round, from_cache). ``spp`` is split into
    ``rounds`` rounds. ``integrator``: what renders it (None: ``path``; another image, e.g.
    irradiance, needs its own ``key``)."""
    path = Path(cache) / f"{key}.npz" if cache is not None else None
    if path is not None and path.is_file():
        with np.load(path) as z:
            return z["rounds"], int(z["spp_round"]), True
    if integrator is None:
        integrator = mi.load_dict({"type": "path", "max_depth": int(max_depth)})
    per = max(1, int(spp) // rounds)
    out = []
    for k in range(rounds):
        out.append(render_image(mi, scene, integrator, per, uint32_seed(seed, "reference", k)))
        if on_round is not None:
            on_round(k + 1)
    arr = np.stack(out)
    if path is not None:
        buf = io.BytesIO()
        np.savez_compressed(buf, rounds=arr, spp_round=per)
        atomic_write_bytes(path, buf.getvalue())
    return arr, per, False
