"""The Q-network of Fig. 8: shapes, its output encoding, save and load."""

from __future__ import annotations

import pytest
import torch

from pipeline.manifest.schema import QNetworkConfig
from pipeline.networks.qnet import QNetwork, decode_q, encode_q, load_q, save_q

CFG = QNetworkConfig(conv_layers=2, conv_kernels=6, conv_kernel_size=3, fc_widths=[8, 4])


def test_shapes_and_locality():
    net = QNetwork(CFG, 36).eval()
    x = torch.randn(3, 36, 9, 7)
    y = net(x)
    assert y.shape == (3, 2, 9, 7)
    # Two 3 x 3 convs then per-pixel layers: a pixel sees only its 5 x 5 neighbourhood.
    x2 = x.clone()
    x2[:, :, 0, 0] += 10
    d = (net(x2) - y).abs().sum((0, 1))
    assert d[0, 0] > 0 and d[3:, :].abs().max() == 0 and d[:, 3:].abs().max() == 0
    with pytest.raises(ValueError, match="expected"):
        net(torch.randn(1, 35, 4, 4))


def test_encoding_inverts_and_keeps_order():
    q = torch.tensor([-5.0, -1e-3, 0.0, 1e-6, 2e-3, 10.0, 1e4], dtype=torch.float64)
    torch.testing.assert_close(decode_q(encode_q(q)), q, rtol=1e-9, atol=1e-15)
    e = encode_q(q)
    assert torch.all(e[1:] > e[:-1])


def test_save_load_roundtrip(tmp_path):
    net = QNetwork(CFG, 36).eval()
    save_q(tmp_path / "q.safetensors", net, {"r_network": "x", "channels": 36})
    back, meta = load_q(tmp_path / "q.safetensors")
    x = torch.randn(2, 36, 5, 5)
    torch.testing.assert_close(back(x), net(x))
    assert meta["r_network"] == "x" and meta["network"]["in_channels"] == 36
