"""Pilot: which children carry a checkpoint's block rMSE on prepared crops, per spb.

For each spb it prints the mean block rMSE of the network and of the raw means, the share of
the error carried by the worst 0.1 % of children (by the network's error), those children's
pixel level ``E``, GT, network value and raw mean (in the tile's units), and the two errors
without them. The crops are ``bench reconstruct``'s prepared files (its ``--out``/prepared).

    PYTHONPATH=. python tools/pilots/worst_children.py \\
        --checkpoint runs/cpu/train_r/image-direction.<hash> \\
        --prepared runs/recon-living-128/prepared --crops 3
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import torch

from pipeline.networks import load_weights
from pipeline.networks.inputs import Normalization
from pipeline.train_r.evaluate import levels, predict, raw_means
from pipeline.train_r.examples import CropExamples
from tools.pilots._common import newest

WORST = 1e-3

EPS = 0.01
"""The former block score's floor, times the pixel's level squared (the score this pilot
examined)."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", type=Path, required=True)
    p.add_argument("--prepared", type=Path, required=True)
    p.add_argument("--crops", type=int, default=None, help="the newest N files (default: all)")
    a = p.parse_args()
    torch.set_num_threads(1)
    net, meta = load_weights(a.checkpoint / "weights.safetensors")
    norm = Normalization.from_json(meta["normalization"])
    files = newest(a.prepared, a.crops)
    per: dict[int, dict[str, list[np.ndarray]]] = {}
    for f in files:
        ex = CropExamples.load(f)
        x, _ = predict(net, norm, ex, "cpu", meta.get("inputs", "paper"))
        m, y, lv = raw_means(ex), ex.target.astype(np.float64), levels(ex)
        floor = EPS * lv[:, None, None] ** 2
        en = ((x - y) ** 2 / (y ** 2 + floor)).mean(2)  # (N, 16, H, W): per child
        er = ((m - y) ** 2 / (y ** 2 + floor)).mean(2)
        for e in range(len(ex.wrap)):
            mk = ex.mask[e]
            d = per.setdefault(int(ex.spb[e]), {"net": [], "raw": [], "info": []})
            d["net"].append(en[e][:, mk].ravel())
            d["raw"].append(er[e][:, mk].ravel())
            d["info"].append(np.stack([np.broadcast_to(lv[e][mk], (16, int(mk.sum()))).ravel(),
                                       y[e].mean(1)[:, mk].ravel(), x[e].mean(1)[:, mk].ravel(),
                                       m[e].mean(1)[:, mk].ravel(),
                                       np.full(16 * int(mk.sum()), ex.depth[e])], 1))
    for spb, d in sorted(per.items()):
        n, r = np.concatenate(d["net"]), np.concatenate(d["raw"])
        info = np.concatenate(d["info"])
        order = np.argsort(-n)
        k = max(1, int(len(n) * WORST))
        print(f"spb {spb}: network {n.mean():.4g}, raw {r.mean():.4g}; the worst {WORST:.1%} of "
              f"children carry {n[order[:k]].sum() / n.sum():.2f} of the network's error "
              f"(the raw means' worst {WORST:.1%}: {np.sort(r)[::-1][:k].sum() / r.sum():.2f})")
        for i in order[:4]:
            e, gt, x, m, depth = info[i]
            print(f"    E {e:.3g}, GT {gt:.3g}, network {x:.3g}, raw {m:.3g}, depth {depth:.0f}")
        keep = np.ones(len(n), bool)
        keep[order[:k]] = False
        print(f"    without them: network {n[keep].mean():.4g}, raw {r[keep].mean():.4g}")


if __name__ == "__main__":
    main()
