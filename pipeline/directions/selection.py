"""The per-pixel selection probability of a guide (DESIGN.md section 7): the argmin over a grid
of the estimated second moment of one-sample MIS between the BSDF and the guide.

Shared by the evaluation's pilots (``eval.pilot``) and the learned guide (``adaptive.guide``):
both estimate the moments from directions drawn by a few sampling techniques at once, combined
by the balance heuristic.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

ALPHA_GRID = np.round(np.arange(0.0, 0.951, 0.05), 2)
"""The candidate selection probabilities."""


class AlphaChoice(NamedTuple):
    """What ``choose_alpha`` decided per pixel, and the second moments it decided from."""

    alpha: np.ndarray
    """(C,) float32 selection probabilities."""
    gain: np.ndarray
    """(C,) M2(alpha) / M2(0)."""
    m2_0: np.ndarray
    """(C,) estimated second moment with BSDF sampling alone."""
    m2: np.ndarray
    """(C,) estimated second moment at the chosen alpha."""
    mean: np.ndarray
    """(C,) estimated integral of ``g`` (the same for every alpha)."""


def choose_alpha(g: np.ndarray, denom: np.ndarray, p_bsdf: np.ndarray, p_guide: np.ndarray,
                 alpha_max: float, delta: np.ndarray | None = None, *, z: float = 0.0,
                 groups: np.ndarray | None = None) -> AlphaChoice:
    """Per-pixel argmin of the estimated second moment over ``ALPHA_GRID`` (<= alpha_max).

    Inputs (C, S) over all pilot samples of each pixel (uniform and BSDF-sampled): the integrand
    ``g``, the balance-heuristic denominator ``denom = N_u q + N_b p_bsdf``, and the BSDF's and
    the guide's solid-angle densities; ``delta`` (C,) is the second moment of the BSDF's delta
    lobes (guiding leaves it 1 / (1 - alpha) larger).

    **Shrinkage** (``z > 0``): the change ``M2(alpha) - M2(0)`` is a sum of per-sample terms,
    whose standard error comes from their spread within each sampling technique (``groups``
    (S,): the technique of each column; default one). The rule minimizes the upper bound
    ``M2(alpha) - M2(0) + z * se``, so alpha leaves 0 only where the pilot shows a gain beyond
    its own noise: a few lucky samples (or one unlucky missing one) do not buy a large alpha.
    """
    grid = ALPHA_GRID[ALPHA_GRID <= alpha_max + 1e-9]
    g2 = np.where(denom > 0, g * g / np.where(denom > 0, denom, 1.0), 0.0)
    d2 = np.zeros(g.shape[0]) if delta is None else np.asarray(delta, np.float64)
    groups = np.zeros(g.shape[1], np.int64) if groups is None else np.asarray(groups)
    labels = [groups == k for k in np.unique(groups)]

    def terms(a: float) -> np.ndarray:
        p = a * p_guide + (1.0 - a) * p_bsdf
        return np.where(p > 0, g2 / np.where(p > 0, p, 1.0), np.where(g2 > 0, np.inf, 0.0))

    t0 = terms(0.0)
    m2 = np.empty((g.shape[0], len(grid)))
    score = np.empty_like(m2)
    for j, a in enumerate(grid):  # a handful of candidates, each vectorized over all samples
        t = t0 if j == 0 else terms(a)
        m2[:, j] = t.sum(axis=1) + d2 / (1.0 - a)
        score[:, j] = m2[:, j]
        if z > 0 and j > 0:
            with np.errstate(invalid="ignore"):
                d = t - t0
                var = sum(m.sum() * d[:, m].var(axis=1, ddof=1) for m in labels if m.sum() > 1)
            score[:, j] += z * np.sqrt(np.nan_to_num(var, nan=np.inf))
    best = np.argmin(score, axis=1)  # ties (e.g. nothing to gain): the first, alpha = 0
    m0 = m2[:, 0]
    mb = m2[np.arange(len(best)), best]
    gain = np.where(m0 > 0, mb / np.where(m0 > 0, m0, 1.0), 1.0)
    mean = np.where(denom > 0, g / np.where(denom > 0, denom, 1.0), 0.0).sum(axis=1)
    return AlphaChoice(grid[best].astype(np.float32), gain, m0, mb, mean)
