"""Statistical test helpers shared by the test suite (chi-square with pooling, z-tests)."""

from __future__ import annotations

import math

import numpy as np


def chi2_pvalue(observed: np.ndarray, expected: np.ndarray) -> tuple[float, int]:
    """Pearson chi-square p-value with Mitsuba's pooling of cells expecting fewer than 5 counts.

    Cells are sorted by expected count first (as mitsuba.chi2.ChiSquareTest does). A sample in a
    cell of expected count zero is an immediate failure (p = 0).
    """
    from pipeline.render.variant import init_mitsuba

    mi = init_mitsuba("llvm_ad_rgb")  # the test suite's variant (a no-op once it is set)
    observed = np.asarray(observed, dtype=np.float64).ravel()
    expected = np.asarray(expected, dtype=np.float64).ravel()
    if np.any((expected == 0) & (observed > 0)):
        return 0.0, 0
    order = np.argsort(expected, kind="stable")
    stat, dof, _, _ = mi.math.chi2(mi.Float64(observed[order]), mi.Float64(expected[order]), 5)
    if dof < 1:
        raise ValueError("too few degrees of freedom for a chi-square test")
    return float(1.0 - mi.math_py.rlgamma(dof / 2, stat / 2)), int(dof)


def sidak(alpha: float, tests: int) -> float:
    """Per-test significance so that ``tests`` independent tests together have level ``alpha``."""
    return 1.0 - (1.0 - alpha) ** (1.0 / tests)


def two_sided_p(z: np.ndarray) -> np.ndarray:
    """Two-sided normal p-values of z-scores."""
    z = np.abs(np.asarray(z, dtype=np.float64))
    return np.vectorize(lambda x: math.erfc(x / math.sqrt(2.0)))(z)


def block_z(a: np.ndarray, b: np.ndarray, block: int) -> np.ndarray:
    """z-scores of the per-block, per-channel means of two stacks (K, H, W, C) of independent
    renders (blocks of ``block`` x ``block`` pixels; a block with no variance in either is 0
    where the means agree, inf where they differ)."""
    def stats(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        k, h, w, c = x.shape
        m = x.reshape(k, h // block, block, w // block, block, c).mean(axis=(2, 4))
        m = m.reshape(k, -1)
        return m.mean(0), m.var(0, ddof=1) / k

    (ma, va), (mb, vb) = stats(np.asarray(a)), stats(np.asarray(b))
    se = np.sqrt(va + vb)
    return np.where(se > 0, (ma - mb) / np.where(se > 0, se, 1.0),
                    np.where(ma == mb, 0.0, np.inf))


def block_z_passes(z: np.ndarray, alpha: float = 0.01) -> bool:
    """All block z-scores finite and none significant at family-wise level ``alpha``."""
    return bool(np.all(np.isfinite(z)) and two_sided_p(z).min() > sidak(alpha, z.size))
