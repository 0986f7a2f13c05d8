"""The blend head (networks.blend): a convex, scale-free per-child blend that can learn when the
samples are worth more than the network, stored with the weights, applied by the hierarchy."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.networks import io
from pipeline.networks.blend import BlendHead
from pipeline.networks.hierarchy import reconstruct_hierarchy
from pipeline.networks.inputs import (
    INPUTS,
    Normalization,
    RadianceReconstructor,
    encode_children,
    linear_encode,
)
from pipeline.networks.rnet import make_r_network
from tests.networks.helpers import TINY
from tests.networks.test_hierarchy import H, W, _deep_hierarchy, _samples


def _encoded(mean: torch.Tensor, var: torch.Tensor, count: torch.Tensor) -> torch.Tensor:
    """(B, 16, 5, H, W) encoded children at scale 1 from (B, 16, C, H, W) statistics."""
    m = mean.permute(0, 3, 4, 1, 2)
    r = encode_children(m, var[:, :, 0].permute(0, 2, 3, 1),
                        count[:, :, 0].permute(0, 2, 3, 1), torch.ones(m.shape[:3]))
    return r.permute(0, 3, 4, 1, 2)


def _random(seed: int, b: int = 3, h: int = 4, w: int = 5):
    g = torch.Generator().manual_seed(seed)
    x = torch.rand(b, 16, 3, h, w, generator=g) * 4
    mean = torch.rand(b, 16, 3, h, w, generator=g) * 4
    var = torch.rand(b, 16, 1, h, w, generator=g)
    count = torch.randint(0, 9, (b, 16, 1, h, w), generator=g).float()
    return x, mean, var, count


def test_the_blend_is_convex_per_child_and_keeps_the_network_where_there_are_no_samples():
    torch.manual_seed(0)
    head = BlendHead(8)
    for p in head.parameters():  # weights spread over (0, 1), not only near the start's
        torch.nn.init.normal_(p, 0, 0.5)
    x, mean, var, count = _random(1)
    r = _encoded(mean, var, count)
    with torch.no_grad():
        w = head.weight(x, r)
        y = head(x, r)
    empty = count == 0
    assert empty.any() and torch.equal(w[empty], torch.zeros_like(w[empty]))
    assert ((w >= 0) & (w <= 1)).all() and w[~empty].max() - w[~empty].min() > 0.1
    torch.testing.assert_close(y, (1 - w) * x + w * mean, rtol=1e-5, atol=1e-5)
    lo, hi = torch.minimum(x, mean), torch.maximum(x, mean)
    assert ((y >= lo - 1e-5) & (y <= hi + 1e-5)).all()


def test_a_head_learns_to_trust_many_samples_and_distrust_one():
    # The network is off by a fixed 50 %; a child's mean of n samples has noise 1/sqrt(n).
    # The best weight grows with n (0.2 at n = 1, 0.94 at 64): the head must learn that from
    # the count feature alone.
    torch.manual_seed(0)
    head = BlendHead(8, context=False)
    opt = torch.optim.Adam(head.parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(2)
    for _ in range(300):
        truth = torch.rand(8, 16, 1, 2, 2, generator=g) + 0.5
        n = 2.0 ** torch.randint(0, 7, (8, 16, 1, 2, 2), generator=g).float()
        noise = torch.randn(8, 16, 1, 2, 2, generator=g) / n.sqrt()
        mean = (truth * (1 + noise)).clamp(min=0).expand(-1, -1, 3, -1, -1)
        x = (1.5 * truth).expand(-1, -1, 3, -1, -1)
        r = _encoded(mean, torch.zeros_like(n), n)
        loss = ((head(x, r) - truth) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    one = torch.ones(1, 16, 1, 1, 1)
    with torch.no_grad():
        w = [float(head.weight(1.5 * one.expand(-1, -1, 3, -1, -1),
                               _encoded(one.expand(-1, -1, 3, -1, -1), torch.zeros_like(one),
                                        one * n)).mean()) for n in (1.0, 64.0)]
    assert w[1] > 0.9 and w[0] < w[1] - 0.1


def test_the_context_features_are_the_pixels_and_the_examples_disagreement():
    from pipeline.networks.blend import CHILD_FEATURES, blend_features

    x, mean, var, count = _random(5, b=2, h=3, w=3)
    r = _encoded(mean, var, count)
    f = blend_features(x, r)
    pix, ex = f[:, :, CHILD_FEATURES], f[:, :, CHILD_FEATURES + 1]
    assert torch.equal(pix, pix[:, :1].expand_as(pix))  # one value per pixel
    assert torch.equal(ex, ex[:, :1, :1, :1].expand_as(ex))  # one value per example
    assert pix.std() > 0 and ex[0, 0, 0, 0] != ex[1, 0, 0, 0]
    assert torch.equal(f[:, :, :CHILD_FEATURES], blend_features(x, r, context=False))
    # The samples of one pixel move its own context and the example's, no other pixel's.
    mean2 = mean.clone()
    mean2[0, :, :, 0, 0] *= 10
    f2 = blend_features(x, _encoded(mean2, var, count))
    moved = (f2[:, :, CHILD_FEATURES] != pix)
    assert moved[0, :, 0, 0].all() and moved.sum() == 16
    assert (f2[0, :, CHILD_FEATURES + 1] != ex[0]).all()
    assert torch.equal(f2[1], f[1])


def _fit(head: BlendHead, steps: int, seed: int) -> float:
    """Trains ``head`` on examples whose network is exact or 2x off (one or the other per
    example) against 4 noisy samples per child; the last 50 steps' mean squared error."""
    opt = torch.optim.Adam(head.parameters(), lr=1e-2)
    g = torch.Generator().manual_seed(seed)
    losses = []
    for _ in range(steps):
        truth = torch.rand(16, 16, 1, 3, 3, generator=g) + 0.5
        off = 1 + (torch.rand(16, 1, 1, 1, 1, generator=g) < 0.5).float()
        n = torch.full_like(truth, 4.0)
        mean = (truth * (1 + 0.6 * torch.randn(truth.shape, generator=g))).clamp(min=0)
        x = (truth * off).expand(-1, -1, 3, -1, -1)
        r = _encoded(mean.expand(-1, -1, 3, -1, -1), torch.zeros_like(n), n)
        loss = ((head(x, r) - truth) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(float(loss.detach()))
    return float(np.mean(losses[-50:]))


def test_the_context_tells_a_network_that_is_off_on_the_whole_example_from_noisy_samples():
    # Per child, a sample 2x the network's value is as likely noise as the network's error;
    # over the example's 144 children it is not. Only the head with context can weigh the
    # samples by example.
    torch.manual_seed(0)
    with_context = _fit(BlendHead(16, context=True), 400, 6)
    torch.manual_seed(0)
    without = _fit(BlendHead(16, context=False), 400, 6)
    assert with_context < 0.8 * without


def test_refine_is_scale_free_and_the_identity_without_a_head():
    torch.manual_seed(0)
    net = make_r_network(TINY, "image-direction", *INPUTS["extended"])
    norm = Normalization(np.zeros(32, np.float32), np.ones(32, np.float32))
    x, mean, var, count = _random(3)
    stats = torch.cat([mean, var, count], 2)
    assert RadianceReconstructor(net, norm, "extended").refine(x, stats) is x
    rec = RadianceReconstructor(net, norm, "extended", blend=BlendHead(8))
    with torch.no_grad():
        a = rec.refine(x, stats)
        b = rec.refine(x * 1e4, torch.cat([mean * 1e4, var * 1e8, count], 2))
    assert not torch.allclose(a, x)
    torch.testing.assert_close(b, a * 1e4, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("use_safetensors", [True, False], ids=["safetensors", "torch"])
def test_a_blend_head_travels_with_the_weights(tmp_path, use_safetensors):
    torch.manual_seed(0)
    net = make_r_network(TINY, "image-direction", 3, 4)
    head = BlendHead(8)
    torch.nn.init.normal_(head.mlp[-1].weight)
    io.save_weights(tmp_path / "with", net, {"a": 1}, use_safetensors, blend=head)
    io.save_weights(tmp_path / "without", net, {"a": 1}, use_safetensors)
    loaded, meta = io.load_weights(tmp_path / "with")  # the network loads strictly as before
    assert meta["blend"] == {"hidden": 8, "context": True} and meta["a"] == 1
    assert all(torch.equal(a, b) for a, b in zip(net.state_dict().values(),
                                                 loaded.state_dict().values(), strict=True))
    back = io.load_blend(tmp_path / "with")
    x, mean, var, count = _random(4)
    r = _encoded(mean, var, count)
    with torch.no_grad():
        assert torch.equal(head.eval()(x, r), back(x, r))
    assert io.load_blend(tmp_path / "without") is None
    with pytest.raises(ValueError, match="reserved"):
        io.save_weights(tmp_path / "x", net, {"blend": 1})


def test_the_hierarchy_applies_refine_to_every_depth():
    rng = np.random.default_rng(5)
    hs = [_deep_hierarchy(rng, k) for k in (3, 12, 25)]
    ss = [_samples(rng, h, empty=0.3) for h in hs]
    torch.manual_seed(0)
    net = make_r_network(TINY, "image-direction", *INPUTS["extended"])
    norm = Normalization(np.zeros(32, np.float32), np.ones(32, np.float32))
    rec = RadianceReconstructor(net, norm, "extended", blend=BlendHead(8))
    g = torch.randn(len(hs), 32, H, W, generator=torch.Generator().manual_seed(1))
    seen = []

    def refine(values, r):
        seen.append(r.shape[2])
        return rec.refine(values, r)

    with torch.no_grad():
        plain = reconstruct_hierarchy(rec, g, hs, ss, encode=linear_encode, fill_empty=False)
        blended = reconstruct_hierarchy(rec, g, hs, ss, encode=linear_encode, fill_empty=False,
                                        refine=refine)
    assert len(seen) == plain.layout.depths and set(seen) == {5}
    st = plain.stats
    # Each child moved toward its own samples' mean, and not at all where it has none.
    d_plain = (plain.values - st.mean).abs()
    d_blend = (blended.values - st.mean).abs()
    has = (st.count > 0)[..., None].expand_as(d_plain)
    assert (d_blend[has] <= d_plain[has] + 1e-4).all() and (d_blend[has] < d_plain[has]).any()
    assert (~has).any()
    torch.testing.assert_close(blended.values[~has], plain.values[~has])
