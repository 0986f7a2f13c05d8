"""Shared test helpers: tiny configs, random inputs, devices."""

from __future__ import annotations

import torch

from pipeline.manifest.schema import RNetworkConfig

TINY = RNetworkConfig(image_layers=2, image_kernels=6, image_kernel_size=3, block_features=3,
                      direction_layers=2, direction_kernels=5, direction_kernel_size=3,
                      output="direct")
"""The kinds' own layers (their outputs as they come): the conserving output is tested in
``test_conserve``."""
DEVICES = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])


def inputs(b: int, g_channels: int, h: int, w: int, r_channels: int = 4, seed: int = 0,
           device: str = "cpu") -> tuple[torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(seed)
    g = torch.randn(b, g_channels, h, w, generator=gen)
    r = torch.randn(b, 16, r_channels, h, w, generator=gen)
    return g.to(device), r.to(device)


def roll_b(x: torch.Tensor, shift: int = 1) -> torch.Tensor:
    """Cyclic shift of (B, 16, C, H, W) children along b (slot 4 a + b -> 4 a + (b + shift))."""
    shape = x.shape
    return x.reshape(shape[0], 4, 4, *shape[2:]).roll(shift, dims=2).reshape(shape)
