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

No target is clipped: a clip at ``k`` times the tile's scale cuts exactly the rare bright
children (a light the sparse samples missed), so the minimiser lies below their mean and the
field loses the energy of its brightest lobes (``tests/train_r/test_loss.py`` shows it).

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

``field_l2`` (the default) is ``level_l2`` with a level that does not come from the GT: each
pixel's level ``E`` is the luminance of the prediction's own parent integral (the mean of its
16 children), detached, floored at ``LEVEL_FRACTION`` of its example's mean level. Every weight
is then a function of the inputs alone, so the minimiser is ``E[GT | input]`` exactly (the GT
level's share of the target biased ``level_l2`` by about ``-r_E^2``). It adds the parent
integral's own squared error, ``parent_weight`` times, over the same weight: the image-space
error of Fig. 7, which a sum of child errors weighs only through their sum.

``score_l2`` is the evaluation's own block error as a loss (``train_r.evaluate``): each child's
squared error and, ``parent_weight`` times, the parent integral's, over ``E^2`` with ``E`` the
pixel's GT level floored at ``LEVEL_FRACTION`` of its example's mean level. ``field_l2`` weighs
by the prediction's own level, which is cheap exactly where a field leaks a bright neighbour
into a dark pixel: a pixel predicted at 30 times its level costs about 1 there and 900 in the
score. ``E`` shares a ``16^-d`` part of its samples with a depth-d child's target, the bias of
``level_l2`` (below 2 %), and the minimiser is otherwise the conditional mean.

**Weighing by samples per block** (``spb_weights``): the raw means' error falls as ``1/spb``,
so at high spb the network has to be much more exact to beat them, while an unweighted loss
spends itself on the low-spb examples, whose errors are largest. Each example's terms are
multiplied by ``spb^a`` over the batch's mean (the manifest's ``spb_weight_exponent``); a
weight that depends only on the input keeps every loss's minimizer where it was.
"""

from __future__ import annotations

import torch

from pipeline.distributed import global_sum
from pipeline.imaging import LUMINANCE

REL_EPS = 0.01
"""In the tile's normalized units for ``rel_l2``; times the pixel's level squared for
``level_l2`` (as the evaluation floors)."""


def _masked_mean(err: torch.Tensor, mask: torch.Tensor, weight: torch.Tensor | None
                 ) -> torch.Tensor:
    """Mean of ``err`` (B, 16, 3, H, W) over the masked pixels' children and channels, each
    example's terms times ``weight`` (B,) (None: 1), over the same count."""
    m = mask[:, None, None].to(err.dtype)
    if weight is not None:
        m = m * weight.to(err.dtype)[:, None, None, None, None]
    # The global batch's count in a data-parallel step (distributed.world): each process's
    # loss is then its share of the one loss of the whole batch.
    count = global_sum(mask.to(err.dtype).sum()) * err.shape[1] * err.shape[2]
    return (err * m).sum() / count.clamp(min=1.0)


def l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
       reference: torch.Tensor | None = None, weight: torch.Tensor | None = None
       ) -> torch.Tensor:
    """Masked mean squared error; prediction, target (B, 16, 3, H, W), mask (B, H, W). Every
    loss takes the pixels' GT levels ``reference`` (B, H, W) (only ``level_l2`` reads it) and
    per-example weights ``weight`` (B,)."""
    return _masked_mean((prediction - target) ** 2, mask, weight)


def rel_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
           reference: torch.Tensor | None = None, weight: torch.Tensor | None = None
           ) -> torch.Tensor:
    """Masked relative squared error, weighted by the detached prediction (module docstring)."""
    w = 1.0 / (prediction.detach() ** 2 + REL_EPS)
    return _masked_mean((prediction - target) ** 2 * w, mask, weight)


def log_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
           reference: torch.Tensor | None = None, weight: torch.Tensor | None = None
           ) -> torch.Tensor:
    """The biased counter-example: L2 between log1p of the clamped prediction and the target."""
    err = (torch.log1p(prediction.clamp(min=0)) - torch.log1p(target.clamp(min=0))) ** 2
    return _masked_mean(err, mask, weight)


LEVEL_MIN = 1e-6
"""The floor of a pixel's level, in the tile's units (a pixel black in the GT)."""


def level_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
             reference: torch.Tensor | None = None, weight: torch.Tensor | None = None
             ) -> torch.Tensor:
    """Masked squared error weighed by the detached prediction times the pixel's GT level
    ``reference`` (B, H, W) (module docstring)."""
    if reference is None:
        raise ValueError("level-l2 needs the pixels' GT levels (reference)")
    e = reference.clamp(min=LEVEL_MIN)[:, None, None]
    w = 1.0 / (prediction.detach().abs() * e + REL_EPS * e ** 2)
    return _masked_mean((prediction - target) ** 2 * w, mask, weight)


def spb_weights(spb: torch.Tensor, exponent: float) -> torch.Tensor:
    """Per-example loss weights ``spb^exponent`` over their batch mean (exponent 0: all 1)."""
    w = spb.to(torch.float32) ** exponent
    n = global_sum(torch.tensor(float(w.numel()), device=w.device))
    return w / (global_sum(w.sum()) / n).clamp(min=1e-12)


LEVEL_FRACTION = 0.01
"""``field_l2``, ``score_l2``: a pixel's level is floored at this fraction of its example's mean
level."""


def own_level(prediction: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, H, W) each pixel's level from the detached prediction: the luminance of its parent
    integral, floored at ``LEVEL_FRACTION`` of the mean over the example's masked pixels and at
    ``LEVEL_MIN``."""
    lum = torch.as_tensor(LUMINANCE, dtype=prediction.dtype, device=prediction.device)
    e = torch.einsum("bjchw,c->bhw", prediction.detach().clamp(min=0), lum) / prediction.shape[1]
    return floored_level(e, mask)


def floored_level(e: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """(B, H, W) the levels ``e`` floored at ``LEVEL_FRACTION`` of their mean over each
    example's masked pixels and at ``LEVEL_MIN`` (as the evaluation floors its levels)."""
    m = mask.to(e.dtype)
    tile = (e * m).sum((1, 2)) / m.sum((1, 2)).clamp(min=1)
    return torch.maximum(e, LEVEL_FRACTION * tile[:, None, None]).clamp(min=LEVEL_MIN)


def field_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
             reference: torch.Tensor | None = None, weight: torch.Tensor | None = None,
             parent_weight: float = 1.0) -> torch.Tensor:
    """The children's and the parent integral's squared errors over the detached prediction
    times the pixel's own detached level (module docstring); ``reference`` is not read."""
    e = own_level(prediction, mask)[:, None, None]  # (B, 1, 1, H, W)
    w = 1.0 / (prediction.detach().abs() * e + REL_EPS * e ** 2)
    kids = _masked_mean((prediction - target) ** 2 * w, mask, weight)
    if not parent_weight:
        return kids
    px, py = prediction.mean(1, keepdim=True), target.mean(1, keepdim=True)
    wp = 1.0 / (px.detach().abs() * e + REL_EPS * e ** 2)
    return kids + parent_weight * _masked_mean((px - py) ** 2 * wp, mask, weight)


def score_l2(prediction: torch.Tensor, target: torch.Tensor, mask: torch.Tensor,
             reference: torch.Tensor | None = None, weight: torch.Tensor | None = None,
             parent_weight: float = 1.0) -> torch.Tensor:
    """The children's and the parent integral's squared errors over the pixel's squared GT
    level ``reference`` (B, H, W), floored as the evaluation floors it (module docstring)."""
    if reference is None:
        raise ValueError("score-l2 needs the pixels' GT levels (reference)")
    w = 1.0 / floored_level(reference, mask)[:, None, None] ** 2
    kids = _masked_mean((prediction - target) ** 2 * w, mask, weight)
    if not parent_weight:
        return kids
    px, py = prediction.mean(1, keepdim=True), target.mean(1, keepdim=True)
    return kids + parent_weight * _masked_mean((px - py) ** 2 * w, mask, weight)


LOSSES = {"score-l2": score_l2, "field-l2": field_l2, "rel-l2": rel_l2, "level-l2": level_l2,
          "l2": l2, "log-l2": log_l2}
