"""The flat index layout of a batch of tiles' block hierarchies (DESIGN.md section 3, paper 5).

The R-network sees one parent's 16 children at a time (DESIGN.md section 5), so the unit of a
reconstruction is a **child entry**: child slot s (= 4 a + b, ``pipeline.directions.blocks``) of
an internal node n. Every block of a hierarchy except the root is exactly one child entry.

Internal nodes of all tiles get one global index, sorted by depth (then tile, then the hierarchy's
canonical order), so the nodes of one depth are a contiguous range and child entry ``16 n + s`` of
all nodes of one depth is a contiguous range too: one network call per depth reads and writes one
slice. Leaves are numbered tile by tile in each hierarchy's canonical leaf order
(``Hierarchy.leaves``), which is the order per-leaf samples and values use.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from pipeline.directions.blocks import CHILDREN
from pipeline.directions.hierarchy import Hierarchy


@dataclass(frozen=True)
class HierarchyLayout:
    """Index arrays of T tiles' hierarchies (all int64 numpy; module docstring)."""

    node_depth: np.ndarray
    """(N,) depth of each internal node (global order: by depth, then tile, then canonical)."""
    node_tile: np.ndarray
    """(N,) the tile of each internal node."""
    node_iu: np.ndarray
    """(N,) each internal node's block index along u (``pipeline.directions.blocks``)."""
    node_iv: np.ndarray
    """(N,) ... and along v."""
    node_child: np.ndarray
    """(N,) the child entry (16 n' + s) that is node n itself; -1 for the roots."""
    depth_start: np.ndarray
    """(D + 1,) nodes of depth d are ``depth_start[d]:depth_start[d + 1]`` (D = deepest + 1)."""
    tile_nodes: tuple[np.ndarray, ...]
    """Per tile: the global index of each internal node, in the hierarchy's canonical order."""
    leaf_child: np.ndarray
    """(L,) the child entry of each leaf, leaves of all tiles concatenated."""
    leaf_start: np.ndarray
    """(T + 1,) the leaves of tile t are ``leaf_start[t]:leaf_start[t + 1]``."""

    @property
    def tiles(self) -> int:
        return len(self.tile_nodes)

    @property
    def nodes(self) -> int:
        return int(self.node_depth.size)

    @property
    def entries(self) -> int:
        """Number of child entries (16 per internal node)."""
        return CHILDREN * self.nodes

    @property
    def depths(self) -> int:
        """Number of depths with internal nodes (= network calls of a reconstruction)."""
        return int(self.depth_start.size - 1)

    def depth_nodes(self, depth: int) -> slice:
        """The global indices of the internal nodes of ``depth``."""
        return slice(int(self.depth_start[depth]), int(self.depth_start[depth + 1]))

    def tile_leaves(self, tile: int) -> slice:
        return slice(int(self.leaf_start[tile]), int(self.leaf_start[tile + 1]))

    @classmethod
    def build(cls, hierarchies: Sequence[Hierarchy]) -> HierarchyLayout:
        """The layout of one hierarchy per tile."""
        if not hierarchies:
            raise ValueError("need at least one hierarchy")
        depth_local, tile_local, tables, n_leaves, iu_local, iv_local = [], [], [], [], [], []
        for t, h in enumerate(hierarchies):
            d = np.asarray(h.internal[0], dtype=np.int64)
            depth_local.append(d)
            iu_local.append(np.asarray(h.internal[1], dtype=np.int64))
            iv_local.append(np.asarray(h.internal[2], dtype=np.int64))
            tile_local.append(np.full(d.size, t, dtype=np.int64))
            tables.append(np.asarray(h.node_table, dtype=np.int64))
            n_leaves.append(h.n_leaves)
        depth_cat = np.concatenate(depth_local)
        order = np.argsort(depth_cat, kind="stable")  # global index -> (tile-major) local index
        rank = np.empty_like(order)
        rank[order] = np.arange(order.size)
        node_off = np.concatenate([[0], np.cumsum([d.size for d in depth_local])])
        leaf_start = np.concatenate([[0], np.cumsum(n_leaves)]).astype(np.int64)
        node_child = np.full(order.size, -1, dtype=np.int64)
        leaf_child = np.empty(int(leaf_start[-1]), dtype=np.int64)
        tile_nodes = []
        slots = np.arange(CHILDREN, dtype=np.int64)
        for t, table in enumerate(tables):
            g = rank[node_off[t] + np.arange(table.shape[0])]
            tile_nodes.append(g)
            entry = CHILDREN * g[:, None] + slots  # (N_t, 16) child entries of this tile
            inner = table >= 0
            node_child[rank[node_off[t] + table[inner]]] = entry[inner]
            leaf_child[leaf_start[t] + (-(table[~inner] + 1))] = entry[~inner]
        node_depth = depth_cat[order]
        depth_start = np.searchsorted(node_depth, np.arange(int(node_depth.max()) + 2))
        return cls(node_depth=node_depth, node_tile=np.concatenate(tile_local)[order],
                   node_iu=np.concatenate(iu_local)[order],
                   node_iv=np.concatenate(iv_local)[order],
                   node_child=node_child, depth_start=depth_start.astype(np.int64),
                   tile_nodes=tuple(tile_nodes), leaf_child=leaf_child, leaf_start=leaf_start)
