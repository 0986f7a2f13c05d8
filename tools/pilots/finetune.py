"""Pilot (not a stage): fine-tune a trained R-network with a loss variant, then score it.

The figures of docs/train_r.md's fine-tuning pilots come from this script. It loads a train_r
task's weights, runs ``--steps`` Adam steps (fresh optimizer, lr 1e-4, batch 8, one thread) on
the train split of the cpu run with the repository's batches and augmentations, and prints
``bench reconstruct``'s ratio on the living-room crops that bench made (W 64, W 128, 8 crops
at W 128) and the test split's block rMSE per (spb, depth).

    PYTHONPATH=. python tools/pilots/finetune.py --runs runs \\
        --checkpoint runs/cpu/train_r/image-direction.<hash> --loss level-l2 --stripes 1.0
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import torch

from pipeline.networks import load_weights
from pipeline.networks.inputs import Normalization
from pipeline.train_r.augment import augment
from pipeline.train_r.evaluate import predict
from pipeline.train_r.loss import LOSSES, REL_EPS, spb_weights
from pipeline.train_r.train import ExampleStore, covered, to_tensors
from tools.pilots._common import living_room_sets, print_ratios, split_files, test_table


def integral_term(x: torch.Tensor, y: torch.Tensor, mask: torch.Tensor, level: torch.Tensor
                  ) -> torch.Tensor:
    """The parent's integral (mean of the children) against its GT, over ``|sg(X)| E + eps E^2``."""
    m = mask[:, None].to(x.dtype)
    xi, yi = x.mean(1), y.mean(1)
    e = level.clamp(min=1e-6)[:, None]
    w = 1.0 / (xi.detach().abs() * e + REL_EPS * e ** 2)
    return ((xi - yi) ** 2 * w * m).sum() / (m.sum() * 3).clamp(min=1.0)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--loss", choices=["rel-l2", "level-l2"], default="level-l2")
    p.add_argument("--integral", action="store_true", help="add the parent's integral term")
    p.add_argument("--stripes", type=float, default=0.0, help="dark-stripe probability")
    p.add_argument("--spb-weights", action="store_true",
                   help="weigh each example by its spb over the batch's mean spb")
    p.add_argument("--steps", type=int, default=2500)
    a = p.parse_args()
    torch.set_num_threads(1)
    net, meta = load_weights(a.checkpoint / "weights.safetensors")
    norm = Normalization.from_json(meta["normalization"])
    inputs = meta["inputs"]
    store = ExampleStore(split_files(a.runs, a.checkpoint, "train"), 256)
    opt = torch.optim.Adam(net.parameters(), lr=1e-4)
    loss_fn = LOSSES[a.loss]
    t0 = time.time()
    for step in range(a.steps):
        rng = np.random.default_rng([7, step])
        picks = rng.integers(0, len(store.index), 8)
        b = augment(store.batch(picks, inputs), rng, a.stripes)
        x = to_tensors(b, "cpu")
        net.train()
        y = covered(net, norm, x)
        weight = spb_weights(x["spb"], 1.0) if a.spb_weights else None
        loss = loss_fn(y, x["target"], x["mask"], x["reference"], weight)
        if a.integral:
            loss = loss + integral_term(y, x["target"], x["mask"], x["reference"])
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 500 == 0:
            print(f"step {step} loss {float(loss.detach()):.4g} {time.time() - t0:.0f} s",
                  flush=True)
    print_ratios(living_room_sets(a.runs),
                 lambda ex: {"network": predict(net, norm, ex, "cpu", inputs)[0]})
    for spb, depth, n, r in test_table(net, norm, inputs, split_files(a.runs, a.checkpoint,
                                                                      "test")):
        print(f"test spb {spb} depth {depth}: {n:.3g} / {r:.3g}")


if __name__ == "__main__":
    main()
