"""Pilot: a learned, input-dependent blend of a trained network's values with the samples.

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
import time
from pathlib import Path

import numpy as np
import torch
from torch import nn

from pipeline.imaging import LUMINANCE
from pipeline.networks import load_weights
from pipeline.networks.inputs import Normalization
from pipeline.train_r.augment import augment
from pipeline.train_r.evaluate import predict
from pipeline.train_r.examples import CropExamples, select_inputs
from pipeline.train_r.loss import level_l2, spb_weights
from pipeline.train_r.train import ExampleStore, to_tensors
from tools.pilots._common import newest, print_ratios, split_files

FEATURES = 5


class BlendHead(nn.Module):
    """Per child: features (B, 16, F, H, W) -> weight (B, 16, 1, H, W) in (0, 1)."""

    def __init__(self, hidden: int = 16) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Conv2d(FEATURES, hidden, 1), nn.ReLU(),
                                 nn.Conv2d(hidden, hidden, 1), nn.ReLU(), nn.Conv2d(hidden, 1, 1))
        nn.init.constant_(self.mlp[-1].bias, -2.0)  # start near the network alone

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        b, c, k, h, w = f.shape
        return torch.sigmoid(self.mlp(f.reshape(b * c, k, h, w))).reshape(b, c, 1, h, w)


def features(x: torch.Tensor, r: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(features, sample means, has samples) from the network's values ``x`` (B, 16, 3, H, W)
    and the extended radiance inputs ``r`` (B, 16, 5, H, W), all in the tile's units."""
    lum = torch.as_tensor(LUMINANCE, dtype=x.dtype, device=x.device)[None, None, :, None, None]
    m = torch.expm1(r[:, :, :3].to(x.dtype))
    lx = torch.log1p((x.clamp(min=0) * lum).sum(2, keepdim=True))
    lm = torch.log1p((m.clamp(min=0) * lum).sum(2, keepdim=True))
    f = torch.cat([r[:, :, 4:5].to(x.dtype), r[:, :, 3:4].to(x.dtype), lx, lm, lx - lm], 2)
    return f, m, (r[:, :, 4:5] > 0).to(x.dtype)


def blended(head: BlendHead, x: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
    f, m, has = features(x, r)
    w = head(f) * has
    return (1 - w) * x + w * m


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=Path, default=Path("runs"))
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--bench", nargs="*", default=[], help="prepared folders (FOLDER[:NEWEST N])")
    p.add_argument("--steps", type=int, default=2000)
    a = p.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    net, meta = load_weights(a.checkpoint / "weights.safetensors")
    norm = Normalization.from_json(meta["normalization"])
    inputs = meta["inputs"]
    for q in net.parameters():
        q.requires_grad_(False)
    head = BlendHead()
    opt = torch.optim.Adam(head.parameters(), lr=1e-3)
    store = ExampleStore(split_files(a.runs, a.checkpoint, "train"), 256)
    t0 = time.time()
    for step in range(a.steps):
        rng = np.random.default_rng([11, step])
        picks = rng.integers(0, len(store.index), 8)
        b = augment(store.batch(picks, "extended"), rng, 1.0)
        t = to_tensors(b, "cpu")
        g, r = select_inputs(t["g"], t["r"], inputs)
        with torch.no_grad():
            x = net(norm.apply(g), r, t["wrap"]).clamp(min=0) * t["coverage"][:, :, None]
        y = blended(head, x, t["r"])
        loss = level_l2(y, t["target"], t["mask"], t["reference"], spb_weights(t["spb"], 1.0))
        opt.zero_grad()
        loss.backward()
        opt.step()
        if step % 250 == 0:
            print(f"step {step} loss {float(loss):.4g} {time.time() - t0:.0f} s", flush=True)

    @torch.no_grad()
    def preds(ex: CropExamples) -> dict[str, np.ndarray]:
        x = predict(net, norm, ex, "cpu", inputs)[0]
        y = blended(head, torch.as_tensor(x), torch.as_tensor(ex.r.astype(np.float32)))
        return {"network": x, "blend": y.numpy()}

    sets = {"test": split_files(a.runs, a.checkpoint, "test"),
            "validation": split_files(a.runs, a.checkpoint, "validation")}
    for spec in a.bench:
        folder, _, n = spec.partition(":")
        sets[spec] = newest(Path(folder), int(n) if n else None)
    print_ratios(sets, preds)


if __name__ == "__main__":
    main()
