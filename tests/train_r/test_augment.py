"""Augmentations keep inputs, targets and levels of an example consistent with each other."""

from __future__ import annotations

import numpy as np

from pipeline.train_r.augment import DARK_LOG10, augment, dark_stripe


def _batch(rng: np.random.Generator, n: int = 6, h: int = 12, w: int = 10) -> dict:
    """Examples whose inputs encode their targets exactly: means log1p(target), variance
    log1p(level^2), level = the target's mean over children and channels."""
    t = rng.uniform(0.1, 5.0, (n, 16, 3, h, w)).astype(np.float32)
    r = np.zeros((n, 16, 5, h, w), np.float32)
    r[:, :, :3] = np.log1p(t)
    r[:, :, 3] = np.log1p(t.mean(2) ** 2)
    r[:, :, 4] = np.log1p(rng.integers(0, 4, (n, 1, h, w)))  # a count map, the same per child
    return {"counts": np.expm1(r[:, 0, 4]),
            "g": rng.normal(size=(n, 32, h, w)).astype(np.float32), "r": r, "target": t,
            "coverage": np.ones((n, 16, h, w), np.float32),
            "mask": np.ones((n, h, w), bool), "tiles": np.zeros((n, h, w), np.int16),
            "reference": t.mean((1, 2)),
            "wrap": np.zeros(n, bool)}


def test_flips_permutations_and_dark_stripes_keep_every_map_consistent():
    b = _batch(np.random.default_rng(0))
    a = augment(b, np.random.default_rng(1), dark=1.0)
    t = a["target"].astype(np.float64)
    np.testing.assert_allclose(np.expm1(a["r"][:, :, :3].astype(np.float64)), t, rtol=1e-4,
                               atol=1e-6)
    np.testing.assert_allclose(np.expm1(a["r"][:, :, 3].astype(np.float64)), t.mean(2) ** 2,
                               rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(a["reference"], t.mean((1, 2)), rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(a["counts"], np.expm1(a["r"][:, 0, 4]), rtol=1e-5)  # flipped too
    assert not np.shares_memory(a["target"], b["target"])
    np.testing.assert_array_equal(b["target"], _batch(np.random.default_rng(0))["target"])


def test_a_dark_stripe_scales_one_line_of_pixels_by_one_factor():
    b = _batch(np.random.default_rng(2), n=1, h=25, w=25)
    plain = augment(b, np.random.default_rng(3), dark=0.0)
    dark = augment(b, np.random.default_rng(3), dark=1.0)  # same flips, then the stripe
    ratio = dark["target"] / plain["target"]
    changed = ~np.isclose(ratio, 1.0)
    k = np.unique(np.round(ratio[changed], 5))
    assert changed.any() and len(k) == 1
    lg = abs(np.log10(k[0]))
    assert -DARK_LOG10[1] * 0.999 <= lg <= -DARK_LOG10[0] * 1.001
    region = changed[0, 0]
    assert (changed == region).all()  # every child and channel of a stripe pixel
    assert 0 < region.mean() < 0.5
    np.testing.assert_array_equal(dark["g"], plain["g"])  # geometry is left as it is


def test_dark_stripes_are_lines_of_the_drawn_width():
    rng = np.random.default_rng(4)
    sizes = [dark_stripe((25, 25), rng).sum() for _ in range(200)]
    assert np.median(sizes) > 10  # a 1-5 pixel wide line through a 25-pixel crop
    assert max(sizes) < 25 * 25 / 2


def test_stripes_darken_and_brighten_with_equal_odds():
    # A one-sided stripe taught the network that a pixel is darker than its neighbours more
    # often than it is: the field came out dark. The factor's log is symmetric about 0.
    b = _batch(np.random.default_rng(5), n=1, h=25, w=25)
    logs = []
    for seed in range(200):
        plain = augment(b, np.random.default_rng(seed), dark=0.0)
        dark = augment(b, np.random.default_rng(seed), dark=1.0)
        ratio = dark["target"] / plain["target"]
        changed = ~np.isclose(ratio, 1.0)
        if changed.any():
            logs.append(float(np.log10(ratio[changed][0])))
    logs = np.array(logs)
    assert len(logs) > 150
    assert 0.35 < (logs > 0).mean() < 0.65
    assert abs(logs.mean()) < 0.25  # a one-sided stripe has mean log10 k = -1.5
