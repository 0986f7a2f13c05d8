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
"""

from __future__ import annotations

import torch

TARGET_CLIP = 1e3
REL_EPS = 0.01
"""In the tile's normalized units (the evaluation floors at 0.01 times the pixel's GT level
squared instead: the GT may not weigh the loss)."""


def l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Masked mean squared error; prediction, target (B, 16, 3, H, W), mask (B, H, W)."""
    m = mask[:, None, None].to(prediction.dtype)
    err = (prediction - target.clamp(max=TARGET_CLIP)) ** 2 * m
    return err.sum() / (m.sum() * prediction.shape[1] * prediction.shape[2]).clamp(min=1.0)


def rel_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Masked relative squared error, weighted by the detached prediction (module docstring)."""
    m = mask[:, None, None].to(prediction.dtype)
    w = 1.0 / (prediction.detach() ** 2 + REL_EPS)
    err = (prediction - target.clamp(max=TARGET_CLIP)) ** 2 * w * m
    return err.sum() / (m.sum() * prediction.shape[1] * prediction.shape[2]).clamp(min=1.0)


def log_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """The biased counter-example: L2 between log1p of the clamped prediction and the target."""
    m = mask[:, None, None].to(prediction.dtype)
    err = (torch.log1p(prediction.clamp(min=0)) - torch.log1p(target.clamp(min=0))) ** 2 * m
    return err.sum() / (m.sum() * prediction.shape[1] * prediction.shape[2]).clamp(min=1.0)


LOSSES = {"rel-l2": rel_l2, "l2": l2, "log-l2": log_l2}
