"""Shrinking the network's values toward the children's sample means (networks.shrink)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.networks.shrink import shrink


def test_the_prior_is_worth_n0_samples():
    x = np.full((2, 16, 3, 1, 1), 4.0)
    m = np.full_like(x, 1.0)
    n = np.array([0.0, 12.0])[:, None, None, None, None] * np.ones((2, 16, 1, 1, 1))
    out = shrink(x, m, n, 4.0)
    assert np.allclose(out[0], 4.0)  # no samples: the network's value
    assert np.allclose(out[1], (4 * 4.0 + 12 * 1.0) / 16)
    assert shrink(x, m, n, None) is x
    many = shrink(x, m, np.full_like(n, 1e9), 4.0)
    assert np.allclose(many, 1.0, atol=1e-7)  # many samples: their mean


def test_torch_and_numpy_agree_and_a_bad_prior_is_refused():
    rng = np.random.default_rng(0)
    x, m = rng.random((3, 16, 3, 2, 2)), rng.random((3, 16, 3, 2, 2))
    n = rng.integers(0, 9, (3, 16, 1, 2, 2)).astype(np.float64)
    got = shrink(torch.as_tensor(x), torch.as_tensor(m), torch.as_tensor(n), 2.0)
    assert np.allclose(got.numpy(), shrink(x, m, n, 2.0))
    for bad in (0.0, -1.0):
        with pytest.raises(ValueError, match="prior_samples"):
            shrink(x, m, n, bad)


def test_shrinking_is_unbiased_where_both_estimates_are():
    # Both the network's value and the sample mean estimate the child's mean: so does the
    # blend, whatever the counts.
    rng = np.random.default_rng(1)
    truth = 2.5
    n = rng.integers(1, 17, 200_000).astype(np.float64)
    m = truth + rng.normal(size=n.size) / np.sqrt(n)
    x = truth + 0.3 * rng.normal(size=n.size)
    out = shrink(x, m, n, 8.0)
    assert abs(out.mean() - truth) < 5 * out.std() / np.sqrt(n.size)
    assert ((out - truth) ** 2).mean() < min(((x - truth) ** 2).mean(), ((m - truth) ** 2).mean())
