"""The R-network's energy-conserving output: a filter of the neighbours' samples, reshaped.

A network that outputs the 16 child values directly can lose energy in ways no loss sees at a
glance: it can trust a dark sample and doubt a bright one. The conserving output builds each
pixel's field (pixel ``i``, channel ``c``) from the sample means of the pixels ``k`` in a
``K x K`` window around it, with weights ``w_ik`` that come from the **geometric channels only**
(normals, positions, depths, their variances and gradients: traced with their own seed,
independent of the samples), never from the radiance:

- **the weights**: a cross-bilateral kernel (Kalantari et al. 2015's filter, its bandwidths
  learned per pixel)::

      w_ik = softmax_k( -sum_f a_if (g_if - g_kf)^2  -  b_i |k - i|^2 / (K // 2)^2 )

  over the valid ``k``: only pixels of the same tile mix (a tile's pixels share its hierarchy,
  so the same parent, and its scale); pixels outside the crop, pixels that hold no parent and
  neighbours whose parent is less than ``MIN_COVER`` above their surface have no weight; the
  pixel itself always has. ``a_if, b_i >= 0`` are a small CNN's outputs through a softplus,
  started at one global bandwidth per channel: a kernel that cannot die into one fixed blur,
  since the bandwidths' gradients never vanish together. The CNN reads the same channels and
  the mean number of samples a child holds (``counts``: the sampling plan, not the samples'
  values), so the filter can be wide at 1 sample a block and narrow at 16; and all bandwidths
  start scaled by ``counts ** count_exponent`` (the starting bandwidths are those of 1 sample a
  child).
- **the integral** ``P_i``: the weighted parent sample means ``p_k`` (the mean of the 16
  children's sample means, each an unbiased estimate of the parent's covered mean), each over
  its parent's covered fraction ``C_k`` and back at the pixel's own ``C_i``::

      P_i = C_i * sum_k w_ik p_k / C_k

  so ``E[P_i] = sum_k w_ik E[p_k] / C_k * C_i``: the pixel's own expected energy wherever its
  neighbours see its field, for any weights, trained or not.
- **the shape**: the same filter of the children's sample means, ``mt_ij = sum_k w_ik m_kj``,
  times the network's correction ``exp(l_ij)`` and the child's covered fraction ``c_ij`` (no
  energy below the surface)::

      s_ij = c_ij exp(l_ij) (mt_ij + PRIOR mean_j mt_ij) / sum_j (...)

  The network's last layer starts at 0, so the untrained field is the filter itself.

The covered child values are ``16 P_i s_ij``: their mean over the children is ``P_i``, whatever
the network says. The output is in the inputs' tile units, like the direct one.

**Fireflies spread over the tile** (``spread_level``, off when None). A heavy-tailed sample (a
caustic, a small light found by one sample in thousands) is unbiased but holds more error than
the whole field: no window of pixels averages it down. Every child mean whose luminance is above
``spread_level`` times its tile's winsorized mean keeps that much in place (it goes through the
filter above); the excess is pooled per tile and child and shared over the tile's pixels by
their covered fractions::

    X_ij = c_ij sum_k x_kj / sum_k c_kj

Child ``j`` is the same direction for every pixel of the tile (they share the hierarchy), so the
light stays where it came from in direction and only spreads in space; each tile keeps the
energy of each child exactly (the children's mean is ``P_i + mean_j X_ij``).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from pipeline.directions.blocks import CHILDREN
from pipeline.imaging import LUMINANCE
from pipeline.networks.inputs import GRADIENTS
from pipeline.networks.layers import image_stack

MIN_COVER = 0.05
"""A neighbour whose parent lies less than this far above its surface gives no weight (its
``p_k / C_k`` would divide noise by almost nothing)."""
PRIOR = 0.1
"""The share of the filtered parent mean added to every filtered child mean in the shape."""
FEATURE_BANDWIDTH = 0.1
"""The starting ``a_f``: ten standard deviations of a channel between two pixels cost a logit
(the untrained filter's best of 1, 0.3, 0.1 and 0.03 on the shared scenes: docs/train_r.md)."""
SPATIAL_BANDWIDTH = 1.0
"""The starting ``b``: the window's corner costs two logits against its centre."""
TINY = 1e-30


def geometric_channels(g_channels: int) -> list[int]:
    """The G channels the kernel's weights may depend on: all but the radiance gradients
    (``networks.inputs.GRADIENTS``), which are made from the samples."""
    return [c for c in range(g_channels) if not GRADIENTS.start <= c < GRADIENTS.stop]


def _inverse_softplus(y: float) -> float:
    return float(torch.log(torch.expm1(torch.tensor(y))))


class IntegralKernel(nn.Module):
    """Kernel logits (B, K^2, H, W) from the geometric channels of ``g``: the cross-bilateral
    weights of the module docstring, before the validity mask."""

    def __init__(self, g_channels: int, size: int, layers: int, kernels: int,
                 count_exponent: float = 0.0) -> None:
        super().__init__()
        self.count_exponent = count_exponent
        if size % 2 != 1:
            raise ValueError(f"the integral kernel's size must be odd, got {size}")
        self.size = size
        self.channels = geometric_channels(g_channels)
        c = len(self.channels)
        self.stack = image_stack(c + 1, layers, kernels, 3) if layers else None
        self.out = nn.Conv2d(kernels if layers else c + 1, c + 1, 1)
        start = [_inverse_softplus(FEATURE_BANDWIDTH)] * c + [_inverse_softplus(SPATIAL_BANDWIDTH)]
        self.log_bandwidth = nn.Parameter(torch.tensor(start))
        r = size // 2
        dy, dx = torch.meshgrid(torch.arange(-r, r + 1), torch.arange(-r, r + 1), indexing="ij")
        spatial = (dx ** 2 + dy ** 2).flatten().float() / max(r, 1) ** 2
        self.register_buffer("spatial", spatial, persistent=False)

    def start(self) -> None:
        """The per-pixel part at 0 (after ``xavier_init``): every pixel starts at the global
        bandwidths."""
        with torch.no_grad():
            self.out.weight.zero_()
            self.out.bias.zero_()

    def bandwidths(self, g: torch.Tensor, counts: torch.Tensor | None = None) -> torch.Tensor:
        """(B, F + 1, H, W) the per-pixel ``a_if`` and, last, ``b_i``, from the geometric
        channels and the samples each child holds (``counts``, module docstring)."""
        n = (torch.zeros_like(g[:, :1]) if counts is None
             else torch.log1p(CHILDREN * counts.to(g)[:, None]))
        x = torch.cat([g[:, self.channels], n], 1)
        h = self.stack(x) if self.stack is not None else x
        band = F.softplus(self.out(h) + self.log_bandwidth[None, :, None, None])
        if counts is None or self.count_exponent == 0:
            return band
        # Kernel regression's rule: the more samples, the narrower the window that is worth
        # its bias; the CNN above refines it per pixel.
        n = counts.to(g)[:, None].clamp(min=1.0 / CHILDREN)
        return band * n ** self.count_exponent

    def forward(self, g: torch.Tensor, counts: torch.Tensor | None = None) -> torch.Tensor:
        b, _, h, w = g.shape
        k2 = self.size * self.size
        band = self.bandwidths(g, counts)
        logits = -band[:, -1:] * self.spatial.to(g)[None, :, None, None]  # (B, K^2, H, W)
        if self.channels:
            x = g[:, self.channels]
            r = self.size // 2
            xp = F.pad(x, (r, r, r, r))
            a = band[:, :-1]
            # One shifted window at a time: the (B, F, K^2, H, W) differences are never held.
            feat = torch.stack([(a * (xp[:, :, dy:dy + h, dx:dx + w] - x) ** 2).sum(1)
                                for dy, dx in (divmod(k, self.size) for k in range(k2))], 1)
            logits = logits - feat
        return logits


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


def kernel_weights(logits: torch.Tensor, cover: torch.Tensor, tiles: torch.Tensor | None,
                   size: int) -> tuple[torch.Tensor, torch.Tensor]:
    """The normalized weights (B, K^2, H, W) over each pixel's valid neighbours from the kernel
    ``logits`` (B, K^2, H, W), the parents' covered fractions ``cover`` (B, H, W) and the
    pixels' ``tiles`` (``tile_ids``); and which pixels may lend (B, H, W) bool."""
    b, _, h, w = logits.shape
    pad = size // 2
    ids = tile_ids(tiles, (b, h, w), logits.device)
    ok = (ids >= 0) & (cover >= MIN_COVER)
    # Neighbours' ids + 1 (0: outside the crop, or not usable), compared with the pixel's own.
    code = torch.where(ok, ids + 1, 0).to(logits.dtype)[:, None]
    nb = F.unfold(code, size, padding=pad).view(b, size * size, h, w)
    vu = (nb > 0) & (nb == (ids + 1).to(logits.dtype)[:, None])
    vu[:, size * size // 2] = True
    return torch.softmax(logits.masked_fill(~vu, float("-inf")), 1), ok


def mix(values: torch.Tensor, wts: torch.Tensor, ok: torch.Tensor, size: int) -> torch.Tensor:
    """(B, C, H, W) ``sum_k w_ik v_k`` of the lenders' ``values`` (B, C, H, W); the pixel's own
    term is its own value whether it may lend or not."""
    b, c, h, w = values.shape
    r = size // 2
    v = F.pad(torch.where(ok[:, None], values, 0.0), (r, r, r, r))
    centre = size * size // 2
    # A sum of shifted windows, not an unfolded (B, C, K^2, H, W) copy: the same terms in the
    # same order, without the K^2-times larger intermediate.
    out = wts[:, None, centre] * values
    for k in range(size * size):
        if k == centre:
            continue
        dy, dx = divmod(k, size)
        out = out + wts[:, None, k] * v[:, :, dy:dy + h, dx:dx + w]
    return out


def _integral(p: torch.Tensor, cover: torch.Tensor, wts: torch.Tensor, ok: torch.Tensor,
              size: int) -> torch.Tensor:
    # The pixel's own term is its own p / C even where C is below MIN_COVER (it is then the
    # only term it trusts less than its neighbours', not a division by zero).
    return mix(p / cover.clamp(min=MIN_COVER)[:, None], wts, ok, size) * cover[:, None]


def parent_integral(p: torch.Tensor, cover: torch.Tensor, tiles: torch.Tensor | None,
                    logits: torch.Tensor, size: int) -> torch.Tensor:
    """(B, 3, H, W) ``P_i`` of the module docstring from the parent sample means ``p``
    (B, 3, H, W), the parents' covered fractions ``cover`` (B, H, W), the pixels' tiles
    ``tiles`` (B, H, W; ``tile_ids``) and the kernel ``logits`` (B, K^2, H, W)."""
    wts, ok = kernel_weights(logits, cover, tiles, size)
    return _integral(p, cover, wts, ok, size)


WINSOR_ROUNDS = 3
"""Rounds of the tile's winsorized mean luminance (each clips at ``spread_level`` times the last
round's mean): one firefly of luminance ``F`` among ``N`` child means moves round ``n``'s mean by
about ``level^n F / N^(n+1)``."""


def _tile_sums(x: torch.Tensor, key: torch.Tensor, bins: int) -> torch.Tensor:
    """(bins, *x.shape[2:]) sums of ``x`` (B, P, ...) over the pixels ``P`` of each tile bin
    ``key`` (B, P)."""
    flat = x.flatten(0, 1)
    out = torch.zeros((bins,) + flat.shape[1:], dtype=x.dtype, device=x.device)
    return out.index_add_(0, key.flatten(), flat)


def _tile_keys(tiles: torch.Tensor | None, shape: tuple[int, int, int],
               device: torch.device) -> tuple[torch.Tensor, int]:
    """(B, P) bin of every pixel (its example's tile; the last bin: no tile) and the bins."""
    b = shape[0]
    ids = tile_ids(tiles, shape, device).flatten(1)
    valid = ids >= 0
    tiles_per = int(ids.max()) + 1 if bool(valid.any()) else 0
    bins = b * tiles_per + 1
    key = torch.where(valid, ids + tiles_per * torch.arange(b, device=device)[:, None], bins - 1)
    return key, bins


def spread_fireflies(m: torch.Tensor, cov: torch.Tensor, tiles: torch.Tensor | None,
                     level: float) -> tuple[torch.Tensor, torch.Tensor]:
    """The child means ``m`` (B, 16, 3, H, W) split into what stays in place and the excess
    shared over the tile (module docstring), both (B, 16, 3, H, W); ``cov`` (B, 16, H, W) the
    children's covered fractions, ``tiles`` as ``tile_ids``. Pixels of no tile keep theirs."""
    b, n, _, h, w = m.shape
    key, bins = _tile_keys(tiles, (b, h, w), m.device)
    if bins == 1:
        return m, torch.zeros_like(m)
    lum = torch.einsum("bnchw,c->bnhw", m, torch.as_tensor(LUMINANCE).to(m))
    lum = lum.flatten(2).transpose(1, 2)  # (B, P, 16)
    c = cov.flatten(2).transpose(1, 2)  # (B, P, 16)
    weight = _tile_sums(c, key, bins).sum(1).clamp(min=TINY)  # covered children per tile
    cap = torch.full((bins,), float("inf"), dtype=m.dtype, device=m.device)
    for _ in range(WINSOR_ROUNDS):
        mean = _tile_sums(torch.minimum(lum, cap[key][..., None]), key, bins).sum(1) / weight
        cap = level * mean
    cap[-1] = float("inf")
    over = lum > cap[key][..., None]  # (B, P, 16)
    keep = torch.where(over, cap[key][..., None] / lum.clamp(min=TINY), 1.0)
    keep = keep.transpose(1, 2).reshape(b, n, 1, h, w)
    kept = m * keep
    excess = (m - kept).flatten(3).permute(0, 3, 1, 2)  # (B, P, 16, 3)
    pooled = _tile_sums(excess, key, bins) / _tile_sums(c, key, bins).clamp(min=TINY)[..., None]
    pooled[-1] = 0.0
    spread = c[..., None] * pooled[key]  # (B, P, 16, 3)
    return kept, spread.permute(0, 2, 3, 1).reshape(b, n, 3, h, w)


def conserve(logits: torch.Tensor, r: torch.Tensor, kernel_logits: torch.Tensor,
             coverage: torch.Tensor | None, tiles: torch.Tensor | None, size: int,
             spread_level: float | None = None) -> torch.Tensor:
    """The covered child values (B, 16, 3, H, W) from the network's shape ``logits``
    (B, 16, 3, H, W), the encoded children ``r`` (B, 16, C, H, W; channels 0-2
    ``log1p(mean / s)``), the ``kernel_logits`` (B, K^2, H, W), the children's ``coverage``
    (B, 16, H, W; None: 1), the pixels' ``tiles`` (B, H, W; ``tile_ids``) and the fireflies'
    ``spread_level`` (None: none spread)."""
    b, _, _, h, w = logits.shape
    m = torch.expm1(r[:, :, :3].to(logits.dtype)).clamp(min=0)  # (B, 16, 3, H, W)
    cov = (torch.ones((b, CHILDREN, h, w), dtype=logits.dtype, device=logits.device)
           if coverage is None else coverage.to(logits.dtype))
    spread = None
    if spread_level is not None:
        m, spread = spread_fireflies(m, cov, tiles, spread_level)
    p = m.mean(1)  # (B, 3, H, W): each child mean already counts its uncovered part as 0
    big_c = cov.mean(1)  # (B, H, W)
    wts, ok = kernel_weights(kernel_logits, big_c, tiles, size)
    total = _integral(p, big_c, wts, ok, size)  # (B, 3, H, W)
    mt = mix(m.flatten(1, 2), wts, ok, size).view_as(m)  # the filtered children
    lg = logits + torch.log(mt + PRIOR * mt.mean(1, keepdim=True) + TINY)
    lg = lg - lg.amax(1, keepdim=True)
    e = cov[:, :, None] * torch.exp(lg)
    shape = e / e.sum(1, keepdim=True).clamp(min=TINY)
    out = CHILDREN * total[:, None] * shape
    return out if spread is None else out + spread
