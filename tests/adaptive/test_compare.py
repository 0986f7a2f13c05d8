"""The guiding measure of Fig. 10 (the relative second moment) and the partitions at equal
samples."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.adaptive import Limits, SampleSource, TileState, crop_tiles
from pipeline.adaptive.compare import greedy, mean_samples, second_moment, uniform
from pipeline.adaptive.tiles import crop_scene
from pipeline.adaptive.truth import truth_from_cells
from pipeline.directions import blocks as B
from pipeline.directions.hierarchy import Hierarchy
from pipeline.render.tracer import IncidentRadianceTracer


def _state(p: int, depth: int) -> TileState:
    st = TileState(0, p, np.ones(p, bool), Limits(4, 16, 10))
    st.hierarchy = Hierarchy.uniform(depth)
    return st


def test_second_moment_bounds_and_ordering():
    rng = np.random.default_rng(0)
    p = 5
    cells = rng.gamma(0.3, 1.0, size=(p, 16, 16))  # peaky fields
    truth = truth_from_cells(cells, np.zeros_like(cells), np.ones(p, bool))
    st = _state(p, 2)
    d, iu, iv = st.hierarchy.leaves
    exact = truth.m1[2][:, iu, iv]  # the GT's own depth-2 block means
    flat = np.ones_like(exact)
    good = second_moment(st, exact, truth)
    none = second_moment(st, flat, truth)
    cosine = (cells ** 2).mean((1, 2)) / cells.mean((1, 2)) ** 2  # alpha = 0
    assert np.all(good >= 1 - 1e-9)  # Cauchy-Schwarz: never below a perfect guide
    np.testing.assert_allclose(none, cosine, rtol=1e-9)  # a flat guide is cosine sampling
    assert np.all(good < none)
    # A perfect guide at the GT's resolution: alpha_max bounds the gain.
    st4 = _state(p, 2)
    assert np.all(second_moment(st4, exact, truth, alpha_max=0.0) == pytest.approx(cosine))


def test_uniform_and_greedy_spend_the_budget(mi, tiny_groundtruth):
    m, _, crops = tiny_groundtruth
    tiles = crop_tiles(crops[0], m.hierarchy.tile_size)
    tracer = IncidentRadianceTracer(mi.load_file(str(crop_scene(crops[0]))), 3, 1 << 18)
    src = SampleSource(tracer, tiles, 4)
    lim = Limits(2, 4, 10)
    budgets = np.array([80.0, 300.0])
    u1 = uniform(src, lim, 1, budgets, [0, 1])
    assert [st.spb[int(st.leaf_keys()[0])] for st in u1] == [5, 19]
    u2 = uniform(src, lim, 2, budgets, [0, 1])
    assert all(st.hierarchy.n_leaves == 256 for st in u2)
    np.testing.assert_array_equal(mean_samples(u2), [256, 256])  # at least 1 per block
    gr = greedy(src, lim, budgets, [0, 1])
    spent = mean_samples(gr)
    assert np.all(spent <= budgets) and np.all(spent > budgets - 16 * 4)
    for st in gr:
        assert st.hierarchy.max_depth <= 2 and max(st.spb.values()) <= 4
        # Highest intensity first: the refined depth-1 blocks are the brightest ones.
        refined = [k for k, a in st.history if a == 1 and B.unpack_key(k)[0] == 1]
        assert refined
