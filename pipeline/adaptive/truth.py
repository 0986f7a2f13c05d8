"""The block error E_j against the GT, made robust to the GT's own noise (paper section 5.1;
DESIGN.md section 6).

The paper's ``E_j = integral over B_j of |reconstruction - GT|`` is biased by GT noise: where a
block's GT is noisy (depth 3 here: 2 samples per cell, ~20-30 % relative error per cell), the
absolute error of a good reconstruction is mostly the GT's noise, and every reward difference
shrinks toward 0. We use the squared error instead, per pixel and relative to the pixel's level
``L`` (its GT mean luminance over the square, floored at 1 % of its tile's mean; a tile black
in the GT is not scored), with the GT's
known noise variance subtracted (the groundtruth stores each cell's standard error):

    E_j = sum over cells c in B_j of a_c [ (x(c) - g_c)^2 - se_c^2 ] / L^2

``E[E_j]`` is then the error against the noiseless field, and a reward ``E_j(s) - E_j(s')``
has no noise bias at all (the cell noise terms cancel in expectation); what is left is the
cross term ``2 (x' - x) n_c``, whose variance ``reward_noise`` measures, so the card states how
much of a reward is GT noise (the train_q report). Luminance only: the reward is a scalar.

With a piecewise-constant reconstruction (one value per leaf), the sum over the cells of a
sub-block k collapses to block statistics: ``A_k [(x_k - m1_k)^2 + m2_k - m1_k^2 - se2_k]``
with m1, m2, se2 the means over the sub-block's cells of g, g^2 and se^2 (a pyramid per depth).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.directions import blocks as B
from pipeline.imaging import LUMINANCE

LEVEL_FRACTION = 0.01
LEVEL_MIN = 1e-30


@dataclass(frozen=True)
class TileTruth:
    """One tile's GT pyramids, per pixel (P) and depth 1..depth."""

    m1: dict[int, np.ndarray]
    """depth -> (P, n, n) mean GT luminance over each block."""
    m2: dict[int, np.ndarray]
    """depth -> (P, n, n) mean of the squared cell luminances."""
    se2: dict[int, np.ndarray]
    """depth -> (P, n, n) mean of the cells' squared standard errors."""
    level: np.ndarray
    """(P,) the pixel's level L (floored)."""
    valid: np.ndarray
    depth: int
    """The GT's own depth (its cells)."""

    def error(self, keys: np.ndarray, values: np.ndarray) -> np.ndarray:
        """(P,) E summed over blocks ``keys`` (K,) holding luminance ``values`` (P, K)."""
        d, iu, iv = B.unpack_key(np.asarray(keys, np.int64))
        out = np.zeros(values.shape[0])
        for dd in np.unique(d):
            dd = int(dd)
            if dd > self.depth:
                raise ValueError(f"block depth {dd} is finer than the GT's cells (depth "
                                 f"{self.depth}); raise groundtruth.gt_resolution")
            sel = d == dd
            m1 = self.m1[dd][:, iu[sel], iv[sel]]
            m2 = self.m2[dd][:, iu[sel], iv[sel]]
            se2 = self.se2[dd][:, iu[sel], iv[sel]]
            x = values[:, sel]
            e = (x - m1) ** 2 + m2 - m1 ** 2 - se2
            out += e.sum(1) * float(B.block_area(dd))
        return np.where(self.valid, out / self.level ** 2, 0.0)

    def noise(self, keys_a: np.ndarray, values_a: np.ndarray, keys_b: np.ndarray,
              values_b: np.ndarray) -> np.ndarray:
        """(P,) the standard deviation, from the GT's noise, of ``error(a) - error(b)`` where
        a and b are two partitions of the same block: ``2 sum_c a_c (x_a(c) - x_b(c)) n_c``,
        evaluated at the GT's cells."""
        xa = self._cells(keys_a, values_a)
        xb = self._cells(keys_b, values_b)
        se2 = self.se2[self.depth]
        a = float(B.block_area(self.depth))
        mask = ~np.isnan(xa) & ~np.isnan(xb)
        diff = np.where(mask, np.nan_to_num(xa) - np.nan_to_num(xb), 0.0)
        var = 4 * (a * diff) ** 2 * se2
        return np.where(self.valid, np.sqrt(var.sum((1, 2))) / self.level ** 2, 0.0)

    def _cells(self, keys: np.ndarray, values: np.ndarray) -> np.ndarray:
        n = 1 << (2 * self.depth)
        out = np.full((values.shape[0], n, n), np.nan)
        d, iu, iv = B.unpack_key(np.asarray(keys, np.int64))
        for k in range(len(d)):
            f = 1 << (2 * (self.depth - int(d[k])))
            out[:, iu[k] * f:(iu[k] + 1) * f, iv[k] * f:(iv[k] + 1) * f] = values[:, k, None, None]
        return out


def _pool(a: np.ndarray, depth: int, of: int) -> np.ndarray:
    p, n = a.shape[0], 1 << (2 * depth)
    f = (1 << (2 * of)) // n
    return a.reshape(p, n, f, n, f).mean((2, 4))


def tile_truth(crop, crop_index: np.ndarray) -> TileTruth:
    """The truth of one tile from its crop (``crop_index`` (P,): each pixel's valid-pixel index
    in the crop, -1 for none)."""
    ok = crop_index >= 0
    idx = np.maximum(crop_index, 0)
    gt = crop.gt(slice(None)).astype(np.float64) @ LUMINANCE  # (V, G, G)
    se = crop.gt_stderr(slice(None))
    se = np.zeros_like(gt) if se is None else se.astype(np.float64)
    if len(gt) == 0:  # no valid pixel: an unscored tile
        gt = se = np.zeros((1, crop.resolution, crop.resolution))
    return truth_from_cells(np.where(ok[:, None, None], gt[idx], 0.0),
                            np.where(ok[:, None, None], se[idx], 0.0), ok)


def truth_from_cells(cells: np.ndarray, stderr: np.ndarray, valid: np.ndarray) -> TileTruth:
    """The truth of P pixels from their GT cells' luminance (P, G, G), its standard error and
    the valid pixels (P,)."""
    ok = np.asarray(valid, bool)
    g = np.where(ok[:, None, None], np.asarray(cells, np.float64), 0.0)
    s2 = np.where(ok[:, None, None], np.asarray(stderr, np.float64) ** 2, 0.0)
    res = g.shape[1]
    depth = int(round(np.log(res) / np.log(4)))
    if 1 << (2 * depth) != res:
        raise ValueError(f"GT resolution {res} is not a power of 4")
    level = g.mean((1, 2))
    tile_mean = level[ok].mean() if ok.any() else 0.0
    # A tile black in the GT has no relative error to speak of: it is not scored.
    ok = ok & (tile_mean > LEVEL_MIN)
    level = np.maximum(np.maximum(level, LEVEL_FRACTION * tile_mean), LEVEL_MIN)
    m1 = {d: _pool(g, d, depth) for d in range(1, depth + 1)}
    m2 = {d: _pool(g * g, d, depth) for d in range(1, depth + 1)}
    se2 = {d: _pool(s2, d, depth) for d in range(1, depth + 1)}
    return TileTruth(m1, m2, se2, level, ok, depth)
