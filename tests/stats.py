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
