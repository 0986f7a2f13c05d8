"""Pilot: a learned, input-dependent blend of a trained network's values with the samples.

The train_r stage now trains this head itself (``blend_steps``; ``networks.blend``,
``train_r.refine``); the pilot trains one on any checkpoint, for trying settings without a task.

The network is frozen. A small per-child head (a 1 x 1 MLP) sees, per child, ``log1p`` of its
sample count, the encoded sample variance, and the luminances of the network's value and of the
sample mean (log1p, and their difference), and gives a weight ``w`` in (0, 1) (0 where the child
has no samples). The value is ``(1 - w) x + w m``. Unlike the fixed prior (``networks.shrink``),
``w`` can stay low where the samples disagree with each other or with the network (a firefly)
and go to 1 where they agree. The head trains with ``level-l2`` and spb weights on the cpu
run's train split (Adam, lr 1e-3, batch 8, one thread); the script then prints ``bench
reconstruct``'s ratio on the prepared crops of the given bench folders and the test split's.

    PYTHONPATH=. python tools/pilots/blend.py \\
        --checkpoint runs/cpu/train_r/image-direction.<hash> \\
        --bench runs/recon-living-128/prepared:3 runs/recon-torus-128/prepared
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

from pipeline.manifest.schema import TrainRConfig
from pipeline.networks import load_weights
from pipeline.networks.inputs import Normalization
from pipeline.train_r.evaluate import predict
from pipeline.train_r.examples import CropExamples
from pipeline.train_r.refine import train_blend
from tools.pilots._common import newest, print_ratios, split_files


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--bench", nargs="*", default=[], help="prepared folders (FOLDER[:NEWEST N])")
    p.add_argument("--steps", type=int, default=2000)
    p.add_argument("--hidden", type=int, default=16)
    p.add_argument("--no-context", action="store_true", help="the child's own features only")
    a = p.parse_args()
    torch.set_num_threads(1)
    net, meta = load_weights(a.checkpoint / "weights.safetensors")
    norm = Normalization.from_json(meta["normalization"])
    inputs = meta["inputs"]
    # The stage's own blend training (train_r.refine), with the pilot's settings.
    cfg = TrainRConfig(blend_steps=a.steps, blend_hidden=a.hidden,
                       blend_context=not a.no_context, loss="level-l2",
                       spb_weight_exponent=1.0, dark_stripes=1.0, batch_size=8,
                       cached_crops=256, checkpoint_every=a.steps)
    t0 = time.time()
    with tempfile.TemporaryDirectory() as work:
        head, loss = train_blend(net, norm, split_files(a.runs, a.checkpoint, "train"), cfg,
                                 seed=11, work=Path(work), inputs=inputs)
    print(f"blend head: {a.steps} steps, last loss {loss:.4g}, {time.time() - t0:.0f} s")

    @torch.no_grad()
    def preds(ex: CropExamples) -> dict[str, np.ndarray]:
        x = predict(net, norm, ex, "cpu", inputs)[0]
        y = head(torch.as_tensor(x), torch.as_tensor(ex.r.astype(np.float32)))
        return {"network": x, "blend": y.numpy()}

    sets = {"test": split_files(a.runs, a.checkpoint, "test"),
            "validation": split_files(a.runs, a.checkpoint, "validation")}
    for spec in a.bench:
        folder, _, n = spec.partition(":")
        sets[spec] = newest(Path(folder), int(n) if n else None)
    print_ratios(sets, preds)


if __name__ == "__main__":
    main()
