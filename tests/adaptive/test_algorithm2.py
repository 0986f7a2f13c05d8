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
    # One Q call for the initial blocks, then one per step (the changed blocks only).
    assert q.calls[0] == 16 * len(tiles) and len(q.calls) == 6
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
    assert set(res.values[0]) == set(res.states[0].leaf_keys().tolist())
