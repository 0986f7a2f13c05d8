"""Pilot (not a stage): how common dark pixels inside lit crops are, per split and on living-room.

A pixel counts as dark when its GT level is below a tenth of its crop's median level. Prints,
for the cpu run's train, validation and test splits and the living-room crops that ``bench
reconstruct`` made, the share of dark pixels and the share of crops with more than 1 % of them.

    PYTHONPATH=. python tools/pilots/dark_pixels.py --runs runs \\
        --checkpoint runs/cpu/train_r/image-direction.<hash>
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from tools.pilots._common import living_room_sets, split_files


def dark_shares(files: list[Path]) -> tuple[float, float]:
    """(share of dark pixels, share of crops with more than 1 % dark pixels)."""
    n = dark = 0
    crops = []
    for f in files:
        with np.load(f) as z:
            ref, m = z["reference"][0].astype(np.float64), z["mask"][0]
        if m.sum() < 10:
            continue
        d = (ref < 0.1 * np.median(ref[m])) & m
        n, dark = n + m.sum(), dark + d.sum()
        crops.append(d.sum() / m.sum())
    return dark / max(n, 1), float(np.mean(np.array(crops) > 0.01)) if crops else 0.0


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument("--checkpoint", type=Path, required=True)
    a = p.parse_args()
    sets = {s: split_files(a.runs, a.checkpoint, s) for s in ("train", "validation", "test")}
    for name, files in {**sets, **living_room_sets(a.runs)}.items():
        px, cr = dark_shares(files)
        print(f"{name}: {len(files)} crops, dark pixels {px:.2%}, crops with >1 % dark {cr:.1%}")


if __name__ == "__main__":
    main()
