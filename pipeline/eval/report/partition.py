"""The partition ``ours`` chose at the report's pixel, over its and the oracle's guides.

One panel per guide on that partition (``ours`` and ``oracle``, where the report has their
density at the pixel), each the density over the pixel's square on a log scale, with the leaves
of the pixel's tile hierarchy (Algorithm 2's partition) outlined in white.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from pipeline.storage.atomic import atomic_write_bytes

PANELS = ("ours", "oracle")


def leaf_boxes(leaf_map: np.ndarray) -> np.ndarray:
    """(L, 4) each leaf's (u0, u1, v0, v1) on the unit square, from the (m, m) leaf map."""
    m = leaf_map.shape[0]
    iu, iv = np.indices(leaf_map.shape)
    ids = leaf_map.ravel()
    n = int(ids.max()) + 1
    u0 = np.full(n, m)
    v0 = np.full(n, m)
    u1 = np.zeros(n, np.int64)
    v1 = np.zeros(n, np.int64)
    np.minimum.at(u0, ids, iu.ravel())
    np.minimum.at(v0, ids, iv.ravel())
    np.maximum.at(u1, ids, iu.ravel() + 1)
    np.maximum.at(v1, ids, iv.ravel() + 1)
    return np.stack([u0, u1, v0, v1], -1) / m


def write_partition(path: str | Path, field: Any, pixel: tuple[int, int],
                    size: tuple[int, int], squares: Mapping[str, np.ndarray]) -> Path | None:
    """Write the figure (PNG, atomically); None if the pixel has no tile or no panel."""
    x, y = pixel
    width, _ = size
    t = int(field.tile_of_pixel[y * width + x])
    names = [n for n in PANELS if n in squares]
    if t < 0 or not names:
        return None
    from matplotlib.collections import LineCollection

    lmap = field.leaf_maps[t]
    b = leaf_boxes(lmap)
    u0, u1, v0, v1 = b.T
    # Each leaf's outline as four segments in (v, u) = (x, y) image coordinates.
    segs = np.concatenate([np.stack([np.stack([v0, u0], -1), np.stack([v1, u0], -1)], 1),
                           np.stack([np.stack([v1, u0], -1), np.stack([v1, u1], -1)], 1),
                           np.stack([np.stack([v1, u1], -1), np.stack([v0, u1], -1)], 1),
                           np.stack([np.stack([v0, u1], -1), np.stack([v0, u0], -1)], 1)])
    fig = Figure(figsize=(3.2 * len(names), 3.4))
    FigureCanvasAgg(fig)
    top = max(float(squares[n].max(initial=0.0)) for n in names)
    for i, name in enumerate(names):
        ax = fig.add_subplot(1, len(names), i + 1)
        sq = np.log10(np.maximum(squares[name], top * 1e-4) if top > 0 else squares[name] + 1)
        ax.imshow(sq, cmap="viridis", extent=(0, 1, 1, 0), interpolation="nearest")
        ax.add_collection(LineCollection(segs, colors="white", linewidths=0.4, alpha=0.8))
        ax.set_title(f"{name}: {int(lmap.max()) + 1} leaves", fontsize=9)
        ax.set_xlabel("v")
        ax.set_ylabel("u")
    fig.suptitle(f"pixel ({x}, {y}), tile {t}: density over the square (log)", fontsize=9)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    path = Path(path)
    atomic_write_bytes(path, buf.getvalue())
    return path
