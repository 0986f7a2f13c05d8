"""Algorithm 2 on real tiles: the heap takes the most valuable action first, the limits hold,
tiles stop when nothing is worth doing, and stopped pixels get no more samples.

The Q-values come from a stated rule (``RuleQ``) instead of a trained network, so each property
can be checked against what the rule implies; the tracing and the states are the real ones."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.adaptive import Limits, SampleSource, crop_tiles
from pipeline.adaptive.algorithm2 import QModel, adaptive_sampling
from pipeline.adaptive.tiles import crop_scene
from pipeline.directions import blocks as B
from pipeline.imaging import LUMINANCE
from pipeline.manifest.schema import QNetworkConfig
from pipeline.networks import Normalization
from pipeline.networks.qnet import QNetwork


class RuleQ(QModel):
    """Refine is worth the block's mean luminance times its area, resample ``resample`` times
    that; pixels listed in ``dull`` are worth ``dull_value``."""

    def __init__(self, resample=0.1, dull=(), dull_value=0.0):
        super().__init__(torch.nn.Identity(), Normalization(np.zeros(26), np.ones(26)))
        self.resample, self.dull, self.dull_value = resample, dull, dull_value
        self.calls = []

    def values(self, tiles, blocks, geometry=None):
        self.calls.append(len(blocks))
        out = []
        for st, k in blocks:
            e = st.stats[k].mean @ LUMINANCE * float(B.block_area(int(B.unpack_key(k)[0])))
            v = np.stack([self.resample * e, e], 1)
            v[list(self.dull) if isinstance(self.dull, tuple | list) else self.dull] = (
                self.dull_value)
            out.append(v)
        return out


@pytest.fixture(scope="module")
def source_factory(mi, tiny_groundtruth):
    m, _, crops = tiny_groundtruth
    tiles = crop_tiles(crops[1], m.hierarchy.tile_size)
    from pipeline.render.tracer import IncidentRadianceTracer

    tracer = IncidentRadianceTracer(mi.load_file(str(crop_scene(crops[1]))), 3, 1 << 18)
    return lambda seed=1: SampleSource(tracer, tiles, seed)


def test_most_valuable_first_within_limits(source_factory):
    src = source_factory()
    lim = Limits(max_depth=2, max_spb=4, max_actions=5)
    tiles = [t for t in range(src.tiles.tiles) if src.tiles.valid[t].any()]
    q = RuleQ()
    res = adaptive_sampling(src, q, lim, tiles=tiles)
    assert len(res.states) == len(tiles) and res.steps == 5
    # The first action of each tile: the most valuable of the initial state (the same seed
    # traces the same initial samples).
    from pipeline.adaptive.state import initial_states

    init = initial_states(source_factory(), lim, 1, 1, tiles)
    for st, st0 in zip(res.states, init, strict=True):
        assert st.actions == 5 and st.hierarchy.max_depth <= 2
        assert max(st.spb.values()) <= 4
        # Refine is worth 10 x resample under this rule: only refines are taken.
        assert [a for _, a in st.history] == [1] * 5
        live = st0.valid.astype(float)
        keys = st0.leaf_keys().tolist()
        best = max(keys, key=lambda k: (st0.stats[k].mean @ LUMINANCE) @ live)
        assert st.history[0][0] == best
    # One Q call for the initial blocks, then one per step (the changed blocks only), but
    # none after the last step (no tile could use them).
    assert q.calls[0] == 16 * len(tiles) and len(q.calls) == 5
    assert all(c == 16 * len(tiles) for c in q.calls[1:])
    assert res.trace_seconds > 0


def test_tiles_stop_when_nothing_is_worth_doing(source_factory):
    src = source_factory(2)
    res = adaptive_sampling(src, RuleQ(resample=-1, dull=slice(None), dull_value=-1.0),
                            Limits(2, 4, 50), tiles=[0])
    assert res.steps == 0 and res.states[0].actions == 0


def test_stopped_pixels_get_no_new_samples(source_factory):
    src = source_factory(3)
    dull = [0, 1, 2]
    res = adaptive_sampling(src, RuleQ(dull=dull, dull_value=0.0), Limits(2, 4, 3),
                            stop_fraction=1e-12, tiles=[0])
    st = res.states[0]
    assert st.actions == 3 and not st.live[dull].any()
    ok = [i for i in range(st.pixels) if i not in dull and st.valid[i]]
    assert np.all(st.samples[dull] == 16 * st.valid[dull])  # the initial samples only
    assert np.all(st.samples[ok] == 16 + 3 * 16)


def test_with_a_q_network(source_factory, untrained_rmodel):
    """A real (untrained) Q-network drives it through the same code path; with the R-network
    it returns every leaf's reconstruction and the samples drawn."""
    torch.manual_seed(0)
    net = QNetwork(QNetworkConfig(conv_layers=1, conv_kernels=4, fc_widths=[4]), 36).eval()
    q = QModel(net, Normalization(np.zeros(26, np.float32), np.ones(26, np.float32)))
    res = adaptive_sampling(source_factory(4), q, Limits(2, 4, 4), tiles=[0, 1],
                            rmodel=untrained_rmodel)
    assert q.seconds > 0 and all(st.actions <= 4 for st in res.states)
    assert res.r_seconds > 0 and res.samples.shape == (2, 36)
    for st, rec in zip(res.states, res.reconstruction, strict=True):
        assert rec.shape == (36, st.hierarchy.n_leaves, 3) and np.all(np.isfinite(rec))
    for st, vals in zip(res.states, res.values, strict=True):
        leaves = set(st.leaf_keys().tolist())
        # Every leaf's values, but for the blocks of a last action under the limit.
        assert set(vals) <= leaves
        if st.actions < 4:
            assert set(vals) == leaves


def test_k_actions_a_step_on_distinct_leaves(source_factory):
    """With k actions a step each tile takes its k best actions on k distinct leaves, from
    the Q-values of the step before, and the limits still hold."""
    src = source_factory(5)
    lim = Limits(max_depth=2, max_spb=4, max_actions=7)
    tiles = [t for t in range(src.tiles.tiles) if src.tiles.valid[t].any()]
    q = RuleQ()
    res = adaptive_sampling(src, q, lim, tiles=tiles, actions_per_step=3)
    assert res.steps == 3  # 3 + 3 + 1 actions
    from pipeline.adaptive.state import initial_states

    init = initial_states(source_factory(5), lim, 1, 1, tiles)
    for st, st0 in zip(res.states, init, strict=True):
        assert st.actions == 7
        first = [k for k, _ in st.history[:3]]
        assert len(set(first)) == 3
        live = st0.valid.astype(float)
        ranked = sorted(st0.leaf_keys().tolist(),
                        key=lambda k: -(st0.stats[k].mean @ LUMINANCE) @ live)
        assert first == ranked[:3]  # the best three of the initial state, best first


def test_a_block_below_its_share_of_the_irradiance_gets_no_samples(source_factory):
    """The paper's per-block stop: at a pixel, a block judged on at least
    ``BLOCK_STOP_SAMPLES`` samples that carries less than ``block_stop`` of the pixel's
    estimated irradiance is not sampled again; the others are, and so is every block that has
    fewer samples (one sample that missed the light would otherwise end it)."""
    from pipeline.adaptive.state import BLOCK_STOP_SAMPLES, initial_states

    lim = Limits(max_depth=2, max_spb=2 * BLOCK_STOP_SAMPLES, max_actions=1)
    for spb, judged in ((BLOCK_STOP_SAMPLES, True), (BLOCK_STOP_SAMPLES // 2, False)):
        st0 = initial_states(source_factory(6), lim, 1, spb, [0])[0]
        res = adaptive_sampling(source_factory(6), RuleQ(resample=10.0), lim, block_stop=0.05,
                                states=initial_states(source_factory(6), lim, 1, spb, [0]))
        st = res.states[0]
        (key, action), = st.history
        assert action == 0
        share = st0.share(key)
        low = st0.valid & (share < 0.05)
        high = st0.valid & (share >= 0.05)
        assert low.any() and high.any()
        before = st0.stats[key].drawn
        assert np.all(st.stats[key].drawn[high] == 2 * before[high])
        assert np.all(st.stats[key].drawn[low] == (1 if judged else 2) * before[low])


def test_the_tiles_share_of_the_first_layer_gives_the_whole_networks_values(source_factory):
    """QModel computes the first layer's G part once per tile; its values are the network's
    on the full block features."""
    from pipeline.adaptive.qfeatures import block_features
    from pipeline.adaptive.state import initial_states
    from pipeline.networks.qnet import decode_q

    torch.manual_seed(1)
    net = QNetwork(QNetworkConfig(conv_layers=2, conv_kernels=6, fc_widths=[5]), 36).eval()
    rng = np.random.default_rng(0)
    norm = Normalization(rng.normal(size=26).astype(np.float32),
                         rng.uniform(0.5, 2, size=26).astype(np.float32))
    q = QModel(net, norm, max_batch=5)
    src = source_factory(7)
    sts = initial_states(src, Limits(2, 4, 4), 1, 1, [0, 1])
    blocks = [(st, int(k)) for st in sts for k in st.leaf_keys().tolist()]
    got = np.stack(q.values(src.tiles, blocks))
    with torch.no_grad():
        y = decode_q(net(block_features(src.tiles, blocks, norm))).double().numpy()
    area = B.block_area(np.array([B.unpack_key(k)[0] for _, k in blocks]))
    want = y.reshape(len(blocks), 2, -1).transpose(0, 2, 1) * area[:, None, None]
    np.testing.assert_allclose(got, want, rtol=1e-4, atol=1e-7)
