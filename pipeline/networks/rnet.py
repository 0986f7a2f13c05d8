"""The R-networks of paper section 4 (Fig. 5 and the alternatives of section 4.2; DESIGN.md 5).

Every kind maps one parent's 16 children, for every pixel of a batch of image-space maps, to the
16 children's RGB values:

    forward(g, r, wrap, coverage=None, tiles=None, counts=None) -> (B, 16, 3, H, W)

- ``g`` (B, g_channels, H, W): per-pixel geometric features (26 in the paper);
- ``r`` (B, 16, r_channels, H, W): per-pixel features of child slot s = 4 a + b (the child at
  (4 iu + a, 4 iv + b); a along u = sin^2 theta, b along v = azimuth / 2 pi), zeros where a child
  has no samples;
- ``wrap`` (B,) bool: True where the parent is the root, whose 4 x 4 children span the whole
  square so the b axis wraps (see ``layers`` for the padding).

- ``coverage`` (B, 16, H, W): each child's fraction above the pixel's own surface
  (``networks.coverage``); the output is the covered values (None: uncovered, times 1);
- ``tiles`` (B, H, W): each pixel's tile, -1 where it holds no parent (or bool: True where it
  holds it, all of one tile; None: all of one tile). Only the conserving output reads it;
- ``counts`` (B, H, W): the mean number of samples a child of the pixel's parent holds (spb / 16;
  None: 0). Only the conserving output's kernel reads it: every caller that has the sample
  buffer passes it, as training did.

The output is in whatever units the inputs are in. With ``cfg.output == "conserving"`` (the
default) a cross-bilateral kernel from the geometry filters the neighbours' sample means into
the parent's integral and the children's shape, and the kind's own output corrects that shape
(``networks.conserve``: energy kept by construction); with ``"direct"`` it is the 16 values
themselves, linear (no activation), times the coverage. Kinds:

- ``image-direction`` (Fig. 5, the paper's R-network): image convs over [g, r_1..r_16], a 1 x 1
  projection to 16 x block_features, rearranged into a (block_features, 4, 4) grid per pixel, then
  direction convs and a 1 x 1 output layer.
- ``image``: the image convs per child (weights shared over children) on [g, r_j], then a 1 x 1
  output layer; no direction convs.
- ``direction``: per pixel, direction convs over the grid of [r_j, g], then a 1 x 1 output layer;
  no image-space context.
- ``direction-image``: the direction convs first (to block_features per child), then the image
  convs per child on [g, those features] and a 1 x 1 output layer.

Sizes come from ``RNetworkConfig``; weights are Xavier-uniform, biases zero (section 6.1). The
modules run on whatever device they and their inputs are moved to.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.directions.blocks import CHILDREN
from pipeline.manifest.schema import RNetworkConfig
from pipeline.networks.conserve import IntegralKernel, conserve
from pipeline.networks.layers import (
    DirectionStack,
    blocks_from_grid,
    grid_from_blocks,
    image_stack,
    per_block,
    per_cell,
    xavier_init,
)

R_KINDS = ("image-direction", "image", "direction", "direction-image")
RGB = 3


class RNetwork(nn.Module):
    """Base of the four kinds: holds what rebuilds the network (kind, config, input widths)."""

    kind: str = ""

    def __init__(self, cfg: RNetworkConfig, g_channels: int, r_channels: int) -> None:
        super().__init__()
        if g_channels < 0 or r_channels < 1:
            raise ValueError(f"need g_channels >= 0 and r_channels >= 1, got {g_channels}, "
                             f"{r_channels}")
        if cfg.output == "conserving" and r_channels < RGB:
            raise ValueError(f"the conserving output needs each child's mean RGB among its "
                             f"inputs (r_channels >= {RGB}), got {r_channels}")
        self.cfg = cfg
        self.g_channels = g_channels
        self.r_channels = r_channels
        self.kernel = (IntegralKernel(g_channels, cfg.integral_kernel, cfg.integral_layers,
                                      cfg.integral_kernels, cfg.count_exponent)
                       if self.conserving else None)

    @property
    def conserving(self) -> bool:
        """The output keeps each parent's energy (``networks.conserve``)."""
        return self.cfg.output == "conserving"

    def _check(self, g: torch.Tensor, r: torch.Tensor, wrap: torch.Tensor) -> None:
        b, _, h, w = g.shape
        want = (b, CHILDREN, self.r_channels, h, w)
        if g.shape[1] != self.g_channels or tuple(r.shape) != want or tuple(wrap.shape) != (b,):
            raise ValueError(f"{self.kind}: expected g (B, {self.g_channels}, H, W), r {want}, "
                             f"wrap ({b},); got {tuple(g.shape)}, {tuple(r.shape)}, "
                             f"{tuple(wrap.shape)}")

    def forward(self, g: torch.Tensor, r: torch.Tensor, wrap: torch.Tensor,
                coverage: torch.Tensor | None = None, tiles: torch.Tensor | None = None,
                counts: torch.Tensor | None = None) -> torch.Tensor:
        self._check(g, r, wrap)
        out = self._forward(g, r, wrap.to(device=g.device, dtype=torch.bool))
        if self.kernel is not None:
            return conserve(out, r, self.kernel(g, counts), coverage, tiles,
                            self.cfg.integral_kernel, self.cfg.spread_level)
        return out if coverage is None else out * coverage[:, :, None].to(out)

    def _forward(self, g: torch.Tensor, r: torch.Tensor, wrap: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    @property
    def head(self) -> nn.Conv2d:
        """The last layer, the one whose output is the children's values (or shape logits)."""
        return self.out if hasattr(self, "out") else self.direction.out


def _pixel_wrap(wrap: torch.Tensor, pixels: int) -> torch.Tensor:
    """Per-sample wrap flags repeated for every pixel of a ``grid_from_blocks`` batch."""
    return wrap.repeat_interleave(pixels)


class ImageDirectionNet(RNetwork):
    kind = "image-direction"

    def __init__(self, cfg: RNetworkConfig, g_channels: int, r_channels: int) -> None:
        super().__init__(cfg, g_channels, r_channels)
        self.image = image_stack(g_channels + CHILDREN * r_channels, cfg.image_layers,
                                 cfg.image_kernels, cfg.image_kernel_size)
        self.to_blocks = nn.Conv2d(cfg.image_kernels, CHILDREN * cfg.block_features, 1)
        self.direction = DirectionStack(cfg.block_features, cfg.direction_layers,
                                        cfg.direction_kernels, cfg.direction_kernel_size, RGB)

    def _forward(self, g, r, wrap):
        b, _, h, w = g.shape
        f = self.to_blocks(self.image(torch.cat([g, r.flatten(1, 2)], 1)))
        # The rearrangement: channel j * block_features + k is feature k of child slot j.
        grid = grid_from_blocks(f.view(b, CHILDREN, self.cfg.block_features, h, w))
        return blocks_from_grid(self.direction(grid, _pixel_wrap(wrap, h * w)), b, h, w)


class ImageNet(RNetwork):
    kind = "image"

    def __init__(self, cfg: RNetworkConfig, g_channels: int, r_channels: int) -> None:
        super().__init__(cfg, g_channels, r_channels)
        self.image = image_stack(g_channels + r_channels, cfg.image_layers, cfg.image_kernels,
                                 cfg.image_kernel_size)
        self.out = nn.Conv2d(cfg.image_kernels, RGB, 1)

    def _forward(self, g, r, wrap):
        b, _, h, w = g.shape
        return self.out(self.image(per_block(g, r))).view(b, CHILDREN, RGB, h, w)


class DirectionNet(RNetwork):
    kind = "direction"

    def __init__(self, cfg: RNetworkConfig, g_channels: int, r_channels: int) -> None:
        super().__init__(cfg, g_channels, r_channels)
        self.direction = DirectionStack(r_channels + g_channels, cfg.direction_layers,
                                        cfg.direction_kernels, cfg.direction_kernel_size, RGB)

    def _forward(self, g, r, wrap):
        b, _, h, w = g.shape
        return blocks_from_grid(self.direction(per_cell(g, r), _pixel_wrap(wrap, h * w)), b, h, w)


class DirectionImageNet(RNetwork):
    kind = "direction-image"

    def __init__(self, cfg: RNetworkConfig, g_channels: int, r_channels: int) -> None:
        super().__init__(cfg, g_channels, r_channels)
        self.direction = DirectionStack(r_channels + g_channels, cfg.direction_layers,
                                        cfg.direction_kernels, cfg.direction_kernel_size,
                                        cfg.block_features)
        self.image = image_stack(g_channels + cfg.block_features, cfg.image_layers,
                                 cfg.image_kernels, cfg.image_kernel_size)
        self.out = nn.Conv2d(cfg.image_kernels, RGB, 1)

    def _forward(self, g, r, wrap):
        b, _, h, w = g.shape
        f = blocks_from_grid(self.direction(per_cell(g, r), _pixel_wrap(wrap, h * w)), b, h, w)
        return self.out(self.image(per_block(g, f))).view(b, CHILDREN, RGB, h, w)


_CLASSES: dict[str, type[RNetwork]] = {
    c.kind: c for c in (ImageDirectionNet, ImageNet, DirectionNet, DirectionImageNet)
}


def make_r_network(cfg: RNetworkConfig, kind: str, g_channels: int,
                   r_channels: int = 4) -> RNetwork:
    """A freshly initialized R-network of ``kind`` (one of ``R_KINDS``), on the CPU, float32.

    Initialization draws from torch's global generator: seed it with ``torch.manual_seed``.
    """
    if kind not in _CLASSES:
        raise ValueError(f"unknown R-network kind {kind!r} (known: {', '.join(R_KINDS)})")
    net = _CLASSES[kind](cfg, g_channels, r_channels)
    xavier_init(net)
    if net.kernel is not None:
        net.kernel.start()
        with torch.no_grad():  # the shape's correction starts at 0: the untrained field is
            net.head.weight.zero_()  # the kernel's filter (networks.conserve)
            net.head.bias.zero_()
    return net
