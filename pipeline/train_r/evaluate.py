"""The comparison of Fig. 7: scores of a reconstructed field that a trivial answer cannot win.

For every example (a buffer and parent slot of a crop) the 16 child values ``x`` are compared
with the GT child means ``y``, per pixel, in luminance, relative to the pixel's level ``E`` (its
GT mean radiance over the whole square: irradiance over pi; ``CropExamples.reference2``, from
the second GT, so ``E`` shares no sample with ``y``; the first GT's where there is no second,
of which one child is a 1/16 share or less), floored at
``LEVEL_FRACTION`` of its tile's mean level and at ``E_MIN``. The GT is itself an estimate with
a known variance ``var_y`` (``CropExamples.target_var``, from the cells' standard errors), which
every error subtracts, so a squared error estimates the squared error against the true field:

- **block error** ``((x - y)^2 - var_y) / E^2`` averaged over children and pixels: the truth
  scores 0 (within noise), the all-black field ``mean(y_true^2) / E^2``, about 1 and more for a
  peaked field, and ``0.5 x`` the truth a quarter of that;
- **image error** (the paper's Fig. 7 measure): the integrated field against the pixel's
  irradiance, ``((mean_j x - ref)^2 - var_ref) / E^2``, from the root parents (depth 1), whose
  children cover the square, at ``16 spb`` samples a pixel;
- **energy** ``sum_j x / sum_j y`` per pixel (pixels whose parent's GT mean is above
  ``LEVEL_FRACTION`` of the tile's level): its mean and median, and the ratio of the sums.

Every row holds, beside the network (``network``, refined as stored), the raw sample means
(``raw``), the all-black field (``black``) and the crop's second GT of an independent seed
(``noise_floor``, where the groundtruth made one: the score of an estimate as good as the GT).
Rows are grouped by (samples per block, depth); ``depths`` leaves out the depths whose targets
are too noisy to be scored (``groundtruth.min_gt_samples_per_block``).

The old score ``(x - y)^2 / (y^2 + floor)`` is gone: with a noisy ``y`` it is below 1 for
``x = 0`` on every block, so the all-black field won it, and its minimiser is about 0.3 times
the truth on a smooth 2-sample cell.
"""

from __future__ import annotations

import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from pipeline.imaging import LUMINANCE
from pipeline.networks.inputs import Normalization, child_counts
from pipeline.networks.shrink import shrink
from pipeline.train_r.examples import CropExamples, select_inputs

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
        tiles = torch.as_tensor(ex.tiles[sl].astype(np.int64), device=device)
        n = torch.as_tensor(child_counts(ex.r[sl]), device=device)
        y = net(norm.apply(g), r, w, c, tiles, n).clamp(min=0)
        if device.startswith("cuda"):
            torch.cuda.synchronize()
        t += time.perf_counter() - t0
        out.append(y.cpu().numpy())
    return np.concatenate(out), t


def levels(ex: CropExamples) -> np.ndarray:
    """(N, H, W) each pixel's GT level ``E`` (from the second GT where the crop has one: then
    it shares no sample with the targets), floored at ``LEVEL_FRACTION`` of its example's mean
    over the valid pixels and at ``E_MIN``."""
    e = (ex.reference2 if ex.reference2.size else ex.reference).astype(np.float64)
    m = ex.mask
    tile = (e * m).sum((1, 2)) / np.maximum(m.sum((1, 2)), 1)
    return np.maximum(np.maximum(e, LEVEL_FRACTION * tile[:, None, None]), E_MIN)


def _lum(x: np.ndarray) -> np.ndarray:
    """(N, 16, 3, H, W) -> (N, 16, H, W) float64 luminance."""
    return np.einsum("njchw,c->njhw", x.astype(np.float64), LUMINANCE.astype(np.float64))


@dataclass
class PixelScores:
    """Per example and pixel (N, H, W) of one field: its block and image errors and its
    energy and the GT's (luminance sums over the children)."""

    block: np.ndarray
    image: np.ndarray
    energy: np.ndarray
    gt_energy: np.ndarray


def pixel_scores(x: np.ndarray, ex: CropExamples) -> PixelScores:
    """The scores of the module docstring of child values ``x`` (N, 16, 3, H, W) in the
    example's units."""
    e2 = levels(ex)[:, None] ** 2  # (N, 1, H, W)
    xl, yl = _lum(x), _lum(ex.target)
    block = (((xl - yl) ** 2 - ex.target_var) / e2).mean(1)
    xi = xl.mean(1)
    image = ((xi - ex.reference) ** 2 - ex.reference_var) / e2[:, 0]
    return PixelScores(block, image, xl.sum(1), yl.sum(1))


COLUMNS = ("network", "raw", "black", "noise_floor")


class Scores:
    """Sums of the scores of any number of named fields per (spb, depth), over masked pixels,
    with the baselines (``add_baselines``)."""

    def __init__(self, depths: set[int] | None = None) -> None:
        self.depths = depths
        self.sums: dict[tuple[str, int, int], np.ndarray] = defaultdict(lambda: np.zeros(3))
        self.energy: dict[tuple[str, int, int], np.ndarray] = defaultdict(lambda: np.zeros(2))
        self.ratios: dict[tuple[str, int, int], list[np.ndarray]] = defaultdict(list)

    def _keep(self, ex: CropExamples) -> np.ndarray:
        return np.array([self.depths is None or int(d) in self.depths for d in ex.depth])

    def add(self, name: str, x: np.ndarray, ex: CropExamples) -> None:
        """Score field ``name``'s child values ``x`` (N, 16, 3, H, W) of crop ``ex``."""
        ps = pixel_scores(x, ex)
        ref = ex.reference.astype(np.float64)
        keep = self._keep(ex)
        for e in np.flatnonzero(keep):
            m = ex.mask[e]
            if not m.any():
                continue
            key = (name, int(ex.spb[e]), int(ex.depth[e]))
            self.sums[key] += [ps.block[e][m].sum(), ps.image[e][m].sum(), m.sum()]
            self.energy[key] += [ps.energy[e][m].sum(), ps.gt_energy[e][m].sum()]
            tile = float(ref[e][m].mean())
            lit = m & (ps.gt_energy[e] / 16 > LEVEL_FRACTION * tile)
            if lit.any():
                self.ratios[key].append(ps.energy[e][lit] / ps.gt_energy[e][lit])

    def add_baselines(self, ex: CropExamples) -> None:
        """The raw sample means, the all-black field and, where the crop has one, the second
        GT (the noise floor)."""
        self.add("raw", raw_means(ex), ex)
        self.add("black", np.zeros_like(ex.target), ex)
        if ex.target2.size:
            self.add("noise_floor", ex.target2, ex)

    def keys(self) -> list[tuple[int, int]]:
        return sorted({(s, d) for _, s, d in self.sums})

    def block(self, name: str, spb: int, depth: int) -> float | None:
        v = self.sums.get((name, spb, depth))
        return None if v is None or v[2] == 0 else float(v[0] / v[2])

    def image(self, name: str, spb: int, depth: int = 1) -> float | None:
        v = self.sums.get((name, spb, depth))
        return None if v is None or v[2] == 0 else float(v[1] / v[2])

    def energy_stats(self, name: str, spb: int, depth: int) -> dict[str, float | None]:
        r = self.ratios.get((name, spb, depth))
        tot = self.energy.get((name, spb, depth))
        allr = np.concatenate(r) if r else np.zeros(0)
        return {"mean": float(allr.mean()) if allr.size else None,
                "median": float(np.median(allr)) if allr.size else None,
                "total": (float(tot[0] / tot[1]) if tot is not None and tot[1] > 0 else None)}

    def rows(self, name: str = "network") -> list[dict[str, Any]]:
        """Fig. 7's rows: per (spb, depth) the block error of ``name`` and of every baseline,
        and ``name``'s and the raw means' energy ratios."""
        out = []
        for spb, depth in self.keys():
            if (name, spb, depth) not in self.sums:
                continue
            en = self.energy_stats(name, spb, depth)
            raw_en = self.energy_stats("raw", spb, depth)
            out.append({"spb": spb, "depth": depth,
                        "network": self.block(name, spb, depth),
                        "raw": self.block("raw", spb, depth),
                        "black": self.block("black", spb, depth),
                        "noise_floor": self.block("noise_floor", spb, depth),
                        "energy_mean": en["mean"], "energy_median": en["median"],
                        "energy_total": en["total"],
                        "raw_energy_mean": raw_en["mean"], "raw_energy_median": raw_en["median"],
                        "pixels": int(self.sums[(name, spb, depth)][2])})
        return out

    def image_rows(self, name: str = "network") -> list[dict[str, Any]]:
        """Fig. 7's solid lines: per spb of the root parents, the image error at ``16 spb``
        samples a pixel of ``name`` and of every baseline."""
        return [{"spp": 16 * spb, "spb": spb, "network": self.image(name, spb),
                 "raw": self.image("raw", spb), "black": self.image("black", spb),
                 "noise_floor": self.image("noise_floor", spb)}
                for spb, depth in self.keys() if depth == 1 and (name, spb, 1) in self.sums]


def _ratio(a: float | None, b: float | None) -> float | None:
    if a is None or b is None:
        return None
    return a / b if b > 0 else (float("inf") if a > 0 else 1.0)


def worst_ratio(sc: Scores, name: str = "network", against: str = "raw",
                max_spb: int | None = None, max_depth: int | None = None) -> float | None:
    """The worst over rows (spb <= ``max_spb``, depth <= ``max_depth``; None: all) of
    ``name``'s block error over ``against``'s."""
    rs = [_ratio(sc.block(name, s, d), sc.block(against, s, d)) for s, d in sc.keys()
          if (max_spb is None or s <= max_spb) and (max_depth is None or d <= max_depth)]
    rs = [r for r in rs if r is not None]
    return max(rs) if rs else None


def image_ratio(sc: Scores, name: str = "network", spb: int = 4) -> float | None:
    """``name``'s image error over the raw means' at ``spb`` (4: 64 samples a pixel)."""
    return _ratio(sc.image(name, spb), sc.image("raw", spb))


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


def prior_name(p: Prior) -> str:
    """``"none"``, ``"blend"`` or the prior worth, as ``choose_prior``'s ratios are keyed."""
    return "none" if p is None else p if isinstance(p, str) else f"{p:g}"


def column(p: Prior) -> str:
    """The ``Scores`` name of the network refined with ``p``."""
    return f"network:{prior_name(p)}"


def score(net: torch.nn.Module, norm: Normalization, files: list[Path], device: str = "cpu",
          inputs: str = "paper", priors: tuple[Prior, ...] = (None,),
          blend: torch.nn.Module | None = None, depths: set[int] | None = None
          ) -> tuple[Scores, float]:
    """Over the prepared ``files``, each crop loaded and the network run once: one ``Scores``
    with the network refined with each of ``priors`` (named ``column(p)``; ``blend``: the head
    that ``BLEND`` uses, on the CPU) and the baselines, over ``depths`` (None: all), and the
    network's inference time per megapixel (one parent's 16 children per pixel)."""
    sc = Scores(depths)
    seconds, pixels = 0.0, 0
    for f in files:
        ex = CropExamples.load(f)
        x, t = predict(net, norm, ex, device, inputs)
        seconds += t
        pixels += int(np.prod(ex.mask.shape))
        sc.add_baselines(ex)
        for p in priors:
            sc.add(column(p), refined(x, ex, p, blend), ex)
    return sc, seconds / max(pixels, 1) * 1e6


def choose_prior(net: torch.nn.Module, norm: Normalization, files: list[Path],
                 candidates: list[float], device: str = "cpu", inputs: str = "paper",
                 blend: torch.nn.Module | None = None, depths: set[int] | None = None
                 ) -> tuple[Prior, dict[str, float | None]]:
    """The refinement among the prior worths ``candidates`` (``networks.shrink``), ``BLEND``
    (with a ``blend`` head) and None (the network alone) whose worst block-error ratio to the
    raw means over the rows of ``files`` (the validation split) is lowest, and every
    candidate's ratio."""
    options: tuple[Prior, ...] = (None, *candidates, *((BLEND,) if blend is not None else ()))
    sc, _ = score(net, norm, files, device, inputs, options, blend, depths)
    ratios = {p: worst_ratio(sc, column(p)) for p in options}
    best = min(options, key=lambda p: np.inf if ratios[p] is None else ratios[p])
    return best, {prior_name(p): r for p, r in ratios.items()}
