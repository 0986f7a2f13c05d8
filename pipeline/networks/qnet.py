"""The Q-network of Fig. 8 (paper section 5.3; DESIGN.md section 5).

Input: per block j of a tile, image-space maps over the tile's pixels, [G, R^j, H^j,
R^parent(j)] (``adaptive.qfeatures``); hidden image convolutions (ReLU), then fully connected
layers applied at every pixel (1 x 1 convolutions), output: per pixel the two actions' values
(resample, refine) in network units. Widths and depths come from the manifest
(``QNetworkConfig``).

Network units: the Q-values the runtime sums are normalized by the block's area (``Q' = Q /
dom(j)``, section 5.1) and span decades, so the network regresses ``sign(Q') log1p(|Q'| / U)``
(``encode_q``; ``U = Q_UNIT``) and ``decode_q`` inverts it: the squared loss then weighs a
block's relative mistakes alike whether its values are 1e-5 or 10.

Saved like the R-networks (``networks.io``): safetensors with the metadata in its header.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from torch import nn

from pipeline.manifest.schema import QNetworkConfig
from pipeline.networks.layers import xavier_init

Q_UNIT = 0.1
"""The scale of ``encode_q``: Q' values around it and below are regressed almost linearly. Per
pixel, ``Q'`` near 0 is mostly noise whose sign flips (a depth-3 block's reward is a few 1e-3
of a relative squared error); a smaller unit made those flips the loss's largest terms."""
META_KEY = "irfield"


def encode_q(q: torch.Tensor) -> torch.Tensor:
    return torch.sign(q) * torch.log1p(q.abs() / Q_UNIT)


def decode_q(y: torch.Tensor) -> torch.Tensor:
    return torch.sign(y) * torch.expm1(y.abs().clamp(max=60.0)) * Q_UNIT


class QNetwork(nn.Module):
    """Fig. 8: (B, C, H, W) block features -> (B, 2, H, W) encoded Q' (resample, refine)."""

    def __init__(self, cfg: QNetworkConfig, in_channels: int) -> None:
        super().__init__()
        self.cfg, self.in_channels = cfg, int(in_channels)
        layers: list[nn.Module] = []
        c = self.in_channels
        pad = cfg.conv_kernel_size // 2
        for _ in range(cfg.conv_layers):
            layers += [nn.Conv2d(c, cfg.conv_kernels, cfg.conv_kernel_size, padding=pad),
                       nn.ReLU()]
            c = cfg.conv_kernels
        for w in cfg.fc_widths:
            layers += [nn.Conv2d(c, w, 1), nn.ReLU()]
            c = w
        layers.append(nn.Conv2d(c, 2, 1))
        self.body = nn.Sequential(*layers)
        xavier_init(self)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if x.ndim != 4 or x.shape[1] != self.in_channels:
            raise ValueError(f"expected (B, {self.in_channels}, H, W), got {tuple(x.shape)}")
        return self.body(x)


def save_q(path: str | Path, net: QNetwork, meta: dict[str, Any]) -> None:
    """Weights and ``meta`` (JSON) in one safetensors file; the network's config is added."""
    import safetensors.torch as st

    full = {**meta, "network": {"config": net.cfg.model_dump(mode="json"),
                                "in_channels": net.in_channels}}
    state = {k: v.detach().cpu().contiguous() for k, v in net.state_dict().items()}
    st.save_file(state, str(path), metadata={META_KEY: json.dumps(full, sort_keys=True)})


def load_q(path: str | Path, device: str = "cpu") -> tuple[QNetwork, dict[str, Any]]:
    import safetensors.torch as st
    from safetensors import safe_open

    with safe_open(str(path), framework="pt") as f:
        header = f.metadata() or {}
    if META_KEY not in header:
        raise ValueError(f"{path}: no {META_KEY!r} metadata (not a Q-network checkpoint)")
    meta = json.loads(header[META_KEY])
    spec = meta["network"]
    net = QNetwork(QNetworkConfig(**spec["config"]), int(spec["in_channels"]))
    net.load_state_dict(st.load_file(str(path)), strict=True)
    return net.to(device).eval(), meta
