"""Reconstruct whole block hierarchies with an R-network (paper sections 4 and 6; DESIGN.md 5, 7).

The R-network reconstructs one parent's 16 children per pixel; a hierarchy is reconstructed by
applying it to every internal node. ``reconstruct_hierarchy`` does that for a batch of tiles:

- **inputs**: ``g`` (T, G, H, W), one tile's pixel maps per tile (pad edge tiles to the same H, W);
  one ``Hierarchy`` per tile; one ``LeafSamples`` per tile: per pixel (P = H * W, row-major) and
  leaf (the hierarchy's canonical leaf order) the samples' mean RGB, variance and count, linear.
- **per node**: the children's radiance features are the statistics of the samples inside each
  child (``blockstats``: a refined child still sees its descendants' samples), passed through the
  caller's ``encode`` (log, per-tile scale, ...) into network units; the output is mapped back by
  ``decode``. Both get the tile index of every node, so a per-tile or per-pixel scale can be looked
  up. ``wrap`` is True for the roots (depth-0 parents), False below.
- **order**: top-down, one network call per depth over all internal nodes of that depth of all
  tiles (the nodes of one depth are independent; ``max_nodes_per_call`` splits a call that would
  not fit in memory).
- **empty children** (``fill_empty``): a child without samples at a pixel whose parent has a
  reconstructed value (every parent but a root) gets that value as its mean, with variance 0, in
  place of the zeros. The training buffers give every child samples, so a zero there would be a
  dark block the network never saw; the parent's value is the best estimate of the child that the
  hierarchy has. Empty children of a root stay zeros (nothing is known there).
- **uncovered children** (``normals``): given each pixel's normal in its tile's frame, every
  decoded child value is multiplied by the child's fraction above the pixel's own surface
  (``networks.coverage``), as in training: the field is 0 below the surface. A conserving
  network (``net.conserving``, ``networks.conserve``) gets the coverage and the pixels that
  hold the parent (non-zero normals) as arguments instead, and returns covered values.
- **refining** (``refine``): then the caller's ``refine(values, r)`` gets the covered linear
  values and the same inputs ``r`` the network got (``RadianceReconstructor.refine``: the blend
  head of ``networks.blend``, stored with the weights when the checkpoint chose it).
- **shrinking** (``prior_samples``): then each child's value is combined with its own samples'
  mean as a prior worth that many samples (``networks.shrink``), as the checkpoint's metadata
  says (``prior_samples``, chosen on the validation split); None leaves the values as they are.
- **output**: a ``Reconstruction``: the decoded value of every block of every tile (every child
  entry of ``HierarchyLayout``), per pixel, with the leaves' values in canonical leaf order - what
  ``pipeline.directions.guiding`` takes - and the internal nodes' values.

A Q-learning environment calls it after each batch of actions, an evaluation once per image; both
pass their own encode/decode, the ones the network was trained with. Gradients flow unless the
caller wraps the call in ``torch.no_grad()``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch

from pipeline.directions import blocks as B
from pipeline.directions.blocks import CHILDREN
from pipeline.directions.hierarchy import Hierarchy
from pipeline.networks.blockstats import ChildStats, LeafSamples, child_stats
from pipeline.networks.coverage import covered_fraction
from pipeline.networks.layout import HierarchyLayout
from pipeline.networks.shrink import shrink

Network = Callable[[torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
"""(g (B, G, H, W), r (B, 16, C, H, W), wrap (B,)) -> (B, 16, 3, H, W), as ``RNetwork``."""
Encode = Callable[[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor], torch.Tensor]
"""(mean (B, 16, 3, H, W), var (B, 16, 1, H, W), count (B, 16, 1, H, W), tile (B,)) ->
r (B, 16, C, H, W): linear child statistics to network inputs."""
Decode = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""(out (B, 16, 3, H, W), tile (B,)) -> linear values of the same shape."""
Refine = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""(values (B, 16, 3, H, W), r (B, 16, C, H, W)) -> values of the same shape."""


def default_encode(mean: torch.Tensor, var: torch.Tensor, count: torch.Tensor,
                   tile: torch.Tensor) -> torch.Tensor:
    """[mean RGB, variance]: the 4 radiance channels of DESIGN.md section 4, unscaled."""
    return torch.cat([mean, var], 2)


def default_decode(out: torch.Tensor, tile: torch.Tensor) -> torch.Tensor:
    return out


@dataclass(frozen=True)
class Reconstruction:
    """Reconstructed values of every block of a batch of tiles (module docstring)."""

    layout: HierarchyLayout
    values: torch.Tensor
    """(P, 16 N, 3) linear value of child entry 16 n + s (``HierarchyLayout``), per pixel."""
    stats: ChildStats
    """The sample statistics the inputs were made from (before any filling)."""

    def leaf_values(self, tile: int) -> torch.Tensor:
        """(P, L_t, 3) values of tile ``tile``'s leaves, in its hierarchy's canonical order."""
        idx = torch.as_tensor(self.layout.leaf_child[self.layout.tile_leaves(tile)],
                              device=self.values.device)
        return self.values[:, idx]

    def node_values(self, tile: int) -> torch.Tensor:
        """(P, N_t, 3) values of tile ``tile``'s internal nodes, canonical order (root first).

        The root has no reconstructed value of its own: it gets the mean of its 16 children's.
        """
        nodes = self.layout.tile_nodes[tile]
        own = torch.as_tensor(self.layout.node_child[nodes], device=self.values.device)
        vals = self.values[:, own.clamp(min=0)]
        root = int(nodes[0])
        vals[:, 0] = self.values[:, CHILDREN * root:CHILDREN * (root + 1)].mean(1)
        return vals

    @property
    def leaves(self) -> list[torch.Tensor]:
        """``leaf_values`` of every tile."""
        return [self.leaf_values(t) for t in range(self.layout.tiles)]


def _to_maps(x: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """(P, n * 16, C) entries -> (n, 16, C, H, W) network layout."""
    p, e, c = x.shape
    return x.view(p, e // CHILDREN, CHILDREN, c).permute(1, 2, 3, 0).reshape(
        e // CHILDREN, CHILDREN, c, h, w)


def _from_maps(x: torch.Tensor) -> torch.Tensor:
    """(n, 16, C, H, W) -> (P, n * 16, C), the inverse of ``_to_maps``."""
    n, _, c, h, w = x.shape
    return x.reshape(n, CHILDREN, c, h * w).permute(3, 0, 1, 2).reshape(h * w, n * CHILDREN, c)


def _coverage(layout: HierarchyLayout, normals: np.ndarray, lo: int, hi: int) -> torch.Tensor:
    """(n, 16, H, W) covered fraction of the children of nodes ``lo:hi`` at every pixel."""
    cd, cu, cv = B.children(layout.node_depth[lo:hi], layout.node_iu[lo:hi],
                            layout.node_iv[lo:hi])  # (n, 16)
    tiles = layout.node_tile[lo:hi]
    c = covered_fraction(normals[tiles], cd[:, None, None], cu[:, None, None],
                         cv[:, None, None])  # (n, H, W, 16)
    return torch.from_numpy(np.ascontiguousarray(c.transpose(0, 3, 1, 2)))


def reconstruct_hierarchy(net: Network, g: torch.Tensor, hierarchies: Sequence[Hierarchy],
                          samples: Sequence[LeafSamples], *, encode: Encode | None = None,
                          decode: Decode | None = None, fill_empty: bool = True,
                          normals: torch.Tensor | None = None,
                          refine: Refine | None = None,
                          prior_samples: float | None = None,
                          max_nodes_per_call: int | None = None) -> Reconstruction:
    """Reconstruct every block of every tile's hierarchy, top-down (module docstring).
    ``normals`` (T, 3, H, W): each pixel's unit normal in its tile's frame (zero: padding)."""
    if g.ndim != 4 or g.shape[0] != len(hierarchies):
        raise ValueError(f"g must be (T, G, H, W) with T = {len(hierarchies)} tiles, "
                         f"got {tuple(g.shape)}")
    encode = encode or default_encode
    decode = decode or default_decode
    _, _, h, w = g.shape
    dev = g.device
    layout = HierarchyLayout.build(hierarchies)
    stats = child_stats(layout, samples, device=dev, dtype=g.dtype)
    if stats.mean.shape[0] != h * w:
        raise ValueError(f"samples have {stats.mean.shape[0]} pixels, g has {h} x {w}")
    if normals is not None and tuple(normals.shape) != (len(hierarchies), 3, h, w):
        raise ValueError(f"normals must be ({len(hierarchies)}, 3, {h}, {w}), "
                         f"got {tuple(normals.shape)}")
    pixel_normals = (None if normals is None
                     else normals.detach().permute(0, 2, 3, 1).cpu().numpy())  # (T, H, W, 3)
    node_tile = torch.as_tensor(layout.node_tile, device=dev)
    zero = torch.zeros((), device=dev, dtype=g.dtype)
    outs: list[torch.Tensor] = []  # per depth: (P, 16 N_d, 3) linear values
    for depth in range(layout.depths):
        nodes = layout.depth_nodes(depth)
        kids = slice(CHILDREN * nodes.start, CHILDREN * nodes.stop)
        mean, var, count = stats.mean[:, kids], stats.var[:, kids], stats.count[:, kids]
        if fill_empty and depth > 0:
            prev_start = CHILDREN * int(layout.depth_start[depth - 1])
            own = torch.as_tensor(layout.node_child[nodes] - prev_start, device=dev)
            parent_val = outs[-1][:, own].repeat_interleave(CHILDREN, 1)  # (P, 16 N_d, 3)
            empty = count == 0
            mean = torch.where(empty[..., None], parent_val, mean)
            var = torch.where(empty, zero, var)
        step = max_nodes_per_call or (nodes.stop - nodes.start)
        parts = []
        for lo in range(nodes.start, nodes.stop, step):
            hi = min(lo + step, nodes.stop)
            sl = slice(CHILDREN * (lo - nodes.start), CHILDREN * (hi - nodes.start))
            tile = node_tile[lo:hi]
            r = encode(_to_maps(mean[:, sl], h, w), _to_maps(var[:, sl, None], h, w),
                       _to_maps(count[:, sl, None], h, w), tile)
            wrap = torch.full((hi - lo,), depth == 0, dtype=torch.bool, device=dev)
            cover = (None if pixel_normals is None
                     else _coverage(layout, pixel_normals, lo, hi).to(g))
            if getattr(net, "conserving", False):
                # The conserving output needs the coverage (its shape's weights) and which
                # pixels hold the parent (its kernel's support): padding pixels do not.
                tiles = (torch.zeros((hi - lo, h, w), dtype=torch.int64, device=dev)
                         if normals is None
                         else torch.where(normals[tile].abs().sum(1) > 0, 0, -1))
                out = decode(net(g[tile], r, wrap, tiles=tiles, coverage=cover), tile)
            else:
                out = decode(net(g[tile], r, wrap), tile)
                if cover is not None:
                    out = out * cover[:, :, None]
            if refine is not None:
                out = refine(out, r)
            if prior_samples is not None:
                out = shrink(out, _to_maps(mean[:, sl], h, w),
                             _to_maps(count[:, sl, None], h, w).to(out), prior_samples)
            parts.append(_from_maps(out))
        outs.append(torch.cat(parts, 1) if len(parts) > 1 else parts[0])
    return Reconstruction(layout=layout, values=torch.cat(outs, 1), stats=stats)
