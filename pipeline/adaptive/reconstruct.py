"""The R-network on nodes of tile states (paper sections 4 and 6.3; DESIGN.md sections 5 and 7).

A node's 16 children are reconstructed per pixel from their statistics in the state (mean,
variance, samples traced: ``state.Stats``) and the tile's G maps, exactly as the R-network was
trained (``networks.RadianceReconstructor``): the radiance gradients come from the state's own
samples (the image gradient of each pixel's mean over the square), each value is multiplied by
the child's fraction above the pixel's surface, then refined as the checkpoint stores (its blend
head, or its prior toward the samples). Any number of nodes of any tiles go in one call
(``max_batch`` at a time). A whole hierarchy is its leaves' parents' children: ``leaf_values``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.adaptive.state import TileState
from pipeline.adaptive.tiles import TileInputs
from pipeline.directions import blocks as B
from pipeline.errors import InputError
from pipeline.imaging import LUMINANCE
from pipeline.networks.coverage import covered_fraction
from pipeline.networks.inputs import (
    GRADIENTS,
    Normalization,
    RadianceReconstructor,
    scale_floor,
)
from pipeline.networks.shrink import shrink

WEIGHTS = "weights.safetensors"


@dataclass
class RModel:
    """A trained R-network with what its checkpoint says about using it."""

    rec: RadianceReconstructor
    prior_samples: float | None
    meta: dict[str, Any]
    device: str = "cpu"
    seconds: float = field(default=0.0)
    """Time spent in the network so far."""

    @classmethod
    def load(cls, checkpoint: str | Path, device: str = "cpu") -> RModel:
        from pipeline.networks import load_blend, load_weights

        path = Path(checkpoint) / WEIGHTS
        if not path.is_file():
            raise InputError(f"{checkpoint}: no {WEIGHTS} (expected a train_r task folder)")
        net, meta = load_weights(path, device=device)
        blend = load_blend(path, device=device)
        rec = RadianceReconstructor(net, Normalization.from_json(meta["normalization"]),
                                    meta.get("inputs", "paper"), blend=blend).eval()
        return cls(rec, meta.get("prior_samples"), meta, device)


def radiance_gradients(state: TileState, size: int, film_width: int) -> np.ndarray:
    """(2, H, W) x/y image gradients of each pixel's mean luminance over the square (root
    block), per unit of normalized image coordinate, as the groundtruth stores them."""
    lum = state.stats[0].mean @ LUMINANCE
    img = np.where(state.valid, lum, 0.0).reshape(size, size)
    if size < 2:
        return np.zeros((2, size, size), np.float32)
    gy, gx = np.gradient(img, axis=(0, 1))
    return np.stack([gx, gy]).astype(np.float32) * film_width


def brightest(state: TileState) -> float:
    """The brightest leaf sample mean (luminance) of the state: the scale floor's reference
    (``networks.inputs.scale_floor``), as training takes it from the crop's buffers."""
    best = 0.0
    for k in state.leaf_keys().tolist():
        best = max(best, float(np.max(state.stats[k].mean @ LUMINANCE, initial=0.0)))
    return best


def _node_inputs(tiles: TileInputs, state: TileState, key: int
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    h = tiles.size
    kids = state.children_stats(key)
    stats = np.concatenate([kids.mean, kids.var[..., None], kids.count[..., None]], -1)
    stats = stats.transpose(1, 2, 0).reshape(16, 5, h, h)  # (16, 5, H, W)
    d, iu, iv = B.unpack_key(key)
    cd, cu, cv = B.children(d, iu, iv)
    normal = tiles.local_normals[state.tile].transpose(1, 2, 0).reshape(-1, 3)  # (P, 3)
    # A pixel facing along its tile's normal covers every block: only the others are computed.
    tilted = normal[:, 2] < 1.0 - 1e-6
    cover = np.ones((normal.shape[0], 16), np.float32)
    if tilted.any():
        cover[tilted] = covered_fraction(normal[tilted], cd, cu, cv)
    cover = cover.T.reshape(16, h, h)
    g = tiles.g[state.tile].copy()
    g[GRADIENTS] = radiance_gradients(state, h, tiles.film_width)
    valid = np.asarray(state.valid, bool).reshape(h, h)
    return g, stats.astype(np.float32), cover, np.array(int(d) == 0), valid


@torch.no_grad()
def reconstruct_nodes(model: RModel, tiles: TileInputs,
                      nodes: Sequence[tuple[TileState, int]], max_batch: int = 16
                      ) -> list[np.ndarray]:
    """Per (state, internal block key): the (P, 16, 3) float64 reconstructed children, in slot
    order (module docstring)."""
    out: list[np.ndarray] = []
    floors: dict[int, float] = {}
    for lo in range(0, len(nodes), max_batch):
        part = [_node_inputs(tiles, st, k) for st, k in nodes[lo:lo + max_batch]]
        g, stats, cover, wrap, valid = (torch.as_tensor(np.stack(a))
                                        for a in zip(*part, strict=True))
        for st, _ in nodes[lo:lo + max_batch]:
            if id(st) not in floors:  # once per state: it scans every leaf
                floors[id(st)] = scale_floor(brightest(st))
        floor = torch.tensor([floors[id(st)] for st, _ in nodes[lo:lo + max_batch]],
                             dtype=g.dtype)[:, None, None]
        dev = model.device
        t0 = time.perf_counter()
        g, stats, cover, wrap, valid = (g.to(dev), stats.to(dev), cover.to(dev), wrap.to(dev),
                                        valid.to(dev))
        # Each tile's scale floor, as in training (a crop is a tile there): a tile-wide floor
        # per example, not the reconstructor's global one.
        keep, model.rec.floor = model.rec.floor, floor.to(dev)
        try:
            y = model.rec(g, stats, wrap, tiles=torch.where(valid, 0, -1), coverage=cover)
            y = model.rec.refine(y, stats)
        finally:
            model.rec.floor = keep
        if model.prior_samples is not None:
            y = shrink(y, stats[:, :, :3], stats[:, :, 4:5], float(model.prior_samples))
        if dev.startswith("cuda"):
            torch.cuda.synchronize()
        model.seconds += time.perf_counter() - t0
        y = y.double().cpu().numpy()  # (b, 16, 3, H, W)
        b = y.shape[0]
        out += list(y.reshape(b, 16, 3, -1).transpose(0, 3, 1, 2))
    return out


def leaf_values(model: RModel, tiles: TileInputs, states: Sequence[TileState],
                max_batch: int = 16) -> list[np.ndarray]:
    """Per state: (P, L, 3) reconstructed values of its leaves, in canonical leaf order."""
    nodes, owners = [], []
    for si, st in enumerate(states):
        # Only the parents of leaves: a node whose 16 children are all internal would be
        # reconstructed for nothing.
        d, iu, iv = st.hierarchy.leaves
        keep = d > 0
        pd, pu, pv = B.parent(d[keep], iu[keep], iv[keep])
        for k in np.unique(B.block_key(pd, pu, pv)).tolist():
            nodes.append((st, int(k)))
            owners.append(si)
    recs = reconstruct_nodes(model, tiles, nodes, max_batch)
    values: list[dict[int, np.ndarray]] = [{} for _ in states]
    for (_, k), si, r in zip(nodes, owners, recs, strict=True):
        for slot, ck in enumerate(B.block_key(*B.children(*B.unpack_key(k))).tolist()):
            values[si][ck] = r[:, slot]
    return [np.stack([values[si][k] for k in st.leaf_keys().tolist()], 1)
            for si, st in enumerate(states)]
