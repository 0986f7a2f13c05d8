"""Per-pixel sample statistics of every block of a hierarchy, from its leaves' samples.

The radiance features R^j of paper section 4.1 / DESIGN.md section 4 (mean RGB of the samples in
block j, their variance averaged over RGB, zero where there are none) for every child entry of a
``HierarchyLayout``: a leaf's are its own samples'; an internal block's are those of the samples of
the leaves inside it, so a parent whose children were refined still sees all of its samples.

Leaves inside a block are weighted by **area**, not by sample count: the leaves of a refined region
hold more samples per area, and a count-weighted mean would lean toward them; the area-weighted mean
of leaf means estimates the block's value (its cosine-weighted mean radiance, DESIGN.md section 3)
without that bias. Leaves without samples are left out and the others' weights renormalized. The
variance is the law of total variance over the leaves (mean within-leaf variance plus the spread of
the leaf means), which is what the sample variance of uniform samples in the block estimates - the
feature the training buffers hold. Everything is linear radiance; the caller's encoding (log,
per-tile scale) is applied afterwards. Computed bottom-up, one vectorized step per depth.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch

from pipeline.directions.blocks import CHILDREN
from pipeline.networks.layout import HierarchyLayout


@dataclass(frozen=True)
class LeafSamples:
    """One tile's samples, per pixel (P = H * W, row-major) and leaf (canonical leaf order)."""

    mean: torch.Tensor | np.ndarray
    """(P, L, 3) mean RGB radiance of the leaf's samples (linear)."""
    var: torch.Tensor | np.ndarray
    """(P, L) their sample variance averaged over RGB (0 for one sample)."""
    count: torch.Tensor | np.ndarray
    """(P, L) number of samples; 0 marks a leaf without samples (its mean and var are ignored)."""


@dataclass(frozen=True)
class ChildStats:
    """Statistics of every child entry (16 n + s of ``HierarchyLayout``), per pixel."""

    mean: torch.Tensor
    """(P, 16 N, 3) area-weighted mean of the leaf means inside the block (0 where none)."""
    var: torch.Tensor
    """(P, 16 N) total variance, averaged over RGB (0 where no samples)."""
    count: torch.Tensor
    """(P, 16 N) samples inside the block."""
    coverage: torch.Tensor
    """(P, 16 N) fraction of the block's area covered by leaves with samples."""


def _cat_samples(layout: HierarchyLayout, samples: Sequence[LeafSamples],
                 device: torch.device, dtype: torch.dtype) -> tuple[torch.Tensor, ...]:
    if len(samples) != layout.tiles:
        raise ValueError(f"need one LeafSamples per tile ({layout.tiles}), got {len(samples)}")
    means, vars_, counts = [], [], []
    for t, s in enumerate(samples):
        m = torch.as_tensor(s.mean, device=device, dtype=dtype)
        v = torch.as_tensor(s.var, device=device, dtype=dtype)
        c = torch.as_tensor(s.count, device=device, dtype=dtype)
        n_leaves = int(layout.leaf_start[t + 1] - layout.leaf_start[t])
        if m.ndim != 3 or m.shape[1:] != (n_leaves, 3) or v.shape != m.shape[:2] \
                or c.shape != m.shape[:2] or (t and m.shape[0] != means[0].shape[0]):
            raise ValueError(f"tile {t}: expected mean (P, {n_leaves}, 3), var and count "
                             f"(P, {n_leaves}) with the same P for all tiles; got "
                             f"{tuple(m.shape)}, {tuple(v.shape)}, {tuple(c.shape)}")
        means.append(m)
        vars_.append(v)
        counts.append(c)
    return torch.cat(means, 1), torch.cat(vars_, 1), torch.cat(counts, 1)


def child_stats(layout: HierarchyLayout, samples: Sequence[LeafSamples],
                device: torch.device | str = "cpu",
                dtype: torch.dtype = torch.float32) -> ChildStats:
    """The statistics of every block of every tile (module docstring), on ``device``."""
    mean_l, var_l, count_l = _cat_samples(layout, samples, torch.device(device), dtype)
    p, e = mean_l.shape[0], layout.entries
    has = count_l > 0
    zero = torch.zeros((), device=mean_l.device, dtype=dtype)
    leaf_child = torch.as_tensor(layout.leaf_child, device=mean_l.device)
    cover = mean_l.new_zeros(p, e)
    mean = mean_l.new_zeros(p, e, 3)
    var = mean_l.new_zeros(p, e)
    count = mean_l.new_zeros(p, e)
    cover[:, leaf_child] = has.to(dtype)
    mean[:, leaf_child] = torch.where(has[..., None], mean_l, zero)
    var[:, leaf_child] = torch.where(has, var_l, zero)
    count[:, leaf_child] = count_l
    # Deepest internal nodes first: a node's entry is filled from its 16 children's entries,
    # which are leaves or nodes one depth down (already filled).
    for depth in range(layout.depths - 1, 0, -1):
        nodes = layout.depth_nodes(depth)
        kids = slice(CHILDREN * nodes.start, CHILDREN * nodes.stop)
        own = torch.as_tensor(layout.node_child[nodes], device=mean_l.device)
        w = cover[:, kids].view(p, -1, CHILDREN)  # each child is 1/16 of the node
        m = mean[:, kids].view(p, -1, CHILDREN, 3)
        wsum = w.sum(-1)
        safe = torch.where(wsum > 0, wsum, torch.ones((), device=w.device, dtype=dtype))
        m_node = (w[..., None] * m).sum(-2) / safe[..., None]
        spread = (m - m_node[:, :, None]).square().mean(-1)  # centred: no cancellation
        v_node = (w * (var[:, kids].view(p, -1, CHILDREN) + spread)).sum(-1) / safe
        cover[:, own] = wsum / CHILDREN
        mean[:, own] = m_node
        var[:, own] = v_node
        count[:, own] = count[:, kids].view(p, -1, CHILDREN).sum(-1)
    return ChildStats(mean=mean, var=var, count=count, coverage=cover)
