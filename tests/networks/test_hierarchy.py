"""Hierarchy layout, block statistics and whole-hierarchy reconstruction (paper sections 4-6)."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.directions import blocks as B
from pipeline.directions.hierarchy import Hierarchy
from pipeline.networks.blockstats import LeafSamples, child_stats
from pipeline.networks.coverage import covered_fraction
from pipeline.networks.hierarchy import reconstruct_hierarchy
from pipeline.networks.layout import HierarchyLayout
from pipeline.networks.rnet import make_r_network
from tests.networks.helpers import DEVICES, TINY

H, W = 3, 2
P = H * W


def _deep_hierarchy(rng: np.random.Generator, refinements: int) -> Hierarchy:
    """Random refinements plus one chain down to depth 5: leaves at depths 1 to 5."""
    h = Hierarchy.random(rng, max_depth=5, refinements=refinements)
    while h.max_depth < 5:
        d, iu, iv = h.leaves
        k = int(np.argmax(d))
        h.refine(int(d[k]), int(iu[k]), int(iv[k]))
    return h


def _samples(rng: np.random.Generator, h: Hierarchy, empty: float = 0.0) -> LeafSamples:
    n = h.n_leaves
    count = rng.integers(1, 5, size=(P, n)).astype(np.float32)
    count[rng.random((P, n)) < empty] = 0
    return LeafSamples(mean=rng.gamma(1.0, 2.0, size=(P, n, 3)).astype(np.float32),
                       var=rng.random((P, n)).astype(np.float32), count=count)


class Identity:
    """A stand-in R-network that returns its input means; counts and checks its calls."""

    def __init__(self) -> None:
        self.calls: list[tuple[int, bool]] = []

    def __call__(self, g, r, wrap):
        assert g.shape[0] == r.shape[0] == wrap.shape[0] and r.shape[1:] == (16, 4, H, W)
        assert bool(wrap.all()) or not bool(wrap.any())  # one depth per call
        self.calls.append((r.shape[0], bool(wrap[0])))
        return r[:, :, :3]


def _brute_block_mean(h: Hierarchy, s: LeafSamples, d: int, iu: int, iv: int) -> np.ndarray:
    """Area-weighted mean of the leaves with samples inside a block, per pixel (P, 3)."""
    ld, lu, lv = h.leaves
    inside = B.contains(d, iu, iv, ld, lu, lv)
    w = B.block_area(ld)[None, :] * inside[None, :] * (s.count > 0)
    return (w[..., None] * s.mean).sum(1) / np.maximum(w.sum(1), 1e-30)[:, None]


@pytest.fixture
def tiles():
    rng = np.random.default_rng(0)
    hs = [_deep_hierarchy(rng, k) for k in (3, 12, 25)]
    return hs, [_samples(rng, h) for h in hs]


def test_layout_indexes_every_block_once(tiles):
    hs, _ = tiles
    lay = HierarchyLayout.build(hs)
    n = sum(len(h.internal[0]) for h in hs)
    assert lay.nodes == n and lay.entries == 16 * n and lay.depths == 5
    assert np.all(np.diff(lay.node_depth) >= 0)  # sorted by depth: a depth is one slice
    # Every child entry is exactly one leaf or one non-root internal node.
    owners = np.concatenate([lay.leaf_child, lay.node_child[lay.node_child >= 0]])
    assert np.array_equal(np.sort(owners), np.arange(lay.entries))
    assert (lay.node_child == -1).sum() == len(hs)
    for t, h in enumerate(hs):
        nodes = lay.tile_nodes[t]
        assert (lay.node_tile[nodes] == t).all()
        assert np.array_equal(lay.node_depth[nodes], h.internal[0])
        # The child entry of each leaf is slot 4 a + b of its parent node.
        d, iu, iv = h.leaves
        entry = lay.leaf_child[lay.tile_leaves(t)]
        pd, piu, piv = h.internal
        parent = {int(k): int(nodes[i]) for i, k in enumerate(B.block_key(pd, piu, piv))}
        qd, qu, qv = B.parent(d, iu, iv)
        want = np.array([parent[int(k)] for k in B.block_key(qd, qu, qv)]) * 16 \
            + (iu % 4) * 4 + iv % 4
        assert np.array_equal(entry, want)


def test_block_stats_are_area_weighted_means_and_total_variance():
    rng = np.random.default_rng(1)
    h = Hierarchy.uniform(1)
    h.refine(1, 0, 0)
    h.refine(2, 1, 2)  # block (1, 0, 0) now holds 15 depth-2 and 16 depth-3 leaves
    n = 4
    raw = rng.normal(size=(P, h.n_leaves, n, 3)) * rng.gamma(1.0, 1.0, size=(1, h.n_leaves, 1, 1))
    s = LeafSamples(mean=raw.mean(2), var=raw.var(2).mean(-1), count=np.full((P, h.n_leaves), n))
    lay = HierarchyLayout.build([h])
    st = child_stats(lay, [s], dtype=torch.float64)
    entry = lay.node_child[lay.tile_nodes[0][1]]  # the node (1, 0, 0)
    assert np.allclose(st.mean[:, entry], _brute_block_mean(h, s, 1, 0, 0))
    # Pool samples with weights = leaf area / samples: the variance of that weighted population.
    ld, lu, lv = h.leaves
    inside = B.contains(1, 0, 0, ld, lu, lv)
    wts = np.repeat(B.block_area(ld)[inside] / n, n)
    pooled = raw[:, inside].reshape(P, -1, 3)
    mu = (wts[None, :, None] * pooled).sum(1) / wts.sum()
    var = (wts[None, :, None] * (pooled - mu[:, None]) ** 2).sum(1) / wts.sum()
    assert np.allclose(st.var[:, entry], var.mean(-1))
    assert np.allclose(st.count[:, entry], n * inside.sum())
    assert np.allclose(st.coverage.numpy(), 1.0)


@pytest.mark.parametrize("device", DEVICES)
def test_identity_network_returns_the_leaf_sample_means(tiles, device):
    hs, ss = tiles
    g = torch.randn(len(hs), 7, H, W, device=device)
    net = Identity()
    rec = reconstruct_hierarchy(net, g, hs, ss)
    # One call per depth with internal nodes (0..4), all tiles batched; wrap only at the roots.
    lay = rec.layout
    assert [c[0] for c in net.calls] == [int(np.diff(lay.depth_start)[d]) for d in range(5)]
    assert [c[1] for c in net.calls] == [True, False, False, False, False]
    assert rec.values.shape == (P, lay.entries, 3) and rec.values.device == g.device
    for t, (h, s) in enumerate(zip(hs, ss, strict=True)):
        leaves = rec.leaf_values(t)
        assert leaves.shape == (P, h.n_leaves, 3)
        assert np.allclose(leaves.cpu().numpy(), s.mean, rtol=1e-6)
        nodes = rec.node_values(t).cpu().numpy()
        assert nodes.shape == (P, len(h.internal[0]), 3)
        for i, (d, iu, iv) in enumerate(zip(*h.internal, strict=True)):
            assert np.allclose(nodes[:, i], _brute_block_mean(h, s, d, iu, iv), rtol=1e-5)


def test_empty_children_take_the_parent_value():
    rng = np.random.default_rng(2)
    hs = [_deep_hierarchy(rng, 10) for _ in range(2)]
    ss = [_samples(rng, h, empty=0.3) for h in hs]
    g = torch.zeros(2, 7, H, W)
    filled = reconstruct_hierarchy(Identity(), g, hs, ss)
    zeros = reconstruct_hierarchy(Identity(), g, hs, ss, fill_empty=False)
    for t, (h, s) in enumerate(zip(hs, ss, strict=True)):
        d, iu, iv = h.leaves
        pd, pu, pv = B.parent(d, iu, iv)
        keys = B.block_key(*h.internal)
        row = {int(k): i for i, k in enumerate(keys)}
        parent_val = filled.node_values(t).numpy()[:, [row[int(k)] for k in B.block_key(pd, pu,
                                                                                           pv)]]
        empty = s.count == 0
        got = filled.leaf_values(t).numpy()
        # Identity passes inputs through: an empty leaf shows what it was given as input.
        want = np.where(empty[..., None], np.where((d > 1)[None, :, None], parent_val, 0), s.mean)
        assert np.allclose(got, want, rtol=1e-5, atol=1e-6)
        assert np.allclose(zeros.leaf_values(t).numpy(),
                           np.where(empty[..., None], 0, s.mean), rtol=1e-6)


def test_chunked_calls_and_a_real_network_agree(tiles):
    hs, ss = tiles
    torch.manual_seed(0)
    net = make_r_network(TINY, "image-direction", 5)
    g = torch.randn(len(hs), 5, H, W)
    with torch.no_grad():
        one = reconstruct_hierarchy(net, g, hs, ss)
        chunked = reconstruct_hierarchy(net, g, hs, ss, max_nodes_per_call=2)
        alone = reconstruct_hierarchy(net, g[1:2], hs[1:2], ss[1:2])
    assert torch.allclose(one.values, chunked.values, atol=1e-5)
    assert torch.allclose(one.leaf_values(1), alone.leaf_values(0), atol=1e-5)


def test_encode_and_decode_are_applied_with_the_tile_index(tiles):
    hs, ss = tiles
    scale = torch.tensor([1.0, 10.0, 100.0])
    seen = []

    def encode(mean, var, count, tile):
        seen.append(tile.clone())
        return torch.cat([torch.log1p(mean / scale[tile, None, None, None, None]), var], 2)

    def decode(out, tile):
        return torch.expm1(out) * scale[tile, None, None, None, None]

    rec = reconstruct_hierarchy(Identity(), torch.zeros(3, 2, H, W), hs, ss, encode=encode,
                                decode=decode)
    assert torch.equal(torch.cat(seen), torch.as_tensor(rec.layout.node_tile))
    for t, s in enumerate(ss):
        assert np.allclose(rec.leaf_values(t).numpy(), s.mean, rtol=1e-4)


def test_children_below_the_pixels_surface_are_multiplied_by_their_coverage(tiles):
    """With each pixel's normal in the tile frame, every block's value is the unmasked value
    times the fraction of it above the pixel's surface: 0 for a pixel facing away."""
    hs, ss = tiles
    rng = np.random.default_rng(5)
    n = rng.normal(size=(len(hs), 3, H, W))
    n[:, 2] = np.abs(n[:, 2])
    n[0, :, 0, 0] = (0.0, 0.0, -1.0)  # tile 0's first pixel faces away from its tile
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    normals = torch.as_tensor(n, dtype=torch.float32)
    g = torch.zeros(len(hs), 2, H, W)
    plain = reconstruct_hierarchy(Identity(), g, hs, ss, fill_empty=False)
    masked = reconstruct_hierarchy(Identity(), g, hs, ss, fill_empty=False, normals=normals)
    for t, h in enumerate(hs):
        d, iu, iv = h.leaves
        cover = covered_fraction(n[t].transpose(1, 2, 0).reshape(P, 3), d, iu, iv)
        want = plain.leaf_values(t).numpy() * cover[..., None]
        got = masked.leaf_values(t).numpy()
        assert np.allclose(got, want, rtol=1e-4, atol=1e-6), np.abs(got - want).max()
    assert masked.leaf_values(0)[0].abs().max() == 0
    assert (masked.values < plain.values - 1e-6).any()  # some pixel is tilted: it changes
    with pytest.raises(ValueError, match="normals"):
        reconstruct_hierarchy(Identity(), g, hs, ss, normals=normals[:, :, :1])


def test_mismatched_inputs_are_refused(tiles):
    hs, ss = tiles
    with pytest.raises(ValueError, match="tiles"):
        reconstruct_hierarchy(Identity(), torch.zeros(2, 2, H, W), hs, ss)
    with pytest.raises(ValueError, match="tile 1"):
        reconstruct_hierarchy(Identity(), torch.zeros(3, 2, H, W), hs, [ss[0], ss[0], ss[2]])
    with pytest.raises(ValueError, match="pixels"):
        reconstruct_hierarchy(Identity(), torch.zeros(3, 2, W, W), hs, ss)


def test_a_trained_network_runs_on_whole_hierarchies_through_its_input_encoding(tiles):
    # The path train_q and eval take: linear leaf samples in, radiance out, scale-equivariant
    # (the encoding divides by the tile's scale and the decoding multiplies it back).
    import numpy as np

    from pipeline.networks.inputs import INPUTS, Normalization, RadianceReconstructor, linear_encode

    hs, ss = tiles
    torch.manual_seed(0)
    net = make_r_network(TINY, "image-direction", *INPUTS["extended"])
    rec = RadianceReconstructor(net, Normalization(np.zeros(32, np.float32),
                                                   np.ones(32, np.float32)), "extended")
    g = torch.randn(len(hs), 32, H, W, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        out = reconstruct_hierarchy(rec, g, hs, ss, encode=linear_encode).values
        brighter = [LeafSamples(s.mean * 1e4, s.var * 1e8, s.count) for s in ss]
        g2 = g.clone()
        g2[:, 24:26] *= 1e4  # the radiance gradients scale with the radiance
        out2 = reconstruct_hierarchy(rec, g2, hs, brighter, encode=linear_encode).values
    assert torch.isfinite(out).all() and (out >= 0).all() and out.abs().sum() > 0
    torch.testing.assert_close(out2, out * 1e4, rtol=3e-3, atol=1e-2)  # float32


def test_a_prior_shrinks_every_child_toward_its_own_samples():
    """With ``prior_samples`` each block's value is (n0 x + n m) / (n0 + n) of the network's
    value x and its samples' mean m and count n; an empty child keeps x."""
    rng = np.random.default_rng(4)
    hs = [_deep_hierarchy(rng, k) for k in (3, 12, 25)]
    ss = [_samples(rng, h, empty=0.3) for h in hs]
    torch.manual_seed(3)
    net = make_r_network(TINY, "image-direction", 5)
    g = torch.randn(len(hs), 5, H, W)
    with torch.no_grad():
        plain = reconstruct_hierarchy(net, g, hs, ss, fill_empty=False)
        shrunk = reconstruct_hierarchy(net, g, hs, ss, fill_empty=False, prior_samples=4.0)
    n = plain.stats.count[..., None]
    want = (4.0 * plain.values + n * plain.stats.mean) / (4.0 + n)
    assert torch.allclose(shrunk.values, want, atol=1e-5)
    assert (n == 0).any() and torch.equal(shrunk.values[(n == 0).expand_as(want)],
                                          plain.values[(n == 0).expand_as(want)])
