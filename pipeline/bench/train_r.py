"""``bench train-r``: R-network training throughput in pixels per second, per network kind.

Each kind at the manifest's sizes (``networks.r``, ``train_r.batch_size``, the groundtruth crop
side) takes Adam steps on batches shaped as the train_r stage makes them; the reference in the
same run is the same network's forward pass alone (inference), so the ratio says what the
backward pass and the optimizer cost. Inputs are random of the right shape and range: the time
of a convolution does not depend on its values. Medians over ``repeats`` timed groups of steps.
"""

from __future__ import annotations

import statistics
import time
from typing import Any

import torch

from pipeline.manifest import Manifest
from pipeline.networks import make_r_network


def bench_train_r(manifest: Manifest, *, steps: int = 10, repeats: int = 5,
                  threads: int | None = None, device: str = "cpu",
                  kinds: list[str] | None = None) -> dict[str, Any]:
    from pipeline.networks.inputs import G_CHANNELS, R_CHANNELS  # the paper's input set
    from pipeline.train_r.loss import LOSSES

    if threads:
        torch.set_num_threads(threads)
    side, batch = manifest.groundtruth.crop_size, manifest.train_r.batch_size
    gen = torch.Generator().manual_seed(0)
    g = torch.randn(batch, G_CHANNELS, side, side, generator=gen).to(device)
    r = torch.rand(batch, 16, R_CHANNELS, side, side, generator=gen).to(device)
    y = torch.rand(batch, 16, 3, side, side, generator=gen).to(device)
    mask = torch.ones(batch, side, side, dtype=torch.bool, device=device)
    level = y.mean((1, 2))  # the pixels' levels, for the losses that read them
    wrap = torch.zeros(batch, dtype=torch.bool, device=device)
    out: dict[str, Any] = {"manifest": manifest.name, "device": device, "batch": batch,
                           "crop": side, "threads": torch.get_num_threads(), "kinds": {}}
    pixels = batch * side * side * steps

    def sync() -> None:
        if device.startswith("cuda"):
            torch.cuda.synchronize()

    for kind in kinds or list(manifest.train_r.networks):
        torch.manual_seed(0)
        net = make_r_network(manifest.networks.r, kind, G_CHANNELS, R_CHANNELS).to(device)
        opt = torch.optim.Adam(net.parameters(), lr=manifest.networks.r.learning_rate)
        train_t, infer_t = [], []
        for rep in range(repeats + 1):  # the first group warms up
            t0 = time.perf_counter()
            for _ in range(steps):
                loss = LOSSES[manifest.train_r.loss](net(g, r, wrap), y, mask, level)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
            sync()
            t1 = time.perf_counter()
            with torch.no_grad():
                for _ in range(steps):
                    net(g, r, wrap)
            sync()
            t2 = time.perf_counter()
            if rep:
                train_t.append(t1 - t0)
                infer_t.append(t2 - t1)
        tr, inf = statistics.median(train_t), statistics.median(infer_t)
        out["kinds"][kind] = {"train_pixels_per_s": pixels / tr,
                              "inference_pixels_per_s": pixels / inf,
                              "train_over_inference": tr / inf,
                              "parameters": sum(p.numel() for p in net.parameters())}
    return out
