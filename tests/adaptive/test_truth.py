"""The block error against the GT: the block-statistics form equals the cell-by-cell sum, and
removing the GT's noise variance makes it unbiased for the noiseless error."""

from __future__ import annotations

import numpy as np

from pipeline.adaptive.truth import truth_from_cells
from pipeline.directions import blocks as B


def _cells_error(cells, level, keys, values, depth):
    n = 1 << (2 * depth)
    out = np.zeros(cells.shape[0])
    d, iu, iv = B.unpack_key(np.asarray(keys))
    for k in range(len(d)):
        f = n >> (2 * int(d[k]))
        blk = cells[:, iu[k] * f:(iu[k] + 1) * f, iv[k] * f:(iv[k] + 1) * f]
        out += ((values[:, k, None, None] - blk) ** 2).sum((1, 2)) / (n * n)
    return out / level ** 2


def test_block_form_equals_the_cell_sum():
    rng = np.random.default_rng(0)
    p = 7
    cells = rng.gamma(0.5, 2.0, size=(p, 16, 16))
    truth = truth_from_cells(cells, np.zeros_like(cells), np.ones(p, bool))
    keys = B.block_key(np.array([1, 2, 2, 2]), np.array([0, 4, 5, 7]), np.array([3, 1, 1, 8]))
    values = rng.gamma(1.0, 1.0, size=(p, 4))
    np.testing.assert_allclose(truth.error(keys, values),
                               _cells_error(cells, truth.level, keys, values, 2), rtol=1e-10)


def test_noise_removed_error_is_unbiased():
    """Over many noisy GT draws, the mean error equals the error against the noiseless cells;
    the uncorrected squared error is off by the noise variance."""
    rng = np.random.default_rng(1)
    p, draws = 3, 4000
    clean = rng.gamma(2.0, 1.0, size=(p, 4, 4))
    se = 0.5 * clean
    keys = B.block_key(np.array([1]), np.array([1]), np.array([2]))
    values = np.full((p, 1), 1.3)
    ref = truth_from_cells(clean, np.zeros_like(clean), np.ones(p, bool))
    exact = ref.error(keys, values) * ref.level ** 2
    got, raw = [], []
    for _ in range(draws):
        noisy = clean + se * rng.standard_normal(clean.shape)
        t = truth_from_cells(noisy, se, np.ones(p, bool))
        got.append(t.error(keys, values) * t.level ** 2)
        t0 = truth_from_cells(noisy, np.zeros_like(se), np.ones(p, bool))
        raw.append(t0.error(keys, values) * t0.level ** 2)
    got, raw = np.asarray(got), np.asarray(raw)
    z = (got.mean(0) - exact) / (got.std(0) / np.sqrt(draws))
    assert np.all(np.abs(z) < 4), z
    assert np.all(raw.mean(0) > exact + 5 * raw.std(0) / np.sqrt(draws))


def test_black_tile_is_not_scored_and_invalid_pixels_are_zero():
    cells = np.zeros((4, 4, 4))
    t = truth_from_cells(cells, cells, np.ones(4, bool))
    keys = B.block_key(np.array([1]), np.array([0]), np.array([0]))
    assert np.all(t.error(keys, np.ones((4, 1))) == 0) and not t.valid.any()
    cells = np.ones((4, 4, 4))
    t = truth_from_cells(cells, 0 * cells, np.array([True, False, True, True]))
    e = t.error(keys, np.full((4, 1), 2.0))
    assert e[1] == 0 and np.all(e[[0, 2, 3]] > 0)
