"""A voxel grid over an SD-tree's box that starts the spatial descent deep in the tree (numpy).

The spatial descent (one symbolic-loop step of three gathers per tree level) is most of what a
guided vertex costs over path tracing in a deep tree. Mueller's tree splits every node at its
middle, the axis cycling x, y, z with depth, so the nodes down to depth ``3 * levels`` are
exactly the cells of a ``2**levels``-per-axis grid. Per voxel this module gives the deepest node
containing the whole voxel (a leaf wherever the tree is at most ``3 * levels`` deep): one gather
then replaces the descent's first ``3 * levels`` steps, and the descent goes on from there.

Exactness: the grid's boundaries are the tree's float32 split values themselves, computed by the
same recursive rounding as ``SDTree.refine``, and a point's voxel is chosen by comparing with
them as the descent does (a point on a split plane goes to the upper side; NaN compares like
+inf). A point's voxel index is first estimated as ``trunc((c - lo) * scale)`` and then moved at
most one voxel by comparing with that voxel's two boundaries; ``start_nodes`` checks at build
time that one step always suffices (it does unless the box is only a few float32 ulps per
voxel wide: then every voxel starts at the root and the lookup is the plain descent).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from pipeline.render.guided.sdtree.tree import SDTree

VOXEL_LEVELS = 6
"""Splits per axis the grid resolves: 64^3 voxels (1 MiB of int32 start nodes), tree depth 18."""


def axis_boundaries(lo: float, hi: float, levels: int) -> np.ndarray:
    """(2**levels + 1,) float64 boundaries of one axis: -inf, the float32 splits in order, +inf.

    The splits are rounded as ``SDTree.refine`` rounds them: ``float32(0.5 * (a + b))`` of the
    (float64) ends of the node's interval, recursively."""
    edges = [float(lo), float(hi)]
    for _ in range(int(levels)):
        out = [edges[0]]
        for a, b in zip(edges[:-1], edges[1:], strict=True):
            out += [float(np.float32(0.5 * (a + b))), b]
        edges = out
    b = np.array(edges, dtype=np.float64)
    b[0], b[-1] = -np.inf, np.inf
    return b


def _one_step_suffices(b: np.ndarray, lo: float, scale: np.float32) -> bool:
    """Whether ``trunc((c - lo) * scale)`` (float32, clamped) is within one voxel of the true
    voxel for every float32 ``c``: checked at the first and last float32 of every voxel (both
    are monotone in ``c``, so between them it holds too)."""
    n = b.shape[0] - 1
    first = b[1:-1].astype(np.float32)  # first value of voxels 1 .. n-1
    last = np.nextafter(first, np.float32(-np.inf))  # last value of voxels 0 .. n-2
    c = np.concatenate([first, last])
    true = np.concatenate([np.arange(1, n), np.arange(0, n - 1)])
    est = np.clip((c - np.float32(lo)) * scale, 0, n - 1).astype(np.int64)
    return bool(np.all(np.abs(est - true) <= 1))


def start_nodes(tree: SDTree, levels: int = VOXEL_LEVELS
                ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """For a spatial tree: ``(bounds (3, R + 1) float32, lo (3,) float32, scale (3,) float32,
    start (R**3,) int32)``, R = 2**levels, voxel ``(i, j, k)`` at ``(i * R + j) * R + k``."""
    r = 1 << int(levels)
    lo, hi = tree.node_lo[0], tree.node_hi[0]
    bounds = np.stack([axis_boundaries(lo[a], hi[a], levels) for a in range(3)])
    lo32 = np.asarray(lo, dtype=np.float32)
    scale = (np.float32(r) / (np.asarray(hi, np.float64) - lo).astype(np.float32)).astype(
        np.float32)
    start = np.zeros(r ** 3, dtype=np.int32)
    if all(_one_step_suffices(bounds[a], float(lo32[a]), scale[a]) for a in range(3)):
        # A voxel's representative point: its lower boundaries (-inf for the first), which lie
        # on the upper side of a split exactly when the voxel does.
        rep = bounds[:, :-1].astype(np.float32)
        ijk = np.stack(np.meshgrid(*(np.arange(r),) * 3, indexing="ij"), 0).reshape(3, -1)
        pts = np.stack([rep[a][ijk[a]] for a in range(3)], 1)
        start = tree.node_of(pts, 3 * int(levels)).astype(np.int32)
    return bounds.astype(np.float32), lo32, scale, start
