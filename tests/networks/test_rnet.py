"""R-networks (paper section 4, Fig. 5): shapes, the Fig. 5 layout, wrap padding, gradients,
initialization, and that a tiny network can fit a fixed batch."""

from __future__ import annotations

import pytest
import torch

from pipeline.manifest.schema import RNetworkConfig
from pipeline.networks.layers import DirectionStack, pad_direction
from pipeline.networks.rnet import R_KINDS, make_r_network
from tests.networks.helpers import DEVICES, TINY, inputs, roll_b

PAPER = RNetworkConfig(output="direct")


def _conv(cin: int, cout: int, k: int) -> int:
    return cin * cout * k * k + cout


@pytest.mark.parametrize("device", DEVICES)
@pytest.mark.parametrize("kind", R_KINDS)
@pytest.mark.parametrize(("cfg", "g_channels", "r_channels"), [(PAPER, 26, 4), (TINY, 3, 2)],
                         ids=["paper", "tiny"])
def test_output_shapes(kind, cfg, g_channels, r_channels, device):
    torch.manual_seed(0)
    net = make_r_network(cfg, kind, g_channels, r_channels).to(device)
    g, r = inputs(2, g_channels, 5, 7, r_channels, device=device)
    out = net(g, r, torch.tensor([True, False], device=device))
    assert out.shape == (2, 16, 3, 5, 7)
    assert out.device == g.device and out.dtype == torch.float32
    assert torch.isfinite(out).all()


def test_bad_inputs_are_refused():
    net = make_r_network(TINY, "image-direction", 3)
    g, r = inputs(2, 3, 4, 4)
    with pytest.raises(ValueError, match="expected"):
        net(g, r[:, :8], torch.tensor([True, False]))
    with pytest.raises(ValueError, match="expected"):
        net(g, r, torch.tensor([True]))
    with pytest.raises(ValueError, match="unknown R-network kind"):
        make_r_network(TINY, "image-image", 3)


def test_image_direction_parameter_count_is_fig5():
    # Fig. 5 / DESIGN.md 5: 6 image convs of 100 kernels 5 x 5 over 26 + 16 x 4 = 90 channels, a
    # projection to 16 x 12 features, 3 direction convs of 50 kernels 3 x 3, an output layer.
    image = _conv(90, 100, 5) + 5 * _conv(100, 100, 5)
    rearrange = _conv(100, 16 * 12, 1)
    direction = _conv(12, 50, 3) + 2 * _conv(50, 50, 3)
    output = _conv(50, 3, 1)
    expected = image + rearrange + direction + output
    assert expected == 1_545_695  # "1.5 M parameters" (DESIGN.md 10)
    net = make_r_network(PAPER, "image-direction", 26)
    assert sum(p.numel() for p in net.parameters()) == expected


@pytest.mark.parametrize(("kind", "expected"), [
    ("image", _conv(3 + 2, 6, 3) + _conv(6, 6, 3) + _conv(6, 3, 1)),
    ("direction", _conv(2 + 3, 5, 3) + _conv(5, 5, 3) + _conv(5, 3, 1)),
    ("direction-image", _conv(2 + 3, 5, 3) + _conv(5, 5, 3) + _conv(5, 3, 1)
     + _conv(3 + 3, 6, 3) + _conv(6, 6, 3) + _conv(6, 3, 1)),
])
def test_alternative_parameter_counts(kind, expected):
    net = make_r_network(TINY, kind, 3, 2)
    assert sum(p.numel() for p in net.parameters()) == expected


def test_pad_direction_circular_only_where_wrapped():
    x = torch.arange(16.0).view(1, 1, 4, 4).repeat(2, 1, 1, 1)
    p = pad_direction(x, torch.tensor([True, False]), 3)
    assert p.shape == (2, 1, 6, 6)
    assert torch.equal(p[:, 0, 1:5, 1:5], x[:, 0])
    assert torch.equal(p[0, 0, 1:5, 0], x[0, 0, :, 3])  # wrapped: b = -1 is b = 3
    assert torch.equal(p[0, 0, 1:5, 5], x[0, 0, :, 0])
    assert (p[1, 0, :, [0, 5]] == 0).all()
    assert (p[:, 0, [0, 5], :] == 0).all()  # a never wraps
    assert pad_direction(x, torch.tensor([True, False]), 1) is x


@pytest.mark.parametrize("k", [1, 2, 3, 4, 5])
@pytest.mark.parametrize("flag", [True, False])
def test_uniform_batch_shortcut_matches_the_general_padding(k, flag):
    torch.manual_seed(13)
    stack = DirectionStack(3, 2, 4, k, 2)
    x = torch.randn(6, 3, 4, 4)
    wrap = torch.full((6,), flag)
    y = x
    for conv in stack.hidden:  # the general gather-and-select path, layer by layer
        y = torch.relu(conv(pad_direction(y, wrap, k)))
    assert torch.allclose(stack(x, wrap), stack.out(y), atol=1e-6)


@pytest.mark.filterwarnings("ignore:Using padding='same' with even kernel")
@pytest.mark.parametrize("kind", R_KINDS)
@pytest.mark.parametrize("k", [1, 2, 4])
def test_other_kernel_sizes(kind, k):
    cfg = TINY.model_copy(update={"direction_kernel_size": k, "image_kernel_size": k})
    net = make_r_network(cfg, kind, 3, 4)
    g, r = inputs(3, 3, 4, 5)
    assert net(g, r, torch.tensor([True, False, True])).shape == (3, 16, 3, 4, 5)


@pytest.mark.parametrize("kind", ["direction", "direction-image"])
def test_wrap_makes_direction_convs_equivariant_to_azimuth_shifts(kind):
    torch.manual_seed(1)
    net = make_r_network(TINY, kind, 3, 4)
    g, r = inputs(2, 3, 3, 4, seed=2)
    for shift in (1, 2, 3):
        on = torch.ones(2, dtype=torch.bool)
        assert torch.allclose(net(g, roll_b(r, shift), on), roll_b(net(g, r, on), shift),
                              atol=1e-5)
        off = ~on
        diff = (net(g, roll_b(r, shift), off) - roll_b(net(g, r, off), shift)).abs().max()
        assert diff > 1e-3  # the edges of a sub-square are not neighbours


def test_image_network_treats_children_independently():
    torch.manual_seed(1)
    net = make_r_network(TINY, "image", 3, 4)
    g, r = inputs(2, 3, 3, 4, seed=2)
    perm = torch.randperm(16)
    wrap = torch.tensor([True, False])
    assert torch.allclose(net(g, r[:, perm], wrap), net(g, r, wrap)[:, perm], atol=1e-6)
    assert torch.equal(net(g, r, wrap), net(g, r, ~wrap))  # no direction convs, no wrap


@pytest.mark.parametrize("wrap", [True, False])
def test_a_bright_child_reaches_across_the_azimuth_seam_only_when_wrapped(wrap):
    # One direction conv (3 x 3): a child influences exactly its 3 x 3 neighbourhood of cells.
    cfg = TINY.model_copy(update={"direction_layers": 1})
    torch.manual_seed(3)
    net = make_r_network(cfg, "direction", 2, 4)
    g = torch.zeros(1, 2, 1, 1)
    dark = torch.zeros(1, 16, 4, 1, 1)
    w = torch.tensor([wrap])
    base = net(g, dark, w)

    def effect(a: int, b: int) -> torch.Tensor:
        bright = dark.clone()
        bright[0, 4 * a + b, :3] = 100.0
        return (net(g, bright, w) - base).abs().amax(dim=(2, 3, 4)).view(4, 4)

    e = effect(1, 0)  # at the b = 0 edge
    assert (e[0:3, 0:2] > 0).all() and (e[3] == 0).all()
    assert ((e[0:3, 3] > 0).all() if wrap else (e[:, 3] == 0).all())
    e = effect(1, 3)  # the mirror case at b = 3
    assert ((e[0:3, 0] > 0).all() if wrap else (e[:, 0] == 0).all())
    e = effect(0, 1)  # a = 0 (the pole) never reaches a = 3 (the horizon)
    assert (e[2:] == 0).all() and (e[0:2, 0:3] > 0).all()


@pytest.mark.parametrize("kind", R_KINDS)
def test_wrap_is_chosen_per_sample(kind):
    torch.manual_seed(4)
    net = make_r_network(TINY, kind, 3, 4)
    g, r = inputs(2, 3, 3, 5, seed=5)
    both = net(g, r, torch.tensor([True, False]))
    assert torch.allclose(both[:1], net(g[:1], r[:1], torch.tensor([True])), atol=1e-6)
    assert torch.allclose(both[1:], net(g[1:], r[1:], torch.tensor([False])), atol=1e-6)


@pytest.mark.parametrize("kind", R_KINDS)
def test_gradients_reach_every_parameter(kind):
    torch.manual_seed(6)
    net = make_r_network(TINY, kind, 3, 4)
    g, r = inputs(3, 3, 4, 4, seed=7)
    target = torch.randn(3, 16, 3, 4, 4)
    loss = (net(g, r, torch.tensor([True, False, True])) - target).square().mean()
    loss.backward()
    for name, p in net.named_parameters():
        assert p.grad is not None and p.grad.abs().sum() > 0, name


@pytest.mark.parametrize("kind", R_KINDS)
def test_initialization_is_seeded_xavier(kind):
    torch.manual_seed(8)
    a = make_r_network(TINY, kind, 3, 4).state_dict()
    torch.manual_seed(8)
    b = make_r_network(TINY, kind, 3, 4).state_dict()
    torch.manual_seed(9)
    c = make_r_network(TINY, kind, 3, 4).state_dict()
    assert all(torch.equal(a[k], b[k]) for k in a)
    assert any(not torch.equal(a[k], c[k]) for k in a if k.endswith("weight"))
    for k, v in a.items():
        if k.endswith("bias"):
            assert (v == 0).all(), k
        else:  # Glorot uniform: |w| <= sqrt(6 / (fan_in + fan_out))
            fan_in, fan_out = v.shape[1] * v[0, 0].numel(), v.shape[0] * v[0, 0].numel()
            assert v.abs().max() <= (6.0 / (fan_in + fan_out)) ** 0.5 + 1e-7, k


def test_tiny_network_overfits_a_fixed_batch():
    torch.manual_seed(10)
    cfg = RNetworkConfig(image_layers=2, image_kernels=16, image_kernel_size=3, block_features=4,
                         direction_layers=2, direction_kernels=16, direction_kernel_size=3,
                         output="direct")
    net = make_r_network(cfg, "image-direction", 5)
    g, r = inputs(2, 5, 4, 4, seed=11)
    target = torch.randn(2, 16, 3, 4, 4, generator=torch.Generator().manual_seed(12))
    wrap = torch.tensor([True, False])
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    first = None
    for _ in range(400):
        opt.zero_grad()
        loss = (net(g, r, wrap) - target).square().mean()
        loss.backward()
        opt.step()
        first = first if first is not None else loss.item()
    with torch.no_grad():
        last = (net(g, r, wrap) - target).square().mean().item()
    assert last < first / 100, (first, last)
