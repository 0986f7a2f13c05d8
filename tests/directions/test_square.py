"""The square <-> direction map: round trips, the cosine Jacobian, edge cases, sampling."""

from __future__ import annotations

import math

import numpy as np

from pipeline.directions.square import (
    ONE_MINUS_EPS,
    local_to_square,
    square_to_local,
)


def test_round_trip_square_float32_and_float64():
    rng = np.random.default_rng(1)
    for dtype in (np.float32, np.float64):
        u = rng.random(200_000).astype(dtype)
        v = rng.random(200_000).astype(dtype)
        u2, v2, ok = local_to_square(*square_to_local(u, v))
        assert ok.all()
        assert np.abs(u2 - u).max() < 1e-5
        dv = np.abs(v2 - v)
        dv = np.minimum(dv, 1 - dv)  # v wraps
        assert dv.max() < 1e-5


def test_round_trip_direction():
    rng = np.random.default_rng(2)
    d = rng.normal(size=(100_000, 3))
    d[:, 2] = np.abs(d[:, 2]) + 1e-3
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    x, y, z = square_to_local(*local_to_square(d[:, 0], d[:, 1], d[:, 2])[:2])
    assert np.abs(np.stack([x, y, z], -1) - d).max() < 1e-5


def test_cosine_measure_jacobian_is_one():
    # |d(omega)/d(u, v)| * cos(theta) / pi == 1: the map is area-preserving for the cosine measure.
    rng = np.random.default_rng(3)
    u = rng.uniform(1e-3, 1 - 1e-3, 20_000)
    v = rng.random(20_000)
    h = 1e-6
    def d(a, b):
        return np.stack(square_to_local(a, b), -1)

    p = d(u, v)
    du = (d(u + h, v) - d(u - h, v)) / (2 * h)
    dv = (d(u, v + h) - d(u, v - h)) / (2 * h)
    jac = np.linalg.norm(np.cross(du, dv), axis=1) * p[:, 2] / math.pi
    assert np.abs(jac - 1).max() < 1e-4


def test_edges():
    # u = 0 is the pole, whatever v is.
    x, y, z = square_to_local(np.zeros(5), np.linspace(0, 1, 5))
    assert np.allclose(z, 1) and np.allclose(x, 0) and np.allclose(y, 0)
    # u -> 1 is grazing: finite, unit length, z >= 0.
    x, y, z = square_to_local(np.array([1.0, ONE_MINUS_EPS, 1 + 1e-7]), np.array([0.3, 0.3, 0.3]))
    assert np.all(np.isfinite(z)) and np.all(z >= 0)
    assert np.allclose(x * x + y * y + z * z, 1)
    # v wraps to [0, 1): tiny negative azimuths land just below 1, never on 1.
    for y0 in (-0.0, -1e-12, -1e-30):
        _, vv, ok = local_to_square(np.float32(1.0), np.float32(y0), np.float32(0.5))
        assert 0.0 <= vv < 1.0 and ok
    _, vv, _ = local_to_square(np.array([1.0], np.float32), np.array([-1e-9], np.float32),
                               np.array([0.1], np.float32))
    assert vv[0] < 1.0
    # Below the horizon is flagged invalid, the horizon itself too.
    _, _, ok = local_to_square(np.array([0.0, 1.0]), np.array([0.0, 0.0]), np.array([-1.0, 0.0]))
    assert not ok.any()


def test_drjit_matches_numpy(mi):
    import drjit as dr

    rng = np.random.default_rng(4)
    u = rng.random(10_000).astype(np.float32)
    v = rng.random(10_000).astype(np.float32)
    xd, yd, zd = square_to_local(mi.Float(u), mi.Float(v))
    xn, yn, zn = square_to_local(u, v)
    for a, b in ((xd, xn), (yd, yn), (zd, zn)):
        assert np.abs(np.asarray(a) - b).max() < 1e-6
    ud, vd, okd = local_to_square(xd, yd, zd)
    un, vn, _ = local_to_square(xn, yn, zn)
    assert dr.all(okd)
    assert np.abs(np.asarray(ud) - un).max() < 1e-6
    dv = np.abs(np.asarray(vd) - vn)
    assert np.minimum(dv, 1 - dv).max() < 1e-6


def test_uniform_square_is_cosine_weighted_chi2(mi):
    """Uniform (u, v) mapped to directions follows cos(theta)/pi (Mitsuba's chi-square test)."""
    import drjit as dr
    from mitsuba.chi2 import ChiSquareTest, SphericalDomain

    def sample(s):
        return mi.Vector3f(*square_to_local(s.x, s.y))

    def pdf(w):
        return dr.select(w.z > 0, w.z / math.pi, 0.0)

    test = ChiSquareTest(domain=SphericalDomain(), sample_func=sample, pdf_func=pdf,
                         sample_dim=2, sample_count=1_000_000, res=64, ires=16, seed=5)
    assert test.run(significance_level=0.01, quiet=True), test.messages


def test_mitsuba_cosine_warp_is_uniform_in_square(mi):
    """mitsuba.warp.square_to_cosine_hemisphere samples land uniformly in (u, v): same measure."""
    rng = np.random.default_rng(6)
    s = mi.Point2f(rng.random(400_000).astype(np.float32), rng.random(400_000).astype(np.float32))
    w = mi.warp.square_to_cosine_hemisphere(s)
    u, v, ok = local_to_square(w.x, w.y, w.z)
    u, v = np.asarray(u), np.asarray(v)
    hist, _, _ = np.histogram2d(u, v, bins=8, range=[[0, 1], [0, 1]])
    expected = len(u) / 64
    chi2 = ((hist - expected) ** 2 / expected).sum()
    # 63 degrees of freedom: the 0.999 quantile is about 103.4.
    assert chi2 < 103.4, chi2
