"""The tile state and its two actions on a real crop: statistics, limits, determinism, and the
on-demand samples' unbiasedness against the GT (a z-test)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.adaptive import REFINE, RESAMPLE, Limits, SampleSource, crop_tiles
from pipeline.adaptive.state import initial_states, perform
from pipeline.adaptive.tiles import crop_scene
from pipeline.adaptive.truth import tile_truth
from pipeline.directions import blocks as B
from pipeline.groundtruth import open_crop
from pipeline.imaging import LUMINANCE
from pipeline.networks.blockstats import LeafSamples, child_stats
from pipeline.networks.layout import HierarchyLayout
from pipeline.render.tracer import IncidentRadianceTracer


@pytest.fixture(scope="module")
def setup(mi, tiny_groundtruth):
    m, _, crops = tiny_groundtruth
    tiles = crop_tiles(crops[0], m.hierarchy.tile_size)
    scene = mi.load_file(str(crop_scene(crops[0])))
    tracer = IncidentRadianceTracer(scene, m.render.max_depth - 1, 1 << 18)
    return m, crops[0], tiles, tracer


def _source(setup, seed=1):
    _, _, tiles, tracer = setup
    return SampleSource(tracer, tiles, seed)


def test_initial_state_and_actions(setup):
    src = _source(setup)
    lim = Limits(max_depth=2, max_spb=4, max_actions=10)
    st = initial_states(src, lim, 1, 1, [0])[0]
    v = st.valid
    assert st.hierarchy.n_leaves == 16 and st.spb == {int(k): 1 for k in st.leaf_keys()}
    assert np.all(st.samples[v] == 16) and np.all(st.samples[~v] == 0)
    keys = st.leaf_keys()
    a, b = int(keys[0]), int(keys[5])
    perform([(st, a, RESAMPLE), (st, b, REFINE)], src)
    assert st.spb[a] == 2 and b not in st.spb and st.hierarchy.n_leaves == 31
    kids = B.block_key(*B.children(*B.unpack_key(b))).tolist()
    assert all(st.spb[k] == 1 for k in kids)
    assert np.all(st.stats[a].drawn[v] == 2) and np.all(st.samples[v] == 16 + 1 + 16)
    assert st.actions == 2 and st.history == [(a, RESAMPLE), (b, REFINE)]
    # Limits: a child at max depth cannot be refined; 4 samples cannot double past 4.
    assert st.valid_actions(kids[0]) == (True, False)
    with pytest.raises(ValueError, match="maximum depth"):
        perform([(st, kids[0], REFINE)], src)
    perform([(st, a, RESAMPLE)], src)
    assert st.spb[a] == 4 and st.valid_actions(a) == (False, True)
    with pytest.raises(ValueError, match="passes the limit"):
        perform([(st, a, RESAMPLE)], src)


def test_internal_statistics_match_blockstats(setup):
    """Every internal block's mean is the area-weighted mean of the leaves' (blockstats)."""
    src = _source(setup, 2)
    st = initial_states(src, Limits(2, 4, 10), 1, 1, [0])[0]
    keys = st.leaf_keys()
    perform([(st, int(keys[3]), REFINE), (st, int(keys[7]), RESAMPLE)], src)
    leaves = st.leaf_keys().tolist()
    samples = LeafSamples(np.stack([st.stats[k].mean for k in leaves], 1),
                          np.stack([st.stats[k].var for k in leaves], 1),
                          np.stack([st.stats[k].drawn for k in leaves], 1))
    layout = HierarchyLayout.build([st.hierarchy])
    ref = child_stats(layout, [samples], dtype=torch.float64)
    for node, child in zip(layout.tile_nodes[0], layout.node_child[layout.tile_nodes[0]],
                           strict=True):
        if child < 0:
            continue  # the root has no entry of its own
        d, iu, iv = layout.node_depth[node], layout.node_iu[node], layout.node_iv[node]
        mine = st.stats[int(B.block_key(d, iu, iv))]
        ok = st.valid
        np.testing.assert_allclose(mine.mean[ok], ref.mean[ok, child].numpy(), rtol=1e-9)
        np.testing.assert_allclose(mine.var[ok], ref.var[ok, child].numpy(), rtol=1e-7,
                                   atol=1e-12)


def test_same_seed_same_samples_and_copies_are_independent(setup):
    lim = Limits(2, 4, 10)
    one = initial_states(_source(setup, 9), lim, 1, 1, [0])[0]
    two = initial_states(_source(setup, 9), lim, 1, 1, [0])[0]
    k = int(one.leaf_keys()[2])
    np.testing.assert_array_equal(one.stats[k].mean, two.stats[k].mean)
    src = _source(setup, 3)
    base = initial_states(src, lim, 1, 1, [0])[0]
    before = base.stats[k].mean.copy()
    c = base.copy()
    perform([(c, k, RESAMPLE), (c, int(c.leaf_keys()[0]), REFINE)], src)
    np.testing.assert_array_equal(base.stats[k].mean, before)
    assert base.spb[k] == 1 and base.hierarchy.n_leaves == 16 and c.hierarchy.n_leaves == 31


def test_on_demand_samples_are_unbiased_against_the_gt(setup):
    """The tile-averaged luminance mean of many on-demand samples of each depth-1 block agrees
    with the GT's block mean within their joint standard error (|z| < 4 for every block)."""
    _, crop_folder, tiles, _ = setup
    src = _source(setup, 11)
    lim = Limits(1, 64, 100)
    st = initial_states(src, lim, 1, 64, [0])[0]
    truth = tile_truth(open_crop(crop_folder), tiles.crop_index[0])
    ok = st.valid & truth.valid
    keys = st.leaf_keys()
    zs = []
    for k in keys.tolist():
        s = st.stats[k]
        d, iu, iv = (int(x) for x in B.unpack_key(k))
        lum = s.mean @ LUMINANCE
        # Per pixel: the variance of the mean of 64 samples (luminance variance ~ RGB average).
        se_s = np.sqrt((s.var[ok] / s.drawn[ok]).sum()) / ok.sum()
        gt = truth.m1[1][ok, iu, iv]
        se_gt = np.sqrt((truth.se2[1][ok, iu, iv] / 16).sum()) / ok.sum()  # 16 cells a block
        z = (lum[ok].mean() - gt.mean()) / np.hypot(se_s, se_gt + 1e-12)
        zs.append(z)
    zs = np.asarray(zs)
    assert np.all(np.abs(zs) < 4), zs
