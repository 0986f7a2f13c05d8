"""Building blocks of the R-networks: conv stacks, direction-space padding, rearrangements.

Paper section 4.1 (Fig. 5) and DESIGN.md section 5. Two kinds of convolution:

- **image convs** run over a tile's pixels (image space), 'same' zero padding at the image border;
- **direction convs** run over one parent's 4 x 4 grid of children, for every pixel separately
  (the pixels are the batch). Grid rows are the child's ``a`` (along u = sin^2 theta), columns its
  ``b`` (along v = azimuth / 2 pi); child slot ``s = 4 a + b`` as in ``pipeline.directions.blocks``.

Padding of the direction convs: along b it is circular where the parent is the root (its 4 x 4
children span the whole square, so azimuth 1 - eps neighbours azimuth 0), zeros elsewhere (a deeper
parent's children are a sub-square whose b = 0 and b = 3 columns are not neighbours); along a it is
always zeros (u = 0 is the pole and u = 1 the horizon: neither wraps). The choice is per sample: the
padded grid is gathered circularly and the wrapped-in columns are zeroed where ``wrap`` is False,
one gather and one select for the whole batch, with no loop over samples (a batch whose flags all
agree takes a shortcut with the same result).

Every conv stack is ``n`` hidden layers (conv + ReLU) followed by a linear 1 x 1 projection to the
wanted width: the paper's "hidden layers with K kernels" keep K features, and the projection makes
the 16 x 12 block features (or the 3 RGB outputs) without a nonlinearity that could clip them.
"""

from __future__ import annotations

import torch
from torch import nn
from torch.nn import functional as F

from pipeline.directions.blocks import CHILDREN, SPLIT


def xavier_init(module: nn.Module) -> None:
    """Glorot-uniform weights and zero biases for every conv in ``module`` (paper section 6.1)."""
    for m in module.modules():
        if isinstance(m, nn.Conv2d):
            nn.init.xavier_uniform_(m.weight)
            if m.bias is not None:
                nn.init.zeros_(m.bias)


def image_stack(in_channels: int, layers: int, kernels: int, kernel_size: int) -> nn.Sequential:
    """``layers`` image-space convs of ``kernels`` kernels (k x k, 'same' padding), each + ReLU."""
    mods: list[nn.Module] = []
    c = in_channels
    for _ in range(layers):
        mods += [nn.Conv2d(c, kernels, kernel_size, padding="same"), nn.ReLU()]
        c = kernels
    return nn.Sequential(*mods)


def pad_direction(x: torch.Tensor, wrap: torch.Tensor, kernel_size: int) -> torch.Tensor:
    """'Same' padding of direction grids ``x`` (N, C, 4, 4) for a k x k conv (module docstring).

    ``wrap`` (N,) bool: circular along b (the last axis) where True, zeros where False; zeros along
    a always. Even k pads one more on the high side, as torch's 'same' does.
    """
    lo, hi = (kernel_size - 1) // 2, kernel_size // 2
    if lo == 0 and hi == 0:
        return x
    n = x.shape[-1]
    idx = torch.arange(-lo, n + hi, device=x.device)
    inside = (idx >= 0) & (idx < n)
    xb = x.index_select(-1, idx % n)  # circular in b, for every sample
    keep = inside[None, :] | wrap[:, None]  # (N, n + lo + hi): wrapped-in columns only if wrap
    xb = torch.where(keep[:, None, None, :], xb, torch.zeros((), dtype=x.dtype, device=x.device))
    return F.pad(xb, (0, 0, lo, hi))  # zeros in a


class DirectionStack(nn.Module):
    """``layers`` direction convs (k x k, wrap-aware padding) + ReLU, then a 1 x 1 linear
    projection to ``out_channels``; maps (N, C_in, 4, 4) to (N, out_channels, 4, 4)."""

    def __init__(self, in_channels: int, layers: int, kernels: int, kernel_size: int,
                 out_channels: int) -> None:
        super().__init__()
        self.kernel_size = kernel_size
        convs = []
        c = in_channels
        for _ in range(layers):
            convs.append(nn.Conv2d(c, kernels, kernel_size))
            c = kernels
        self.hidden = nn.ModuleList(convs)
        self.out = nn.Conv2d(c, out_channels, 1)

    def _uniform(self, wrap: torch.Tensor) -> bool | None:
        """The wrap flag where it is one for the whole batch and cheap to know, else None.

        A uniform batch (one depth of a hierarchy) can use the conv's own zero padding, or one
        circular pad, instead of the gather-and-select: a sizeable share of these tiny convs'
        time. Only checked on the CPU, where it costs no device synchronization.
        """
        k = self.kernel_size
        if wrap.device.type != "cpu" or k % 2 == 0 or k > 2 * SPLIT + 1 or wrap.numel() == 0:
            return None
        if bool(wrap.all()):
            return True
        return False if not bool(wrap.any()) else None

    def forward(self, x: torch.Tensor, wrap: torch.Tensor) -> torch.Tensor:
        uniform = self._uniform(wrap)
        half = (self.kernel_size - 1) // 2
        for conv in self.hidden:
            if uniform is None:
                x = conv(pad_direction(x, wrap, self.kernel_size))
            elif uniform:
                x = F.conv2d(F.pad(x, (half, half, 0, 0), mode="circular"), conv.weight,
                             conv.bias, padding=(half, 0))
            else:
                x = F.conv2d(x, conv.weight, conv.bias, padding=half)
            x = F.relu(x)
        return self.out(x)


def grid_from_blocks(x: torch.Tensor) -> torch.Tensor:
    """(B, 16, C, H, W) per-pixel child features -> (B*H*W, C, 4, 4) direction grids, pixel-major
    (row ``(b * H + y) * W + x``), grid cell (a, b) = child slot 4 a + b."""
    bsz, _, c, h, w = x.shape
    return x.view(bsz, SPLIT, SPLIT, c, h, w).permute(0, 4, 5, 3, 1, 2).reshape(
        bsz * h * w, c, SPLIT, SPLIT)


def blocks_from_grid(x: torch.Tensor, batch: int, height: int, width: int) -> torch.Tensor:
    """The inverse of ``grid_from_blocks``: (B*H*W, C, 4, 4) -> (B, 16, C, H, W)."""
    c = x.shape[1]
    return x.view(batch, height, width, c, SPLIT, SPLIT).permute(0, 4, 5, 3, 1, 2).reshape(
        batch, CHILDREN, c, height, width)


def per_block(g: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """[g, x_j] for every child j as a batch of images: g (B, G, H, W), x (B, 16, C, H, W) ->
    (B*16, G + C, H, W), row ``b * 16 + j``."""
    bsz, _, c, h, w = x.shape
    gj = g[:, None].expand(bsz, CHILDREN, g.shape[1], h, w)
    return torch.cat([gj, x], 2).reshape(bsz * CHILDREN, g.shape[1] + c, h, w)


def per_cell(g: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """[x_j, g] on every cell of every pixel's grid: g (B, G, H, W), x (B, 16, C, H, W) ->
    (B*H*W, C + G, 4, 4), rows as ``grid_from_blocks``."""
    bsz, _, _, h, w = x.shape
    gj = g[:, None].expand(bsz, CHILDREN, g.shape[1], h, w)
    return grid_from_blocks(torch.cat([x, gj], 2))
