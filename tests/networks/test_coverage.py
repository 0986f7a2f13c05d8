"""The covered fraction of a block (the part above a pixel's own surface) against Monte Carlo,
and its exact cases."""

from __future__ import annotations

import numpy as np

from pipeline.directions.blocks import block_bounds
from pipeline.directions.square import square_to_local
from pipeline.networks.coverage import covered_fraction


def _monte_carlo(n: np.ndarray, d: np.ndarray, iu: np.ndarray, iv: np.ndarray,
                 rng: np.random.Generator, samples: int = 20000) -> np.ndarray:
    u0, u1, v0, v1 = block_bounds(d, iu, iv)
    s = rng.random((len(n), samples, 2))
    x, y, z = square_to_local(u0[:, None] + (u1 - u0)[:, None] * s[..., 0],
                              v0[:, None] + (v1 - v0)[:, None] * s[..., 1])
    return ((x * n[:, 0, None] + y * n[:, 1, None] + z * n[:, 2, None]) > 0).mean(1)


def test_covered_fraction_matches_monte_carlo():
    rng = np.random.default_rng(3)
    n = rng.normal(size=(200, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    d = rng.integers(0, 3, 200)
    iu, iv = rng.integers(0, 4 ** d), rng.integers(0, 4 ** d)
    mc = _monte_carlo(n, d, iu, iv, rng)  # standard error <= 0.0036
    fine = covered_fraction(n, d[:, None], iu[:, None], iv[:, None], azimuths=64)[:, 0]
    assert np.abs(fine - mc).max() < 0.02
    coarse = covered_fraction(n, d[:, None], iu[:, None], iv[:, None])[:, 0]
    assert np.abs(coarse - mc).max() < 0.06 and np.abs(coarse - mc).mean() < 0.01
    # Wrong on purpose (the sign of the normal flipped): far off, so the check can fail.
    assert np.abs(covered_fraction(-n, d[:, None], iu[:, None], iv[:, None])[:, 0] - mc
                  ).mean() > 0.3


def test_exact_cases():
    d, iu, iv = np.ones(16, int), np.arange(16) // 4, np.arange(16) % 4  # the depth-1 blocks
    assert np.all(covered_fraction(np.array([0.0, 0.0, 1.0]), d, iu, iv) == 1)
    assert np.all(covered_fraction(np.array([0.0, 0.0, -1.0]), d, iu, iv) == 0)
    assert np.all(covered_fraction(np.zeros(3), d, iu, iv) == 1)  # padding: no mask
    # A normal in the tile's horizon: exactly half of the square (x > 0) is above it.
    half = covered_fraction(np.array([1.0, 0.0, 0.0]), d, iu, iv, azimuths=256)
    assert abs(float(half.mean()) - 0.5) < 1e-3
    # Broadcasting: (P, 3) normals against (P, K, 16) blocks.
    n = np.array([[[0.0, 0.0, 1.0]], [[0.0, 0.0, -1.0]]])  # (2, 1, 3)
    out = covered_fraction(n, np.broadcast_to(d, (2, 3, 16)), np.broadcast_to(iu, (2, 3, 16)),
                           np.broadcast_to(iv, (2, 3, 16)))
    assert out.shape == (2, 3, 16) and out[0].min() == 1 and out[1].max() == 0


def _covered_by_angles(normal, depth, iu, iv, azimuths=16):
    """The docstring's construction with the angles themselves (atan2, sin^2)."""
    from pipeline.directions.blocks import block_bounds

    n = np.asarray(normal, np.float64)
    u0, u1, v0, v1 = block_bounds(depth, iu, iv)
    k = (np.arange(azimuths) + 0.5) / azimuths
    phi = 2.0 * np.pi * (v0[..., None] + (v1 - v0)[..., None] * k)
    nx, ny, nz = (n[..., i, None, None] for i in range(3))
    a = nx * np.cos(phi) + ny * np.sin(phi)
    beta = np.arctan2(a, np.broadcast_to(nz, a.shape))
    lo = np.maximum(np.sin(np.clip(beta - np.pi / 2, 0.0, np.pi / 2)) ** 2, u0[..., None])
    hi = np.minimum(np.sin(np.clip(beta + np.pi / 2, 0.0, np.pi / 2)) ** 2, u1[..., None])
    frac = (np.maximum(hi - lo, 0.0) / (u1 - u0)[..., None]).mean(-1)
    return np.where((np.abs(n).sum(-1) == 0)[..., None], 1.0, np.clip(frac, 0.0, 1.0))


def test_the_angle_free_form_is_the_angle_construction():
    rng = np.random.default_rng(5)
    n = rng.normal(size=(400, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    edge = np.array([[0, 0, 1], [0, 0, -1], [1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0],
                     [0.6, 0, -0.8], [-0.6, 0, 0.8], [0, 0, 0]], float)
    n = np.concatenate([n, edge])
    d = np.array([1, 2, 2, 3])
    iu, iv = np.array([0, 3, 15, 40]), np.array([2, 0, 9, 63])
    got = covered_fraction(n, d, iu, iv)
    want = _covered_by_angles(n, d, iu, iv)
    np.testing.assert_allclose(got, want, atol=1e-6)
