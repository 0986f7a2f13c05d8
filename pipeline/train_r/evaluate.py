"""The comparison of Fig. 7 on the test split: block and irradiance errors, inference time.

For every test example (a buffer and parent slot of a crop) the network's 16 child values are
compared with the GT child means, per pixel, relative to the pixel's GT level ``E`` (its mean
radiance over the whole square, i.e. irradiance over pi; ``CropExamples.reference``):

- **block rMSE**: the relative squared error of each child, ``(x_jc - y_jc)^2 / (y_jc^2 + EPS
  E^2)`` (eval's image metric per block; children darker than a tenth of the pixel's level count
  in absolute terms), averaged over children, channels and pixels;
- **irradiance rMSE**: the same for the parent's integral (the mean of its children: at depth 1
  the pixel's irradiance over pi), ``(mean_j x - mean_j y)^2 / ((mean_j y)^2 + EPS E^2)``.

A pixel darker than ``LEVEL_FRACTION`` of its tile's mean GT level (the mean of ``E`` over the
example's pixels: a crop is one tile) is scored as if it were that bright. A pixel whose whole
field is black (``E = 0``: it sees no light at all, as rows of veach-lamp's pixels do) would
otherwise be charged ``x^2 / (EPS E_MIN^2)``, 1e14 times the squared error, so one such row of
pixels decided a scene's score; an estimate at 1e-4 of its tile's level there is invisible in any
image. Eval's image metric floors black pixels the same way (``ref^2 + 0.01``).

``E`` comes from the GT, not from the inputs' scale ``s``: ``s`` is made from the samples and
changes with spb (one sample that finds a light makes a tile's ``s`` huge and every child
"dark"), which would score each spb in its own units; and a parent's own GT value can be 0. The
errors are grouped by (samples per block, depth); the raw sample means (``raw``, the no-network
baseline) are scored the same way. The GT is itself an estimate, so both include its noise;
the dataset card states that noise per depth.
"""

from __future__ import annotations

import time
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.networks.inputs import Normalization
from pipeline.networks.shrink import shrink
from pipeline.train_r.examples import CropExamples, select_inputs

EPS = 0.01
"""Times the pixel's GT level squared."""
E_MIN = 1e-6
"""The floor of the level, in the tile's normalized units (a tile black in the GT)."""
LEVEL_FRACTION = 0.01
"""A pixel's level is floored at this fraction of its tile's mean level (module docstring)."""


def raw_means(ex: CropExamples) -> np.ndarray:
    """The sample means of the children, normalized like the targets (N, 16, 3, H, W)."""
    return np.expm1(ex.r[:, :, :3])


def counts(ex: CropExamples) -> np.ndarray:
    """The children's sample counts (N, 16, 1, H, W) (the extended inputs' channel, which every
    prepared file holds)."""
    return np.expm1(ex.r[:, :, 4:5].astype(np.float64))


@torch.no_grad()
def predict(net: torch.nn.Module, norm: Normalization, ex: CropExamples, device: str = "cpu",
            inputs: str = "paper", batch: int = 16) -> tuple[np.ndarray, float]:
    """The network's child values for every example of a crop (clamped at 0: radiance is not
    negative, and the clamp can only bring a value nearer its target; times the children's
    covered fractions, as in training), and the seconds it took."""
    net.eval()
    out, t = [], 0.0
    for i in range(0, len(ex.wrap), batch):
        sl = slice(i, i + batch)
        g_, r_ = select_inputs(ex.g[sl], ex.r[sl], inputs)
        g = torch.as_tensor(g_, device=device)
        r = torch.as_tensor(np.ascontiguousarray(r_), device=device)
        w = torch.as_tensor(ex.wrap[sl], device=device)
        t0 = time.perf_counter()
        c = torch.as_tensor(ex.coverage[sl], device=device)
        y = net(norm.apply(g), r, w).clamp(min=0) * c[:, :, None]
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t += time.perf_counter() - t0
        out.append(y.cpu().numpy())
    return np.concatenate(out), t


def levels(ex: CropExamples) -> np.ndarray:
    """(N, H, W) each pixel's GT level ``E``, floored at ``LEVEL_FRACTION`` of its example's
    mean over the valid pixels and at ``E_MIN``."""
    e = ex.reference.astype(np.float64)
    m = ex.mask
    tile = (e * m).sum((1, 2)) / np.maximum(m.sum((1, 2)), 1)
    return np.maximum(np.maximum(e, LEVEL_FRACTION * tile[:, None, None]), E_MIN)


def errors(pred: np.ndarray, ex: CropExamples) -> tuple[np.ndarray, np.ndarray]:
    """Per example and pixel: (block rMSE, irradiance rMSE), each (N, H, W)."""
    y = ex.target.astype(np.float64)
    x = pred.astype(np.float64)
    floor = EPS * levels(ex)[:, None] ** 2
    block = ((x - y) ** 2 / (y ** 2 + floor[:, None])).mean((1, 2))
    xi, yi = x.mean(1), y.mean(1)  # (N, 3, H, W)
    irr = ((xi - yi) ** 2 / (yi ** 2 + floor)).mean(1)
    return block, irr


class Scores:
    """Sums of errors per (spb, depth), over masked pixels."""

    def __init__(self) -> None:
        self.sums: dict[tuple[int, int], np.ndarray] = defaultdict(lambda: np.zeros(3))

    def add(self, pred: np.ndarray, ex: CropExamples) -> None:
        block, irr = errors(pred, ex)
        for e in range(len(ex.wrap)):
            m = ex.mask[e]
            key = (int(ex.spb[e]), int(ex.depth[e]))
            self.sums[key] += [block[e][m].sum(), irr[e][m].sum(), m.sum()]

    def table(self) -> list[dict[str, Any]]:
        return [{"spb": s, "depth": d, "block_rmse": float(v[0] / max(v[2], 1)),
                 "irradiance_rmse": float(v[1] / max(v[2], 1)), "pixels": int(v[2])}
                for (s, d), v in sorted(self.sums.items())]


Prior = float | str | None
"""How the network's values are refined: a prior worth for ``networks.shrink``, ``BLEND`` (the
blend head of ``networks.blend``), or None (the network's values as they are)."""
BLEND = "blend"


def refined(x: np.ndarray, ex: CropExamples, p: Prior,
            blend: torch.nn.Module | None = None) -> np.ndarray:
    """The network's values ``x`` of crop ``ex`` refined with ``p`` (``Prior``)."""
    if p is None:
        return x
    if p == BLEND:
        if blend is None:
            raise ValueError("the blend refinement needs a blend head")
        with torch.no_grad():
            y = blend(torch.as_tensor(x), torch.as_tensor(ex.r.astype(np.float32)))
        return y.numpy()
    return shrink(x, raw_means(ex), counts(ex), float(p)).astype(np.float32)


def score(net: torch.nn.Module, norm: Normalization, files: list[Path], device: str = "cpu",
          inputs: str = "paper", priors: tuple[Prior, ...] = (None,),
          blend: torch.nn.Module | None = None
          ) -> tuple[dict[Prior, Scores], Scores, float]:
    """Over the prepared ``files``, each crop loaded and the network run once: the network's
    ``Scores`` refined with each of ``priors`` (``refined``; ``blend``: the head that ``BLEND``
    uses, on the CPU), the raw means' ``Scores``, and the network's inference time per
    megapixel (one parent's 16 children per pixel)."""
    nets, raw = {p: Scores() for p in priors}, Scores()
    seconds, pixels = 0.0, 0
    for f in files:
        ex = CropExamples.load(f)
        x, t = predict(net, norm, ex, device, inputs)
        seconds += t
        pixels += int(np.prod(ex.mask.shape))
        raw.add(raw_means(ex), ex)
        for p in priors:
            nets[p].add(refined(x, ex, p, blend), ex)
    return nets, raw, seconds / max(pixels, 1) * 1e6


def per_spb(net: Scores, raw: Scores) -> dict[int, tuple[float, float]]:
    """``bench reconstruct``'s rows: per spb the block rMSE over every depth's pixels, of the
    network and of the raw means."""
    sums: dict[int, np.ndarray] = defaultdict(lambda: np.zeros(3))
    for (spb, depth), v in net.sums.items():
        sums[spb] += [v[0], raw.sums[(spb, depth)][0], v[2]]
    return {s: (float(a / max(n, 1)), float(b / max(n, 1))) for s, (a, b, n) in
            sorted(sums.items())}


def worst_ratio(net: Scores, raw: Scores) -> float:
    """``bench reconstruct``'s criterion: the worst over spb of ``per_spb``'s network/raw."""
    return max(a / max(b, 1e-300) for a, b in per_spb(net, raw).values())


def choose_prior(net: torch.nn.Module, norm: Normalization, files: list[Path],
                 candidates: list[float], device: str = "cpu", inputs: str = "paper",
                 blend: torch.nn.Module | None = None) -> tuple[Prior, dict[str, float]]:
    """The refinement among the prior worths ``candidates`` (``networks.shrink``), ``BLEND``
    (with a ``blend`` head) and None (the network alone) whose ``worst_ratio`` over ``files``
    (the validation split) is lowest, and every candidate's ratio (key ``"none"`` for None)."""
    options: tuple[Prior, ...] = (None, *candidates, *((BLEND,) if blend is not None else ()))
    nets, raw, _ = score(net, norm, files, device, inputs, options, blend)
    ratios = {p: worst_ratio(nets[p], raw) for p in options}
    best = min(options, key=lambda p: ratios[p])
    return best, {prior_name(p): r for p, r in ratios.items()}


def prior_name(p: Prior) -> str:
    """``"none"``, ``"blend"`` or the prior worth, as ``choose_prior``'s ratios are keyed."""
    return "none" if p is None else p if isinstance(p, str) else f"{p:g}"
