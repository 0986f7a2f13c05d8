"""Contact sheets: one PNG with a labelled tile per scene, to look at a dataset at a glance."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np


def contact_sheet(tiles: list[tuple[str, np.ndarray]], path: str | Path, title: str,
                  columns: int | None = None, tile_inches: float = 1.6) -> None:
    """``tiles``: (label, 8-bit RGB image); written atomically as PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from pipeline.storage.atomic import tmp_sibling

    n = max(1, len(tiles))
    cols = columns or min(n, max(1, math.ceil(math.sqrt(n * 1.6))))
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(cols * tile_inches, rows * tile_inches + 0.5),
                             squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for ax, (label, img) in zip(axes.ravel(), tiles, strict=False):
        ax.imshow(img, interpolation="nearest")
        ax.set_title(label, fontsize=6, pad=2)
    fig.suptitle(title, fontsize=9)
    fig.tight_layout(rect=(0, 0, 1, 0.97))
    path = Path(path)
    tmp = tmp_sibling(path).with_suffix(".png")
    # Fixed metadata so the same tiles give the same bytes.
    fig.savefig(tmp, dpi=110, metadata={"Software": None})
    plt.close(fig)
    tmp.replace(path)
