"""Shrink an R-network's values toward the children's own sample means (DESIGN.md section 5).

The network's value ``x`` of a child is treated as a prior worth ``n0`` samples and combined with
the child's ``n`` samples of mean ``m``::

    (n0 x + n m) / (n0 + n)

Where the network is better than a few samples (low spb, the paper's regime) it dominates; where
a child has many samples their mean takes over, so the reconstruction keeps improving with spb
instead of staying at the network's own error (which does not fall as samples are added). An
empty child (``n = 0``) keeps the network's value. ``n0`` is chosen per checkpoint on the
validation split (``train_r``) and stored with the weights (``prior_samples``); None means no
shrinking. A blend whose weight depends only on the inputs (the counts) adds no bias beyond the
network's own: both terms estimate the same child mean.
"""

from __future__ import annotations

from typing import TypeVar

import numpy as np
import torch

A = TypeVar("A", np.ndarray, torch.Tensor)


def shrink(value: A, mean: A, count: A, prior_samples: float | None) -> A:
    """``(n0 value + count mean) / (n0 + count)`` elementwise (``count`` broadcasts over the RGB
    axis); ``value`` unchanged when ``prior_samples`` is None."""
    if prior_samples is None:
        return value
    if prior_samples <= 0:
        raise ValueError(f"prior_samples must be > 0 (None: no shrinking), got {prior_samples}")
    n0 = float(prior_samples)
    return (n0 * value + count * mean) / (n0 + count)
