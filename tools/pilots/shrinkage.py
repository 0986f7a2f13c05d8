"""Pilot: shrink a trained network's values toward the pixels' own sample means, per ``n0``.

``(n0 x + n m) / (n0 + n)`` per child (``networks.shrink``, which the train_r stage now applies
with ``n0`` chosen on the validation split), with ``x`` the network's value, ``m`` the sample
mean and ``n`` its count: the network as a prior worth ``n0`` samples. Prints the worst network/raw
ratio over spb (``bench reconstruct``'s) for each ``n0`` on the validation and test splits of
the cpu run and on the living-room crops that ``bench reconstruct`` made.

    PYTHONPATH=. python tools/pilots/shrinkage.py --runs runs \\
        --checkpoint runs/cpu/train_r/image-direction.<hash>
"""

from __future__ import annotations

import argparse
from pathlib import Path

import torch

from pipeline.networks import load_weights, shrink
from pipeline.networks.inputs import Normalization
from pipeline.train_r.evaluate import counts, predict, raw_means
from tools.pilots._common import living_room_sets, print_ratios, split_files

PRIORS = (None, 1, 2, 4, 8, 16, 32)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument("--checkpoint", type=Path, required=True)
    a = p.parse_args()
    torch.set_num_threads(1)
    net, meta = load_weights(a.checkpoint / "weights.safetensors")
    norm = Normalization.from_json(meta["normalization"])
    sets = {"validation": split_files(a.runs, a.checkpoint, "validation"),
            "test": split_files(a.runs, a.checkpoint, "test"), **living_room_sets(a.runs)}

    def shrunk(ex):
        x = predict(net, norm, ex, "cpu", meta["inputs"])[0]
        n, raw = counts(ex), raw_means(ex)
        return {f"n0 {n0}": shrink(x, raw, n, n0) for n0 in PRIORS}

    print_ratios(sets, shrunk)


if __name__ == "__main__":
    main()
