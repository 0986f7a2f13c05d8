"""The leaf guiding distribution: chi-square goodness of fit of the sampler against its own pdf,
normalization, edge cases, and agreement of the numpy and Dr.Jit versions."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.directions import blocks as B
from pipeline.directions.guiding import LeafDistribution
from pipeline.directions.hierarchy import Hierarchy
from tests.stats import chi2_pvalue, sidak

N_SAMPLES = 1_000_000
SEEDS = range(8)
ALPHA = sidak(0.01, 2 * len(SEEDS))  # the whole family of chi-square tests at 1 %


def _random_guide(seed: int, pixels: int = 3) -> LeafDistribution:
    rng = np.random.default_rng(seed)
    h = Hierarchy.random(rng, max_depth=5, refinements=int(rng.integers(5, 40)))
    # Heavy-tailed values with exact zeros and a few hot leaves, like radiance.
    vals = rng.lognormal(0.0, 3.0, size=(pixels, h.n_leaves))
    vals[rng.random(vals.shape) < 0.3] = 0.0
    return LeafDistribution(h, vals, floor=0.01)


def _cells(dist: LeafDistribution, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Cell index: leaf * 4 + quadrant of the point inside its leaf (found independently)."""
    k = dist.hierarchy.leaf_of(u, v)
    u0, u1, v0, v1 = B.block_bounds(dist.depth[k], dist.iu[k], dist.iv[k])
    qa = (u >= (u0 + u1) / 2).astype(np.int64)
    qb = (v >= (v0 + v1) / 2).astype(np.int64)
    return 4 * k + 2 * qa + qb


def _chi2_of(dist: LeafDistribution, u, v, probs: np.ndarray) -> float:
    u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
    observed = np.bincount(_cells(dist, u, v), minlength=4 * dist.hierarchy.n_leaves)
    expected = np.repeat(probs / 4, 4) * len(u)
    p, _ = chi2_pvalue(observed, expected)
    return p


@pytest.mark.parametrize("seed", SEEDS)
def test_chi2_numpy_sampler(seed):
    dist = _random_guide(seed)
    rng = np.random.default_rng(100 + seed)
    pixel = seed % dist.pixels
    s = rng.random((3, N_SAMPLES))
    u, v, pdf = dist.sample(s[0], s[1], s[2], pixel)
    assert np.allclose(pdf, dist.pdf(u, v, pixel))
    p = _chi2_of(dist, u, v, dist.probs[pixel])
    assert p > ALPHA, f"p = {p}"


@pytest.mark.parametrize("seed", SEEDS)
def test_chi2_drjit_sampler(mi, seed):
    from pipeline.directions.guiding_dr import LeafDistributionDr

    dist = _random_guide(seed)
    gdr = LeafDistributionDr(dist)
    rng = np.random.default_rng(200 + seed)
    pixel = seed % dist.pixels
    s = rng.random((3, N_SAMPLES)).astype(np.float32)
    uv, pdf = gdr.sample(mi.UInt32(np.full(N_SAMPLES, pixel, np.uint32)), mi.Float(s[0]),
                         mi.Point2f(s[1], s[2]))
    u, v = np.asarray(uv.x), np.asarray(uv.y)
    assert np.all((u >= 0) & (u < 1) & (v >= 0) & (v < 1))
    # Exactly its own pdf; the float64 distribution's up to float32 rounding of the CDF.
    assert np.array_equal(np.asarray(pdf), np.asarray(gdr.pdf(mi.UInt32(pixel), uv)))
    # Rounding the CDF to float32 moves each leaf probability by at most two ulps of 1.
    assert np.abs(gdr.probs - dist.probs).max() < 2.5e-7
    p = _chi2_of(dist, u, v, gdr.probs[pixel])
    assert p > ALPHA, f"p = {p}"


def test_mitsuba_chi2_test_on_square(mi):
    """Mitsuba's own ChiSquareTest over the square; histogram cells aligned with depth-3 blocks so
    its trapezoid integration of the piecewise-constant pdf is exact."""
    from mitsuba.chi2 import ChiSquareTest, PlanarDomain

    from pipeline.directions.guiding_dr import LeafDistributionDr

    rng = np.random.default_rng(7)
    h = Hierarchy.random(rng, max_depth=3, refinements=12)
    dist = LeafDistribution(h, rng.lognormal(0, 2, size=h.n_leaves))
    gdr = LeafDistributionDr(dist)

    def sample(s):
        n = len(s.x)
        uv, _ = gdr.sample(mi.UInt32(np.zeros(n, np.uint32)), s.z, mi.Point2f(s.x, s.y))
        return uv

    def pdf(p):
        return gdr.pdf(mi.UInt32(0), mi.Point2f(p.x, p.y))

    test = ChiSquareTest(domain=PlanarDomain(mi.ScalarBoundingBox2f([0, 0], [1, 1])),
                         sample_func=sample, pdf_func=pdf, sample_dim=3,
                         sample_count=1_000_000, res=64, ires=2, seed=3)
    assert test.run(significance_level=0.01, quiet=True), test.messages


@pytest.mark.parametrize("seed", range(4))
def test_pdf_integrates_to_one(mi, seed):
    from pipeline.directions.guiding_dr import LeafDistributionDr

    dist = _random_guide(seed, pixels=2)
    # The pdf is constant on depth-5 cells: the midpoint rule on the 1024^2 grid is exact.
    g = (np.arange(1024) + 0.5) / 1024
    u, v = (a.ravel() for a in np.meshgrid(g, g, indexing="ij"))
    gdr = LeafDistributionDr(dist)
    for pixel in range(2):
        total = dist.pdf(u, v, pixel).mean()
        assert total == pytest.approx(1.0, abs=1e-4)
        pdr = gdr.pdf(mi.UInt32(pixel), mi.Point2f(u.astype(np.float32), v.astype(np.float32)))
        assert float(np.asarray(pdr, dtype=np.float64).mean()) == pytest.approx(1.0, abs=1e-4)


def test_edge_uniforms_stay_inside_the_leaf():
    dist = _random_guide(11)
    s0 = np.array([0.0, 1e-12, 0.5, np.nextafter(1.0, 0.0)])
    s1 = np.array([0.0, np.nextafter(1.0, 0.0), 1.0, 1.0])
    u, v, pdf = dist.sample(s0, s1, s1[::-1])
    assert np.all((u >= 0) & (u < 1) & (v >= 0) & (v < 1))
    assert np.allclose(pdf, dist.pdf(u, v))
    assert np.all(np.isfinite(pdf)) and np.all(pdf > 0)


def test_degenerate_values():
    h = Hierarchy.random(np.random.default_rng(3), 5, 20)
    zeros = LeafDistribution(h, np.zeros(h.n_leaves))
    assert np.allclose(zeros.probs, h.leaf_areas)  # nothing to guide to: uniform
    bad = np.full(h.n_leaves, np.nan)
    bad[0], bad[1], bad[2] = np.inf, -np.inf, -5.0
    d = LeafDistribution(h, bad)
    assert np.all(np.isfinite(d.probs)) and d.probs.sum() == pytest.approx(1.0)


def test_depth5_pdf_near_1e6(mi):
    from pipeline.directions.guiding_dr import LeafDistributionDr

    h = Hierarchy.uniform(1)
    for d in range(1, 5):
        h.refine(d, 0, 0)
    vals = np.zeros(h.n_leaves)
    hot = int(np.flatnonzero(h.leaves[0] == 5)[0])
    vals[hot] = 1.0
    dist = LeafDistribution(h, vals, floor=0.01)
    expected = (1 / 1.01 + 0.01 / 1.01 * 2.0**-20) / 2.0**-20
    u0, _, v0, _ = B.block_bounds(5, h.leaves[1][hot], h.leaves[2][hot])
    assert dist.pdf(np.array([u0]), np.array([v0]))[0] == pytest.approx(expected, rel=1e-9)
    gdr = LeafDistributionDr(dist)
    uv, pdf = gdr.sample(mi.UInt32(0), mi.Float(0.5), mi.Point2f(0.5, 0.5))
    assert float(pdf[0]) == pytest.approx(expected, rel=1e-5) and np.isfinite(float(pdf[0]))
