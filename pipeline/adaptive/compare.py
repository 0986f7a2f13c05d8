"""The partitions of Fig. 10 at equal sample counts, scored against the GT (paper section 7.2;
DESIGN.md section 9).

For each tile, given the samples per pixel ``N`` that Algorithm 2 ended with:

- **uniform-dD**: every block of depth D with ``max(1, round(N / 16^D))`` samples (at depth 3
  and ``N < 4096`` that is more samples than Algorithm 2 used: the count is reported);
- **greedy**: from the initial state, refine the leaf of highest tile energy (the sum over the
  pixels of its samples' mean luminance times its area) while the budget allows, then double
  the samples of the brightest leaves with what is left ("highest intensity first");
- **adaptive**: Algorithm 2's own states.

Every partition is reconstructed by the same R-network and scored per pixel with two measures:

- ``field_error``: the relative squared error of the reconstructed field over the square, the
  GT's noise removed (``truth.TileTruth.error`` over all leaves);
- ``second_moment``: the relative second moment ``M2 / I^2`` of the first-bounce estimator of
  ``I = integral of L cos`` at a diffuse vertex, sampling the one-sample mixture
  ``alpha p_guide + (1 - alpha) p_bsdf`` (``p_bsdf``: cosine sampling, uniform over the tile's
  square), ``p_guide`` the leaf distribution of ``directions.guiding`` built from the
  reconstruction (the eval's target ``L`` and floor), and per pixel the ``alpha`` among
  ``eval.pilot.ALPHA_GRID`` (up to ``alpha_max``) that minimizes ``M2``, as eval chooses it -
  computed by quadrature over the GT cells (each cell's noise variance removed from ``L^2``).
  1 is a perfect guide; cosine sampling alone gives ``M2`` at ``alpha = 0``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.adaptive.reconstruct import RModel, leaf_values
from pipeline.adaptive.source import SampleSource
from pipeline.adaptive.state import REFINE, RESAMPLE, Limits, TileState, initial_states, perform
from pipeline.adaptive.truth import TileTruth
from pipeline.directions import blocks as B
from pipeline.directions.guiding import DEFAULT_FLOOR, leaf_probabilities
from pipeline.imaging import LUMINANCE

ALPHA_GRID = np.round(np.arange(0.0, 0.951, 0.05), 2)
"""The same grid as ``eval.pilot.ALPHA_GRID`` (kept here: a shared package does not import a
stage)."""


@dataclass
class PartitionScore:
    name: str
    samples: float
    """Mean samples per valid pixel."""
    leaves: float
    """Mean leaves per tile."""
    field_error: np.ndarray
    """(T, P) per pixel (NaN where invalid)."""
    second_moment: np.ndarray
    """(T, P) per pixel (NaN where invalid or black)."""

    def summary(self) -> dict[str, float]:
        return {"samples_per_pixel": self.samples, "leaves_per_tile": self.leaves,
                "field_error": float(np.nanmean(self.field_error)),
                "second_moment": float(np.nanmean(self.second_moment))}


def mean_samples(states: Sequence[TileState]) -> np.ndarray:
    """(T,) mean samples per valid pixel of each state."""
    return np.array([st.samples[st.valid].mean() if st.valid.any() else 0.0 for st in states])


def uniform(source: SampleSource, limits: Limits, depth: int, budgets: np.ndarray,
            tiles: Sequence[int]) -> list[TileState]:
    spb = [max(1, int(round(b / 16 ** depth))) for b in budgets]
    big = Limits(max(limits.max_depth, depth), max(limits.max_spb, max(spb)),
                 limits.max_actions)
    return initial_states(source, big, depth, spb, tiles)


def _energy(st: TileState, key: int) -> float:
    m = st.stats[key].mean @ LUMINANCE
    return float(m[st.valid].sum() * B.block_area(int(B.unpack_key(key)[0])))


def greedy(source: SampleSource, limits: Limits, budgets: np.ndarray, tiles: Sequence[int],
           initial_depth: int = 1) -> list[TileState]:
    """Highest intensity first, to each tile's budget (module docstring)."""
    states = initial_states(source, Limits(limits.max_depth, 1 << 30, 1 << 30), initial_depth,
                            1, tiles)
    phase = [REFINE] * len(states)
    while True:
        acts = []
        for i, st in enumerate(states):
            left = budgets[i] - mean_samples([st])[0]
            keys = st.leaf_keys().tolist()
            order = sorted(keys, key=lambda k: -_energy(st, k))
            pick = None
            for k in order:
                d = int(B.unpack_key(k)[0])
                cost = st.spb[k] * (16 if phase[i] == REFINE else 1)
                if cost > left:
                    continue
                if phase[i] == REFINE and d >= limits.max_depth:
                    continue
                if phase[i] == RESAMPLE and 2 * st.spb[k] > limits.max_spb:
                    continue
                pick = k
                break
            if pick is None and phase[i] == REFINE:
                phase[i] = RESAMPLE
                continue
            if pick is not None:
                acts.append((st, pick, phase[i]))
        if not acts:
            if all(p == RESAMPLE for p in phase):
                break
            continue
        perform(acts, source)
    return states


def score(name: str, model: RModel, source: SampleSource, states: Sequence[TileState],
          truths: Sequence[TileTruth], alpha_max: float = 0.8,
          values: Sequence[np.ndarray] | None = None) -> PartitionScore:
    """Both measures per pixel of ``states`` (``values``: their leaf values, if known)."""
    values = leaf_values(model, source.tiles, states) if values is None else values
    t, p = len(states), source.tiles.pixels
    fe = np.full((t, p), np.nan)
    m2 = np.full((t, p), np.nan)
    for i, (st, v) in enumerate(zip(states, values, strict=True)):
        truth = truths[i]
        keys = st.leaf_keys()
        lum = v @ LUMINANCE  # (P, L)
        e = truth.error(keys, lum)
        fe[i, st.valid] = e[st.valid]
        m2[i] = second_moment(st, lum, truth, alpha_max)
    return PartitionScore(name, float(mean_samples(states).mean()),
                          float(np.mean([st.hierarchy.n_leaves for st in states])), fe, m2)


def second_moment(st: TileState, lum: np.ndarray, truth: TileTruth,
                  alpha_max: float = 0.8) -> np.ndarray:
    """(P,) relative second moment at the best alpha (module docstring); NaN where invalid."""
    d, iu, iv = st.hierarchy.leaves
    areas = B.block_area(d)
    probs = leaf_probabilities(lum, areas, DEFAULT_FLOOR)  # (P, L)
    dens = probs / areas  # density over the square on each leaf
    gd = truth.depth
    n = 1 << (2 * gd)
    # Each GT cell's leaf (leaves are never finer than the GT here).
    f = (1 << (2 * gd)) >> (2 * d)  # cells per leaf side
    cell_leaf = np.zeros((n, n), np.int64)
    for k in range(len(d)):
        cell_leaf[iu[k] * f[k]:(iu[k] + 1) * f[k], iv[k] * f[k]:(iv[k] + 1) * f[k]] = k
    pg = dens[:, cell_leaf]  # (P, n, n)
    g = truth.m1[gd]
    g2 = np.maximum(g * g - truth.se2[gd], 0.0)
    a = 1.0 / (n * n)
    integral = g.sum((1, 2)) * a
    grid = ALPHA_GRID[ALPHA_GRID <= alpha_max + 1e-9]
    best = np.full(st.pixels, np.inf)
    for al in grid:
        best = np.minimum(best, (g2 / (al * pg + (1 - al))).sum((1, 2)) * a)
    ok = st.valid & (integral > 0)
    return np.where(ok, best / np.where(ok, integral, 1.0) ** 2, np.nan)
