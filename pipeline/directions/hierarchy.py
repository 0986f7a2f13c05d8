"""A tile's block hierarchy (DESIGN.md section 3, paper sections 3 and 5).

The root (depth 0) is the whole square; refining a leaf replaces it by its 4 x 4 children. The
leaves always partition the square. Leaves and internal nodes are listed in a canonical depth-first
order (children by slot), so a hierarchy's arrays depend only on which blocks are refined, never on
the order of the refinements: per-leaf values can be stored and compared across runs.

``node_table`` is the flat form used for vectorized point location (numpy here, Dr.Jit in
``guiding_dr``): row i lists the 16 children of internal node i; an entry ``>= 0`` is an internal
node, ``< 0`` the leaf ``-(entry + 1)``.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from pipeline.directions import blocks as B


class Hierarchy:
    """A partition of the direction square into blocks, built by refinement."""

    def __init__(self, internal: set[int] | None = None) -> None:
        self._internal: set[int] = {0} if internal is None else set(internal) | {0}

    # construction ---------------------------------------------------------------------------
    @classmethod
    def uniform(cls, depth: int) -> Hierarchy:
        """All blocks of one depth as leaves (depth 1: the 16-block initial state)."""
        if depth < 1:
            raise ValueError(f"a hierarchy has depth >= 1 (the root is always split), got {depth}")
        internal: set[int] = set()
        for d in range(depth):
            n = 1 << (2 * d)
            iu, iv = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
            internal.update(B.block_key(d, iu.ravel(), iv.ravel()).tolist())
        return cls(internal)

    @classmethod
    def random(cls, rng: np.random.Generator, max_depth: int, refinements: int,
               initial_depth: int = 1) -> Hierarchy:
        """Refine randomly chosen leaves (of depth < max_depth) ``refinements`` times."""
        h = cls.uniform(initial_depth)
        for _ in range(refinements):
            d, iu, iv = h.leaves
            ok = np.flatnonzero(d < max_depth)
            if ok.size == 0:
                break
            k = ok[rng.integers(ok.size)]
            h.refine(int(d[k]), int(iu[k]), int(iv[k]))
        return h

    def copy(self) -> Hierarchy:
        return Hierarchy(self._internal)

    def _invalidate(self) -> None:
        self.__dict__.pop("_compiled", None)

    def is_internal(self, depth: int, iu: int, iv: int) -> bool:
        return int(B.block_key(depth, iu, iv)) in self._internal

    def is_leaf(self, depth: int, iu: int, iv: int) -> bool:
        if self.is_internal(depth, iu, iv):
            return False
        if depth == 0:
            return False
        pd, piu, piv = B.parent(depth, iu, iv)
        return self.is_internal(int(pd), int(piu), int(piv))

    def refine(self, depth: int, iu: int, iv: int) -> None:
        """Split the leaf (depth, iu, iv) into its 16 children."""
        if not self.is_leaf(depth, iu, iv):
            raise ValueError(f"block ({depth}, {iu}, {iv}) is not a leaf of this hierarchy")
        self._internal.add(int(B.block_key(depth, iu, iv)))
        self._invalidate()

    # arrays ------------------------------------------------------------------------------------
    @cached_property
    def _compiled(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        internal_keys: list[int] = []
        leaf_keys: list[int] = []
        table: list[list[int]] = []

        def visit(key: int) -> int:
            row = len(internal_keys)
            internal_keys.append(key)
            table.append([0] * B.CHILDREN)
            d, iu, iv = B.unpack_key(key)
            cd, ciu, civ = B.children(d, iu, iv)
            for slot, ck in enumerate(B.block_key(cd, ciu, civ).tolist()):
                if ck in self._internal:
                    table[row][slot] = visit(ck)
                else:
                    table[row][slot] = -(len(leaf_keys) + 1)
                    leaf_keys.append(ck)
            return row

        visit(0)
        return (np.asarray(internal_keys, dtype=np.int64), np.asarray(leaf_keys, dtype=np.int64),
                np.asarray(table, dtype=np.int32))

    @property
    def leaves(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(depth, iu, iv) of the leaves, canonical order."""
        return B.unpack_key(self._compiled[1])

    @property
    def internal(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(depth, iu, iv) of the internal nodes (root first), canonical order."""
        return B.unpack_key(self._compiled[0])

    @property
    def node_table(self) -> np.ndarray:
        return self._compiled[2]

    @property
    def n_leaves(self) -> int:
        return int(self._compiled[1].size)

    @property
    def leaf_areas(self) -> np.ndarray:
        return B.block_area(self.leaves[0])

    @property
    def max_depth(self) -> int:
        return int(self.leaves[0].max())

    def leaf_of(self, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """Index of the leaf containing each (u, v); one gather per depth level."""
        u = np.asarray(u, dtype=np.float64)
        v = np.asarray(v, dtype=np.float64)
        table = self.node_table
        entry = np.zeros(np.shape(u), dtype=np.int64)  # start at the root
        for level in range(1, self.max_depth + 1):
            inside = entry >= 0
            n = 1 << (2 * level)
            a = np.clip(np.floor(u * n).astype(np.int64), 0, n - 1) % B.SPLIT
            b = np.clip(np.floor(v * n).astype(np.int64), 0, n - 1) % B.SPLIT
            nxt = table[np.maximum(entry, 0), a * B.SPLIT + b]
            entry = np.where(inside, nxt, entry)
        return -(entry + 1)

    def max_depth_inside(self, depth: int, iu: int, iv: int) -> int:
        """Deepest leaf level within block (depth, iu, iv): the Q-network's H feature."""
        d, lu, lv = self.leaves
        inside = B.contains(depth, iu, iv, d, lu, lv)
        if inside.any():
            return int(d[inside].max())
        # The block lies inside a (shallower) leaf: that leaf is the only level there.
        u0, u1, v0, v1 = B.block_bounds(depth, iu, iv)
        return int(d[self.leaf_of(np.array([(u0 + u1) / 2]), np.array([(v0 + v1) / 2]))[0]])

    def __eq__(self, other: object) -> bool:
        return isinstance(other, Hierarchy) and self._internal == other._internal

    def __hash__(self) -> int:
        return hash(frozenset(self._internal))

    def __repr__(self) -> str:
        return f"Hierarchy(leaves={self.n_leaves}, max_depth={self.max_depth})"
