"""A learned, input-dependent blend of the R-network's values with the children's own samples.

The fixed prior (``shrink``) weighs every child's sample mean by ``n / (n0 + n)`` whatever the
samples say. The blend head instead gives each child a weight ``w`` in (0, 1) from what is
known at render time about it, per pixel (a 1 x 1 MLP over five features, in the tile's units)::

    log1p(n), log1p(var / s^2), log1p(lum x), log1p(lum m), log1p(lum x) - log1p(lum m)

and, with ``context`` (the default), two more that say how well the network agrees with the
samples around the child: the mean of ``(log1p(lum x) - log1p(lum m))^2`` over the pixel's
children that have samples, and over the whole example (one parent of one tile), each
``log1p``-encoded. A network that is wrong on a scene it has never seen disagrees with the
samples everywhere there, beyond what the samples' own noise explains; a head that sees only
one child cannot tell that from one noisy sample. The child's value becomes
``(1 - w) x + w m``. ``w`` can stay low where the samples disagree
with each other or with the network (one sample that found a light: a firefly) and go to 1 where
they agree; it is 0 where the child has no samples (``n = 0``), which keeps the network's value.
Both terms estimate the same child mean and ``w`` depends only on the inputs, so the blend adds
no bias of its own beyond the network's.

It needs the sample count whatever the network's input set: counts are known wherever samples
are. It is trained after the network, with the network frozen (``train_r.refine``), stored in
the same weights file (``networks.io``), and applied after the children's coverage, as in
training: ``RadianceReconstructor.refine`` is ``reconstruct_hierarchy``'s ``refine``.
"""

from __future__ import annotations

import torch
from torch import nn

from pipeline.imaging import LUMINANCE

CHILD_FEATURES = 5
CONTEXT_FEATURES = 2


def _mean_over(v: torch.Tensor, has: torch.Tensor, dims: tuple[int, ...]) -> torch.Tensor:
    return (v * has).sum(dims, keepdim=True) / has.sum(dims, keepdim=True).clamp(min=1)


def blend_features(x: torch.Tensor, r: torch.Tensor, context: bool = True) -> torch.Tensor:
    """(B, 16, F, H, W) from the network's values ``x`` (B, 16, 3, H, W) and the encoded
    children ``r`` (B, 16, 5, H, W: ``log1p(mean / s)``, ``log1p(var / s^2)``, ``log1p(n)``),
    both in the tile's units; F is ``CHILD_FEATURES``, plus ``CONTEXT_FEATURES`` with
    ``context``."""
    lum = torch.as_tensor(LUMINANCE, dtype=x.dtype, device=x.device)[None, None, :, None, None]
    m = torch.expm1(r[:, :, :3].to(x.dtype))
    lx = torch.log1p((x.clamp(min=0) * lum).sum(2, keepdim=True))
    lm = torch.log1p((m.clamp(min=0) * lum).sum(2, keepdim=True))
    f = [r[:, :, 4:5].to(x.dtype), r[:, :, 3:4].to(x.dtype), lx, lm, lx - lm]
    if context:
        has = (r[:, :, 4:5] > 0).to(x.dtype)
        d = (lx - lm) ** 2
        shape = lx.shape
        f += [torch.log1p(_mean_over(d, has, (1,))).expand(shape),
              torch.log1p(_mean_over(d, has, (1, 3, 4))).expand(shape)]
    return torch.cat(f, 2)


class BlendHead(nn.Module):
    """Per child and pixel: ``forward(x, r)`` -> ``(1 - w) x + w m`` (module docstring)."""

    def __init__(self, hidden: int = 16, context: bool = True) -> None:
        super().__init__()
        self.hidden, self.context = hidden, context
        features = CHILD_FEATURES + (CONTEXT_FEATURES if context else 0)
        self.mlp = nn.Sequential(nn.Conv2d(features, hidden, 1), nn.ReLU(),
                                 nn.Conv2d(hidden, hidden, 1), nn.ReLU(),
                                 nn.Conv2d(hidden, 1, 1))
        nn.init.constant_(self.mlp[-1].bias, -2.0)  # start near the network alone (w ~ 0.12)

    def weight(self, x: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        """(B, 16, 1, H, W) the samples' weight ``w``; 0 where a child has no samples."""
        f = blend_features(x, r, self.context)
        b, c, k, h, w = f.shape
        wt = torch.sigmoid(self.mlp(f.reshape(b * c, k, h, w))).reshape(b, c, 1, h, w)
        return wt * (r[:, :, 4:5] > 0).to(x.dtype)

    def forward(self, x: torch.Tensor, r: torch.Tensor) -> torch.Tensor:
        w = self.weight(x, r)
        return (1 - w) * x + w * torch.expm1(r[:, :, :3].to(x.dtype))
