"""The R-network's energy-conserving output: a shape over the children times a parent integral.

A network that outputs the 16 child values directly can lose energy in ways no loss sees at a
glance: it can trust a dark sample and doubt a bright one. The conserving output splits each
parent's reconstruction (per pixel ``i``, channel ``c``) in two:

- **the integral** ``P_i``: a convex combination of the parent sample means ``p_k`` (the mean
  of the 16 children's sample means, each an unbiased estimate of the parent's covered mean)
  of the pixels ``k`` in a ``K x K`` window around ``i``, each over its parent's covered
  fraction ``C_k`` and back at the pixel's own ``C_i``::

      P_i = C_i * sum_k w_ik p_k / C_k,    w_i = softmax over the valid k of the kernel logits

  The kernel's logits come from the **geometric channels only** (normals, positions, depths,
  their variances and gradients: traced with their own seed, independent of the samples), never
  from the radiance. So ``E[P_i] = sum_k w_ik E[p_k] / C_k * C_i``: the same expected energy as
  the pixel's own samples wherever its neighbours see its field, for any weights, trained or
  not. Only pixels of the same tile mix (a tile's pixels share its hierarchy, so the same
  parent, and its scale); pixels outside the crop, pixels that hold no parent and neighbours
  whose parent is less than ``MIN_COVER`` above their surface have no weight; the pixel itself
  always has.
- **the shape**: ``s_ij = c_ij exp(l_ij + log(m_ij + PRIOR * p_i)) / sum_j (...)`` over the
  children ``j``, with ``l_ij`` the network's output, ``m_ij`` the child's own sample mean (the
  shape starts at the samples' own, smoothed) and ``c_ij`` the child's covered fraction (no
  energy goes below the surface).

The covered child values are ``16 P_i s_ij``: their mean over the children is ``P_i``, whatever
the network says. The output is in the inputs' tile units, like the direct one.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pipeline.directions.blocks import CHILDREN
from pipeline.networks.inputs import GRADIENTS
from pipeline.networks.layers import image_stack

MIN_COVER = 0.05
"""A neighbour whose parent lies less than this far above its surface gives no weight (its
``p_k / C_k`` would divide noise by almost nothing)."""
PRIOR = 0.1
"""The share of the parent's mean added to every child's sample mean in the shape's prior."""
TINY = 1e-30


def geometric_channels(g_channels: int) -> list[int]:
    """The G channels the kernel's weights may depend on: all but the radiance gradients
    (``networks.inputs.GRADIENTS``), which are made from the samples."""
    return [c for c in range(g_channels) if not GRADIENTS.start <= c < GRADIENTS.stop]


class IntegralKernel(nn.Module):
    """Kernel logits (B, K^2, H, W) from the geometric channels of ``g`` (module docstring)."""

    def __init__(self, g_channels: int, size: int, layers: int, kernels: int) -> None:
        super().__init__()
        self.size = size
        self.channels = geometric_channels(g_channels)
        c_in = max(len(self.channels), 1)
        self.stack = image_stack(c_in, layers, kernels, 5)
        self.out = nn.Conv2d(kernels, size * size, 1)

    def forward(self, g: torch.Tensor) -> torch.Tensor:
        x = g[:, self.channels] if self.channels else torch.zeros_like(g[:, :1])
        return self.out(self.stack(x))

    def start_centred(self, weight: float = 2.0) -> None:
        """Start with a kernel that favours the pixel itself (after ``xavier_init``)."""
        with torch.no_grad():
            self.out.bias.zero_()
            self.out.bias[self.size * self.size // 2] = weight


def tile_ids(tiles: torch.Tensor | None, shape: tuple[int, int, int],
             device: torch.device) -> torch.Tensor:
    """(B, H, W) int64 tile ids from ``tiles`` (B, H, W): ints (-1: the pixel holds no
    parent), bools (True: tile 0, False: -1), or None (one tile of every pixel)."""
    if tiles is None:
        return torch.zeros(shape, dtype=torch.int64, device=device)
    t = tiles.to(device)
    if t.dtype == torch.bool:
        return torch.where(t, 0, -1).to(torch.int64)
    return t.to(torch.int64)


def parent_integral(p: torch.Tensor, cover: torch.Tensor, tiles: torch.Tensor,
                    logits: torch.Tensor, size: int) -> torch.Tensor:
    """(B, 3, H, W) ``P_i`` of the module docstring from the parent sample means ``p``
    (B, 3, H, W), the parents' covered fractions ``cover`` (B, H, W), the pixels' tiles
    ``tiles`` (B, H, W; ``tile_ids``) and the kernel ``logits`` (B, K^2, H, W)."""
    b, c, h, w = p.shape
    pad = size // 2
    ids = tile_ids(tiles, (b, h, w), p.device)
    ok = (ids >= 0) & (cover >= MIN_COVER)
    own = p / cover.clamp(min=MIN_COVER)[:, None]
    ratio = torch.where(ok[:, None], own, 0.0)
    pu = F.unfold(ratio, size, padding=pad).view(b, c, size * size, h, w)
    # Neighbours' ids + 1 (0: outside the crop, or not usable), compared with the pixel's own.
    code = torch.where(ok, ids + 1, 0).to(p.dtype)[:, None]
    nb = F.unfold(code, size, padding=pad).view(b, size * size, h, w)
    vu = (nb > 0) & (nb == (ids + 1).to(p.dtype)[:, None])
    centre = size * size // 2
    vu[:, centre] = True
    wts = torch.softmax(logits.masked_fill(~vu, float("-inf")), 1)  # (B, K^2, H, W)
    # The pixel's own term is its own p / C even where C is below MIN_COVER (it is then the
    # only term it trusts less than its neighbours', not a division by zero).
    mixed = (wts[:, None] * pu).sum(2) + wts[:, None, centre] * (own - pu[:, :, centre])
    return mixed * cover[:, None]


def conserve(logits: torch.Tensor, r: torch.Tensor, kernel_logits: torch.Tensor,
             coverage: torch.Tensor | None, tiles: torch.Tensor | None, size: int
             ) -> torch.Tensor:
    """The covered child values (B, 16, 3, H, W) from the network's shape ``logits``
    (B, 16, 3, H, W), the encoded children ``r`` (B, 16, C, H, W; channels 0-2
    ``log1p(mean / s)``), the ``kernel_logits`` (B, K^2, H, W), the children's ``coverage``
    (B, 16, H, W; None: 1) and the pixels' ``tiles`` (B, H, W; ``tile_ids``)."""
    b, _, _, h, w = logits.shape
    m = torch.expm1(r[:, :, :3].to(logits.dtype)).clamp(min=0)  # (B, 16, 3, H, W)
    cov = (torch.ones((b, CHILDREN, h, w), dtype=logits.dtype, device=logits.device)
           if coverage is None else coverage.to(logits.dtype))
    p = m.mean(1)  # (B, 3, H, W): each child mean already counts its uncovered part as 0
    big_c = cov.mean(1)  # (B, H, W)
    total = parent_integral(p, big_c, tiles, kernel_logits, size)  # (B, 3, H, W)
    lg = logits + torch.log(m + PRIOR * p[:, None] + TINY)
    lg = lg - lg.amax(1, keepdim=True)
    e = cov[:, :, None] * torch.exp(lg)
    shape = e / e.sum(1, keepdim=True).clamp(min=TINY)
    return CHILDREN * total[:, None] * shape
