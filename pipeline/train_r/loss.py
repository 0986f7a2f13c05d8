"""The R-network's training loss, and why it does not learn the GT's noise (paper section 6.1).

The GT block means are Monte Carlo estimates themselves: a 256^2 cell at 2 samples carries a
relative error near 200 %. A loss whose minimizer is the conditional mean of the target learns
the clean field from noisy targets, because zero-mean noise averages out in the mean. ``l2`` is
the masked mean of ``(prediction - GT / s)^2`` with ``s`` the per-tile scale computed from the
inputs (``examples``), so for every input the minimizer is ``E[GT | input] / s``: unbiased. The
HDR range is handled by ``s`` and by the log-encoded inputs, not by a nonlinear loss.

``rel_l2`` (the default) is the same squared error divided by ``sg(x)^2 + REL_EPS``, with
``sg(x)`` the prediction itself with its gradient stopped (the relative L2 of Noise2Noise,
Lehtinen et al. 2018). Its gradient ``2 (x - y) / (sg(x)^2 + eps)`` has expectation 0 exactly
at ``x = E[y]``, because the weight does not depend on the target: still the conditional mean
under zero-mean noise. It weighs errors as the evaluation does (relative, so a dark child counts
as much as a bright one), where plain ``l2`` spends the network on the brightest children.

``log_l2`` (L2 between ``log1p`` of both) is kept as the counter-example: its minimizer is the
geometric-like mean ``exp E[log1p(y)] - 1``, below the mean of a noisy target (Jensen), so it
learns a biased, darker field; the tests show it failing where ``l2`` succeeds.

``TARGET_CLIP`` bounds a normalized target: a child more than that many times brighter than its
tile's mean sample (a light the sparse samples missed) is clipped for the loss only, which keeps
one such block from dominating a batch; it biases only those blocks, and says so here.

``level_l2`` weighs each child's squared error by ``1 / (|sg(x)| E + REL_EPS E^2)`` with ``E``
the pixel's GT level (its mean radiance over the whole square, the evaluation's reference), in
place of ``rel_l2``'s ``1 / (sg(x)^2 + REL_EPS)``. ``rel_l2``'s weight saturates where the
prediction is too bright: a child predicted at 30 times a dark pixel's level costs about 1, as a
100 % error does, where the evaluation charges it 1e4. With ``sg(x) E`` the cost grows with the
overestimate (about 30 there), a child at the pixel's level is weighed as ``rel_l2`` weighs it,
and a correct bright child (a light, ``x = k E``) costs ``k`` times its relative error squared,
not more. ``E`` is the mean of the pixel's whole GT field, of which a depth-d child is a
``16^-d`` share: that correlation biases the minimizer by about ``-r_E^2`` at depth 1, with
``r_E`` the relative error of ``E`` (the dataset card's median per base scene: 0.1-13 %, so
below 2 %), and negligibly deeper down.
"""

from __future__ import annotations

import torch

TARGET_CLIP = 1e3
REL_EPS = 0.01
"""In the tile's normalized units for ``rel_l2``; times the pixel's level squared for
``level_l2`` (as the evaluation floors)."""


def l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
       reference: torch.Tensor | None = None) -> torch.Tensor:
    """Masked mean squared error; prediction, target (B, 16, 3, H, W), mask (B, H, W) (every
    loss takes the pixels' GT levels ``reference`` (B, H, W); only ``level_l2`` reads it)."""
    m = mask[:, None, None].to(prediction.dtype)
    err = (prediction - target.clamp(max=TARGET_CLIP)) ** 2 * m
    return err.sum() / (m.sum() * prediction.shape[1] * prediction.shape[2]).clamp(min=1.0)


def rel_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
           reference: torch.Tensor | None = None) -> torch.Tensor:
    """Masked relative squared error, weighted by the detached prediction (module docstring)."""
    m = mask[:, None, None].to(prediction.dtype)
    w = 1.0 / (prediction.detach() ** 2 + REL_EPS)
    err = (prediction - target.clamp(max=TARGET_CLIP)) ** 2 * w * m
    return err.sum() / (m.sum() * prediction.shape[1] * prediction.shape[2]).clamp(min=1.0)


def log_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
           reference: torch.Tensor | None = None) -> torch.Tensor:
    """The biased counter-example: L2 between log1p of the clamped prediction and the target."""
    m = mask[:, None, None].to(prediction.dtype)
    err = (torch.log1p(prediction.clamp(min=0)) - torch.log1p(target.clamp(min=0))) ** 2 * m
    return err.sum() / (m.sum() * prediction.shape[1] * prediction.shape[2]).clamp(min=1.0)


LEVEL_MIN = 1e-6
"""The floor of a pixel's level, in the tile's units (a pixel black in the GT)."""


def level_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
             reference: torch.Tensor | None = None) -> torch.Tensor:
    """Masked squared error weighed by the detached prediction times the pixel's GT level
    ``reference`` (B, H, W) (module docstring)."""
    if reference is None:
        raise ValueError("level-l2 needs the pixels' GT levels (reference)")
    m = mask[:, None, None].to(prediction.dtype)
    e = reference.clamp(min=LEVEL_MIN)[:, None, None]
    w = 1.0 / (prediction.detach().abs() * e + REL_EPS * e ** 2)
    err = (prediction - target.clamp(max=TARGET_CLIP)) ** 2 * w * m
    return err.sum() / (m.sum() * prediction.shape[1] * prediction.shape[2]).clamp(min=1.0)


LOSSES = {"rel-l2": rel_l2, "level-l2": level_l2, "l2": l2, "log-l2": log_l2}
