"""The conserving output (networks.conserve): the children's mean is the kernel's integral, the
kernel sees only geometry, and a bright lobe keeps its energy over many sample draws."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from pipeline.manifest.schema import RNetworkConfig
from pipeline.networks.conserve import MIN_COVER, conserve, parent_integral, spread_fireflies
from pipeline.networks.rnet import R_KINDS, make_r_network

CFG = RNetworkConfig(image_layers=2, image_kernels=8, image_kernel_size=3, block_features=3,
                     direction_layers=2, direction_kernels=6, direction_kernel_size=3,
                     integral_kernel=5, integral_layers=2, integral_kernels=8)


def _encoded(means: np.ndarray, c: int = 5) -> torch.Tensor:
    """(B, 16, c, H, W) inputs whose channels 0-2 are ``log1p`` of the child means."""
    r = np.zeros(means.shape[:2] + (c,) + means.shape[3:], np.float32)
    r[:, :, :3] = np.log1p(means)
    return torch.as_tensor(r)


@pytest.mark.parametrize("kind", R_KINDS)
def test_the_childrens_mean_is_the_kernels_integral_whatever_the_shape(kind):
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    net = make_r_network(CFG, kind, 6, 5)
    for p in net.parameters():  # any weights: the identity holds for all of them
        p.data.normal_(0, 0.3)
    means = rng.exponential(1.0, (2, 16, 3, 6, 7))
    r = _encoded(means)
    g = torch.randn(2, 6, 6, 7)
    cover = torch.as_tensor(rng.uniform(0.3, 1.0, (2, 16, 6, 7)), dtype=torch.float32)
    out = net(g, r, torch.tensor([True, False]), cover, None)
    assert torch.isfinite(out).all() and (out >= 0).all()
    logits = net.kernel(g)
    want = parent_integral(torch.as_tensor(means, dtype=torch.float32).mean(1), cover.mean(1),
                           torch.ones(2, 6, 7, dtype=torch.bool), logits, CFG.integral_kernel)
    torch.testing.assert_close(out.mean(1), want, rtol=1e-4, atol=1e-6)


def test_the_kernel_sees_no_radiance():
    # The radiance gradients (G channels 24-25) and the children come from the samples: the
    # kernel's weights must not depend on them, or they would correlate with the noise.
    torch.manual_seed(1)
    net = make_r_network(CFG, "image-direction", 28, 5)
    g = torch.randn(1, 28, 5, 5)
    g2 = g.clone()
    g2[:, 24:26] = torch.randn(1, 2, 5, 5) * 10
    torch.testing.assert_close(net.kernel(g), net.kernel(g2))
    g3 = g.clone()
    g3[:, 0, 2, 2] += 1.0  # a bilateral kernel sees differences, so change one pixel
    assert not torch.allclose(net.kernel(g), net.kernel(g3))
    # The samples' count (the sampling plan, not their values) may set the bandwidths: once
    # the per-pixel part has learned anything, 1 and 16 samples a block give other kernels.
    net.kernel.out.weight.data.normal_(0, 0.3)
    one, many = torch.full((1, 5, 5), 1 / 16), torch.full((1, 5, 5), 1.0)
    assert not torch.allclose(net.kernel(g, one), net.kernel(g, many))


def test_the_untrained_bandwidths_scale_with_the_samples_a_child_holds():
    torch.manual_seed(2)
    net = make_r_network(CFG.model_copy(update={"count_exponent": 0.5}), "image-direction",
                         6, 5)
    g = torch.randn(1, 6, 5, 5)
    one, many = torch.full((1, 5, 5), 1.0), torch.full((1, 5, 5), 16.0)
    torch.testing.assert_close(net.kernel.bandwidths(g, many), 4.0 * net.kernel.bandwidths(g, one))
    # 1 sample a child is the reference: the bandwidths are the manifest's start there.
    torch.testing.assert_close(net.kernel.bandwidths(g, one), net.kernel.bandwidths(g, None))


def test_other_tiles_invalid_and_uncovered_neighbours_carry_no_weight():
    p = torch.ones(1, 3, 5, 5)
    p[0, :, 0, 0] = 1e6  # outside the tile's valid pixels
    p[0, :, 4, 4] = 1e6  # valid, but its parent lies below its surface
    valid = torch.zeros(1, 5, 5, dtype=torch.int64)
    valid[0, 0, 0] = -1
    cover = torch.ones(1, 5, 5)
    cover[0, 4, 4] = MIN_COVER / 2
    logits = torch.zeros(1, 25, 5, 5)  # a box filter
    total = parent_integral(p, cover, valid, logits, 5)
    inner = total[0, :, 1:4, 1:4]
    torch.testing.assert_close(inner, torch.ones_like(inner))
    # The pixel itself always counts, even where it lies almost below: its own p / C.
    assert float(total[0, 0, 4, 4]) > 1.0
    # Two tiles side by side (another parent, another scale): neither mixes the other's.
    p2 = torch.ones(1, 3, 4, 6)
    p2[..., 3:] = 100.0
    ids = torch.zeros(1, 4, 6, dtype=torch.int64)
    ids[..., 3:] = 1
    both = parent_integral(p2, torch.ones(1, 4, 6), ids, torch.zeros(1, 25, 4, 6), 5)
    torch.testing.assert_close(both, p2)


def test_the_untrained_field_is_the_filter_and_it_does_not_cross_a_geometric_edge():
    # Two flat regions side by side, their normals' channel 10 standard deviations apart (the
    # starting bandwidth is wide: 10 deviations cost 10 logits), the left lit at 1 and the
    # right at 100. The untrained network (its shape correction at 0) is
    # the kernel's filter of the children's means: the mean of a region inside it, and no
    # energy from the bright side in the dark one.
    torch.manual_seed(5)
    net = make_r_network(CFG, "image-direction", 6, 5)
    rng = np.random.default_rng(6)
    h, w = 6, 8
    g = torch.zeros(1, 6, h, w)
    g[:, 0, :, 4:] = 10.0
    level = np.where(np.arange(w) < 4, 1.0, 100.0)[None, None, None, None, :]
    means = level * rng.exponential(1.0, (1, 16, 1, h, w)).repeat(3, 2)
    with torch.no_grad():
        out = net(g, _encoded(means), torch.ones(1, dtype=torch.bool), None, None).numpy()
    left = out[0, :, :, :, :4].mean(0)  # (3, H, 4) the parent integrals of the dark side
    assert np.all(left < 3.0), left.max()  # a crossing of even 2 % of the weight would be 3
    assert np.mean(left) == pytest.approx(float(means[..., :4].mean()), rel=0.15)
    # The filter smooths: the integrals vary far less than the pixels' own sample means.
    own = means[0].mean(0)[..., :4]
    assert np.std(left) < 0.5 * np.std(own)


def test_uncovered_children_get_nothing_and_the_rest_keep_the_energy():
    rng = np.random.default_rng(2)
    means = rng.exponential(1.0, (1, 16, 3, 3, 3))
    cover = torch.ones(1, 16, 3, 3)
    cover[:, :4] = 0.0
    means[:, :4] = 0.0  # no sample lands below the surface
    logits = torch.as_tensor(rng.normal(size=(1, 16, 3, 3, 3)), dtype=torch.float32)
    centre = torch.full((1, 9, 3, 3), -1e9)
    centre[:, 4] = 0.0  # the pixel's own samples only
    out = conserve(logits, _encoded(means), centre, cover, None, 3)
    assert (out[:, :4] == 0).all()
    torch.testing.assert_close(out.mean(1), torch.as_tensor(means, dtype=torch.float32).mean(1),
                               rtol=1e-5, atol=1e-6)


def test_spreading_keeps_each_tiles_energy_per_child_and_touches_no_other_tile():
    rng = np.random.default_rng(7)
    m = torch.as_tensor(rng.exponential(1.0, (2, 16, 3, 5, 6)), dtype=torch.float32)
    m[0, 3, :, 2, 2] = 1e4  # fireflies in tile 0 of both examples
    m[1, 7, :, 0, 0] = 1e5
    cov = torch.as_tensor(rng.uniform(0.2, 1.0, (2, 16, 5, 6)), dtype=torch.float32)
    ids = torch.zeros(2, 5, 6, dtype=torch.int64)
    ids[:, :, 3:] = 1
    ids[1, 0, 5] = -1  # a pixel of no tile keeps its own
    kept, spread = spread_fireflies(m, cov, ids, 16.0)
    assert (kept <= m).all() and (spread >= 0).all()
    for b in range(2):
        for t in range(2):
            sel = ids[b] == t
            torch.testing.assert_close((kept + spread)[b][..., sel].sum(-1),
                                       m[b][..., sel].sum(-1), rtol=1e-5, atol=1e-3)
    torch.testing.assert_close((kept + spread)[1, :, :, 0, 5], m[1, :, :, 0, 5])
    # The firefly's excess stays in its child's direction and in its own tile.
    assert float(spread[0, 3, 0, ids[0] == 0].min()) > 10.0
    assert float(spread[0, :, :, ids[0] == 1].max()) == 0.0
    others = [j for j in range(16) if j != 3]
    assert float(spread[0, others][..., ids[0] == 0].max()) == 0.0
    # No firefly, nothing spread: a smooth field goes through untouched.
    smooth = torch.as_tensor(rng.uniform(0.5, 1.5, (1, 16, 3, 5, 6)), dtype=torch.float32)
    k2, s2 = spread_fireflies(smooth, torch.ones(1, 16, 5, 6), None, 16.0)
    torch.testing.assert_close(k2, smooth)
    assert float(s2.abs().max()) == 0.0


def test_spreading_a_rare_lobe_cuts_its_error_far_below_the_filters():
    # Child 5 of every pixel holds a lobe on 1/256 of it, 1e4 times the background: one sample
    # a child finds it in about one pixel of a 16 x 16 tile. In place, the pixel that found it
    # holds 1e4 / 256 = 39 times the child's truth; spread over the tile, about the truth.
    torch.manual_seed(8)
    rng = np.random.default_rng(9)
    net = make_r_network(CFG, "image-direction", 6, 5)
    spreader = make_r_network(CFG.model_copy(update={"spread_level": 16.0}), "image-direction",
                              6, 5)
    spreader.load_state_dict(net.state_dict())
    h = w = 16
    true = np.ones(16)
    true[5] += (1e4 - 1.0) / 256
    g = torch.zeros(8, 6, h, w)
    hit = rng.random((8, 16, h, w)) < 1 / 256
    sample = np.where(hit & (np.arange(16) == 5)[None, :, None, None], 1e4, 1.0)
    r = _encoded(np.repeat(sample[:, :, None], 3, 2))
    wrap = torch.ones(8, dtype=torch.bool)
    with torch.no_grad():
        err = [float(((n(g, r, wrap)[:, :, 0] - torch.as_tensor(true)[None, :, None, None])
                      ** 2).mean()) for n in (net, spreader)]
    assert err[1] < 0.1 * err[0], err  # about 0.04: what is left is the tile's own Poisson noise


@pytest.mark.slow
@pytest.mark.parametrize("spread_level", [None, 16.0])
@pytest.mark.parametrize("brightness", [1e3, 1e4])
def test_a_small_bright_lobe_keeps_its_energy_over_many_draws(brightness, spread_level):
    # Every pixel sees the same field: background 1 and, inside child 5, a lobe on 1/64 of the
    # child 1e3-1e4 times brighter. One sample a child finds it once in 64 draws. An untrained
    # conserving network (random weights) keeps the field's energy in the mean over draws,
    # however it shapes each draw.
    torch.manual_seed(3)
    net = make_r_network(CFG.model_copy(update={"spread_level": spread_level}),
                         "image-direction", 6, 5)
    for prm in net.parameters():
        prm.data.normal_(0, 0.3)
    rng = np.random.default_rng(4)
    h = w = 6
    true = np.ones(16)
    true[5] += (brightness - 1.0) / 64  # the child's mean with its lobe
    g = torch.randn(1, 6, h, w).expand(64, -1, -1, -1)
    wrap = torch.ones(64, dtype=torch.bool)
    total, draws = 0.0, 0
    with torch.no_grad():
        for _ in range(40):
            hit = rng.random((64, 16, h, w)) < 1 / 64
            sample = np.where(hit & (np.arange(16) == 5)[None, :, None, None], brightness, 1.0)
            means = np.repeat(sample[:, :, None], 3, 2)
            out = net(g, _encoded(means), wrap, None, None)
            total += float(out.sum(1).mean())
            draws += 1
    kept = total / draws / true.sum()
    assert kept == pytest.approx(1.0, abs=0.1), kept


def test_shifted_windows_give_the_unfolded_filter():
    """``mix`` and the kernel's feature term sum shifted windows instead of unfolding a
    (B, C, K^2, H, W) copy: the same values as the unfolded form."""
    import torch.nn.functional as F

    from pipeline.networks.conserve import IntegralKernel, kernel_weights, mix

    torch.manual_seed(3)
    b, c, h, w, k = 2, 5, 7, 6, 5
    values = torch.rand(b, c, h, w)
    logits = torch.randn(b, k * k, h, w)
    cover = torch.rand(b, h, w)
    wts, ok = kernel_weights(logits, cover, None, k)
    v = torch.where(ok[:, None], values, 0.0)
    vu = F.unfold(v, k, padding=k // 2).view(b, c, k * k, h, w)
    centre = k * k // 2
    want = (wts[:, None] * vu).sum(2) + wts[:, None, centre] * (values - vu[:, :, centre])
    torch.testing.assert_close(mix(values, wts, ok, k), want, rtol=1e-5, atol=1e-6)

    kern = IntegralKernel(8, k, 1, 4)
    g = torch.randn(b, 8, h, w)
    band = kern.bandwidths(g)
    x = g[:, kern.channels]
    xu = F.unfold(x, k, padding=k // 2).view(b, len(kern.channels), k * k, h, w)
    d2 = (xu - x[:, :, None]) ** 2
    want = (-band[:, -1:] * kern.spatial[None, :, None, None]
            - torch.einsum("bfkhw,bfhw->bkhw", d2, band[:, :-1]))
    with torch.no_grad():
        torch.testing.assert_close(kern(g), want, rtol=1e-5, atol=1e-5)
